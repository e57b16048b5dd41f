"""Value types of the planning core: frozen dataclasses and numpy arrays.

Frame: local east-north metres (x east, y north); angles are ENU radians
(0 along +x, counter-clockwise). Arrays held by these dataclasses are made
read-only on construction so a result can be shared without copies.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

__all__ = [
    "PlanStatus",
    "Circle",
    "Route",
    "Limits",
    "Pose",
    "Trajectory",
    "frozen_array",
]


def frozen_array(a, dtype=float, shape_tail: tuple[int, ...] | None = None) -> np.ndarray:
    """A read-only float copy of ``a``; checks the trailing shape if given."""
    arr = np.array(a, dtype=dtype, copy=True)
    if shape_tail is not None and arr.shape[arr.ndim - len(shape_tail) :] != shape_tail:
        raise ValueError(
            f"expected shape (..., {', '.join(map(str, shape_tail))}), got {arr.shape}"
        )
    arr.setflags(write=False)
    return arr


class PlanStatus(enum.StrEnum):
    """Outcome of a planning request (an expected outcome, not an exception)."""

    OK = "ok"
    INFEASIBLE = "infeasible"


@dataclasses.dataclass(frozen=True)
class Circle:
    """A circular obstacle (or an inflated one).

    Parameters
    ----------
    center_m : tuple of float
        Centre (x east, y north), m.
    radius_m : float
        Radius, m (> 0).
    moving : bool
        A slow mover planned around where it is (replanned as it moves): it is no part
        of a narrow passage (:mod:`companion.plan.narrow`), which it does not stay in.
    """

    center_m: tuple[float, float]
    radius_m: float
    moving: bool = False

    def inflated(self, margin_m: float) -> Circle:
        """The same circle grown by ``margin_m`` (half the vehicle width, plus a margin)."""
        return Circle(self.center_m, self.radius_m + margin_m, self.moving)


@dataclasses.dataclass(frozen=True, eq=False)
class Route:
    """Mission route: waypoints and the full corridor width of each leg.

    Parameters
    ----------
    waypoints_m : (N, 2) array
        Waypoints w1..wN, m. N >= 2.
    widths_m : (N-1,) array
        Full corridor width l_i of leg i (half each side of the centre line), m.
    """

    waypoints_m: np.ndarray
    widths_m: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "waypoints_m", frozen_array(self.waypoints_m, shape_tail=(2,)))
        object.__setattr__(self, "widths_m", frozen_array(self.widths_m))

    @property
    def n_waypoints(self) -> int:
        return int(self.waypoints_m.shape[0])


@dataclasses.dataclass(frozen=True)
class Limits:
    """Vehicle limits (paper eq. 2), and the yaw-rate limit with the speed's lag.

    ``max_yaw_rate_rad_s`` caps the speed on a curve of curvature ``k`` at
    ``max_yaw_rate_rad_s / |k|`` too (the vehicle could not steer it faster): it binds on
    curves tighter than ``ar_max / max_yaw_rate_rad_s^2`` (2.2 m radius with 5 m/s^2 and
    1.5 rad/s), which the paper's profile alone would ask the vehicle to take too fast. A
    vehicle whose speed follows its command with a first-order lag ``speed_lag_s`` is
    still slowing down a lag's travel after the command: that cap is held from
    ``speed_lag_s x max_speed_m_s`` before the curve. ``inf`` and 0 (the defaults): the
    paper's profile. That cap never asks for less than ``min_curve_speed_m_s``: a kink
    of the path (a smoothed turn-back can leave one of a few cm radius, which the cap
    alone would have crawled at 3 cm/s) is taken at that speed, the vehicle turning
    nearly on the spot (skid steering; its radial limit allows any yaw rate at rest).
    """

    max_speed_m_s: float
    max_tangential_accel_m_s2: float
    max_radial_accel_m_s2: float
    max_yaw_rate_rad_s: float = math.inf
    speed_lag_s: float = 0.0
    min_curve_speed_m_s: float = 0.5


@dataclasses.dataclass(frozen=True)
class Pose:
    """Planar pose and speed of the vehicle."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_m_s: float = 0.0

    @property
    def position_m(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m])


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """A smoothed path sampled along its arc length, with its velocity profile.

    All arrays have the same length; samples are at most ``spacing`` apart
    along the path (0.5 m or less).

    Attributes
    ----------
    s_m : arc length from the start, m (strictly increasing from 0)
    x_m, y_m : position, m
    heading_rad : tangent direction, ENU rad
    curvature_1_m : signed curvature, 1/m (positive turns left)
    speed_m_s : highest allowable speed, m/s
    t_s : time of arrival along the profile, s
    """

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_1_m: np.ndarray
    speed_m_s: np.ndarray
    t_s: np.ndarray

    def __post_init__(self) -> None:
        n = None
        for f in dataclasses.fields(self):
            arr = frozen_array(getattr(self, f.name))
            if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
                raise ValueError(f"Trajectory.{f.name}: expected shape ({n},), got {arr.shape}")
            n = arr.shape[0]
            object.__setattr__(self, f.name, arr)

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1]) if self.s_m.size else 0.0

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if self.t_s.size else 0.0

    @property
    def max_curvature_1_m(self) -> float:
        return float(np.max(np.abs(self.curvature_1_m))) if self.s_m.size else 0.0

    @property
    def xy_m(self) -> np.ndarray:
        return np.column_stack([self.x_m, self.y_m])
