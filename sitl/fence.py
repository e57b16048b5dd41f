"""The simulated autopilot's geofence, as ArduPilot Rover's ``AC_Fence`` checks it.

:class:`GeoFence` holds the stored fence items (``MAV_MISSION_TYPE_FENCE``) in
the simulator's ENU frame: inclusion and exclusion polygons (``param1``
consecutive vertex items each) and inclusion and exclusion circles (``param1``
= radius, m). :meth:`GeoFence.breached` says which fences the vehicle's
position point is outside of, as a ``FENCE_TYPE`` bitmask:

* ``FENCE_TYPE`` bit 1 (2), the circle around home: breached at a distance
  from home of ``FENCE_RADIUS`` or more;
* bit 2 (4), the stored polygons and circles: breached outside any inclusion
  area (their intersection, ``FENCE_OPTIONS`` 0) or inside any exclusion area.

A polygon with fewer than 3 vertices or cut short is ignored (ArduPilot refuses
to load it). ``FENCE_MARGIN`` plays no part in a breach (ArduPilot uses it for
margin notices and avoidance only).
"""

from __future__ import annotations

import math

import numpy as np

from companion.link.codec import mavlink
from companion.mission.geodesy import LocalFrame

__all__ = ["GeoFence", "TYPE_CIRCLE", "TYPE_POLYGON", "fence_names"]

M = mavlink
TYPE_CIRCLE = 2
TYPE_POLYGON = 4


def fence_names(mask: int) -> str:
    """``Polygon fence``, ``Circle and Polygon fences`` (as ArduPilot's get_fence_names)."""
    names = [n for bit, n in ((TYPE_CIRCLE, "Circle"), (TYPE_POLYGON, "Polygon")) if mask & bit]
    if not names:
        return ""
    return " and ".join(names) + (" fences" if len(names) > 1 else " fence")


def _inside(poly: np.ndarray, x: float, y: float) -> bool:
    """Point in polygon (crossing number), the test ArduPilot's Polygon_outside makes."""
    xs, ys = poly[:, 0], poly[:, 1]
    xj, yj = np.roll(xs, 1), np.roll(ys, 1)
    cond = (ys > y) != (yj > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = (xj - xs) * (y - ys) / (yj - ys) + xs
    return bool(np.count_nonzero(cond & (x < xc)) % 2)


class GeoFence:
    """Fence areas from stored fence items (see the module docstring).

    Parameters
    ----------
    items
        The stored fence items (:class:`companion.mission.items.MissionItem`).
    frame
        The simulator's local frame.
    """

    def __init__(self, items, frame: LocalFrame):
        self.inclusion: list[np.ndarray] = []
        self.exclusion: list[np.ndarray] = []
        self.circles_in: list[tuple[float, float, float]] = []
        self.circles_out: list[tuple[float, float, float]] = []
        items = list(items)
        i = 0
        while i < len(items):
            it = items[i]
            cmd = it.command
            if cmd in (
                M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
            ):
                n = int(it.param1)
                group = items[i : i + max(n, 1)]
                if n >= 3 and len(group) == n and all(g.command == cmd for g in group):
                    e, nn = frame.to_enu([g.x_lat_deg for g in group], [g.y_lon_deg for g in group])
                    poly = np.column_stack([np.asarray(e, float), np.asarray(nn, float)])
                    is_in = cmd == M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                    (self.inclusion if is_in else self.exclusion).append(poly)
                i += max(n, 1)
                continue
            if cmd in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
                e, nn = frame.to_enu(it.x_lat_deg, it.y_lon_deg)
                c = (float(e), float(nn), float(it.param1))
                is_in = cmd == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
                (self.circles_in if is_in else self.circles_out).append(c)
            i += 1

    @property
    def has_areas(self) -> bool:
        """Any polygon or circle stored (ArduPilot's polygon fence is then 'present')."""
        return bool(self.inclusion or self.exclusion or self.circles_in or self.circles_out)

    def outside_areas(self, x_m: float, y_m: float) -> bool:
        """Outside an inclusion area or inside an exclusion area."""
        if any(not _inside(p, x_m, y_m) for p in self.inclusion):
            return True
        if any(_inside(p, x_m, y_m) for p in self.exclusion):
            return True
        if any(math.hypot(x_m - cx, y_m - cy) > r for cx, cy, r in self.circles_in):
            return True
        return any(math.hypot(x_m - cx, y_m - cy) < r for cx, cy, r in self.circles_out)

    def breached(
        self,
        x_m: float,
        y_m: float,
        *,
        fence_type: int,
        home_m: tuple[float, float],
        radius_m: float,
    ) -> int:
        """Bitmask of the enabled fence types (``fence_type``) the point breaches."""
        out = 0
        if fence_type & TYPE_CIRCLE and math.hypot(x_m - home_m[0], y_m - home_m[1]) >= radius_m:
            out |= TYPE_CIRCLE
        if fence_type & TYPE_POLYGON and self.has_areas and self.outside_areas(x_m, y_m):
            out |= TYPE_POLYGON
        return out

    def present(self, fence_type: int) -> int:
        """The enabled fence types that exist (the circle always; polygons once stored)."""
        mask = fence_type & TYPE_CIRCLE
        if fence_type & TYPE_POLYGON and self.has_areas:
            mask |= TYPE_POLYGON
        return mask
