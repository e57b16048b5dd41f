"""The corridor fence polygon and its mission items (companion/mission/fence.py)."""

from pathlib import Path

import numpy as np
import pytest
import shapely

from companion.link.codec import Codec, mavlink
from companion.mission.fence import FenceError, corridor_fence_polygon, fence_items
from companion.mission.geodesy import LocalFrame
from companion.mission.scenario import load_scenario
from sitl.fence import GeoFence
from sitl.missions import FENCE, item_from_message, store_item

SCENARIOS = Path(__file__).resolve().parents[2] / "configs" / "scenarios"

M = mavlink
FRAME = LocalFrame(47.397742, 8.545594, 488.0)


def _lateral_points(wp, widths, offset_m):
    """Points ``offset_m`` to each side of each leg's middle, and the centre line."""
    out, centre = [], []
    for a, b, _w in zip(wp[:-1], wp[1:], widths, strict=True):
        d = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([-d[1], d[0]])
        mid = 0.5 * (a + b)
        out += [mid + nrm * offset_m, mid - nrm * offset_m]
        centre += [a + (b - a) * t for t in np.linspace(0, 1, 21)]
    return np.array(out), np.array(centre)


@pytest.mark.parametrize("name", ["paper-fig13", "hairpin", "narrow-corridor", "paper-fig8"])
def test_polygon_holds_the_corridor_grown_by_the_margin_and_no_more(name):
    m = load_scenario(SCENARIOS / f"{name}.toml").mission
    wp, widths = np.asarray(m.waypoints_m, float), np.asarray(m.widths_m, float)
    margin = 3.0
    poly_xy = corridor_fence_polygon(wp, widths, margin_m=margin, max_vertices=80)
    assert 3 <= len(poly_xy) <= 80
    poly = shapely.Polygon(poly_xy)
    assert poly.is_valid and poly.exterior.is_ccw
    corridor = shapely.union_all(
        [
            shapely.LineString([a, b]).buffer(0.5 * w)
            for a, b, w in zip(wp[:-1], wp[1:], widths, strict=True)
        ]
    )
    # the whole corridor grown by the margin (less the arcs' chord sag) is inside
    assert poly.covers(corridor.buffer(margin - 0.05))
    _, centre = _lateral_points(wp, widths, 0.0)
    assert all(poly.covers(shapely.Point(p)) for p in centre)
    # beyond the corridor + the margin + 2 x the simplification tolerance (0.25 m): outside
    checked = 0
    for a, b, w in zip(wp[:-1], wp[1:], widths, strict=True):
        far, _ = _lateral_points(np.array([a, b]), [w], 0.5 * w + margin + 0.6)
        for p in far:
            if corridor.distance(shapely.Point(p)) >= margin + 0.6 - 1e-6:  # no other leg there
                assert not poly.covers(shapely.Point(p)), (name, p)
                checked += 1
    assert checked >= len(widths)


def test_vertex_budget_is_met_by_simplifying_further():
    m = load_scenario(SCENARIOS / "long-route-50.toml").mission
    wp, widths = np.asarray(m.waypoints_m, float), np.asarray(m.widths_m, float)
    poly = shapely.Polygon(corridor_fence_polygon(wp, widths, margin_m=2.0, max_vertices=20))
    assert len(poly.exterior.coords) - 1 <= 20
    corridor = shapely.union_all(
        [
            shapely.LineString([a, b]).buffer(0.5 * w)
            for a, b, w in zip(wp[:-1], wp[1:], widths, strict=True)
        ]
    )
    assert poly.covers(corridor.buffer(2.0 - 0.05))  # never smaller than corridor + margin
    with pytest.raises(FenceError):
        corridor_fence_polygon(wp[:1], widths[:0], margin_m=2.0, max_vertices=20)


def test_a_vehicle_off_the_corridor_is_inside_the_fence_with_a_lead_in():
    wp = np.array([[0.0, 0.0], [100.0, 0.0]])
    here = np.array([40.0, -30.0])  # 25 m off a 10 m corridor
    plain = shapely.Polygon(corridor_fence_polygon(wp, [10.0], margin_m=2.0, max_vertices=40))
    led = shapely.Polygon(
        corridor_fence_polygon(
            wp, [10.0], margin_m=2.0, max_vertices=40, lead_in_from_m=here, lead_in_half_width_m=1.0
        )
    )
    assert not plain.covers(shapely.Point(here))
    assert led.buffer(-1.0).covers(shapely.LineString([here, [40.0, -5.0]]))


def test_items_round_trip_through_the_wire_and_the_autopilot_storage():
    m = load_scenario(SCENARIOS / "paper-fig13.toml").mission
    poly = corridor_fence_polygon(m.waypoints_m, m.widths_m, margin_m=3.0, max_vertices=80)
    items = fence_items(FRAME, poly)
    assert [it.seq for it in items] == list(range(len(poly)))
    assert {it.command for it in items} == {M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION}
    assert {it.param1 for it in items} == {float(len(poly))}
    assert {it.mission_type for it in items} == {M.MAV_MISSION_TYPE_FENCE}
    codec = Codec(1, 191)
    stored = []
    for it in items:
        raw = codec.encode(codec.mav.mission_item_int_encode(1, 1, **it.to_int_fields()))
        (msg,) = Codec(1, 1).decode(raw)
        assert msg.x == round(it.x_lat_deg * 1e7) and msg.y == round(it.y_lon_deg * 1e7)
        wire, result = item_from_message(msg)
        kept, result = store_item(wire, FENCE)
        assert result == M.MAV_MISSION_ACCEPTED
        stored.append(kept)
    fence = GeoFence(stored, FRAME)  # as the simulated autopilot reads them
    (back,) = fence.inclusion
    assert not (fence.exclusion or fence.circles_in or fence.circles_out)
    assert np.max(np.hypot(*(back - poly).T)) < 0.02  # degE7 is 1.1 cm
    assert not GeoFence(stored[:-1], FRAME).has_areas  # a truncated polygon is no fence
