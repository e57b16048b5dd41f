"""Assemble a :class:`~companion.plan.types.Trajectory` from a smoothed path and limits.

Samples the smoothed path (:func:`companion.plan.smooth.sample_path`), computes the
highest allowable velocity profile on those samples
(:func:`companion.plan.velocity.velocity_profile`) and the arrival times
(:func:`companion.plan.velocity.time_along`).
"""

from __future__ import annotations

import math

import numpy as np

from companion.plan.smooth import PathSamples, SmoothPath, sample_path
from companion.plan.types import Limits, Trajectory
from companion.plan.velocity import time_along, velocity_profile

__all__ = ["build_trajectory", "trajectory_from_samples"]


def trajectory_from_samples(
    samples: PathSamples,
    limits: Limits,
    *,
    v0_m_s: float = 0.0,
    vf_m_s: float = 0.0,
    v_cap_m_s=None,
) -> Trajectory:
    """The trajectory along already sampled path points.

    Parameters
    ----------
    samples : PathSamples
        Arc length, position, heading and curvature of the path.
    limits : Limits
        Speed, tangential and radial acceleration limits.
    v0_m_s, vf_m_s : float
        Speed at the start and at the end, m/s (see
        :func:`~companion.plan.velocity.velocity_profile` for values above the limit).
    v_cap_m_s : array_like, optional
        A further speed limit per sample, m/s (the escape lead-in's; ``inf``: none).

    Returns
    -------
    Trajectory
    """
    k = samples.limit_curvature_1_m  # at a curve's end, its curvature rather than the line's
    if math.isfinite(limits.max_yaw_rate_rad_s):
        steer = _yaw_rate_cap(samples.s_m, k, limits)
        v_cap_m_s = steer if v_cap_m_s is None else np.minimum(v_cap_m_s, steer)
    speed = velocity_profile(
        samples.s_m,
        k,
        v_max=limits.max_speed_m_s,
        at_max=limits.max_tangential_accel_m_s2,
        ar_max=limits.max_radial_accel_m_s2,
        v0=v0_m_s,
        vf=vf_m_s,
        v_cap=v_cap_m_s,
    )
    return Trajectory(
        s_m=samples.s_m,
        x_m=samples.x_m,
        y_m=samples.y_m,
        heading_rad=samples.heading_rad,
        curvature_1_m=samples.curvature_1_m,
        speed_m_s=speed,
        t_s=time_along(samples.s_m, speed),
    )


def _yaw_rate_cap(s_m: np.ndarray, curvature_1_m: np.ndarray, limits: Limits) -> np.ndarray:
    """The speed cap ``max_yaw_rate / |k|`` (at least ``min_curve_speed_m_s``) at each
    sample, held from ``speed_lag_s x v_max`` before each curve (the least cap over that
    stretch ahead), m/s (see :class:`Limits`)."""
    with np.errstate(divide="ignore"):
        cap = limits.max_yaw_rate_rad_s / np.abs(np.asarray(curvature_1_m, float))
    cap = np.maximum(cap, min(limits.min_curve_speed_m_s, limits.max_speed_m_s))
    reach = limits.speed_lag_s * limits.max_speed_m_s
    s = np.asarray(s_m, float)
    if reach <= 0.0 or s.size < 2:
        return cap
    n = s.size
    idx = np.arange(n)
    held = cap.copy()
    m = 1
    while True:  # the samples within `reach` ahead, one offset at a time
        j = np.minimum(idx + m, n - 1)
        within = (idx + m < n) & (s[j] - s <= reach)
        if not within.any():
            return held
        held = np.where(within, np.minimum(held, cap[j]), held)
        m += 1


def build_trajectory(
    path: SmoothPath,
    limits: Limits,
    *,
    v0_m_s: float = 0.0,
    vf_m_s: float = 0.0,
    spacing_m: float = 0.5,
) -> Trajectory:
    """Sample ``path`` at most ``spacing_m`` apart and attach the velocity profile.

    Parameters
    ----------
    path : SmoothPath
        An ``OK`` smoothed path (:func:`companion.plan.smooth.smooth_path`).
    limits : Limits
        Vehicle limits.
    v0_m_s, vf_m_s : float
        Speed at the start and at the end of the path, m/s (>= 0).
    spacing_m : float
        Largest distance between samples along the path, m (> 0; the planner's
        output contract asks for 0.5 m or less).

    Returns
    -------
    Trajectory
        Samples with speed and time of arrival; its turning points are samples.

    Raises
    ------
    ValueError
        If ``path`` is not ``OK`` or a limit is not positive.
    """
    samples = sample_path(path, spacing_m=spacing_m)
    return trajectory_from_samples(samples, limits, v0_m_s=v0_m_s, vf_m_s=vf_m_s)
