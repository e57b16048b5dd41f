"""The admissible velocities AV(vA[k]) of the next step, sampled nt x nr (paper Sec. 4, Fig. 17).

Speed window ``[|v| - at_max dt, |v| + at_max dt]`` clipped to ``[v_min, v_max]``;
heading window ``+- omega_max dt`` around the current heading with
``omega_max = min(yaw_rate_max, ar_max / max(|v|, v', eps))`` for a candidate of speed
v'. The paper bounds the yaw rate by ar_max / |vA[k]| (the speed now); a candidate that
speeds up reaches v' within the step, so the larger of the two keeps v |omega| <= ar_max
over the whole step (the window of an accelerating row is a little narrower, that of a
braking row the paper's). Every candidate therefore keeps every limit:

* ``|v' - v| <= at_max dt`` (when the current speed is already outside [v_min, v_max] by
  more than at_max dt, the window is the single speed at_max dt toward it);
* ``v_min <= v' <= v_max`` otherwise;
* ``|dpsi| / dt <= yaw_rate_max`` and ``max(v, v') |dpsi| / dt <= ar_max``.

Rows are ordered by speed (row 0 is the bottom of the window: the braking row); columns
by heading change from the rightmost (-) to the leftmost (+).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from companion.avoid.types import VehicleModel

__all__ = ["AdmissibleSet", "admissible_set", "speed_window"]

_EPS_SPEED = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class AdmissibleSet:
    """The candidate grid.

    Attributes
    ----------
    speeds_m_s : (nt,) candidate speeds, ascending, m/s
    omega_max_rad_s : (nt,) yaw-rate bound of each speed row, rad/s
    heading_offsets_rad : (nt, nr) heading change from the current heading, rad
    headings_rad : (nt, nr) candidate headings, ENU rad
    velocities_m_s : (nt, nr, 2) candidate velocities (east, north), m/s
    """

    speeds_m_s: np.ndarray
    omega_max_rad_s: np.ndarray
    heading_offsets_rad: np.ndarray
    headings_rad: np.ndarray
    velocities_m_s: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.heading_offsets_rad.shape


def speed_window(
    speed_m_s: float, vehicle: VehicleModel, dt_s: float, v_min_m_s: float = 0.0
) -> tuple[float, float]:
    """(lowest, highest) speed reachable at the next step within the limits, m/s."""
    v = max(float(speed_m_s), 0.0)
    dv = vehicle.max_tangential_accel_m_s2 * dt_s
    v_max = vehicle.max_speed_m_s
    v_min = min(v_min_m_s, v_max)
    lo, hi = max(v_min, v - dv), min(v_max, v + dv)
    if lo > hi:  # the speed now is outside [v_min, v_max] by more than one step
        lo = hi = v - dv if v > v_max else v + dv
    return lo, hi


def admissible_set(
    speed_m_s: float,
    heading_rad: float,
    vehicle: VehicleModel,
    *,
    n_speed: int,
    n_heading: int,
    dt_s: float,
    v_min_m_s: float = 0.0,
) -> AdmissibleSet:
    """Sample AV(vA[k]) on an ``n_speed`` x ``n_heading`` grid.

    Parameters
    ----------
    speed_m_s : float
        Current speed |v|, m/s (negative estimates count as 0).
    heading_rad : float
        Current heading, ENU rad.
    vehicle : VehicleModel
        Limits.
    n_speed, n_heading : int
        nt (>= 2) and nr (>= 1) samples, window ends included.
    dt_s : float
        Decision period, s.
    v_min_m_s : float
        Lowest speed to command, m/s.

    Returns
    -------
    AdmissibleSet
    """
    v = max(float(speed_m_s), 0.0)
    lo, hi = speed_window(v, vehicle, dt_s, v_min_m_s)
    speeds = np.linspace(lo, hi, n_speed)
    fastest = np.maximum(speeds, v)
    omega = np.minimum(
        vehicle.max_yaw_rate_rad_s,
        vehicle.max_radial_accel_m_s2 / np.maximum(fastest, _EPS_SPEED),
    )
    unit = np.linspace(-1.0, 1.0, n_heading) if n_heading > 1 else np.zeros(1)
    offsets = (omega * dt_s)[:, None] * unit[None, :]
    headings = heading_rad + offsets
    vel = np.empty(offsets.shape + (2,))
    vel[..., 0] = speeds[:, None] * np.cos(headings)
    vel[..., 1] = speeds[:, None] * np.sin(headings)
    return AdmissibleSet(
        speeds_m_s=speeds,
        omega_max_rad_s=omega,
        heading_offsets_rad=offsets,
        headings_rad=headings,
        velocities_m_s=vel,
    )
