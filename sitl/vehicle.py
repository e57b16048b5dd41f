"""Rover physics: a kinematic vehicle driven by speed and yaw-rate demands.

State (ENU): position ``x_m`` (east), ``y_m`` (north), ``heading_rad`` (from
east, counter-clockwise), signed ``speed_m_s`` along the heading (negative when
reversing) and ``yaw_rate_rad_s`` (counter-clockwise positive).

Each step, in order:

1. speed follows its demand through a first-order lag of time constant
   ``speed_time_constant_s``; the resulting acceleration is clipped to
   ``|dv/dt| <= max_tangential_accel_m_s2``; ``|v| <= max_speed_m_s``;
2. unicycle model: the yaw rate follows its demand (clipped to
   ``max_yaw_rate_rad_s``) through a first-order lag of
   ``steering_time_constant_s``; bicycle model (``wheelbase_m`` set): the
   steering angle follows ``atan(L r_dem / v)`` through that lag, clipped to
   ``max_steer_angle_rad``, and the yaw rate is ``v tan(delta) / L``;
3. the yaw rate is clipped by ``max_yaw_rate_rad_s`` and by the radial limit
   ``|v r| <= max_radial_accel_m_s2``;
4. the pose moves along the arc of constant yaw rate and mean speed.

The accelerations actually reached are returned by :meth:`VehicleModel.step`
(tangential ``dv/dt``, radial ``v r``) so the simulator can record them.
"""

from __future__ import annotations

import dataclasses
import math

from companion.mission.scenario import VehicleSpec

__all__ = ["VehicleState", "VehicleModel"]

_EPS_SPEED = 1e-6


@dataclasses.dataclass(frozen=True)
class VehicleState:
    """Ground truth of the rover at one instant (ENU, SI)."""

    x_m: float
    y_m: float
    heading_rad: float
    speed_m_s: float
    yaw_rate_rad_s: float
    steer_angle_rad: float = 0.0


class VehicleModel:
    """Integrates :class:`VehicleState` under demands, within the vehicle's limits.

    Parameters
    ----------
    spec
        The scenario's vehicle: limits, lags, optional wheelbase.
    x_m, y_m, heading_rad
        Initial pose (ENU), at rest.
    max_steer_angle_rad
        Steering limit of the bicycle model, rad.
    """

    def __init__(
        self,
        spec: VehicleSpec,
        *,
        x_m: float,
        y_m: float,
        heading_rad: float,
        max_steer_angle_rad: float = 0.6,
    ):
        self.spec = spec
        self.max_steer_angle_rad = max_steer_angle_rad
        self.x_m = float(x_m)
        self.y_m = float(y_m)
        self.heading_rad = math.remainder(float(heading_rad), 2.0 * math.pi)
        self.speed_m_s = 0.0
        self.yaw_rate_rad_s = 0.0
        self.steer_angle_rad = 0.0

    @property
    def state(self) -> VehicleState:
        return VehicleState(
            self.x_m,
            self.y_m,
            self.heading_rad,
            self.speed_m_s,
            self.yaw_rate_rad_s,
            self.steer_angle_rad,
        )

    @staticmethod
    def _lag_gain(dt_s: float, tau_s: float) -> float:
        return 1.0 if tau_s <= 0.0 else -math.expm1(-dt_s / tau_s)

    def step(self, dt_s: float, speed_demand_m_s: float, yaw_rate_demand_rad_s: float):
        """Advance by ``dt_s``; returns (tangential accel m/s^2, radial accel m/s^2) reached."""
        sp = self.spec
        vmax = sp.max_speed_m_s
        v_dem = min(max(speed_demand_m_s, -vmax), vmax)
        v0 = self.speed_m_s
        v_lag = v0 + (v_dem - v0) * self._lag_gain(dt_s, sp.speed_time_constant_s)
        accel = (v_lag - v0) / dt_s
        amax = sp.max_tangential_accel_m_s2
        accel = min(max(accel, -amax), amax)
        v1 = v0 + accel * dt_s
        v1 = min(max(v1, -vmax), vmax)
        accel = (v1 - v0) / dt_s

        rmax = sp.max_yaw_rate_rad_s
        r_dem = min(max(yaw_rate_demand_rad_s, -rmax), rmax)
        g_steer = self._lag_gain(dt_s, sp.steering_time_constant_s)
        if sp.wheelbase_m is None:
            r1 = self.yaw_rate_rad_s + (r_dem - self.yaw_rate_rad_s) * g_steer
        else:
            L = sp.wheelbase_m
            dmax = self.max_steer_angle_rad
            d_dem = math.atan(L * r_dem / v1) if abs(v1) > 0.05 else self.steer_angle_rad
            d_dem = min(max(d_dem, -dmax), dmax)
            delta = self.steer_angle_rad + (d_dem - self.steer_angle_rad) * g_steer
            self.steer_angle_rad = delta
            r1 = v1 * math.tan(delta) / L
        r_lim = rmax
        if abs(v1) > _EPS_SPEED:
            r_lim = min(r_lim, sp.max_radial_accel_m_s2 / abs(v1))
        r1 = min(max(r1, -r_lim), r_lim)
        if sp.wheelbase_m is not None and abs(v1) > 0.05:
            # keep the steering angle consistent with a clipped yaw rate
            self.steer_angle_rad = math.atan(sp.wheelbase_m * r1 / v1)

        v_mean = 0.5 * (v0 + v1)
        h0 = self.heading_rad
        dh = r1 * dt_s
        if abs(dh) > 1e-9:
            k = v_mean / r1
            self.x_m += k * (math.sin(h0 + dh) - math.sin(h0))
            self.y_m -= k * (math.cos(h0 + dh) - math.cos(h0))
        else:
            self.x_m += v_mean * dt_s * math.cos(h0 + 0.5 * dh)
            self.y_m += v_mean * dt_s * math.sin(h0 + 0.5 * dh)
        self.heading_rad = math.remainder(h0 + dh, 2.0 * math.pi)
        self.speed_m_s = v1
        self.yaw_rate_rad_s = r1
        return accel, v1 * r1
