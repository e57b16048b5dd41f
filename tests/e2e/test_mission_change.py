"""A ground station uploads a new mission while the rover drives: replanned onto within 1 s.

Lockstep on paper-fig13 at speed. The ground station (another endpoint of the
simulator) uploads the same route with other corridor widths (16 m -> 12 m); the
autopilot announces the new ``MISSION_CURRENT.mission_id``, the companion downloads the
mission and replans from the pose it is at. Measured: simulated time from the upload's
``MISSION_ACK`` at the ground station to the companion's first decision on a plan of the
new route. Meanwhile it drives the old route (with its obstacles avoided: no collision),
and afterwards only the new one.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from companion.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS, LockstepRig, scenario_mission  # noqa: E402

SCENARIO = load_scenario(SCENARIOS / "paper-fig13.toml")
NEW_WIDTHS_M = (12.0, 12.0, 12.0)


def replan_latency(rig: LockstepRig, at_s: float, items) -> tuple[float, float, int]:
    """Upload ``items`` at ``at_s``; (ack time, first decision on the new route, new id)."""
    app, sim = rig.app, rig.sim
    rig.run(at_s, until=lambda: sim.t_s >= at_s)
    old_id = app.route.mission_id
    ack = rig.upload_mission(items)
    assert ack.type == 0  # MAV_MISSION_ACCEPTED
    t_ack = sim.t_s
    new_id = sim.report()["mission_id"]
    assert new_id != old_id
    n = len(rig.decisions)

    def on_new_plan() -> bool:
        if len(rig.decisions) == n:
            return False
        _, d, _ = rig.decisions[-1]
        route = app.route
        return route is not None and route.mission_id == new_id and d.replanned
        # the decision of that step drives the plan made on the new route

    assert rig.run(5.0, until=on_new_plan), app.last_decision
    return t_ack, rig.decisions[-1][0], new_id


@pytest.mark.parametrize("at_s", [8.0, 17.0], ids=["first-obstacle", "second-corner"])
def test_a_new_mission_is_replanned_onto_within_a_second(at_s):
    rig = LockstepRig(SCENARIO)
    t_ack, t_new, new_id = replan_latency(
        rig, at_s, scenario_mission(SCENARIO, widths_m=NEW_WIDTHS_M)
    )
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
