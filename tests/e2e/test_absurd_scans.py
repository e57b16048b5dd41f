"""Absurd ``OBSTACLE_DISTANCE`` scans for a while: no exception, no phantom wall for ever.

Lockstep on paper-fig13 (three static obstacles, the rover at 10 m/s from about
6 s). From 8 s to 12 s the simulator's range sensor is replaced by one that
publishes one kind of absurd scan at the sensor's rate; then the real sensor
returns. Each run must reach the goal with no collision and no fault in any
stage. Scans malformed as a whole are dropped and counted (``scans_dropped``);
the others (a ring at 1 m, rays touching the sensor, all at the maximum range)
are believable and may stop the rover while they last, but must not leave a
wall behind that keeps it stopped once sane scans return.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from companion.config import Config
from companion.link.client import ObstacleScan
from companion.mission.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS, LockstepRig  # noqa: E402

SCENARIO = load_scenario(SCENARIOS / "paper-fig13.toml")
T0_S, T1_S = 8.0, 12.0

# name -> (fields of the absurd scan, dropped as a whole?)
ABSURD = {
    "all zeros": (dict(d=[0] * 72), False),
    "all at max_distance": (dict(d=[4000] * 72), False),
    "all UINT16_MAX / 0 / max+1 mixed": (dict(d=[0, 65535, 4001, 65535] * 18), False),
    "a ring at 1 m": (dict(d=[100] * 72), False),
    "touching the sensor (min 0, 1 cm)": (dict(d=[1] * 72, mn=0), False),
    "increment 0": (dict(d=[500] * 72, inc=0, incf=0.0), True),
    "increment_f negative": (dict(d=[300] * 72, incf=-5.0), False),
    "increment_f huge": (dict(d=[300] * 72, incf=1e30), True),
    "increment_f NaN": (dict(d=[300] * 72, incf=math.nan), True),
    "field of view 720 deg": (dict(d=[300] * 72, incf=10.0), False),
    "min above max": (dict(d=[300] * 72, mn=5000, mx=100), True),
    "unknown frame": (dict(d=[300] * 72, frame=7), True),
    "angle offset NaN": (dict(d=[300] * 72, off=math.nan), True),
}


@pytest.mark.parametrize("name", list(ABSURD))
def test_absurd_scans_then_sane_ones_the_rover_reaches_the_goal(name):
    fields, dropped = ABSURD[name]
    rig = LockstepRig(SCENARIO, config=Config())
    sim = rig.sim
    real = sim._b_obstacle_distance
    sent = {"n": 0}

    def sensor(t_s):
        if not T0_S <= t_s < T1_S:
            return real(t_s)
        sent["n"] += 1
        f = fields
        return sim.mav.obstacle_distance_encode(
            int(t_s * 1e6), 0, f["d"], f.get("inc", 5), f.get("mn", 20), f.get("mx", 4000),
            f.get("incf", 5.0), f.get("off", -60.0), f.get("frame", 12),
        )  # fmt: skip

    sim._b_obstacle_distance = sensor
    ok = rig.run(SCENARIO.time_limit_s, until=lambda: sim.reached_goal)
    rep = sim.report()
    app = rig.app
    why = {"faults": app.faults, "rep": {k: rep[k] for k in ("goal_time_s", "collisions")}}
    assert sent["n"] >= 30  # 4 s at the sensor's 10 Hz
    assert ok and rep["reached_goal"], why
    assert rep["collisions"] == 0, why
    assert app.faults == {}, why
    got = app.link.counters["recv_OBSTACLE_DISTANCE"]
    assert got > 0
    if dropped:
        assert app.link.counters["scans_dropped"] >= 30, why
    else:
        assert app.link.counters["scans_dropped"] == 0, why


def test_a_scan_the_map_refuses_clears_no_seen_space():
    # Two scans stamped with the same receive time (a burst read in one poll): the map
    # folds the first and refuses the second as stale. The refused one is counted and
    # must not reach the seen space (it used to: only scans malformed as a whole were
    # kept out of it).
    rig = LockstepRig(SCENARIO, config=Config())
    rig.run(7.0)
    app = rig.app
    assert app.filter.estimate.initialized
    last = app.obstacle_map._t_s

    def scan(t_s):
        return ObstacleScan(
            t_s=t_s, time_usec=0, frame=12, angle_offset_deg=-60.0, increment_deg=5.0 / 3.0,
            min_distance_cm=20, max_distance_cm=4000, distances_cm=(3000,) * 72,
        )  # fmt: skip

    added = []
    real_add = app.seen.add
    app.seen.add = lambda pts: (added.append(pts.t_s), real_add(pts))
    dropped = app.link.counters["scans_dropped"]
    app._on_scan(last, scan(last))  # not after the map's latest scan
    assert app.link.counters["scans_dropped"] == dropped + 1
    assert added == []
    app._on_scan(last + 0.01, scan(last + 0.01))  # a later one is folded, and seen
    assert added == [pytest.approx(last + 0.01)]
