"""Highest allowable velocity profile along a sampled path (paper Sec. 3).

Limits (paper eq. 2): |dv/dt| <= at_max (tangential) and v^2 |k(s)| <= ar_max
(radial), and v <= v_max. In terms of w = v^2 along the arc length s, the
tangential limit reads |dw/ds| <= 2 at_max (dw/ds = 2 v dv/ds = 2 dv/dt).

The paper seeds the profile at the turning points (TP) of the Bezier corners,
v_TP = min(v_max, sqrt(ar_max / kappa_TP)), and takes the pointwise minimum of the
profiles leaving s forward (from v0), t backward (to vf) and every TP both ways,
each changing speed as fast as at_max allows while v^2 |k| <= ar_max holds. On a
sampled path this module does exactly that with every sample as a seed (the TPs are
samples, see :func:`companion.plan.smooth.sample_path`):

    W_i = min(v_max, ar_max / |k_i|)  (and v0^2 at the first sample, vf^2 at the last)
    w_i = min_j (W_j + 2 at_max |s_i - s_j|)

This is the largest sequence with w_i <= W_i and |w_(i+1) - w_i| <= 2 at_max ds_i,
i.e. constant tangential acceleration of at most at_max between samples. Seeding
from every sample rather than the TPs alone matters: past a TP the curvature limit
ar_max / |k| of a quadratic Bezier corner is convex in s and can rise faster than
2 at_max allows, so the min of TP profiles and the cap alone could accelerate too
hard there. The two minima are one forward and one backward cumulative minimum:

    w_i = min( 2 a s_i + min_(j <= i) (W_j - 2 a s_j),  -2 a s_i + min_(j >= i) (W_j + 2 a s_j) ).

The vehicle's yaw-rate limit adds ``v |k| <= max_yaw_rate`` (held a lag's travel before
each curve; :class:`~companion.plan.types.Limits`), which
:func:`~companion.plan.trajectory.trajectory_from_samples` passes as ``v_cap``.

Times follow from the exact constant-acceleration formula on each interval,
dt = 2 ds / (v_i + v_(i+1)), which stays finite where the speed is 0 at one end.
"""

from __future__ import annotations

import numpy as np

__all__ = ["max_speed_for_curvature", "velocity_profile", "time_along"]


def max_speed_for_curvature(curvature_1_m, ar_max, v_max):
    """Highest speed with v^2 |k| <= ar_max and v <= v_max, m/s.

    Parameters
    ----------
    curvature_1_m : array_like
        Curvature, 1/m (sign ignored; 0 means straight).
    ar_max : float
        Radial acceleration limit, m/s^2 (> 0).
    v_max : float
        Speed limit, m/s (> 0).

    Returns
    -------
    ndarray or float
        min(v_max, sqrt(ar_max / |k|)), m/s (v_max where k = 0).
    """
    k = np.abs(np.asarray(curvature_1_m, float))
    with np.errstate(divide="ignore"):
        v = np.sqrt(ar_max / k)
    out = np.minimum(v_max, v)
    return float(out) if out.ndim == 0 else out


def _check_limits(v_max, at_max, ar_max, v0, vf):
    for name, val, strict in (
        ("v_max", v_max, True),
        ("at_max", at_max, True),
        ("ar_max", ar_max, True),
        ("v0", v0, False),
        ("vf", vf, False),
    ):
        if not np.isfinite(val) or (val <= 0.0 if strict else val < 0.0):
            rel = "> 0" if strict else ">= 0"
            raise ValueError(f"{name}: must be finite and {rel}, got {val}")


def velocity_profile(s_m, curvature_1_m, *, v_max, at_max, ar_max, v0=0.0, vf=0.0, v_cap=None):
    """Highest allowable speed at each sample (paper Sec. 3, see the module docstring).

    Parameters
    ----------
    s_m : array_like, shape (n,)
        Arc length of the samples, m, strictly increasing.
    curvature_1_m : array_like, shape (n,)
        Curvature at the samples, 1/m (signed or not).
    v_max : float
        Speed limit, m/s (> 0).
    at_max : float
        Tangential acceleration limit, m/s^2 (> 0).
    ar_max : float
        Radial acceleration limit, m/s^2 (> 0).
    v0, vf : float
        Speed at the first and at the last sample, m/s (>= 0): upper bounds, met
        exactly whenever the limits allow. When they do not (v0 above the limit at its
        sample, or too fast to slow down for a curve ahead; vf out of reach) the
        profile takes the highest feasible value instead; compare ``speed[0]`` with
        ``v0`` to detect a start the vehicle cannot actually brake from.
    v_cap : array_like, shape (n,), optional
        A further speed limit at each sample, m/s (>= 0; ``inf`` where there is
        none), e.g. the escape lead-in's (:mod:`companion.plan.escape`); it enters
        ``W`` like the curvature limit, so the profile slows down for it in time and
        speeds up from it at ``at_max``.

    Returns
    -------
    ndarray, shape (n,)
        Speed, m/s: never above v_max or sqrt(ar_max / |k|), with
        |v_(i+1)^2 - v_i^2| <= 2 at_max (s_(i+1) - s_i).
    """
    _check_limits(v_max, at_max, ar_max, v0, vf)
    s = np.asarray(s_m, float)
    k = np.asarray(curvature_1_m, float)
    if s.ndim != 1 or k.shape != s.shape:
        raise ValueError(
            f"s_m and curvature_1_m: expected equal 1-D shapes, got {s.shape}, {k.shape}"
        )
    if s.size == 0:
        return np.zeros(0)
    if s.size > 1 and not np.all(np.diff(s) > 0.0):
        raise ValueError("s_m: must be strictly increasing")
    W = max_speed_for_curvature(k, ar_max, v_max) ** 2
    W = np.atleast_1d(W).astype(float)
    if v_cap is not None:
        cap = np.asarray(v_cap, float)
        if cap.shape != s.shape or np.any(np.isnan(cap)) or np.any(cap < 0.0):
            raise ValueError(
                f"v_cap: expected shape {s.shape} of values >= 0, got shape {cap.shape}"
            )
        W = np.minimum(W, cap * cap)
    W[0] = min(W[0], v0 * v0)
    W[-1] = min(W[-1], vf * vf)
    two_a = 2.0 * at_max
    rel = s - s[0]  # keep the products small
    fwd = two_a * rel + np.minimum.accumulate(W - two_a * rel)
    bwd = -two_a * rel + np.minimum.accumulate((W + two_a * rel)[::-1])[::-1]
    w = np.minimum(np.minimum(fwd, bwd), W)
    return np.sqrt(np.maximum(w, 0.0))


def time_along(s_m, speed_m_s):
    """Time of arrival at each sample, s, from the start (t_0 = 0).

    Exact for constant tangential acceleration between samples:
    dt_i = 2 (s_(i+1) - s_i) / (v_i + v_(i+1)). An interval with zero speed at both
    ends is never reached (inf).

    Parameters
    ----------
    s_m : array_like, shape (n,)
        Arc length, m, non-decreasing.
    speed_m_s : array_like, shape (n,)
        Speed, m/s (>= 0).

    Returns
    -------
    ndarray, shape (n,)
        t_s, s.
    """
    s = np.asarray(s_m, float)
    v = np.asarray(speed_m_s, float)
    if s.shape != v.shape or s.ndim != 1:
        raise ValueError(f"s_m and speed_m_s: expected equal 1-D shapes, got {s.shape}, {v.shape}")
    if s.size == 0:
        return np.zeros(0)
    ds = np.diff(s)
    vs = v[:-1] + v[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = np.where(ds > 0.0, 2.0 * ds / vs, 0.0)
    dt = np.where((ds > 0.0) & (vs <= 0.0), np.inf, dt)
    return np.concatenate([[0.0], np.cumsum(dt)])
