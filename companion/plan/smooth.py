"""Curvature-minimising quadratic Bezier smoothing with a boundary constraint (paper Sec. 2.3).

Each interior node q1 of a primitive path is replaced by a quadratic Bezier corner
(:mod:`companion.plan.bezier`) tangent to both legs: q0 = q1 - alpha u on the incoming
leg, q2 = q1 + beta v on the outgoing leg (u, v unit directions). This module picks
(alpha, beta) minimising the corner's maximum curvature subject to

* the no-overlap bounds alpha <= A, beta <= B (consecutive corners share a leg), and
* the boundary constraint of Algorithm 1 (paper ref. [27]): Q stays inside the
  tetragon q0 q1 q2 p for every constraint point p in the control triangle -- a
  boundary vertex of the corridor S (the pivot point of a corner cell, or any other
  boundary corner), or a point standing for a circular obstacle (below).

Oblique coordinates. Write p - q1 = -a u + b v. For a, b >= 0 (p in the angle at q1)
and Q(lambda) - q1 = -(1 - lambda)^2 alpha u + lambda^2 beta v, the curve is the arc
sqrt(x / alpha) + sqrt(y / beta) = 1 in these coordinates, so

    Q keeps p on its chord side (p outside the region between Q and q1)
        <=>  sqrt(a / alpha) + sqrt(b / beta) >= 1.

The region between Q and its chord q0 q2 is convex, so "Q inside the tetragon
q0 q1 q2 p" is exactly this inequality, and a polygon lies on the chord side of Q as
soon as its vertices inside the angle at q1 and its crossings of the two legs do
(every polygon lies in the convex hull of its vertices).

Solution (exact, no grid). With t = sqrt(alpha / beta) (t^2 = 1 / r, r = beta / alpha),
every constraint is an upper bound on sqrt(alpha) that is a line in t:

    sqrt(alpha) <= sqrt(A)                 (alpha <= A)
    sqrt(alpha) <= sqrt(B) t               (beta <= B)
    sqrt(alpha) <= sqrt(a_j) + sqrt(b_j) t (point p_j),

so for a ratio r the largest feasible scale is alpha(r) = E(t)^2, E the lower
envelope of these lines, and since kappa_max(s alpha, s beta) = kappa_max / s the
optimum lies on that envelope: minimise F(r) = f(r) / E(t)^2 over r > 0, with
f(r) = kappa_max(1, r, theta). F is smooth on each envelope piece, so its minimum is
at a breakpoint of the envelope or at a stationary point of one piece:

* piece alpha = A:  r^2 + r cos(theta) - 2 = 0 (the unconstrained r*);
* piece beta = B:   1/r = r*;
* piece of p_j (c = sqrt(a_j), m = sqrt(b_j), w = sqrt(r)): d ln F / dr = 0 reads
  c w^5 + 2 m w^4 + c cos(theta) w^3 - m cos(theta) w^2 - 2 c w - m = 0
  (roots by companion-matrix eigenvalues), derived from
  d ln f / dr = 3 (r - cos theta) / D - 2 / r, D = 1 + r^2 - 2 r cos(theta).

Where lambda* leaves [0, 1] (r < cos theta or r > 1 / cos theta) F is monotone
towards r = cos theta resp. 1 / cos theta, which are added as candidates too. Every
candidate is evaluated with the full envelope (so every candidate is feasible) and
the least is kept: the global optimum, to root-finding precision.

Circular obstacles (paper Fig. 12). Two models:

* ``ObstacleModel.HULL`` (default): the disc is replaced by its circumscribed regular
  polygon (radius grown by at most ``obstacle_tolerance_m``, 1 mm by default), whose
  vertices in the angle at q1 and crossings of the two legs become constraint points.
  Q then keeps the whole disc on its chord side; this is the exact optimum of that
  criterion (up to the tolerance) and never worse than the paper's tetragon, whose
  tangent-line point p is one sufficient condition for it.
* ``ObstacleModel.TANGENT`` (the paper's construction): p is the intersection of the
  tangent lines from q0 and from q2 with the smallest heading change from q0 q1 and
  q2 q1. q0 and q2 move with (alpha, beta), so p is recomputed by fixed-point
  iteration: start from the corner solved without obstacle points, compute p from
  its q0, q2, re-solve with p, repeat until (alpha, beta) is stable (at most
  ``_TANGENT_ITERATIONS`` rounds). If the last iterate is not inside its own tetragon,
  the corner is shrunk along its ratio beta / alpha by bisection until it is (small
  corners clear the obstacle).

No-overlap allocation (``Allocation``). ``HALF``: each inner leg is split in half
between its two corners; the first and last legs belong wholly to their only corner.
``REUSE`` (default): starts from ``HALF`` and then lets each corner take what its
neighbours left unused on the shared legs (a corner whose optimum is limited by the
other bound, or by a constraint point, leaves part of its half). Corners are
re-solved in red-black sweeps (even corners with their odd neighbours fixed, then
odd ones; twice), so no two corners grow into the same leg at once. The previous
solution stays feasible at every step, so no corner's curvature ever increases.

Pruning. Of many constraint points (the vertices of a shapely arc, a circumscribed
polygon) only those whose lines form the lower envelope can bind: the lower-left
convex chain of the points (sqrt(a), sqrt(b)). With the chain sorted, the envelope
is (beta = B), a contiguous run of the chain, (alpha = A), so the breakpoints are
among consecutive chain pairs and pairs with the two bounds: O(J) candidates.

Reuse (replanning). With ``HALF`` a corner's bounds are fixed fractions of its two
legs, so its solution is a function of its three nodes, whether it is the first or
last corner, the boundary points, and the discs that reach its largest control
triangle. ``smooth_path(..., reuse=previous)`` takes every corner with the same key
from ``previous`` as it is, and :func:`sample_path` keeps each curve's samples with it,
so a replan solves and samples only the corners that changed. Every solver and
sampler here is element-wise over its batch (each corner's numbers depend on that
corner alone), so a reused corner is bit for bit the one a fresh solve gives.
(``REUSE`` couples neighbouring corners: nothing is reused.)

Repair (:func:`repair_corners`). The constraints keep the *curve* clear, but the path
is driven and verified as the chords between its samples, which cut the inside of a
curve by their sagitta (millimetres): a curve touching an obstacle's hull has chords
inside the obstacle. Every corner whose own samples are not clear (or that no curve
fits) is shrunk towards its node, alpha and beta scaled together (the curvature grows
as 1 / scale), by bisection until they are; the primitive corner is the limit.

The vehicle body: pass the corridor already shrunk and the obstacles already inflated
by half the vehicle width (plus margin); this module treats the vehicle as a point.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence

import numpy as np

from companion.plan import bezier
from companion.plan.types import Circle, PlanStatus, frozen_array

__all__ = [
    "ObstacleModel",
    "Allocation",
    "Corner",
    "SmoothPath",
    "PathSamples",
    "oblique_coordinates",
    "minimise_max_curvature_constrained",
    "polygon_constraint_points",
    "circle_constraint_points",
    "tangent_point",
    "smooth_corner",
    "smooth_path",
    "sample_path",
    "shrink_corner",
    "CornerRepair",
    "RepairedPath",
    "repair_corners",
]

_STRAIGHT_SIN = 1e-9  # |sin theta| below this: the corner is straight (no curve)
_DUPLICATE_M = 1e-9  # consecutive nodes closer than this are merged
_TANGENT_ITERATIONS = 30


class ObstacleModel(enum.StrEnum):
    """How a circular obstacle constrains a corner (see the module docstring)."""

    HULL = "hull"
    TANGENT = "tangent"


class Allocation(enum.StrEnum):
    """How a leg shared by two corners is divided between them."""

    HALF = "half"
    REUSE = "reuse"


# ---------------------------------------------------------------------------
# The constrained corner (Algorithm 1)
# ---------------------------------------------------------------------------


def oblique_coordinates(points_m, q1_m, u, v):
    """(a, b) with p - q1 = -a u + b v, for points p of shape (..., 2).

    ``u`` is the unit direction of the incoming leg, ``v`` of the outgoing one; they
    must not be parallel. a, b > 0 exactly for points inside the angle at q1 that
    the corner cuts; p lies in the triangle q0 q1 q2 when also a/alpha + b/beta < 1.
    """
    d = np.asarray(points_m, float) - np.asarray(q1_m, float)
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    uxv = u[0] * v[1] - u[1] * v[0]
    dxv = d[..., 0] * v[1] - d[..., 1] * v[0]
    dxu = d[..., 0] * u[1] - d[..., 1] * u[0]
    return -dxv / uxv, -dxu / uxv


def _solve(alpha_max, beta_max, theta, a_m, b_m, *, chain=False):
    """Vectorised core of :func:`minimise_max_curvature_constrained`.

    Returns kappa, alpha, beta and the index of the binding line at the optimum
    (0: alpha <= A, 1: beta <= B, 2 + j: constraint point j).

    ``chain=True`` promises that the points of each row are a lower chain
    (:func:`_lower_chain`: sqrt(a) increasing, sqrt(b) decreasing, NaN padding at
    the end). The envelope is then B, a contiguous run of the chain, A, so its
    breakpoints are among consecutive chain pairs and the pairs with A or B: O(J)
    candidates instead of O(J^2).
    """
    A = np.asarray(alpha_max, float)
    B = np.asarray(beta_max, float)
    th = np.asarray(theta, float)
    a = np.asarray(a_m, float)
    b = np.asarray(b_m, float)
    if a.ndim == 0:
        a = a[None]
    if b.ndim == 0:
        b = b[None]
    shape = np.broadcast_shapes(A.shape, B.shape, th.shape, a.shape[:-1], b.shape[:-1])
    J = int(np.broadcast_shapes(a.shape[-1:], b.shape[-1:])[0])
    A, B, th = (np.broadcast_to(x, shape) for x in (A, B, th))
    a = np.broadcast_to(a, shape + (J,))
    b = np.broadcast_to(b, shape + (J,))

    with np.errstate(invalid="ignore"):
        ok = np.isfinite(a) & np.isfinite(b) & (a >= 0.0) & (b >= 0.0)
    sa = np.sqrt(np.where(ok, a, 0.0))
    sb = np.sqrt(np.where(ok, b, 0.0))
    # Lines sqrt(alpha) <= c_k + m_k t; absent points get c = inf (never binding).
    c_l = np.concatenate(
        [np.sqrt(A)[..., None], np.zeros(shape + (1,)), np.where(ok, sa, np.inf)], -1
    )
    m_l = np.concatenate([np.zeros(shape + (1,)), np.sqrt(B)[..., None], sb], -1)
    L = J + 2
    cos = np.cos(th)
    r_star = 0.5 * (np.sqrt(cos * cos + 8.0) - cos)

    cands = [
        (1.0 / np.sqrt(r_star))[..., None],  # alpha = A piece, r = r*
        np.sqrt(r_star)[..., None],  # beta = B piece, 1/r = r*
    ]
    with np.errstate(divide="ignore", invalid="ignore"):
        pos = cos > 1e-12
        cands.append(np.where(pos, 1.0 / np.sqrt(np.where(pos, cos, 1.0)), np.nan)[..., None])
        cands.append(np.where(pos, np.sqrt(np.where(pos, cos, 1.0)), np.nan)[..., None])
        if chain:
            ar = np.arange(2, L)
            iu = np.concatenate([[0], np.zeros(J, int), np.ones(J, int), ar[:-1]])
            ju = np.concatenate([[1], ar, ar, ar[1:]])
        else:
            iu, ju = np.triu_indices(L, 1)
        tb = (c_l[..., iu] - c_l[..., ju]) / (m_l[..., ju] - m_l[..., iu])
        cands.append(np.where(np.isfinite(tb) & (tb > 0.0), tb, np.nan))
        if J:
            rho = sb / np.where(sa > 0.0, sa, 1.0)
            use = ok & (sa > 0.0) & (rho < 1e8)
            rho = np.where(use, rho, 0.0)
            cc = cos[..., None]
            # monic quintic w^5 + 2 rho w^4 + cos w^3 - cos rho w^2 - 2 w - rho
            coef = np.stack(
                [
                    2.0 * rho,
                    np.broadcast_to(cc, rho.shape),
                    -cc * rho,
                    np.full_like(rho, -2.0),
                    -rho,
                ],
                -1,
            )
            comp = np.zeros(rho.shape + (5, 5))
            comp[..., 0, :] = -coef
            comp[..., np.arange(1, 5), np.arange(0, 4)] = 1.0
            roots = np.linalg.eigvals(comp)
            w = roots.real
            real = np.abs(roots.imag) <= 1e-7 * (1.0 + np.abs(w))
            # Two Newton steps polish the real roots.
            for _ in range(2):
                p = np.ones_like(w)
                dp = np.zeros_like(w)
                for k in range(5):
                    dp = dp * w + p
                    p = p * w + coef[..., None, k]
                with np.errstate(divide="ignore", invalid="ignore"):
                    w_new = w - p / dp
                w = np.where(np.isfinite(w_new), w_new, w)
            good = real & (w > 0.0) & use[..., None]
            tq = np.where(good, 1.0 / np.where(w > 0.0, w, 1.0), np.nan)
            cands.append(tq.reshape(shape + (5 * J,)))
    T = np.concatenate(cands, -1)  # (..., n_candidates)
    env_all = c_l[..., None, :] + m_l[..., None, :] * np.where(np.isfinite(T), T, 1.0)[..., None]
    env = np.min(env_all, -1)
    alpha = env * env
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = alpha / (T * T)
        kap = bezier.max_curvature(alpha, beta, th[..., None])
    kap = np.where(np.isfinite(T) & (alpha > 0.0) & np.isfinite(kap), kap, np.inf)
    best = np.argmin(kap, -1)
    take = lambda x: np.take_along_axis(x, best[..., None], -1)[..., 0]  # noqa: E731
    kappa, alpha_o, beta_o = take(kap), take(alpha), take(beta)
    active = np.take_along_axis(np.argmin(env_all, -1), best[..., None], -1)[..., 0]
    straight = (np.abs(np.sin(th)) < 1e-12) & (cos > 0.0)
    kappa = np.where(straight, 0.0, kappa)
    alpha_o = np.where(straight, A, alpha_o)
    beta_o = np.where(straight, B, beta_o)
    active = np.where(straight, 0, active)
    infeasible = ~np.isfinite(kappa)
    alpha_o = np.where(infeasible, 0.0, alpha_o)
    beta_o = np.where(infeasible, 0.0, beta_o)
    return kappa, alpha_o, beta_o, active


def minimise_max_curvature_constrained(alpha_max, beta_max, theta, a_m, b_m):
    """Least maximum curvature with the no-overlap bounds and constraint points.

    Minimises kappa_max(alpha, beta, theta) over 0 < alpha <= alpha_max,
    0 < beta <= beta_max and sqrt(a_j / alpha) + sqrt(b_j / beta) >= 1 for every
    constraint point j (Q inside the tetragon q0 q1 q2 p_j). Exact: see the module
    docstring for the envelope construction and the stationary-point equations.

    Parameters
    ----------
    alpha_max, beta_max : array_like, shape (...)
        Bounds on alpha and beta, m (> 0).
    theta : array_like, shape (...)
        Turning angle, rad, in [0, pi].
    a_m, b_m : array_like, shape (..., J)
        Oblique coordinates of the constraint points (:func:`oblique_coordinates`),
        m. Entries that are NaN or negative (points outside the angle at q1) are
        ignored; J may be 0.

    Returns
    -------
    kappa, alpha, beta : ndarray, shape (...)
        The least maximum curvature (1/m; inf if no curve fits, e.g. a constraint
        point at q1 or a full reversal) and the distances reaching it (m; 0 where
        infeasible). For a straight corner kappa = 0, alpha = alpha_max and
        beta = beta_max.
    """
    kappa, alpha, beta, _ = _solve(alpha_max, beta_max, theta, a_m, b_m)
    return kappa, alpha, beta


def _lower_chain(c, m):
    """Indices of the lines c_k + m_k t that form the lower envelope over t > 0.

    A line is on the envelope iff (c_k, m_k) minimises the dot product with (1, t)
    for some t > 0: the lower-left chain of the convex hull of the points (c, m).
    """
    order = np.lexsort((m, c))
    chain: list[int] = []
    for k in order:
        if chain and m[k] >= m[chain[-1]]:
            continue  # dominated: no smaller intercept and no smaller slope
        while len(chain) >= 2:
            i, j = chain[-2], chain[-1]
            # drop j if it lies on or above the segment i -> k
            cross = (c[j] - c[i]) * (m[k] - m[i]) - (m[j] - m[i]) * (c[k] - c[i])
            if cross <= 0.0:
                chain.pop()
            else:
                break
        chain.append(int(k))
    return np.asarray(chain, dtype=int)


def smooth_corner(q1_m, u, v, alpha_max, beta_max, points_m=None):
    """Solve one corner against constraint points given in world coordinates.

    Parameters
    ----------
    q1_m : array_like, shape (2,)
        The node, m.
    u, v : array_like, shape (2,)
        Unit directions of the incoming and outgoing legs.
    alpha_max, beta_max : float
        No-overlap bounds, m.
    points_m : array_like, shape (J, 2), optional
        Constraint points, m. Points outside the angle at q1 or outside the largest
        control triangle are harmless (they cannot bind).

    Returns
    -------
    kappa, alpha, beta : float
        As :func:`minimise_max_curvature_constrained`.
    active_point_m : ndarray, shape (2,), or None
        The constraint point that binds at the optimum (the p of the tetragon), if any.
    """
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    theta = math.atan2(abs(u[0] * v[1] - u[1] * v[0]), float(u @ v))
    pts = np.zeros((0, 2)) if points_m is None else np.asarray(points_m, float).reshape(-1, 2)
    if abs(math.sin(theta)) < _STRAIGHT_SIN or pts.shape[0] == 0:
        pts = np.zeros((0, 2))
    else:
        a, b = oblique_coordinates(pts, q1_m, u, v)
        pts = pts[(a >= 0.0) & (b >= 0.0) & (a / alpha_max + b / beta_max < 1.0 + 1e-9)]
    kappa, alpha, beta, act = _solve_batch(
        np.asarray(q1_m, float)[None],
        u[None],
        v[None],
        np.array([float(alpha_max)]),
        np.array([float(beta_max)]),
        np.array([theta]),
        [pts],
    )
    return float(kappa[0]), float(alpha[0]), float(beta[0]), act[0]


# ---------------------------------------------------------------------------
# Constraint points from the world
# ---------------------------------------------------------------------------


def polygon_constraint_points(polygon_m, q1_m, u, v, alpha_max, beta_max):
    """Constraint points standing for a closed polygon near a corner.

    The polygon's vertices inside the angle at q1 and within the largest control
    triangle (alpha_max, beta_max), plus the points where its edges cross the two legs
    q1 -> q1 - alpha_max u and q1 -> q1 + beta_max v. If all of these stay on the chord
    side of Q, so does the polygon's whole part inside the control triangle.

    Parameters
    ----------
    polygon_m : array_like, shape (n, 2)
        Vertices in order (closed implicitly), m.

    Returns
    -------
    ndarray, shape (J, 2)
        Constraint points, m.
    """
    P = np.asarray(polygon_m, float).reshape(-1, 2)
    if P.shape[0] == 0:
        return np.zeros((0, 2))
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    q1 = np.asarray(q1_m, float)
    a, b = oblique_coordinates(P, q1, u, v)
    inside = (a >= 0.0) & (b >= 0.0) & (a / alpha_max + b / beta_max <= 1.0)
    out = [P[inside]]
    a2, b2 = np.roll(a, -1), np.roll(b, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        # edge crossing b = 0 (the incoming leg), at a in [0, alpha_max]
        tb = b / (b - b2)
        ab = a + tb * (a2 - a)
        hit = (np.sign(b) != np.sign(b2)) & (tb >= 0) & (tb <= 1) & (ab >= 0) & (ab <= alpha_max)
        out.append(q1 - ab[hit, None] * u)
        # edge crossing a = 0 (the outgoing leg), at b in [0, beta_max]
        ta = a / (a - a2)
        ba = b + ta * (b2 - b)
        hit = (np.sign(a) != np.sign(a2)) & (ta >= 0) & (ta <= 1) & (ba >= 0) & (ba <= beta_max)
        out.append(q1 + ba[hit, None] * v)
    return np.concatenate(out, 0)


def _circumscribed_polygon(circle: Circle, tolerance_m: float) -> np.ndarray:
    """Regular polygon containing the disc, its vertices at most tolerance_m outside it."""
    R = float(circle.radius_m)
    n = int(math.ceil(math.pi / math.acos(R / (R + tolerance_m))))
    n = min(max(n, 16), 2048)
    ang = (np.arange(n) + 0.5) * (2.0 * math.pi / n)
    Rc = R / math.cos(math.pi / n)
    return np.asarray(circle.center_m, float) + Rc * np.column_stack([np.cos(ang), np.sin(ang)])


def _disc_meets_triangle(center, radius, tri) -> bool:
    """Does the disc meet the (filled) triangle tri (3, 2)? Scalar arithmetic."""
    cx, cy = float(center[0]), float(center[1])
    (x0, y0), (x1, y1), (x2, y2) = (map(float, p) for p in tri)
    d1 = (x1 - x0) * (cy - y0) - (y1 - y0) * (cx - x0)
    d2 = (x2 - x1) * (cy - y1) - (y2 - y1) * (cx - x1)
    d3 = (x0 - x2) * (cy - y2) - (y0 - y2) * (cx - x2)
    if (d1 >= 0 and d2 >= 0 and d3 >= 0) or (d1 <= 0 and d2 <= 0 and d3 <= 0):
        return True
    for px, py, qx, qy in ((x0, y0, x1, y1), (x1, y1, x2, y2), (x2, y2, x0, y0)):
        dx, dy = qx - px, qy - py
        dd = dx * dx + dy * dy
        t = 0.0 if dd <= 0.0 else min(1.0, max(0.0, ((cx - px) * dx + (cy - py) * dy) / dd))
        if math.hypot(px + t * dx - cx, py + t * dy - cy) < radius:
            return True
    return False


def circle_constraint_points(circle: Circle, q1_m, u, v, alpha_max, beta_max, *, tolerance_m=1e-3):
    """Constraint points of :attr:`ObstacleModel.HULL` for one (inflated) circle.

    The vertices of the circumscribed regular polygon (grown by at most
    ``tolerance_m``) that fall in the largest control triangle, and the polygon's
    crossings of the two legs; empty if the disc misses the triangle.
    """
    q1 = np.asarray(q1_m, float)
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    tri = np.array([q1 - alpha_max * u, q1, q1 + beta_max * v])
    if not _disc_meets_triangle(circle.center_m, circle.radius_m + tolerance_m, tri):
        return np.zeros((0, 2))
    poly = _circumscribed_polygon(circle, tolerance_m)
    return polygon_constraint_points(poly, q1, u, v, alpha_max, beta_max)


def _tangent_direction(x, toward, other, center, radius):
    """Unit direction of the tangent from x to the circle that turns least from x->toward.

    Only tangents turning towards ``other`` (the side of the control triangle) are
    considered. None if x is inside the circle or no tangent turns that way.
    """
    w = np.asarray(center, float) - x
    d = float(np.hypot(*w))
    if d <= radius:
        return None
    base = toward - x
    side = np.sign(base[0] * (other - x)[1] - base[1] * (other - x)[0])
    phi = math.atan2(base[0] * w[1] - base[1] * w[0], float(base @ w))
    delta = math.asin(radius / d)
    best = None
    for ang in (phi - delta, phi + delta):
        if ang * side >= 0.0 and (best is None or abs(ang) < abs(best)):
            best = ang
    if best is None:
        return None
    h = math.atan2(base[1], base[0]) + best
    return np.array([math.cos(h), math.sin(h)])


def tangent_point(q0_m, q1_m, q2_m, circle: Circle):
    """The paper's p for a circle (Fig. 12): where the two least-turning tangents meet.

    Parameters
    ----------
    q0_m, q1_m, q2_m : array_like, shape (2,)
        Control points of the corner, m.
    circle : Circle
        The (inflated) obstacle.

    Returns
    -------
    ndarray, shape (2,), or None
        p, m. None when the disc does not meet the control triangle. NaNs when no
        tetragon exists (q0 or q2 inside the circle, or the tangent lines do not
        meet ahead of q0 and q2).
    """
    q0, q1, q2 = (np.asarray(q, float) for q in (q0_m, q1_m, q2_m))
    tri = np.array([q0, q1, q2])
    if not _disc_meets_triangle(circle.center_m, circle.radius_m, tri):
        return None
    d0 = _tangent_direction(q0, q1, q2, circle.center_m, circle.radius_m)
    d2 = _tangent_direction(q2, q1, q0, circle.center_m, circle.radius_m)
    if d0 is None or d2 is None:
        return np.full(2, np.nan)
    M = np.column_stack([d0, -d2])
    det = float(np.linalg.det(M))
    if abs(det) < 1e-12:
        return np.full(2, np.nan)
    t0, t2 = np.linalg.solve(M, q2 - q0)
    if t0 <= 0.0 or t2 <= 0.0:
        return np.full(2, np.nan)
    return q0 + t0 * d0


# ---------------------------------------------------------------------------
# The smoothed path
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class Corner:
    """One smoothed corner of the path.

    Attributes
    ----------
    node_index : int
        Index of q1 in :attr:`SmoothPath.nodes_m`.
    q0_m, q1_m, q2_m : ndarray, shape (2,)
        Control points, m.
    alpha_m, beta_m : float
        |q0 q1| and |q1 q2|, m.
    alpha_bound_m, beta_bound_m : float
        The no-overlap bounds they were chosen under, m.
    theta_rad : float
        Turning angle pi - angle(q0 q1 q2), rad, in [0, pi].
    turn_sign : int
        +1 left (counter-clockwise), -1 right, 0 straight.
    kappa_max_1_m : float
        Maximum |curvature| of the curve, 1/m.
    lambda_star : float
        Bezier parameter of the turning point, clipped to [0, 1].
    turning_point_m : ndarray, shape (2,)
        Q(lambda_star), where the curvature peaks, m.
    active_point_m : ndarray, shape (2,), or None
        The constraint point p of the binding tetragon q0 q1 q2 p, if one binds.
    length_m : float
        Arc length of the curve, m.
    """

    node_index: int
    q0_m: np.ndarray
    q1_m: np.ndarray
    q2_m: np.ndarray
    alpha_m: float
    beta_m: float
    alpha_bound_m: float
    beta_bound_m: float
    theta_rad: float
    turn_sign: int
    kappa_max_1_m: float
    lambda_star: float
    turning_point_m: np.ndarray
    active_point_m: np.ndarray | None
    length_m: float

    def __post_init__(self) -> None:
        for name in ("q0_m", "q1_m", "q2_m", "turning_point_m"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), shape_tail=(2,)))
        if self.active_point_m is not None:
            object.__setattr__(self, "active_point_m", frozen_array(self.active_point_m))

    @property
    def is_straight(self) -> bool:
        return self.turn_sign == 0


@dataclasses.dataclass(frozen=True, eq=False)
class PathSamples:
    """A smoothed path sampled along its arc length.

    Attributes
    ----------
    s_m : arc length from the start, m (strictly increasing, from 0)
    x_m, y_m : position, m (x east, y north)
    heading_rad : tangent direction, ENU rad, wrapped to (-pi, pi]
    curvature_1_m : signed curvature, 1/m (positive turns left), exact from the
        Bezier derivatives; 0 on straight pieces
    limit_curvature_1_m : the largest |curvature| of the pieces meeting at a sample,
        1/m: |curvature_1_m| except where a curve ends on the sample that starts the
        next piece (the curvature jumps there); the speed limit is taken from this
    corner_index : index into :attr:`SmoothPath.corners` of the corner a sample lies
        on, -1 on straight pieces
    turning_indices : for each corner, the index of the sample at its turning point
        (-1 for a straight corner); a turning point at the end of a curve is the
        sample where the next piece starts
    """

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_1_m: np.ndarray
    limit_curvature_1_m: np.ndarray
    corner_index: np.ndarray
    turning_indices: np.ndarray

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            dtype = int if f.name in ("corner_index", "turning_indices") else float
            object.__setattr__(self, f.name, frozen_array(getattr(self, f.name), dtype=dtype))

    @property
    def xy_m(self) -> np.ndarray:
        return np.column_stack([self.x_m, self.y_m])


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class SmoothPath:
    """A primitive path smoothed by one quadratic Bezier corner per interior node.

    The path runs straight from ``nodes_m[0]`` to ``corners[0].q0_m``, along the
    first corner to its q2, straight to the next corner's q0, ..., and straight from
    the last corner's q2 to ``nodes_m[-1]``.

    Attributes
    ----------
    status : PlanStatus
        ``OK``, or ``INFEASIBLE`` with ``reason`` (then ``corners`` may be partial).
    reason : str or None
        Why the path could not be smoothed, naming the node.
    nodes_m : ndarray, shape (K, 2)
        The primitive path (consecutive duplicates merged), m.
    corners : tuple of Corner
        One per interior node, in order.

    A path made by :func:`smooth_path` with ``allocation="half"`` also keeps, privately,
    each corner's identity (its three nodes, whether it is the first or last corner, and
    the obstacles that reach its control triangle) with the corner and its samples, so
    that ``smooth_path(..., reuse=path)`` and :func:`sample_path` of a later path take an
    unchanged corner as it is instead of solving and sampling it again.
    """

    status: PlanStatus
    reason: str | None
    nodes_m: np.ndarray
    corners: tuple[Corner, ...]
    # Memo of smooth_path / sample_path (see above): {"context", "keys", "entries"}.
    _memo: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "nodes_m", frozen_array(self.nodes_m, shape_tail=(2,)))

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    @property
    def length_m(self) -> float:
        """Arc length of the smoothed path, m."""
        legs = np.linalg.norm(np.diff(self.nodes_m, axis=0), axis=1)
        cut = sum(c.alpha_m + c.beta_m for c in self.corners)
        return float(legs.sum() - cut + sum(c.length_m for c in self.corners))

    @property
    def max_curvature_1_m(self) -> float:
        return max((c.kappa_max_1_m for c in self.corners), default=0.0)

    def sample(self, spacing_m: float = 0.5) -> PathSamples:
        """Samples at most ``spacing_m`` apart (:func:`sample_path`)."""
        return sample_path(self, spacing_m=spacing_m)


def _unit(d):
    return d / np.linalg.norm(d)


def _oblique_many(points, q1, U, V):
    """Oblique coordinates of points (M, 2) for corners (C,): arrays (C, M)."""
    uxv = U[:, 0] * V[:, 1] - U[:, 1] * V[:, 0]
    dx = points[None, :, 0] - q1[:, None, 0]
    dy = points[None, :, 1] - q1[:, None, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = -(dx * V[:, None, 1] - dy * V[:, None, 0]) / uxv[:, None]
        b = -(dx * U[:, None, 1] - dy * U[:, None, 0]) / uxv[:, None]
    return a, b


def _in_triangle(a, b, A, B, tol=1e-9):
    return (a >= -tol) & (b >= -tol) & (a / A + b / B < 1.0 + tol)


def _discs_meet_triangles(q1, U, V, A, B, centers, radii):
    """(C, O) bool: does disc o meet the control triangle (A, B) of corner c?"""
    a, b = _oblique_many(centers, q1, U, V)
    hit = _in_triangle(a, b, A[:, None], B[:, None], tol=0.0)
    q0 = q1 - A[:, None] * U
    q2 = q1 + B[:, None] * V
    for P, Q in ((q0, q1), (q1, q2), (q2, q0)):
        d = Q - P  # (C, 2)
        w = centers[None, :, :] - P[:, None, :]  # (C, O, 2)
        t = np.clip(np.sum(w * d[:, None, :], -1) / np.sum(d * d, -1)[:, None], 0.0, 1.0)
        gap = w - t[..., None] * d[:, None, :]
        hit |= np.hypot(gap[..., 0], gap[..., 1]) < radii[None, :]
    return hit


def _corner_points(q1, U, V, Amax, Bmax, curved, boundary, discs, tol, meet=None):
    """World constraint points of each corner's largest triangle (both whole legs).

    Boundary vertices in the triangle, plus (HULL) the circumscribed polygons of the
    discs that meet it; pruned to the points whose lines can be on the envelope.
    ``meet`` (C, O): :func:`_discs_meet_triangles` with the radii grown by ``tol``,
    if already computed.
    """
    C = q1.shape[0]
    out: list[list[np.ndarray]] = [[] for _ in range(C)]
    if boundary is not None and boundary.shape[0]:
        step = max(1, 200_000 // max(boundary.shape[0], 1))
        for lo in range(0, C, step):
            sl = slice(lo, min(C, lo + step))
            a, b = _oblique_many(boundary, q1[sl], U[sl], V[sl])
            inside = _in_triangle(a, b, Amax[sl, None], Bmax[sl, None])
            for i in np.flatnonzero(inside.any(1) & curved[sl]):
                out[lo + i].append(boundary[inside[i]])
    if discs:
        centers = np.array([c.center_m for c in discs], float).reshape(-1, 2)
        radii = np.array([c.radius_m for c in discs], float) + tol
        if meet is None:
            meet = _discs_meet_triangles(q1, U, V, Amax, Bmax, centers, radii)
        meet = meet & curved[:, None]
        for i, o in zip(*np.nonzero(meet), strict=True):
            poly = _circumscribed_polygon(discs[o], tol)
            out[i].append(polygon_constraint_points(poly, q1[i], U[i], V[i], Amax[i], Bmax[i]))
    pts = []
    for i in range(C):
        if not out[i]:
            pts.append(np.zeros((0, 2)))
            continue
        P = np.concatenate(out[i], 0)
        a, b = oblique_coordinates(P, q1[i], U[i], V[i])
        keep = _in_triangle(a, b, Amax[i], Bmax[i])
        a, b = np.maximum(a[keep], 0.0), np.maximum(b[keep], 0.0)
        chain = _lower_chain(np.sqrt(a), np.sqrt(b))
        a, b = a[chain], b[chain]
        # points within rounding of a leg are snapped onto it
        pts.append(q1[i] - a[:, None] * U[i] + b[:, None] * V[i])
    return pts


def _solve_batch(q1, U, V, A, B, theta, pts):
    """Solve the corners ``range(len(A))`` at once; pts: list of (J_i, 2) world points.

    Each corner's points are first pruned to the lower chain of their lines (the
    only ones that can bind), so the solver needs O(J) candidates.
    """
    C = len(pts)
    ab, kept = [], []
    for i, P in enumerate(pts):
        if P.shape[0]:
            ai, bi = oblique_coordinates(P, q1[i], U[i], V[i])
            ai, bi = np.maximum(ai, 0.0), np.maximum(bi, 0.0)
            chain = _lower_chain(np.sqrt(ai), np.sqrt(bi))
            ab.append((ai[chain], bi[chain]))
            kept.append(P[chain])
        else:
            ab.append((np.zeros(0), np.zeros(0)))
            kept.append(P)
    J = max((x[0].size for x in ab), default=0)
    a = np.full((C, J), np.nan)
    b = np.full((C, J), np.nan)
    for i, (ai, bi) in enumerate(ab):
        a[i, : ai.size] = ai
        b[i, : bi.size] = bi
    kappa, alpha, beta, active = _solve(A, B, theta, a, b, chain=True)
    act = [
        kept[i][active[i] - 2].copy() if active[i] >= 2 and np.isfinite(kappa[i]) else None
        for i in range(C)
    ]
    return kappa, alpha, beta, act


def _tetragon_ok(q1, u, v, alpha, beta, discs) -> bool:
    """Is the corner (alpha, beta) inside its own tangent tetragon for every disc?"""
    q0, q2 = q1 - alpha * u, q1 + beta * v
    for circ in discs:
        p = tangent_point(q0, q1, q2, circ)
        if p is None:
            continue
        if not np.all(np.isfinite(p)):
            return False
        a, b = oblique_coordinates(p, q1, u, v)
        if a >= 0 and b >= 0 and math.sqrt(a / alpha) + math.sqrt(b / beta) < 1.0 - 1e-9:
            return False
    return True


def _solve_tangent_batch(q1, U, V, A, B, theta, base_pts, discs):
    """ObstacleModel.TANGENT for a batch: fixed-point iteration on the tangent points p."""
    kappa, alpha, beta, act = _solve_batch(q1, U, V, A, B, theta, base_pts)
    if not discs:
        return kappa, alpha, beta, act
    centers = np.array([c.center_m for c in discs], float).reshape(-1, 2)
    radii = np.array([c.radius_m for c in discs], float)
    # discs that can meet any triangle of the corner at all (the largest one)
    near = _discs_meet_triangles(q1, U, V, A, B, centers, radii)
    near &= (np.abs(np.sin(theta)) >= _STRAIGHT_SIN)[:, None]
    mine = [[discs[o] for o in np.flatnonzero(near[i])] for i in range(len(A))]
    todo = np.isfinite(kappa) & near.any(1)
    for _ in range(_TANGENT_ITERATIONS):
        idx = np.flatnonzero(todo)
        if idx.size == 0:
            break
        pts = []
        for i in idx:
            q0, q2 = q1[i] - alpha[i] * U[i], q1[i] + beta[i] * V[i]
            extra = [tangent_point(q0, q1[i], q2, circ) for circ in mine[i]]
            extra = [p for p in extra if p is not None and np.all(np.isfinite(p))]
            pts.append(np.concatenate([base_pts[i], np.reshape(extra, (-1, 2))], 0))
        k2, a2, b2, act2 = _solve_batch(q1[idx], U[idx], V[idx], A[idx], B[idx], theta[idx], pts)
        done = (np.abs(a2 - alpha[idx]) <= 1e-10 * A[idx]) & (
            np.abs(b2 - beta[idx]) <= 1e-10 * B[idx]
        )
        kappa[idx], alpha[idx], beta[idx] = k2, a2, b2
        for k, i in enumerate(idx):
            act[i] = act2[k]
        todo[idx] = ~done & np.isfinite(k2)
    for i in np.flatnonzero(np.isfinite(kappa) & near.any(1)):
        if _tetragon_ok(q1[i], U[i], V[i], alpha[i], beta[i], mine[i]):
            continue
        lo, hi = 0.0, 1.0  # scale factor on (alpha, beta): lo inside its tetragon, hi not
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            if _tetragon_ok(q1[i], U[i], V[i], mid * alpha[i], mid * beta[i], mine[i]):
                lo = mid
            else:
                hi = mid
        alpha[i], beta[i] = lo * alpha[i], lo * beta[i]
        kappa[i] = float(bezier.max_curvature(alpha[i], beta[i], theta[i])) if lo > 0 else np.inf
        act[i] = None
    return kappa, alpha, beta, act


def _make_corners(node_index, q1, U, V, A, B, kappa, alpha, beta, act) -> list[Corner]:
    """The :class:`Corner` records of solved corners (arrays of shape (n,) / (n, 2)).

    Vectorised over the corners; each corner's numbers depend on its own inputs only,
    so a corner comes out the same whichever batch it is made in.
    """
    n = len(node_index)
    if n == 0:
        return []
    cross = U[:, 0] * V[:, 1] - U[:, 1] * V[:, 0]
    theta = np.arctan2(np.abs(cross), U[:, 0] * V[:, 0] + U[:, 1] * V[:, 1])
    q0 = q1 - alpha[:, None] * U
    q2 = q1 + beta[:, None] * V
    straight = (np.abs(np.sin(theta)) < _STRAIGHT_SIN) & (theta < 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.clip(bezier.turning_parameter(alpha, beta, theta), 0.0, 1.0)
        arc = bezier.arc_length(q0, q1, q2, np.ones(n))
    lam = np.where(straight, 0.5, lam)
    length = np.where(straight, alpha + beta, np.where(np.isfinite(kappa), arc, 0.0))
    sign = np.where(straight, 0, np.where(cross > 0, 1, -1))
    tp = np.where((sign != 0)[:, None], bezier.point(q0, q1, q2, lam), q1)
    return [
        Corner(
            node_index=int(node_index[i]),
            q0_m=q0[i],
            q1_m=q1[i],
            q2_m=q2[i],
            alpha_m=float(alpha[i]),
            beta_m=float(beta[i]),
            alpha_bound_m=float(A[i]),
            beta_bound_m=float(B[i]),
            theta_rad=float(theta[i]),
            turn_sign=int(sign[i]),
            kappa_max_1_m=float(kappa[i]),
            lambda_star=float(lam[i]),
            turning_point_m=tp[i],
            active_point_m=act[i],
            length_m=float(length[i]),
        )
        for i in range(n)
    ]


def _with_node_index(corner: Corner, j: int) -> Corner:
    """``corner`` renumbered (its arrays are read-only, so they are shared, not copied)."""
    if corner.node_index == j:
        return corner
    out = object.__new__(Corner)
    out.__dict__.update(corner.__dict__)
    object.__setattr__(out, "node_index", int(j))
    return out


def _corner_keys(nodes, first, last, meet, disc_rows) -> tuple:
    """Identity of each corner for the memo: what its solution depends on, exactly.

    With the HALF allocation a corner's bounds are fixed fractions of its two legs, so
    its solution is a function of its three nodes, of being the first / last corner,
    of the boundary points (the same for the whole memo) and of the discs that reach
    its largest control triangle (the others cannot contribute a constraint point).
    """
    C = nodes.shape[0] - 2
    keys = []
    for i in range(C):
        near = () if meet is None else tuple(sorted(disc_rows[o] for o in np.flatnonzero(meet[i])))
        keys.append((nodes[i : i + 3].tobytes(), bool(first[i]), bool(last[i]), near))
    return tuple(keys)


def smooth_path(
    nodes_m,
    *,
    boundary_points_m=None,
    obstacles: Sequence[Circle] = (),
    obstacle_model: ObstacleModel | str = ObstacleModel.HULL,
    allocation: Allocation | str = Allocation.REUSE,
    obstacle_tolerance_m: float = 1e-3,
    reuse: SmoothPath | None = None,
) -> SmoothPath:
    """Smooth a primitive path with curvature-minimising quadratic Bezier corners.

    Parameters
    ----------
    nodes_m : array_like, shape (K, 2)
        The primitive path r_1 .. r_K (x east, y north), m. Consecutive duplicate
        nodes are merged.
    boundary_points_m : array_like, shape (M, 2), optional
        Vertices of the boundary of the (shrunk) in-bounds area S: the pivot points
        and any other boundary corners (e.g. from H2's segment checker, or
        ``shapely`` exterior and interior coordinates). Those inside a corner's
        control triangle become constraint points.
    obstacles : sequence of Circle
        Obstacles, already inflated by half the vehicle width (and margin).
    obstacle_model : ObstacleModel or str
        ``"hull"`` (default, exact) or ``"tangent"`` (the paper's tangent-line
        tetragon); see the module docstring.
    allocation : Allocation or str
        ``"reuse"`` (default) or ``"half"``: how shared legs are divided.
    obstacle_tolerance_m : float
        HULL: how far outside the disc the circumscribed polygon may reach, m (> 0).
    reuse : SmoothPath, optional
        A path smoothed before with the same boundary points, model, allocation and
        tolerance (a replan). With ``allocation="half"`` every corner whose three
        nodes, position (first / last) and nearby obstacles are unchanged is taken
        from it as it is (the same numbers a fresh solve gives); otherwise ignored.

    Returns
    -------
    SmoothPath
        ``INFEASIBLE`` (with a reason naming the node) when fewer than two distinct
        nodes remain, a node is not finite, the path reverses on itself, or no curve
        at a node fits the constraints (e.g. the node lies on the boundary).
    """
    model = ObstacleModel(obstacle_model)
    alloc = Allocation(allocation)
    if not obstacle_tolerance_m > 0.0:
        raise ValueError(f"obstacle_tolerance_m: must be > 0 m, got {obstacle_tolerance_m}")
    raw = np.asarray(nodes_m, float)
    if raw.ndim != 2 or raw.shape[1] != 2:
        raise ValueError(f"nodes_m: expected shape (K, 2), got {raw.shape}")
    if not np.all(np.isfinite(raw)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(raw), axis=1))[0])
        return SmoothPath(
            status=PlanStatus.INFEASIBLE,
            reason=f"node {bad} is not a finite point: {raw[bad].tolist()}",
            nodes_m=np.zeros((0, 2)),
            corners=(),
        )
    keep = np.ones(raw.shape[0], bool)
    if raw.shape[0] > 1:
        keep[1:] = np.linalg.norm(np.diff(raw, axis=0), axis=1) > _DUPLICATE_M
    nodes = raw[keep]
    if nodes.shape[0] < 2:
        return SmoothPath(
            status=PlanStatus.INFEASIBLE,
            reason="fewer than two distinct nodes: nothing to smooth",
            nodes_m=nodes,
            corners=(),
        )
    if nodes.shape[0] == 2:
        return SmoothPath(status=PlanStatus.OK, reason=None, nodes_m=nodes, corners=())
    boundary = None
    if boundary_points_m is not None:
        boundary = np.asarray(boundary_points_m, float).reshape(-1, 2)
        boundary = boundary[np.all(np.isfinite(boundary), axis=1)]
    discs = tuple(obstacles)
    tol = float(obstacle_tolerance_m)

    seg = np.diff(nodes, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    dirs = seg / lengths[:, None]
    node_of = np.flatnonzero(keep)  # index in the caller's array
    q1 = nodes[1:-1]
    U, V = dirs[:-1], dirs[1:]
    L_in, L_out = lengths[:-1], lengths[1:]
    C = q1.shape[0]
    theta = np.arctan2(np.abs(U[:, 0] * V[:, 1] - U[:, 1] * V[:, 0]), np.sum(U * V, 1))
    curved = np.abs(np.sin(theta)) >= _STRAIGHT_SIN
    first = np.arange(C) == 0
    last = np.arange(C) == C - 1
    A = np.where(first, L_in, 0.5 * L_in)
    B = np.where(last, L_out, 0.5 * L_out)

    # Discs that reach each corner's largest triangle (radii grown by the tolerance).
    meet = None
    if discs and (model is ObstacleModel.HULL or alloc is Allocation.HALF):
        centers = np.array([c.center_m for c in discs], float).reshape(-1, 2)
        radii = np.array([c.radius_m for c in discs], float) + tol
        meet = _discs_meet_triangles(q1, U, V, L_in, L_out, centers, radii)

    # The memo (HALF only: there a corner depends on nothing but its key).
    memo_on = alloc is Allocation.HALF
    keys: tuple | None = None
    old_entries: dict = {}
    if memo_on:
        context = (
            model.value,
            tol,
            None if boundary is None else (boundary.shape, boundary.tobytes()),
        )
        rows = [(float(c.center_m[0]), float(c.center_m[1]), float(c.radius_m)) for c in discs]
        keys = _corner_keys(nodes, first, last, meet, rows)
        prev = reuse._memo if isinstance(reuse, SmoothPath) else {}
        if prev.get("context") == context:
            old_entries = prev["entries"]
    hit = np.array([keys is not None and keys[i] in old_entries for i in range(C)], bool)

    world: dict[int, np.ndarray] = {}

    def world_of(idx):
        need = np.array([i for i in idx if i not in world], dtype=int)
        if need.size:
            pts = _corner_points(
                q1[need],
                U[need],
                V[need],
                L_in[need],
                L_out[need],
                curved[need],
                boundary,
                discs if model is ObstacleModel.HULL else (),
                tol,
                meet=None if meet is None else meet[need],
            )
            world.update(zip(need.tolist(), pts, strict=True))
        return [world[int(i)] for i in idx]

    def solve(idx, A, B):
        args = (q1[idx], U[idx], V[idx], A, B, theta[idx], world_of(idx))
        if model is ObstacleModel.TANGENT:
            return _solve_tangent_batch(*args, discs)
        return _solve_batch(*args)

    todo = np.flatnonzero(~hit)
    kappa = np.full(C, np.nan)
    alpha = np.zeros(C)
    beta = np.zeros(C)
    act: list = [None] * C
    if todo.size:
        k0, a0, b0, act0 = solve(todo, A[todo], B[todo])
        kappa[todo], alpha[todo], beta[todo] = k0, a0, b0
        for k, i in enumerate(todo):
            act[i] = act0[k]
    if alloc is Allocation.REUSE and C > 1:
        # Red-black sweeps: corners of one parity share no leg, so each batch can take
        # what its (fixed) neighbours leave on the shared legs without overlapping.
        for _ in range(2):
            for parity in (0, 1):
                idx = np.arange(parity, C, 2)
                a_new = L_in[idx] - np.where(idx > 0, beta[np.maximum(idx - 1, 0)], 0.0)
                b_new = L_out[idx] - np.where(idx < C - 1, alpha[np.minimum(idx + 1, C - 1)], 0.0)
                grow = (a_new > A[idx] * (1 + 1e-12)) | (b_new > B[idx] * (1 + 1e-12))
                idx, a_new, b_new = idx[grow], a_new[grow], b_new[grow]
                if idx.size == 0:
                    continue
                k2, a2, b2, act2 = solve(idx, a_new, b_new)
                better = k2 <= kappa[idx]
                for k, i in enumerate(idx):
                    if better[k]:
                        A[i], B[i] = a_new[k], b_new[k]
                        kappa[i], alpha[i], beta[i], act[i] = k2[k], a2[k], b2[k], act2[k]
    made = _make_corners(
        node_of[todo + 1],
        q1[todo],
        U[todo],
        V[todo],
        A[todo],
        B[todo],
        kappa[todo],
        alpha[todo],
        beta[todo],
        [act[i] for i in todo],
    )
    fresh = dict(zip(todo.tolist(), made, strict=True))
    entries: dict = {}
    corners = []
    reason = None
    for i in range(C):
        if hit[i]:
            entry = old_entries[keys[i]]
            corner = _with_node_index(entry[0], int(node_of[i + 1]))
        else:
            corner = fresh[i]
            entry = [corner, {}]  # the corner and its samples by spacing
        if keys is not None:
            entries[keys[i]] = entry
        corners.append(corner)
        if not math.isfinite(corner.kappa_max_1_m) and reason is None:
            deg = math.degrees(theta[i])
            what = (
                "the path reverses on itself"
                if deg > 179.999
                else "no curve fits inside the corridor and clear of the obstacles "
                "(the node lies on the boundary or an obstacle pins it)"
            )
            reason = f"node {int(node_of[i + 1])}: {what} (turning angle {deg:.1f} deg)"
    memo = {"context": context, "keys": keys, "entries": entries} if memo_on else {}
    return SmoothPath(
        status=PlanStatus.OK if reason is None else PlanStatus.INFEASIBLE,
        reason=reason,
        nodes_m=nodes,
        corners=tuple(corners),
        _memo=memo,
    )


# ---------------------------------------------------------------------------
# Sampling
# ---------------------------------------------------------------------------


def _sample_curves(corners: Sequence[Corner], spacing_m: float) -> list[tuple]:
    """Samples of curved corners, all at once: per corner a tuple

    (s from the curve's start (n,), points (n, 2), heading (n,), signed curvature (n,),
    index of the turning-point sample (n means the next piece's first sample),
    heading at the curve's end, curvature at the curve's end).

    The samples of all curves are solved as one flat batch in which every number
    depends on its own curve only (element-wise), so a curve sampled again in another
    batch gives the same arrays.
    """
    C = len(corners)
    Q = np.array([[c.q0_m, c.q1_m, c.q2_m] for c in corners])
    L = np.array([c.length_m for c in corners])
    n = np.maximum(1, np.ceil(L / spacing_m - 1e-9).astype(int))
    first = np.concatenate([[0], np.cumsum(n)])
    rep = np.repeat(np.arange(C), n)
    targets = (np.arange(rep.size) - first[rep]) * (L / n)[rep]
    lam = bezier.parameter_at_length(Q[rep, 0], Q[rep, 1], Q[rep, 2], targets)
    ls = np.array([c.lambda_star for c in corners])
    s_tp = bezier.arc_length(Q[:, 0], Q[:, 1], Q[:, 2], ls)
    rows = []
    for r in range(C):
        sc, lc = targets[first[r] : first[r + 1]].copy(), lam[first[r] : first[r + 1]].copy()
        lc[0] = 0.0
        if 0.0 < ls[r] < 1.0:
            j = int(np.searchsorted(sc, s_tp[r]))
            if j < sc.size and abs(sc[j] - s_tp[r]) < 1e-9:
                lc[j] = ls[r]
            elif j > 0 and abs(sc[j - 1] - s_tp[r]) < 1e-9:
                j -= 1
                lc[j] = ls[r]
            else:
                sc = np.concatenate([sc[:j], s_tp[r : r + 1], sc[j:]])
                lc = np.concatenate([lc[:j], ls[r : r + 1], lc[j:]])
            tp = j
        else:
            tp = 0 if ls[r] <= 0.0 else sc.size  # sc.size: the next piece's start
        rows.append((sc, lc, tp))
    # Every curve on its parameters, then once more at lambda = 1 (its end).
    sizes = np.array([lc.size + 1 for _, lc, _ in rows])
    at = np.concatenate([[0], np.cumsum(sizes)])
    LAM = np.concatenate([np.append(lc, 1.0) for _, lc, _ in rows])
    rep = np.repeat(np.arange(C), sizes)
    q0, q1, q2 = Q[rep, 0], Q[rep, 1], Q[rep, 2]
    xy = bezier.point(q0, q1, q2, LAM)
    d1 = bezier.derivative(q0, q1, q2, LAM)
    heading = np.arctan2(d1[:, 1], d1[:, 0])
    kappa = bezier.signed_curvature(q0, q1, q2, LAM)
    out = []
    for r, (sc, _, tp) in enumerate(rows):
        a, e = at[r], at[r + 1] - 1  # e: the lambda = 1 entry
        parts = (sc, xy[a:e], heading[a:e], kappa[a:e])
        for x in parts:
            x.setflags(write=False)
        out.append((*parts, tp, float(heading[e]), float(kappa[e])))
    return out


def sample_path(path: SmoothPath, *, spacing_m: float = 0.5) -> PathSamples:
    """Sample a smoothed path at most ``spacing_m`` apart along its arc length.

    Straight pieces are sampled uniformly; each curve uniformly in arc length (the
    parameter found by Newton's method on the closed-form length, all curves at
    once), plus one sample exactly at its turning point. Heading and signed
    curvature come from the exact Bezier derivatives. Both ends of the path are
    samples; a sample where a curve meets a line belongs to the piece it starts.

    The samples of each curve are kept with the path's memo (see :class:`SmoothPath`):
    a corner carried over by ``smooth_path(..., reuse=...)`` is not sampled again;
    only the arc length offsets are re-stitched.

    Parameters
    ----------
    path : SmoothPath
        An ``OK`` smoothed path.
    spacing_m : float
        Largest distance between consecutive samples along the path, m (> 0).

    Returns
    -------
    PathSamples
    """
    if not spacing_m > 0.0:
        raise ValueError(f"spacing_m: must be > 0 m, got {spacing_m}")
    if path.status is not PlanStatus.OK:
        raise ValueError(f"cannot sample an infeasible path: {path.reason}")
    spacing = float(spacing_m)
    nodes = path.nodes_m
    corners = path.corners
    keys = path._memo.get("keys")
    entries = path._memo.get("entries")
    if keys is None or entries is None or len(keys) != len(corners):
        keys = None

    # Curves: from the memo, the rest in one batch.
    curve: dict[int, tuple] = {}
    todo = []
    for i, c in enumerate(corners):
        if c.is_straight:
            continue
        got = entries[keys[i]][1].get(spacing) if keys is not None else None
        if got is not None:
            curve[i] = got
        else:
            todo.append(i)
    if todo:
        for i, smp in zip(todo, _sample_curves([corners[i] for i in todo], spacing), strict=True):
            curve[i] = smp
            if keys is not None:
                entries[keys[i]][1][spacing] = smp

    # Straight pieces, in route order, all at once.
    starts, ends, order = [], [], []  # order: ("s", j) straight j, ("c", i) curve i
    cursor = nodes[0]
    for i, c in enumerate(corners):
        starts.append(cursor)
        ends.append(c.q0_m)
        order.append(("s", len(starts) - 1))
        if c.is_straight:
            starts.append(c.q0_m)
            ends.append(c.q2_m)
            order.append(("s", len(starts) - 1))
        else:
            order.append(("c", i))
        cursor = c.q2_m
    starts.append(cursor)
    ends.append(nodes[-1])
    order.append(("s", len(starts) - 1))
    P0, P1 = np.array(starts), np.array(ends)
    D = P1 - P0
    Ls = np.hypot(D[:, 0], D[:, 1])
    used = Ls > 1e-12
    M = np.where(used, np.maximum(1, np.ceil(Ls / spacing - 1e-9)).astype(int), 0)
    first_of = np.concatenate([[0], np.cumsum(M)])
    piece = np.repeat(np.arange(M.size), M)
    with np.errstate(divide="ignore", invalid="ignore"):
        step = np.where(used, Ls / np.maximum(M, 1), 0.0)
        ss_all = (np.arange(piece.size) - first_of[piece]) * step[piece]
        xy_all = P0[piece] + (ss_all / Ls[piece])[:, None] * D[piece]
    h_line = np.arctan2(D[:, 1], D[:, 0])

    # The pieces in route order (straights of no length are skipped), then every
    # output array filled at once: straights by one scatter, curves slice by slice.
    sizes, lengths, of_straight, of_curve = [], [], [], []
    for kind, j in order:
        if kind == "s":
            if used[j]:
                sizes.append(int(M[j]))
                lengths.append(float(Ls[j]))
                of_straight.append(j)
                of_curve.append(-1)
        else:
            sizes.append(curve[j][0].size)
            lengths.append(corners[j].length_m)
            of_straight.append(-1)
            of_curve.append(j)
    sizes_a = np.array(sizes, dtype=int)
    begin = np.concatenate([[0], np.cumsum(sizes_a)]).astype(int)
    # start of every piece along the path (sequential sums, as a running total)
    offsets = np.concatenate([[0.0], np.cumsum(lengths)])
    count = int(begin[-1]) + 1  # + the final point
    s_out = np.empty(count)
    xy = np.empty((count, 2))
    h_out = np.empty(count)
    kappa = np.zeros(count)
    c_out = np.full(count, -1)
    ks = np.flatnonzero(np.array(of_straight, dtype=int) >= 0)
    if ks.size:
        kmap = np.zeros(M.size, dtype=int)
        kmap[np.array(of_straight)[ks]] = ks
        kp = kmap[piece]  # the piece of every straight sample
        pos = begin[kp] + (np.arange(piece.size) - first_of[piece])
        s_out[pos] = offsets[kp] + ss_all
        xy[pos] = xy_all
        h_out[pos] = h_line[piece]
    tps = np.full(len(corners), -1)
    joins_at, joins_k = [], []  # (sample where a curve ends, its curvature there)
    for k, j in enumerate(of_curve):
        if j < 0:
            continue
        sc, cxy, hd, ck, tp, _, k_end = curve[j]
        a, b = begin[k], begin[k + 1]
        s_out[a:b] = offsets[k] + sc
        xy[a:b] = cxy
        h_out[a:b] = hd
        kappa[a:b] = ck
        c_out[a:b] = j
        tps[j] = a + tp
        joins_at.append(b)
        joins_k.append(abs(k_end))
    # the final point
    last = corners[-1] if corners else None
    if (
        last is not None
        and not last.is_straight
        and float(np.hypot(*(last.q2_m - nodes[-1]))) <= 1e-12
    ):
        _, _, _, _, _, h_end, k_end = curve[len(corners) - 1]
        c_end = len(corners) - 1
    else:
        d = nodes[-1] - nodes[-2]
        h_end, k_end, c_end = math.atan2(d[1], d[0]), 0.0, -1
    s_out[-1] = offsets[-1]
    xy[-1] = nodes[-1]
    h_out[-1] = h_end
    kappa[-1] = k_end
    c_out[-1] = c_end
    limit = np.abs(kappa)
    if joins_at:
        at = np.asarray(joins_at)
        limit[at] = np.maximum(limit[at], np.asarray(joins_k))
    return PathSamples(
        s_m=s_out,
        x_m=xy[:, 0],
        y_m=xy[:, 1],
        heading_rad=h_out,
        curvature_1_m=kappa,
        limit_curvature_1_m=limit,
        corner_index=c_out,
        turning_indices=np.where(tps >= 0, np.minimum(tps, count - 1), -1),
    )


# ---------------------------------------------------------------------------
# Repair: shrink the corners whose sampled curve is not clear
# ---------------------------------------------------------------------------

_REVERSAL_DEG = 179.999  # a turn this sharp is the path reversing on itself: not repaired


@dataclasses.dataclass(frozen=True)
class CornerRepair:
    """A corner that :func:`repair_corners` shrank so that its sampled curve is clear.

    Attributes
    ----------
    corner_index : int
        Index into :attr:`SmoothPath.corners`.
    node_m : tuple of float
        The corner's node q1 (a node of the primitive path), m.
    scale : float
        The factor its (alpha, beta) were multiplied by, in (0, 1] (1: the curve it
        started from was already clear, only possible for a corner no curve was found
        for, which starts from the unconstrained optimum).
    kappa_before_1_m, kappa_after_1_m : float
        Maximum curvature before (inf where no curve fitted the constraints) and after,
        1/m; after = (curvature of the starting curve) / scale.
    cause : str
        What the starting curve ran into, for people.
    """

    corner_index: int
    node_m: tuple[float, float]
    scale: float
    kappa_before_1_m: float
    kappa_after_1_m: float
    cause: str

    def describe(self) -> str:
        """One line for a plan's notes."""
        x, y = self.node_m
        return (
            f"corner at node ({x:.2f}, {y:.2f}) m shrunk x{self.scale:.4g} to clear {self.cause} "
            f"(max curvature {self.kappa_before_1_m:.4g} -> {self.kappa_after_1_m:.4g} 1/m)"
        )


@dataclasses.dataclass(frozen=True, eq=False)
class RepairedPath:
    """What :func:`repair_corners` gives back.

    Attributes
    ----------
    path : SmoothPath
        The path with its repaired corners; the input object itself when nothing was
        repaired. Still ``INFEASIBLE`` when it could not be repaired (a reversal, or a
        corner no curve of which is clear, down to ``min_size_m``).
    samples : PathSamples or None
        ``sample_path(path, spacing_m)`` when ``path`` is OK, else None.
    repairs : tuple of CornerRepair
        The corners shrunk, in route order.
    """

    path: SmoothPath
    samples: PathSamples | None
    repairs: tuple[CornerRepair, ...]


def _corner_on_legs(node_index, q1, u, v, A, B, theta, alpha, beta) -> Corner:
    """The corner with q0 = q1 - alpha u and q2 = q1 + beta v (a single :func:`_make_corners`)."""
    kappa = float(bezier.max_curvature(alpha, beta, theta))
    return _make_corners(
        np.array([int(node_index)]),
        np.asarray(q1, float)[None],
        np.asarray(u, float)[None],
        np.asarray(v, float)[None],
        np.array([float(A)]),
        np.array([float(B)]),
        np.array([kappa]),
        np.array([float(alpha)]),
        np.array([float(beta)]),
        [None],
    )[0]


def shrink_corner(corner: Corner, scale: float) -> Corner:
    """The same corner with alpha and beta multiplied by ``scale``.

    The curve is the homothety of the original about q1 by ``scale``: it lies in the
    original's control triangle, closer to q1, and its maximum curvature is
    kappa_max(scale alpha, scale beta) = kappa_max(alpha, beta) / scale (DESIGN.md).

    Parameters
    ----------
    corner : Corner
        A solved corner (alpha, beta > 0).
    scale : float
        In (0, 1].

    Returns
    -------
    Corner
        No active constraint point (the shrunk curve touches none).
    """
    t = float(scale)
    if not (0.0 < t <= 1.0):
        raise ValueError(f"scale: must be in (0, 1], got {scale}")
    if not (corner.alpha_m > 0.0 and corner.beta_m > 0.0):
        raise ValueError("corner: needs alpha > 0 and beta > 0 (a solved corner)")
    u = (corner.q1_m - corner.q0_m) / corner.alpha_m
    v = (corner.q2_m - corner.q1_m) / corner.beta_m
    return _corner_on_legs(
        corner.node_index,
        corner.q1_m,
        u,
        v,
        corner.alpha_bound_m,
        corner.beta_bound_m,
        corner.theta_rad,
        t * corner.alpha_m,
        t * corner.beta_m,
    )


def _chord_gaps(pts: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """(K, n - 1): distance of each chord pts[k] -> pts[k + 1] to each obstacle, minus its radius.

    The same arithmetic as the planner's final verification.
    """
    p, d = pts[:-1], np.diff(pts, axis=0)
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-18)
    wx = obs[:, None, 0] - p[None, :, 0]
    wy = obs[:, None, 1] - p[None, :, 1]
    t = np.clip((wx * d[None, :, 0] + wy * d[None, :, 1]) / dd[None, :], 0.0, 1.0)
    return np.hypot(wx - t * d[None, :, 0], wy - t * d[None, :, 1]) - obs[:, 2:3]


def _triangle_boxes(corners: Sequence[Corner]) -> tuple[np.ndarray, np.ndarray]:
    """Bounding boxes (lo, hi), each (C, 2), of the corners' control triangles."""
    Q = np.array([[c.q0_m, c.q1_m, c.q2_m] for c in corners]).reshape(-1, 3, 2)
    return Q.min(axis=1), Q.max(axis=1)


def _near_boxes(obs: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: float) -> np.ndarray:
    """(C, K): does obstacle k's box come within ``margin`` of box c?"""
    if obs.shape[0] == 0:
        return np.zeros((lo.shape[0], 0), bool)
    r = obs[None, :, 2] + margin
    return (
        (obs[None, :, 0] + r >= lo[:, None, 0])
        & (obs[None, :, 0] - r <= hi[:, None, 0])
        & (obs[None, :, 1] + r >= lo[:, None, 1])
        & (obs[None, :, 1] - r <= hi[:, None, 1])
    )


def _triangles_holding(corners: Sequence[Corner], points: np.ndarray, tol=1e-6) -> np.ndarray:
    """(C,) bool: does a point lie in the closed control triangle q0 q1 q2 of corner c?"""
    C = len(corners)
    if C == 0 or points.shape[0] == 0:
        return np.zeros(C, bool)
    q0 = np.array([c.q0_m for c in corners])
    q1 = np.array([c.q1_m for c in corners])
    q2 = np.array([c.q2_m for c in corners])
    al = np.array([c.alpha_m for c in corners])
    be = np.array([c.beta_m for c in corners])
    ok = (al > 0.0) & (be > 0.0)
    safe_al, safe_be = np.where(ok, al, 1.0), np.where(ok, be, 1.0)
    U = (q1 - q0) / safe_al[:, None]
    V = (q2 - q1) / safe_be[:, None]
    a, b = _oblique_many(points, q1, U, V)
    hold = (a >= -tol) & (b >= -tol) & (a / safe_al[:, None] + b / safe_be[:, None] <= 1.0 + tol)
    return ~ok | hold.any(axis=1)


def _unclear_curves(
    path: SmoothPath, samples: PathSamples, in_region, obs, tol, boundary=None
) -> dict:
    """Corners a sample of whose curve is outside S, or a chord of whose curve (to the
    next sample) comes more than ``tol`` into an obstacle: {corner index: cause}.

    ``boundary``: the reflex vertices of S; if given, only the curves whose control
    triangle holds one are tested against S (see :func:`repair_corners`).
    """
    ci = np.asarray(samples.corner_index)
    xy = samples.xy_m
    out: dict[int, str] = {}
    on = np.flatnonzero(ci >= 0)
    if on.size == 0:
        return out
    if boundary is not None:
        test = _triangles_holding(path.corners, boundary)
        on = on[test[ci[on]]]
    inside = np.asarray(in_region(xy[on]), bool)
    for k in on[~inside]:
        out.setdefault(int(ci[k]), f"the corridor edge near ({xy[k, 0]:.2f}, {xy[k, 1]:.2f}) m")
    if obs.shape[0] == 0 or xy.shape[0] < 2:
        return out
    ks = np.flatnonzero(ci[:-1] >= 0)  # chords starting on a curve
    if ks.size == 0:
        return out
    curved = np.unique(ci[ks])
    lo, hi = _triangle_boxes([path.corners[i] for i in curved])
    near = _near_boxes(obs, lo, hi, tol)
    of_chord = ci[ks]
    pick = np.zeros(len(path.corners), bool)
    for o in np.flatnonzero(near.any(axis=0)):
        pick[:] = False
        pick[curved[near[:, o]]] = True
        sel = ks[pick[of_chord]]
        p, d = xy[sel], xy[sel + 1] - xy[sel]
        dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-18)
        cx, cy, r = obs[o]
        wx, wy = cx - p[:, 0], cy - p[:, 1]
        t = np.clip((wx * d[:, 0] + wy * d[:, 1]) / dd, 0.0, 1.0)
        gap = np.hypot(wx - t * d[:, 0], wy - t * d[:, 1]) - r
        for j in np.flatnonzero(gap < -tol):
            out.setdefault(
                int(ci[sel[j]]),
                f"the obstacle at ({cx:.2f}, {cy:.2f}) m "
                f"(its sampled curve came {1e3 * -gap[j]:.1f} mm into it)",
            )
    return out


def repair_corners(
    path: SmoothPath,
    *,
    spacing_m: float,
    in_region,
    obstacles_m,
    tolerance_m: float = 1e-3,
    boundary_points_m=None,
    min_size_m: float = 1e-4,
    scale_rtol: float = 1e-3,
) -> RepairedPath:
    """Shrink every corner whose sampled curve is not clear until it is.

    The corner curves keep the constraint points on their chord side, but that is a
    property of the curve: the path is driven, and verified, as the chords between its
    samples (at most ``spacing_m`` apart), which cut the inside of a curve by up to its
    sagitta, spacing^2 kappa / 8 (5 mm for 0.5 m and 0.17 1/m); a curve touching an
    obstacle's hull (an active constraint) then has chords inside the obstacle. And a
    corner that no curve fits (:func:`smooth_path` refuses it) has no curve at all.

    For each such corner the curve is scaled about its node q1 by a factor t (alpha and
    beta multiplied by t, :func:`shrink_corner`): the region between the curve, its
    sample chords and q1 shrinks to q1 as t -> 0, and at t = 0 the corner is the
    primitive path's own, which the DP found clear. t is found by bisection on (0, 1]
    (relative precision ``scale_rtol``), each candidate judged on its own samples (the
    samples :func:`sample_path` gives it), as the planner's verification judges them:
    every sample in S, every chord no more than ``tolerance_m`` into an obstacle. The
    smallest candidate makes the larger of alpha and beta ``min_size_m``: below that the
    curve is within ``min_size_m`` of the primitive corner (curvature about
    1 / min_size_m: the speed profile slows almost to a stop there, the last resort).
    The straight pieces between corners lie on the primitive path's legs and are not
    changed by a repair (they only grow towards the node).

    Which curves to test against S: with ``boundary_points_m`` (the reflex vertices of
    S) only those whose control triangle holds one. The triangle's two sides from q1
    lie on the primitive legs, inside S; a boundary edge can then only reach into the
    triangle through its third side q0 q2 and, a segment crossing that side once, must
    end inside: the boundary chain reaching in has a vertex in the triangle, and the
    one of them farthest from q0 q2 is a reflex vertex of S. (Where the primitive legs
    are not inside S the plan is refused by the verification anyway.)

    A corner's repair depends on that corner alone (its curve, the obstacles near it,
    S and the spacing), so a replan that reuses the unrepaired corner from the memo
    repairs it to the same numbers; the repaired corner is memoised under its own key
    (its samples with it) and never taken by :func:`smooth_path` as an unrepaired one.

    Parameters
    ----------
    path : SmoothPath
        From :func:`smooth_path`: ``OK``, or ``INFEASIBLE`` because no curve fits at a
        corner (those corners start from the unconstrained optimum of their bounds).
    spacing_m : float
        The sample spacing the path will be sampled at, m (> 0).
    in_region : callable
        Points (n, 2) -> bool (n,): inside the shrunk corridor S.
    obstacles_m : array_like, shape (K, 3)
        Grown obstacles (x, y, r), m.
    tolerance_m : float
        How far a chord may reach into an obstacle, m (the verification's slack).
    boundary_points_m : array_like, shape (R, 2), optional
        The reflex vertices of S (``SegmentChecker.reflex_vertices_m``): limits the
        corridor test to the curves that can leave S (above). Default: test all.
    min_size_m : float
        Smallest max(alpha, beta) tried, m (> 0).
    scale_rtol : float
        Relative precision of the scale factor (> 0).

    Returns
    -------
    RepairedPath
        The input path and its samples when every curve is clear (so a plan needing no
        repair is unchanged, bit for bit).
    """
    spacing = float(spacing_m)
    if not spacing > 0.0:
        raise ValueError(f"spacing_m: must be > 0 m, got {spacing_m}")
    if not (min_size_m > 0.0 and scale_rtol > 0.0):
        raise ValueError("min_size_m and scale_rtol: must be > 0")
    obs = np.asarray(obstacles_m, float).reshape(-1, 3)
    tol = float(tolerance_m)
    boundary = None
    if boundary_points_m is not None:
        boundary = np.asarray(boundary_points_m, float).reshape(-1, 2)
    nodes = path.nodes_m
    corners = list(path.corners)
    C = len(corners)
    if path.status is not PlanStatus.OK and (C == 0 or len(nodes) != C + 2):
        return RepairedPath(path, None, ())

    def legs(i):
        d_in, d_out = nodes[i + 1] - nodes[i], nodes[i + 2] - nodes[i + 1]
        return d_in / np.linalg.norm(d_in), d_out / np.linalg.norm(d_out)

    def candidate(i, u, v, a0, b0, near, t):
        c = corners[i]
        new = _corner_on_legs(
            c.node_index, c.q1_m, u, v, c.alpha_bound_m, c.beta_bound_m, c.theta_rad, t * a0, t * b0
        )
        smp = _sample_curves([new], spacing)[0]
        pts = np.vstack([smp[1], new.q2_m[None]])  # the curve's samples, then q2
        if not bool(np.all(np.asarray(in_region(pts), bool))):
            return None
        if near.shape[0] and bool(np.any(_chord_gaps(pts, near) < -tol)):
            return None
        return new, smp

    repairs: dict[int, CornerRepair] = {}
    found: dict[int, tuple] = {}

    def fix(i, a0, b0, cause) -> bool:
        """Shrink corner i from (a0, b0); False if no candidate down to min_size_m is clear."""
        c = corners[i]
        u, v = legs(i)
        tri = np.array([c.q1_m - a0 * u, c.q1_m, c.q1_m + b0 * v])
        near = obs[_near_boxes(obs, tri.min(0)[None], tri.max(0)[None], tol)[0]]
        t_floor = min(1.0, min_size_m / max(a0, b0))
        # A solved corner was found unclear on its own samples; one without a curve
        # starts by trying the unconstrained optimum as it is.
        best = None if math.isfinite(c.kappa_max_1_m) else candidate(i, u, v, a0, b0, near, 1.0)
        t_best = 1.0
        if best is None:
            lo, hi = 0.0, 1.0  # hi: not clear; lo: clear (0: the primitive corner)
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid <= t_floor:
                    got = candidate(i, u, v, a0, b0, near, t_floor)
                    if got is not None:
                        best, t_best = got, t_floor
                    break
                got = candidate(i, u, v, a0, b0, near, mid)
                if got is not None:
                    best, t_best, lo = got, mid, mid
                else:
                    hi = mid
                if best is not None and hi - lo <= scale_rtol * hi:
                    break
        if best is None:
            return False
        new, smp = best
        corners[i] = new
        found[i] = (smp, a0, b0)
        repairs[i] = CornerRepair(
            corner_index=i,
            node_m=(float(c.q1_m[0]), float(c.q1_m[1])),
            scale=float(t_best),
            kappa_before_1_m=float(c.kappa_max_1_m),
            kappa_after_1_m=float(new.kappa_max_1_m),
            cause=cause,
        )
        return True

    # 1. Corners no curve was found for start from the unconstrained optimum.
    if path.status is not PlanStatus.OK:
        for i, c in enumerate(corners):
            if math.isfinite(c.kappa_max_1_m):
                continue
            if math.degrees(c.theta_rad) > _REVERSAL_DEG:
                return RepairedPath(path, None, ())
            _, a0, b0 = bezier.minimise_max_curvature(c.alpha_bound_m, c.beta_bound_m, c.theta_rad)
            if not fix(i, float(a0), float(b0), "the smoothing constraints (no curve fitted)"):
                return RepairedPath(path, None, ())
    current = _with_repairs(path, corners, repairs, found, spacing) if repairs else path
    samples = sample_path(current, spacing_m=spacing)
    # 2. Curves whose samples are not clear.
    before = len(repairs)
    for i, cause in sorted(
        _unclear_curves(current, samples, in_region, obs, tol, boundary).items()
    ):
        if i in repairs:
            continue  # judged on its own samples already
        c = corners[i]
        fix(i, c.alpha_m, c.beta_m, cause)  # False: left as it is; the verification refuses
    if len(repairs) > before:
        current = _with_repairs(path, corners, repairs, found, spacing)
        samples = sample_path(current, spacing_m=spacing)
    return RepairedPath(current, samples, tuple(repairs[i] for i in sorted(repairs)))


def _with_repairs(path: SmoothPath, corners, repairs, found, spacing) -> SmoothPath:
    """``path`` with the repaired corners, memoised under keys of their own."""
    memo: dict = {}
    keys, entries = path._memo.get("keys"), path._memo.get("entries")
    if keys is not None and entries is not None and len(keys) == len(corners):
        keys, entries = list(keys), dict(entries)  # the unrepaired entries stay valid
        for i in repairs:
            smp, a0, b0 = found[i]
            keys[i] = (keys[i], "repaired", float(a0), float(b0), repairs[i].scale)
            entries[keys[i]] = [corners[i], {spacing: smp}]
        memo = {"context": path._memo["context"], "keys": tuple(keys), "entries": entries}
    return SmoothPath(
        status=PlanStatus.OK, reason=None, nodes_m=path.nodes_m, corners=tuple(corners), _memo=memo
    )
