"""The companion restarted mid-mission (killed, started again without ``--engage``).

Lockstep, two :class:`~companion.app.Companion` objects in sequence on one simulator
(:func:`_e2e_helpers.lockstep_restart`): the first (``engage=True``, as ``companion run
--engage``) drives paper-fig13 with the mission a ground station uploaded as plain
waypoints (no corridor items: 10 m corridors, ``mission.default_width_m``); at 10 s, at
10 m/s, it is gone (as after SIGKILL: it sends nothing more). The autopilot holds its
last setpoint for its 3 s guided timeout, then stops; the rover coasts off the route's
shrunk corridor. A second companion (``engage=False``) starts on the same link while the
autopilot is still armed in GUIDED: it downloads the mission, replans from where the
rover is (an escape lead-in when it is outside the shrunk corridor), and drives to the
goal. The real-time version, with real processes, MAVProxy and ``kill -9``:
``test_realtime_restart.py``.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.mission.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import AT_SPEED, SCENARIOS, M, lockstep_restart, scenario_mission  # noqa: E402

FIG13 = load_scenario(SCENARIOS / "paper-fig13.toml")
# the simulator judges the corridor the companion plans in: plain waypoints = 10 m
SCENARIO = dataclasses.replace(
    FIG13, mission=dataclasses.replace(FIG13.mission, widths_m=(10.0, 10.0, 10.0))
)
KILL_S = 10.0
COMPANION = 191


def _route_left_m(xy, waypoints: np.ndarray) -> float:
    """Length of the route from the point of it nearest ``xy`` to the goal, m."""
    xy = np.asarray(xy, float)
    best = (np.inf, 0.0)
    legs = np.diff(waypoints, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    for i, (a, d, n) in enumerate(zip(waypoints[:-1], legs, lengths, strict=True)):
        t = float(np.clip(np.dot(xy - a, d) / (n * n), 0.0, 1.0))
        dist = float(np.hypot(*(a + t * d - xy)))
        if dist < best[0]:
            best = (dist, (1.0 - t) * n + float(lengths[i + 1 :].sum()))
    return best[1]


@pytest.mark.parametrize("dead_s", [1.0, 5.0], ids=["coasting", "stopped-by-autopilot"])
def test_a_restarted_companion_drives_on_from_where_the_rover_is(dead_s):
    r = lockstep_restart(
        SCENARIO,
        scenario_mission(FIG13, plain=True),
        kill_s=KILL_S,
        dead_s=dead_s,
        config=AT_SPEED,
    )
    rig, sim, app = r.rig, r.rig.sim, r.rig.app
    assert r.first.route.widths_m.tolist() == [10.0, 10.0, 10.0]  # the plain mission
    at_kill = [row[4] for row in sim.trace.rows if abs(row[0] - r.killed_s) < 0.02]
    assert at_kill and min(at_kill) > 9.0  # killed at speed
    report = sim.report()
    assert report["reached_goal"], app.last_decision
    assert report["collisions"] == 0, report["collision_events"]
    print(
        f"dead {dead_s:g} s: moving {r.moving_s - r.restarted_s:.2f} s after the restart, "
        f"goal at {report['goal_time_s']:.1f} s"
    )
    assert r.moving_s is not None and r.moving_s - r.restarted_s <= 3.0
    # it drove by itself: the new companion never armed or switched mode
    engage = [
        m
        for m in rig.tap.of("COMMAND_LONG", src_component=COMPANION)
        if int(m.msg.command) in (M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_COMPONENT_ARM_DISARM)
    ]
    assert engage == []
    # the first plan starts at the rover and leads on to the goal, not back to waypoint 1
    _, first = app.static_backend.plans[0]
    wps = np.asarray(SCENARIO.mission.waypoints_m, float)
    left = _route_left_m(first.trajectory.xy_m[0], wps)
    assert left < _route_left_m(r.at_kill_xy_m, wps)  # from beyond where the first one was
    assert first.trajectory.length_m < left + 40.0  # a lead-in and a detour, no return
