"""The link failsafe: the autopilot's heartbeat lost for longer than ``link.autopilot_timeout_s``.

Lockstep on paper-fig13 at the rover's 10 m/s top speed: the simulator's companion
endpoint goes silent from t = 8 s (``SimOptions.link_outages_s``: it hears nothing and
sends nothing; the ground station's link stays up). The companion stops sending
setpoints once the heartbeat has been silent for 2 s and says so in the log; the
autopilot holds the last setpoint for its 3 s guided timeout, then stops by itself.
When the link returns the companion sends again only once the autopilot is armed and
in GUIDED, a fix received after the return has been used, and the mission held is the
autopilot's (a new one uploaded meanwhile downloaded first), then drives to the goal.
"""

from __future__ import annotations

import logging
import re
import sys
from pathlib import Path

import pytest

from companion.config import Config
from companion.link.client import RoverMode
from companion.mission.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS, LockstepRig, scenario_mission  # noqa: E402

SCENARIO = load_scenario(SCENARIOS / "paper-fig13.toml")
OUT_START_S = 8.0
OUT_S = 8.0
TIMEOUT_S = Config().link.autopilot_timeout_s  # 2 s
SENT = "sent_SET_POSITION_TARGET_LOCAL_NED"


class Watch:
    """Per control step: time, setpoints sent so far, the truth's speed, the route's mission."""

    def __init__(self, rig: LockstepRig):
        self.rig = rig
        self.rows: list[tuple[float, int, float, int | None]] = []

    def __call__(self) -> bool:
        rig = self.rig
        if rig.sim.steps % rig.control_steps == 0:
            route = rig.app.route
            self.rows.append(
                (
                    rig.sim.t_s,
                    rig.app.link.counters[SENT],
                    rig.sim.truth.speed_m_s,
                    None if route is None else route.mission_id,
                )
            )
        return rig.sim.reached_goal

    def sent_at(self) -> list[float]:
        """The control steps at which a setpoint went out."""
        return [b[0] for a, b in zip(self.rows, self.rows[1:], strict=False) if b[1] > a[1]]


def _rig() -> tuple[LockstepRig, Watch]:
    rig = LockstepRig(SCENARIO, sim_options={"link_outages_s": ((OUT_START_S, OUT_S),)})
    return rig, Watch(rig)


def _check_loss(rig: LockstepRig, watch: Watch):
    """One loss, noticed after the timeout, and no setpoint from then until it resumed."""
    (loss,) = rig.app.link_losses
    lost_s, back_s, resumed_s = loss.lost_s, loss.back_s, loss.resumed_s
    period = rig.control_period_s
    # the last heartbeat before the outage came at most 1 s (its period) before it
    assert OUT_START_S + TIMEOUT_S - 1.0 < lost_s <= OUT_START_S + TIMEOUT_S + period + 1e-9
    sent = watch.sent_at()
    assert [t for t in sent if lost_s - 1e-9 <= t < resumed_s - 1e-9] == []
    # until the loss was noticed the setpoints went on at the control rate
    before = [t for t in sent if OUT_START_S <= t < lost_s - 1e-9]
    assert len(before) >= round((lost_s - OUT_START_S) / period) - 1
    assert back_s >= OUT_START_S + OUT_S - 1e-9
    assert any(resumed_s - 1e-9 <= t <= resumed_s + period for t in sent)  # it drives again
    return lost_s, back_s, resumed_s


def _finish(rig: LockstepRig, watch: Watch) -> dict:
    rig.run(SCENARIO.time_limit_s - rig.sim.t_s, until=watch)
    report = rig.sim.report()
    assert report["reached_goal"], rig.app.last_decision
    assert report["collisions"] == 0, report["collision_events"]
    return report


def test_link_loss_stops_the_setpoints_and_resumes_with_a_fresh_fix(caplog):
    rig, watch = _rig()
    with caplog.at_level(logging.INFO, logger="companion"):
        report = _finish(rig, watch)
    lost_s, back_s, resumed_s = _check_loss(rig, watch)
    log = caplog.text
    assert re.search(r"autopilot link lost \(no heartbeat for 2\.\d s\): setpoints stop", log)
    assert "link back, driving again" in log
    # the autopilot held the last setpoint for its 3 s timeout, then stopped by itself
    assert report["guided_timeouts"] == 1
    during = [v for t, _, v, _ in watch.rows if OUT_START_S + 3.0 + 4.5 <= t < back_s]
    assert during and max(during) < 0.05
    # resumed on a fix and a MISSION_CURRENT received after the return, within 1.5 s
    assert rig.app.link_failsafe is None
    assert resumed_s - back_s <= 1.5
    assert report["packets_muted"] > 0  # the outage was real


def test_after_a_loss_a_person_in_hold_keeps_control_until_guided(caplog):
    rig, watch = _rig()
    app, sim = rig.app, rig.sim
    rig.run(OUT_START_S + 1.0, until=lambda: watch() or sim.t_s >= OUT_START_S + 1.0)
    rig.gcs_set_mode(RoverMode.HOLD, via="SET_MODE")  # the ground station's link is up
    assert rig.run(1.0, until=lambda: watch() or sim.mode == RoverMode.HOLD)
    with caplog.at_level(logging.INFO, logger="companion"):
        assert rig.run(5.0, until=lambda: watch() or not app.link.connected)
        assert rig.run(10.0, until=lambda: watch() or app.link.connected)
        back_s = sim.t_s
        assert back_s >= OUT_START_S + OUT_S - 1e-9
        rig.run(3.0, until=watch)
        assert app.link_failsafe is not None and not app.engaged
        assert "link back, waiting for armed in GUIDED" in caplog.text
        rig.gcs_set_mode(RoverMode.GUIDED, via="SET_MODE")
        assert rig.run(2.0, until=lambda: watch() or app.engaged)
    _, _, resumed_s = _check_loss(rig, watch)
    assert resumed_s >= back_s + 3.0  # not before the person handed back
    _finish(rig, watch)


def test_a_mission_uploaded_during_the_loss_is_downloaded_before_driving_on():
    rig, watch = _rig()
    app, sim = rig.app, rig.sim
    rig.run(OUT_START_S + 1.0, until=lambda: watch() or sim.t_s >= OUT_START_S + 1.0)
    old_id = app.route.mission_id
    ack = rig.upload_mission(scenario_mission(SCENARIO, widths_m=(14.0, 14.0, 14.0)))
    assert ack.type == 0  # MAV_MISSION_ACCEPTED, while the companion's link is down
    assert sim.t_s < OUT_START_S + OUT_S
    new_id = sim.report()["mission_id"]
    assert new_id != old_id and app.route.mission_id == old_id  # it has not heard yet
    _finish(rig, watch)
    lost_s, back_s, resumed_s = _check_loss(rig, watch)
    assert app.link.mission.downloaded_s >= back_s
    # every setpoint after the loss was sent on the new mission's route
    on_route = {t: mid for t, _, _, mid in watch.rows}
    assert {on_route[t] for t in watch.sent_at() if t >= lost_s} == {new_id}
    assert app.route.widths_m.tolist() == pytest.approx([14.0, 14.0, 14.0])
