"""Inputs of the velocity-obstacle manoeuvre: the vehicle, the moving tracks, the static scene.

Frame: local east-north metres, ENU radians (as :mod:`companion.plan.types`). Arrays
held by these dataclasses are read-only copies.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

import numpy as np

from companion.plan.types import frozen_array

__all__ = ["VehicleModel", "MovingTracks", "StaticScene"]


@dataclasses.dataclass(frozen=True)
class VehicleModel:
    """The vehicle's limits (paper eq. 2) and its body, a rectangle centred on its position.

    Parameters
    ----------
    max_speed_m_s : float
        v_max, m/s.
    max_tangential_accel_m_s2 : float
        at_max, m/s^2.
    max_radial_accel_m_s2 : float
        ar_max (v^2 |k| = v |omega| limit), m/s^2.
    max_yaw_rate_rad_s : float
        Steering limit on the yaw rate, rad/s.
    length_m, width_m : float
        Body length (along the heading) and width, m.
    """

    max_speed_m_s: float
    max_tangential_accel_m_s2: float
    max_radial_accel_m_s2: float
    max_yaw_rate_rad_s: float
    length_m: float
    width_m: float

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            x = getattr(self, f.name)
            if not (math.isfinite(x) and x > 0):
                raise ValueError(f"VehicleModel.{f.name}: must be a finite number > 0, got {x!r}")

    @property
    def body_radius_m(self) -> float:
        """Radius of the disc holding the body at any heading: half its diagonal, m.

        Cones and circles grow by this (the body may turn while it passes).
        """
        return 0.5 * math.hypot(self.length_m, self.width_m)

    def half_extent_m(self, angle_rad) -> np.ndarray:
        """Half the body's extent across a line at ``angle_rad`` to the heading, m.

        ``hl |sin a| + hw |cos a|``: half the width along a parallel wall, half the
        length facing it.
        """
        a = np.asarray(angle_rad, float)
        return 0.5 * self.length_m * np.abs(np.sin(a)) + 0.5 * self.width_m * np.abs(np.cos(a))

    @classmethod
    def from_spec(cls, spec) -> VehicleModel:
        """From a :class:`companion.mission.scenario.VehicleSpec`."""
        return cls(
            max_speed_m_s=spec.max_speed_m_s,
            max_tangential_accel_m_s2=spec.max_tangential_accel_m_s2,
            max_radial_accel_m_s2=spec.max_radial_accel_m_s2,
            max_yaw_rate_rad_s=spec.max_yaw_rate_rad_s,
            length_m=spec.length_m,
            width_m=spec.width_m,
        )


@dataclasses.dataclass(frozen=True, eq=False)
class MovingTracks:
    """O moving obstacles as arrays (circles moving at constant velocity).

    Parameters
    ----------
    centers_m : (O, 2) array
        Centres now, m.
    radii_m : (O,) array
        Radii (not grown), m.
    velocities_m_s : (O, 2) array
        Velocities, m/s.
    sigmas_m : (O,) array
        1-sigma of each position, m (the cone grows by ``sigma_factor`` of them).
    ids : (O,) int array
        Stable track ids (the side hysteresis follows a track by its id).
    """

    centers_m: np.ndarray
    radii_m: np.ndarray
    velocities_m_s: np.ndarray
    sigmas_m: np.ndarray
    ids: np.ndarray

    def __post_init__(self) -> None:
        c = frozen_array(np.reshape(self.centers_m, (-1, 2)))
        n = c.shape[0]
        object.__setattr__(self, "centers_m", c)
        object.__setattr__(
            self, "velocities_m_s", frozen_array(np.reshape(self.velocities_m_s, (-1, 2)))
        )
        for name in ("radii_m", "sigmas_m"):
            object.__setattr__(self, name, frozen_array(np.reshape(getattr(self, name), (-1,))))
        object.__setattr__(self, "ids", frozen_array(np.reshape(self.ids, (-1,)), dtype=np.int64))
        for name in ("radii_m", "velocities_m_s", "sigmas_m", "ids"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(
                    f"MovingTracks.{name}: expected {n} rows, got {getattr(self, name).shape[0]}"
                )

    @property
    def n(self) -> int:
        return int(self.centers_m.shape[0])

    @classmethod
    def empty(cls) -> MovingTracks:
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros(0, int))

    @classmethod
    def from_tracked(cls, tracks: Iterable) -> MovingTracks:
        """From :class:`companion.estimate.obstacles.TrackedObstacle` objects.

        The position sigma is ``hypot(center_sigma_m, radius_sigma_m)``: both let the
        true body reach farther than the estimated circle.
        """
        ts = list(tracks)
        if not ts:
            return cls.empty()
        return cls(
            centers_m=np.array([t.center_m for t in ts], float),
            radii_m=np.array([t.radius_m for t in ts], float),
            velocities_m_s=np.array([t.velocity_m_s for t in ts], float),
            sigmas_m=np.array([math.hypot(t.center_sigma_m, t.radius_sigma_m) for t in ts], float),
            ids=np.array([t.track_id for t in ts], int),
        )


@dataclasses.dataclass(frozen=True, eq=False)
class StaticScene:
    """What does not move: circles and the corridor's side edges.

    Parameters
    ----------
    circles_m : (S, 3) array
        Static obstacles (x, y, radius), m; radii not grown (the manoeuvre grows them by
        the body radius and the safety margin).
    edges_m : (E, 2, 2) array
        Corridor side boundaries as segments (start, end), m: e.g. the left and right
        sides of the current cell, or every edge of the corridor polygon.
    edge_offset_m : float
        How far inside the real boundary these edges already are, m: 0 for the raw
        corridor; for a corridor already shrunk by the body (e.g. the planner's, by half the
        width plus its margin), that amount. The body must keep
        ``max(half_extent(heading) - edge_offset_m, 0)`` (plus the safety margin in normal
        driving) between its centre and each edge.
    edges_inside_left : bool
        The corridor lies to the left of each edge (its polygon's exterior counter-clockwise,
        holes clockwise): a centre past an edge is then known to be outside, and only
        velocities that head back in are admitted (see :func:`.cones.edge_hit_times`).
    """

    circles_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    edges_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2, 2)))
    edge_offset_m: float = 0.0
    edges_inside_left: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "circles_m", frozen_array(np.reshape(self.circles_m, (-1, 3))))
        object.__setattr__(self, "edges_m", frozen_array(np.reshape(self.edges_m, (-1, 2, 2))))
        if not (math.isfinite(self.edge_offset_m) and self.edge_offset_m >= 0):
            raise ValueError(f"StaticScene.edge_offset_m: must be >= 0, got {self.edge_offset_m!r}")

    @property
    def edge_directions_rad(self) -> np.ndarray:
        """(E,) direction of each edge, ENU rad."""
        d = self.edges_m[:, 1, :] - self.edges_m[:, 0, :]
        return np.arctan2(d[:, 1], d[:, 0])
