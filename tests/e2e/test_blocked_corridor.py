"""No feasible path: the companion stops, says why to the ground station, and keeps trying.

A wall of obstacles closes the corridor 45 m ahead. The companion must not drive
into it: it plans, sees the wall with its sensor, finds no path, brakes, and
tells the ground station with a STATUSTEXT (and the log); the vehicle stays
stopped short of the wall with no collision, and the companion keeps
re-planning (it does not give up) while it waits.
"""

import dataclasses
import sys
from pathlib import Path

from companion.mission.scenario import ObstacleKind, ObstacleSpec, load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS, LockstepRig  # noqa: E402


def _walled_scenario():
    base = load_scenario(SCENARIOS / "paper-fig13.toml")
    # the first leg is 16 m wide around y = 0: five 2 m circles 3.5 m apart close it
    wall = tuple(
        ObstacleSpec(kind=ObstacleKind.STATIC, center_m=(45.0, y), radius_m=2.0)
        for y in (-7.0, -3.5, 0.0, 3.5, 7.0)
    )
    return dataclasses.replace(base, name="walled", obstacles=wall)


def test_blocked_corridor_stops_reports_and_retries():
    rig = _walled_scenario()
    rig = LockstepRig(rig)
    rig.run(30.0)
    rep = rig.sim.report()
    assert rep["collisions"] == 0 and not rep["reached_goal"]
    truth = rig.sim.truth
    assert abs(truth.speed_m_s) < 0.05  # at rest
    assert truth.x_m < 45.0 - 2.0 - 1.0  # short of the wall (its radius, half the body)
    # the ground station heard why, from the companion (component 191)
    texts = [
        m.text
        for m in rig.gcs.received
        if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 191
    ]
    assert any("no feasible path" in t for t in texts), texts
    # it keeps trying: several planning attempts while stopped (retry period 1 s)
    stops = [d for _, d, _ in rig.decisions if d.stop_reason and "no feasible" in d.stop_reason]
    assert len(stops) > 20 and all(d.alarm for d in stops)
    # the stop brakes (steering) from speed: the speed commanded never rises during it,
    # and ends at zero
    speeds = [d.speed_m_s for d in stops]
    assert all(b <= a + 1e-9 for a, b in zip(speeds, speeds[1:], strict=False)), speeds
    assert speeds[-1] == 0.0
    # and it stopped short of the wall with room to spare (its body, not only its centre)
    assert rep["min_clearance_m"] > 0.0
    attempts = rig.app.static_backend._last_attempt_s
    assert attempts > stops[0].t_s + 5.0  # still attempting long after the first failure
