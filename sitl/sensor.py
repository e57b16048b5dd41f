"""The 2D range sensor and its ``OBSTACLE_DISTANCE`` geometry.

What it sees: ``num_rays`` rays from the rover's centre (the truth position,
the point the published position estimates), spread evenly over the field of
view and bisected by the heading, each cast against every obstacle's circle
(its body radius). The corridor walls are not seen: the corridor is known to
the companion from the mission. A ray's range is the distance to the first
circle it enters (0 when the centre is inside a circle) plus white noise of
``noise.range_sigma_m``; beyond ``range_m`` there is no return.

Message geometry (what the companion relies on):

* ``frame = MAV_FRAME_BODY_FRD``; angles in degrees, positive clockwise (to
  the right) from the heading;
* ray ``i`` points at ``angle_offset + i * increment_f`` with
  ``angle_offset = -fov/2`` and ``increment_f = fov / (num_rays - 1)``
  (``increment_f = 0``, ``angle_offset = 0`` for a single ray);
  ``increment = round(increment_f)`` (0 when below 1 degree);
* ``distances`` in cm (uint16), 72 of them: a ray without a return within
  ``range_m``, and the entries beyond ``num_rays``, are 65535;
  ``min_distance = 20`` cm (closer returns are reported as 20),
  ``max_distance = range_m`` in cm;
* ``time_usec`` = simulated time.
"""

from __future__ import annotations

import math
import random

import numpy as np

from companion.mission.scenario import SensorSpec

__all__ = ["RangeSensor", "NO_RETURN_CM", "MIN_DISTANCE_CM", "MAX_RAYS"]

NO_RETURN_CM = 65535
MIN_DISTANCE_CM = 20
MAX_RAYS = 72


class RangeSensor:
    """Ray-casts a sector against circles; builds ``OBSTACLE_DISTANCE`` fields."""

    def __init__(self, spec: SensorSpec, range_sigma_m: float, rng: random.Random):
        self.spec = spec
        self.range_sigma_m = range_sigma_m
        self.rng = rng
        n = spec.num_rays
        self.num_rays = n
        if n > 1:
            self.increment_deg = spec.fov_deg / (n - 1)
            self.angle_offset_deg = -0.5 * spec.fov_deg
        else:
            self.increment_deg = 0.0
            self.angle_offset_deg = 0.0
        #: ray bearings from the heading, clockwise positive (FRD), rad
        self.bearings_rad = np.radians(self.angle_offset_deg + self.increment_deg * np.arange(n))
        self.max_distance_cm = min(int(round(spec.range_m * 100.0)), NO_RETURN_CM - 1)

    @property
    def increment_int_deg(self) -> int:
        v = int(round(self.increment_deg))
        return v if 1 <= v <= 255 else 0

    def ranges(self, x_m, y_m, heading_rad, centres_m, radii_m) -> np.ndarray:
        """True range (num_rays,) to the first circle along each ray, m (inf: none)."""
        n = self.num_rays
        out = np.full(n, np.inf)
        if len(radii_m) == 0:
            return out
        ang = heading_rad - self.bearings_rad  # ENU angles of the rays
        dx, dy = np.cos(ang), np.sin(ang)
        rel = np.asarray(centres_m, float) - (x_m, y_m)  # (N, 2)
        r = np.asarray(radii_m, float)
        # Cull circles out of range before the (rays x circles) products.
        near = np.hypot(rel[:, 0], rel[:, 1]) - r <= self.spec.range_m
        if not near.any():
            return out
        rel, r = rel[near], r[near]
        b = dx[:, None] * rel[None, :, 0] + dy[:, None] * rel[None, :, 1]  # (rays, N)
        c2 = (rel * rel).sum(axis=1) - r * r  # (N,)
        disc = b * b - c2[None, :]
        hit = (disc >= 0.0) & ((b > 0.0) | (c2[None, :] <= 0.0))
        with np.errstate(invalid="ignore"):
            t = np.where(c2[None, :] <= 0.0, 0.0, b - np.sqrt(np.maximum(disc, 0.0)))
        t = np.where(hit & (t >= 0.0), t, np.inf)
        return t.min(axis=1)

    def distances_cm(self, x_m, y_m, heading_rad, centres_m, radii_m) -> list[int]:
        """The 72 ``OBSTACLE_DISTANCE.distances`` (cm) of one scan, noise included."""
        true = self.ranges(x_m, y_m, heading_rad, centres_m, radii_m).tolist()
        out = [NO_RETURN_CM] * MAX_RAYS
        rng_m = self.spec.range_m
        sigma = self.range_sigma_m
        for i, d in enumerate(true):
            if d == math.inf:
                continue
            if sigma > 0.0:
                d += self.rng.gauss(0.0, sigma)
            if d > rng_m:
                continue
            cm = int(round(d * 100.0))
            out[i] = min(max(cm, MIN_DISTANCE_CM), self.max_distance_cm)
        return out
