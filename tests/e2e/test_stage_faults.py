"""An exception in any stage of the control step: a safe stop, a STATUSTEXT, recovery.

Lockstep on paper-fig13 (three static obstacles found one by one, the rover at
its 10 m/s top speed from t = 6 s). One stage at a time is replaced by one that
raises, on every call in a window of simulated time (8.0-8.5 s: the rover at
10 m/s approaching the first corner, the second obstacle in sensor range) or
on every 7th call for 2 s. Each run must show: no exception out of
``Companion.step``, no collision, the goal reached (recovery), the fault
counted under its stage, a STATUSTEXT naming the stage at the ground station,
and while the fault lasts a brake (the commanded speed never rises, and at
speed it ramps down rather than stepping to 0).
"""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.config import Config
from companion.control.pure_pursuit import PathTracker
from companion.mission.scenario import load_scenario
from companion.simulate import run_simulation

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import AT_SPEED, SCENARIOS, LockstepRig  # noqa: E402

SCENARIO = load_scenario(SCENARIOS / "paper-fig13.toml")
T0_S, T1_S = 8.0, 8.5  # the fault window, s


class Injected(RuntimeError):
    """The injected fault."""


def _raising(orig, clock, *, every: int = 1, t0_s: float = T0_S, t1_s: float = T1_S):
    """``orig`` that raises on every ``every``-th call while ``t0_s <= clock() < t1_s``."""
    calls = {"n": 0, "raised": 0}

    def fn(*args, **kw):
        if t0_s <= clock() < t1_s:
            calls["n"] += 1
            if calls["n"] % every == 0:
                calls["raised"] += 1
                raise Injected("injected fault")
        return orig(*args, **kw)

    fn.calls = calls
    return fn


def _corrupting(filt, orig, clock):
    """The pose filter's position update that leaves NaN in the state, then raises."""

    def fn(*args, **kw):
        if T0_S <= clock() < T1_S:
            filt._ekf.x[:] = math.nan  # a half-done update
            filt._ekf.P[0, 0] = math.nan
            raise FloatingPointError("injected NaN")
        return orig(*args, **kw)

    return fn


# the planner runs only when the path must change: at 11.9 s the second obstacle (78, 42)
# blocks the path in the first corner (plans at 1.05, 1.2, 11.9 and 19.0 s without faults)
PLAN_WINDOW_S = (11.8, 12.3)

# stage -> (object path on the app, attribute, fault key, text the STATUSTEXT carries)
STAGES = {
    "pose filter predict": ("filter", "predict", "pose_filter", "fault in pose filter"),
    "pose filter update": ("filter", "update_position", "pose_filter", "fault in pose filter"),
    "obstacle map update": ("obstacle_map", "update", "obstacle_map", "fault in obstacle map"),
    "obstacle query": ("obstacle_map", "obstacles", "obstacle_query", "fault in obstacle query"),
    "planner": ("static_backend", "_plan", "static planner", "fault in static planner"),
    "supervisor": ("supervisor", "step", "supervisor", "fault in supervisor"),
}


def _run(inject, *, monkeypatch=None):
    rig = LockstepRig(SCENARIO, config=AT_SPEED)
    clock = lambda: rig.sim.t_s  # noqa: E731
    inject(rig.app, clock)
    finite = []
    ok = rig.run(
        SCENARIO.time_limit_s,
        until=lambda: (
            finite.append(np.isfinite(rig.app.estimate.cov).all()) or rig.sim.reached_goal
        ),
    )
    return rig, ok, finite


def _texts(rig) -> list[str]:
    """The STATUSTEXT chunks the ground station received (50 characters each at most)."""
    out = []
    for m in rig.gcs.received:
        if m.get_type() == "STATUSTEXT":
            t = m.text.decode() if isinstance(m.text, bytes) else m.text
            out.append(t.rstrip("\x00"))
    return out


def _check(rig, ok, finite, key: str, text: str, *, window=(T0_S, T1_S)):
    app, rep = rig.app, rig.sim.report()
    why = {
        "faults": app.faults,
        "goal": rep["goal_time_s"],
        "collisions": rep["collisions"],
        "last": app.last_decision.stop_reason if app.last_decision else None,
    }
    assert ok and rep["reached_goal"], why  # recovered and drove on to the goal
    assert rep["collisions"] == 0, why
    assert app.faults.get(key, 0) > 0, why
    assert all(finite), "the estimate's covariance went non-finite"
    assert any(text in t for t in _texts(rig)), (text, _texts(rig)[:10])
    # during the fault: a brake. The command never rises from one faulty step to the next,
    # and it ramps (at most at_max x max(tau, dt) = 3 x 0.25 = 0.75 m/s below the speed
    # per step, never a step to 0 at 10 m/s)
    steps = [(t, d) for t, d, _ in rig.decisions if d.stop_reason and text in d.stop_reason]
    assert steps, "no step stopped for the fault"
    in_window = [(t, d) for t, d in steps if window[0] <= t < window[1]]
    speeds = [d.speed_m_s for _, d in in_window]
    assert all(b <= a + 1e-9 for a, b in zip(speeds, speeds[1:], strict=False)), speeds
    before = [d.speed_m_s for t, d, _ in rig.decisions if t < window[0]][-1]
    if before > 5.0 and in_window:
        assert speeds[0] <= before + 1e-9, (before, speeds[:3])
        assert speeds[0] >= before - 1.0, (before, speeds[:3])  # 0.75 m/s per step, see above
    # recovery: after the window, a driving step (no stop reason) that speeds up again
    after = [d for t, d, _ in rig.decisions if t >= window[1] and d.stop_reason is None]
    assert after and max(d.speed_m_s for d in after) > 5.0
    return steps


@pytest.mark.parametrize("stage", list(STAGES))
def test_a_fault_in_a_stage_stops_safely_and_recovers(stage):
    owner, attr, key, text = STAGES[stage]
    window = PLAN_WINDOW_S if stage == "planner" else (T0_S, T1_S)
    made = {}

    def inject(app, clock):
        obj = getattr(app, owner)
        made["fn"] = _raising(getattr(obj, attr), clock, t0_s=window[0], t1_s=window[1])
        setattr(obj, attr, made["fn"])

    rig, ok, finite = _run(inject)
    assert made["fn"].calls["raised"] > 0  # the fault happened
    _check(rig, ok, finite, key, text, window=window)


def test_a_fault_in_the_tracker_brakes_on_the_arcs_and_recovers(monkeypatch):
    """The tracker raises (in the backend's step and in the brake's path following)."""
    holder = {}

    def inject(app, clock):
        holder["fn"] = _raising(PathTracker.step, clock)
        monkeypatch.setattr(PathTracker, "step", holder["fn"])

    rig, ok, finite = _run(inject)
    assert holder["fn"].calls["raised"] > 0
    _check(rig, ok, finite, "static tracker", "fault in static tracker")
    assert (
        rig.app.static_backend.counters["brake_errors"] > 0
    )  # the brake lost the path: it used arcs


def test_an_intermittent_pose_filter_fault_every_7th_call_for_2_s():
    def inject(app, clock):
        app.filter.predict = _raising(app.filter.predict, clock, every=7, t1_s=T0_S + 2.0)

    rig, ok, finite = _run(inject)
    # 2 s at 20 Hz = 40 steps, every 7th raises: 5 faults
    assert rig.app.faults["pose_filter"] == 40 // 7
    _check(rig, ok, finite, "pose_filter", "fault in pose filter", window=(T0_S, T0_S + 2.0))


def test_a_pose_filter_update_that_corrupts_the_state_is_rolled_back():
    def inject(app, clock):
        app.filter.update_position = _corrupting(app.filter, app.filter.update_position, clock)

    rig, ok, finite = _run(inject)
    _check(rig, ok, finite, "pose_filter", "fault in pose filter")
    assert rig.app.filter.finite


def test_a_mission_that_fails_to_load_is_tried_again():
    """The first two loads raise: stopped meanwhile, the third loads and the rover drives."""

    def inject(app, clock):
        n = {"calls": 0}
        orig = app._load_mission

        def flaky(now_s, mission):
            n["calls"] += 1
            if n["calls"] <= 2:
                raise Injected("injected mission fault")
            return orig(now_s, mission)

        app._load_mission = flaky

    rig, ok, _ = _run(inject)
    rep = rig.sim.report()
    assert ok and rep["reached_goal"] and rep["collisions"] == 0
    assert rig.app.faults["mission"] == 2
    assert any("fault in mission: Injected" in t for t in _texts(rig))


def test_faults_are_in_the_simulate_report_and_the_traceback_is_logged_once(caplog):
    made = {}

    def inject(app):
        obj = app.obstacle_map
        made["fn"] = _raising(obj.update, lambda: app.filter.t_s)
        obj.update = made["fn"]

    with caplog.at_level(logging.ERROR, logger="companion"):
        rep = run_simulation(SCENARIO, Config(), inject=inject).report
    assert rep["reached_goal"] and rep["collisions"] == 0
    # every scan in the window raises: 10 Hz x 0.5 s = 5 scans
    assert rep["faults"] == {"obstacle_map": made["fn"].calls["raised"]}
    assert made["fn"].calls["raised"] == 5
    with_tb = [r for r in caplog.records if r.exc_info and "obstacle map" in r.getMessage()]
    assert len(with_tb) == 1  # once per distinct error, not once per scan
