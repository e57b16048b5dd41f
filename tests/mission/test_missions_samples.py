"""Shipped scenarios and sample mission files: export, read back, stay in sync."""

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

from companion.mission.files import (
    MPH_TO_M_S,
    MissionFormat,
    load_mission,
    mission_to_local,
    scenario_to_items,
    write_scenario_missions,
)
from companion.mission.geodesy import LocalFrame
from companion.mission.items import MAV_CMD_DO_SEND_SCRIPT_MESSAGE, MAV_CMD_NAV_WAYPOINT
from companion.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "configs" / "scenarios").glob("*.toml"))
MISSIONS = ROOT / "configs" / "missions"


def _make_samples():
    spec = importlib.util.spec_from_file_location(
        "make_samples", Path(__file__).with_name("make_samples.py")
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("scenario_path", SCENARIOS, ids=lambda p: p.stem)
def test_scenario_exports_read_back_to_its_waypoints(tmp_path, scenario_path):
    scenario = load_scenario(scenario_path)
    paths = write_scenario_missions(scenario, tmp_path / "out")
    assert set(paths) == {"wpl", "plan"}
    assert paths["wpl"].name == f"{scenario.name}.waypoints"
    for kind, fmt in (("wpl", MissionFormat.WPL), ("plan", MissionFormat.PLAN)):
        mf = load_mission(paths[kind], default_width_m=1.0)
        assert mf.format is fmt
        local = mission_to_local(mf)  # origin = home = the scenario's first waypoint
        np.testing.assert_allclose(local.waypoints_m, scenario.mission.waypoints_m, atol=0.01)
        assert tuple(local.widths_m) == scenario.mission.widths_m
        assert not local.speed_limits_m_s.any()


def test_scenario_items_layout():
    scenario = load_scenario(ROOT / "configs" / "scenarios" / "hairpin.toml")
    items = scenario_to_items(scenario)
    # home, one width item (both legs 12 m), two waypoints
    assert [it.command for it in items] == [
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_NAV_WAYPOINT,
    ]
    assert items[0].x_lat_deg == pytest.approx(scenario.origin.lat_deg, abs=1e-12)
    assert items[1].param2 == 12.0


def test_explicit_frame_moves_the_local_origin(tmp_path):
    scenario = load_scenario(ROOT / "configs" / "scenarios" / "paper-fig20.toml")
    mf = load_mission(write_scenario_missions(scenario, tmp_path)["wpl"], default_width_m=1.0)
    second = mf.route
    frame = LocalFrame(second.lat_deg[1], second.lon_deg[1])  # waypoint 1 = (120, 0)
    local = mission_to_local(mf, frame=frame)
    # shifted by (120, 0); the two tangent planes 120 m apart differ by a rotation
    # of ~120 m / 6.4e6 m * sin(37 deg), i.e. < 1 cm over this 300 m route
    expected = np.asarray(scenario.mission.waypoints_m) - [120.0, 0.0]
    np.testing.assert_allclose(local.waypoints_m, expected, atol=0.01)


def _to_nanodegrees(text: str) -> str:
    """The text with every decimal number rounded to 9 places (1e-9 deg is 0.1 mm): the
    geodesy's last digits (1e-11 deg) differ between numpy / pymap3d releases."""
    return re.sub(r"-?\d+\.\d+(?:[eE][-+]?\d+)?", lambda m: f"{float(m.group()):.9f}", text)


def test_samples_are_in_sync_with_their_generator(tmp_path):
    written = _make_samples().write_samples(tmp_path)
    assert {p.name for p in written} <= {p.name for p in MISSIONS.iterdir()}
    for p in written:
        shipped, now = (MISSIONS / p.name).read_text(), p.read_text()
        assert _to_nanodegrees(shipped) == _to_nanodegrees(now), p.name


@pytest.mark.parametrize("name", ["paper-fig20.waypoints", "paper-fig20.plan", "paper-fig20.rddf"])
def test_shipped_fig20_samples_match_the_scenario(name):
    scenario = load_scenario(ROOT / "configs" / "scenarios" / "paper-fig20.toml")
    mf = load_mission(MISSIONS / name, default_width_m=1.0)
    local = mission_to_local(mf)
    # 1 cm: the RDDF carries 7 decimals of a degree (<= 0.56 cm per coordinate)
    np.testing.assert_allclose(local.waypoints_m, scenario.mission.waypoints_m, atol=0.01)
    # RDDF: LBO in feet with 4 decimals, e.g. 2 * 32.8084 ft * 0.3048 = 20.0000 m
    np.testing.assert_allclose(local.widths_m, scenario.mission.widths_m, atol=1e-4)
    if mf.format is MissionFormat.RDDF:
        np.testing.assert_allclose(
            local.speed_limits_m_s, [20 * MPH_TO_M_S, 10 * MPH_TO_M_S, 0.0], rtol=1e-12
        )
    if mf.format is MissionFormat.PLAN:
        (fence,) = mf.geofence["polygons"]
        assert fence["inclusion"] is True and len(fence["polygon"]) == 4


def test_shipped_hairpin_sample_matches_the_scenario():
    scenario = load_scenario(ROOT / "configs" / "scenarios" / "hairpin.toml")
    local = mission_to_local(load_mission(MISSIONS / "hairpin.waypoints", default_width_m=1.0))
    np.testing.assert_allclose(local.waypoints_m, scenario.mission.waypoints_m, atol=0.01)
    assert local.widths_m.tolist() == [12.0, 12.0]
