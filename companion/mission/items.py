"""Mission items and where a leg's corridor width lives in them.

A mission, as the MAVLink mission protocol moves it, is a list of
:class:`MissionItem` (the fields of ``MISSION_ITEM_INT``). Seq 0 is home, as on
ArduPilot. The route the planner drives is home followed by every
``MAV_CMD_NAV_WAYPOINT`` in order.

Corridor width convention
-------------------------
ArduPilot Rover stores only ``param1`` (the delay) of a ``NAV_WAYPOINT``; its
other params are gone once the mission is on the autopilot. The width of a leg
therefore lives in its own item, one ArduPilot stores in full and otherwise
ignores: ``MAV_CMD_DO_SEND_SCRIPT_MESSAGE`` (217) with

* ``param1`` = :data:`CORRIDOR_SCRIPT_ID` (9110), marking the item as ours,
* ``param2`` = full corridor width in metres of the legs that follow,
* ``param3`` = speed limit in m/s on those legs (0: none; from DARPA RDDF),
* ``param4`` = 0 (reserved).

Like ``DO_CHANGE_SPEED`` it is modal: it applies to the leg that begins at the
last navigation waypoint before it (home when it precedes them all) and to
every later leg, until the next such item. Legs before any width item take
the configured default width. Being an ordinary mission item, it survives
MAVProxy's ``wp load`` / ``wp save``, a QGC ``.plan`` and a round trip through
the autopilot.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.link.codec import mavlink
from companion.mission.geodesy import LocalFrame

__all__ = [
    "CORRIDOR_SCRIPT_ID",
    "MissionItem",
    "GeoRoute",
    "route_from_items",
    "items_from_route",
    "MissionError",
    "geo_route_from_local",
    "local_from_geo_route",
    "is_corridor_item",
    "check_corridor_item",
]

CORRIDOR_SCRIPT_ID = 9110

MAV_CMD_NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
MAV_CMD_DO_SEND_SCRIPT_MESSAGE = mavlink.MAV_CMD_DO_SEND_SCRIPT_MESSAGE

# Frames whose x/y are latitude/longitude.
_GLOBAL_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}


class MissionError(ValueError):
    """A mission cannot be turned into a route; the message names the item."""


@dataclasses.dataclass(frozen=True)
class MissionItem:
    """One mission item, as in ``MISSION_ITEM_INT`` but with lat/lon in degrees.

    ``x_lat_deg`` / ``y_lon_deg`` hold degrees for global frames (the wire
    carries degrees x 1e7) and the raw x/y otherwise.
    """

    seq: int
    command: int
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x_lat_deg: float = 0.0
    y_lon_deg: float = 0.0
    z_alt_m: float = 0.0
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    @property
    def is_global(self) -> bool:
        return self.frame in _GLOBAL_FRAMES

    def to_int_fields(self) -> dict:
        """Keyword arguments for ``mission_item_int_encode`` (without target ids)."""
        scale = 1e7 if self.is_global else 1.0
        return dict(
            seq=self.seq,
            frame=self.frame,
            command=self.command,
            current=self.current,
            autocontinue=self.autocontinue,
            param1=self.param1,
            param2=self.param2,
            param3=self.param3,
            param4=self.param4,
            x=int(round(self.x_lat_deg * scale)),
            y=int(round(self.y_lon_deg * scale)),
            z=self.z_alt_m,
            mission_type=self.mission_type,
        )

    @classmethod
    def from_message(cls, msg) -> MissionItem:
        """From a ``MISSION_ITEM_INT`` (x/y scaled by 1e7) or ``MISSION_ITEM`` message."""
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        frame = int(msg.frame)
        scale = 1e-7 if (is_int and frame in _GLOBAL_FRAMES) else 1.0
        return cls(
            seq=int(msg.seq),
            command=int(msg.command),
            frame=frame,
            current=int(msg.current),
            autocontinue=int(msg.autocontinue),
            param1=float(msg.param1),
            param2=float(msg.param2),
            param3=float(msg.param3),
            param4=float(msg.param4),
            x_lat_deg=float(msg.x) * scale,
            y_lon_deg=float(msg.y) * scale,
            z_alt_m=float(msg.z),
            mission_type=int(getattr(msg, "mission_type", 0)),
        )


@dataclasses.dataclass(frozen=True)
class GeoRoute:
    """A route on the globe: waypoints (deg) and per-leg width (m) and speed limit (m/s).

    ``speed_limits_m_s[i]`` is 0 where a leg has no limit of its own.
    ``item_seqs[j]`` is the mission seq of waypoint j (0 for home).
    """

    lat_deg: tuple[float, ...]
    lon_deg: tuple[float, ...]
    widths_m: tuple[float, ...]
    speed_limits_m_s: tuple[float, ...]
    item_seqs: tuple[int, ...]


def is_corridor_item(item: MissionItem) -> bool:
    """A width item: ``MAV_CMD_DO_SEND_SCRIPT_MESSAGE`` with ``param1`` the corridor id
    (a NaN ``param1``, QGC's null, is no corridor item)."""
    return (
        item.command == MAV_CMD_DO_SEND_SCRIPT_MESSAGE
        and math.isfinite(item.param1)
        and int(round(item.param1)) == CORRIDOR_SCRIPT_ID
    )


def check_corridor_item(
    item: MissionItem, where: str, width_name: str = "param2", limit_name: str = "param3"
) -> None:
    """Raise :class:`MissionError` unless a width item's width is > 0 m and its speed limit
    >= 0 m/s; ``where`` and the field names say where (``item 3``, ``line 4``)."""
    if not (math.isfinite(item.param2) and item.param2 > 0):
        raise MissionError(
            f"{where}: {width_name} (corridor width) must be > 0 m, got {item.param2!r}"
        )
    if not (math.isfinite(item.param3) and item.param3 >= 0):
        raise MissionError(
            f"{where}: {limit_name} (speed limit) must be >= 0 m/s, got {item.param3!r}"
        )


def _width_item(seq: int, width_m: float, speed_limit_m_s: float = 0.0) -> MissionItem:
    return MissionItem(
        seq=seq,
        command=MAV_CMD_DO_SEND_SCRIPT_MESSAGE,
        frame=mavlink.MAV_FRAME_MISSION,
        param1=float(CORRIDOR_SCRIPT_ID),
        param2=float(width_m),
        param3=float(speed_limit_m_s),
    )


def route_from_items(items: list[MissionItem], default_width_m: float) -> GeoRoute:
    """The route a mission describes: home (seq 0), then each NAV_WAYPOINT.

    Parameters
    ----------
    items
        The mission in seq order, seq 0 being home.
    default_width_m
        Width of legs that no corridor item covers, m.

    Raises
    ------
    MissionError
        Missing home, a waypoint in a non-global frame or with an impossible
        latitude/longitude, a width item with a width that is not a positive
        finite number. The message names the item's seq.
    """
    if not items:
        raise MissionError("mission is empty: no home item (seq 0)")
    if not (default_width_m > 0 and math.isfinite(default_width_m)):
        raise MissionError(f"default corridor width must be > 0 m, got {default_width_m!r}")
    lat, lon, seqs = [], [], []
    widths: list[float] = []
    limits: list[float] = []
    width, limit = default_width_m, 0.0
    for k, it in enumerate(items):
        is_home = k == 0
        if is_home or it.command == MAV_CMD_NAV_WAYPOINT:
            if not it.is_global:
                raise MissionError(
                    f"item {it.seq}: frame {it.frame} is not a global (lat/lon) frame"
                )
            if not (-90 <= it.x_lat_deg <= 90) or not (-180 <= it.y_lon_deg <= 180):
                raise MissionError(
                    f"item {it.seq}: latitude/longitude ({it.x_lat_deg}, {it.y_lon_deg}) "
                    "out of range"
                )
            if lat:
                widths.append(width)
                limits.append(limit)
            lat.append(it.x_lat_deg)
            lon.append(it.y_lon_deg)
            seqs.append(it.seq)
        elif is_corridor_item(it):
            check_corridor_item(it, f"item {it.seq}")
            width, limit = float(it.param2), float(it.param3)
            # A width item applies from the leg that begins at the last waypoint.
    return GeoRoute(tuple(lat), tuple(lon), tuple(widths), tuple(limits), tuple(seqs))


def items_from_route(route: GeoRoute, alt_m: float = 0.0) -> list[MissionItem]:
    """Mission items for a route: home, then per leg a width item and its waypoint.

    A width item is written only where the width or speed limit changes.
    """
    items = [
        MissionItem(
            seq=0,
            command=MAV_CMD_NAV_WAYPOINT,
            frame=mavlink.MAV_FRAME_GLOBAL,
            x_lat_deg=route.lat_deg[0],
            y_lon_deg=route.lon_deg[0],
            z_alt_m=alt_m,
        )
    ]
    last: tuple[float, float] | None = None
    for i in range(1, len(route.lat_deg)):
        cur = (route.widths_m[i - 1], route.speed_limits_m_s[i - 1])
        if cur != last:
            items.append(_width_item(len(items), *cur))
            last = cur
        items.append(
            MissionItem(
                seq=len(items),
                command=MAV_CMD_NAV_WAYPOINT,
                frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                x_lat_deg=route.lat_deg[i],
                y_lon_deg=route.lon_deg[i],
                z_alt_m=alt_m,
            )
        )
    return items


def geo_route_from_local(
    frame: LocalFrame,
    waypoints_m,
    widths_m,
    speed_limits_m_s=None,
) -> GeoRoute:
    """A :class:`GeoRoute` from local east-north waypoints (e.g. a scenario's mission)."""
    pts = [(float(e), float(n)) for e, n in waypoints_m]
    lat, lon, _ = frame.to_geodetic([p[0] for p in pts], [p[1] for p in pts])
    limits = tuple(speed_limits_m_s) if speed_limits_m_s is not None else (0.0,) * len(widths_m)
    return GeoRoute(
        tuple(float(v) for v in lat),
        tuple(float(v) for v in lon),
        tuple(float(w) for w in widths_m),
        tuple(float(v) for v in limits),
        tuple(range(len(pts))),
    )


def local_from_geo_route(frame: LocalFrame, route: GeoRoute):
    """(waypoints (N, 2) east-north m, widths (N-1,) m) of a :class:`GeoRoute` in ``frame``."""
    e, n = frame.to_enu(np.asarray(route.lat_deg), np.asarray(route.lon_deg))
    return np.column_stack([e, n]), np.asarray(route.widths_m, float)
