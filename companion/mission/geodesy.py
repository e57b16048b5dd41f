"""Geodesy and frame conversions (pymap3d), never a hand-written flat-earth formula.

Frames:

* WGS84 geodetic: latitude, longitude in degrees, ellipsoid height in metres.
* Local ENU around an origin: x east, y north, z up (the planner's frame).
* Local NED (MAVLink ``MAV_FRAME_LOCAL_NED``): x north, y east, z down.

Yaw: ENU yaw is measured from east, counter-clockwise; NED yaw (MAVLink
``ATTITUDE.yaw``, compass heading) from north, clockwise:
``yaw_ned = pi/2 - yaw_enu``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pymap3d

__all__ = [
    "LocalFrame",
    "enu_to_ned",
    "ned_to_enu",
    "yaw_enu_to_ned",
    "yaw_ned_to_enu",
    "wrap_angle",
]


def wrap_angle(angle_rad):
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle_rad) + math.pi) % (2.0 * math.pi) - math.pi


def enu_to_ned(e, n, u=0.0):
    """(east, north, up) -> (north, east, down)."""
    return n, e, -np.asarray(u) if not np.isscalar(u) else -u


def ned_to_enu(n, e, d=0.0):
    """(north, east, down) -> (east, north, up)."""
    return e, n, -np.asarray(d) if not np.isscalar(d) else -d


def yaw_enu_to_ned(yaw_enu_rad):
    """ENU yaw (from east, CCW) -> NED yaw (from north, CW), wrapped to [-pi, pi)."""
    return wrap_angle(math.pi / 2.0 - np.asarray(yaw_enu_rad))


def yaw_ned_to_enu(yaw_ned_rad):
    """NED yaw (from north, CW) -> ENU yaw (from east, CCW), wrapped to [-pi, pi)."""
    return wrap_angle(math.pi / 2.0 - np.asarray(yaw_ned_rad))


@dataclasses.dataclass(frozen=True)
class LocalFrame:
    """A local tangent plane at a geodetic origin.

    Parameters
    ----------
    lat_deg, lon_deg : float
        Origin, degrees (WGS84).
    alt_m : float
        Origin ellipsoid height, m.
    """

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def to_enu(self, lat_deg, lon_deg, alt_m=None):
        """Geodetic -> local (east, north) in metres (arrays broadcast).

        ``alt_m`` defaults to the origin's height, so points on the ground map
        to up = 0.
        """
        h = self.alt_m if alt_m is None else alt_m
        lat_deg, lon_deg = np.asarray(lat_deg, float), np.asarray(lon_deg, float)
        e, n, _u = pymap3d.geodetic2enu(lat_deg, lon_deg, h, self.lat_deg, self.lon_deg, self.alt_m)
        return e, n

    def to_geodetic(self, east_m, north_m, up_m=0.0):
        """Local (east, north[, up]) in metres -> (lat_deg, lon_deg, alt_m)."""
        east_m, north_m = np.asarray(east_m, float), np.asarray(north_m, float)
        return pymap3d.enu2geodetic(east_m, north_m, up_m, self.lat_deg, self.lon_deg, self.alt_m)

    def to_ned(self, lat_deg, lon_deg, alt_m=None):
        """Geodetic -> local (north, east, down) in metres, MAVLink's LOCAL_NED."""
        h = self.alt_m if alt_m is None else alt_m
        lat_deg, lon_deg = np.asarray(lat_deg, float), np.asarray(lon_deg, float)
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, h, self.lat_deg, self.lon_deg, self.alt_m)
        return n, e, d
