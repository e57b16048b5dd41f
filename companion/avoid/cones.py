"""Collision cones in closed form, vectorised over candidates x obstacles (paper Sec. 4).

The vehicle A is a point at ``position_m``; every obstacle B (centre b, velocity vB) has
been grown by the body radius and the margins (:func:`grown_radius`), radius R. With
``d = A - b`` and the relative velocity ``w = vA - vB``:

* collision cone: vA is inside VO_B (equivalently w inside CC_B) when the ray
  A + w t, t >= 0, meets the disc |x - b| <= R;
* time to collision: the smallest t >= 0 with |d + w t| = R,
  ``tc = (-(d.w) - sqrt((d.w)^2 - |w|^2 (|d|^2 - R^2))) / |w|^2``;
* time to possible collision: ``tpc = (|d| - R) / |w|`` (the paper's
  ||A - B||_min / ||vA - vB||), the soonest A could touch B at this relative speed;
* angular margin: ``theta_m = beta - alpha`` with beta the angle between w and the
  line of sight -d and alpha = asin(R / |d|) the cone's half angle; positive outside
  the cone (the angle w must turn to reach its edge), negative inside;
* side: +1 when w points left of the line of sight (A passes B with B on its right,
  i.e. A goes left of B), -1 right, 0 dead on (or no relative motion).

A vehicle already within R of a centre (inside a safety margin, not necessarily
touching) is "inside" exactly for the velocities that bring it closer (d.w < 0),
with tc = 0; velocities that take it out are outside, with theta_m measured from the
tangent (alpha = pi / 2). Being in a margin is a reason to leave it, not to wait.

Everything here is pure numpy on arrays; nothing is looped over candidates.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = [
    "ConeTerms",
    "grown_radius",
    "velocity_obstacles",
    "passing_terms",
    "edge_hit_times",
    "edges_passed",
]

_EPS = 1e-12


def grown_radius(
    radius_m,
    body_radius_m: float,
    safety_margin_m: float,
    sigma_m=0.0,
    sigma_factor: float = 0.0,
) -> np.ndarray:
    """The radius a cone is built from: obstacle + body + margin + k sigma.

    Parameters
    ----------
    radius_m : (O,) array_like
        Obstacle radii, m.
    body_radius_m : float
        Radius of the disc that holds the vehicle's body (half its diagonal), m.
    safety_margin_m : float
        Extra clearance, m.
    sigma_m : (O,) array_like or float
        1-sigma of each track's position, m (0 for exact obstacles). As a track
        settles its sigma falls and its cone shrinks back.
    sigma_factor : float
        How many sigmas to add.

    Returns
    -------
    (O,) ndarray
        Grown radii R, m.
    """
    r = np.asarray(radius_m, float)
    s = np.asarray(sigma_m, float)
    return r + body_radius_m + safety_margin_m + sigma_factor * np.maximum(s, 0.0)


@dataclasses.dataclass(frozen=True, eq=False)
class ConeTerms:
    """Cone quantities of every candidate velocity against every obstacle, arrays (C, O).

    Attributes
    ----------
    inside : bool, the candidate lies in the obstacle's velocity obstacle
    tc_s : time to collision, s (inf where not inside)
    tpc_s : time to possible collision (|d| - R)+ / |w|, s (inf when |w| = 0); None when
        not asked for (see :func:`velocity_obstacles`)
    margin_rad : signed angular margin theta_m to the cone edge, rad (< 0 inside)
    approaching : bool, the distance to the centre is falling (d.w < 0)
    side : int8, +1 A passes left of B, -1 right, 0 dead on or no relative motion; None
        when not asked for
    distance_m : (O,) |d|, m
    """

    inside: np.ndarray
    tc_s: np.ndarray
    tpc_s: np.ndarray | None
    margin_rad: np.ndarray
    approaching: np.ndarray
    side: np.ndarray | None
    distance_m: np.ndarray


def _tpc_and_side(dist, rad, dx, dy, wx, wy, wn, moving) -> tuple[np.ndarray, np.ndarray]:
    """tpc and side (see :class:`ConeTerms`) from |d|, R, d, w, |w| and |w|^2 > eps."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tpc = np.where(moving, np.maximum(dist - rad, 0.0) / wn, np.inf)
    # the line of sight is -d; cross(-d, w) > 0: w turns left of it
    cross = -(dx * wy - dy * wx)
    side = np.where(moving, np.sign(cross), 0.0).astype(np.int8)
    return tpc, side


def passing_terms(
    position_m, velocity_m_s, centers_m, radii_m, obstacle_velocities_m_s
) -> tuple[np.ndarray, np.ndarray]:
    """tpc and side of one velocity against O obstacles: a row of :func:`velocity_obstacles`.

    Parameters
    ----------
    position_m : (2,) array_like
        The vehicle A, m.
    velocity_m_s : (2,) array_like
        Its velocity vA, m/s.
    centers_m, obstacle_velocities_m_s : (O, 2) array_like
        Obstacle centres b, m, and velocities vB, m/s.
    radii_m : (O,) array_like
        Grown radii R, m.

    Returns
    -------
    tpc_s : (O,) ndarray
        Time to possible collision, s (as :attr:`ConeTerms.tpc_s`).
    side : (O,) int8 ndarray
        As :attr:`ConeTerms.side`.
    """
    a = np.asarray(position_m, float)
    v = np.asarray(velocity_m_s, float).reshape(2)
    b = np.asarray(centers_m, float).reshape(-1, 2)
    vb = np.asarray(obstacle_velocities_m_s, float).reshape(-1, 2)
    rad = np.asarray(radii_m, float).reshape(-1)
    dx = a[0] - b[:, 0]
    dy = a[1] - b[:, 1]
    wx = v[0] - vb[:, 0]
    wy = v[1] - vb[:, 1]
    ww = wx * wx + wy * wy
    return _tpc_and_side(np.sqrt(dx * dx + dy * dy), rad, dx, dy, wx, wy, np.sqrt(ww), ww > _EPS)


def velocity_obstacles(
    position_m,
    velocities_m_s,
    centers_m,
    radii_m,
    obstacle_velocities_m_s=None,
    *,
    tpc_and_side: bool = True,
) -> ConeTerms:
    """Cone membership, tc, tpc, margin and side of C candidates against O obstacles.

    Parameters
    ----------
    position_m : (2,) array_like
        The vehicle A, m.
    velocities_m_s : (C, 2) array_like
        Candidate velocities vA, m/s.
    centers_m : (O, 2) array_like
        Obstacle centres b, m.
    radii_m : (O,) array_like
        Grown radii R (see :func:`grown_radius`), m.
    obstacle_velocities_m_s : (O, 2) array_like, optional
        Obstacle velocities vB, m/s (static obstacles when omitted).
    tpc_and_side : bool
        Compute ``tpc_s`` and ``side`` (None when False; :func:`passing_terms` gives them
        for one velocity).

    Returns
    -------
    ConeTerms
        Arrays of shape (C, O).
    """
    a = np.asarray(position_m, float)
    v = np.asarray(velocities_m_s, float).reshape(-1, 2)
    b = np.asarray(centers_m, float).reshape(-1, 2)
    rad = np.asarray(radii_m, float).reshape(-1)
    dx = a[0] - b[:, 0]  # (O,)
    dy = a[1] - b[:, 1]
    if obstacle_velocities_m_s is None:
        # (C, 1): the terms of w alone (|w|, moving) are computed once per candidate and
        # broadcast against the obstacles
        wx, wy = v[:, 0:1], v[:, 1:2]
    else:
        vb = np.asarray(obstacle_velocities_m_s, float).reshape(-1, 2)
        wx = v[:, 0:1] - vb[None, :, 0]
        wy = v[:, 1:2] - vb[None, :, 1]
    dd = dx * dx + dy * dy  # (O,)
    dist = np.sqrt(dd)
    c = dd - rad * rad  # > 0: A outside the grown disc
    dw = wx * dx + wy * dy  # (C, O)
    ww = wx * wx + wy * wy
    wn = np.sqrt(ww)
    moving = ww > _EPS
    approaching = (dw < 0.0) & moving
    disc = dw * dw - ww * c
    outside_disc = c > 0.0
    inside = approaching & (~outside_disc | (disc >= 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        # NaN where disc < 0: those are never inside and outside the disc, tc discards them
        ndw = -dw
        t_hit = (ndw - np.sqrt(disc)) / ww
        tc = np.where(inside, np.where(outside_disc, np.maximum(t_hit, 0.0), 0.0), np.inf)
        # beta: angle between w and the line of sight -d
        cos_beta = np.where(moving, ndw / (wn * np.maximum(dist, _EPS)), -1.0)
        beta = np.arccos(np.minimum(np.maximum(cos_beta, -1.0), 1.0))
        alpha = np.where(
            outside_disc,
            np.arcsin(np.minimum(np.maximum(rad / np.maximum(dist, _EPS), 0.0), 1.0)),
            0.5 * np.pi,
        )
    margin = beta - alpha
    tpc = side = None
    if tpc_and_side:
        tpc, side = _tpc_and_side(dist, rad, dx, dy, wx, wy, wn, moving)
    return ConeTerms(
        inside=inside,
        tc_s=tc,
        tpc_s=tpc,
        margin_rad=margin,
        approaching=approaching,
        side=side,
        distance_m=dist,
    )


def edges_passed(position_m, edges_m) -> tuple[np.ndarray, np.ndarray]:
    """Which edges of a region on their left (a polygon's exterior counter-clockwise, its
    holes clockwise) the position is past: right of the edge's line, beside the edge.

    Returns
    -------
    beyond : (E,) bool
    inward_unit : (E, 2) the unit normal of each edge pointing into the region
    """
    a = np.asarray(position_m, float)
    e = np.asarray(edges_m, float).reshape(-1, 2, 2)
    p0 = e[:, 0, :]
    seg = e[:, 1, :] - p0
    length = np.hypot(seg[:, 0], seg[:, 1])
    u = seg / np.maximum(length, _EPS)[:, None]
    inward = np.column_stack([-u[:, 1], u[:, 0]])
    r = a[None, :] - p0
    along = (r * u).sum(axis=1)
    beyond = ((r * inward).sum(axis=1) < 0.0) & (along >= 0.0) & (along <= length)
    return beyond, inward


def edge_hit_times(
    position_m, velocities_m_s, edges_m, clearance_m, *, inside_left: bool = False
) -> np.ndarray:
    """First time the straight motion A + v t comes within ``clearance_m`` of each edge.

    An edge grown by ``clearance_m`` is a capsule, the convex hull of the discs at its
    two ends; the motion enters it first either through one of the end discs or
    through one of the two long sides (lines offset by +-clearance, hit within the
    edge's extent), so the time is the least of those.

    Parameters
    ----------
    position_m : (2,) array_like
        The vehicle, m.
    velocities_m_s : (C, 2) array_like
        Candidate velocities, m/s.
    edges_m : (E, 2, 2) array_like
        Segments (start, end), m.
    clearance_m : float or (C, E) array
        Distance the body's centre must keep from each edge, m (it may depend on the
        candidate's heading: a body is narrower along a wall than across it).
    inside_left : bool
        The edges bound a region that lies to the left of each (a polygon's exterior
        counter-clockwise, its holes clockwise). Then a centre already past an edge's
        line, beside it, is outside the region: every motion that does not head back
        in is 0 (the motion away would otherwise never come within the clearance).

    Returns
    -------
    (C, E) ndarray
        Time, s; 0 where A is already within the clearance and getting closer; inf
        where the motion never comes within it (or already is and moves away).
    """
    a = np.asarray(position_m, float)
    v = np.asarray(velocities_m_s, float).reshape(-1, 2)
    e = np.asarray(edges_m, float).reshape(-1, 2, 2)
    r = np.broadcast_to(np.asarray(clearance_m, float), (v.shape[0], e.shape[0]))
    p0, p1 = e[:, 0, :], e[:, 1, :]
    seg = p1 - p0
    length = np.hypot(seg[:, 0], seg[:, 1])
    safe_length = np.maximum(length, _EPS)
    ux = seg[:, 0] / safe_length
    uy = seg[:, 1] / safe_length
    nx, ny = -uy, ux
    rx, ry = a[0] - p0[:, 0], a[1] - p0[:, 1]  # (E,)
    q0 = rx * ux + ry * uy  # along the edge
    s0 = rx * nx + ry * ny  # signed offset
    vx, vy = v[:, 0:1], v[:, 1:2]
    vq = vx * ux + vy * uy  # (C, E)
    vn = vx * nx + vy * ny
    # distance now, and whether it is falling
    qc = np.minimum(np.maximum(q0, 0.0), length)
    cx, cy = rx - qc * ux, ry - qc * uy  # from the closest point to A
    dist_now = np.hypot(cx, cy)
    closing = (cx * vx + cy * vy) < 0.0
    within = dist_now <= r
    with np.errstate(divide="ignore", invalid="ignore"):
        # long sides: the one facing A, at signed offset sign(s0) * r
        sgn = np.where(s0 >= 0.0, 1.0, -1.0)
        t_line = (sgn * r - s0) / vn
        q_hit = q0 + vq * t_line
        ok = (t_line >= 0.0) & (vn * sgn < 0.0) & (q_hit >= 0.0) & (q_hit <= length)
        t_line = np.where(ok, t_line, np.inf)
        # end discs: the starts of the edges, then their ends, side by side (C, 2E)
        ww = vx * vx + vy * vy
        dx = a[0] - np.concatenate([p0[:, 0], p1[:, 0]])
        dy = a[1] - np.concatenate([p0[:, 1], p1[:, 1]])
        dw = vx * dx + vy * dy
        rr = r * r
        c = dx * dx + dy * dy - np.concatenate([rr, rr], axis=1)
        disc = dw * dw - ww * c
        hit = (dw < 0.0) & (disc >= 0.0) & (ww > _EPS)
        t = (-dw - np.sqrt(disc)) / ww  # NaN where disc < 0, never a hit
        ends = np.where(hit, np.maximum(t, 0.0), np.inf)
    n_e = e.shape[0]
    t_first = np.minimum(t_line, np.minimum(ends[:, :n_e], ends[:, n_e:]))
    out = np.where(within, np.where(closing, 0.0, np.inf), t_first)
    if inside_left:
        beyond, _ = edges_passed(a, e)
        out = np.where(beyond[None, :], np.where(vn > 0.0, np.inf, 0.0), out)
    return out
