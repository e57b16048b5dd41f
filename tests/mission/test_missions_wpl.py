"""QGC WPL 110 files: reading, writing, widths, and readable errors."""

import math

import numpy as np
import pytest

from companion.mission.files import (
    MissionFormat,
    load_mission,
    mission_to_local,
    save_wpl,
)
from companion.mission.items import CORRIDOR_SCRIPT_ID, MissionError, MissionItem

# WGS84
A_M = 6378137.0
F = 1 / 298.257223563
E2 = F * (2 - F)

LAT0, LON0 = 47.3977, 8.5456


def geodetic_offset(east_m, north_m, lat0=LAT0, lon0=LON0):
    """(lat, lon) of a point east/north of (lat0, lon0), closed form on the ellipsoid.

    Meridian radius M and prime-vertical radius N at lat0; for offsets of ~100 m
    the neglected terms (curvature of the parallel, tangent-plane drop) are of
    order d^2 / R = 100^2 / 6.4e6 m, about 2 mm.
    """
    phi = math.radians(lat0)
    w = 1 - E2 * math.sin(phi) ** 2
    m_radius = A_M * (1 - E2) / w**1.5
    n_radius = A_M / math.sqrt(w)
    return (
        lat0 + math.degrees(north_m / m_radius),
        lon0 + math.degrees(east_m / (n_radius * math.cos(phi))),
    )


def wpl_line(seq, frame, command, p=(0, 0, 0, 0), xyz=(0, 0, 0), current=0, auto=1, sep="\t"):
    fields = [seq, current, frame, command, *p, *xyz, auto]
    return sep.join(str(f) for f in fields)


# local (east, north) of the hand-written mission, m
LOCAL = [(0.0, 0.0), (100.0, 0.0), (100.0, 80.0), (20.0, 110.0)]


def hand_written_wpl(widths=(None, 14.0, None), limits=(0.0, 3.5, 0.0), sep="\t"):
    """A mission as MAVProxy would save it: home, a corridor item where given, waypoints."""
    lines = ["QGC WPL 110", "# home"]
    lat, lon = geodetic_offset(*LOCAL[0])
    lines.append(wpl_line(0, 0, 16, xyz=(lat, lon, 488.0), current=1, sep=sep))
    seq = 1
    for k, (e, n) in enumerate(LOCAL[1:]):
        if widths[k] is not None:
            p = (CORRIDOR_SCRIPT_ID, widths[k], limits[k], 0)
            lines.append(wpl_line(seq, 2, 217, p=p, sep=sep))
            seq += 1
        lat, lon = geodetic_offset(e, n)
        lines.append(wpl_line(seq, 3, 16, xyz=(f"{lat:.8f}", f"{lon:.8f}", 0.0), sep=sep))
        seq += 1
    return "\n".join(lines) + "\n"


def same_items(a, b):
    """Items equal field by field, NaN equal to NaN."""
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for f in x.__dataclass_fields__:
            vx, vy = getattr(x, f), getattr(y, f)
            if isinstance(vx, float) and math.isnan(vx):
                assert isinstance(vy, float) and math.isnan(vy), (x.seq, f)
            else:
                assert vx == vy, (x.seq, f, vx, vy)


@pytest.mark.parametrize("sep", ["\t", " ", "  \t "])
def test_parse_hand_written_wpl_to_local_metres(tmp_path, sep):
    path = tmp_path / "mission.txt"
    path.write_text(hand_written_wpl(sep=sep))
    mf = load_mission(path, default_width_m=9.0)
    assert mf.format is MissionFormat.WPL
    assert [it.seq for it in mf.items] == list(range(5))  # home, wp, width, wp, wp
    assert mf.origin.lat_deg == pytest.approx(LAT0, abs=1e-12)
    assert mf.origin.alt_m == 488.0
    local = mission_to_local(mf)
    # 1 cm: the file carries 1e-8 deg (1.1 mm) and the oracle ~2 mm
    np.testing.assert_allclose(local.waypoints_m, LOCAL, atol=0.01)
    # leg 0 has no corridor item before it: default; the item after waypoint 1
    # applies from waypoint 1 on (modal)
    assert local.widths_m.tolist() == [9.0, 14.0, 14.0]
    assert local.speed_limits_m_s.tolist() == [0.0, 3.5, 3.5]
    assert mf.route.item_seqs == (0, 1, 3, 4)
    assert not local.waypoints_m.flags.writeable


def test_no_width_items_gives_default_width_on_every_leg(tmp_path):
    path = tmp_path / "plain.waypoints"
    path.write_text(hand_written_wpl(widths=(None, None, None)))
    local = mission_to_local(load_mission(path, default_width_m=7.5))
    assert local.widths_m.tolist() == [7.5, 7.5, 7.5]
    assert local.speed_limits_m_s.tolist() == [0.0, 0.0, 0.0]


def test_per_leg_widths_survive_write_and_read(tmp_path):
    src = tmp_path / "src.txt"
    src.write_text(hand_written_wpl(widths=(6.0, 14.0, 30.0), limits=(2.0, 0.0, 4.25)))
    mf = load_mission(src, default_width_m=99.0)
    assert mf.route.widths_m == (6.0, 14.0, 30.0)
    out = save_wpl(mf.items, tmp_path / "out.waypoints")
    back = load_mission(out, default_width_m=1.0)  # another default: widths come from items
    assert back.route.widths_m == (6.0, 14.0, 30.0)
    assert back.route.speed_limits_m_s == (2.0, 0.0, 4.25)


def test_wpl_round_trip_is_exact(tmp_path):
    src = tmp_path / "src.txt"
    text = hand_written_wpl()
    # a DO_CHANGE_SPEED as MAVSDK writes it (NaN in param4 and z) and an odd float
    text += wpl_line(5, 2, 178, p=(1, 2.5, -1, "nan"), xyz=(0, 0, "nan")) + "\n"
    text += wpl_line(6, 3, 16, p=(0.1, 0, 0, 0), xyz=(47.398, 8.5461234567891234, 1e-05)) + "\n"
    src.write_text(text)
    first = load_mission(src, default_width_m=5.0)
    out1 = save_wpl(first.items, tmp_path / "a.waypoints")
    second = load_mission(out1, default_width_m=5.0)
    same_items(first.items, second.items)
    assert second.items[6].y_lon_deg == 8.5461234567891234  # bit-identical double
    assert math.isnan(second.items[5].param4) and math.isnan(second.items[5].z_alt_m)
    # writing again gives the same text
    out2 = save_wpl(second.items, tmp_path / "b.waypoints")
    assert out1.read_text() == out2.read_text()
    assert out1.read_text().splitlines()[0] == "QGC WPL 110"
    assert "\t" in out1.read_text().splitlines()[1]  # QGroundControl splits on tabs only


def test_content_beats_extension(tmp_path):
    path = tmp_path / "looks-like.plan"
    path.write_text(hand_written_wpl())
    assert load_mission(path, default_width_m=5.0).format is MissionFormat.WPL


HOME = "0\t0\t0\t16\t0\t0\t0\t0\t47.3977\t8.5456\t0\t1"
WP = "{i}\t0\t3\t16\t0\t0\t0\t0\t47.3980\t8.5460\t0\t1"


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("QGC WPL 100\n" + HOME, ["line 1", "'QGC WPL 100' is not supported"]),
        ("QGC WPL 120\n" + HOME, ["line 1", "only 'QGC WPL 110'"]),
        ("hello\n" + HOME, ["line 1", "bad header 'hello'"]),
        ("QGC WPL 110\n", ["no mission items"]),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t47.3977\t8.5456\t0", ["line 2", "12 fields", "11"]),
        (
            "QGC WPL 110\n" + HOME + "\n" + WP.format(i=1) + "\t7",
            ["line 3", "12 fields", "got 13"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n" + WP.format(i=1).replace("47.3980", "abc"),
            ["line 3", "latitude 'abc' is not a number"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n" + WP.format(i=1).replace("47.3980", "nan"),
            ["line 3", "latitude nan is not a number"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n" + WP.format(i=1).replace("8.5460", "inf"),
            ["line 3", "longitude inf is not a finite number"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n" + WP.format(i=1) + "\n"
            f"{WP.format(i=2).replace('47.3980', '123.0')}",
            ["line 4", "latitude 123.0 out of range -90..90"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n" + WP.format(i=1).replace("8.5460", "-181"),
            ["line 3", "longitude -181.0 out of range -180..180"],
        ),
        ("QGC WPL 110\n" + HOME + "\n" + WP.format(i=2), ["line 3", "index 2 out of order"]),
        (
            "QGC WPL 110\n" + HOME.replace("\t16\t", "\t16.0\t"),
            ["line 2", "command '16.0' is not an integer"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n" + WP.format(i=1).replace("\t0\t3\t", "\t2\t3\t"),
            ["line 3", "current must be 0 or 1"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n" + WP.format(i=1).replace("\t0\t3\t", "\t0\t1\t"),
            ["line 3", "frame 1 (MAV_FRAME_LOCAL_NED) is not a global"],
        ),
        (
            "QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1",
            ["line 2", "home at latitude 0, longitude 0"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n1\t0\t2\t217\t9110\t-4\t0\t0\t0\t0\t0\t1",
            ["line 3", "param2 (corridor width) must be > 0 m, got -4.0"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n1\t0\t2\t217\t9110\tnan\t0\t0\t0\t0\t0\t1",
            ["line 3", "param2 (corridor width)"],
        ),
        (
            "QGC WPL 110\n" + HOME + "\n1\t0\t2\t217\t9110\t8\t-1\t0\t0\t0\t0\t1",
            ["line 3", "param3 (speed limit) must be >= 0 m/s"],
        ),
    ],
)
def test_malformed_wpl_names_file_line_and_field(tmp_path, text, words):
    path = tmp_path / "mission.txt"
    path.write_text(text + "\n")
    with pytest.raises(MissionError) as err:
        load_mission(path, default_width_m=5.0)
    message = str(err.value)
    assert "mission.txt" in message
    for w in words:
        assert w in message, message


def test_comments_and_blank_lines_do_not_shift_line_numbers(tmp_path):
    path = tmp_path / "mission.txt"
    bad = WP.format(i=1).replace("47.3980", "91")
    path.write_text("QGC WPL 110\n# home\n" + HOME + "\n\n" + bad + "\n")
    with pytest.raises(MissionError, match=r"mission.txt line 5: latitude 91.0 out of range"):
        load_mission(path, default_width_m=5.0)


def test_missing_empty_and_binary_files(tmp_path):
    with pytest.raises(MissionError, match="cannot read mission file"):
        load_mission(tmp_path / "nope.txt", default_width_m=5.0)
    (tmp_path / "empty.txt").write_text("")
    with pytest.raises(MissionError, match="empty.txt: file is empty"):
        load_mission(tmp_path / "empty.txt", default_width_m=5.0)
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00\x01garbage")
    with pytest.raises(MissionError, match="not a text file"):
        load_mission(tmp_path / "bin.txt", default_width_m=5.0)
    (tmp_path / "what.dat").write_text("just some words\n")
    with pytest.raises(MissionError, match="cannot tell the mission format"):
        load_mission(tmp_path / "what.dat", default_width_m=5.0)


@pytest.mark.parametrize("bad", [0.0, -2.0, math.nan, math.inf])
def test_bad_default_width_is_refused(tmp_path, bad):
    path = tmp_path / "m.txt"
    path.write_text(hand_written_wpl())
    with pytest.raises(MissionError, match="default corridor width must be > 0 m"):
        load_mission(path, default_width_m=bad)


def test_writer_refuses_items_out_of_order_or_invalid(tmp_path):
    home = MissionItem(seq=0, command=16, frame=0, x_lat_deg=LAT0, y_lon_deg=LON0)
    wp = MissionItem(seq=2, command=16, x_lat_deg=LAT0 + 0.001, y_lon_deg=LON0)
    with pytest.raises(MissionError, match="item 1: seq 2 out of order, expected 1"):
        save_wpl([home, wp], tmp_path / "x.txt")
    far = MissionItem(seq=1, command=16, x_lat_deg=95.0, y_lon_deg=LON0)
    with pytest.raises(MissionError, match="item 1: x_lat_deg 95.0 out of range"):
        save_wpl([home, far], tmp_path / "x.txt")
    with pytest.raises(MissionError, match="empty mission"):
        save_wpl([], tmp_path / "x.txt")
    assert not (tmp_path / "x.txt").exists()
