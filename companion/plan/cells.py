"""Route decomposition into straight and corner cells (paper Sec. 2.1).

Waypoints w_1..w_N (0-based here: ``w[0]..w[N-1]``) and half widths h_i make the
segments G_i (the centre line w_i w_(i+1) inflated by h_i, a stadium); the
in-bounds area S is their union. S is cut into 2N-3 cells:

* cell ``k = 2 i`` (paper S_(2i+1)) is the straight cell of leg i, between its
  barricades c_i and d_i;
* cell ``k = 2 i + 1`` (paper S_(2i+2)) is the corner cell around waypoint
  ``w[i + 1]``, between d_i and c_(i+1).

Barricades. Each end of a barricade lies on a side line of its leg (the inside
or outside boundary a_i b_i of G_i) and inside no other segment. The straight
cell is the quadrilateral c_l c_r d_r d_l; its area is the corridor width times
the mean length of its two sides, so the largest one takes each end
independently at the first point of its side line outside every other segment
(c) and the last such point (d). These are found in closed form (a line against
a stadium). Where the inside boundaries of two consecutive legs cross, the two
barricade ends meet there: that point is the pivot, and every cutting edge of
that corner cell starts at it (paper Fig. 5c).

Cells from the boundary of S. Every barricade end is a point of the boundary
ring of S, so each cell is the polygon formed by the ring between its two
barricades on the right, the second barricade, the ring back on the left and
the first barricade. The cells therefore share S's own vertices: their union
is S and their overlaps have zero area by construction (checked on every
call). The start and end caps belong to the first and last straight cells.

Cutting edges and the (k, tau, zeta) parametrisation. ``edge(k, tau)`` gives
e_l(tau), e_r(tau) on the cell's left and right outer boundary:

* straight cell: linear interpolation from c to d on each side;
* corner cell: an angle sweep about the corner waypoint (the ray at heading
  theta_0 + tau (theta_1 - theta_0) meets that side of the boundary); a side
  that is a single point (the pivot) stays there for all tau. Where a side is
  not seen monotonically from the waypoint (only for odd, very short legs) the
  sweep falls back to the arc length along that side; the paper does not cover
  that case.

``point(k, tau, zeta) = e_l(tau) + zeta (e_r(tau) - e_l(tau))`` and
``locate(xy)`` inverts it for any point of S. Points in the end caps (outside
the swept part of the first and last cells) locate to tau = 0 or tau = 1 with
zeta clipped to [0, 1].

Where a side of a corner cell has a concave corner in its middle (end caps
of two legs crossing, only with short legs between legs of very different
widths), straight edges that end just before it can cut across that corner by
its depth (about a centimetre in the worst case found) and cross each other,
so (tau, zeta) is not unique there (``locate`` returns one that gives the
point back); gates outside S are dropped by the stages.

Legs that are very short for their width can have a side line wholly inside
the neighbouring corridors. The barricade ends on that side then collapse to
one point of the boundary of S (the point of the ring between the neighbouring
barricade ends nearest to the side line's middle), making the straight cell a
triangle or, with both sides collapsed, a zero-area cell.

Indices in this module are 0-based; human-readable reasons number legs and
waypoints from 1.
"""

from __future__ import annotations

import bisect
import dataclasses
import enum

import numpy as np
import shapely
import shapely.geometry.polygon

from companion.plan.route import stadium
from companion.plan.types import PlanStatus, Route, frozen_array

__all__ = ["CellKind", "Cell", "RouteCells", "decompose_route", "reflex_vertices"]

_EDGE_SLACK_M = 0.02  # how far a corner's cutting edges may stray out of it, m
# zeta of the points checked on each edge: straying happens next to the sides.
_Z_SIDES = np.array([0.002, 0.01, 0.03, 0.1, 0.5, 0.9, 0.97, 0.99, 0.998])
_ROOT_ITERS = 80  # cap; regula falsi (Illinois) converges in ~10


class CellKind(enum.StrEnum):
    STRAIGHT = "straight"
    CORNER = "corner"


class _Mode(enum.IntEnum):
    POINT = 0
    LINE = 1
    ANGLE = 2
    ARCLEN = 3


@dataclasses.dataclass(frozen=True, eq=False)
class _Side:
    """One outer boundary of a cell, parametrised by tau in [0, 1]."""

    mode: _Mode
    vertices: np.ndarray  # (P, 2) in tau order
    centre: np.ndarray  # (2,) corner waypoint (angle mode)
    knots: np.ndarray  # (P,) angle (ANGLE) or arc length (ARCLEN) of each vertex

    def at(self, tau: np.ndarray) -> np.ndarray:
        tau = np.asarray(tau, float)
        v = self.vertices
        if self.mode is _Mode.POINT:
            return np.broadcast_to(v[0], tau.shape + (2,)).copy()
        if self.mode is _Mode.LINE:
            return v[0] + tau[..., None] * (v[-1] - v[0])
        if self.mode is _Mode.ARCLEN:
            s = tau * self.knots[-1]
            return np.stack(
                [np.interp(s, self.knots, v[:, 0]), np.interp(s, self.knots, v[:, 1])], axis=-1
            )
        # Angle sweep about the corner waypoint: the ray at phi meets the polyline.
        g = self._angle_tables()
        ph = self.knots
        phi = ph[0] + tau * g["dphi"]
        j = np.clip(np.searchsorted(g["key"], g["sgn"] * phi, side="right") - 1, 0, len(ph) - 2)
        c, s = np.cos(phi), np.sin(phi)
        dx, dy = g["dx"][j], g["dy"][j]
        num = c * g["rely"][j] - s * g["relx"][j]
        den = dx * s - dy * c
        # den ~ 0 only for a segment along the ray: fall back to angle interpolation.
        span = g["span"][j]
        lin = np.where(np.abs(span) > 0, (phi - ph[j]) / np.where(span == 0, 1.0, span), 0.0)
        ok = np.abs(den) > 1e-12 * (1.0 + g["seg"][j])
        mu = np.where(ok, num / np.where(ok, den, 1.0), lin)
        mu = np.clip(mu, 0.0, 1.0)
        return np.stack([g["vx"][j] + mu * dx, g["vy"][j] + mu * dy], axis=-1)

    def vertex_taus(self) -> np.ndarray:
        """tau of each vertex of this side (the edges that end on a vertex)."""
        k = self.knots
        if self.mode is _Mode.POINT:
            return np.zeros(0)
        if self.mode is _Mode.LINE:
            return np.array([0.0, 1.0])
        if self.mode is _Mode.ARCLEN:
            return np.clip(k / k[-1], 0.0, 1.0)
        return np.clip((k - k[0]) / (k[-1] - k[0]), 0.0, 1.0)

    def _angle_tables(self) -> dict:
        """Per-vertex and per-segment terms of the angle sweep (computed once)."""
        g = self.__dict__.get("_tables")
        if g is None:
            v, ph = self.vertices, self.knots
            sgn = 1.0 if ph[-1] >= ph[0] else -1.0
            d = v[1:] - v[:-1]
            rel = v - self.centre
            g = {
                "sgn": sgn,
                "key": sgn * ph,
                "dphi": ph[-1] - ph[0],
                "vx": v[:, 0].copy(),
                "vy": v[:, 1].copy(),
                "dx": np.append(d[:, 0], 0.0),
                "dy": np.append(d[:, 1], 0.0),
                "relx": rel[:, 0].copy(),
                "rely": rel[:, 1].copy(),
                "span": np.append(ph[1:] - ph[:-1], 0.0),
                "seg": np.append(np.hypot(d[:, 0], d[:, 1]), 0.0),
            }
            object.__setattr__(self, "_tables", g)
        return g


@dataclasses.dataclass(frozen=True, eq=False)
class Cell:
    """One route cell.

    Attributes
    ----------
    index : int
        k, 0-based position along the route (even: straight, odd: corner).
    kind : CellKind
    leg : int
        Straight cell: its leg i. Corner cell: the leg arriving at the corner.
    waypoint : int or None
        Corner cell: index of its corner waypoint ``i + 1``; None for straight cells.
    polygon : shapely.Polygon
        The cell (vertices of S's boundary plus the two barricades).
    left_m, right_m : (P, 2) arrays
        Left and right outer boundary in tau order (from the first barricade to
        the second), m. A single row is a point (pivot or collapsed side).
    pivot_m : (2,) array or None
        Pivot point of a corner cell (all its cutting edges start there).
    area_m2 : float
    """

    index: int
    kind: CellKind
    leg: int
    waypoint: int | None
    polygon: shapely.Polygon
    left_m: np.ndarray
    right_m: np.ndarray
    pivot_m: np.ndarray | None
    area_m2: float
    _left: _Side = dataclasses.field(repr=False)
    _right: _Side = dataclasses.field(repr=False)

    def edge(self, tau) -> tuple[np.ndarray, np.ndarray]:
        """Cutting edge end points (e_l(tau), e_r(tau)), each shaped ``tau.shape + (2,)``."""
        tau = np.asarray(tau, float)
        return self._left.at(tau), self._right.at(tau)


@dataclasses.dataclass(frozen=True, eq=False)
class RouteCells:
    """The decomposition of S into 2N-3 cells, with its (k, tau, zeta) parametrisation.

    Attributes
    ----------
    status, reason : PlanStatus, str or None
        ``INFEASIBLE`` when a geometric case defeats the decomposition (the
        other fields are then empty).
    route : Route
        The (already shrunk) route that was decomposed.
    segments : tuple of shapely.Polygon
        G_i, one stadium per leg.
    region : shapely.Polygon
        S, the union of the segments (a polygon without holes).
    cells : tuple of Cell
        The 2N-3 cells in route order.
    barricades_m : (N-1, 2, 2, 2) array
        ``[i, 0]`` = c_i and ``[i, 1]`` = d_i of leg i, each as (left, right) end
        points. c_0 and d_(N-2) are the side-line ends at the start and goal
        (the caps behind them belong to the first and last cells).
    pivots_m : (N-2, 2) array
        Pivot point of each corner (row i is the corner at waypoint i + 1);
        NaN where the corner has none.
    boundary_m : (V, 2) array
        Vertices of the boundary ring of S, counter-clockwise, not closed,
        starting at the start cap behind ``w[0]``.
    reflex_m : (R, 2) array
        The boundary vertices where S is concave (pivots and other inward
        corners): the only points of the boundary that can poke into a
        triangle whose sides from its apex lie in S.
    cell_bounds_m : (2N-3, 4) array
        Bounding box (x0, y0, x1, y1) of each cell, m (slightly grown).
    inradius_m : float
        An upper bound of the distance from any point of S to its boundary
        (radius of the largest inscribed circle plus its tolerance), m.
    """

    status: PlanStatus
    reason: str | None
    route: Route | None
    segments: tuple[shapely.Polygon, ...] = ()
    region: shapely.Polygon | None = None
    cells: tuple[Cell, ...] = ()
    barricades_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2, 2, 2)))
    pivots_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    boundary_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    reflex_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    cell_bounds_m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 4)))
    inradius_m: float = float("nan")
    # Memo of gate layouts (companion.plan.stages): a pure function of the cells
    # and the gate settings, kept here so that replans on the same cells reuse it.
    _gate_cache: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    @property
    def n_cells(self) -> int:
        return len(self.cells)

    def _cell(self, k: int) -> Cell:
        k = int(k)
        if not 0 <= k < len(self.cells):
            raise IndexError(f"cell index {k} out of range 0..{len(self.cells) - 1}")
        return self.cells[k]

    def edge(self, k, tau) -> tuple[np.ndarray, np.ndarray]:
        """Cutting edge of cell k at longitudinal ratio tau: (e_l, e_r), m.

        ``k`` is an int or an integer array broadcast against ``tau``; the
        results have shape ``broadcast.shape + (2,)``.
        """
        tau = np.asarray(tau, float)
        if np.ndim(k) == 0:
            return self._cell(k).edge(tau)
        kk, tt = np.broadcast_arrays(np.asarray(k, int), tau)
        el = np.empty(tt.shape + (2,))
        er = np.empty(tt.shape + (2,))
        for kv in np.unique(kk):
            m = kk == kv
            el[m], er[m] = self._cell(kv).edge(tt[m])
        return el, er

    def point(self, k, tau, zeta) -> np.ndarray:
        """r = e_l(tau) + zeta (e_r(tau) - e_l(tau)), shaped ``broadcast.shape + (2,)``."""
        k_, tau_, zeta_ = np.broadcast_arrays(np.asarray(k), np.asarray(tau, float), zeta)
        zeta_ = np.asarray(zeta_, float)
        el, er = self.edge(k_ if k_.ndim else int(k_), tau_)
        return el + zeta_[..., None] * (er - el)

    def locate(self, xy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Invert :meth:`point`: the cell index k and the ratios (tau, zeta) of points of S.

        Parameters
        ----------
        xy : (..., 2) array_like
            Points, m.

        Returns
        -------
        k : int array
            Cell index, -1 for a point outside S.
        tau, zeta : float arrays
            Longitudinal and lateral ratios in [0, 1] (NaN outside S).
        """
        xy = np.asarray(xy, float)
        shape = xy.shape[:-1]
        pts = xy.reshape(-1, 2)
        n = pts.shape[0]
        k = np.full(n, -1, dtype=int)
        if n and self.cells:
            # Bounding boxes first (cells without area never own a point: a point
            # on a shared barricade goes to a cell with area).
            b = self.cell_bounds_m
            cand = (
                (pts[:, None, 0] >= b[None, :, 0])
                & (pts[:, None, 0] <= b[None, :, 2])
                & (pts[:, None, 1] >= b[None, :, 1])
                & (pts[:, None, 1] <= b[None, :, 3])
            )
            todo = np.ones(n, dtype=bool)
            for j in np.flatnonzero(np.any(cand, axis=0)):
                c = self.cells[j]
                idx = np.flatnonzero(cand[:, j] & todo)
                if idx.size == 0 or c.area_m2 <= 0:
                    continue
                hit = shapely.intersects_xy(c.polygon, pts[idx, 0], pts[idx, 1])
                k[idx[hit]] = j
                todo[idx[hit]] = False
            # Rounding can leave a point of S's boundary 1e-16 m outside every
            # cell: within the tolerance it belongs to the nearest one.
            if np.any(todo & np.any(cand, axis=1)):
                tol = 1e-9 * (1.0 + float(np.nanmax(np.abs(self.cell_bounds_m))))
                rest = np.flatnonzero(todo & np.any(cand, axis=1))
                best = np.full(rest.size, np.inf)
                for j in np.flatnonzero(np.any(cand[rest], axis=0)):
                    if self.cells[j].area_m2 <= 0:
                        continue
                    d = shapely.distance(self.cells[j].polygon, shapely.points(pts[rest]))
                    closer = (d <= tol) & (d < best)
                    k[rest[closer]] = j
                    best[closer] = d[closer]
        tau = np.full(n, np.nan)
        zeta = np.full(n, np.nan)
        for j in np.unique(k[k >= 0]):
            m = k == j
            tau[m], zeta[m] = _invert(self.cells[j], pts[m])
        return k.reshape(shape), tau.reshape(shape), zeta.reshape(shape)


def _invert(cell: Cell, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(tau, zeta) of points of one cell: the root in tau of the side of the edge.

    f(tau) = cross(e_r - e_l, p - e_l) is positive while the point is ahead of
    edge tau and falls through zero once: solved by regula falsi with the
    Illinois modification (bracketed, so never worse than bisection, and
    superlinear). Points behind edge 0 or beyond edge 1 (the end caps) clip to
    tau = 0 or 1. Every answer for a point on an edge gives the point back: where
    the sign is not decided (edges along one line) it is an edge at a side's vertex.
    """

    n = p.shape[0]
    lo, hi = np.zeros(n), np.ones(n)
    flo, fhi = _side(cell, p, lo), _side(cell, p, hi)
    tau = np.where(flo <= 0, 0.0, np.where(fhi >= 0, 1.0, np.nan))
    act = np.isnan(tau)
    side = np.zeros(n)
    prev = np.full(n, np.nan)
    for _ in range(_ROOT_ITERS):
        if not np.any(act):
            break
        i = np.flatnonzero(act)
        a, b, fa, fb = lo[i], hi[i], flo[i], fhi[i]
        den = fb - fa
        t = (a * fb - b * fa) / np.where(den != 0, den, 1.0)  # secant root
        # A secant root on an end of the bracket is the root (to 1e-13).
        at_end = (np.abs(t - a) <= 1e-13) | (np.abs(t - b) <= 1e-13)
        if np.any(at_end):
            tau[i[at_end]] = np.clip(t[at_end], 0.0, 1.0)
            act[i[at_end]] = False
            keep = ~at_end
            i, a, b, fa, fb, t = i[keep], a[keep], b[keep], fa[keep], fb[keep], t[keep]
            if i.size == 0:
                continue
        t = np.where((t > a) & (t < b), t, 0.5 * (a + b))
        ft = _side(cell, p[i], t)
        ahead = ft > 0
        # Illinois: halve the value kept at an end that stays twice in a row.
        lo[i] = np.where(ahead, t, a)
        flo[i] = np.where(ahead, ft, np.where(side[i] == -1, 0.5 * fa, fa))
        hi[i] = np.where(ahead, b, t)
        fhi[i] = np.where(ahead, np.where(side[i] == 1, 0.5 * fb, fb), ft)
        side[i] = np.where(ahead, 1, -1)
        done = (hi[i] - lo[i] < 1e-14) | (ft == 0) | (np.abs(t - prev[i]) <= 1e-13)
        prev[i] = t
        tau[i[done]] = t[done]
        act[i[done]] = False
    left = np.isnan(tau)
    tau[left] = 0.5 * (lo[left] + hi[left])
    zeta, res = _zeta_residual(cell, p, tau)
    # The sign test sees the edge's whole line. Where edges fan out, the line of
    # one edge can pass through another part of the cell and give a root with
    # the point off the edge itself: re-solve those on a grid of tau.
    # Per point (not per batch), so a point locates the same whatever it is batched with.
    tol = 1e-7 * (1.0 + np.max(np.abs(p), axis=1))
    bad = np.flatnonzero((res > tol) | (zeta < -1e-9) | (zeta > 1 + 1e-9))
    if bad.size:
        tau[bad] = _scan(cell, p[bad], tau[bad])
        zeta[bad], res[bad] = _zeta_residual(cell, p[bad], tau[bad])
        # Where consecutive edges lie along one line (a pivot on, or in line with,
        # a straight stretch of the far side), the side of the edge is rounding
        # noise over a range of tau and the scan can stop on an edge that ends
        # short of the point. Such a point lies on the edge that ends on the far
        # vertex of the stretch: take the edge at a side's vertex that holds it.
        miss = bad[(res[bad] > tol[bad]) | (zeta[bad] < -1e-9) | (zeta[bad] > 1 + 1e-9)]
        if miss.size:
            tau[miss], zeta[miss] = _on_vertex_edge(cell, p[miss], tau[miss], zeta[miss], tol[miss])
    return tau, np.clip(zeta, 0.0, 1.0)


def _on_vertex_edge(cell: Cell, p: np.ndarray, tau: np.ndarray, zeta: np.ndarray, tol: np.ndarray):
    """(tau, zeta) of the edge ending on a side's vertex (or edge 0 or 1) that holds each
    point within ``tol``; points on none of them keep ``tau`` and ``zeta``."""
    grid = np.unique(
        np.concatenate([[0.0, 1.0], cell._left.vertex_taus(), cell._right.vertex_taus()])
    )
    el, er = cell.edge(grid)  # (G, 2)
    d = er - el
    den = np.sum(d * d, axis=1)
    r = p[:, None, :] - el[None]  # (n, G, 2)
    ok = den > 1e-24
    z = np.where(ok, np.sum(r * d, axis=2) / np.where(ok, den, 1.0), 0.0)  # (n, G)
    zc = np.clip(z, 0.0, 1.0)
    dist = np.hypot(*np.moveaxis(r - zc[..., None] * d, -1, 0))
    j = np.argmin(dist, axis=1)
    rows = np.arange(p.shape[0])
    hit = dist[rows, j] <= tol
    tau = np.where(hit, grid[j], tau)
    zeta = np.where(hit, zc[rows, j], zeta)
    return tau, zeta


def _zeta_residual(cell: Cell, p: np.ndarray, tau: np.ndarray):
    """Unclipped zeta of the foot of each point on its edge, and the distance to the edge line."""
    el, er = cell.edge(tau)
    d = er - el
    den = np.sum(d * d, axis=1)
    ok = den > 1e-24
    zeta = np.where(ok, np.sum((p - el) * d, axis=1) / np.where(ok, den, 1.0), 0.5)
    foot = el + zeta[:, None] * d
    return zeta, np.hypot(*(p - foot).T)


def _scan(cell: Cell, p: np.ndarray, fallback: np.ndarray, n: int = 513) -> np.ndarray:
    """tau of points by a scan: the sign change whose crossing lies on the edge segment.

    Points on no edge (the end caps) keep ``fallback`` clipped to the nearer end.
    """
    grid = np.linspace(0.0, 1.0, n)
    el, er = cell.edge(grid)  # (n, 2)
    d = er - el
    out = np.empty(p.shape[0])
    for m, x in enumerate(p):
        r = x - el
        f = d[:, 0] * r[:, 1] - d[:, 1] * r[:, 0]
        den = np.sum(d * d, axis=1)
        z = np.where(den > 1e-24, np.sum(r * d, axis=1) / np.where(den > 1e-24, den, 1.0), 0.5)
        j = np.flatnonzero((f[:-1] >= 0) & (f[1:] <= 0))
        # Crossing on the segment: zeta there (linear between the grid edges) in [0, 1].
        w = f[j] / np.where(f[j] - f[j + 1] != 0, f[j] - f[j + 1], 1.0)
        zc = z[j] + w * (z[j + 1] - z[j])
        j = j[(zc >= -1e-6) & (zc <= 1 + 1e-6)]
        if j.size == 0:
            out[m] = 0.0 if abs(f[0]) <= abs(f[-1]) else 1.0
            continue
        a, b = grid[j[0]], grid[j[0] + 1]
        for _ in range(60):
            c = 0.5 * (a + b)
            el_c, er_c = cell.edge(np.array([c]))
            dc, rc = er_c[0] - el_c[0], x - el_c[0]
            if dc[0] * rc[1] - dc[1] * rc[0] > 0:
                a = c
            else:
                b = c
        out[m] = 0.5 * (a + b)
    return out


def _side(cell: Cell, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """cross(e_r - e_l, p - e_l) at tau t: positive while p is ahead of the edge."""
    el, er = cell.edge(t)
    d = er - el
    r = p - el
    return d[:, 0] * r[:, 1] - d[:, 1] * r[:, 0]


# --------------------------------------------------------------------------- geometry helpers


def _merge_spans(spans: list[tuple[float, float]], tol: float) -> list[tuple[float, float]]:
    """Union of closed intervals (lo, hi) given as Python floats (touching within ``tol``
    merge)."""
    out: list[list[float]] = []
    for lo, hi in sorted(spans, key=lambda x: x[0]):
        if out and lo <= out[-1][1] + tol:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [(x, y) for x, y in out]


class _Ring:
    """The boundary ring of S as a closed polyline with arc length."""

    def __init__(self, region: shapely.Polygon, start_xy: np.ndarray):
        ccw = shapely.geometry.polygon.orient(region, sign=1.0)
        v = np.asarray(ccw.exterior.coords, float)[:-1]
        j0 = int(np.argmin(np.sum((v - start_xy) ** 2, axis=1)))
        v = np.roll(v, -j0, axis=0)
        self.vertices = v
        self.closed = np.vstack([v, v[:1]])
        seg = np.diff(self.closed, axis=0)
        self.seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.sigma = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.total = float(self.sigma[-1])
        self._sigma_list = self.sigma.tolist()  # for bisect on scalars (piece, _point)
        self._seg_list = self.seg_len.tolist()

    def project(self, p: np.ndarray, lo: float = 0.0, hi: float | None = None) -> float:
        """Arc length of the ring point nearest to ``p`` within [lo, hi]."""
        hi = self.total if hi is None else hi
        a, b = self.closed[:-1], self.closed[1:]
        d = b - a
        den = np.maximum(np.sum(d * d, axis=1), 1e-300)
        t = np.clip(np.sum((p - a) * d, axis=1) / den, 0.0, 1.0)
        s = self.sigma[:-1] + t * self.seg_len
        s = np.clip(s, lo, hi)
        q = self.at(s)
        dist = np.sum((q - p) ** 2, axis=1)
        return float(s[int(np.argmin(dist))])

    def at(self, s) -> np.ndarray:
        s = np.asarray(s, float)
        return np.stack(
            [
                np.interp(s, self.sigma, self.closed[:, 0]),
                np.interp(s, self.sigma, self.closed[:, 1]),
            ],
            axis=-1,
        )

    def _point(self, s: float) -> tuple[np.ndarray, int, int]:
        """Ring point at arc length s, with the index range of vertices strictly after it."""
        sig = self._sigma_list
        j = min(max(bisect.bisect_right(sig, s) - 1, 0), len(self._seg_list) - 1)
        sl = self._seg_list[j]
        f = (s - sig[j]) / sl if sl > 0 else 0.0
        if f <= 0.0:
            return self.closed[j].copy(), j, 0.0
        if f >= 1.0 - 1e-15:
            return self.closed[j + 1].copy(), j, 1.0  # exactly the vertex (the ring closes)
        return self.closed[j] + f * (self.closed[j + 1] - self.closed[j]), j, f

    def piece(self, s0: float, s1: float) -> np.ndarray:
        """Polyline of the ring from arc length s0 to s1 (s0 <= s1 <= total)."""
        p0, j0, f0 = self._point(s0)
        p1, j1, f1 = self._point(s1)
        mid = self.closed[j0 + 1 : j1 + 1]
        pts = np.concatenate([p0[None], mid, p1[None]])
        # Drop repeated points (an end on a vertex).
        dp = np.abs(pts[1:] - pts[:-1])
        keep = np.concatenate([[True], dp[:, 0] + dp[:, 1] > 1e-12])
        return pts[keep]


def reflex_vertices(ring_ccw: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Vertices of a counter-clockwise ring (not closed) where the polygon is concave."""
    v = np.asarray(ring_ccw, float)
    if v.shape[0] < 3:
        return np.zeros((0, 2))
    a = v - np.roll(v, 1, axis=0)
    b = np.roll(v, -1, axis=0) - v
    cr = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    scale = np.hypot(a[:, 0], a[:, 1]) * np.hypot(b[:, 0], b[:, 1])
    return v[cr < -tol * np.maximum(scale, 1e-300)]


def _polyline_length(p: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T))) if len(p) > 1 else 0.0


def _make_corner_side(piece: np.ndarray, centre: np.ndarray, tol: float) -> _Side:
    if len(piece) < 2 or _polyline_length(piece) <= tol:
        p = piece.mean(axis=0, keepdims=True) if len(piece) else centre[None]
        return _Side(_Mode.POINT, frozen_array(p[:1]), frozen_array(centre), frozen_array([0.0]))
    rel = piece - centre
    raw = np.arctan2(rel[:, 1], rel[:, 0])
    dphi = np.mod(np.diff(raw) + np.pi, 2 * np.pi) - np.pi
    phi = np.concatenate([raw[:1], raw[0] + np.cumsum(dphi)])
    mono = (np.all(dphi > 1e-12) or np.all(dphi < -1e-12)) and abs(phi[-1] - phi[0]) < 2 * np.pi
    if mono:
        return _Side(_Mode.ANGLE, frozen_array(piece), frozen_array(centre), frozen_array(phi))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(piece, axis=0).T))])
    return _Side(_Mode.ARCLEN, frozen_array(piece), frozen_array(centre), frozen_array(s))


def _make_line_side(a: np.ndarray, b: np.ndarray, tol: float) -> _Side:
    if np.hypot(*(b - a)) <= tol:
        return _Side(_Mode.POINT, frozen_array(a[None]), frozen_array(a), frozen_array([0.0]))
    return _Side(_Mode.LINE, frozen_array(np.vstack([a, b])), frozen_array(a), frozen_array([0, 1]))


def _infeasible(route: Route | None, reason: str) -> RouteCells:
    return RouteCells(status=PlanStatus.INFEASIBLE, reason=reason, route=route)


# --------------------------------------------------------------------------- decomposition


def decompose_route(route: Route) -> RouteCells:
    """Decompose the in-bounds area of a (shrunk) route into 2N-3 cells.

    Parameters
    ----------
    route : Route
        Waypoints and full widths, after :func:`companion.plan.route.prepare_route`
        (distinct consecutive waypoints, positive widths).

    Returns
    -------
    RouteCells
        ``OK`` with the cells, barricades, pivots and parametrisation, or
        ``INFEASIBLE`` with a reason when the geometry defeats the
        decomposition (S with a hole, a leg's side line covered in its middle
        by another corridor, barricades out of order).
    """
    w = np.asarray(route.waypoints_m, float)
    h = 0.5 * np.asarray(route.widths_m, float)
    n = w.shape[0]
    if n < 2 or h.shape[0] != n - 1:
        return _infeasible(route, "the route needs at least two waypoints and one width per leg")
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(h)) and np.all(h > 0)):
        return _infeasible(route, "the route has a non-finite coordinate or a non-positive width")
    d = np.diff(w, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    if np.any(length <= 0):
        i = int(np.flatnonzero(length <= 0)[0])
        return _infeasible(route, f"waypoints {i + 1} and {i + 2} coincide; merge them first")
    u = d / length[:, None]
    nl = np.stack([-u[:, 1], u[:, 0]], axis=1)  # left normal
    scale = float(np.max(np.abs(w)) + np.max(h) + 1.0)
    tol = 1e-9 * scale

    segments = tuple(stadium(w[i], w[i + 1], h[i]) for i in range(n - 1))
    region = shapely.union_all(segments)
    if not isinstance(region, shapely.Polygon):
        return _infeasible(route, "the corridor falls apart into separate pieces")
    if len(region.interiors):
        return _infeasible(
            route,
            "the corridor encloses a hole (the route loops back onto itself); "
            "split the mission or move the waypoints",
        )
    region = shapely.geometry.polygon.orient(region, sign=1.0)
    ring = _Ring(region, w[0] - h[0] * u[0])

    # Free part of each side line (not inside any other segment): exactly where
    # the boundary ring of S runs along that line. All lines at once: the ring
    # edges whose both ends lie on line (leg i, side).
    free = np.full((n - 1, 2, 2), np.nan)  # [leg, side(0=left,1=right), (s_c, s_d)]
    free_sig = np.full((n - 1, 2, 2), np.nan)  # ring arc length of those ends
    ra, rb = ring.closed[:-1], ring.closed[1:]
    line_tol = 1e-9 * scale
    sgn2 = np.array([1.0, -1.0])  # left, right
    start = w[:-1, None, :] + sgn2[None, :, None] * h[:, None, None] * nl[:, None, :]  # (N-1,2,2)
    off = np.einsum("isk,ik->is", start, nl)  # offset of each line along its normal
    # (E+1, N-1, 2): is ring vertex e on line (leg, side)? An edge lies on the line
    # when both of its ends do.
    on_line = np.abs((ring.closed @ nl.T)[:, :, None] - off[None]) <= line_tol
    on_e, on_i, on_s = np.nonzero(on_line[:-1] & on_line[1:])
    base = np.einsum("isk,ik->is", start, u)
    sa = np.einsum("ek,ek->e", ra[on_e], u[on_i]) - base[on_i, on_s]
    sb = np.einsum("ek,ek->e", rb[on_e], u[on_i]) - base[on_i, on_s]
    lo_all = np.clip(np.minimum(sa, sb), 0.0, length[on_i])
    hi_all = np.clip(np.maximum(sa, sb), 0.0, length[on_i])
    groups: dict[tuple[int, int], list[int]] = {}
    for j, key in enumerate(zip(on_i.tolist(), on_s.tolist(), strict=True)):
        groups.setdefault(key, []).append(j)
    lo_list, hi_list = lo_all.tolist(), hi_all.tolist()
    for i in range(n - 1):
        for side in (0, 1):
            a = start[i, side]
            # the ring edges on this line that have length, and the union of their spans
            js = [j for j in groups.get((i, side), ()) if hi_list[j] - lo_list[j] > tol]
            pieces = _merge_spans([(lo_list[j], hi_list[j]) for j in js], tol)
            if len(pieces) > 1:
                gap = 0.5 * (pieces[0][1] + pieces[1][0])
                q = shapely.Point(a + gap * u[i])
                cover = [j for j in range(n - 1) if j != i and segments[j].covers(q)]
                edge = ("left", "right")[side]
                if cover and abs(cover[0] - i) == 1:
                    j = cover[0]
                    m = max(i, j)  # the waypoint the two legs share
                    turn = np.degrees(
                        np.arctan2(u[m - 1, 0] * u[m, 1] - u[m - 1, 1] * u[m, 0], u[m - 1] @ u[m])
                    )
                    reason = (
                        f"at waypoint {m + 1} the route turns back by {abs(turn):.0f} deg and the "
                        f"corridor of leg {j + 1} ({2 * h[j]:.3g} m usable width) lies across the "
                        f"{edge} edge of leg {i + 1} ({2 * h[i]:.3g} m): the in-bounds area folds "
                        "onto itself and cannot be cut into cells; make the turn less sharp or "
                        "the two widths closer"
                    )
                else:
                    who = f"the corridor of leg {cover[0] + 1}" if cover else "another corridor"
                    reason = (
                        f"{who} lies across the {edge} edge of leg {i + 1} (waypoint {i + 1} to "
                        f"{i + 2}) away from its ends: the in-bounds area folds onto itself and "
                        "cannot be cut into cells"
                    )
                return _infeasible(route, reason)
            if pieces:
                free[i, side] = pieces[0]
                # Arc length of the two ends from the ring edges they lie on.
                for e, sv in ((0, pieces[0][0]), (1, pieces[0][1])):
                    ends = lo_list if e == 0 else hi_list
                    jj = min(js, key=lambda j, ends=ends, sv=sv: abs(ends[j] - sv))
                    ed = on_e[jj]
                    free_sig[i, side, e] = ring.sigma[ed] + np.hypot(*(a + sv * u[i] - ra[ed]))

    # Barricade ends as arc lengths on the ring. Right side: sigma grows along the
    # route; left side: sigma shrinks along the route.
    sig = np.transpose(free_sig, (0, 2, 1)).copy()  # [leg, c/d, left/right]
    for side in (0, 1):
        sgn = sgn2[side]
        # Collapsed sides: a ring point between the neighbours' barricade ends.
        prev = ring.total if side == 0 else 0.0
        for i in range(n - 1):
            if np.isfinite(sig[i, 0, side]):
                prev = sig[i, 1, side]
                continue
            nxt = next(
                (sig[j, 0, side] for j in range(i + 1, n - 1) if np.isfinite(sig[j, 0, side])),
                ring.project(w[-1] + h[-1] * u[-1]),
            )
            mid = w[i] + sgn * h[i] * nl[i] + 0.5 * length[i] * u[i]
            s0, s1 = (nxt, prev) if side == 0 else (prev, nxt)
            if s1 < s0:
                return _infeasible(
                    route,
                    f"leg {i + 1} (waypoint {i + 1} to {i + 2}) is too short for its width: "
                    "the barricades of its neighbours cross",
                )
            s = ring.project(mid, s0, s1)
            sig[i, :, side] = s
            prev = s

    # Chords in route order: start, d_0, c_1, d_1, ..., c_(N-2), end.
    s_end = ring.project(w[-1] + h[-1] * u[-1])
    chords = [(ring.total, 0.0)]
    for i in range(n - 1):
        if i > 0:
            chords.append((sig[i, 0, 0], sig[i, 0, 1]))
        if i < n - 2:
            chords.append((sig[i, 1, 0], sig[i, 1, 1]))
    chords.append((s_end, s_end))
    ch = np.array(chords)
    slack = 1e-7 * scale
    if np.any(np.diff(ch[:, 1]) < -slack) or np.any(np.diff(ch[:, 0]) > slack):
        bad = int(np.flatnonzero((np.diff(ch[:, 1]) < -slack) | (np.diff(ch[:, 0]) > slack))[0])
        m = min(max((bad + 1) // 2, 1), n - 2)  # 0-based inner waypoint nearest to cell `bad`
        turn = np.degrees(
            np.arctan2(u[m - 1, 0] * u[m, 1] - u[m - 1, 1] * u[m, 0], u[m - 1] @ u[m])
        )
        return _infeasible(
            route,
            f"at waypoint {m + 1} the route turns back by {abs(turn):.0f} deg and the corridors "
            f"of leg {m} ({2 * h[m - 1]:.3g} m usable width) and leg {m + 1} ({2 * h[m]:.3g} m) "
            "overlap beyond the corner: the in-bounds area folds onto itself and cannot be cut "
            "into cells; make the turn less sharp or the two widths closer",
        )
    ch[:, 1] = np.maximum.accumulate(ch[:, 1])
    ch[:, 0] = np.minimum.accumulate(ch[:, 0])

    bar = ring.at(sig)  # (N-1, 2, 2, 2): [leg, c/d, left/right, xy]

    cells = []
    pivots = np.full((max(n - 2, 0), 2), np.nan)
    n_cells = 2 * n - 3
    rights, lefts, polys = [], [], np.empty(n_cells, dtype=object)
    for k in range(n_cells):
        a_l, a_r = ch[k]
        b_l, b_r = ch[k + 1]
        rights.append(ring.piece(a_r, b_r))
        lefts.append(ring.piece(b_l, a_l))
    # Every cell's polygon at once (the same rings as one Polygon(verts) per cell).
    verts_all = [np.concatenate([r, lv]) for r, lv in zip(rights, lefts, strict=True)]
    sizes = np.array([v.shape[0] for v in verts_all])
    big = np.flatnonzero(sizes >= 3)
    polys[:] = [shapely.Polygon()] * n_cells
    if big.size:
        rings_ = shapely.linearrings(
            np.concatenate([verts_all[k] for k in big]),
            indices=np.repeat(np.arange(big.size), sizes[big]),
        )
        polys[big] = shapely.polygons(rings_)
    areas = np.where(shapely.is_valid(polys), shapely.area(polys), np.nan)
    shapely.prepare(polys)
    for k in range(n_cells):
        right, left_rev, poly = rights[k], lefts[k], polys[k]
        area = float(areas[k])
        if k % 2 == 0:
            i = k // 2
            kind, leg, wp = CellKind.STRAIGHT, i, None
            lside = _make_line_side(bar[i, 0, 0], bar[i, 1, 0], slack)
            rside = _make_line_side(bar[i, 0, 1], bar[i, 1, 1], slack)
            left_m = lside.vertices
            right_m = rside.vertices
            piv = None
        else:
            i = k // 2
            kind, leg, wp = CellKind.CORNER, i, i + 1
            centre = w[i + 1]
            lside = _make_corner_side(left_rev[::-1], centre, slack)
            rside = _make_corner_side(right, centre, slack)
            left_m, right_m = lside.vertices, rside.vertices
            turn = u[i, 0] * u[i + 1, 1] - u[i, 1] * u[i + 1, 0]
            inner = lside if turn > 0 else rside
            piv = None
            if turn != 0 and inner.mode is _Mode.POINT:
                piv = frozen_array(inner.vertices[0])
                pivots[i] = piv
        if not np.isfinite(area):
            return _infeasible(
                route,
                f"cell {k + 1} ({kind} {'leg ' + str(leg + 1) if wp is None else 'at waypoint ' + str(wp + 1)}) "
                "comes out self-intersecting; the corridors there overlap too much",
            )
        cells.append(
            Cell(
                index=k,
                kind=kind,
                leg=leg,
                waypoint=wp,
                polygon=poly,
                left_m=frozen_array(left_m),
                right_m=frozen_array(right_m),
                pivot_m=piv,
                area_m2=area if area > slack * scale else 0.0,
                _left=lside,
                _right=rside,
            )
        )
    # The cutting edges of a corner must stay in its cell. They can leave it
    # only where a side has a concave corner in its middle (short legs between
    # legs of very different widths): up to _EDGE_SLACK_M is tolerated (gates
    # outside S are dropped later), more means the sweep does not describe the
    # cell and the corner is refused.
    check = [c for c in cells if c.kind is CellKind.CORNER and c.area_m2 > 0]
    if check:
        m = 32
        taus = (np.arange(m) + 0.5) / m  # inside (0, 1): edges 0 and 1 are the barricades
        zs = _Z_SIDES
        pts_all = []
        for c in check:
            el, er = c.edge(taus)
            pts_all.append(
                (el[:, None, :] + zs[None, :, None] * (er - el)[:, None, :]).reshape(-1, 2)
            )
        per = pts_all[0].shape[0]
        flat = np.concatenate(pts_all)
        owner = np.repeat(np.array([c.polygon for c in check], dtype=object), per)
        out_all = ~shapely.intersects_xy(owner, flat[:, 0], flat[:, 1]).reshape(len(check), per)
        for c, pts, out in zip(check, pts_all, out_all, strict=True):
            if not np.any(out):
                continue
            # Most are a rounding error outside (edges along the boundary); only
            # points beyond the cell grown by the slack count.
            grown = c.polygon.buffer(_EDGE_SLACK_M, quad_segs=4)
            stray = pts[out][~shapely.intersects_xy(grown, pts[out][:, 0], pts[out][:, 1])]
            if stray.shape[0]:
                far = float(np.max(shapely.distance(c.polygon, shapely.points(stray))))
                return _infeasible(
                    route,
                    f"the corner at waypoint {c.waypoint + 1} cannot be cut into cutting edges "
                    f"(they would leave the corridor by {far:.2f} m): the legs around it are too "
                    "short for their different widths; merge or move the waypoints there",
                )
    total = sum(c.area_m2 for c in cells)
    if abs(total - region.area) > 1e-7 * region.area + 1e-9:
        return _infeasible(
            route,
            f"the cells cover {total:.6g} m^2 of a corridor of {region.area:.6g} m^2; "
            "the corridors of the legs overlap too much for the decomposition",
        )
    shapely.prepare(region)
    mic_tol = 1e-3 * scale
    inradius = float(shapely.maximum_inscribed_circle(region, mic_tol).length) + 2.0 * mic_tol
    return RouteCells(
        status=PlanStatus.OK,
        reason=None,
        route=route,
        segments=segments,
        region=region,
        cells=tuple(cells),
        barricades_m=frozen_array(bar),
        pivots_m=frozen_array(pivots),
        boundary_m=frozen_array(ring.vertices),
        reflex_m=frozen_array(reflex_vertices(ring.vertices)),
        cell_bounds_m=frozen_array(
            np.array([c.polygon.bounds for c in cells]).reshape(-1, 4)
            + np.array([-1, -1, 1, 1]) * 1e-9 * scale
        ),
        inradius_m=inradius,
    )
