"""Narrow passages: where the vehicle could not leave a mover's way, it drives slower.

Beside a static obstacle near a wall, or through a gap between two, the vehicle cannot
move aside for something coming the other way: the only ways out are to stop before the
passage or to be through it first. Both depend on the speed at which it is entered: at
10 m/s a rover needs about 17 m (and its speed lag's travel) to stop, more than a 40 m
sensor leaves it when a mover closing at 3 m/s comes into view beyond a gap. So the
velocity profile is capped at ``narrow_speed_m_s`` on the samples where the *lateral
room* is under ``narrow_room_m`` (the profile's backward pass then slows the vehicle
before the passage, at the tangential limit).

The lateral room at a sample is how far the vehicle's centre could move across the path,
left plus right, before it meets a grown obstacle or the edge of the shrunk corridor (the
planner's configuration space: obstacles grown and the corridor shrunk by half the
width plus the margin). Open corridor: the width minus the body's; a gap of width g
between two obstacles: g minus the body's width and twice the margin.

Pure: arrays in, arrays out.
"""

from __future__ import annotations

import numpy as np

__all__ = ["lateral_room", "narrow_speed_cap"]

_RUN = 32  # points cast together against what is near them


def _ray_circles(p: np.ndarray, u: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """(N,) distance along each ray ``p + t u`` (t > 0, |u| = 1) to the first circle, m.

    A ray starting inside a circle meets it at 0. ``inf``: none met.
    """
    if circles.shape[0] == 0:
        return np.full(p.shape[0], np.inf)
    d = p[:, None, :] - circles[None, :, :2]  # (N, M, 2)
    b = np.einsum("nmk,nk->nm", d, u)
    c = np.einsum("nmk,nmk->nm", d, d) - circles[None, :, 2] ** 2
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(disc)  # the near root
    t = np.where(c <= 0.0, 0.0, t)  # inside
    t = np.where((disc >= 0.0) & (t >= 0.0), t, np.inf)
    return t.min(axis=1)


def _ray_segments(p: np.ndarray, u: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(N,) distance along each ray ``p + t u`` (t >= 0, |u| = 1) to the first segment, m."""
    if edges.shape[0] == 0:
        return np.full(p.shape[0], np.inf)
    a = edges[None, :, 0, :]  # (1, E, 2)
    e = edges[None, :, 1, :] - a
    r = a - p[:, None, :]  # (N, E, 2)
    uu = u[:, None, :]
    den = uu[..., 0] * e[..., 1] - uu[..., 1] * e[..., 0]  # u x e
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (r[..., 0] * e[..., 1] - r[..., 1] * e[..., 0]) / den  # along the ray
        q = (r[..., 0] * uu[..., 1] - r[..., 1] * uu[..., 0]) / den  # along the segment
    hit = (np.abs(den) > 1e-12) & (t >= 0.0) & (q >= 0.0) & (q <= 1.0)
    return np.where(hit, t, np.inf).min(axis=1)


def lateral_room(points_m, headings_rad, *, circles_m, edges_m, reach_m: float) -> np.ndarray:
    """How far a point could move across its heading, left plus right, m.

    Parameters
    ----------
    points_m : (N, 2) array_like
        Points, m.
    headings_rad : (N,) array_like
        The direction of travel at each point, ENU rad.
    circles_m : (M, 3) array_like
        Obstacles (x, y, radius), m, already grown for the vehicle.
    edges_m : (E, 2, 2) array_like
        The corridor's boundary segments, m, already shrunk for the vehicle.
    reach_m : float
        Rays are cast this far each way (room is at most ``2 reach_m``), m.

    Returns
    -------
    (N,) array
        Left plus right distance to the first circle or edge, each side at most
        ``reach_m``, m.
    """
    p = np.asarray(points_m, float).reshape(-1, 2)
    h = np.asarray(headings_rad, float).reshape(-1)
    circles = np.asarray(circles_m, float).reshape(-1, 3)
    edges = np.asarray(edges_m, float).reshape(-1, 2, 2)
    left = np.stack([-np.sin(h), np.cos(h)], axis=1)
    room = np.zeros(p.shape[0])
    # a ray meets only what lies within reach_m of its start: each run of consecutive
    # points is cast against the circles and edges near its bounding box only
    e_lo, e_hi = edges.min(axis=1), edges.max(axis=1)
    c_lo, c_hi = circles[:, :2] - circles[:, 2:], circles[:, :2] + circles[:, 2:]
    for a in range(0, p.shape[0], _RUN):
        q, u = p[a : a + _RUN], left[a : a + _RUN]
        lo, hi = q.min(axis=0) - reach_m, q.max(axis=0) + reach_m
        ke = np.all((e_hi >= lo) & (e_lo <= hi), axis=1)
        kc = np.all((c_hi >= lo) & (c_lo <= hi), axis=1)
        for side in (u, -u):
            t = np.minimum(_ray_circles(q, side, circles[kc]), _ray_segments(q, side, edges[ke]))
            room[a : a + _RUN] += np.minimum(t, reach_m)
    return room


def narrow_speed_cap(
    points_m,
    headings_rad,
    s_m=None,
    *,
    circles_m,
    edges_m,
    room_m: float,
    speed_m_s: float,
    reaction_s: float = 0.0,
    decel_m_s2: float = np.inf,
) -> np.ndarray:
    """The speed cap per point: ``speed_m_s`` where the lateral room is under ``room_m``,
    and before such a passage the speed from which the vehicle can stop short of it.

    Parameters
    ----------
    points_m, headings_rad, circles_m, edges_m
        As :func:`lateral_room`.
    s_m : (N,) array_like, optional
        Arc length of the points along the path, m (increasing); needed for the
        approach cap.
    room_m : float
        Lateral room below which a passage is narrow, m (0: no cap anywhere).
    speed_m_s : float
        Speed limit in a narrow passage, m/s.
    reaction_s : float
        Time before braking starts (seeing a mover for what it is, the speed's lag), s.
    decel_m_s2 : float
        Braking deceleration, m/s^2 (``inf``: no approach cap).

    Returns
    -------
    (N,) array
        m/s: ``speed_m_s`` at narrow points; ``d`` metres before the next one, the larger
        of ``speed_m_s`` and the speed ``v`` with ``v reaction_s + v^2 / (2 decel) = d``;
        ``inf`` where no narrow point lies ahead.
    """
    n = np.asarray(headings_rad).size
    if room_m <= 0.0 or n == 0:
        return np.full(n, np.inf)
    room = lateral_room(
        points_m, headings_rad, circles_m=circles_m, edges_m=edges_m, reach_m=room_m
    )
    narrow = room < room_m
    cap = np.where(narrow, float(speed_m_s), np.inf)
    if s_m is None or not np.isfinite(decel_m_s2) or not narrow.any():
        return cap
    s = np.asarray(s_m, float).reshape(-1)
    # arc length of the next narrow point at or after each point (inf: none)
    nxt = np.where(narrow, s, np.inf)
    nxt = np.minimum.accumulate(nxt[::-1])[::-1]
    d = nxt - s
    a, tr = float(decel_m_s2), float(reaction_s)
    with np.errstate(invalid="ignore"):
        v_stop = a * (np.sqrt(tr * tr + 2.0 * d / a) - tr)
    ahead = np.isfinite(d) & ~narrow
    cap[ahead] = np.maximum(float(speed_m_s), v_stop[ahead])
    return cap
