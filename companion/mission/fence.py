"""The route's corridor as an autopilot inclusion fence (the backup when the companion dies).

ArduPilot Rover keeps obeying the last GUIDED setpoint for 3 s when setpoints
stop, so a companion that dies at speed lets the rover run on unguided. The
autopilot's own geofence backs the companion up: the corridor, grown by
``margin_m`` so that the companion's own driving never touches it, goes to the
autopilot as ONE inclusion polygon (``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION``
items of mission type ``MAV_MISSION_TYPE_FENCE``; param1 = vertex count,
lat/lon as ``MISSION_ITEM_INT`` x/y in degE7). A breach triggers ``FENCE_ACTION``
(HOLD when ``companion run --fence-enable`` set it).

The polygon (:func:`corridor_fence_polygon`): the union of one stadium per leg
(the leg inflated by half its width plus the margin: its rectangle and round
joints, the corridor S of :mod:`companion.plan.cells` grown by the margin),
holes filled (a fence polygon has none), simplified until it has at most
``max_vertices`` vertices. Simplifying with tolerance ``tol`` moves the
boundary by at most ``tol``, so the union is first grown by ``tol`` too: the
fence always contains the corridor grown by ``margin_m`` and lies inside the
corridor grown by ``margin_m + 2 tol``. The tolerance starts at 25 cm and
doubles until the vertex budget is met. ArduPilot stores fence items in its
fence storage, 8 bytes each (``AC_PolyFence_loader::max_items``: 84 items on a
Pixhawk, at most 255), so the default budget is 80.

Pure: numpy and shapely in, numpy out; no clock, no link.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import shapely
import shapely.geometry.polygon
import shapely.ops

from companion.link.codec import mavlink
from companion.mission.geodesy import LocalFrame
from companion.mission.items import MissionItem
from companion.settings import param

__all__ = [
    "FenceParams",
    "FenceError",
    "corridor_fence_polygon",
    "fence_items",
]

_TOL0_M = 0.25


class FenceError(ValueError):
    """No fence polygon can be made (a route without legs, a vertex budget too small)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class FenceParams:
    """The corridor fence the companion uploads to the autopilot (``[fence]``)."""

    upload: bool = param(
        True,
        doc="upload the route's corridor (grown by margin_m) as an inclusion polygon fence "
        "after each new mission; the autopilot's parameters are not changed (see "
        "companion run --fence-enable)",
    )
    margin_m: float = param(
        3.0,
        doc="the fence is the corridor grown by this much, so that the companion's own "
        "driving (escapes, braking arcs) never breaches it; keep it above Rover's "
        "AVOID_MARGIN (2 m) when AVOID_ENABLE uses the fence",
        unit="m",
        ge=0,
        le=100,
    )
    max_vertices: int = param(
        80,
        doc="vertex budget of the polygon (ArduPilot keeps fence storage / 8 bytes items: "
        "84 on a Pixhawk, at most 255)",
        ge=3,
        le=255,
    )


def corridor_fence_polygon(
    waypoints_m,
    widths_m,
    *,
    margin_m: float,
    max_vertices: int,
    lead_in_from_m=None,
    lead_in_half_width_m: float = 1.0,
) -> np.ndarray:
    """The inclusion polygon around a route's corridor, ENU metres.

    Parameters
    ----------
    waypoints_m
        (N, 2) centre-line vertices [east, north], m (N >= 2).
    widths_m
        (N-1,) full corridor width of each leg, m.
    margin_m
        Growth of the corridor, m.
    max_vertices
        Most vertices of the result (>= 3).
    lead_in_from_m
        Optional (2,) position, m, that must lie inside the fence too (the
        vehicle, when the mission loads outside the new corridor): the fence
        then also holds the straight strip from it to the nearest point of
        the corridor, ``lead_in_half_width_m + margin_m`` to each side.

    Returns
    -------
    numpy.ndarray
        (V, 2) vertices [east, north], m, counter-clockwise, not closed
        (the last vertex is not the first), 3 <= V <= ``max_vertices``.
    """
    w = np.asarray(waypoints_m, float).reshape(-1, 2)
    h = 0.5 * np.asarray(widths_m, float).reshape(-1)
    if w.shape[0] < 2 or h.shape[0] != w.shape[0] - 1:
        raise FenceError(f"need N >= 2 waypoints and N-1 widths, got {w.shape[0]}, {h.shape[0]}")
    if max_vertices < 3:
        raise FenceError(f"max_vertices must be >= 3, got {max_vertices}")
    legs = [shapely.LineString([w[i], w[i + 1]]) for i in range(len(h))]
    extra = None
    if lead_in_from_m is not None:
        p = shapely.Point(np.asarray(lead_in_from_m, float).reshape(2))
        corridor = shapely.union_all([leg.buffer(hi) for leg, hi in zip(legs, h, strict=True)])
        if not corridor.covers(p):
            q = shapely.ops.nearest_points(corridor, p)[0]
            extra = (shapely.LineString([p, q]), lead_in_half_width_m)
    tol = _TOL0_M
    for _ in range(40):
        parts = [
            leg.buffer(hi + margin_m + tol, quad_segs=8) for leg, hi in zip(legs, h, strict=True)
        ]
        if extra is not None:
            parts.append(extra[0].buffer(extra[1] + margin_m + tol, quad_segs=8))
        region = shapely.union_all(parts)
        if isinstance(region, shapely.MultiPolygon):  # cannot happen for joined legs; be safe
            region = max(region.geoms, key=lambda g: g.area)
        filled = shapely.Polygon(region.exterior)
        simple = filled.simplify(tol, preserve_topology=True)
        if isinstance(simple, shapely.Polygon) and not simple.is_empty and simple.is_valid:
            ring = shapely.geometry.polygon.orient(simple, sign=1.0).exterior
            xy = np.asarray(ring.coords, float)[:-1]
            if 3 <= len(xy) <= max_vertices:
                return xy
        tol *= 2.0
    raise FenceError(f"cannot fit the corridor into {max_vertices} vertices")


def fence_items(frame: LocalFrame, vertices_m) -> list[MissionItem]:
    """One inclusion polygon as fence mission items (seq 0..V-1, param1 = V).

    Parameters
    ----------
    frame
        The local frame of the vertices (the mission's, around home).
    vertices_m
        (V, 2) vertices [east, north], m.
    """
    xy = np.asarray(vertices_m, float).reshape(-1, 2)
    lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
    n = len(xy)
    return [
        MissionItem(
            seq=i,
            command=mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            frame=mavlink.MAV_FRAME_GLOBAL,
            autocontinue=0,
            param1=float(n),
            x_lat_deg=round(float(lat[i]) * 1e7) * 1e-7,
            y_lon_deg=round(float(lon[i]) * 1e7) * 1e-7,
            z_alt_m=0.0,
            mission_type=mavlink.MAV_MISSION_TYPE_FENCE,
        )
        for i in range(n)
    ]


#: What ``companion run --fence-enable`` sets on the autopilot (ArduPilot Rover's
#: documented parameters): (name, value or function of the current value, why).
#: ``FENCE_TYPE`` 4 is the bitmask bit 2, "Inclusion/Exclusion Circles+Polygons"
#: (Rover's default 6 adds the 300 m circle around home); ``FENCE_ACTION`` 2 is
#: Rover's "Hold" (its default 1, "RTL or Hold", would drive straight home through
#: whatever lies off the corridor); ``AVOID_ENABLE`` bit 0 "UseFence" makes Rover
#: slow and stop short of the fence by itself (GUIDED included), its other bits
#: (proximity sensor, beacons) are kept as they are.
ENABLE_PARAMS: tuple[tuple[str, object, str], ...] = (
    ("FENCE_ENABLE", 1.0, "fence on"),
    ("FENCE_TYPE", 4.0, "inclusion/exclusion polygons and circles only (no home circle)"),
    ("FENCE_ACTION", 2.0, "breach: HOLD"),
    ("AVOID_ENABLE", lambda current: float(int(current) | 1), "bit 0 UseFence added"),
)
