"""Mission items <-> routes, and where a leg's corridor width lives."""

import math
import re

import pytest

from companion.link.codec import Codec, mavlink
from companion.mission.geodesy import LocalFrame
from companion.mission.items import (
    CORRIDOR_SCRIPT_ID,
    MissionError,
    MissionItem,
    geo_route_from_local,
    items_from_route,
    local_from_geo_route,
    route_from_items,
)

FRAME = LocalFrame(37.0, -122.0)
WPS = [(0.0, 0.0), (120.0, 0.0), (180.0, 90.0), (300.0, 90.0)]


def test_route_items_route_round_trip():
    g = geo_route_from_local(FRAME, WPS, [20.0, 16.0, 24.0])
    items = items_from_route(g)
    assert items[0].seq == 0 and items[0].command == mavlink.MAV_CMD_NAV_WAYPOINT
    assert [it.seq for it in items] == list(range(len(items)))
    back = route_from_items(items, default_width_m=10.0)
    assert back.widths_m == (20.0, 16.0, 24.0)
    xy, widths = local_from_geo_route(FRAME, back)
    assert xy.ravel().tolist() == pytest.approx([c for p in WPS for c in p], abs=1e-6)


def test_width_items_are_written_only_on_change_and_are_modal():
    g = geo_route_from_local(FRAME, WPS, [12.0, 12.0, 30.0])
    items = items_from_route(g)
    widths = [it.param2 for it in items if it.command == mavlink.MAV_CMD_DO_SEND_SCRIPT_MESSAGE]
    assert widths == [12.0, 30.0]
    assert route_from_items(items, 5.0).widths_m == (12.0, 12.0, 30.0)


def test_default_width_where_no_item_covers_a_leg():
    home = MissionItem(seq=0, command=16, frame=0, x_lat_deg=37.0, y_lon_deg=-122.0)
    wp1 = MissionItem(seq=1, command=16, x_lat_deg=37.001, y_lon_deg=-122.0)
    width = MissionItem(seq=2, command=217, frame=2, param1=float(CORRIDOR_SCRIPT_ID), param2=8.0)
    wp2 = MissionItem(seq=3, command=16, x_lat_deg=37.002, y_lon_deg=-122.0)
    # a script message for somebody else's script is not a width
    other = MissionItem(seq=4, command=217, frame=2, param1=1.0, param2=99.0)
    wp3 = MissionItem(seq=5, command=16, x_lat_deg=37.003, y_lon_deg=-122.0)
    r = route_from_items([home, wp1, width, wp2, other, wp3], default_width_m=10.0)
    assert r.widths_m == (10.0, 8.0, 8.0)
    assert r.item_seqs == (0, 1, 3, 5)


@pytest.mark.parametrize(
    ("bad", "words"),
    [
        (dict(param2=-1.0), "item 2: param2 (corridor width) must be > 0 m"),
        (dict(param2=math.nan), "item 2: param2 (corridor width) must be > 0 m"),
        (dict(param3=-3.0), "item 2: param3 (speed limit) must be >= 0 m/s"),
    ],
)
def test_bad_width_items_are_named(bad, words):
    home = MissionItem(seq=0, command=16, frame=0, x_lat_deg=37.0, y_lon_deg=-122.0)
    wp1 = MissionItem(seq=1, command=16, x_lat_deg=37.001, y_lon_deg=-122.0)
    fields = dict(seq=2, command=217, frame=2, param1=float(CORRIDOR_SCRIPT_ID), param2=8.0)
    fields.update(bad)
    with pytest.raises(MissionError, match=re.escape(words)):
        route_from_items([home, wp1, MissionItem(**fields)], 10.0)


def test_bad_waypoints_are_named():
    home = MissionItem(seq=0, command=16, frame=0, x_lat_deg=37.0, y_lon_deg=-122.0)
    local = MissionItem(seq=1, command=16, frame=mavlink.MAV_FRAME_LOCAL_NED)
    with pytest.raises(MissionError, match="item 1: frame"):
        route_from_items([home, local], 10.0)
    far = MissionItem(seq=1, command=16, x_lat_deg=91.0, y_lon_deg=0.0)
    with pytest.raises(MissionError, match="item 1: latitude"):
        route_from_items([home, far], 10.0)
    with pytest.raises(MissionError, match="empty"):
        route_from_items([], 10.0)


def test_mission_item_int_wire_round_trip():
    a, b = Codec(1, 1), Codec(1, 191)
    it = MissionItem(seq=3, command=16, x_lat_deg=37.0012345, y_lon_deg=-122.0054321, z_alt_m=2.5)
    msg = a.mav.mission_item_int_encode(1, 191, **it.to_int_fields())
    (r,) = b.decode(a.encode(msg))
    back = MissionItem.from_message(r)
    # degE7 carries 1e-7 deg (about 1 cm)
    assert back.x_lat_deg == pytest.approx(it.x_lat_deg, abs=1e-7)
    assert back.y_lon_deg == pytest.approx(it.y_lon_deg, abs=1e-7)
    assert (back.seq, back.command, back.z_alt_m) == (3, 16, 2.5)
