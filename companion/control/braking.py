"""Braking that keeps steering: stopping distances, path look-ahead, braking arcs.

DESIGN.md, "Safety invariants": at any instant the commanded speed can be braked
to zero before the first point along the path that is not known free, and a stop
brakes along the last clear path, steering as pure pursuit would, never with yaw
rate 0 by default. With no clear path, the braking arc of largest clearance is
taken. This module holds the geometry of those rules; the supervisor applies them.

* :func:`stopping_distance_m` -- ``v^2 / (2 a) + v tau``: the distance to brake
  from ``v`` at the braking limit ``a`` behind a speed lag ``tau``.
* :func:`stoppable_speed_m_s` -- its inverse: the highest speed that stops within
  a distance.
* :func:`first_blocked_m` -- the arc length, along a sampled path from the
  vehicle's progress, of the first sample inside a grown obstacle or outside the
  space seen free.
* :func:`braking_arcs` -- constant-curvature arcs within the vehicle's limits,
  each driven while braking to rest, ranked by the clearance of the body from
  the obstacles and the corridor over the stopping distance.

Everything is pure: arrays in, arrays and small dataclasses out.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = [
    "stopping_distance_m",
    "stoppable_speed_m_s",
    "first_blocked_m",
    "BrakingArc",
    "braking_arcs",
    "arc_points",
    "clearance_m",
    "clearances_m",
    "rank_key",
]


def stopping_distance_m(speed_m_s: float, decel_m_s2: float, lag_s: float = 0.0) -> float:
    """Distance to brake from ``speed_m_s`` to rest, m.

    ``v^2 / (2 a)`` at the braking limit ``a = decel_m_s2``, plus ``v * lag_s`` of
    travel before the vehicle's speed responds (its speed time constant).

    >>> stopping_distance_m(9.0, 3.0)  # 81 / 6
    13.5
    """
    v = max(float(speed_m_s), 0.0)
    return v * v / (2.0 * float(decel_m_s2)) + v * max(float(lag_s), 0.0)


def stoppable_speed_m_s(distance_m: float, decel_m_s2: float, lag_s: float = 0.0) -> float:
    """The highest speed that brakes to rest within ``distance_m``, m/s.

    Solves ``v^2 / (2 a) + v tau = d`` for ``v >= 0``: ``v = a (sqrt(tau^2 + 2 d / a) - tau)``.

    >>> round(stoppable_speed_m_s(13.5, 3.0), 9)  # sqrt(2 * 3 * 13.5)
    9.0
    """
    d = float(distance_m)
    if not d > 0.0:
        return 0.0
    if math.isinf(d):
        return math.inf
    a, tau = float(decel_m_s2), max(float(lag_s), 0.0)
    return a * (math.sqrt(tau * tau + 2.0 * d / a) - tau)


def first_blocked_m(
    s_m: np.ndarray,
    xy_m: np.ndarray,
    *,
    obstacles_m: np.ndarray | None = None,
    seen: np.ndarray | None = None,
) -> float:
    """Arc length from ``s_m[0]`` to the first sample not known free, m (inf if none).

    Parameters
    ----------
    s_m : (P,) array
        Arc length of the samples, m (increasing), from the vehicle's progress on.
    xy_m : (P, 2) array
        The samples, ENU m.
    obstacles_m : (O, 3) array, optional
        Obstacles as (x, y, radius) rows, already grown by the body and margin, m.
    seen : (P,) bool array, optional
        Which samples the sensor has seen free (:class:`companion.estimate.seen.SeenSpace`).
    """
    s = np.asarray(s_m, float).reshape(-1)
    xy = np.asarray(xy_m, float).reshape(-1, 2)
    if s.size == 0:
        return math.inf
    bad = np.zeros(s.size, bool)
    if obstacles_m is not None:
        obs = np.asarray(obstacles_m, float).reshape(-1, 3)
        if obs.shape[0]:
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            near = (
                (obs[:, 0] + obs[:, 2] >= lo[0])
                & (obs[:, 0] - obs[:, 2] <= hi[0])
                & (obs[:, 1] + obs[:, 2] >= lo[1])
                & (obs[:, 1] - obs[:, 2] <= hi[1])
            )
            o = obs[near]
            if o.shape[0]:
                d = np.hypot(xy[:, None, 0] - o[None, :, 0], xy[:, None, 1] - o[None, :, 1])
                bad |= np.any(d < o[None, :, 2], axis=1)
    if seen is not None:
        bad |= ~np.asarray(seen, bool).reshape(-1)
    hit = np.flatnonzero(bad)
    return float(s[hit[0]] - s[0]) if hit.size else math.inf


@dataclasses.dataclass(frozen=True, kw_only=True)
class BrakingArc:
    """One braking manoeuvre: a constant curvature held while braking to rest.

    Attributes
    ----------
    curvature_1_m : signed curvature, 1/m (positive turns left)
    obstacle_clearance_m : least clearance of the body from the obstacles over the
        stopping distance, m (negative: it would hit)
    corridor_clearance_m : the same from the corridor's edges, m (negative: it leaves)
    """

    curvature_1_m: float
    obstacle_clearance_m: float
    corridor_clearance_m: float = math.inf

    @property
    def clearance_m(self) -> float:
        """The smaller of the two clearances, m."""
        return min(self.obstacle_clearance_m, self.corridor_clearance_m)

    @property
    def key(self) -> tuple:
        return rank_key(self.obstacle_clearance_m, self.corridor_clearance_m)


def arc_points(
    x_m: float, y_m: float, heading_rad: float, curvatures_1_m: np.ndarray, length_m: float, n: int
) -> np.ndarray:
    """Points along constant-curvature arcs from a pose, shape (K, n, 2).

    Arc ``k`` at arc lengths ``linspace(0, length_m, n)``:
    ``x = x0 + (sin(psi0 + k s) - sin psi0) / k``, ``y = y0 - (cos(psi0 + k s) - cos psi0) / k``
    (the straight line when ``k = 0``).
    """
    k = np.asarray(curvatures_1_m, float).reshape(-1, 1)
    s = np.linspace(0.0, max(float(length_m), 0.0), max(int(n), 2))[None, :]
    psi0 = float(heading_rad)
    ks = k * s
    small = np.abs(k) < 1e-9
    safe_k = np.where(small, 1.0, k)
    # (sin(psi0 + ks) - sin psi0) / k, with its limit s cos psi0 for k -> 0
    dx = np.where(small, s * math.cos(psi0), (np.sin(psi0 + ks) - math.sin(psi0)) / safe_k)
    dy = np.where(small, s * math.sin(psi0), (math.cos(psi0) - np.cos(psi0 + ks)) / safe_k)
    return np.stack([x_m + dx, y_m + dy], axis=-1)


def clearance_m(
    points_m: np.ndarray,
    *,
    obstacles_m: np.ndarray,
    body_radius_m: float,
    region=None,
    region_slack_m: float = 0.0,
) -> np.ndarray:
    """Least clearance of a body (a disc of ``body_radius_m``) along each row of points, m.

    Parameters
    ----------
    points_m : (K, n, 2) array
        K candidate paths of n points each.
    obstacles_m : (O, 3) array
        Bare obstacles (x, y, radius), m.
    body_radius_m : float
        The body as a disc about the reference point, m.
    region : shapely geometry, optional
        Where the body's centre may be (the corridor shrunk by the body); a point
        outside counts its distance outside as negative clearance.
    region_slack_m : float
        Added to the distances from ``region``'s edge (the safety margin the region
        was shrunk by beyond the body, so that both terms measure the same body).

    Returns
    -------
    (K,) array: inf when nothing is near.
    """
    obstacle, corridor = clearances_m(
        points_m,
        obstacles_m=obstacles_m,
        body_radius_m=body_radius_m,
        region=region,
        region_slack_m=region_slack_m,
    )
    return np.minimum(obstacle, corridor)


def clearances_m(
    points_m: np.ndarray,
    *,
    obstacles_m: np.ndarray,
    body_radius_m: float,
    region=None,
    region_slack_m: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(obstacle, corridor) clearance along each row of points, m (see :func:`clearance_m`)."""
    p = np.asarray(points_m, float)
    K, n = p.shape[0], p.shape[1]
    out = np.full(K, math.inf)
    corridor = np.full(K, math.inf)
    obs = np.asarray(obstacles_m, float).reshape(-1, 3)
    if obs.shape[0]:
        d = np.hypot(
            p[:, :, None, 0] - obs[None, None, :, 0], p[:, :, None, 1] - obs[None, None, :, 1]
        )
        gap = d - obs[None, None, :, 2] - float(body_radius_m)
        out = np.minimum(out, gap.min(axis=(1, 2)))
    if region is not None and K * n:
        import shapely

        flat = p.reshape(-1, 2)
        pts = shapely.points(flat[:, 0], flat[:, 1])
        inside = shapely.contains_xy(region, flat[:, 0], flat[:, 1])
        dist = shapely.distance(region.boundary, pts)
        # inside: its distance to the edge beyond what the body already took; outside: negative
        signed = np.where(inside, dist, -dist).reshape(K, n) + float(region_slack_m)
        corridor = signed.min(axis=1)
    return out, corridor


def rank_key(obstacle_m: float, corridor_m: float, enough_m: float = 0.3) -> tuple:
    """Sort key of a braking candidate, best first: obstacles before the corridor.

    A collision is the worst outcome, so the obstacle clearance ranks first, up to
    ``enough_m`` (beyond it more clearance buys nothing); then the corridor's, the
    same way (a corridor edge is a boundary to respect, seldom a wall). Rounded to
    the centimetre, so that near-equal candidates tie.
    """
    return (
        -round(min(float(obstacle_m), enough_m), 2),
        -round(min(float(corridor_m), enough_m), 2),
    )


def braking_arcs(
    *,
    x_m: float,
    y_m: float,
    heading_rad: float,
    speed_m_s: float,
    decel_m_s2: float,
    lag_s: float,
    max_yaw_rate_rad_s: float,
    max_radial_accel_m_s2: float,
    obstacles_m: np.ndarray,
    body_radius_m: float,
    region=None,
    region_slack_m: float = 0.0,
    n_arcs: int = 9,
    extra_curvatures_1_m: tuple[float, ...] = (),
    samples: int = 16,
) -> tuple[BrakingArc, ...]:
    """Braking arcs from a pose, each with the body's clearance while braking to rest.

    The curvatures are ``n_arcs`` values evenly spread over ``[-k_max, k_max]`` with
    ``k_max = min(max_yaw_rate / v, max_radial_accel / v^2)`` at the current speed
    (so no arc breaks a limit while braking: both bounds only loosen as ``v``
    falls), plus ``extra_curvatures_1_m`` (e.g. the curvature pure pursuit asks
    for on the last path), clipped to the same bounds.

    Returns
    -------
    tuple of BrakingArc, best first (:func:`rank_key`: the obstacle clearance, up to
    0.3 m, then the corridor's; ties: the first given, then the smallest |curvature|).
    """
    v = max(float(speed_m_s), 0.0)
    length = stopping_distance_m(v, decel_m_s2, lag_s)
    vv = max(v, 1e-3)
    k_max = min(float(max_yaw_rate_rad_s) / vv, float(max_radial_accel_m_s2) / (vv * vv))
    k_max = min(k_max, 1.0 / max(body_radius_m, 1e-3))  # no tighter than the body turning in place
    ks = list(np.clip(np.asarray(extra_curvatures_1_m, float), -k_max, k_max))
    ks += list(np.linspace(-k_max, k_max, max(int(n_arcs), 1)) if n_arcs > 1 else [0.0])
    k_arr = np.asarray(ks, float)
    pts = arc_points(x_m, y_m, heading_rad, k_arr, length, samples)
    obs_c, corr_c = clearances_m(
        pts,
        obstacles_m=obstacles_m,
        body_radius_m=body_radius_m,
        region=region,
        region_slack_m=region_slack_m,
    )
    # obstacles first, then the corridor (rank_key); ties prefer the earlier candidates
    # (the path's own curvature), then the straighter arc
    order = sorted(
        range(k_arr.size),
        key=lambda i: (
            *rank_key(obs_c[i], corr_c[i]),
            i >= len(extra_curvatures_1_m),
            abs(k_arr[i]),
        ),
    )
    return tuple(
        BrakingArc(
            curvature_1_m=float(k_arr[i]),
            obstacle_clearance_m=float(obs_c[i]),
            corridor_clearance_m=float(corr_c[i]),
        )
        for i in order
    )
