"""Supervisor: failsafes stop the vehicle with a reason; replanning follows the world."""

import dataclasses
import math

import numpy as np
import pytest

from companion.control.progress import ProgressParams
from companion.control.pure_pursuit import PurePursuitParams
from companion.estimate.obstacles import TrackedObstacle
from companion.estimate.pose import PoseEstimate
from companion.mission.scenario import VehicleSpec
from companion.plan.params import PlannerParams
from companion.supervisor import (
    AvoidanceMode,
    MissionRoute,
    StaticPlannerBackend,
    Supervisor,
    SupervisorParams,
    WorldView,
)

ROUTE = MissionRoute(
    waypoints_m=np.array([[0.0, 0.0], [80.0, 0.0], [80.0, 60.0]]), widths_m=np.array([12.0, 12.0])
)


def estimate(x=0.0, y=0.0, heading=0.0, speed=0.0, t=1.0, sigma=0.1, age=0.05, init=True):
    return PoseEstimate(
        t_s=t,
        x_m=x,
        y_m=y,
        heading_rad=heading,
        speed_m_s=speed,
        yaw_rate_rad_s=0.0,
        cov=np.eye(5) * sigma**2,
        position_sigma_m=sigma,
        heading_sigma_rad=0.01,
        position_age_s=age,
        initialized=init,
        rejected_updates=0,
        stale_updates=0,
        relocations=0,
    )


def obstacle(x, y, r, track_id=1, moving=False):
    return TrackedObstacle(
        track_id=track_id,
        center_m=(x, y),
        radius_m=r,
        velocity_m_s=(0.0, 0.0),
        is_moving=moving,
        first_seen_s=0.0,
        last_seen_s=1.0,
        n_hits=5,
        center_sigma_m=0.1,
        radius_sigma_m=0.1,
    )


class Boom:
    name = "boom"

    def set_route(self, route):
        pass

    def wants_control(self, view):
        return True

    def step(self, view):
        raise RuntimeError("numerical trouble")


def make(avoidance=AvoidanceMode.STATIC, extra=()):
    backend = StaticPlannerBackend(
        vehicle=VehicleSpec(),
        planner=PlannerParams(),
        pursuit=PurePursuitParams(),
        progress=ProgressParams(),
        params=SupervisorParams(),
        avoidance=avoidance,
    )
    sup = Supervisor([*extra, backend], SupervisorParams())
    return sup, backend


def test_no_mission_and_no_estimate_stop_without_alarm():
    sup, _ = make()
    d = sup.step(WorldView(t_s=0.0, estimate=estimate()))
    assert (d.speed_m_s, d.stop_reason, d.alarm) == (0.0, "no mission", False)
    sup.set_route(ROUTE)
    d = sup.step(WorldView(t_s=0.0, estimate=estimate(init=False)))
    assert d.speed_m_s == 0.0 and "waiting" in d.stop_reason and not d.alarm


@pytest.mark.parametrize(("sigma", "age"), [(3.0, 0.05), (0.1, 4.0)])
def test_untrustworthy_estimate_stops_with_alarm(sigma, age):
    sup, _ = make()
    sup.set_route(ROUTE)
    d = sup.step(WorldView(t_s=1.0, estimate=estimate(sigma=sigma, age=age)))
    assert d.speed_m_s == 0.0 and d.alarm and "not trustworthy" in d.stop_reason


def test_drives_the_plan_and_stops_at_the_goal():
    sup, backend = make()
    sup.set_route(ROUTE)
    d = sup.step(WorldView(t_s=1.0, estimate=estimate()))
    assert d.stop_reason is None and d.replanned and d.plan_version == 1
    assert 0.0 <= d.speed_m_s <= 10.0
    d = sup.step(WorldView(t_s=1.05, estimate=estimate(x=1.0, speed=1.0)))
    assert d.stop_reason is None and not d.replanned  # nothing changed: keep the path
    d = sup.step(WorldView(t_s=30.0, estimate=estimate(x=80.0, y=59.5, heading=math.pi / 2)))
    assert d.done and d.speed_m_s == 0.0 and d.stop_reason == "goal reached"


def test_a_blocking_obstacle_triggers_a_replan_a_clear_one_does_not():
    sup, backend = make()
    sup.set_route(ROUTE)
    sup.step(WorldView(t_s=1.0, estimate=estimate()))
    path = backend.result.trajectory
    # an obstacle well off the path: keep tracking (paper Sec. 2.4)
    side = sup.step(
        WorldView(t_s=1.1, estimate=estimate(x=1.0), obstacles=(obstacle(40.0, -5.0, 0.5),))
    )
    assert not side.replanned and backend.plan_version == 1
    # one on the path, 30 m ahead: replan around it
    k = int(np.searchsorted(path.s_m, 30.0))
    ox, oy = float(path.x_m[k]), float(path.y_m[k])
    d = sup.step(
        WorldView(
            t_s=1.2,
            estimate=estimate(x=2.0),
            obstacles=(obstacle(40.0, -5.0, 0.5), obstacle(ox, oy, 1.0, track_id=2)),
        )
    )
    assert d.replanned and backend.plan_version == 2 and backend.replans == 1
    new = backend.result.trajectory
    gap = np.hypot(new.x_m - ox, new.y_m - oy).min()
    assert gap > 1.0 + 1.0  # radius + half the vehicle width (2 m / 2)


def test_no_feasible_path_stops_says_why_and_retries_as_the_world_changes():
    sup, backend = make()
    sup.set_route(ROUTE)
    wall = (obstacle(40.0, 0.0, 6.5),)  # fills the 12 m corridor
    d = sup.step(WorldView(t_s=1.0, estimate=estimate(), obstacles=wall))
    assert d.speed_m_s == 0.0 and d.alarm and d.stop_reason.startswith("no feasible path")
    assert "obstacle" in d.stop_reason
    # same world, soon after: no new attempt (retry period), still stopped
    d = sup.step(WorldView(t_s=1.1, estimate=estimate(), obstacles=wall))
    assert d.speed_m_s == 0.0 and d.alarm
    # the obstacle is gone from the map: the next attempt succeeds at once
    d = sup.step(WorldView(t_s=1.2, estimate=estimate(), obstacles=()))
    assert d.stop_reason is None and d.replanned


def test_straying_off_the_path_replans_from_the_current_pose():
    sup, backend = make()
    sup.set_route(ROUTE)
    sup.step(WorldView(t_s=1.0, estimate=estimate()))
    sup.step(WorldView(t_s=2.0, estimate=estimate(x=10.0, y=0.0, speed=3.0)))
    d = sup.step(WorldView(t_s=2.1, estimate=estimate(x=11.0, y=3.5, speed=3.0)))
    assert d.replanned and backend.plan_version == 2
    start = backend.result.trajectory
    assert (start.x_m[0], start.y_m[0]) == pytest.approx((11.0, 3.5))


def test_a_hand_back_replans_from_the_current_state_even_when_the_old_path_is_blocked():
    # A manoeuvre drove the rover 4 m right of its old path (the centre line), and a post
    # now blocks that path 10 m ahead, right of it. A new plan from here passes the post
    # on its other side, at 3 m/s. Not handed back, such a switch of sides is refused while
    # the old path can still be stopped on; handed back, the old path is where the rover
    # was, not where it is: the plan from the current state is taken (it was refused,
    # and the rover drove back to the old path, when the old path was also blocked)
    sup, backend = make()
    sup.set_route(ROUTE)
    sup.step(WorldView(t_s=1.0, estimate=estimate()))
    old = backend.result.trajectory
    assert np.abs(old.y_m[old.x_m < 40.0]).max() < 0.5  # down the centre line
    post = (obstacle(30.0, -0.8, 1.0),)  # 0.8 m < 1 m + half the width (1 m): blocks it
    backend.request_replan("handed back by the velocity-obstacle manoeuvre")
    here = estimate(x=20.0, y=-4.0, speed=3.0)
    d = sup.step(WorldView(t_s=2.0, estimate=here, obstacles=post))
    assert d.replanned and backend.plan_version == 2
    assert backend.counters["undrivable_plans"] == 0
    new = backend.result.trajectory
    assert (new.x_m[0], new.y_m[0]) == pytest.approx((20.0, -4.0))
    k = int(np.argmin(np.abs(new.x_m - 30.0)))
    assert new.y_m[k] < -0.8 - 1.0 - 1.0  # below the post: the side switched


def test_without_a_hand_back_a_switch_of_sides_at_speed_is_refused():
    # the same step without the hand-back: the old path is kept while it can be stopped on
    sup, backend = make()
    sup.set_route(ROUTE)
    sup.step(WorldView(t_s=1.0, estimate=estimate()))
    post = (obstacle(30.0, -0.8, 1.0),)
    here = estimate(x=20.0, y=-4.0, speed=3.0)
    d = sup.step(WorldView(t_s=2.0, estimate=here, obstacles=post))
    assert not d.replanned and backend.plan_version == 1
    assert backend.counters["undrivable_plans"] == 1


def uncertain_post(x, y, r, sigma):
    """A static track of radius ``r`` whose radius estimate has the 1-sigma ``sigma``, m."""
    return (dataclasses.replace(obstacle(x, y, r), radius_sigma_m=sigma),)


def first_step(obstacles, route=ROUTE, *, x=82.0, y=8.0, heading=math.pi / 2):
    """The supervisor's first step on ``route``, at rest (default: 8 m up ROUTE's second
    leg, facing along it) with ``obstacles`` in the map: (sup, backend, decision)."""
    sup, backend = make()
    sup.set_route(route)
    d = sup.step(
        WorldView(t_s=1.0, estimate=estimate(x=x, y=y, heading=heading), obstacles=obstacles)
    )
    return sup, backend, d


def test_a_corridor_closed_only_by_uncertainty_is_planned_round_the_estimate_held_short():
    # The CI failure of the real-time restart test: the rover at rest 8 m up the second
    # leg, a post 27 m ahead seen at the edge of the sector by few rays (radius 1.6 m,
    # sigma 2.4 m). Grown by one sigma (obstacle_sigma_factor 1) and the body (1.25 m)
    # it spans x = 80 -+ (1.6 + 2.4 + 1.25) = 74.75 .. 85.25 m, over the shrunk corridor
    # (75.25 .. 84.75 m): no plan, and at rest the post is never seen better. Planned
    # round the estimate (80 -+ 2.85 m), the rover moves, held short of the grown circle.
    post = uncertain_post(80.0, 35.0, 1.6, 2.4)
    sup, backend, d = first_step(post)
    assert d.replanned and d.stop_reason is None, d
    assert backend.counters["bare_radius_plans"] == 1
    assert "blocked" in d.warning and "radius uncertainty" in d.warning
    traj = backend.result.trajectory
    gap = np.hypot(traj.x_m - 80.0, traj.y_m - 35.0)
    assert gap.min() >= 1.6 + 1.25 - 0.05  # round the bare estimate grown by the body
    # a vehicle that follows its commands exactly, along the path, set off at 1 m/s (the
    # profile's speed at rest is 0); the post never refits
    t, s, v = 1.0, 0.0, 1.0
    for _ in range(400):
        t += 0.05
        x, y = np.interp(s, traj.s_m, traj.x_m), np.interp(s, traj.s_m, traj.y_m)
        k = min(int(np.searchsorted(traj.s_m, s)), traj.s_m.size - 2)
        hd = math.atan2(traj.y_m[k + 1] - traj.y_m[k], traj.x_m[k + 1] - traj.x_m[k])
        est = estimate(x=x, y=y, heading=hd, speed=v, t=t)
        d = sup.step(WorldView(t_s=t, estimate=est, obstacles=post))
        v = d.speed_m_s
        s += v * 0.05
    assert backend.counters["bare_radius_plans"] == 1  # planned once, not every step
    assert v == 0.0 and y > 8.0 + 10.0  # it moved up the leg, and came to rest
    # short of the grown circle: 1.6 + 2.4 + the body and margin less the replan
    # tolerance (1.25 - 0.3), as for any obstacle not known free
    assert math.hypot(x - 80.0, y - 35.0) >= 1.6 + 2.4 + 0.95 - 0.01


def test_the_restarted_companion_of_the_ci_failure_plans_from_outside_the_corridor():
    # the geometry of the failing run: paper-fig13 as plain waypoints (10 m corridors),
    # the rover at rest 1.9 m beyond the second leg's edge facing compass 50 deg, the
    # post at (78.5, 41.5) m reported r 1.58 +- 2.16 m (grown: 3.74 + 1.25 = 4.99 m)
    route = MissionRoute(
        waypoints_m=np.array([[0.0, 0.0], [80.0, 0.0], [80.0, 80.0], [160.0, 80.0]]),
        widths_m=np.array([10.0, 10.0, 10.0]),
    )
    post = uncertain_post(78.5, 41.5, 1.58, 2.16)
    _, backend, d = first_step(post, route, x=86.9, y=7.2, heading=math.radians(40.0))
    assert d.replanned and backend.counters["bare_radius_plans"] == 1
    assert "outside the corridor" in d.warning and "radius uncertainty" in d.warning
    assert backend.result.lead_in_m > 0.0  # back into the shrunk corridor first


def test_with_a_path_the_uncertainty_growth_still_blocks_a_replan():
    # the same post, seen after a first plan: the failed replan keeps the path, and its
    # stop holds the vehicle short of the grown circle (no plan round the bare estimate)
    sup, backend, d = first_step(())
    assert d.replanned
    here = estimate(x=82.0, y=8.0, heading=math.pi / 2, t=1.1)
    d = sup.step(WorldView(t_s=1.1, estimate=here, obstacles=uncertain_post(80.0, 35.0, 1.6, 2.4)))
    assert not d.replanned and backend.plan_version == 1
    assert backend.counters["failed_replans"] == 1 and backend.counters["bare_radius_plans"] == 0
    assert "no feasible path" in (d.stop_reason or d.warning)


def test_a_corridor_closed_by_the_estimate_itself_is_still_no_feasible_path():
    _, backend, d = first_step(uncertain_post(80.0, 35.0, 4.5, 1.0))
    assert d.speed_m_s == 0.0 and d.stop_reason.startswith("no feasible path")
    assert backend.counters["bare_radius_plans"] == 0


def test_avoidance_none_never_replans_for_obstacles():
    sup, backend = make(AvoidanceMode.NONE)
    sup.set_route(ROUTE)
    sup.step(WorldView(t_s=1.0, estimate=estimate()))
    path = backend.result.trajectory
    k = int(np.searchsorted(path.s_m, 30.0))
    d = sup.step(
        WorldView(
            t_s=1.1,
            estimate=estimate(x=1.0),
            obstacles=(obstacle(float(path.x_m[k]), float(path.y_m[k]), 1.0),),
        )
    )
    assert not d.replanned and backend.plan_version == 1


def test_a_failing_backend_stops_the_vehicle():
    sup, _ = make(extra=(Boom(),))
    sup.set_route(ROUTE)
    d = sup.step(WorldView(t_s=1.0, estimate=estimate()))
    assert d.speed_m_s == 0.0 and d.alarm
    assert d.stop_reason == "boom failed: RuntimeError: numerical trouble"
