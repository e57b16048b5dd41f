"""DARPA RDDF files: units, which waypoint governs a segment, errors."""

import numpy as np
import pytest

from companion.mission.files import (
    FEET_TO_M,
    MPH_TO_M_S,
    MissionFormat,
    load_mission,
    mission_to_local,
    parse_mission,
)
from companion.mission.geodesy import LocalFrame
from companion.mission.items import MissionError

FRAME = LocalFrame(35.0, -117.0)
# local (east, north) of the waypoints, m
LOCAL = [(0.0, 0.0), (150.0, 20.0), (210.0, 140.0), (120.0, 260.0)]


def rddf_lines(lbo_ft, mph, *, phase_lines=False, sep=","):
    lat, lon, _ = FRAME.to_geodetic([p[0] for p in LOCAL], [p[1] for p in LOCAL])
    lines = []
    for k in range(len(LOCAL)):
        fields = [str(k + 1), f"{lat[k]:.7f}", f"{lon[k]:.7f}", f"{lbo_ft[k]:g}", f"{mph[k]:g}"]
        if phase_lines:
            fields += ["####", "####", "####"]
        lines.append(sep.join(fields))
    return lines


def test_rddf_units_and_segment_values(tmp_path):
    path = tmp_path / "race.rddf"
    # the last line's LBO (3 ft) and limit (0 mph, the finish) govern no segment
    path.write_text("\n".join(rddf_lines([25, 40, 12.5, 3], [15, 999, 7.5, 0])) + "\n")
    mf = load_mission(path, default_width_m=99.0)
    assert mf.format is MissionFormat.RDDF
    local = mission_to_local(mf)
    # 7 decimals of a degree: <= 0.56 cm per coordinate
    np.testing.assert_allclose(local.waypoints_m, LOCAL, atol=0.01)
    np.testing.assert_allclose(
        local.widths_m,
        [15.24, 24.384, 7.62],  # 2 * [25, 40, 12.5] ft * 0.3048 m/ft
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        local.speed_limits_m_s,
        [6.7056, 0.0, 3.3528],  # [15, none (999), 7.5] mph * 0.44704 m/s/mph
        rtol=1e-12,
    )
    # the route is stored as ordinary mission items with corridor items
    assert mf.items[0].seq == 0 and mf.items[0].command == 16
    assert sorted({it.command for it in mf.items}) == [16, 217]


def test_rddf_2004_layout_with_phase_lines_and_spaces(tmp_path):
    path = tmp_path / "qid.txt"
    text = "\n".join(rddf_lines([30, 30, 30, 30], [10, 10, 20, 0], phase_lines=True, sep=" , "))
    path.write_text(text + "\n")
    local = mission_to_local(load_mission(path, default_width_m=1.0))
    np.testing.assert_allclose(local.widths_m, [2 * 30 * FEET_TO_M] * 3, rtol=1e-12)
    np.testing.assert_allclose(
        local.speed_limits_m_s, [10 * MPH_TO_M_S, 10 * MPH_TO_M_S, 20 * MPH_TO_M_S], rtol=1e-12
    )


def test_single_waypoint_rddf_has_no_legs():
    mf = parse_mission("1,35.0,-117.0,10,5\n", default_width_m=3.0, format="rddf")
    local = mission_to_local(mf)
    assert local.waypoints_m.shape == (1, 2) and local.widths_m.shape == (0,)


GOOD = rddf_lines([25, 40, 12.5, 3], [15, 999, 7.5, 0])


def replace_field(line_index, field_index, value):
    lines = list(GOOD)
    fields = lines[line_index].split(",")
    fields[field_index] = value
    lines[line_index] = ",".join(fields)
    return "\n".join(lines)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (
            "\n".join(GOOD[:2] + ["3,35.0,-117.0,10"]),
            ["line 3", "5 comma-separated fields", "got 4"],
        ),
        (replace_field(1, 3, "wide"), ["line 2", "lateral boundary offset 'wide' is not a number"]),
        (replace_field(1, 0, "2a"), ["line 2", "waypoint number '2a' is not an integer"]),
        (replace_field(2, 1, "nan"), ["line 3", "latitude nan is not a finite number"]),
        (replace_field(2, 1, "91.5"), ["line 3", "latitude 91.5 deg out of range -90..90"]),
        (replace_field(2, 2, "-190"), ["line 3", "longitude -190.0 deg out of range -180..180"]),
        (replace_field(1, 3, "-4"), ["line 2", "lateral boundary offset -4.0 ft out of range"]),
        (replace_field(2, 0, "7"), ["line 3", "waypoint number 7 does not follow 2"]),
        (
            replace_field(1, 3, "0"),
            ["line 2", "lateral boundary offset 0.0 ft leaves no corridor", "waypoint 2 to 3"],
        ),
        (replace_field(0, 4, "0"), ["line 1", "speed limit 0.0 mph", "waypoint 1 to 2"]),
        (replace_field(0, 4, "inf"), ["line 1", "speed limit inf is not a finite number"]),
        ("# nothing here\n", ["no RDDF waypoints"]),
    ],
)
def test_malformed_rddf_names_line_and_field(tmp_path, text, words):
    path = tmp_path / "route.rddf"
    path.write_text(text + "\n")
    with pytest.raises(MissionError) as err:
        load_mission(path, default_width_m=5.0)
    message = str(err.value)
    assert "route.rddf" in message
    for w in words:
        assert w in message, message
