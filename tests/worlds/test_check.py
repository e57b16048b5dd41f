"""companion.worlds.check: solvability (path-velocity decomposition) and fairness (sensor lead)."""

import math
from pathlib import Path

import numpy as np
import pytest

from companion.mission.scenario import load_scenario, parse_scenario
from companion.worlds.check import (
    CheckParams,
    fair,
    find_plan,
    nominal_distance_m,
    nominal_time_at_s,
    solvable,
)
from sitl.world import body_clearances

MOVING = Path(__file__).parents[2] / "configs" / "scenarios" / "moving"


def _corridor(obstacles=(), length_m=150.0, width_m=16.0, time_limit_s=60.0):
    """A straight east-bound corridor from (0, 0), the default vehicle and sensor."""
    return parse_scenario(
        {
            "name": "test",
            "origin": {"lat_deg": 37.0, "lon_deg": -122.0},
            "mission": {"waypoints_m": [[0, 0], [length_m, 0]], "widths_m": [width_m]},
            "obstacles": list(obstacles),
            "time_limit_s": time_limit_s,
        }
    )


def _linear(x, y, vx, vy, r):
    return {"kind": "linear", "center_m": [x, y], "velocity_m_s": [vx, vy], "radius_m": r}


# ---------------------------------------------------------------- nominal drive


def test_nominal_drive_accelerates_cruises_and_brakes():
    # 3 m/s^2 to 8 m/s: 8 / 3 = 2.667 s over 8^2 / 6 = 10.667 m
    assert nominal_distance_m(2.0, 150.0, 3.0, 8.0) == pytest.approx(0.5 * 3 * 2**2)
    assert nominal_time_at_s(10.0 + 2 / 3, 150.0, 3.0, 8.0) == pytest.approx(8 / 3)
    # 100 m: 2.667 s + (100 - 10.667) / 8 = 13.83 s
    assert nominal_time_at_s(100.0, 150.0, 3.0, 8.0) == pytest.approx(8 / 3 + (100 - 32 / 3) / 8)
    # stops at the end: 2 * 2.667 + (150 - 21.333) / 8 = 21.42 s
    t_end = 16 / 3 + (150 - 64 / 3) / 8
    assert nominal_time_at_s(150.0, 150.0, 3.0, 8.0) == pytest.approx(t_end)
    assert nominal_distance_m(t_end + 5.0, 150.0, 3.0, 8.0) == pytest.approx(150.0)
    for u in (5.0, 60.0, 145.0):  # the two functions invert each other
        t = nominal_time_at_s(u, 150.0, 3.0, 8.0)
        assert nominal_distance_m(t, 150.0, 3.0, 8.0) == pytest.approx(u)


# ---------------------------------------------------------------- solvable


def test_an_empty_corridor_is_solvable_in_the_minimum_time_of_the_grid():
    res = solvable(_corridor())
    assert res.ok, res.reason
    # held 2.5 s, then the grid's 0.5 m/s per 0.2 s = 2.5 m/s^2: 4 s and 20 m up to 10 m/s,
    # the same down, 110 m at 10 m/s in 11 s: 2.5 + 4 + 11 + 4 = 21.5 s (+- a grid step;
    # it may stop up to goal_tolerance_m = 1 m short)
    assert 21.0 <= res.value <= 22.0


def test_a_wall_of_static_obstacles_across_the_corridor_is_unsolvable():
    # discs of 1 m every 2 m from wall to wall at 75 m: no gap anywhere
    wall = [{"kind": "static", "center_m": [75, y], "radius_m": 1.0} for y in range(-8, 9, 2)]
    res = solvable(_corridor(wall))
    assert not res.ok
    assert "static obstacles" in res.reason


def test_a_wall_with_a_gap_is_solvable_through_the_gap():
    # the same wall without the discs at y = 0 and +-2: a 6 m gap (|y| < 3) for a 2 m body
    wall = [
        {"kind": "static", "center_m": [75, y], "radius_m": 1.0}
        for y in range(-8, 9, 2)
        if abs(y) > 2
    ]
    assert solvable(_corridor(wall)).ok


def test_a_wall_of_movers_sweeping_down_the_corridor_is_unsolvable():
    # touching 1 m discs across the whole corridor, 100 m ahead, coming at 2 m/s: they
    # reach the start at t = 50 s, before the time limit (60 s), and leave no gap
    wall = [_linear(100, y, -2, 0, 1.0) for y in range(-8, 9, 2)]
    res = solvable(_corridor(wall))
    assert not res.ok
    assert "no plan reaches the goal by t = 60 s" in res.reason


def test_a_crosser_timed_to_meet_is_solvable_by_waiting_or_passing():
    # perpendicular crosser at 2 m/s on the centre line at x = 60 m when the nominal drive is
    t_c = nominal_time_at_s(60.0, 150.0, 3.0, 8.0)
    sc = _corridor([_linear(60, 2.0 * t_c, 0, -2.0, 1.0)])
    assert solvable(sc).ok


def test_the_start_in_collision_is_refused():
    res = solvable(_corridor([{"kind": "static", "center_m": [1.0, 0.5], "radius_m": 1.0}]))
    assert not res.ok
    assert "start is in collision at t = 0" in res.reason


def test_a_mover_reaching_the_start_before_the_vehicle_can_move_is_refused():
    # a 1 m crosser at 2 m/s coming at the start from 5 m to the left: the gap to the 2 m wide
    # body, y - 1 - 1, falls below margin_m + 2 m/s * dt_s / 2 = 0.4 m at y = 2.4 m, t = 1.3 s (grid
    # time 1.4 s), before start_hold_s = 2.5 s
    res = solvable(_corridor([_linear(0, 5.0, 0, -2.0, 1.0)]))
    assert not res.ok
    assert "reaches the start at t = 1.4 s" in res.reason


def _verify(sc, plan, dt_s=0.02):
    """The plan's body never touches an obstacle (simulator formula) and keeps its limits."""
    t, xy, head = plan.t_s, plan.xy_m, np.unwrap(plan.heading_rad)
    v = np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)
    assert v.max() <= sc.vehicle.max_speed_m_s + 1e-6
    assert np.abs(np.diff(v) / np.diff(t)[1:]).max() <= sc.vehicle.max_tangential_accel_m_s2 + 1e-6
    assert np.hypot(*(xy[-1] - np.asarray(sc.mission.waypoints_m[-1]))) <= (
        sc.mission.goal_radius_m
    )
    tf = np.arange(0.0, t[-1], dt_s)
    x, y, h = (np.interp(tf, t, a) for a in (xy[:, 0], xy[:, 1], head))
    radii = [o.radius_m for o in sc.obstacles]
    least = math.inf
    for i, ti in enumerate(tf):
        centres = [o.position_at(float(ti)) for o in sc.obstacles]
        gap = body_clearances(
            x[i], y[i], h[i], sc.vehicle.length_m, sc.vehicle.width_m, centres, radii
        )
        least = min(least, float(gap.min()))
    return least


def test_the_plan_found_is_collision_free_by_the_simulators_own_body_check():
    t_c = nominal_time_at_s(60.0, 150.0, 3.0, 8.0)
    sc = _corridor(
        [
            _linear(60, 2.0 * t_c, 0, -2.0, 1.0),  # timed crosser
            _linear(140, 0.5, -3.0, 0, 1.2),  # head-on
            {"kind": "static", "center_m": [100, -1.0], "radius_m": 2.0},
        ]
    )
    plan = find_plan(sc)
    assert plan.result.ok, plan.result.reason
    assert plan.t_s[-1] == pytest.approx(plan.result.value)
    # margin_m = 0.2 is kept at the grid times; between them the interpolation may lose a
    # little, never the whole margin
    assert _verify(sc, plan) > 0.1


@pytest.mark.parametrize(
    "name", ["moving-fig19-000", "moving-pinch-000", "moving-convoy-000", "moving-several-000"]
)
def test_the_plans_for_shipped_scenarios_are_collision_free(name):
    sc = load_scenario(MOVING / f"{name}.toml")
    plan = find_plan(sc)
    assert plan.result.ok, plan.result.reason
    assert _verify(sc, plan, dt_s=0.05) > 0.1


# ---------------------------------------------------------------- fair


def test_a_crosser_appearing_from_behind_one_second_before_meeting_is_unfair():
    # Nominal drive: 8 m/s from t = 8 / 3 s at x = 32 / 3 m. The mover keeps pace (vx = 8) 3 m
    # ahead of the vehicle from then on, closing in from the left at 4 m/s, and crosses y = 0
    # at t = 8 s, x = x_nom(8) + 3 = 53.33 + 3 m; at t = 0 it is at (56.33 - 64, 32): behind
    # and to the left, outside the 60 deg half sector. It enters it at y = 3 tan 60 = 5.20 m
    # and meets the drive (centres within half diagonal 1.80 + radius 1.5 = 3.30 m) at
    # y = sqrt(3.30^2 - 3^2) = 1.37 m: (5.20 - 1.37) / 4 = 0.96 s later.
    x_c = 8 / 3 * 4 + (8 - 8 / 3) * 8 + 3.0
    sc = _corridor([_linear(x_c - 8 * 8, 4 * 8, 8.0, -4.0, 1.5)])
    res = fair(sc)
    assert not res.ok
    assert res.value == pytest.approx(0.96, abs=0.1)
    assert "obstacle 0 meets the centre-line drive" in res.reason
    assert solvable(sc).ok  # unfair, not impossible


def test_a_head_on_mover_seen_at_range_is_fair_and_hidden_behind_a_static_is_not():
    # Head-on at 2 m/s from x = 100 m on the centre line, radius 1 m. Closing at 8 + 2 m/s
    # after t = 8 / 3 s: distance 110.67 - 10 t; seen at 40 m (t = 7.07 s), meets at
    # 1.80 + 1 = 2.80 m (t = 10.79 s): lead 3.7 s.
    mover = _linear(100, 0, -2.0, 0, 1.0)
    res = fair(_corridor([mover]))
    assert res.ok, res.reason
    assert res.value == pytest.approx(3.7, abs=0.1)
    # A 2 m static disc on the centre line at 60 m hides it until the vehicle's centre is
    # past 62 m (the line of sight runs along the centre line), at t = 8/3 + (62 - 10.67) / 8
    # = 9.08 s: lead 10.79 - 9.08 = 1.7 s
    hidden = fair(_corridor([{"kind": "static", "center_m": [60, 0], "radius_m": 2.0}, mover]))
    assert not hidden.ok
    assert hidden.value == pytest.approx(1.7, abs=0.15)


def test_a_mover_that_never_meets_the_drive_needs_no_lead():
    # a slow mover along the left wall, 6 m off the centre line: never within 1.80 + 1 m
    res = fair(_corridor([_linear(30, 6.0, 1.0, 0, 1.0)]))
    assert res.ok
    assert math.isinf(res.value)


def test_the_lead_required_is_a_parameter():
    mover = _linear(100, 0, -2.0, 0, 1.0)  # lead 3.7 s, as above
    assert fair(_corridor([mover]), CheckParams(lead_s=3.5)).ok
    assert not fair(_corridor([mover]), CheckParams(lead_s=4.0)).ok
