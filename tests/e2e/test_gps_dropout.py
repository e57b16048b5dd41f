"""GPS dropouts while driving at speed: brake along the path, say why, resume.

Lockstep on paper-fig13; the simulator stops publishing position fixes
(``SimOptions.gps_dropouts_s``) from t = 8 s, the rover at its 10 m/s top speed
on the first straight. The supervisor stops when no fix was used for
``max_position_age_s`` (1.5 s): a dropout of 0.5 s is ridden through; one of 2 s
or 10 s is a stop (braking at the tangential limit, steering along the path)
with a reason naming the estimate, and the rover drives on once fixes return.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from companion.config import Config
from companion.mission.scenario import load_scenario
from companion.simulate import _cross_track

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import AT_SPEED, SCENARIOS, LockstepRig  # noqa: E402

SCENARIO = load_scenario(SCENARIOS / "paper-fig13.toml")
START_S = 8.0
AGE_S = Config().supervisor.max_position_age_s  # 1.5 s
AT = SCENARIO.vehicle.max_tangential_accel_m_s2  # 3 m/s^2


def _run(duration_s: float):
    rig = LockstepRig(
        SCENARIO, config=AT_SPEED, sim_options={"gps_dropouts_s": ((START_S, duration_s),)}
    )
    truth = []  # (t_s, speed_m_s, cross-track of the truth to the path followed, m)

    def watch():
        t, tr = rig.sim.t_s, rig.app.static_backend.tracker
        if tr is not None and rig.sim.steps % rig.control_steps == 0:
            xy = np.array([rig.sim.truth.x_m, rig.sim.truth.y_m])
            truth.append((t, rig.sim.truth.speed_m_s, _cross_track(xy, tr.trajectory)))
        return rig.sim.reached_goal

    ok = rig.run(SCENARIO.time_limit_s, until=watch)
    return rig, ok, truth


def _stops(rig):
    return [
        (t, d) for t, d, _ in rig.decisions if d.stop_reason and "not trustworthy" in d.stop_reason
    ]


def test_a_short_dropout_is_ridden_through():
    rig, ok, _ = _run(0.5)
    rep = rig.sim.report()
    assert ok and rep["reached_goal"] and rep["collisions"] == 0
    assert not _stops(rig)  # 0.5 s < max_position_age_s: never untrustworthy
    during = [d for t, d, _ in rig.decisions if START_S <= t < START_S + 0.5 + AGE_S]
    assert all(d.stop_reason is None for d in during)
    assert min(d.speed_m_s for d in during) > 9.0  # kept driving at (near) 10 m/s


@pytest.mark.parametrize("duration_s", [2.0, 10.0])
def test_a_long_dropout_brakes_along_the_path_and_resumes(duration_s):
    rig, ok, truth = _run(duration_s)
    rep = rig.sim.report()
    assert ok and rep["reached_goal"] and rep["collisions"] == 0, rep["collision_events"]
    stops = _stops(rig)
    assert stops
    t_stop, first = stops[0]
    # the last fix before the dropout is at most one fix period (0.1 s) before it; the
    # stop comes when the estimate is AGE_S old, within a control period (0.05 s)
    assert START_S + AGE_S - 0.1 - 0.05 <= t_stop <= START_S + AGE_S + 0.05, t_stop
    assert "position estimate not trustworthy" in first.stop_reason
    assert "last fix" in first.stop_reason  # it says why
    end_s = START_S + duration_s
    in_stop = [(t, d) for t, d in stops if t < end_s]
    speeds = [d.speed_m_s for _, d in in_stop]
    # a brake, not a step to 0: from ~10 m/s, at most at_max x max(tau, dt) = 3 x 0.25 =
    # 0.75 m/s below the speed per step, and never up
    before = [d.speed_m_s for t, d, _ in rig.decisions if t < t_stop][-1]
    assert before > 9.0 and before - 1.0 <= speeds[0] <= before
    assert all(b <= a + 1e-9 for a, b in zip(speeds, speeds[1:], strict=False)), speeds
    # the truth decelerates at no more than the limit (first-order lag: the vehicle's
    # own deceleration is at most at_max); braking from 10 m/s takes 10 / 3 = 3.3 s
    v = [(t, s) for t, s, _ in truth if t_stop <= t < end_s]
    decel = [(v0 - v1) / (t1 - t0) for (t0, v0), (t1, v1) in zip(v, v[1:], strict=False)]
    assert max(decel) <= AT * 1.05
    # steering along the path while braking: the truth stays on it (within 0.5 m)
    xt = [x for t, _, x in truth if t_stop <= t < end_s]
    assert max(xt) < 0.5, max(xt)
    if duration_s > AGE_S + 10.0 / AT:
        # long enough to come to rest: a plain stop at rest
        assert speeds[-1] == 0.0 and in_stop[-1][1].yaw_rate_rad_s == 0.0
    # resumes once fixes return: the first driving step within 0.3 s of the first fix
    # (a fix every 0.1 s, a control step every 0.05 s), then speeds up again
    resumed = [t for t, d, _ in rig.decisions if t >= end_s and d.stop_reason is None]
    assert resumed and resumed[0] <= end_s + 0.3, resumed[:1]
    after = [d.speed_m_s for t, d, _ in rig.decisions if t >= end_s]
    assert max(after) > 9.0
    assert not [t for t, _ in stops if t > end_s + 0.3]  # no stop for the estimate after it
