"""Replanning reuse: what a replan takes from the previous plan equals a fresh computation.

Every memo of the planner (gate stages and locations on the cells, corner solutions and
their samples on the smoothed path) stands for a pure function of its key; these tests
check, on the real parts, that the reused numbers are the ones computed afresh, bit for
bit, and that the reuse actually happens (shared objects), so that a broken memo fails
here rather than only in the benchmark.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from companion.mission.scenario import load_scenario
from companion.plan import bezier
from companion.plan import smooth as sm
from companion.plan.cells import decompose_route
from companion.plan.planner import PlanRequest, path_blocked, plan_path, replan_path
from companion.plan.stages import StageKind, build_stages
from companion.plan.types import Circle, Limits, Pose, Route

ROOT = Path(__file__).resolve().parents[2]
LIMITS = Limits(max_speed_m_s=10.0, max_tangential_accel_m_s2=3.0, max_radial_accel_m_s2=5.0)
TRAJ_FIELDS = ("s_m", "x_m", "y_m", "heading_rad", "curvature_1_m", "speed_m_s", "t_s")
SAMPLE_FIELDS = TRAJ_FIELDS[:5] + ("limit_curvature_1_m", "corner_index", "turning_indices")
CORNER_FIELDS = ("q0_m", "q1_m", "q2_m", "turning_point_m", "alpha_m", "beta_m", "kappa_max_1_m")


def _request(name: str, **kw) -> PlanRequest:
    sc = load_scenario(ROOT / "configs" / "scenarios" / f"{name}.toml")
    wp = np.asarray(sc.mission.waypoints_m, float)
    return PlanRequest(
        waypoints_m=wp,
        widths_m=np.asarray(sc.mission.widths_m, float),
        start=Pose(float(wp[0, 0]), float(wp[0, 1]), sc.mission.start_heading_enu_rad, 0.0),
        vehicle_width_m=sc.vehicle.width_m,
        limits=LIMITS,
        **kw,
    )


def _pose_at(result, s_m: float) -> Pose:
    t = result.trajectory
    k = int(np.searchsorted(t.s_m, s_m))
    return Pose(float(t.x_m[k]), float(t.y_m[k]), float(t.heading_rad[k]), float(t.speed_m_s[k]))


def _point_at(result, s_m: float, lateral_m: float = 0.0) -> tuple[float, float]:
    t = result.trajectory
    k = int(np.searchsorted(t.s_m, s_m))
    h = t.heading_rad[k]
    return (
        float(t.x_m[k] - lateral_m * np.sin(h)),
        float(t.y_m[k] + lateral_m * np.cos(h)),
    )


def _assert_same_plan(reused, fresh):
    assert reused.ok and fresh.ok, (reused.reason, fresh.reason)
    assert reused.stage_keys == fresh.stage_keys
    assert reused.gate_indices == fresh.gate_indices
    assert reused.cost == fresh.cost
    for f in TRAJ_FIELDS:
        np.testing.assert_array_equal(getattr(reused.trajectory, f), getattr(fresh.trajectory, f))
    np.testing.assert_array_equal(reused.turning_points_m, fresh.turning_points_m)


# --------------------------------------------------------------------------- planner


def test_supervisor_like_replans_equal_fresh_plans_bit_for_bit():
    """The vehicle moves on a few metres and finds one more obstacle ahead, four times."""
    req = _request("long-route-50")
    res = plan_path(req)
    assert res.ok
    found: list[Circle] = []
    s_now = 0.0
    for step in range(4):
        s_now += 4.0
        ob = Circle(_point_at(res, s_now + 30.0, lateral_m=0.4 - 0.3 * step), 0.7)
        assert path_blocked(res, [ob], from_s_m=0.0)
        found.append(ob)
        req2 = dataclasses.replace(req, start=_pose_at(res, 4.0), obstacles=tuple(found))
        reused = replan_path(res, req2)
        fresh = plan_path(req2)
        _assert_same_plan(reused, fresh)
        # far fewer stages, segment matrices and corners were computed
        assert reused.stages_recomputed < fresh.stages_recomputed // 3
        assert reused.segment_pairs_recomputed < fresh.segment_pairs_recomputed // 3
        # the stages ahead of the change are the previous plan's objects
        old = {id(s) for s in res.stages}
        assert sum(id(s) in old for s in reused.stages) >= len(reused.stages) // 2
        # and so are most corners of the smoothed path (their arrays are shared)
        prev_q0 = {id(c.q0_m) for c in res.smoothed.corners}
        shared = sum(id(c.q0_m) in prev_q0 for c in reused.smoothed.corners)
        assert shared >= len(reused.smoothed.corners) - 6
        res = reused


def test_replan_with_the_reuse_allocation_equals_a_fresh_plan():
    """REUSE smoothing couples neighbouring corners: nothing is memoised, same result."""
    params = dataclasses.replace(
        _request("paper-fig20-static").params, smoothing_allocation="reuse"
    )
    req = _request("paper-fig20-static", params=params)
    res = plan_path(req)
    assert res.ok
    req2 = dataclasses.replace(
        req, start=_pose_at(res, 20.0), obstacles=(Circle(_point_at(res, 60.0), 1.0),)
    )
    reused, fresh = replan_path(res, req2), plan_path(req2)
    _assert_same_plan(reused, fresh)
    assert reused.smoothed._memo == {}


# --------------------------------------------------------------------------- smoothing


NODES = np.array([[0.0, 0.0], [20.0, 1.0], [35.0, 15.0], [60.0, 18.0], [75.0, 40.0], [100.0, 42.0]])
REFLEX = np.array([[21.0, 5.0], [34.0, 10.0], [58.0, 22.0], [73.0, 35.0]])


def _smooth(nodes, obstacles=(), **kw):
    return sm.smooth_path(
        nodes, boundary_points_m=REFLEX, obstacles=obstacles, allocation="half", **kw
    )


def _assert_same_corners(a, b):
    assert len(a.corners) == len(b.corners)
    for ca, cb in zip(a.corners, b.corners, strict=True):
        assert ca.node_index == cb.node_index and ca.turn_sign == cb.turn_sign
        for f in CORNER_FIELDS:
            np.testing.assert_array_equal(getattr(ca, f), getattr(cb, f))


def _assert_same_samples(a, b):
    for f in SAMPLE_FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_smoothing_reuses_unchanged_corners_and_equals_a_fresh_solve():
    ob = Circle((34.0, 19.5), 1.5)  # in the control triangle of the corner at node 2
    p1 = _smooth(NODES, [ob])
    p1.sample(0.5)  # fills the memo with the curves' samples
    # a new start (the vehicle moved): only the first corner changes (its first leg)
    nodes2 = NODES.copy()
    nodes2[0] = [3.0, 0.5]
    p2 = _smooth(nodes2, [ob], reuse=p1)
    fresh = _smooth(nodes2, [ob])
    _assert_same_corners(p2, fresh)
    assert p2.corners[0].q0_m is not p1.corners[0].q0_m
    assert all(p2.corners[i].q0_m is p1.corners[i].q0_m for i in range(1, 4))
    _assert_same_samples(p2.sample(0.5), fresh.sample(0.5))
    # a new obstacle at the corner of node 3: that corner alone is solved again
    ob2 = Circle((61.5, 22.0), 0.8)
    p3 = _smooth(nodes2, [ob, ob2], reuse=p2)
    fresh3 = _smooth(nodes2, [ob, ob2])
    _assert_same_corners(p3, fresh3)
    shared = [p3.corners[i].q0_m is p2.corners[i].q0_m for i in range(4)]
    assert shared == [True, True, False, True]
    assert p3.corners[2].alpha_m != p2.corners[2].alpha_m  # the obstacle binds
    _assert_same_samples(p3.sample(0.5), fresh3.sample(0.5))
    # a different node order (fewer nodes: the vehicle passed node 1) renumbers corners
    p4 = _smooth(nodes2[1:], [ob, ob2], reuse=p3)
    fresh4 = _smooth(nodes2[1:], [ob, ob2])
    _assert_same_corners(p4, fresh4)
    _assert_same_samples(p4.sample(0.5), fresh4.sample(0.5))


def test_smoothing_memo_is_ignored_for_other_boundaries_and_allocations():
    p1 = _smooth(NODES)
    other = sm.smooth_path(NODES, boundary_points_m=REFLEX[:2], allocation="half", reuse=p1)
    fresh = sm.smooth_path(NODES, boundary_points_m=REFLEX[:2], allocation="half")
    _assert_same_corners(other, fresh)
    assert not any(a.q0_m is b.q0_m for a, b in zip(other.corners, p1.corners, strict=True))
    reuse_alloc = sm.smooth_path(NODES, boundary_points_m=REFLEX, allocation="reuse", reuse=p1)
    _assert_same_corners(reuse_alloc, sm.smooth_path(NODES, boundary_points_m=REFLEX))


def test_curve_sampling_does_not_depend_on_the_batch():
    rng = np.random.default_rng(3)
    q = rng.uniform(-10, 10, (6, 3, 2))
    q[4] = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]  # straight, uniform: quadrature branch
    q[5] = [[0.0, 0.0], [5.0, 0.0], [0.0, 0.05]]  # hairpin
    total = bezier.arc_length(q[:, 0], q[:, 1], q[:, 2], np.ones(6))
    s = total[:, None] * np.linspace(0.0, 1.0, 9)[None, :]
    together = bezier.parameter_at_length(q[:, None, 0], q[:, None, 1], q[:, None, 2], s)
    for i in range(6):
        alone = bezier.parameter_at_length(q[i, 0], q[i, 1], q[i, 2], s[i])
        np.testing.assert_array_equal(alone, together[i])
        back = bezier.arc_length(q[i, 0], q[i, 1], q[i, 2], alone)
        assert back == pytest.approx(s[i], abs=1e-9)


# --------------------------------------------------------------------------- stages, cells


ROUTE = Route(
    waypoints_m=[[0, 0], [60, 0], [100, 40], [100, 100], [160, 130]], widths_m=[16, 12, 16, 12]
)


def test_locate_is_point_wise():
    rc = decompose_route(ROUTE)
    rng = np.random.default_rng(5)
    n = 240
    inside = rc.point(rng.integers(0, rc.n_cells, n), rng.uniform(0, 1, n), rng.uniform(0, 1, n))
    pts = np.vstack([inside, rng.uniform([-5, -10], [165, 135], (60, 2)), ROUTE.waypoints_m])
    k, t, z = rc.locate(pts)
    assert (k >= 0).sum() > n
    for i in range(0, pts.shape[0], 7):
        ki, ti, zi = rc.locate(pts[i : i + 1])
        assert ki[0] == k[i]
        np.testing.assert_array_equal([ti[0], zi[0]], [t[i], z[i]])


def test_stages_are_reused_where_no_obstacle_changed_and_equal_fresh_ones():
    rc = decompose_route(ROUTE)
    obstacles = [Circle((30.0, 2.0), 1.5), Circle((100.0, 70.0), 2.0)]
    first = build_stages(rc, start_xy=(0, 0), start_heading_rad=0.0, obstacles=obstacles)
    # one more obstacle just past the corner at waypoint 3 (100, 40): its centre is in
    # leg 3's straight cell (a stage of its own), its body reaches the corner's edges
    more = [*obstacles, Circle((104.0, 41.8), 1.5)]
    again = build_stages(rc, start_xy=(0, 0), start_heading_rad=0.0, obstacles=more)
    fresh = build_stages(
        decompose_route(ROUTE), start_xy=(0, 0), start_heading_rad=0.0, obstacles=more
    )
    assert again.ok and fresh.ok
    assert again.keys == fresh.keys
    for a, b in zip(again.stages, fresh.stages, strict=True):
        np.testing.assert_array_equal(a.points_m, b.points_m)
        np.testing.assert_array_equal(a.gate_tau, b.gate_tau)
        np.testing.assert_array_equal(a.gate_zeta, b.gate_zeta)
    old = {s.key: s for s in first.stages}
    reused = [s for s in again.stages if old.get(s.key) is s]
    kinds = {s.kind for s in reused}
    assert StageKind.OBSTACLE in kinds and StageKind.CORNER in kinds
    # the corner stage next to the new obstacle was laid out again
    corner3 = next(s for s in again.stages if s.kind is StageKind.CORNER and s.k == 3)
    assert old.get(corner3.key) is not corner3
