"""Escape, do not wait: the real simulator and companion in lockstep, starting off the free
region (the scenario's ``mission.start_m``).

Route: (0, 0) -> (60, 0) -> (60, 40), 16 m wide; the vehicle is 2 m wide (3 m long),
so obstacles grow by 1 + 0.25 = 1.25 m and the shrunk corridor S on leg 1 is
|y| <= 8 - 1.25 = 6.75 m.

* A near miss: the vehicle starts abeam of a static obstacle (radius 1.5 m, grown to
  2.75 m) 2.55 m from its centre: 0.2 m inside the grown margin, its body 0.05 m
  clear. The old planner refused to plan ("inside obstacle (grown)") and the rover sat
  until the track timed out. Now it must be out of the margin within 2 s of starting
  to move, and reach the goal without touching anything. (A 360 degree sensor, so
  that the companion sees the obstacle beside it, as it would have seen it on the
  way in.)
* After a restart, a manual drive or a coast: the vehicle starts 1, 3 and 6 m outside
  S (the last 6 + 6.75 - 8 = 4.75 m beyond the corridor's edge), heading along the
  route, with an obstacle further on the route. It must rejoin the route and reach
  the goal without touching anything.
"""

import dataclasses
import math
import re
import sys
from pathlib import Path

import pytest

from companion.mission.scenario import ObstacleKind, ObstacleSpec, load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS, LockstepRig  # noqa: E402

EDGE_M = 6.75  # |y| of S's edge on leg 1: 16 / 2 - 1.25
ESCAPE_SPEED_M_S = 2.0  # PlannerParams.escape_speed_m_s (default)


def _scenario(start_m, obstacles, *, fov_deg=120.0):
    base = load_scenario(SCENARIOS / "paper-fig13.toml")
    mission = dataclasses.replace(
        base.mission,
        waypoints_m=((0.0, 0.0), (60.0, 0.0), (60.0, 40.0)),
        widths_m=(16.0, 16.0),
        start_m=start_m,
    )
    return dataclasses.replace(
        base,
        name="escape",
        mission=mission,
        obstacles=tuple(obstacles),
        sensor=dataclasses.replace(base.sensor, fov_deg=fov_deg),
    )


def _drive(rig: LockstepRig, limit_s: float, each=None):
    """Step until the goal (or ``limit_s``); ``each(truth)`` after every physics step."""
    while rig.sim.t_s < limit_s and rig.sim.monitor.goal_time_s is None:
        rig.step()
        if each is not None:
            each(rig.sim.truth)
    return rig.sim.report()


def _companion_texts(rig: LockstepRig) -> list[str]:
    return [
        m.text
        for m in rig.gcs.received
        if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 191
    ]


def _escape_commands_within_cap(rig: LockstepRig) -> None:
    """Every command given while on an escape lead-in is at most the escape speed (the
    tracker reads the profile 0.3 s ahead, so commands near the lead-in's end may see
    the speed-up after it: those are left out)."""
    plans = dict(enumerate((r for _, r in rig.app.static_backend.plans), start=1))
    checked = 0
    for _, d, _ in rig.decisions:
        plan = plans.get(d.plan_version)
        if plan is None or d.stop_reason is not None or not math.isfinite(d.s_m):
            continue
        if d.s_m + ESCAPE_SPEED_M_S * 0.3 < plan.lead_in_m:
            assert d.speed_m_s <= ESCAPE_SPEED_M_S + 1e-9, (d.t_s, d.speed_m_s)
            checked += 1
    assert checked > 0


def test_start_inside_an_obstacles_grown_margin_drives_out_within_2_s():
    ox, oy, r = 20.0, -3.0, 1.5
    grown = r + 1.25  # 2.75 m
    obstacle = ObstacleSpec(kind=ObstacleKind.STATIC, center_m=(ox, oy), radius_m=r)
    rig = LockstepRig(_scenario((ox, oy + grown - 0.2), [obstacle], fov_deg=360.0))
    seen = {"moved": None, "out": None}

    def each(truth):
        if seen["moved"] is None and abs(truth.speed_m_s) > 0.01:
            seen["moved"] = truth.t_s
        if seen["out"] is None and math.hypot(truth.x_m - ox, truth.y_m - oy) >= grown:
            seen["out"] = truth.t_s

    rep = _drive(rig, 60.0, each)
    assert rep["collisions"] == 0 and rep["reached_goal"], rep
    assert rep["min_clearance_m"] > 0.0
    assert seen["moved"] is not None and seen["out"] is not None
    assert seen["out"] - seen["moved"] < 2.0, seen
    # the companion planned out of the margin (not from a free start) and said so
    escapes = [r for _, r in rig.app.static_backend.plans if r.lead_in_m > 0.0]
    assert escapes and "inside the grown margin of obstacle 1" in escapes[0].notes[0]
    assert any("planning out from" in t for t in _companion_texts(rig))
    assert not any("no feasible path" in t for t in _companion_texts(rig))
    _escape_commands_within_cap(rig)


@pytest.mark.parametrize("outside_m", [1.0, 3.0, 6.0])
def test_start_outside_the_shrunk_corridor_rejoins_and_reaches_the_goal(outside_m):
    on_route = ObstacleSpec(kind=ObstacleKind.STATIC, center_m=(40.0, 0.5), radius_m=2.0)
    rig = LockstepRig(_scenario((10.0, EDGE_M + outside_m), [on_route]))
    joined = {"t": None}

    def each(truth):
        if joined["t"] is None and abs(truth.y_m) <= EDGE_M and truth.x_m < 60.0:
            joined["t"] = truth.t_s

    rep = _drive(rig, 60.0, each)
    assert rep["collisions"] == 0 and rep["reached_goal"], rep
    assert joined["t"] is not None and joined["t"] < rep["goal_time_s"]
    plans = [r for _, r in rig.app.static_backend.plans]
    first = plans[0]
    assert first.lead_in_m > 0.0
    said = re.match(r"start (\d+\.\d) m outside the corridor shrunk", first.notes[0])
    assert said and float(said[1]) == pytest.approx(outside_m, abs=0.3)  # the estimate's noise
    assert ("beyond the corridor's edge" in first.notes[0]) == (outside_m > 1.25)
    assert any("planning back in from" in t for t in _companion_texts(rig))
    # no replanning loop on the lead-in: one replan for the obstacle on the route when
    # it comes into view (its estimate may need a second)
    assert rig.app.static_backend.replans <= 2, [
        (t, r.notes) for t, r in rig.app.static_backend.plans
    ]
    _escape_commands_within_cap(rig)
