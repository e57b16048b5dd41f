"""A ground station uploads a new mission while the rover drives: replanned onto within 1 s.

Lockstep on paper-fig13 at speed. The ground station (another endpoint of the
simulator) uploads the same route with other corridor widths (16 m -> 12 m); the
autopilot announces the new ``MISSION_CURRENT.mission_id``, the companion downloads the
mission and replans from the pose it is at. Measured
(:func:`_e2e_helpers.mission_change_latency`): simulated time from the upload's
``MISSION_ACK`` at the ground station to the companion's first decision on a plan of the
new route. Meanwhile it drives the old route (with its obstacles avoided: no collision),
and afterwards only the new one.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.mission.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import (  # noqa: E402
    SCENARIOS,
    LockstepRig,
    mission_change_latency,
    scenario_mission,
)

SCENARIO = load_scenario(SCENARIOS / "paper-fig13.toml")
NEW_WIDTHS_M = (12.0, 12.0, 12.0)


@pytest.mark.parametrize("at_s", [8.0, 17.0], ids=["first-obstacle", "second-corner"])
def test_a_new_mission_is_replanned_onto_within_a_second(at_s):
    rig = LockstepRig(SCENARIO)
    items = scenario_mission(SCENARIO, widths_m=NEW_WIDTHS_M)
    t_ack, t_new, new_id = mission_change_latency(rig, at_s, items)
    latency = t_new - t_ack
    print(f"upload at {at_s:g} s: replanned onto mission {new_id} {latency:.2f} s after the ACK")
    assert 0.0 <= latency <= 1.0
    app = rig.app
    assert app.route.widths_m.tolist() == pytest.approx(list(NEW_WIDTHS_M))
    plan = app.static_backend.result
    assert plan is not None and plan.ok
    # the plan starts where the vehicle was, not back at the first waypoint
    truth = rig.sim.truth
    start = plan.trajectory.xy_m[0]
    assert np.hypot(start[0] - truth.x_m, start[1] - truth.y_m) < 2.0
    rig.run(SCENARIO.time_limit_s - rig.sim.t_s, until=lambda: rig.sim.reached_goal)
    report = rig.sim.report()
    assert report["reached_goal"], app.last_decision
    assert report["collisions"] == 0, report["collision_events"]
    assert report["mission_id"] == new_id and app.route.mission_id == new_id


def test_a_new_route_away_from_the_rover_is_joined_without_a_collision():
    """The new first leg runs 20 m off where the rover drives past the first obstacle.

    The first plan from 10 m/s finds no way out (it brakes, steering the clearest arc),
    the next one, slower, leads back in; the rover then drives the new route to the goal.
    """
    wps = ((0.0, 0.0), (60.0, 40.0), (80.0, 80.0), (160.0, 80.0))
    other = dataclasses.replace(SCENARIO.mission, waypoints_m=wps)
    items = scenario_mission(dataclasses.replace(SCENARIO, mission=other))
    rig = LockstepRig(SCENARIO)
    t_ack, t_new, new_id = mission_change_latency(rig, 8.0, items)
    print(f"a plan on the diverging route {t_new - t_ack:.2f} s after the ACK")
    assert t_new - t_ack <= 2.0  # the first try (0.34 s) is a stop, the retry 1 s later plans
    rig.run(SCENARIO.time_limit_s - rig.sim.t_s, until=lambda: rig.sim.reached_goal)
    report = rig.sim.report()
    assert report["reached_goal"], rig.app.last_decision
    assert report["collisions"] == 0, report["collision_events"]
    assert report["mission_id"] == new_id == rig.app.route.mission_id
