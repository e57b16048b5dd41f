"""Space the range sensor has seen free: the sensing horizon of the speed profile.

A path is only as safe as what is known about it. The obstacle map knows what the
sensor saw *occupied*; this module remembers what it saw *free*: for each recent
scan, the sector of its rays, each ray free up to its return (or up to the
scan's maximum range when it reports nothing within range; a blind ray, 0 or
below the window, frees nothing). A point counts as seen free when some
scan of the last ``memory_s`` seconds covered it:

* its bearing from that scan's origin falls within half a ray step of a ray
  (the field of view, whatever the sensor's sector);
* its distance from the origin is below that ray's free range (a return at
  ``r`` frees ``[0, r - occlusion_margin_m]``; behind it is the occlusion
  shadow; no return frees the whole range);
* or it lies within ``near_m`` of the origin (under the body, where a sensor on
  the vehicle's reference point cannot look).

The supervisor caps the speed so that the vehicle can brake to a stop before
the first point of its path that is not seen free (DESIGN.md, "Safety
invariants"): a corner or an obstacle that hides the next leg slows it before
it, not after.

Pure and deterministic: scans carry their time; :meth:`SeenSpace.seen` is asked
at a time. No clock is read.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from companion.estimate.scan import ScanPoints, ScanStatus
from companion.settings import param

__all__ = ["SeenSpaceParams", "SeenSpace"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class SeenSpaceParams:
    """How long and how generously free space seen by the sensor is remembered."""

    memory_s: float = param(
        3.0,
        doc="a point seen free within this time counts as free (static world between scans)",
        unit="s",
        gt=0,
    )
    occlusion_margin_m: float = param(
        0.5, doc="a return at r frees its ray up to r minus this", unit="m", ge=0
    )
    near_m: float = param(
        2.0,
        doc="points this close to a scan's origin count as seen (under and beside the body)",
        unit="m",
        ge=0,
    )
    max_scans: int = param(40, doc="at most this many recent scans are kept", gt=0, le=1000)


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class _Sector:
    t_s: float
    origin_m: np.ndarray  # (2,)
    ray0_rad: float  # ENU angle of ray 0
    step_rad: float  # signed ENU step between rays
    n: int
    free_m: np.ndarray  # (n,) free range of each ray


class SeenSpace:
    """The free space of the last few scans.

    Parameters
    ----------
    params : SeenSpaceParams, optional

    Examples
    --------
    >>> space = SeenSpace()
    >>> space.seen(np.array([[5.0, 0.0]]), t_s=0.0)  # nothing scanned yet
    array([False])
    """

    def __init__(self, params: SeenSpaceParams | None = None):
        self.params = params if params is not None else SeenSpaceParams()
        self._sectors: deque[_Sector] = deque(maxlen=self.params.max_scans)

    @property
    def empty(self) -> bool:
        """No scan has been added (or all were dropped)."""
        return not self._sectors

    @property
    def last_scan_s(self) -> float:
        """Time of the newest scan, s (-inf when none)."""
        return self._sectors[-1].t_s if self._sectors else -math.inf

    def add(self, points: ScanPoints) -> None:
        """Remember one scan (an invalid scan, or one without rays, frees nothing)."""
        if points.status is not ScanStatus.OK or points.n_rays == 0:
            return
        if not (math.isfinite(points.step_rad) and abs(points.step_rad) > 1e-9):
            return
        rng = np.asarray(points.range_m, float)
        valid = np.asarray(points.valid, bool) & np.isfinite(rng)
        free = np.where(
            valid,
            np.maximum(rng - self.params.occlusion_margin_m, 0.0),
            float(points.max_range_m),
        )
        if points.blind is not None:
            free = np.where(np.asarray(points.blind, bool), 0.0, free)  # says nothing
        if not math.isfinite(float(points.max_range_m)):
            return
        self._sectors.append(
            _Sector(
                t_s=float(points.t_s),
                origin_m=np.asarray(points.origin_m, float).reshape(2),
                ray0_rad=float(points.ray_angle_rad[0]),
                step_rad=float(points.step_rad),
                n=int(points.n_rays),
                free_m=free,
            )
        )

    def seen(self, xy_m: np.ndarray, *, t_s: float) -> np.ndarray:
        """Which of ``xy_m`` ((P, 2), ENU m) lie in space seen free since ``t_s - memory_s``.

        Returns
        -------
        (P,) bool array
        """
        xy = np.asarray(xy_m, float).reshape(-1, 2)
        out = np.zeros(xy.shape[0], bool)
        oldest = float(t_s) - self.params.memory_s
        near2 = self.params.near_m**2
        for sec in reversed(self._sectors):
            if sec.t_s < oldest:
                break
            todo = ~out
            if not todo.any():
                break
            d = xy[todo] - sec.origin_m
            dist = np.hypot(d[:, 0], d[:, 1])
            ang = np.arctan2(d[:, 1], d[:, 0])
            # ray index of the bearing: (angle - ray 0) / step, wrapped into one turn
            turn = 2.0 * math.pi
            rel = np.mod((ang - sec.ray0_rad) * math.copysign(1.0, sec.step_rad), turn)
            k = np.rint(rel / abs(sec.step_rad)).astype(np.int64)
            # rays near the end of the turn may be the last rays of a full circle
            k = np.where(k >= sec.n, np.rint((rel - turn) / abs(sec.step_rad)), k).astype(np.int64)
            inside = (k >= 0) & (k < sec.n)
            free = np.zeros(k.shape[0])
            free[inside] = sec.free_m[k[inside]]
            hit = (inside & (dist <= free)) | (dist * dist <= near2)
            out[np.flatnonzero(todo)[hit]] = True
        return out
