"""Smoothing never refuses when a primitive path exists (companion.plan.smooth.repair_corners).

A corner curve that touches an obstacle's hull (an active constraint of Algorithm 1)
is clear as a curve, but its 0.5 m sample chords cut the inside of the turn by their
sagitta and ran a few millimetres into the grown obstacle; the final verification then
refused the whole plan. Such a corner is now shrunk towards its node until its samples
are clear, the primitive corner being the last resort.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from companion.plan import bezier
from companion.plan import smooth as sm
from companion.plan.planner import PlanRequest, plan_path, replan_path
from companion.plan.trajectory import build_trajectory, trajectory_from_samples
from companion.plan.types import Circle, Limits, PlanStatus, Pose

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.smooth_cases import generate, primitive_clear, trajectory_clear  # noqa: E402

LIMITS = Limits(max_speed_m_s=10.0, max_tangential_accel_m_s2=3.0, max_radial_accel_m_s2=5.0)
TRAJ_FIELDS = ("s_m", "x_m", "y_m", "heading_rad", "curvature_1_m", "speed_m_s", "t_s")

# Found by bench/smooth_cases.py (seed 0): refused before the repair with "the smoothed
# path runs into the obstacle at (-22.63, -42.41) m ... refusing an unsafe path"; the
# corner at the second node touches the obstacle's hull and its chords cut 2.9 mm in.
HAND_WAYPOINTS = np.array([[0.0, 0.0], [-29.587, -46.873], [16.781, -54.994], [59.558, -23.906]])
HAND_WIDTHS = np.array([11.677, 17.643, 19.319])
HAND_OBSTACLE = Circle((-22.6256, -42.4112), 1.1851)


def _hand_request(**kw) -> PlanRequest:
    return PlanRequest(
        waypoints_m=HAND_WAYPOINTS,
        widths_m=HAND_WIDTHS,
        limits=LIMITS,
        vehicle_width_m=2.0,
        obstacles=(HAND_OBSTACLE,),
        **kw,
    )


def _box_region(half_m: float = 100.0):
    box = shapely.box(-half_m, -half_m, half_m, half_m)
    return lambda xy: shapely.intersects_xy(box, xy[:, 0], xy[:, 1])


def _assert_speed_limits(traj, samples_or_curvature, limits: Limits):
    v = traj.speed_m_s
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(traj.t_s))
    assert np.all(np.diff(traj.s_m) > 0.0)
    k = np.abs(np.asarray(samples_or_curvature, float))
    # v^2 |k| <= ar_max at every sample (relative rounding only)
    assert np.all(v * v * k <= limits.max_radial_accel_m_s2 * (1 + 1e-9))
    assert np.all(v <= limits.max_speed_m_s * (1 + 1e-12))


# --------------------------------------------------------------------------- property


def test_smoothed_path_is_clear_whenever_the_primitive_path_is():
    """400 seeded cases: obstacles near the turning points and cutting edges (within 2 m)."""
    cases = generate(400, seed=0)
    assert len(cases) == 400
    clear_primitive = repaired = 0
    for case in cases:
        res = plan_path(case.request)
        if not primitive_clear(res):
            continue
        clear_primitive += 1
        where = f"route seed {case.route_seed} case {case.index}"
        assert res.status is PlanStatus.OK, (where, res.reason)
        assert trajectory_clear(res) is None, (where, trajectory_clear(res))
        _assert_speed_limits(res.trajectory, res.trajectory.curvature_1_m, LIMITS)
        repaired += any("shrunk" in n for n in res.notes)
    # the generator is meant to exercise the repair: most cases have a clear primitive
    # path, and (before the repair: 28 of them refused) some needed a corner shrunk
    assert clear_primitive > 300
    assert repaired >= 10


# --------------------------------------------------------------------------- planner


def test_hand_made_case_refused_before_the_repair_now_plans_ok():
    res = plan_path(_hand_request())
    assert res.ok, res.reason
    assert trajectory_clear(res) is None
    notes = [n for n in res.notes if "shrunk" in n]
    assert len(notes) == 1
    assert "corner at node (-30.50, -47.92) m" in notes[0]
    assert "the obstacle at (-22.63, -42.41) m" in notes[0]
    # the repaired corner is the solver's, only a little smaller (the chords cut 2.9 mm in)
    solved = sm.smooth_path(
        res.primitive_path_m,
        boundary_points_m=res.checker.reflex_vertices_m,
        obstacles=res.inflated_obstacles,
        allocation="half",
    )
    i = next(j for j, c in enumerate(solved.corners) if abs(c.q1_m[0] + 30.5027) < 1e-3)
    before, after = solved.corners[i], res.smoothed.corners[i]
    assert before.active_point_m is not None  # it touches the obstacle's hull
    scale = after.alpha_m / before.alpha_m
    assert 0.99 < scale < 1.0
    assert after.beta_m / before.beta_m == pytest.approx(scale, rel=1e-12)
    assert after.kappa_max_1_m == pytest.approx(before.kappa_max_1_m / scale, rel=1e-9)
    assert res.max_curvature_1_m < 0.2  # 0.1731 / 0.999


def test_replan_of_a_repaired_plan_equals_a_fresh_plan_bit_for_bit():
    req = _hand_request()
    res = plan_path(req)
    assert res.ok
    # the vehicle moved on along the path (the repaired corner is ahead of it)
    k = int(np.searchsorted(res.trajectory.s_m, 10.0))
    t = res.trajectory
    pose = Pose(float(t.x_m[k]), float(t.y_m[k]), float(t.heading_rad[k]), float(t.speed_m_s[k]))
    for extra in ((), (Circle((30.0, -40.0), 1.0),)):
        req2 = dataclasses.replace(req, start=pose, obstacles=req.obstacles + extra)
        reused, fresh = replan_path(res, req2), plan_path(req2)
        assert reused.ok and fresh.ok, (reused.reason, fresh.reason)
        assert reused.gate_indices == fresh.gate_indices
        for f in TRAJ_FIELDS:
            np.testing.assert_array_equal(
                getattr(reused.trajectory, f), getattr(fresh.trajectory, f)
            )
        assert reused.notes == fresh.notes
        assert any("shrunk" in n for n in reused.notes)
        res = reused


def test_plans_needing_no_repair_are_unchanged():
    """Without a repair the path object smooth_path made is the one returned (no copy)."""
    req = dataclasses.replace(_hand_request(), obstacles=())
    res = plan_path(req)
    assert res.ok and not any("shrunk" in n for n in res.notes)
    again = sm.smooth_path(
        res.primitive_path_m,
        boundary_points_m=res.checker.reflex_vertices_m,
        allocation="half",
    )
    out = sm.repair_corners(
        again, spacing_m=0.5, in_region=res.checker.in_region, obstacles_m=np.zeros((0, 3))
    )
    assert out.path is again and out.repairs == ()
    ref = build_trajectory(again, LIMITS, spacing_m=0.5)
    traj = trajectory_from_samples(out.samples, LIMITS)
    for f in TRAJ_FIELDS:
        np.testing.assert_array_equal(getattr(traj, f), getattr(ref, f))
        np.testing.assert_array_equal(getattr(traj, f), getattr(res.trajectory, f))


# --------------------------------------------------------------------------- smoothing


def test_shrunk_corner_curvature_scales_as_one_over_t():
    """kappa_max(t alpha, t beta) = kappa_max(alpha, beta) / t (DESIGN.md, closed form)."""
    q1 = np.array([10.0, 0.0])
    u = np.array([1.0, 0.0])
    th = math.radians(70.0)
    v = np.array([math.cos(th), math.sin(th)])
    kappa, alpha, beta, _ = sm.smooth_corner(q1, u, v, 6.0, 9.0)
    corner = sm._corner_on_legs(1, q1, u, v, 6.0, 9.0, th, alpha, beta)
    for t in (0.9, 0.5, 0.25, 1e-3):
        small = sm.shrink_corner(corner, t)
        assert small.kappa_max_1_m == pytest.approx(corner.kappa_max_1_m / t, rel=1e-12)
        assert small.alpha_m == pytest.approx(t * alpha, rel=1e-15)
        assert small.beta_m == pytest.approx(t * beta, rel=1e-15)
        # the same closed form directly, on both branches of lambda*
        for a, b in ((alpha, beta), (1.0, 5.0), (5.0, 1.0)):
            assert bezier.max_curvature(t * a, t * b, th) == pytest.approx(
                bezier.max_curvature(a, b, th) / t, rel=1e-12
            )
        # the homothety about q1: the turning point moves to q1 + t (tp - q1)
        np.testing.assert_allclose(
            small.turning_point_m, q1 + t * (corner.turning_point_m - q1), atol=1e-12
        )
        assert small.length_m == pytest.approx(t * corner.length_m, rel=1e-9)
    assert kappa == pytest.approx(corner.kappa_max_1_m, rel=1e-12)
    with pytest.raises(ValueError):
        sm.shrink_corner(corner, 0.0)


def test_corner_near_a_corridor_corner_is_shrunk_to_a_slow_tight_curve():
    """S is an L whose inner corner is 1 mm inside the turn from the node (the smoother is
    not told of it): every curve but one of millimetres cuts outside S. The repair finds
    that curve (scale ~ 2e-4, curvature in the hundreds) and it is driven slowly."""
    d = 1e-3
    region = shapely.union(shapely.box(-10, -10, 30, d), shapely.box(20 - d, -10, 30, 30))
    nodes = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]])
    path = sm.smooth_path(nodes, allocation="half")
    out = sm.repair_corners(
        path,
        spacing_m=0.5,
        in_region=lambda xy: shapely.intersects_xy(region, xy[:, 0], xy[:, 1]),
        obstacles_m=np.zeros((0, 3)),
    )
    assert out.path.ok and len(out.repairs) == 1
    rep = out.repairs[0]
    assert "corridor edge" in rep.cause
    # Q(1/2) lies a sqrt(2) / 4 from q1 along the bisector (alpha = beta = a), the
    # corridor's corner d sqrt(2): a <= 4 d = 4 mm of alpha = 20 m, scale <= 2e-4
    assert 1e-5 < rep.scale <= 2e-4 * (1 + 1e-9)
    assert rep.kappa_after_1_m == pytest.approx(rep.kappa_before_1_m / rep.scale, rel=1e-9)
    xy = out.samples.xy_m
    assert shapely.intersects_xy(region, xy[:, 0], xy[:, 1]).all()
    traj = trajectory_from_samples(out.samples, LIMITS)
    _assert_speed_limits(traj, out.samples.limit_curvature_1_m, LIMITS)
    # at the turning point: v = sqrt(ar_max / kappa) (kappa > 350 1/m: below 0.12 m/s)
    tp = int(out.samples.turning_indices[0])
    assert traj.speed_m_s[tp] == pytest.approx(
        math.sqrt(LIMITS.max_radial_accel_m_s2 / rep.kappa_after_1_m), rel=1e-6
    )
    assert traj.speed_m_s[tp] < 0.12
    # told of S's reflex vertex (as the planner does), the corridor test still takes
    # this corner (the vertex is in its control triangle) and repairs it the same way
    told = sm.repair_corners(
        path,
        spacing_m=0.5,
        in_region=lambda xy: shapely.intersects_xy(region, xy[:, 0], xy[:, 1]),
        obstacles_m=np.zeros((0, 3)),
        boundary_points_m=[[20 - d, d]],
    )
    assert told.repairs == out.repairs


def test_corner_no_curve_fits_is_repaired_from_the_unconstrained_optimum():
    """A boundary vertex exactly at the node leaves no curve (smooth_path refuses); when the
    unconstrained curve is in fact clear it is taken (scale 1)."""
    nodes = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]])
    path = sm.smooth_path(nodes, boundary_points_m=[[20.0, 0.0]], allocation="half")
    assert not path.ok and "no curve fits" in path.reason
    out = sm.repair_corners(
        path, spacing_m=0.5, in_region=_box_region(), obstacles_m=np.zeros((0, 3))
    )
    assert out.path.ok and out.samples is not None
    (rep,) = out.repairs
    assert rep.scale == 1.0 and math.isinf(rep.kappa_before_1_m)
    # the unconstrained optimum of bounds 20 and 20 at 90 deg: alpha = beta = 20,
    # kappa = sin 45 / (20 cos^2 45) = 0.0707 1/m
    k, _, _ = bezier.minimise_max_curvature(20.0, 20.0, math.pi / 2)
    assert rep.kappa_after_1_m == pytest.approx(float(k), rel=1e-12)
    assert rep.kappa_after_1_m == pytest.approx(math.sin(math.pi / 4) / (20 * 0.5), rel=1e-12)


def test_corner_that_cannot_be_cleared_is_left_for_the_verification_to_refuse():
    """An L-shaped S whose inner corner is the node: every curve cuts outside S."""
    region = shapely.union(shapely.box(-10, -10, 30, 0), shapely.box(20, -10, 30, 30))
    nodes = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]])
    path = sm.smooth_path(nodes, allocation="half")
    assert path.ok
    out = sm.repair_corners(
        path,
        spacing_m=0.5,
        in_region=lambda xy: shapely.intersects_xy(region, xy[:, 0], xy[:, 1]),
        obstacles_m=np.zeros((0, 3)),
    )
    assert out.repairs == () and out.path is path
    # and with the corner pinned so that no curve is found, the refusal stays
    pinned = sm.smooth_path(nodes, boundary_points_m=[[20.0, 0.0]], allocation="half")
    out = sm.repair_corners(
        pinned,
        spacing_m=0.5,
        in_region=lambda xy: shapely.intersects_xy(region, xy[:, 0], xy[:, 1]),
        obstacles_m=np.zeros((0, 3)),
    )
    assert not out.path.ok and out.samples is None


def test_degenerate_corner_gives_a_finite_trajectory_respecting_ar_max():
    """A corner shrunk to 0.1 mm (the repair's smallest): curvature ~ 1e4 1/m, speed
    sqrt(5 / 1e4) ~ 0.02 m/s at its turning point, no NaN, s strictly increasing."""
    nodes = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 30.0], [60.0, 30.0]])
    path = sm.smooth_path(nodes, allocation="half")
    c = path.corners[0]
    tiny = sm.shrink_corner(c, 1e-4 / max(c.alpha_m, c.beta_m))
    small = dataclasses.replace(path, corners=(tiny,) + path.corners[1:], _memo={})
    traj = build_trajectory(small, LIMITS, spacing_m=0.5)
    samples = sm.sample_path(small, spacing_m=0.5)
    _assert_speed_limits(traj, samples.limit_curvature_1_m, LIMITS)
    tp = int(samples.turning_indices[0])
    assert traj.speed_m_s[tp] == pytest.approx(
        math.sqrt(LIMITS.max_radial_accel_m_s2 / tiny.kappa_max_1_m), rel=1e-6
    )
    assert traj.speed_m_s[tp] < 0.05
    assert math.isfinite(traj.duration_s)
