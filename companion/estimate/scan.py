"""``OBSTACLE_DISTANCE`` geometry: a range scan plus the pose at scan time -> ENU points.

The message, as the simulator publishes it and as ArduPilot's
``AP_Proximity_MAV`` reads it:

* ``distances``: up to 72 ranges in cm, ray ``i`` at ``angle_offset + i *
  increment_f`` degrees (``increment``, whole degrees, when ``increment_f`` is
  0); a negative increment runs counter-clockwise. ArduPilot uses
  ``min(round(360 / |increment|), 72)`` rays; so does this module.
* ``frame``: ``MAV_FRAME_BODY_FRD`` (12): angles from the vehicle's heading,
  positive clockwise seen from above (front-right-down). ``MAV_FRAME_GLOBAL``
  (0) and ``MAV_FRAME_LOCAL_NED`` (1): angles from north, clockwise (compass).
* No return: ``65535`` (unknown / unused), ``0`` (ArduPilot ignores it), and any
  value below ``min_distance`` or above ``max_distance`` (``max_distance + 1``
  is the spec's "nothing there").
* What a ray without a return says of the space along it (``ScanPoints.blind``):
  ``65535`` and values above ``max_distance`` say "nothing within range" (the
  spec's ``max_distance + 1``; ArduPilot's sensors and the simulator send 65535
  for it), so the ray is free up to the maximum range. ``0`` (the spec: "the
  obstacle is practically touching the sensor") and values below
  ``min_distance`` say nothing: the ray is *blind*, neither an obstacle (a
  return at the sensor would be a wall inside the body that no later scan could
  see through) nor free space.
* A scan malformed as a whole is ``INVALID`` (no rays, the reason given):
  increment 0, not finite or beyond one turn; angle offset not finite; a frame
  other than the three above; an empty range window (``max_distance`` 0 or
  below ``min_distance``); no distances. Rays beyond one turn (a field of view
  over 360 deg) are not used.

ENU angles are counter-clockwise from east, so a body-FRD ray at ``a`` degrees
points along ``heading_enu - radians(a)``; a north-aligned one along
``pi/2 - radians(a)``. The sensor is taken to sit at the vehicle's reference
point (the pose's position).

This module does not import pymavlink: the link layer copies the message
fields into :class:`ObstacleDistanceScan`.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from companion.plan.types import frozen_array

__all__ = [
    "MAV_FRAME_GLOBAL",
    "MAV_FRAME_LOCAL_NED",
    "MAV_FRAME_BODY_FRD",
    "NO_RETURN_CM",
    "ObstacleDistanceScan",
    "ScanStatus",
    "ScanPoints",
    "scan_to_points",
]

MAV_FRAME_GLOBAL = 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
NO_RETURN_CM = 65535
_MAX_RAYS = 72
_NORTH_ALIGNED = (MAV_FRAME_GLOBAL, MAV_FRAME_LOCAL_NED)


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class ObstacleDistanceScan:
    """The fields of one ``OBSTACLE_DISTANCE`` message, in its own units.

    Attributes
    ----------
    t_s : time the scan was taken, s (the caller's clock, e.g. from ``time_usec``)
    distances_cm : ranges, cm (uint16 values; up to 72)
    increment_deg : angular step in whole degrees (used when ``increment_f_deg`` is 0)
    increment_f_deg : angular step, degrees (preferred when non-zero)
    angle_offset_deg : angle of ray 0, degrees (clockwise from the frame's x axis)
    min_distance_cm, max_distance_cm : valid range window, cm
    frame : MAV_FRAME of the angles (12 body FRD; 0 or 1 north-aligned)
    """

    t_s: float
    distances_cm: np.ndarray
    min_distance_cm: int
    max_distance_cm: int
    increment_deg: int = 0
    increment_f_deg: float = 0.0
    angle_offset_deg: float = 0.0
    frame: int = MAV_FRAME_BODY_FRD

    def __post_init__(self) -> None:
        d = frozen_array(self.distances_cm, dtype=np.int64)
        if d.ndim != 1:
            raise ValueError(f"distances_cm must be 1-D, got shape {d.shape}")
        object.__setattr__(self, "distances_cm", d)

    @property
    def step_deg(self) -> float:
        """The angular step in use (``increment_f`` if non-zero, else ``increment``), deg."""
        return (
            float(self.increment_f_deg)
            if self.increment_f_deg != 0.0
            else float(self.increment_deg)
        )


class ScanStatus(enum.StrEnum):
    OK = "ok"
    INVALID = "invalid"


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class ScanPoints:
    """One scan in the local ENU frame. Arrays have one entry per ray in use.

    Attributes
    ----------
    t_s : time of the scan, s
    status, reason : ``ScanStatus.OK``, or ``INVALID`` with why (then no rays)
    origin_m : (2,) sensor position, ENU m
    heading_rad : vehicle heading used for body-frame rays, ENU rad
    ray_angle_rad : (n,) direction of each ray, ENU rad (not wrapped)
    bearing_rad : (n,) direction relative to the heading, ENU rad (CCW positive)
    range_m : (n,) measured range, m (NaN without a return)
    valid : (n,) True where the ray has a return
    blind : (n,) True where the ray says nothing of the space along it (0 or below
        the window): neither a return nor free space (``None``: no ray is blind)
    points_m : (n, 2) return position, ENU m (NaN without a return)
    min_range_m, max_range_m : the scan's valid window, m
    step_rad : signed angular step between consecutive rays in ENU (CCW positive), rad
    """

    t_s: float
    status: ScanStatus
    reason: str
    origin_m: np.ndarray
    heading_rad: float
    ray_angle_rad: np.ndarray
    bearing_rad: np.ndarray
    range_m: np.ndarray
    valid: np.ndarray
    points_m: np.ndarray
    min_range_m: float
    max_range_m: float
    step_rad: float
    blind: np.ndarray | None = None

    @property
    def n_rays(self) -> int:
        return int(self.ray_angle_rad.shape[0])

    @property
    def hits_m(self) -> np.ndarray:
        """(k, 2) positions of the returns only, ENU m."""
        return self.points_m[self.valid]

    @property
    def sector_rad(self) -> tuple[float, float]:
        """(lowest, highest) bearing covered by the rays, relative to the heading, rad."""
        if self.n_rays == 0:
            return (0.0, 0.0)
        return (float(np.min(self.bearing_rad)), float(np.max(self.bearing_rad)))


def _invalid(scan: ObstacleDistanceScan, x_m: float, y_m: float, heading: float, why: str):
    empty = np.zeros(0)
    return ScanPoints(
        t_s=float(scan.t_s),
        status=ScanStatus.INVALID,
        reason=why,
        origin_m=frozen_array([x_m, y_m]),
        heading_rad=heading,
        ray_angle_rad=frozen_array(empty),
        bearing_rad=frozen_array(empty),
        range_m=frozen_array(empty),
        valid=frozen_array(np.zeros(0, bool), dtype=bool),
        points_m=frozen_array(np.zeros((0, 2))),
        min_range_m=0.01 * scan.min_distance_cm,
        max_range_m=0.01 * scan.max_distance_cm,
        step_rad=0.0,
    )


def scan_to_points(
    scan: ObstacleDistanceScan, x_m: float, y_m: float, heading_rad: float
) -> ScanPoints:
    """Convert a scan to ENU points using the vehicle pose at the scan's time.

    Parameters
    ----------
    scan : ObstacleDistanceScan
        The message fields.
    x_m, y_m : float
        Sensor (vehicle) position at ``scan.t_s``, ENU m.
    heading_rad : float
        Vehicle heading at ``scan.t_s``, ENU rad (ignored by north-aligned frames
        except for ``bearing_rad``).

    Returns
    -------
    ScanPoints
        ``status`` is ``INVALID`` (with a reason and no rays) for a scan
        malformed as a whole (see the module notes): an increment that is 0,
        not finite or beyond one turn, an angle offset that is not finite, an
        unsupported frame, an empty window, no distances.
    """
    x_m, y_m, heading = float(x_m), float(y_m), float(heading_rad)
    step = scan.step_deg
    if step == 0.0:
        return _invalid(scan, x_m, y_m, heading, "increment and increment_f are both 0")
    if not math.isfinite(step) or abs(step) > 360.0:
        return _invalid(scan, x_m, y_m, heading, f"increment {step} deg is not a ray step")
    if not math.isfinite(float(scan.angle_offset_deg)):
        return _invalid(scan, x_m, y_m, heading, "angle offset is not finite")
    if scan.distances_cm.shape[0] == 0:
        return _invalid(scan, x_m, y_m, heading, "no distances")
    if scan.frame not in (MAV_FRAME_BODY_FRD, *_NORTH_ALIGNED):
        return _invalid(scan, x_m, y_m, heading, f"unsupported frame {scan.frame}")
    if scan.max_distance_cm <= 0 or scan.max_distance_cm < scan.min_distance_cm:
        return _invalid(
            scan,
            x_m,
            y_m,
            heading,
            f"empty range window [{scan.min_distance_cm}, {scan.max_distance_cm}] cm",
        )
    n = min(int(360.0 / abs(step) + 0.5), _MAX_RAYS, scan.distances_cm.shape[0])
    d = scan.distances_cm[:n]
    frd_deg = scan.angle_offset_deg + step * np.arange(n)
    if scan.frame == MAV_FRAME_BODY_FRD:
        angle = heading - np.radians(frd_deg)
    else:
        angle = math.pi / 2.0 - np.radians(frd_deg)
    bearing = (angle - heading + math.pi) % (2.0 * math.pi) - math.pi
    valid = (
        (d != NO_RETURN_CM) & (d != 0) & (d >= scan.min_distance_cm) & (d <= scan.max_distance_cm)
    )
    blind = ~valid & (d != NO_RETURN_CM) & (d <= scan.max_distance_cm)
    rng = np.where(valid, 0.01 * d, np.nan)
    pts = np.column_stack([x_m + rng * np.cos(angle), y_m + rng * np.sin(angle)])
    return ScanPoints(
        t_s=float(scan.t_s),
        status=ScanStatus.OK,
        reason="",
        origin_m=frozen_array([x_m, y_m]),
        heading_rad=heading,
        ray_angle_rad=frozen_array(angle),
        bearing_rad=frozen_array(bearing),
        range_m=frozen_array(rng),
        valid=frozen_array(valid, dtype=bool),
        points_m=frozen_array(pts),
        min_range_m=0.01 * scan.min_distance_cm,
        max_range_m=0.01 * scan.max_distance_cm,
        step_rad=-math.radians(step),
        blind=frozen_array(blind, dtype=bool),
    )
