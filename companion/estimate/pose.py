"""Pose filter: a filterpy extended Kalman filter on the rover model.

State ``x = (x_m, y_m, heading_rad, speed_m_s, yaw_rate_rad_s)`` in the local ENU
frame (x east, y north, heading from east, counter-clockwise). The model is the
paper's unicycle (eq. 1) with the autopilot's response to the companion's
setpoints modelled as first-order lags::

    x'   = v cos(psi)          v' = clamp((v_cmd - v) / tau_v, -a_max, a_max)
    y'   = v sin(psi)          w' = (w_cmd - w) / tau_w
    psi' = w

The lags are integrated exactly over each sub-step, the position with the
mid-point speed and heading. Unmodelled acceleration, slip and the autopilot's
own controllers enter as white process noise on every state.

Measurements (each with its own time stamp ``t_s``):

* position, east/north metres (``GLOBAL_POSITION_INT`` / ``GPS_RAW_INT``
  through :class:`companion.mission.geodesy.LocalFrame`);
* heading, ENU radians (``ATTITUDE.yaw`` is NED: convert with
  :func:`companion.mission.geodesy.yaw_ned_to_enu`); the innovation is wrapped;
* ground velocity, east/north m/s (``GLOBAL_POSITION_INT.vx, vy`` are NED cm/s:
  :func:`velocity_enu_from_ned_cm_s`), or a ground speed magnitude;
* yaw rate, ENU rad/s (``ATTITUDE.yawspeed`` is about the NED down axis:
  :func:`yaw_rate_enu_from_ned`).

Outliers: every update is gated by the squared Mahalanobis distance of its
innovation (chi-square thresholds in :class:`PoseFilterParams`). A gated
measurement is not followed. When ``relocate_after`` measurements of the same
kind in a row are gated *and* agree with each other (consecutive innovations
differ by no more than measurement noise would explain, the same chi-square
test on ``2 R``), the jump is taken to be real (a relocation, an RTK fix
change): the observed states are re-initialised from the measurement and the
filter carries on from there. One rejection that disagrees with the previous
one restarts the count.

Dropouts: without updates the filter keeps predicting with the commands; the
covariance grows and :class:`PoseEstimate` reports ``position_sigma_m`` and
``position_age_s`` so that the supervisor can stop when the estimate is too
uncertain.

Slow links: :meth:`PoseFilter.schedule_commands` dates a setpoint by when it
reaches the vehicle (later than it was sent), so that predictions use the
command history the vehicle actually follows; :meth:`PoseFilter.predicted` is
the estimate predicted ahead (to when the next setpoint takes effect) without
changing the filter.

Time: every call carries ``t_s`` (the caller's clock; never read here).
``predict`` to an earlier time is ignored. A measurement older than the last
accepted one of its kind (or repeating its time stamp) is stale and ignored; one
older than the filter's time by at most ``max_measurement_lag_s`` is moved
forward to the filter's time along the estimated motion and used; an older one
is stale.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import math
from collections.abc import Callable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from companion.mission.geodesy import ned_to_enu, wrap_angle
from companion.plan.types import Pose, frozen_array
from companion.settings import param

__all__ = [
    "PoseFilterParams",
    "PoseEstimate",
    "PoseFilter",
    "UpdateStatus",
    "velocity_enu_from_ned_cm_s",
    "yaw_rate_enu_from_ned",
    "STATE_NAMES",
]

STATE_NAMES = ("x_m", "y_m", "heading_rad", "speed_m_s", "yaw_rate_rad_s")
_MAX_SUBSTEPS = 200
_X, _Y, _PSI, _V, _W = range(5)


def velocity_enu_from_ned_cm_s(vx_cm_s: float, vy_cm_s: float) -> tuple[float, float]:
    """``GLOBAL_POSITION_INT`` ground velocity (vx north, vy east, cm/s) -> (east, north) m/s."""
    east, north, _ = ned_to_enu(0.01 * float(vx_cm_s), 0.01 * float(vy_cm_s), 0.0)
    return float(east), float(north)


def yaw_rate_enu_from_ned(yawspeed_rad_s: float) -> float:
    """``ATTITUDE.yawspeed`` (about the NED down axis, clockwise positive) -> ENU yaw rate.

    ENU yaw rate is about the up axis (counter-clockwise positive): the sign flips.
    """
    return -float(yawspeed_rad_s)


class UpdateStatus(enum.StrEnum):
    """What a measurement did to the filter (an expected outcome, not an error)."""

    ACCEPTED = "accepted"
    """Used in a Kalman update."""
    INITIALIZED = "initialized"
    """The first measurement of its kind: it set the state directly."""
    REJECTED = "rejected"
    """Gated out by its Mahalanobis distance: not followed."""
    RELOCATED = "relocated"
    """The last of ``relocate_after`` consistent rejections: the jump was accepted."""
    STALE = "stale"
    """Older than the last one of its kind or than the lag allowed: ignored."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class PoseFilterParams:
    """Parameters of :class:`PoseFilter` (model, noise, gating)."""

    speed_time_constant_s: float = param(
        0.3,
        doc="first-order lag of the vehicle's speed behind the commanded speed",
        unit="s",
        ge=0,
        le=10,
    )
    yaw_rate_time_constant_s: float = param(
        0.15,
        doc="first-order lag of the vehicle's yaw rate behind the commanded yaw rate",
        unit="s",
        ge=0,
        le=10,
    )
    max_accel_m_s2: float | None = param(
        3.0,
        doc="the vehicle's tangential acceleration limit, applied to the speed lag "
        "(set it to the autopilot's, e.g. the paper's at_max; None: no limit)",
        unit="m/s^2",
        gt=0,
    )
    speed_process_noise: float = param(
        1.0,
        doc="white acceleration noise: speed variance grows by its square per second",
        unit="m/s/sqrt(s)",
        ge=0,
    )
    yaw_rate_process_noise: float = param(
        0.5,
        doc="white yaw acceleration noise: yaw-rate variance grows by its square per second",
        unit="rad/s/sqrt(s)",
        ge=0,
    )
    heading_process_noise: float = param(
        0.01,
        doc="heading random walk (drift, slip): variance grows by its square per second",
        unit="rad/sqrt(s)",
        ge=0,
    )
    position_process_noise: float = param(
        0.05,
        doc="position random walk (wheel slip): variance grows by its square per second",
        unit="m/sqrt(s)",
        ge=0,
    )
    position_sigma_m: float = param(
        0.2, doc="position noise (each axis) when the caller gives none", unit="m", gt=0
    )
    heading_sigma_rad: float = param(0.02, doc="heading measurement noise", unit="rad", gt=0)
    speed_sigma_m_s: float = param(
        0.1, doc="ground speed / velocity noise (each axis)", unit="m/s", gt=0
    )
    yaw_rate_sigma_rad_s: float = param(0.05, doc="yaw rate measurement noise", unit="rad/s", gt=0)
    position_gate_chi2: float = param(
        13.82,
        doc="gate on the squared Mahalanobis distance of 2-D updates (13.82: chi2 2 dof, 99.9 %)",
        gt=0,
    )
    scalar_gate_chi2: float = param(
        10.83,
        doc="gate on the squared Mahalanobis distance of 1-D updates (10.83: chi2 1 dof, 99.9 %)",
        gt=0,
    )
    relocate_after: int = param(
        10,
        doc="consistent gated measurements in a row after which a jump is accepted",
        ge=1,
    )
    max_measurement_lag_s: float = param(
        0.25,
        doc="a measurement up to this much older than the filter is moved forward and used",
        unit="s",
        ge=0,
    )
    max_predict_step_s: float = param(
        0.05, doc="longest integration sub-step of the prediction", unit="s", gt=0, le=1
    )
    initial_speed_sigma_m_s: float = param(
        1.0, doc="speed uncertainty before any speed measurement", unit="m/s", gt=0
    )
    initial_heading_sigma_rad: float = param(
        math.pi, doc="heading uncertainty before any heading measurement", unit="rad", gt=0
    )
    initial_yaw_rate_sigma_rad_s: float = param(
        0.5, doc="yaw rate uncertainty at start", unit="rad/s", gt=0
    )


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class PoseEstimate:
    """The filter's belief at ``t_s``.

    Attributes
    ----------
    t_s : time of the estimate, s (the caller's clock)
    x_m, y_m : position, ENU m
    heading_rad : ENU heading, rad, wrapped to [-pi, pi)
    speed_m_s : forward speed, m/s
    yaw_rate_rad_s : ENU yaw rate (counter-clockwise positive), rad/s
    cov : (5, 5) read-only covariance of (x, y, heading, speed, yaw rate)
    position_sigma_m : square root of the largest eigenvalue of the position
        covariance (worst-direction 1-sigma), m; ``inf`` before the first fix
    heading_sigma_rad : 1-sigma heading uncertainty, rad
    position_age_s : time since the last position measurement was used, s
        (``inf`` before the first fix)
    initialized : a position and a heading have been received
    rejected_updates : measurements gated out so far (all kinds)
    stale_updates : measurements ignored as stale so far
    relocations : jumps accepted after ``relocate_after`` consistent rejections
    """

    t_s: float
    x_m: float
    y_m: float
    heading_rad: float
    speed_m_s: float
    yaw_rate_rad_s: float
    cov: np.ndarray
    position_sigma_m: float
    heading_sigma_rad: float
    position_age_s: float
    initialized: bool
    rejected_updates: int
    stale_updates: int
    relocations: int

    @property
    def position_m(self) -> np.ndarray:
        """(x, y), m."""
        return np.array([self.x_m, self.y_m])

    @property
    def pose(self) -> Pose:
        """The estimate as a planner :class:`~companion.plan.types.Pose`."""
        return Pose(self.x_m, self.y_m, self.heading_rad, self.speed_m_s)

    def is_trustworthy(self, max_position_sigma_m: float, max_position_age_s: float) -> bool:
        """Initialised, position 1-sigma within ``max_position_sigma_m`` and fresh enough."""
        return (
            self.initialized
            and self.position_sigma_m <= max_position_sigma_m
            and self.position_age_s <= max_position_age_s
        )


@dataclasses.dataclass
class _Streak:
    """Consecutive gated measurements of one kind."""

    count: int = 0
    innovation: np.ndarray | None = None


class PoseFilter:
    """Extended Kalman filter fusing position, heading, velocity and yaw rate.

    Parameters
    ----------
    params : PoseFilterParams
        Model, noise and gating parameters.
    t0_s : float
        Time the filter starts at, s.

    Notes
    -----
    The filter starts uninitialised: the first position fix sets (x, y), the
    first heading (or velocity, when moving) sets the heading. Until both have
    arrived, :attr:`estimate` has ``initialized = False``.
    """

    def __init__(self, params: PoseFilterParams | None = None, *, t0_s: float = 0.0):
        self.params = params if params is not None else PoseFilterParams()
        p = self.params
        self._ekf = ExtendedKalmanFilter(dim_x=5, dim_z=2)
        self._ekf.x = np.zeros(5)
        self._ekf.P = np.diag(
            [
                1e6,
                1e6,
                p.initial_heading_sigma_rad**2,
                p.initial_speed_sigma_m_s**2,
                p.initial_yaw_rate_sigma_rad_s**2,
            ]
        )
        self._t_s = float(t0_s)
        self._speed_cmd: float | None = None
        self._yaw_rate_cmd: float | None = None
        # (t_s, speed, yaw rate): commands that take effect later (schedule_commands)
        self._scheduled: collections.deque[tuple[float, float | None, float | None]] = (
            collections.deque()
        )
        self._has_position = False
        self._has_heading = False
        self._last_t: dict[str, float] = {}
        self._streaks: dict[str, _Streak] = {}
        self._last_position_t_s = -math.inf
        self._rejected = 0
        self._stale = 0
        self._relocations = 0

    # ------------------------------------------------------------------ checkpoints

    def checkpoint(self) -> object:
        """The filter's whole state, to :meth:`restore` after an update that failed.

        An exception part-way through an update can leave the state half changed;
        the caller takes a checkpoint before a batch of predictions and updates and
        restores it when one of them raises (or :attr:`finite` turns false).
        """
        ekf = self._ekf
        return (
            ekf.x.copy(),
            ekf.P.copy(),
            self._t_s,
            self._speed_cmd,
            self._yaw_rate_cmd,
            self._has_position,
            self._has_heading,
            dict(self._last_t),
            {k: dataclasses.replace(v) for k, v in self._streaks.items()},
            self._last_position_t_s,
            self._rejected,
            self._stale,
            self._relocations,
            tuple(self._scheduled),
        )

    def restore(self, checkpoint: object) -> None:
        """Go back to the state of a :meth:`checkpoint` (of this filter)."""
        (
            x,
            P,
            self._t_s,
            self._speed_cmd,
            self._yaw_rate_cmd,
            self._has_position,
            self._has_heading,
            last_t,
            streaks,
            self._last_position_t_s,
            self._rejected,
            self._stale,
            self._relocations,
            scheduled,
        ) = checkpoint
        self._scheduled = collections.deque(scheduled)
        ekf = self._ekf
        ekf.x, ekf.P = x.copy(), P.copy()
        ekf.x_prior, ekf.P_prior = x.copy(), P.copy()
        self._last_t = dict(last_t)
        self._streaks = {k: dataclasses.replace(v) for k, v in streaks.items()}

    @property
    def finite(self) -> bool:
        """Are the state and its covariance free of NaN and infinities?"""
        return bool(np.isfinite(self._ekf.x).all() and np.isfinite(self._ekf.P).all())

    # ------------------------------------------------------------------ prediction

    @property
    def t_s(self) -> float:
        """Time of the current state, s."""
        return self._t_s

    def predict(
        self,
        t_s: float,
        speed_cmd_m_s: float | None = None,
        yaw_rate_cmd_rad_s: float | None = None,
    ) -> bool:
        """Advance the state to ``t_s`` under the commands in force meanwhile.

        Parameters
        ----------
        t_s : float
            Time to predict to, s. Earlier than the filter's time: ignored.
        speed_cmd_m_s : float, optional
            Speed setpoint in force from the filter's time to ``t_s`` (the last
            one sent), m/s. ``None`` keeps the previous one; when no command was
            ever given the speed is held (constant-velocity model).
        yaw_rate_cmd_rad_s : float, optional
            ENU yaw-rate setpoint in force meanwhile, rad/s; ``None`` as above.

        Returns
        -------
        bool
            False when ``t_s`` is earlier than the filter's time (nothing done).
        """
        if speed_cmd_m_s is not None:
            self._speed_cmd = float(speed_cmd_m_s)
        if yaw_rate_cmd_rad_s is not None:
            self._yaw_rate_cmd = float(yaw_rate_cmd_rad_s)
        t_s = float(t_s)
        if t_s < self._t_s:
            return False
        self._advance(t_s)
        return True

    def set_commands(self, speed_cmd_m_s: float | None, yaw_rate_cmd_rad_s: float | None) -> None:
        """Set the commands in force from now on (``None``: hold the speed / yaw rate).

        Commands scheduled for later (:meth:`schedule_commands`) are dropped.
        """
        self._scheduled.clear()
        self._speed_cmd = None if speed_cmd_m_s is None else float(speed_cmd_m_s)
        self._yaw_rate_cmd = None if yaw_rate_cmd_rad_s is None else float(yaw_rate_cmd_rad_s)

    def schedule_commands(
        self, t_s: float, speed_cmd_m_s: float | None, yaw_rate_cmd_rad_s: float | None
    ) -> None:
        """Set the commands in force from ``t_s`` on: a setpoint that reaches the vehicle later.

        Until ``t_s`` the vehicle follows the commands before (those in force and
        those scheduled earlier); every prediction through ``t_s`` switches there.
        ``t_s`` at or before the filter's time: in force at once (as
        :meth:`set_commands`). Times earlier than the last one scheduled are taken
        as that one (a setpoint cannot overtake an earlier one).

        Parameters
        ----------
        t_s : float
            When the commands take effect at the vehicle, s (the caller's clock).
        speed_cmd_m_s : float or None
            Speed setpoint, m/s (``None``: hold the speed).
        yaw_rate_cmd_rad_s : float or None
            ENU yaw-rate setpoint, rad/s (``None``: hold the yaw rate).
        """
        v = None if speed_cmd_m_s is None else float(speed_cmd_m_s)
        w = None if yaw_rate_cmd_rad_s is None else float(yaw_rate_cmd_rad_s)
        t_s = float(t_s)
        if t_s <= self._t_s and not self._scheduled:
            self._speed_cmd, self._yaw_rate_cmd = v, w
            return
        if self._scheduled:
            t_s = max(t_s, self._scheduled[-1][0])
        self._scheduled.append((t_s, v, w))

    def predicted(self, t_s: float) -> PoseEstimate:
        """The estimate predicted to ``t_s`` with the commands in force and scheduled meanwhile.

        The filter itself does not change (a later measurement may still be
        fused at its own time). ``t_s`` at or before the filter's time: the
        current :attr:`estimate`.
        """
        if not float(t_s) > self._t_s:
            return self.estimate
        checkpoint = self.checkpoint()
        try:
            self._advance(float(t_s))
            return self.estimate
        finally:
            self.restore(checkpoint)

    def _advance(self, t_s: float) -> None:
        # the scheduled commands take effect on the way
        while self._scheduled and self._scheduled[0][0] <= t_s:
            t_c, v, w = self._scheduled.popleft()
            self._integrate(t_c)
            self._speed_cmd, self._yaw_rate_cmd = v, w
        self._integrate(t_s)

    def _integrate(self, t_s: float) -> None:
        dt_total = t_s - self._t_s
        if dt_total <= 0.0:
            return
        # Sub-steps of at most max_predict_step_s; after a very long gap (more
        # than _MAX_SUBSTEPS of them) longer ones: the estimate is stale anyway.
        n = min(max(1, math.ceil(dt_total / self.params.max_predict_step_s - 1e-9)), _MAX_SUBSTEPS)
        dt = dt_total / n
        for _ in range(n):
            self._step(dt)
        self._t_s = t_s

    def _step(self, dt: float) -> None:
        p = self.params
        ekf = self._ekf
        x = ekf.x
        v, w = x[_V], x[_W]
        a_v = _lag_factor(dt, p.speed_time_constant_s) if self._speed_cmd is not None else 1.0
        a_w = _lag_factor(dt, p.yaw_rate_time_constant_s) if self._yaw_rate_cmd is not None else 1.0
        v_cmd = self._speed_cmd if self._speed_cmd is not None else v
        w_cmd = self._yaw_rate_cmd if self._yaw_rate_cmd is not None else w
        v1 = v_cmd + (v - v_cmd) * a_v
        if p.max_accel_m_s2 is not None and abs(v1 - v) > p.max_accel_m_s2 * dt:
            # Acceleration-limited: the speed ramps and no longer depends on its start.
            v1 = v + math.copysign(p.max_accel_m_s2 * dt, v1 - v)
            a_v = 1.0
        w1 = w_cmd + (w - w_cmd) * a_w
        v_mid, w_mid = 0.5 * (v + v1), 0.5 * (w + w1)
        psi_mid = x[_PSI] + 0.5 * w_mid * dt
        c, s = math.cos(psi_mid), math.sin(psi_mid)
        # Jacobian of the discrete step.
        dvmid_dv = 0.5 * (1.0 + a_v)
        dwmid_dw = 0.5 * (1.0 + a_w)
        dpsimid_dw = 0.5 * dt * dwmid_dw
        F = np.eye(5)
        F[_X, _PSI] = -v_mid * s * dt
        F[_X, _V] = dvmid_dv * c * dt
        F[_X, _W] = -v_mid * s * dt * dpsimid_dw
        F[_Y, _PSI] = v_mid * c * dt
        F[_Y, _V] = dvmid_dv * s * dt
        F[_Y, _W] = v_mid * c * dt * dpsimid_dw
        F[_PSI, _W] = dwmid_dw * dt
        F[_V, _V] = a_v
        F[_W, _W] = a_w
        x_new = np.array(
            [
                x[_X] + v_mid * c * dt,
                x[_Y] + v_mid * s * dt,
                float(wrap_angle(x[_PSI] + w_mid * dt)),
                v1,
                w1,
            ]
        )
        q = np.array(
            [
                p.position_process_noise**2,
                p.position_process_noise**2,
                p.heading_process_noise**2,
                p.speed_process_noise**2,
                p.yaw_rate_process_noise**2,
            ]
        )
        ekf.x = x_new
        P = F @ ekf.P @ F.T
        P[np.diag_indices(5)] += q * dt
        ekf.P = 0.5 * (P + P.T)
        ekf.x_prior = ekf.x.copy()
        ekf.P_prior = ekf.P.copy()

    # ------------------------------------------------------------------ updates

    def update_position(
        self, t_s: float, east_m: float, north_m: float, sigma_m: float | None = None
    ) -> UpdateStatus:
        """Fuse a position fix.

        Parameters
        ----------
        t_s : float
            Time of the fix, s.
        east_m, north_m : float
            Position in the local ENU frame, m.
        sigma_m : float, optional
            1-sigma noise of each axis, m (default ``params.position_sigma_m``).
        """
        sigma = self.params.position_sigma_m if sigma_m is None else float(sigma_m)
        if not sigma > 0.0:
            raise ValueError(f"sigma_m must be > 0 m, got {sigma_m}")
        status = self._check_time("position", t_s)
        if status is not None:
            return status
        lag = self._t_s - float(t_s)
        z = np.array([float(east_m), float(north_m)])
        if lag > 0.0:
            x = self._ekf.x
            z = z + x[_V] * lag * np.array([math.cos(x[_PSI]), math.sin(x[_PSI])])
        R = np.eye(2) * sigma**2
        if not self._has_position:
            self._ekf.x[[_X, _Y]] = z
            P = self._ekf.P
            P[[_X, _Y], :] = 0.0
            P[:, [_X, _Y]] = 0.0
            P[_X, _X] = P[_Y, _Y] = sigma**2
            self._has_position = True
            self._last_t["position"] = float(t_s)
            self._last_position_t_s = float(t_s)
            return UpdateStatus.INITIALIZED
        H = np.zeros((2, 5))
        H[0, _X] = H[1, _Y] = 1.0
        status = self._gated_update(
            "position", z, H, R, lambda s: s[[_X, _Y]], np.subtract, self.params.position_gate_chi2
        )
        self._last_t["position"] = float(t_s)
        if status in (UpdateStatus.ACCEPTED, UpdateStatus.RELOCATED):
            self._last_position_t_s = float(t_s)
        return status

    def update_heading(
        self, t_s: float, yaw_enu_rad: float, sigma_rad: float | None = None
    ) -> UpdateStatus:
        """Fuse a heading measurement (ENU radians; wrap-around handled).

        ``ATTITUDE.yaw`` is a NED (compass) angle: pass
        ``companion.mission.geodesy.yaw_ned_to_enu(msg.yaw)``.
        """
        sigma = self.params.heading_sigma_rad if sigma_rad is None else float(sigma_rad)
        if not sigma > 0.0:
            raise ValueError(f"sigma_rad must be > 0 rad, got {sigma_rad}")
        status = self._check_time("heading", t_s)
        if status is not None:
            return status
        lag = self._t_s - float(t_s)
        z = float(yaw_enu_rad) + self._ekf.x[_W] * max(lag, 0.0)
        z_arr = np.array([float(wrap_angle(z))])
        R = np.array([[sigma**2]])
        self._last_t["heading"] = float(t_s)
        if not self._has_heading:
            self._init_heading(z_arr[0], sigma)
            return UpdateStatus.INITIALIZED
        H = np.zeros((1, 5))
        H[0, _PSI] = 1.0
        return self._gated_update(
            "heading",
            z_arr,
            H,
            R,
            lambda s: s[[_PSI]],
            _angle_residual,
            self.params.scalar_gate_chi2,
        )

    def update_velocity(
        self, t_s: float, v_east_m_s: float, v_north_m_s: float, sigma_m_s: float | None = None
    ) -> UpdateStatus:
        """Fuse a ground velocity (ENU m/s), e.g. ``GLOBAL_POSITION_INT.vx, vy``.

        Use :func:`velocity_enu_from_ned_cm_s` on the message fields. The model
        is ``(v cos psi, v sin psi)``: the velocity informs heading too, so it
        also initialises the heading when moving faster than 5 sigma.
        """
        sigma = self.params.speed_sigma_m_s if sigma_m_s is None else float(sigma_m_s)
        if not sigma > 0.0:
            raise ValueError(f"sigma_m_s must be > 0 m/s, got {sigma_m_s}")
        status = self._check_time("velocity", t_s)
        if status is not None:
            return status
        lag = self._t_s - float(t_s)
        z = np.array([float(v_east_m_s), float(v_north_m_s)])
        if lag > 0.0:
            a = self._ekf.x[_W] * lag
            c, s = math.cos(a), math.sin(a)
            z = np.array([c * z[0] - s * z[1], s * z[0] + c * z[1]])
        self._last_t["velocity"] = float(t_s)
        speed = float(np.hypot(z[0], z[1]))
        if not self._has_heading:
            if speed > 5.0 * sigma:
                self._init_heading(math.atan2(z[1], z[0]), sigma / speed)
                self._ekf.x[_V] = speed
                return UpdateStatus.INITIALIZED
            return self._update_speed_value(speed, sigma)
        R = np.eye(2) * sigma**2

        def hx(s: np.ndarray) -> np.ndarray:
            return np.array([s[_V] * math.cos(s[_PSI]), s[_V] * math.sin(s[_PSI])])

        x = self._ekf.x
        H = np.zeros((2, 5))
        c, s = math.cos(x[_PSI]), math.sin(x[_PSI])
        H[0, _PSI], H[0, _V] = -x[_V] * s, c
        H[1, _PSI], H[1, _V] = x[_V] * c, s
        return self._gated_update(
            "velocity", z, H, R, hx, np.subtract, self.params.position_gate_chi2
        )

    def update_speed(
        self, t_s: float, speed_m_s: float, sigma_m_s: float | None = None
    ) -> UpdateStatus:
        """Fuse a ground speed magnitude (m/s, >= 0), e.g. ``GPS_RAW_INT.vel / 100``.

        Compared with ``|v|`` so that reversing does not fight it.
        """
        sigma = self.params.speed_sigma_m_s if sigma_m_s is None else float(sigma_m_s)
        if not sigma > 0.0:
            raise ValueError(f"sigma_m_s must be > 0 m/s, got {sigma_m_s}")
        status = self._check_time("speed", t_s)
        if status is not None:
            return status
        self._last_t["speed"] = float(t_s)
        return self._update_speed_value(abs(float(speed_m_s)), sigma)

    def _update_speed_value(self, speed: float, sigma: float) -> UpdateStatus:
        sign = 1.0 if self._ekf.x[_V] >= 0.0 else -1.0
        H = np.zeros((1, 5))
        H[0, _V] = sign
        return self._gated_update(
            "speed",
            np.array([speed]),
            H,
            np.array([[sigma**2]]),
            lambda s: np.array([abs(s[_V])]),
            np.subtract,
            self.params.scalar_gate_chi2,
        )

    def update_yaw_rate(
        self, t_s: float, yaw_rate_rad_s: float, sigma_rad_s: float | None = None
    ) -> UpdateStatus:
        """Fuse a yaw rate, ENU rad/s (``ATTITUDE.yawspeed`` through :func:`yaw_rate_enu_from_ned`)."""
        sigma = self.params.yaw_rate_sigma_rad_s if sigma_rad_s is None else float(sigma_rad_s)
        if not sigma > 0.0:
            raise ValueError(f"sigma_rad_s must be > 0 rad/s, got {sigma_rad_s}")
        status = self._check_time("yaw_rate", t_s)
        if status is not None:
            return status
        self._last_t["yaw_rate"] = float(t_s)
        H = np.zeros((1, 5))
        H[0, _W] = 1.0
        return self._gated_update(
            "yaw_rate",
            np.array([float(yaw_rate_rad_s)]),
            H,
            np.array([[sigma**2]]),
            lambda s: s[[_W]],
            np.subtract,
            self.params.scalar_gate_chi2,
        )

    # ------------------------------------------------------------------ internals

    def _check_time(self, kind: str, t_s: float) -> UpdateStatus | None:
        """Stale test; predicts forward when the measurement is newer than the state."""
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s}")
        last = self._last_t.get(kind)
        if (
            last is not None and t_s <= last
        ) or t_s < self._t_s - self.params.max_measurement_lag_s:
            self._stale += 1
            return UpdateStatus.STALE
        if t_s > self._t_s:
            self._advance(t_s)
        return None

    def _init_heading(self, heading_rad: float, sigma_rad: float) -> None:
        P = self._ekf.P
        P[_PSI, :] = 0.0
        P[:, _PSI] = 0.0
        P[_PSI, _PSI] = sigma_rad**2
        self._ekf.x[_PSI] = float(wrap_angle(heading_rad))
        self._has_heading = True

    def _relocate_velocity(self, z: np.ndarray, sigma: float) -> None:
        speed = float(np.hypot(z[0], z[1]))
        P = self._ekf.P
        P[_V, :] = 0.0
        P[:, _V] = 0.0
        P[_V, _V] = sigma**2
        self._ekf.x[_V] = speed
        if speed > 5.0 * sigma:
            self._init_heading(math.atan2(z[1], z[0]), sigma / speed)

    def _gated_update(
        self,
        kind: str,
        z: np.ndarray,
        H: np.ndarray,
        R: np.ndarray,
        hx: Callable[[np.ndarray], np.ndarray],
        residual: Callable[[np.ndarray, np.ndarray], np.ndarray],
        gate_chi2: float,
    ) -> UpdateStatus:
        ekf = self._ekf
        if not np.isfinite(z).all():
            raise ValueError(f"{kind} measurement is not finite: {z.tolist()}")
        y = residual(z, hx(ekf.x))
        S = H @ ekf.P @ H.T + R
        d2 = float(y @ np.linalg.solve(S, y))
        status = UpdateStatus.ACCEPTED
        if d2 > gate_chi2:
            streak = self._streaks.setdefault(kind, _Streak())
            consistent = False
            if streak.innovation is not None:
                dy = residual(y, streak.innovation)
                consistent = float(dy @ np.linalg.solve(2.0 * R, dy)) <= gate_chi2
            streak.count = streak.count + 1 if consistent else 1
            streak.innovation = y
            if streak.count < self.params.relocate_after:
                self._rejected += 1
                return UpdateStatus.REJECTED
            self._streaks.pop(kind, None)
            self._relocations += 1
            if kind == "velocity":
                # Nonlinear in the heading: re-initialise from the measurement itself.
                self._relocate_velocity(z, float(np.sqrt(R[0, 0])))
                return UpdateStatus.RELOCATED
            # A real jump: forget what the observed states were believed to be.
            cols = np.flatnonzero(np.any(H != 0.0, axis=0))
            P = ekf.P
            P[cols, :] = 0.0
            P[:, cols] = 0.0
            P[cols, cols] = 1e6
            status = UpdateStatus.RELOCATED
        self._streaks.pop(kind, None)
        ekf.update(z, lambda _s: H, hx, R=R, residual=residual)
        ekf.x[_PSI] = float(wrap_angle(ekf.x[_PSI]))
        ekf.P = 0.5 * (ekf.P + ekf.P.T)
        return status

    # ------------------------------------------------------------------ output

    @property
    def estimate(self) -> PoseEstimate:
        """The current belief as a frozen :class:`PoseEstimate`."""
        x, P = self._ekf.x, self._ekf.P
        if self._has_position:
            a, b, d = P[_X, _X], P[_X, _Y], P[_Y, _Y]
            lam = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
            pos_sigma = math.sqrt(max(lam, 0.0))
            age = self._t_s - self._last_position_t_s
        else:
            pos_sigma = math.inf
            age = math.inf
        return PoseEstimate(
            t_s=self._t_s,
            x_m=float(x[_X]),
            y_m=float(x[_Y]),
            heading_rad=float(x[_PSI]),
            speed_m_s=float(x[_V]),
            yaw_rate_rad_s=float(x[_W]),
            cov=frozen_array(P),
            position_sigma_m=pos_sigma,
            heading_sigma_rad=math.sqrt(max(P[_PSI, _PSI], 0.0)),
            position_age_s=max(age, 0.0),
            initialized=self._has_position and self._has_heading,
            rejected_updates=self._rejected,
            stale_updates=self._stale,
            relocations=self._relocations,
        )


def _lag_factor(dt: float, tau: float) -> float:
    """exp(-dt / tau); 0 for no lag."""
    return math.exp(-dt / tau) if tau > 0.0 else 0.0


def _angle_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.asarray(wrap_angle(np.asarray(a) - np.asarray(b)), dtype=float)
