"""Scenario files: every shipped one loads; every bad field is refused by name."""

import copy
import math
import tomllib
from pathlib import Path

import pytest

from companion.mission.scenario import (
    ObstacleKind,
    ScenarioError,
    compass_deg_to_enu_rad,
    enu_rad_to_compass_deg,
    load_scenario,
    parse_scenario,
)

SCENARIOS = sorted(Path(__file__).parents[2].joinpath("configs", "scenarios").glob("*.toml"))
FIG20 = Path(__file__).parents[2] / "configs" / "scenarios" / "paper-fig20.toml"


def _fig20() -> dict:
    with FIG20.open("rb") as fh:
        return tomllib.load(fh)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    s = load_scenario(path)
    assert len(s.mission.widths_m) == len(s.mission.waypoints_m) - 1
    assert s.name


def test_the_required_scenarios_are_shipped():
    names = {load_scenario(p).name for p in SCENARIOS}
    for needed in ("paper-fig8", "paper-fig13", "paper-fig20", "hairpin", "narrow-corridor"):
        assert needed in names
    assert any(len(load_scenario(p).mission.waypoints_m) >= 50 for p in SCENARIOS)


def test_fig20_fields():
    s = load_scenario(FIG20)
    assert s.seed == 7
    assert s.mission.waypoints_m[1] == (120.0, 0.0)
    assert s.mission.widths_m == (20.0, 16.0, 24.0)
    assert s.vehicle.max_radial_accel_m_s2 == 5.0
    assert s.sensor.fov_deg == 120.0
    kinds = [o.kind for o in s.obstacles]
    assert kinds == [
        ObstacleKind.STATIC,
        ObstacleKind.STATIC,
        ObstacleKind.LINEAR,
        ObstacleKind.CIRCULAR,
    ]
    # compass 90 deg (east) is ENU yaw 0
    assert s.mission.start_heading_enu_rad == pytest.approx(0.0)


def test_start_defaults_to_the_first_waypoint_or_takes_start_m():
    s = load_scenario(FIG20)
    assert s.mission.start_m is None
    assert s.mission.start_xy_m == (0.0, 0.0)  # waypoints_m[0]
    d = copy.deepcopy(_fig20())
    d["mission"]["start_m"] = [30, 14.5]
    off = parse_scenario(d)
    assert off.mission.start_m == (30.0, 14.5) and off.mission.start_xy_m == (30.0, 14.5)
    # the heading still defaults along the first leg (here given: compass 90 = ENU 0)
    assert off.mission.start_heading_enu_rad == pytest.approx(0.0)


def test_obstacle_motion_closed_form():
    s = load_scenario(FIG20)
    lin, circ = s.obstacles[2], s.obstacles[3]
    assert lin.position_at(2.0) == pytest.approx((95.0, -14.0 + 2 * 1.5))  # center + v t
    # circular: orbit centre (240, 90), r 6, w 0.3, phase 0 -> at t = pi/0.3 the far side
    t = math.pi / 0.3
    assert circ.position_at(t) == pytest.approx((234.0, 90.0))
    vx, vy = circ.velocity_at(0.0)
    assert (vx, vy) == pytest.approx((0.0, 6 * 0.3))  # r w, tangential, CCW


def test_heading_conversions():
    assert compass_deg_to_enu_rad(0.0) == pytest.approx(math.pi / 2)  # north
    assert compass_deg_to_enu_rad(90.0) == pytest.approx(0.0)  # east
    assert enu_rad_to_compass_deg(math.pi) == pytest.approx(270.0)  # west
    for c in (0.0, 45.0, 181.0, 359.0):
        assert enu_rad_to_compass_deg(compass_deg_to_enu_rad(c)) == pytest.approx(c)


BAD = [
    (lambda d: d["obstacles"][1].update(radius_m=-1), "obstacles[1].radius_m", "> 0"),
    (lambda d: d["obstacles"][2].pop("velocity_m_s"), "obstacles[2].velocity_m_s", "linear"),
    (lambda d: d["mission"].update(widths_m=[1, 2]), "mission.widths_m", "one width per leg"),
    (lambda d: d["vehicle"].update(width_m="2"), "vehicle.width_m", "number"),
    (lambda d: d["vehicle"].update(widht_m=2), "vehicle.widht_m", "unknown field"),
    (lambda d: d.pop("mission"), "mission", "missing"),
    (lambda d: d["mission"].update(widths_m=[1, math.nan, 2]), "mission.widths_m[1]", "finite"),
    (lambda d: d["obstacles"][0].update(kind="flying"), "obstacles[0].kind", "one of"),
    (lambda d: d["mission"].update(waypoints_m=[[0, 0]], widths_m=[]), "waypoints_m", "at least 2"),
    (lambda d: d["sensor"].update(fov_deg=400), "sensor.fov_deg", "<= 360"),
    (lambda d: d["origin"].update(lat_deg=95), "origin.lat_deg", "<= 90"),
    (lambda d: d["mission"].update(waypoints_m=[[0, 0], [1]], widths_m=[2]), "waypoints_m[1]", "2"),
    (lambda d: d["mission"].update(start_m=[1.0]), "mission.start_m", "2 elements"),
    (lambda d: d["mission"].update(start_m=[0, math.inf]), "mission.start_m[1]", "finite"),
    (lambda d: d["mission"].update(start_m="here"), "mission.start_m", "array"),
]


@pytest.mark.parametrize(("mutate", "field", "words"), BAD)
def test_bad_fields_are_named(mutate, field, words):
    d = copy.deepcopy(_fig20())
    mutate(d)
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(d, source="fig20.toml")
    text = str(exc.value)
    assert field in text and words in text and text.startswith("fig20.toml: ")


def test_unreadable_files(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)
