"""A person switches the mode mid-run: the companion hands back at once and does not take over again.

The issue: "A mode change to HOLD or MANUAL mid-run stops the companion's
setpoints within one control period; re-entering GUIDED resumes." The world
is the in-process simulator (the autopilot), the companion runs on a pipe to
it and a ground station on another endpoint sends the mode change, once as
``SET_MODE`` and once as ``MAV_CMD_DO_SET_MODE`` (the two ways ground
stations do it). What the autopilot received from component 191 is read off
the simulator's end of the companion's pipe (:class:`TapTransport`).
"""

import sys
from pathlib import Path

import pytest

from companion.link.client import RoverMode
from companion.mission.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS, LockstepRig, M  # noqa: E402

SCENARIO = SCENARIOS / "paper-fig20-static.toml"
SETPOINT = "SET_POSITION_TARGET_LOCAL_NED"
COMPANION = 191


def _engage_commands(rig, after_s: float) -> list:
    """Arm or mode commands the companion sent to the autopilot after ``after_s``."""
    return [
        r
        for r in rig.tap.of("COMMAND_LONG", src_component=COMPANION, after_s=after_s)
        if int(r.msg.command) in (M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_COMPONENT_ARM_DISARM)
    ]


@pytest.mark.parametrize(
    ("mode", "via"),
    [(RoverMode.HOLD, "SET_MODE"), (RoverMode.MANUAL, "DO_SET_MODE")],
    ids=["HOLD-by-SET_MODE", "MANUAL-by-DO_SET_MODE"],
)
def test_mode_change_stops_setpoints_within_one_period_and_guided_resumes(mode, via):
    rig = LockstepRig(load_scenario(SCENARIO))
    sim, app, tap = rig.sim, rig.app, rig.tap
    period = rig.control_period_s  # 1 / 20 Hz

    # the companion (engage=True) arms, takes GUIDED and gets going
    assert rig.run(30.0, until=lambda: app.engaged and sim.truth.speed_m_s > 6.0), (
        f"never under way: {app.last_decision}"
    )
    assert len(tap.of(SETPOINT, src_component=COMPANION)) > 20
    t_switch = sim.t_s

    # a person switches the mode at the ground station
    rig.gcs_set_mode(mode, via=via)
    assert rig.run(1.0, until=lambda: sim.mode == mode), f"the simulator refused {via}"
    t_sim = sim.t_s  # the autopilot is in the new mode from here
    assert rig.run(1.0, until=lambda: app.link.mode == mode)
    t_known = sim.t_s  # the companion's first step that saw the heartbeat
    assert not app.engaged
    assert t_known - t_sim <= period + 1e-9  # it learns at its next control step
    sent_at_known = app.link.counters["sent_" + SETPOINT]

    rig.run(6.0)  # 10 m/s at 3 m/s^2 stops in 3.3 s (+ the speed lag)
    # at most one control period's worth reached the autopilot after it changed mode:
    # one setpoint at 20 Hz, sent before the companion's step saw the heartbeat
    assert len(tap.of(SETPOINT, src_component=COMPANION, after_s=t_sim - 1e-9)) <= 1
    assert tap.of(SETPOINT, src_component=COMPANION, after_s=t_known) == []
    assert app.link.counters["sent_" + SETPOINT] == sent_at_known
    # the vehicle stopped, and stays stopped
    assert abs(sim.truth.speed_m_s) < 0.01
    stopped_at = (sim.truth.x_m, sim.truth.y_m)
    rig.run(2.0)
    assert (sim.truth.x_m, sim.truth.y_m) == pytest.approx(stopped_at, abs=1e-3)
    # the companion was started with engage=True, and yet it did not take control back
    # (8 s is 4 of its 2-s engage retry periods)
    assert sim.mode == mode and sim.armed
    assert _engage_commands(rig, after_s=t_switch) == []
    assert not app.engaged and not sim.reached_goal

    # the person hands back: GUIDED again
    t_back = sim.t_s
    rig.gcs_set_mode(RoverMode.GUIDED, via=via)
    assert rig.run(1.0, until=lambda: app.engaged)
    t_engaged = sim.t_s
    assert t_engaged - t_back <= 2 * period + 1e-9
    rig.run(1.0)
    resumed = tap.of(SETPOINT, src_component=COMPANION, after_s=t_engaged - 1e-9)
    assert len(resumed) >= 19  # a setpoint every 0.05 s again: 20 in 1 s
    assert sim.truth.speed_m_s > 1.0  # and the vehicle moves again
    assert _engage_commands(rig, after_s=t_switch) == []  # a person did it, not the companion

    rig.run(rig.scenario.time_limit_s - sim.t_s, until=lambda: sim.reached_goal)
    report = sim.report()
    assert report["reached_goal"], app.last_decision
    assert report["collisions"] == 0
    assert report["max_corridor_excursion_m"] <= 0.3
    assert report["guided_timeouts"] == 0  # setpoints never paused while the companion drove
