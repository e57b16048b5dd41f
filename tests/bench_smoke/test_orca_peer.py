"""The ORCA peer of bench/avoid.py (bench/orca_peer.py): driving, limits, sensing, judging."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.orca_peer import (  # noqa: E402
    INSTALL_HINT,
    OrcaParams,
    SensorMemory,
    corridor_polygon,
    run_orca,
    summarize,
)
from companion.mission.scenario import load_scenario, parse_scenario  # noqa: E402

pytest.importorskip("pyrvo", reason=f"pyrvo is not importable; {INSTALL_HINT}")

DT_S = 0.05  # OrcaParams().dt_s: the trace has one row per control step


def _scenario(waypoints, widths, obstacles=(), **extra):
    return parse_scenario(
        {
            "name": "orca-test",
            "origin": {"lat_deg": 37.0, "lon_deg": -122.0},
            "mission": {"waypoints_m": waypoints, "widths_m": widths},
            "obstacles": list(obstacles),
            **extra,
        }
    )


def test_straight_empty_corridor_reaches_the_goal_near_the_ideal_time():
    sc = _scenario([[0, 0], [100, 0]], [12.0])
    rep = run_orca(sc, sensing="exact")
    assert rep["reached_goal"] and rep["collisions"] == 0
    assert rep["min_clearance_m"] is None  # no obstacle at all
    v, a = 10.0, 3.0  # the default vehicle: max speed, at_max
    ideal_s = 100.0 / v + v / a  # rest to rest over 100 m: 13.33 s
    # the goal counts 2 m short (goal_radius_m); fastest possible from rest to 98 m:
    # v / a to top speed (16.7 m), the rest at 10 m/s: 3.33 + 8.13 = 11.47 s
    fastest_s = v / a + (98.0 - v * v / (2 * a)) / v
    assert fastest_s - 1e-6 <= rep["goal_time_s"] <= 1.2 * ideal_s
    assert abs(rep["goal_time_s"] - ideal_s) <= 0.2 * ideal_s
    assert rep["max_corridor_excursion_m"] == 0.0


def test_static_obstacle_on_the_centre_line_is_passed_in_exact_mode():
    sc = _scenario(
        [[0, 0], [120, 0]], [16.0], [{"kind": "static", "center_m": [60, 0], "radius_m": 1.5}]
    )
    rep = run_orca(sc, sensing="exact", trace=True)
    assert rep["reached_goal"] and rep["collisions"] == 0
    assert rep["min_clearance_m"] > 0.0
    tr = rep["trace"]
    beside = np.abs(tr["x_m"] - 60.0) < 1.0
    # passing the obstacle, the centre is off the line by at least the obstacle's radius
    # plus half the body width: 1.5 + 1.0
    assert beside.any() and np.abs(tr["y_m"][beside]).min() >= 2.5


def test_the_vehicle_limits_are_respected():
    sc = load_scenario(
        ROOT / "configs/scenarios/paper-fig20.toml"
    )  # corners, a crosser, an orbiter
    veh = sc.vehicle
    for sensing in ("exact", "sensor"):
        rep = run_orca(sc, sensing=sensing, trace=True)
        tr = rep["trace"]
        sp, w = tr["speed_m_s"], tr["yaw_rate_rad_s"]
        assert sp.min() >= 0.0 and sp.max() <= veh.max_speed_m_s + 1e-9
        dv_dt = np.diff(sp) / DT_S
        assert np.abs(dv_dt).max() <= veh.max_tangential_accel_m_s2 * 1.01
        v_step = np.maximum(sp[:-1], sp[1:])  # the highest speed held while turning
        w_lim = np.minimum(
            veh.max_yaw_rate_rad_s, veh.max_radial_accel_m_s2 / np.maximum(v_step, 1e-9)
        )
        assert (np.abs(w[:-1]) <= w_lim * 1.01).all()
        # the clamps are exercised, not idle: some steps turn and brake at the limits
        assert (np.abs(w[:-1]) >= 0.99 * w_lim).any()
        assert (np.abs(dv_dt) >= 0.99 * veh.max_tangential_accel_m_s2).any()
        # the judge (the simulator's TruthMonitor on every 0.01 s substep) agrees
        assert rep["max_tangential_accel_m_s2"] <= veh.max_tangential_accel_m_s2 * 1.01
        assert rep["max_radial_accel_m_s2"] <= veh.max_radial_accel_m_s2 * 1.01


def test_sensor_mode_does_not_know_an_obstacle_behind_the_vehicle():
    behind = [
        {"kind": "static", "center_m": [-10, 0], "radius_m": 1.0},  # 10 m behind the start
        # follows at 2 m/s, 15 m behind at the start: the vehicle only pulls away
        {"kind": "linear", "center_m": [-15, 3], "velocity_m_s": [2, 0], "radius_m": 1.0},
        {"kind": "static", "center_m": [50, 5], "radius_m": 1.0},  # ahead, off the line
    ]
    sc = _scenario([[0, 0], [100, 0]], [16.0], behind)
    sensed = run_orca(sc, sensing="sensor", trace=True)
    assert sensed["obstacles_known"] == [2]
    assert all(0 not in k and 1 not in k for k in sensed["trace"]["known"])
    assert run_orca(sc, sensing="exact")["obstacles_known"] == [0, 1, 2]
    assert sensed["reached_goal"] and sensed["collisions"] == 0


def test_sensor_memory_sector_extrapolation_and_forgetting():
    mem = SensorMemory(range_m=40.0, fov_deg=120.0, memory_s=3.0)
    east = 0.0  # heading, ENU rad
    # ahead (bearing 0), at 59 deg (inside the 60 deg half field), behind, out of range
    centres = np.array(
        [[10.0, 0.0], [10 * math.cos(1.03), 10 * math.sin(1.03)], [-5.0, 0.0], [41.0, 0.0]]
    )
    vels = np.array([[0.0, 2.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert mem.in_sector(0.0, 0.0, east, centres).tolist() == [True, True, False, False]
    known = mem.update(0.0, 0.0, 0.0, east, centres, vels)
    assert sorted(known) == [0, 1]
    # turned to face west: 0 and 1 left the sector (remembered, extrapolated), 2 entered it
    known = mem.update(2.0, 0.0, 0.0, math.pi, centres, vels)
    assert sorted(known) == [0, 1, 2]
    assert known[0][0] == pytest.approx([10.0, 4.0])  # last seen (10, 0) + 2 s x (0, 2 m/s)
    assert sorted(mem.update(3.0, 0.0, 0.0, math.pi, centres, vels)) == [0, 1, 2]  # 3 s: kept
    assert sorted(mem.update(3.05, 0.0, 0.0, math.pi, centres, vels)) == [2]  # past 3 s: dropped
    assert mem.ever_seen == {0, 1, 2}


@pytest.mark.parametrize(
    "center, radius, inside, why",
    [
        ((10.0, 0.0), 1.0, True, "straight ahead"),
        ((-10.0, 0.0), 1.0, False, "behind"),
        ((41.5, 0.0), 1.0, False, "its near side 40.5 m away: beyond the 40 m range"),
        ((40.5, 0.0), 1.0, True, "its near side 39.5 m away"),
        # 62 deg off the axis (the sector's edge is at 60): its edge reaches back
        # asin(1 / 10) = 5.7 deg, inside
        ((10 * math.cos(math.radians(62)), 10 * math.sin(math.radians(62))), 1.0, True, "edge"),
        ((10 * math.cos(math.radians(70)), 10 * math.sin(math.radians(70))), 1.0, False, "70 deg"),
        ((0.5, 0.0), 1.0, True, "over the sensor"),
    ],
)
def test_sensor_memory_with_radii_counts_any_part_of_the_disc(center, radius, inside, why):
    mem = SensorMemory(range_m=40.0, fov_deg=120.0, memory_s=3.0, radii_m=[radius])
    assert mem.in_sector(0.0, 0.0, 0.0, [center]).tolist() == [inside], why


def test_sensor_memory_keeps_each_obstacle_its_own_time():
    # a post kept for ever, a mover 3 s: both seen at t = 0, then the sensor turns away
    mem = SensorMemory(range_m=40.0, fov_deg=120.0, memory_s=[math.inf, 3.0])
    centres, vels = np.array([[10.0, 0.0], [20.0, 0.0]]), np.array([[0.0, 0.0], [-1.0, 0.0]])
    mem.update(0.0, 0.0, 0.0, 0.0, centres, vels)
    known = mem.update(100.0, 0.0, 0.0, math.pi, centres, vels)
    assert sorted(known) == [0]  # the mover, 100 s unseen, is forgotten; the post is not
    assert known[0][0] == pytest.approx([10.0, 0.0])
    assert mem.last_seen_s == {0: 0.0}


def test_sensor_memory_sees_only_the_visible_ones_in_the_sector():
    # both ahead in the sector; only the second visible (the first hidden behind it)
    mem = SensorMemory(range_m=40.0, fov_deg=120.0, memory_s=3.0)
    centres, vels = np.array([[20.0, 0.0], [10.0, 0.0]]), np.zeros((2, 2))
    assert sorted(mem.update(0.0, 0.0, 0.0, 0.0, centres, vels, visible=[False, True])) == [1]
    # visible does not reach out of the sector: behind the vehicle it is still unseen
    assert sorted(mem.update(1.0, 0.0, 0.0, math.pi, centres, vels, visible=[True, True])) == [1]
    assert sorted(mem.update(2.0, 0.0, 0.0, 0.0, centres, vels)) == [0, 1]  # no mask: sector


def test_corridor_is_a_clockwise_bounding_polygon():
    poly = corridor_polygon([[0, 0], [100, 0], [100, 50]], [10.0, 8.0])
    assert not poly.exterior.is_ccw  # RVO2 keeps agents inside a clockwise polygon
    # two stadia, overlapping near the corner: less than the sum of 100 x 10 + pi 5^2 and
    # 50 x 8 + pi 4^2, more than the first alone
    assert 100 * 10 + math.pi * 25 < poly.area < 100 * 10 + math.pi * 25 + 50 * 8 + math.pi * 16
    assert poly.contains(poly.representative_point())


def test_runs_are_deterministic_and_summarized():
    sc = load_scenario(ROOT / "configs/scenarios/moving/moving-crosser-perp-000.toml")
    a = run_orca(sc, sensing="sensor")
    b = run_orca(sc, sensing="sensor")
    assert a == b
    s = summarize([a, {**a, "collisions": 1, "reached_goal": False, "goal_time_s": None}])
    assert s["runs"] == 2 and s["collision_rate"] == 0.5  # 1 of 2 runs with a contact
    assert s["goal_rate"] == (0.5 if a["reached_goal"] else 0.0)


def test_unknown_sensing_is_refused():
    sc = _scenario([[0, 0], [50, 0]], [10.0])
    with pytest.raises(ValueError, match="sensing"):
        run_orca(sc, sensing="psychic")


def test_the_simulator_plant_drives_within_the_limits_too():
    sc = load_scenario(ROOT / "configs/scenarios/paper-fig20.toml")
    rep = run_orca(sc, sensing="exact", params=OrcaParams(plant="simulator"))
    veh = sc.vehicle
    assert rep["reached_goal"]
    assert rep["max_tangential_accel_m_s2"] <= veh.max_tangential_accel_m_s2 * 1.01
    assert rep["max_radial_accel_m_s2"] <= veh.max_radial_accel_m_s2 * 1.01
    assert rep["max_speed_m_s"] <= veh.max_speed_m_s
    # the lags (0.3 s speed, 0.15 s steering) make it a different run from the unicycle's
    assert rep["path_length_m"] != run_orca(sc, sensing="exact")["path_length_m"]
    with pytest.raises(ValueError, match="plant"):
        OrcaParams(plant="hovercraft")


def test_a_missing_pyrvo_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrvo", None)  # import pyrvo now raises ImportError
    with pytest.raises(ImportError, match=r"pip install -e '\.\[bench\]'"):
        run_orca(_scenario([[0, 0], [50, 0]], [10.0]), sensing="exact")
