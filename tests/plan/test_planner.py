"""The planner facade: plan_path, replan_path with reuse, path_blocked, refusals."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from companion.mission.scenario import load_scenario
from companion.plan.clearance import SegmentChecker
from companion.plan.params import PlannerParams
from companion.plan.planner import (
    PlanRequest,
    _verify,
    blocking_obstacles,
    path_blocked,
    plan_path,
    replan_path,
)
from companion.plan.types import Circle, Limits, PlanStatus, Pose, Trajectory

ROOT = Path(__file__).resolve().parents[2]
LIMITS = Limits(max_speed_m_s=10.0, max_tangential_accel_m_s2=3.0, max_radial_accel_m_s2=5.0)


def _request(name: str, *, obstacles=None, **kw) -> PlanRequest:
    sc = load_scenario(ROOT / "configs" / "scenarios" / f"{name}.toml")
    wp = np.asarray(sc.mission.waypoints_m, float)
    if obstacles is None:
        obstacles = tuple(Circle(tuple(o.position_at(0.0)), o.radius_m) for o in sc.obstacles)
    return PlanRequest(
        waypoints_m=wp,
        widths_m=np.asarray(sc.mission.widths_m, float),
        start=Pose(float(wp[0, 0]), float(wp[0, 1]), sc.mission.start_heading_enu_rad, 0.0),
        obstacles=tuple(obstacles),
        vehicle_width_m=sc.vehicle.width_m,
        limits=LIMITS,
        **kw,
    )


def _pose_along(result, fraction: float) -> Pose:
    t = result.trajectory
    k = int(np.searchsorted(t.s_m, fraction * t.length_m))
    return Pose(float(t.x_m[k]), float(t.y_m[k]), float(t.heading_rad[k]), float(t.speed_m_s[k]))


def test_plan_is_ok_and_consistent():
    req = _request("paper-fig20-static")
    res = plan_path(req)
    assert res.status is PlanStatus.OK, res.reason
    t = res.trajectory
    assert np.diff(t.s_m).max() <= req.params.sample_spacing_m + 1e-9
    np.testing.assert_allclose(t.xy_m[0], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(t.xy_m[-1], [300.0, 90.0], atol=1e-9)
    np.testing.assert_allclose(res.primitive_path_m[0], [0.0, 0.0])
    np.testing.assert_allclose(res.primitive_path_m[-1], [300.0, 90.0])
    assert t.speed_m_s.max() <= LIMITS.max_speed_m_s + 1e-9
    assert np.all(t.speed_m_s**2 * np.abs(t.curvature_1_m) <= LIMITS.max_radial_accel_m_s2 + 1e-6)
    assert len(res.gate_indices) == len(res.stages) == res.primitive_path_m.shape[0]
    # the cost parts add up to the DP optimum
    assert sum(res.cost_terms) == pytest.approx(res.cost, rel=1e-9)
    assert res.stages_recomputed == len(res.stages) - 1
    # start heading east: the first piece of the path leaves along +x
    assert abs(t.heading_rad[1]) < 0.05


def test_replan_with_reuse_equals_a_fresh_plan_and_recomputes_less():
    """Paper Fig. 13: obstacles found one by one; replan from the current pose."""
    sc = load_scenario(ROOT / "configs" / "scenarios" / "paper-fig13.toml")
    found = [Circle(tuple(o.center_m), o.radius_m) for o in sc.obstacles]
    req = _request("paper-fig13", obstacles=())
    res = plan_path(req)
    assert res.ok
    known: list[Circle] = []
    fewer = []
    for fraction, ob in zip((0.1, 0.3, 0.55), found, strict=True):
        known.append(ob)
        pose = _pose_along(res, fraction)
        req2 = dataclasses.replace(req, start=pose, obstacles=tuple(known))
        reused = replan_path(res, req2)
        fresh = plan_path(req2)
        assert reused.ok and fresh.ok, (reused.reason, fresh.reason)
        assert reused.stage_keys == fresh.stage_keys
        assert reused.gate_indices == fresh.gate_indices
        np.testing.assert_array_equal(reused.primitive_path_m, fresh.primitive_path_m)
        assert reused.cost == pytest.approx(fresh.cost, rel=1e-12)
        assert reused.trajectory.length_m == pytest.approx(fresh.trajectory.length_m, rel=1e-12)
        assert reused.stages_recomputed <= fresh.stages_recomputed
        assert reused.segment_pairs_recomputed <= fresh.segment_pairs_recomputed
        fewer.append(reused.stages_recomputed < fresh.stages_recomputed)
        res = reused
    # the first obstacles lie behind the last corners: their tables are reused
    assert fewer[0] and fewer[1]
    # the path now clears all three obstacles
    assert not path_blocked(res, found)


def test_replan_with_a_far_obstacle_reuses_tables_ahead():
    req = _request("long-route-50", obstacles=())
    res = plan_path(req)
    assert res.ok
    # an obstacle right on the path near the start: the tables of the far end are reused
    t = res.trajectory
    k = int(np.searchsorted(t.s_m, 60.0))
    ob = Circle((float(t.x_m[k]), float(t.y_m[k])), 1.0)
    assert path_blocked(res, [ob])
    req2 = dataclasses.replace(req, start=_pose_along(res, 0.01), obstacles=(ob,))
    reused = replan_path(res, req2)
    fresh = plan_path(req2)
    assert reused.ok and reused.gate_indices == fresh.gate_indices
    assert reused.stages_recomputed <= 6 < fresh.stages_recomputed
    assert not path_blocked(reused, [ob])


def test_replan_falls_back_to_fresh_when_the_route_changes():
    req = _request("paper-fig8")
    res = plan_path(req)
    other = dataclasses.replace(req, widths_m=np.asarray(req.widths_m) + 1.0)
    res2 = replan_path(res, other)
    assert res2.ok
    assert res2.stages_recomputed == len(res2.stages) - 1


def test_path_blocked_sees_obstacles_on_the_path_only_ahead():
    res = plan_path(_request("paper-fig8"))
    t = res.trajectory
    k = int(np.searchsorted(t.s_m, 100.0))
    on = Circle((float(t.x_m[k]), float(t.y_m[k])), 0.3)
    # half the 2 m vehicle + 0.25 m margin = 1.25 m grown: 2 m beside the path is clear
    normal = np.array([-np.sin(t.heading_rad[k]), np.cos(t.heading_rad[k])])
    beside = Circle(tuple(t.xy_m[k] + (0.3 + 1.25 + 0.45) * normal), 0.3)
    grazing = Circle(tuple(t.xy_m[k] + (0.3 + 1.25 - 0.05) * normal), 0.3)
    assert path_blocked(res, [on])
    assert not path_blocked(res, [beside])
    assert path_blocked(res, [grazing])
    assert blocking_obstacles(res, [beside, on, grazing]) == (1, 2)
    # behind the vehicle it no longer matters
    assert not path_blocked(res, [on], from_s_m=120.0)
    assert not path_blocked(res, [])


def test_blocked_corridor_is_infeasible_with_a_reason():
    req = _request("paper-fig8", obstacles=(Circle((30.0, 0.0), 9.0),))
    res = plan_path(req)
    assert res.status is PlanStatus.INFEASIBLE
    assert "obstacle" in res.reason and "(30.0" in res.reason.replace("(30.00", "(30.0")
    assert res.trajectory.s_m.size == 0 and res.primitive_path_m.shape == (0, 2)


def test_two_obstacles_closing_the_corridor_together():
    """Each leaves a gap to one wall, but together (staggered) they close the leg."""
    # leg 1 of fig8 is 20 m wide, shrunk to 17.5 m: |y| <= 8.75; grown radius = r + 1.25
    obstacles = (Circle((30.0, 4.0), 5.0), Circle((31.0, -4.0), 5.0))
    res = plan_path(_request("paper-fig8", obstacles=obstacles))
    assert res.status is PlanStatus.INFEASIBLE
    assert "blocked" in res.reason or "obstacle" in res.reason


def test_start_outside_the_corridor_or_in_an_obstacle():
    """Refused: a start outside S with escaping off, a body overlapping an obstacle.
    (Escapes from such starts: tests/plan/test_escape.py.)"""
    req = _request("paper-fig8")
    no_escape = dataclasses.replace(req.params, escape_max_m=0.0)
    res = plan_path(dataclasses.replace(req, start=Pose(30.0, 9.5, 0.0, 0.0), params=no_escape))
    assert res.status is PlanStatus.INFEASIBLE and "outside the corridor" in res.reason
    assert plan_path(dataclasses.replace(req, start=Pose(30.0, 9.5, 0.0, 0.0))).ok
    # the start (0, 0) is 0.5 m from the centre: the body (half width 1 m) overlaps it
    req2 = dataclasses.replace(req, obstacles=(Circle((0.5, 0.0), 1.0),))
    res2 = plan_path(req2)
    assert res2.status is PlanStatus.INFEASIBLE and "overlaps obstacle 1" in res2.reason
    res2b = plan_path(dataclasses.replace(req2, params=no_escape))
    assert res2b.status is PlanStatus.INFEASIBLE and "inside obstacle 1" in res2b.reason
    res3 = plan_path(dataclasses.replace(req, start=Pose(float("nan"), 0.0, 0.0, 0.0)))
    assert res3.status is PlanStatus.INFEASIBLE and "finite" in res3.reason


def test_default_start_is_the_first_waypoint_along_the_first_leg():
    req = dataclasses.replace(_request("paper-fig20-static"), start=None)
    pose = req.start_pose
    assert (pose.x_m, pose.y_m, pose.heading_rad, pose.speed_m_s) == (0.0, 0.0, 0.0, 0.0)
    assert plan_path(req).ok


def test_verify_refuses_a_path_leaving_the_corridor():
    """The last line of defence: an unsafe sampled path is never OK."""
    res = plan_path(_request("paper-fig8"))
    checker = res.checker
    t = res.trajectory
    assert _verify(checker, t) is None
    # cut the first corner: straight from the start to a point on the second leg
    x = np.linspace(0.0, 100.0, 400)
    y = np.linspace(0.0, 40.0, 400) * 0 + np.where(x < 60, 0.0, 0.0)
    y = 0.4 * x  # through (60, 24): outside leg 1 (|y| <= 8.75) and leg 2's corridor
    bad = Trajectory(
        s_m=np.concatenate([[0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))]),
        x_m=x,
        y_m=y,
        heading_rad=np.zeros_like(x),
        curvature_1_m=np.zeros_like(x),
        speed_m_s=np.ones_like(x),
        t_s=np.arange(x.size, dtype=float),
    )
    assert "leaves the corridor" in _verify(checker, bad)
    obstacle_checker = SegmentChecker(res.cells, [Circle((50.0, 0.0), 2.0)])
    straight = Trajectory(
        s_m=np.linspace(0, 59, 200),
        x_m=np.linspace(0, 59, 200),
        y_m=np.zeros(200),
        heading_rad=np.zeros(200),
        curvature_1_m=np.zeros(200),
        speed_m_s=np.ones(200),
        t_s=np.arange(200, dtype=float),
    )
    assert "obstacle" in _verify(obstacle_checker, straight)


def test_params_change_the_gates():
    coarse = PlannerParams(edges_per_cell=1, max_gates_per_edge=3)
    res = plan_path(_request("paper-fig8", params=coarse))
    assert res.ok
    inner = [s.size for s in res.stages[1:-1] if str(s.kind) == "corner"]
    assert inner and max(inner) <= 3


def test_replan_after_an_obstacle_goes_away_equals_a_fresh_plan():
    req = _request("paper-fig20-static")
    res = plan_path(req)
    pose = _pose_along(res, 0.2)
    assert pose.speed_m_s > 1.0
    fewer = dataclasses.replace(req, start=pose, obstacles=req.obstacles[:1])
    reused = replan_path(res, fewer)
    fresh = plan_path(fewer)
    assert reused.ok and reused.gate_indices == fresh.gate_indices
    assert reused.cost == pytest.approx(fresh.cost, rel=1e-12)
    # the new trajectory starts where the vehicle is, at its speed
    np.testing.assert_allclose(reused.trajectory.xy_m[0], [pose.x_m, pose.y_m], atol=1e-9)
    assert reused.trajectory.speed_m_s[0] == pytest.approx(pose.speed_m_s)


def test_a_start_just_outside_the_shrunk_corridor_is_moved_onto_it():
    """Position noise near the edge: within params.start_snap_m the start is snapped."""
    req = _request("paper-fig8")
    # leg 1 is 20 m wide: shrunk by 2 m + 2 x 0.25 m, |y| <= 8.75; start 0.2 m beyond
    res = plan_path(dataclasses.replace(req, start=Pose(30.0, 8.95, 0.0, 3.0)))
    assert res.ok, res.reason
    assert res.notes and "start moved 0.20 m" in res.notes[0]
    x0, y0 = res.trajectory.xy_m[0]
    assert x0 == pytest.approx(30.0, abs=1e-6) and 8.7 < y0 < 8.75
    off = dataclasses.replace(req.params, start_snap_m=0.0, escape_max_m=0.0)
    res2 = plan_path(dataclasses.replace(req, start=Pose(30.0, 8.95, 0.0, 3.0), params=off))
    assert res2.status is PlanStatus.INFEASIBLE and "outside the corridor" in res2.reason
    # without the snap, the same start is escaped from: a lead-in from (30, 8.95)
    lead = dataclasses.replace(req.params, start_snap_m=0.0)
    res3 = plan_path(dataclasses.replace(req, start=Pose(30.0, 8.95, 0.0, 3.0), params=lead))
    assert res3.ok and res3.lead_in_m > 0.0 and "planning back in" in res3.notes[0]
    np.testing.assert_allclose(res3.trajectory.xy_m[0], [30.0, 8.95], atol=1e-9)


def test_goal_heading_adds_a_stage_and_the_path_arrives_along_it():
    req = _request("paper-fig20-static", goal_heading_rad=0.0)  # arrive heading east
    res = plan_path(req)
    assert res.ok, res.reason
    assert str(res.stages[-2].kind) == "goal_heading"
    t = res.trajectory
    # the last piece of the path runs east into the goal
    assert abs(t.heading_rad[-2]) < 0.02
    plain = plan_path(_request("paper-fig20-static"))
    assert len(res.stages) == len(plain.stages) + 1
