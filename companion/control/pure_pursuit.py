"""Pure pursuit (Park, Deyst and How's L1 guidance law) with a speed-scheduled look-ahead.

Paper Sec. 3 and DESIGN.md "Pure pursuit". Each step:

1. The vehicle's projection on the path (:func:`companion.control.progress.project`).
2. Look-ahead ``L1 = clamp(lookahead_time_s * v, lookahead_min_m,
   lookahead_max_m)``, then bounded by the path's shortest local wavelength:
   Park et al. need ``L1`` below about a quarter of the wavelength of the
   path's highest-frequency content. Locally a path of curvature ``k`` repeats
   over ``2 pi / |k|`` (the osculating circle's circumference), so ``L1 <=
   wavelength_fraction * 2 pi / max|k|`` with ``max|k|`` taken over the arc the
   reference point can reach, ``[s, s + L1]``. Near a tight turn this bound wins
   over ``lookahead_min_m``; on a circle of radius ``R`` it gives ``L1 <= pi R / 2
   < 2 R``, so the look-ahead circle always meets the path ahead. It never goes below
   ``lookahead_floor_m``: a plan may hold a corner of a few centimetres radius (two
   gates close together in a narrow passage), and a reference that near the vehicle
   flips from side to side at each step (it circled at the floor speed, heading
   swinging 70 deg either way, then left the corner 60 deg off the path).
3. Reference point: the first point of the path ahead of the projection at
   straight-line distance ``L1`` from the vehicle. When the vehicle is farther
   than ``L1 / sqrt(2)`` from the path, ``L1`` grows to ``sqrt(2) |cross-track|``
   so that the reference stays ahead (the path is intercepted at 45 degrees).
   Never beyond the end: when the end is nearer than ``L1``, the end is the
   reference.
4. ``eta`` = angle from the velocity vector (the heading) to the line of sight,
   curvature ``k = 2 sin(eta) / L1`` (``|eta| > 90 deg`` counts as 90 deg: turn
   as hard as the law allows), yaw rate ``v k`` with ``v`` the vehicle's speed,
   clamped to ``max_yaw_rate_rad_s`` and to ``max_radial_accel_m_s2 / v``.
5. Speed: the profile's speed at the projection plus ``speed_lead_time_s`` of
   travel (the autopilot follows the speed setpoint with a lag; leading by
   about its time constant keeps the real speed on the profile). When the
   projection is within ``goal_tolerance_m`` of the end (arc length; a path
   that passes near its own end point earlier does not count), or the vehicle
   is past the end, the command is the profile's final speed (``vf``,
   normally 0) with zero yaw rate, and ``arrived`` is set.
6. Speed regulation (as Nav2's regulated pure pursuit regulates by curvature): the
   vehicle cannot turn at ``k`` faster than ``min(max_yaw_rate_rad_s / |k|,
   sqrt(max_radial_accel_m_s2 / |k|))``, so the speed command is at most that, and
   at least ``regulated_min_speed_m_s``. On the path the law demands the path's own
   curvature, which the profile already allows for, and this never binds; it binds
   when the vehicle is far off the path's heading (after an avoidance manoeuvre, a
   turn-back): it turns round there at walking pace instead of swinging wide at the
   profile's speed with the yaw rate clamped.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.control.progress import Progress, ProgressParams, project
from companion.mission.geodesy import wrap_angle
from companion.plan.types import Trajectory
from companion.plan.velocity import max_speed_for_curvature
from companion.settings import SettingsError, param

__all__ = [
    "PurePursuitParams",
    "Command",
    "lookahead_distance",
    "steerable_speed",
    "pure_pursuit",
    "PathTracker",
]


@dataclasses.dataclass(frozen=True, kw_only=True)
class PurePursuitParams:
    """Parameters of the L1 guidance law and its speed command."""

    lookahead_min_m: float = param(2.0, doc="shortest scheduled look-ahead L1", unit="m", gt=0)
    lookahead_max_m: float = param(20.0, doc="longest look-ahead L1", unit="m", gt=0)
    lookahead_time_s: float = param(
        0.6, doc="look-ahead per unit speed: L1 = this x speed before clamping", unit="s", ge=0
    )
    wavelength_fraction: float = param(
        0.25,
        doc="L1 at most this fraction of the local path wavelength 2 pi / |curvature|",
        gt=0,
        le=1,
    )
    lookahead_floor_m: float = param(
        0.5,
        doc="L1 never below this, however tight the path's curvature (a corner of a few cm "
        "radius would give a reference a few cm ahead: too near to steer by)",
        unit="m",
        gt=0,
    )
    max_yaw_rate_rad_s: float = param(1.5, doc="yaw rate limit of the vehicle", unit="rad/s", gt=0)
    max_radial_accel_m_s2: float = param(
        5.0,
        doc="radial acceleration limit (paper ar_max): |yaw rate| <= ar_max / v",
        unit="m/s^2",
        gt=0,
    )
    speed_lead_time_s: float = param(
        0.3,
        doc="take the profile's speed this far ahead in time (compensates the autopilot's lag)",
        unit="s",
        ge=0,
    )
    regulated_min_speed_m_s: float = param(
        0.5,
        doc="speed regulation: the speed command is at most the speed that can turn at "
        "the curvature the law demands (yaw-rate and radial limits), and at least this "
        "(inf: no regulation)",
        unit="m/s",
        ge=0,
    )
    goal_tolerance_m: float = param(
        0.3, doc="this close to the end (or past it) the vehicle has arrived", unit="m", ge=0
    )

    def __post_init__(self) -> None:
        if self.lookahead_floor_m > self.lookahead_min_m:
            raise SettingsError(
                "lookahead_floor_m",
                f"must be <= lookahead_min_m ({self.lookahead_min_m:g} m), "
                f"got {self.lookahead_floor_m:g}",
            )
        if self.lookahead_min_m > self.lookahead_max_m:
            raise SettingsError(
                "lookahead_max_m",
                f"must be >= lookahead_min_m ({self.lookahead_min_m:g} m), "
                f"got {self.lookahead_max_m:g}",
            )


@dataclasses.dataclass(frozen=True, kw_only=True)
class Command:
    """One tracking command.

    Attributes
    ----------
    speed_m_s : speed setpoint, m/s (the profile's, regulated by the curvature)
    yaw_rate_rad_s : ENU yaw-rate setpoint (counter-clockwise positive), rad/s
        (MAVLink's NED yaw rate is its negative)
    curvature_1_m : curvature demanded by the law before the yaw-rate clamp, 1/m
    lookahead_m : look-ahead distance L1 used, m
    cross_track_m : signed cross-track error, m (left positive)
    s_m : arc position of the vehicle's projection, m
    target_m : (x, y) reference point, ENU m
    eta_rad : angle from the heading to the line of sight, rad
    yaw_rate_limited : the yaw rate was clamped
    arrived : the vehicle is at (or past) the end of the path
    profile_speed_m_s : the profile's speed (led by the lag) before the regulation, m/s
    """

    speed_m_s: float
    yaw_rate_rad_s: float
    curvature_1_m: float
    lookahead_m: float
    cross_track_m: float
    s_m: float
    target_m: tuple[float, float] = (math.nan, math.nan)
    eta_rad: float = 0.0
    yaw_rate_limited: bool = False
    arrived: bool = False
    profile_speed_m_s: float = math.nan


def lookahead_distance(
    speed_m_s: float, max_abs_curvature_1_m: float, params: PurePursuitParams
) -> float:
    """Speed-scheduled L1, bounded by the local wavelength.

    ``clamp(lookahead_time_s * |v|, lookahead_min_m, lookahead_max_m)``, then at
    most ``wavelength_fraction * 2 pi / max_abs_curvature_1_m``, and at least
    ``lookahead_floor_m``.
    """
    p = params
    L = min(max(p.lookahead_time_s * abs(float(speed_m_s)), p.lookahead_min_m), p.lookahead_max_m)
    k = abs(float(max_abs_curvature_1_m))
    if k > 0.0:
        L = min(L, p.wavelength_fraction * 2.0 * math.pi / k)
    return max(L, p.lookahead_floor_m)


def _max_curvature_ahead(traj: Trajectory, s0: float, horizon_m: float) -> float:
    s = traj.s_m
    i0 = max(int(np.searchsorted(s, s0, side="right")) - 1, 0)
    i1 = min(int(np.searchsorted(s, s0 + horizon_m, side="right")) + 1, s.shape[0])
    return float(np.max(np.abs(traj.curvature_1_m[i0:i1]))) if i1 > i0 else 0.0


def _reference_point(
    traj: Trajectory, prog: Progress, px: float, py: float, L: float
) -> tuple[float, float, bool]:
    """First path point ahead of the projection at distance L; (x, y, is_end)."""
    x, y, s = traj.x_m, traj.y_m, traj.s_m
    n = s.shape[0]
    if n == 1:
        return float(x[0]), float(y[0]), True
    # Samples after the projection, up to an arc length where the crossing must be.
    i_start = prog.index + 1
    s_stop = prog.s_m + 4.0 * L + abs(prog.cross_track_m)
    i_stop = min(int(np.searchsorted(s, s_stop, side="right")) + 1, n)
    xs = np.concatenate([[prog.x_m], x[i_start:i_stop]])
    ys = np.concatenate([[prog.y_m], y[i_start:i_stop]])
    d = np.hypot(xs - px, ys - py)
    out = np.flatnonzero(d >= L)
    if out.size == 0 or out[0] == 0:
        if out.size == 0 and i_stop == n:
            return float(x[-1]), float(y[-1]), True
        j = int(out[0]) if out.size else d.size - 1
        return float(xs[j]), float(ys[j]), i_start + j - 1 == n - 1
    j = int(out[0])
    # Crossing on segment (j-1 -> j): |a + t (b - a) - p| = L, the root leaving the circle.
    ax, ay = xs[j - 1] - px, ys[j - 1] - py
    bx, by = xs[j] - xs[j - 1], ys[j] - ys[j - 1]
    qa = bx * bx + by * by
    qb = 2.0 * (ax * bx + ay * by)
    qc = ax * ax + ay * ay - L * L
    disc = max(qb * qb - 4.0 * qa * qc, 0.0)
    t = (-qb + math.sqrt(disc)) / (2.0 * qa) if qa > 0.0 else 1.0
    t = min(max(t, 0.0), 1.0)
    return float(xs[j - 1] + t * bx), float(ys[j - 1] + t * by), False


def pure_pursuit(
    trajectory: Trajectory,
    x_m: float,
    y_m: float,
    heading_rad: float,
    speed_m_s: float,
    progress: Progress,
    params: PurePursuitParams | None = None,
) -> Command:
    """One L1 guidance step.

    Parameters
    ----------
    trajectory : Trajectory
        Path and velocity profile.
    x_m, y_m, heading_rad, speed_m_s : float
        Vehicle pose (ENU m, rad) and forward speed (m/s), e.g. from the pose filter.
    progress : Progress
        The vehicle's projection on ``trajectory`` (:func:`project`).
    params : PurePursuitParams, optional

    Returns
    -------
    Command
    """
    p = params if params is not None else PurePursuitParams()
    traj = trajectory
    px, py = float(x_m), float(y_m)
    v = max(float(speed_m_s), 0.0)
    v_end = float(traj.speed_m_s[-1])
    if progress.overshoot_m > 0.0 or progress.remaining_m <= p.goal_tolerance_m:
        return Command(
            speed_m_s=v_end,
            profile_speed_m_s=v_end,
            yaw_rate_rad_s=0.0,
            curvature_1_m=0.0,
            lookahead_m=0.0,
            cross_track_m=progress.cross_track_m,
            s_m=progress.s_m,
            target_m=(float(traj.x_m[-1]), float(traj.y_m[-1])),
            arrived=True,
        )
    L_sched = lookahead_distance(v, 0.0, p)
    kmax = _max_curvature_ahead(traj, progress.s_m, L_sched)
    L = lookahead_distance(v, kmax, p)
    L = max(L, math.sqrt(2.0) * abs(progress.cross_track_m))
    tx, ty, _ = _reference_point(traj, progress, px, py, L)
    eta = float(wrap_angle(math.atan2(ty - py, tx - px) - float(heading_rad)))
    s_eta = math.copysign(1.0, eta) if abs(eta) > math.pi / 2.0 else math.sin(eta)
    k = 2.0 * s_eta / L
    w = v * k
    w_max = p.max_yaw_rate_rad_s
    if v > 0.0:
        w_max = min(w_max, p.max_radial_accel_m_s2 / v)
    limited = abs(w) > w_max
    w = max(-w_max, min(w_max, w))
    # Speed from the profile, a lag's worth of travel ahead.
    s_lead = min(progress.s_m + v * p.speed_lead_time_s, float(traj.s_m[-1]))
    speed = float(np.interp(s_lead, traj.s_m, traj.speed_m_s))
    return Command(
        speed_m_s=min(speed, steerable_speed(k, p)),
        profile_speed_m_s=speed,
        yaw_rate_rad_s=float(w),
        curvature_1_m=float(k),
        lookahead_m=float(L),
        cross_track_m=progress.cross_track_m,
        s_m=progress.s_m,
        target_m=(tx, ty),
        eta_rad=eta,
        yaw_rate_limited=bool(limited),
    )


def steerable_speed(curvature_1_m: float, params: PurePursuitParams) -> float:
    """The highest speed that turns at ``curvature_1_m`` within the limits, m/s.

    ``min(max_yaw_rate_rad_s / |k|, sqrt(max_radial_accel_m_s2 / |k|))``, at least
    ``regulated_min_speed_m_s``; inf for a straight line or with the regulation off
    (``regulated_min_speed_m_s = inf``).
    """
    k = abs(float(curvature_1_m))
    floor = params.regulated_min_speed_m_s
    if k <= 0.0 or not math.isfinite(floor):
        return math.inf
    # the radial limit under the yaw rate's speed, max_yaw_rate / |k|
    v = max_speed_for_curvature(k, params.max_radial_accel_m_s2, params.max_yaw_rate_rad_s / k)
    return max(v, floor)


class PathTracker:
    """Pure pursuit on one trajectory, remembering the arc position between steps.

    Parameters
    ----------
    trajectory : Trajectory
        The path to follow (a replan makes a new tracker).
    params : PurePursuitParams, optional
    progress_params : ProgressParams, optional
    """

    def __init__(
        self,
        trajectory: Trajectory,
        params: PurePursuitParams | None = None,
        progress_params: ProgressParams | None = None,
    ):
        self.trajectory = trajectory
        self.params = params if params is not None else PurePursuitParams()
        self.progress_params = progress_params if progress_params is not None else ProgressParams()
        self._last_s: float | None = None
        self.last_progress: Progress | None = None

    def step(self, x_m: float, y_m: float, heading_rad: float, speed_m_s: float) -> Command:
        """Project the pose, then compute the command."""
        prog = project(self.trajectory, x_m, y_m, self._last_s, self.progress_params)
        self._last_s = prog.s_m
        self.last_progress = prog
        return pure_pursuit(self.trajectory, x_m, y_m, heading_rad, speed_m_s, prog, self.params)
