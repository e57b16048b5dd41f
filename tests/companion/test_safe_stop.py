"""Never stop into an obstacle: a failed replan keeps a clear path, a stop brakes steering.

The supervisor's static backend is driven step by step with hand-made estimates;
the planner is made to fail where a test needs it (its replans return
INFEASIBLE), as a planner bug or an impossible refit would in the field.
"""

import dataclasses
import math

import numpy as np
import pytest

from companion.control.braking import stopping_distance_m
from companion.plan.planner import _infeasible
from companion.supervisor import AvoidanceMode, MissionRoute, SupervisorParams, WorldView

from .test_supervisor import ROUTE, estimate, make, obstacle


def fail_replans(backend):
    """Every plan after the current one fails (as a refused smoothing would)."""

    def failing(view, circles):
        return _infeasible(backend.result.request, "injected planner failure")

    backend._plan = failing


def started():
    """The supervisor and its static backend, on ROUTE, after a first step at rest (t = 1 s)."""
    sup, backend = make()
    sup.set_route(ROUTE)
    sup.step(WorldView(t_s=1.0, estimate=estimate()))
    return sup, backend


def test_a_failed_replan_keeps_a_path_that_is_still_clear():
    sup, backend = started()
    tracker = backend.tracker
    fail_replans(backend)
    # 2 m off the path: a replan is asked for, and fails
    d = sup.step(WorldView(t_s=1.1, estimate=estimate(x=10.0, y=2.0, speed=5.0)))
    assert backend.tracker is tracker  # the path is kept
    assert d.stop_reason is None and d.speed_m_s > 4.0  # and driven: nothing blocks it
    assert "injected planner failure" in d.warning and "keeping the current path" in d.warning
    assert backend.counters["failed_replans"] == 1
    # it keeps retrying (retry period 1 s)
    sup.step(WorldView(t_s=2.2, estimate=estimate(x=15.0, y=2.0, speed=5.0)))
    assert backend.counters["failed_replans"] == 2


def test_a_kept_path_is_driven_at_a_speed_that_stops_before_the_block():
    sup, backend = started()
    fail_replans(backend)
    # an obstacle on the path 40 m ahead of a vehicle at x = 10 m doing 10 m/s
    wall = (obstacle(50.0, 0.0, 1.0),)
    v = 10.0
    speeds = []
    t, x = 1.0, 10.0
    for _ in range(200):
        t += 0.05
        d = sup.step(WorldView(t_s=t, estimate=estimate(x=x, speed=v, t=t), obstacles=wall))
        speeds.append(d.speed_m_s)
        v = d.speed_m_s  # a vehicle that follows its command exactly
        x += v * 0.05
    # it came to rest short of the obstacle grown by the body and margin, less the replan
    # tolerance: 50 - (1 + 1 + 0.25 - 0.3) = 48.05, found at the next path sample (0.5 m
    # apart), less the stop margin 1 and the nose 0.5 (3 m long, 2 m wide)
    assert speeds[-1] == 0.0
    assert 44.0 < x <= 48.05 + 0.5 - 1.5
    assert "injected planner failure" in d.stop_reason and d.alarm


def test_a_stop_for_no_feasible_path_never_speeds_up_until_a_plan_is_adopted():
    # Replans fail while the vehicle drives its kept path, clear at first; then an
    # obstacle 16 m ahead caps it and a stop begins. Another backend drives a step
    # (as the velocity-obstacle manoeuvre does), and the obstacle leaves the map (the
    # path is no longer capped): while no plan is adopted, the speed only goes down.
    sup, backend = started()
    plan = backend._plan
    fail_replans(backend)
    t, x, v = 1.0, 10.0, 10.0

    def drive(obstacles=()):
        nonlocal t, x, v
        t += 0.05
        d = sup.step(WorldView(t_s=t, estimate=estimate(x=x, speed=v, t=t), obstacles=obstacles))
        v = d.speed_m_s  # a vehicle that follows its command exactly
        x += v * 0.05
        return d

    for _ in range(20):
        d = drive()
    assert d.stop_reason is None and v > 6.0  # the kept path is driven while clear
    wall = (obstacle(x + 16.0, 0.0, 1.0),)
    speeds = [v]
    for k in range(20):
        if k == 8:
            t += 0.05
            backend.note_command(t, v)  # another backend drove this step
            continue
        d = drive(wall if k < 8 else ())
        speeds.append(d.speed_m_s)
        assert "injected planner failure" in d.stop_reason and d.alarm
    assert speeds[-1] < speeds[0] - 1.0  # it brakes
    assert all(b <= a + 1e-9 for a, b in zip(speeds, speeds[1:], strict=False)), speeds
    # a plan adopted (at the next retry, 1 s after the last) ends the stop: the speed
    # rises again
    backend._plan = plan
    for _ in range(40):
        d = drive()
    assert d.stop_reason is None and backend.plan_version == 2 and v > speeds[-1] + 0.5


def test_a_stop_on_a_curve_keeps_steering_along_the_path():
    sup, backend = started()
    traj = backend.result.trajectory
    k = int(np.argmax(np.abs(traj.curvature_1_m)))  # in the corner at (80, 0)
    x, y, h = float(traj.x_m[k]), float(traj.y_m[k]), float(traj.heading_rad[k])
    v = float(traj.speed_m_s[k])
    view = WorldView(t_s=5.0, estimate=estimate(x=x, y=y, heading=h, speed=v, t=5.0))
    backend.tracker.step(x, y, h, v)  # progress up to the corner
    d = backend.brake(view, "test stop")
    assert d.stop_reason == "test stop" and d.alarm
    # it brakes: the vehicle's speed less at_max x tau (3 x 0.3), not a step to zero
    assert d.speed_m_s == pytest.approx(max(0.0, v - 3.0 * 0.3))
    # and keeps turning with the corner, the way pure pursuit would
    assert abs(d.yaw_rate_rad_s) > 0.1
    assert math.copysign(1.0, d.yaw_rate_rad_s) == math.copysign(1.0, traj.curvature_1_m[k])


def test_an_untrustworthy_estimate_brakes_along_the_path():
    sup, backend = started()
    d = sup.step(WorldView(t_s=1.1, estimate=estimate(x=20.0, speed=8.0, t=1.1, sigma=3.0)))
    assert d.alarm and "not trustworthy" in d.stop_reason
    assert 0.0 < d.speed_m_s < 8.0  # braking, from speed
    d = sup.step(WorldView(t_s=1.2, estimate=estimate(x=21.0, speed=0.1, t=1.2, sigma=3.0)))
    assert (d.speed_m_s, d.yaw_rate_rad_s) == (0.0, 0.0)  # at rest: a plain stop


def test_with_no_usable_path_the_clearest_braking_arc_is_taken():
    sup, backend = started()
    fail_replans(backend)
    # 9 m/s, an obstacle 8 m ahead on the path, a little to its left: no stopping before
    # it (stopping takes 9^2 / 6 + 9 x 0.3 = 16.2 m); the arc that turns right clears it
    obs = (obstacle(28.0, 0.8, 1.0),)
    v = 9.0
    assert stopping_distance_m(v, 3.0, 0.3) > 8.0
    d = sup.step(WorldView(t_s=1.1, estimate=estimate(x=20.0, speed=v, t=1.1), obstacles=obs))
    assert d.alarm and d.stop_reason is not None
    assert d.yaw_rate_rad_s < -0.1  # turns right, away from the obstacle
    assert d.speed_m_s < v
    assert backend.counters["braking_arc_steps"] >= 1
    assert backend.counters["stops_while_moving"] == 1


def test_obstacles_are_planned_with_their_radius_uncertainty():
    sup, backend = make()
    sup.set_route(ROUTE)
    o = dataclasses.replace(obstacle(40.0, 5.0, 1.0), radius_sigma_m=0.4)
    sup.step(WorldView(t_s=1.0, estimate=estimate(), obstacles=(o,)))
    (c,) = backend._seen_circles
    assert c.radius_m == pytest.approx(1.0 + 1.0 * 0.4)  # radius + factor 1 x sigma
    sup2, backend2 = make()
    backend2.params = SupervisorParams(obstacle_sigma_factor=2.0)
    sup2.set_route(ROUTE)
    sup2.step(WorldView(t_s=1.0, estimate=estimate(), obstacles=(o,)))
    assert backend2._seen_circles[0].radius_m == pytest.approx(1.0 + 2.0 * 0.4)


def test_a_refit_that_blocks_the_path_is_counted():
    sup, backend = make()
    sup.set_route(ROUTE)
    small = obstacle(40.0, 3.5, 0.5, track_id=7)
    sup.step(WorldView(t_s=1.0, estimate=estimate(), obstacles=(small,)))
    assert backend.counters["refit_blocks"] == 0
    grown = obstacle(40.0, 3.5, 6.0, track_id=7)  # the same track, seen wider
    sup.step(WorldView(t_s=1.1, estimate=estimate(x=1.0), obstacles=(grown,)))
    assert backend.counters["refit_blocks"] == 1
    new = obstacle(60.0, 0.0, 1.0, track_id=8)  # a new track on the path is no refit
    sup.step(WorldView(t_s=1.2, estimate=estimate(x=2.0), obstacles=(grown, new)))
    assert backend.counters["refit_blocks"] == 1


def test_avoidance_none_ignores_the_horizon():
    sup, backend = make(AvoidanceMode.NONE)
    route = MissionRoute(waypoints_m=ROUTE.waypoints_m, widths_m=ROUTE.widths_m)
    sup.set_route(route)
    sup.step(WorldView(t_s=1.0, estimate=estimate()))
    d = sup.step(WorldView(t_s=1.1, estimate=estimate(x=10.0, speed=5.0)))
    assert d.stop_reason is None and d.speed_m_s > 0.0


def test_refits_are_remembered_for_the_current_path_only():
    # the same track grows onto each new path in turn: one refit per path, and the
    # memory of what was counted holds only the current path's (it does not grow)
    sup, backend = make()
    sup.set_route(ROUTE)
    t, counts, held = 1.0, [], []
    sizes = [(3.5, 0.5), (3.5, 6.0), (-8.0, 0.5), (-8.0, 9.0), (9.0, 0.5), (9.0, 10.0)]
    sizes += [(3.5, 0.5), (3.5, 6.0)]
    for y, r in sizes:
        o = obstacle(40.0, y, r, track_id=7)
        for _ in range(2):
            sup.step(WorldView(t_s=t, estimate=estimate(x=1.0, t=t), obstacles=(o,)))
            t += 1.1
        counts.append(backend.counters["refit_blocks"])
        held.append(set(backend._refits_counted))
        assert all(v == backend.plan_version for v, _ in backend._refits_counted)
    assert counts == [0, 1, 1, 2, 2, 3, 3, 4]  # as when every path's were kept
    assert backend.plan_version == 4 and held[-1] == {(4, 7)}
    assert max(len(h) for h in held) == 1
