"""Orbiters: movers on a circle, told apart from straight movers, and their chord velocity.

The velocity-obstacle cones take each track at constant velocity. A mover on a
circle (the paper's Fig. 20 orbiter) turns away from that straight line: the
cone points where it will not be, and the manoeuvre passes it on the wrong side
or too close. :func:`fit_orbit` fits a circle to a track's recent centres
(Kasa's algebraic fit) and says whether it orbits; :func:`chord_velocity` is the
constant velocity that reaches, after ``tau_s``, the point of that circle the
track reaches turning at its angular speed. Given that velocity, the cones
point at where the orbiter will be when it can be met.

Straight movers must not look like orbiters: their centres, with the tracker's
noise and the drift of a fitted centre as the view of the body changes, fit a
short arc about as well as a line. An orbit is accepted only when the circle
fits the centres markedly better than their best straight line (under
``line_ratio`` of that line's RMS), within ``max_rms_m``, over ``min_arc_rad``
of arc at least, with a radius in ``[min_radius_m, max_radius_m]``.

Pure: arrays in, a frozen result out.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from companion.settings import param

__all__ = ["OrbitParams", "OrbitStatus", "OrbitFit", "fit_orbit", "chord_velocity"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class OrbitParams:
    """When a track's recent centres say it orbits (:func:`fit_orbit`)."""

    enabled: bool = param(True, doc="predict orbiting tracks along their circle (chord velocity)")
    window_s: float = param(
        2.5, doc="the track's centres over this long are fitted", unit="s", gt=0, le=10
    )
    min_points: int = param(12, doc="centres needed in the window", ge=4)
    min_arc_rad: float = param(
        0.4, doc="arc the centres must cover on the circle", unit="rad", gt=0, le=6.3
    )
    max_rms_m: float = param(
        0.15, doc="centres' RMS distance off the circle at most", unit="m", gt=0
    )
    line_ratio: float = param(
        0.5,
        doc="the circle's RMS must be under this share of the best straight line's "
        "(a straight track with noise fits an arc as well as a line)",
        gt=0,
        le=1,
    )
    min_radius_m: float = param(2.0, doc="smallest orbit accepted", unit="m", gt=0)
    max_radius_m: float = param(
        30.0, doc="largest orbit accepted (beyond it the track is near straight)", unit="m", gt=0
    )

    def __post_init__(self) -> None:
        from companion.settings import SettingsError

        if self.max_radius_m <= self.min_radius_m:
            raise SettingsError("max_radius_m", "must be greater than min_radius_m")


class OrbitStatus(enum.StrEnum):
    """Why a fit is or is not an orbit."""

    OK = "ok"
    TOO_FEW = "too few centres"
    DEGENERATE = "no circle through the centres"
    RADIUS = "radius out of range"
    NOT_CIRCLE = "centres not on a circle (or as well on a line)"
    SHORT_ARC = "arc too short"


@dataclasses.dataclass(frozen=True)
class OrbitFit:
    """A circle fitted to a track's centres.

    Attributes
    ----------
    status : OrbitStatus
    center_m : (x, y) of the circle, m (NaN unless fitted)
    radius_m : m (NaN unless fitted)
    angular_speed_rad_s : counter-clockwise positive, rad/s (NaN unless ``OK``)
    rms_m : centres' RMS off the circle, m
    line_rms_m : centres' RMS off their best straight line, m
    """

    status: OrbitStatus
    center_m: tuple[float, float] = (math.nan, math.nan)
    radius_m: float = math.nan
    angular_speed_rad_s: float = math.nan
    rms_m: float = math.nan
    line_rms_m: float = math.nan

    @property
    def ok(self) -> bool:
        return self.status is OrbitStatus.OK


def fit_orbit(t_s, xy_m, params: OrbitParams | None = None) -> OrbitFit:
    """Whether centres ``xy_m`` seen at ``t_s`` lie on a circle, and how fast they go round.

    Parameters
    ----------
    t_s : (N,) array_like
        Times, s (increasing).
    xy_m : (N, 2) array_like
        The track's centres, m.
    params : OrbitParams, optional

    Returns
    -------
    OrbitFit
        ``OK`` with the circle and the angular speed (least squares of the unwrapped
        angle about the centre against time), or the reason it is no orbit.
    """
    p = params if params is not None else OrbitParams()
    t = np.asarray(t_s, float).reshape(-1)
    xy = np.asarray(xy_m, float).reshape(-1, 2)
    if len(t) < p.min_points or len(t) != len(xy):
        return OrbitFit(OrbitStatus.TOO_FEW)
    mean = xy.mean(axis=0)
    u, v = xy[:, 0] - mean[0], xy[:, 1] - mean[1]
    # Kasa: x^2 + y^2 = 2 cx x + 2 cy y + c, linear least squares
    a = np.column_stack([u, v, np.ones_like(u)])
    sol, *_ = np.linalg.lstsq(a, u * u + v * v, rcond=None)
    cx, cy = 0.5 * sol[0], 0.5 * sol[1]
    r2 = sol[2] + cx * cx + cy * cy
    if not (math.isfinite(r2) and r2 > 0.0):
        return OrbitFit(OrbitStatus.DEGENERATE)
    r = math.sqrt(r2)
    center = (float(cx + mean[0]), float(cy + mean[1]))
    if not p.min_radius_m <= r <= p.max_radius_m:
        return OrbitFit(OrbitStatus.RADIUS, center, r)
    off = np.hypot(u - cx, v - cy) - r
    rms = float(np.sqrt(np.mean(off * off)))
    # off the best straight line: the smaller singular value of the centred points
    line = float(np.linalg.svd(np.column_stack([u, v]), compute_uv=False)[-1]) / math.sqrt(len(u))
    if rms > p.max_rms_m or rms > p.line_ratio * line:
        return OrbitFit(OrbitStatus.NOT_CIRCLE, center, r, rms_m=rms, line_rms_m=line)
    ang = np.unwrap(np.arctan2(v - cy, u - cx))
    if abs(ang[-1] - ang[0]) < p.min_arc_rad:
        return OrbitFit(OrbitStatus.SHORT_ARC, center, r, rms_m=rms, line_rms_m=line)
    w = float(np.polyfit(t - t[-1], ang, 1)[0])
    return OrbitFit(OrbitStatus.OK, center, r, w, rms, line)


def chord_velocity(position_m, center_m, angular_speed_rad_s: float, tau_s: float) -> np.ndarray:
    """The constant velocity from ``position_m`` to where it is ``tau_s`` later round the circle.

    Parameters
    ----------
    position_m : (2,) array_like
        The track's centre now, m.
    center_m : (2,) array_like
        The orbit's centre, m.
    angular_speed_rad_s : float
        Counter-clockwise positive, rad/s.
    tau_s : float
        Look-ahead, s (> 0).

    Returns
    -------
    (2,) array, m/s: ``(R(w tau) (p - c) + c - p) / tau``; its length is the
    chord ``2 r sin(|w| tau / 2)`` over ``tau``.
    """
    p = np.asarray(position_m, float)
    c = np.asarray(center_m, float)
    a = angular_speed_rad_s * tau_s
    d = p - c
    rot = np.array(
        [math.cos(a) * d[0] - math.sin(a) * d[1], math.sin(a) * d[0] + math.cos(a) * d[1]]
    )
    return (rot - d) / tau_s
