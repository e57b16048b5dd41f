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

from companion.plan.clearance import obstacles_near_box, ray_circle_roots, ray_segment_hits

__all__ = ["lateral_room", "narrow_speed_cap"]

_RUN = 32  # points cast together against what is near them


def _first_hit(p: np.ndarray, u: np.ndarray, circles: np.ndarray, edges: np.ndarray):
    """(N,) distance along each ray ``p + t u`` to the first circle or edge it meets, m
    (0 from inside a circle; ``inf``: none)."""
    t = np.full(p.shape[0], np.inf)
    if circles.shape[0]:
        root, inside = ray_circle_roots(p, u, circles)
        root = np.where(inside, 0.0, root)
        t = np.minimum(t, np.where(root >= 0.0, root, np.inf).min(axis=1))  # nan: missed
    if edges.shape[0]:
        t = np.minimum(t, ray_segment_hits(p, u, edges).min(axis=1))
    return t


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
    for a in range(0, p.shape[0], _RUN):
        q, u = p[a : a + _RUN], left[a : a + _RUN]
        lo, hi = q.min(axis=0), q.max(axis=0)
        near_e = edges[np.all((e_hi >= lo - reach_m) & (e_lo <= hi + reach_m), axis=1)]
        near_c = obstacles_near_box(circles, lo, hi, reach_m)
        for side in (u, -u):
            room[a : a + _RUN] += np.minimum(_first_hit(q, side, near_c, near_e), reach_m)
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
