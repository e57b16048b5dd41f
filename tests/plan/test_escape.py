"""Escape: a start in an obstacle's grown margin or outside the shrunk corridor is planned
from a free point reached by a drivable lead-in, not refused (companion.plan.escape).

Route: paper Fig. 8, leg 1 from (0, 0) to (60, 0), 20 m wide; the vehicle is 2 m wide,
so with the 0.25 m margin obstacles grow by 1 + 0.25 = 1.25 m and the shrunk corridor S
on leg 1 is |y| <= 10 - 1.25 = 8.75 m.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from companion.control.pure_pursuit import PathTracker
from companion.mission.scenario import load_scenario
from companion.plan.escape import lead_ins
from companion.plan.planner import (
    PlanRequest,
    _verify,
    path_blocked,
    plan_path,
    replan_path,
)
from companion.plan.trajectory import build_trajectory
from companion.plan.types import Circle, Limits, PlanStatus, Pose, Trajectory

ROOT = Path(__file__).resolve().parents[2]
LIMITS = Limits(max_speed_m_s=10.0, max_tangential_accel_m_s2=3.0, max_radial_accel_m_s2=5.0)
HALF_M = 1.0  # half the vehicle width
GROW_M = 1.25  # half the width + the 0.25 m margin
EDGE_M = 8.75  # |y| of S's edge on leg 1: 20 / 2 - 1.25
OBSTACLE = Circle((40.0, 0.0), 1.0)  # grown to 2.25 m; the bare body keeps 2.0 m
TRAJ_FIELDS = ("s_m", "x_m", "y_m", "heading_rad", "curvature_1_m", "speed_m_s", "t_s")


def _request(start: Pose, obstacles=(), **params) -> PlanRequest:
    sc = load_scenario(ROOT / "configs" / "scenarios" / "paper-fig8.toml")
    req = PlanRequest(
        waypoints_m=np.asarray(sc.mission.waypoints_m, float),
        widths_m=np.asarray(sc.mission.widths_m, float),
        start=start,
        obstacles=tuple(obstacles),
        vehicle_width_m=sc.vehicle.width_m,
        limits=LIMITS,
    )
    assert req.grow_m == GROW_M
    if params:
        req = dataclasses.replace(req, params=dataclasses.replace(req.params, **params))
    return req


def _lead_and_rest(res):
    """(lead-in samples, the trajectory from the free point q on)."""
    t = res.trajectory
    k = int(np.searchsorted(t.s_m, res.lead_in_m - 1e-9))  # the sample at q
    assert t.s_m[k] == pytest.approx(res.lead_in_m, abs=1e-9)
    rest = Trajectory(**{f: getattr(t, f)[k:] for f in TRAJ_FIELDS})
    return k, rest


def _check_escape(res, start: Pose):
    """What every escape plan must satisfy."""
    assert res.ok, res.reason
    t, p = res.trajectory, res.request.params
    assert res.lead_in_m > 0.0
    # it starts at the vehicle, along its heading, and runs to the goal
    np.testing.assert_allclose(t.xy_m[0], [start.x_m, start.y_m], atol=1e-9)
    assert t.heading_rad[0] == pytest.approx(start.heading_rad, abs=1e-9)
    np.testing.assert_allclose(t.xy_m[-1], res.request.waypoints_m[-1], atol=1e-9)
    assert np.diff(t.s_m).max() <= p.sample_spacing_m + 1e-9
    k, rest = _lead_and_rest(res)
    # the lead-in and the join at q are driven at escape speed at most
    assert t.speed_m_s[: k + 1].max() <= p.escape_speed_m_s + 1e-12
    # the DP and the smoothing start at q, where the lead-in ends
    np.testing.assert_allclose(res.primitive_path_m[0], t.xy_m[k], atol=1e-12)
    # no kink at q: the path from q leaves along the lead-in's last heading
    dh = np.angle(np.exp(1j * np.diff(t.heading_rad[max(k - 1, 0) : k + 2])))
    assert np.abs(dh).max() < 0.3  # rad between samples 0.5 m apart: a 2 m turn is 0.25
    # the part from q is a plan like any other: inside S, clear of the grown obstacles
    assert _verify(res.checker, rest) is None
    assert bool(res.checker.in_region(rest.xy_m).all())
    # the lead-in keeps the bare body clear
    for o in res.request.obstacles:
        d = np.hypot(t.x_m[: k + 1] - o.center_m[0], t.y_m[: k + 1] - o.center_m[1])
        assert d.min() > o.radius_m + HALF_M
    assert len(res.notes) == 1
    return k


# --------------------------------------------------------------------------- margin


def test_start_inside_an_obstacles_grown_margin_drives_out_straight_ahead():
    # abeam of the obstacle, 2.05 m from its centre: 2.25 - 2.05 = 0.2 m inside the
    # margin, the bare body clear by 2.05 - 2.0 = 0.05 m; heading east, at rest
    start = Pose(40.0, 2.05, 0.0, 0.0)
    res = plan_path(_request(start, [OBSTACLE]))
    k = _check_escape(res, start)
    assert "0.20 m inside the grown margin of obstacle 1" in res.notes[0]
    assert "planning out from" in res.notes[0] and "<= 2 m/s" in res.notes[0]
    # straight on (going on does not close in; a turn away would swing the tail in):
    # the chord out of the grown disc is sqrt(2.25^2 - 2.05^2) = 0.927 m; the search
    # steps 0.05 m (first free sample at 0.95 m) and ends 0.05 m further in: 1.00 m
    assert res.lead_in_m == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(res.trajectory.xy_m[k], [41.0, 2.05], atol=1e-9)
    assert "turning" not in res.notes[0]
    # out of the margin within 2 s: from rest at 3 m/s^2 the profile covers the
    # 0.927 m in sqrt(2 x 0.927 / 3) = 0.79 s
    t = res.trajectory
    d = np.hypot(t.x_m - 40.0, t.y_m)
    out = int(np.flatnonzero(d >= 2.25)[0])
    assert t.t_s[out] < 2.0
    # the bare body never comes closer than the start's 0.05 m
    assert d.min() >= 2.05 - 1e-9


def test_margin_escape_turns_away_when_going_on_would_close_in():
    # 2.05 m from the centre (0.2 m inside the margin), heading east in both cases.
    # Past the obstacle (it lies behind-right, at 60 deg from +x around it): going on
    # opens the gap -> straight on
    a = math.radians(60.0)
    past = Pose(40.0 + 2.05 * math.cos(a), 2.05 * math.sin(a), 0.0, 0.0)
    res = plan_path(_request(past, [OBSTACLE]))
    _check_escape(res, past)
    assert "turning" not in res.notes[0]
    # Not quite past it (at 100 deg: it lies 10 deg ahead of abeam, right): going on
    # passes at 2.05 sin(80 deg) = 2.019 m, 0.019 m from the bare body, closing in by
    # 0.031 m; a left turn at 2 m keeps 4.034 - 2 = 2.034 m (the obstacle is
    # sqrt(0.356^2 + 4.019^2) = 4.034 m from the turn's centre) -> turn left
    a = math.radians(100.0)
    near = Pose(40.0 + 2.05 * math.cos(a), 2.05 * math.sin(a), 0.0, 0.0)
    res2 = plan_path(_request(near, [OBSTACLE]))
    _check_escape(res2, near)
    assert "turning 10 deg left" in res2.notes[0]  # the least turn that gets out


def test_body_overlapping_an_obstacle_is_a_stop():
    # 1.9 m from the centre: less than 1 + 1 = 2 m, the body touches the obstacle
    res = plan_path(_request(Pose(40.0, 1.9, 0.0, 0.0), [OBSTACLE]))
    assert res.status is PlanStatus.INFEASIBLE
    assert "overlaps obstacle 1" in res.reason and "stopped" in res.reason
    assert res.trajectory.s_m.size == 0


def test_no_drivable_way_out_is_a_stop():
    # heading straight at the obstacle, 0.05 m from its body: every forward lead-in
    # (turns of radius 2 m) runs into it; a forward-only vehicle cannot get out
    res = plan_path(_request(Pose(40.0 - 2.05, 0.0, 0.0, 0.0), [OBSTACLE]))
    assert res.status is PlanStatus.INFEASIBLE
    assert "inside obstacle 1" in res.reason and "no way out" in res.reason


def test_escape_off_refuses_as_before():
    res = plan_path(_request(Pose(40.0, 2.05, 0.0, 0.0), [OBSTACLE], escape_max_m=0.0))
    assert res.status is PlanStatus.INFEASIBLE and "inside obstacle 1" in res.reason
    assert "no way out" not in res.reason


# --------------------------------------------------------------------------- corridor


@pytest.mark.parametrize("outside_m", [1.0, 3.0, 6.0])
def test_start_outside_the_shrunk_corridor_plans_back_in(outside_m):
    # 6 m outside S is 8.75 + 6 = 14.75 m from the centre line: 4.75 m beyond the edge
    start = Pose(30.0, EDGE_M + outside_m, 0.0, 0.0)
    res = plan_path(_request(start))
    k = _check_escape(res, start)
    assert f"start {outside_m:.1f} m outside the corridor shrunk" in res.notes[0]
    assert "planning back in from" in res.notes[0]
    assert ("beyond the corridor's edge" in res.notes[0]) == (outside_m > GROW_M)
    # q is just inside S (the search steps 0.05 m along the lead-in, then 0.05 m more)
    q = res.trajectory.xy_m[k]
    assert EDGE_M - 0.15 < q[1] <= EDGE_M
    # a lead-in at least as long as the way in, and not much more: the turn at radius
    # 2 m towards the corridor and the straight in
    assert outside_m < res.lead_in_m < outside_m + 2.0 * math.pi
    assert "turning" in res.notes[0] and "right" in res.notes[0]


def test_start_far_beyond_the_corridor_needs_a_lead_in_within_escape_max():
    start = Pose(30.0, EDGE_M + 6.0, 0.0, 0.0)
    res = plan_path(_request(start, escape_max_m=5.0))  # the way in is > 6 m
    assert res.status is PlanStatus.INFEASIBLE
    assert "outside the corridor" in res.reason and "no way out" in res.reason


def test_heading_away_from_the_corridor_turns_round_first():
    start = Pose(30.0, EDGE_M + 3.0, math.pi / 2, 1.0)  # heading north, away
    res = plan_path(_request(start))
    _check_escape(res, start)
    assert "turning" in res.notes[0]
    # a turn of more than 90 deg at radius 2 m: over pi m of arc, plus the way back
    assert res.lead_in_m > math.pi + 3.0


def test_a_start_faster_than_the_escape_speed_is_slowed_down():
    start = Pose(30.0, EDGE_M + 3.0, 0.0, 6.0)
    res = plan_path(_request(start))
    k = _check_escape(res, start)
    assert res.trajectory.speed_m_s[0] == pytest.approx(2.0)  # escape_speed_m_s
    assert res.trajectory.speed_m_s[k + 10 :].max() > 2.0  # free again from q on


# --------------------------------------------------------------------------- unchanged


def test_free_starts_are_planned_exactly_as_before():
    """A free start takes no lead-in and the trajectory is the smoothed path's, as built
    before escapes existed (build_trajectory on the smoothed path), to the bit."""
    for start, obstacles in (
        (Pose(0.0, 0.0, 0.0, 0.0), ()),
        (Pose(20.0, 3.0, 0.1, 4.0), (OBSTACLE,)),
        (Pose(40.0, 2.3, 0.0, 0.0), (OBSTACLE,)),  # 0.05 m outside the grown margin
    ):
        req = _request(start, obstacles)
        res = plan_path(req)
        assert res.ok and res.lead_in_m == 0.0 and res.notes == ()
        before = build_trajectory(
            res.smoothed,
            LIMITS,
            v0_m_s=start.speed_m_s,
            vf_m_s=0.0,
            spacing_m=req.params.sample_spacing_m,
        )
        for f in TRAJ_FIELDS:
            np.testing.assert_array_equal(getattr(res.trajectory, f), getattr(before, f))
        np.testing.assert_array_equal(res.primitive_path_m[0], [start.x_m, start.y_m])


def test_replans_from_and_to_escapes_equal_fresh_plans():
    start = Pose(30.0, EDGE_M + 3.0, 0.0, 0.0)
    first = plan_path(_request(start, [OBSTACLE]))
    assert first.ok and first.lead_in_m > 0.0
    # on the lead-in still: another escape, reusing the first
    t = first.trajectory
    k = int(np.searchsorted(t.s_m, 0.5 * first.lead_in_m))
    mid = Pose(float(t.x_m[k]), float(t.y_m[k]), float(t.heading_rad[k]), float(t.speed_m_s[k]))
    for pose in (mid, Pose(45.0, 0.0, 0.0, 5.0)):  # ... and a free pose later on
        req = _request(pose, [OBSTACLE])
        reused, fresh = replan_path(first, req), plan_path(req)
        assert reused.ok and fresh.ok
        assert reused.stages_recomputed < len(reused.stages)  # tables were reused
        assert reused.lead_in_m == fresh.lead_in_m and reused.notes == fresh.notes
        for f in TRAJ_FIELDS:
            np.testing.assert_array_equal(
                getattr(reused.trajectory, f), getattr(fresh.trajectory, f)
            )
    assert plan_path(_request(mid, [OBSTACLE])).lead_in_m > 0.0


def test_the_escaped_obstacle_does_not_block_its_own_lead_in():
    start = Pose(40.0, 2.05, 0.0, 0.0)
    res = plan_path(_request(start, [OBSTACLE]))
    assert res.ok
    # the lead-in runs inside the grown margin (0.2 m) but clear of the bare body
    assert not path_blocked(res, [OBSTACLE])
    # an obstacle on the lead-in itself does block it
    assert path_blocked(res, [OBSTACLE, Circle((40.5, 3.5), 0.5)])


# --------------------------------------------------------------------------- tracking


@pytest.mark.parametrize(
    "start",
    [Pose(40.0, 2.05, 0.0, 0.3), Pose(30.0, EDGE_M + 6.0, 0.0, 0.3)],
    ids=["margin", "outside-6m"],
)
def test_pure_pursuit_follows_the_lead_in_from_its_start(start):
    """The tracker finds the vehicle at s = 0 on the lead-in and drives it in: an ideal
    unicycle (speed and yaw rate as commanded) stepped at 20 Hz. (It starts rolling at
    0.3 m/s: from exact rest with an exact estimate the tracker asks for the profile's
    speed at s = 0, which is 0.)"""
    res = plan_path(_request(start, [OBSTACLE]))
    assert res.ok and res.lead_in_m > 0.0
    tracker = PathTracker(res.trajectory)
    x, y, h, v = start.x_m, start.y_m, start.heading_rad, start.speed_m_s
    cmd = tracker.step(x, y, h, v)
    assert cmd.s_m == 0.0 and cmd.cross_track_m == 0.0
    dt, worst, leave = 0.05, 0.0, None
    for i in range(int(20.0 / dt)):
        cmd = tracker.step(x, y, h, v)
        if cmd.arrived:
            break
        if cmd.s_m + v * tracker.params.speed_lead_time_s <= res.lead_in_m:
            # the tracker reads the profile this far ahead (the autopilot's lag)
            assert cmd.speed_m_s <= res.request.params.escape_speed_m_s + 1e-9
        # the vehicle follows the speed command at 3 m/s^2 at most
        v = min(cmd.speed_m_s, v + 3.0 * dt) if cmd.speed_m_s > v else cmd.speed_m_s
        h += cmd.yaw_rate_rad_s * dt
        x, y = x + v * math.cos(h) * dt, y + v * math.sin(h) * dt
        worst = max(worst, abs(cmd.cross_track_m))
        gap = math.hypot(x - 40.0, y) - 1.0 - HALF_M
        assert gap > 0.0  # the bare body never touches the obstacle
        if leave is None and gap >= 0.25 and abs(y) <= EDGE_M:
            leave = (i + 1) * dt  # in the free region: out of the margin, inside S
    assert leave is not None and leave < (2.0 if start.y_m < EDGE_M else 10.0)
    assert worst < 0.5


# --------------------------------------------------------------------------- lead-ins


def test_lead_ins_are_ranked_by_closing_then_cost():
    """Abeam of an obstacle (radius 1, bare 2 m, grown 2.25 m), 2.05 m from its centre."""
    c = np.array([[0.0, 0.0, 1.0]])

    def free(pts):
        return np.hypot(pts[:, 0], pts[:, 1]) > 2.25

    common = dict(
        is_free=free,
        circles_m=c,
        half_width_m=1.0,
        margin_m=0.25,
        radius_m=2.0,
        max_length_m=30.0,
        spacing_m=0.5,
    )
    leads = lead_ins(np.array([0.0, 2.05]), 0.0, **common)
    best = leads[0]
    # straight on: the gap never drops below the start's 0.05 m (closing 0), and it
    # is cheaper than the left turn out (0.61 m of arc, counted twice)
    assert best.turn_rad == 0.0 and best.closing_m == 0.0
    assert best.length_m == pytest.approx(1.0)  # see the margin test above
    assert best.min_gap_m == pytest.approx(0.05, abs=1e-9)
    assert all(f.min_gap_m > 0.0 for f in leads)
    # the ranking: those within 0.01 m of the least closing first, cheapest first; then
    # the others by their closing (turns right, into the obstacle, close in)
    n_good = sum(f.closing_m <= best.closing_m + 0.01 for f in leads)
    assert [f.closing_m <= best.closing_m + 0.01 for f in leads] == [True] * n_good + [False] * (
        len(leads) - n_good
    )
    assert [f.cost_m for f in leads[:n_good]] == sorted(f.cost_m for f in leads[:n_good])
    assert [f.closing_m for f in leads[n_good:]] == sorted(f.closing_m for f in leads[n_good:])
    assert any(f.turn_rad < 0.0 for f in leads[n_good:])
    # 10 deg short of abeam (obstacle ahead-right): going on closes in to
    # 2.05 sin(80 deg) - 2 = 0.019 m; the left turn keeps |(0.356, -4.019)| - 2 - 2
    # = 0.035 m (the obstacle from the turn's centre, less its radius and the body's)
    a = math.radians(100.0)
    near = lead_ins(np.array([2.05 * math.cos(a), 2.05 * math.sin(a)]), 0.0, **common)
    assert near[0].turn_rad > 0.0 and near[0].min_gap_m == pytest.approx(0.035, abs=1e-3)
    straight = [f for f in near if f.turn_rad == 0.0]
    assert straight and straight[0].min_gap_m == pytest.approx(0.019, abs=1e-3)
    assert near.index(straight[0]) > 0
    # head-on at 0.05 m: no lead-in at all
    assert lead_ins(np.array([-2.05, 0.0]), 0.0, **common) == []
