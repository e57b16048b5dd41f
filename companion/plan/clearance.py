"""Vectorised clearance of segments and points against S and circular obstacles.

This is the inner loop of the dynamic programme: it is called on every pair of
gates of two consecutive stages. :class:`SegmentChecker` is built once per
in-bounds area S (and set of inflated obstacles) and answers, for arrays of
segments p -> q, the least distance to the boundary of S and to the obstacles.

How it stays fast and exact
---------------------------
For a segment whose end points are in S and which does not cross the boundary
of S, the nearest boundary point is either the one nearest to an end point or
a *reflex* (concave) vertex of S. Proof: let x on the boundary and y on the
segment be a closest pair with y inside the segment. If x is inside an edge,
the edge is parallel to the segment and the same distance is reached at an end
of the overlap, i.e. at an end point of the segment or at a vertex. If x is a
convex vertex, y - x points into the interior wedge at x, which is narrower than
pi, so one of the two edges at x makes an acute angle with y - x and moving
along it gets closer to y: x is not a minimum. Hence

    d(pq, boundary) = min(d(p), d(q), min over reflex vertices v of d(v, pq)),

with d(p), d(q) computed once per distinct end point (the gates of a stage)
and only the few reflex vertices of S (pivots, joints of legs of different
widths) checked per segment. Whether the segment crosses the boundary is a
sign test: the boundary edges near the segments are first filtered by which
side of the segment's line their end points lie on (one comparison per
segment and vertex), and only the few edges that straddle the line are tested
exactly. Boundary edges, reflex vertices and obstacles are restricted to the
window of the batch: its bounding box grown by ``search_radius_m``, an upper
bound of the distance from any point of S to its boundary (the radius of the
largest inscribed circle, so no nearer edge is ever missed).

Conventions
-----------
``boundary`` part: ``-inf`` when an end point lies outside S, ``0`` when the
segment crosses or touches the boundary, else the least distance, m.
``obstacle`` part: least distance from the segment to an obstacle's centre
minus its radius (negative inside), ``+inf`` without obstacles, m.
``clearance`` = min(boundary, obstacle): not positive means infeasible.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
import shapely.geometry.polygon

from companion.plan.types import Circle, frozen_array

__all__ = ["SegmentChecker"]


def obstacles_near_box(obstacles_m: np.ndarray, lo, hi, margin_m: float) -> np.ndarray:
    """Rows (x, y, r) of ``obstacles_m`` whose disc comes within ``margin_m`` of the box lo..hi."""
    o = obstacles_m
    if not o.shape[0]:
        return o
    m = (
        (o[:, 0] + o[:, 2] >= lo[0] - margin_m)
        & (o[:, 0] - o[:, 2] <= hi[0] + margin_m)
        & (o[:, 1] + o[:, 2] >= lo[1] - margin_m)
        & (o[:, 1] - o[:, 2] <= hi[1] + margin_m)
    )
    return o[m]


def ray_segment_hits(p: np.ndarray, u: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(N, E) distance along each ray ``p + t u`` (|u| = 1) to each segment it meets at
    t >= 0, m; ``inf`` where it does not (or runs parallel to it)."""
    a = edges[None, :, 0, :]  # (1, E, 2)
    e = edges[None, :, 1, :] - a
    r = a - p[:, None, :]  # (N, E, 2)
    uu = u[:, None, :]
    den = uu[..., 0] * e[..., 1] - uu[..., 1] * e[..., 0]  # u x e
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (r[..., 0] * e[..., 1] - r[..., 1] * e[..., 0]) / den  # along the ray
        q = (r[..., 0] * uu[..., 1] - r[..., 1] * uu[..., 0]) / den  # along the segment
    hit = (np.abs(den) > 1e-15) & (t >= 0.0) & (q >= 0.0) & (q <= 1.0)
    return np.where(hit, t, np.inf)


def ray_circle_roots(p: np.ndarray, u: np.ndarray, circles: np.ndarray):
    """For each ray ``p + t u`` (|u| = 1) and circle (x, y, r): the near root ``t`` of
    ``|p + t u - c| = r`` (``nan`` where the line misses it), and whether ``p`` lies in
    the circle (its boundary included); both (N, M)."""
    d = p[:, None, :] - circles[None, :, :2]  # (N, M, 2)
    b = np.einsum("nmk,nk->nm", d, u)
    c = np.einsum("nmk,nmk->nm", d, d) - circles[None, :, 2] ** 2
    with np.errstate(invalid="ignore"):
        return -b - np.sqrt(b * b - c), c <= 0.0


def _rings_ccw(region: shapely.Polygon) -> list[np.ndarray]:
    """Rings of a polygon oriented so the interior is on the left; not closed."""
    p = shapely.geometry.polygon.orient(region, sign=1.0)
    rings = [np.asarray(p.exterior.coords, float)[:-1]]
    rings += [np.asarray(r.coords, float)[:-1] for r in p.interiors]
    return rings


def _turns(v: np.ndarray) -> np.ndarray:
    """Normalised turn (sine of the turning angle) at each vertex of a ring."""
    a = v - np.roll(v, 1, axis=0)
    b = np.roll(v, -1, axis=0) - v
    cr = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    scale = np.hypot(a[:, 0], a[:, 1]) * np.hypot(b[:, 0], b[:, 1])
    return cr / np.maximum(scale, 1e-300)


def _point_segment_d2(px, py, ax, ay, bx, by):
    """Squared distance from points (n,) to segments (m,), shaped (n, m)."""
    ex, ey = bx - ax, by - ay
    den = ex * ex + ey * ey
    inv = np.where(den > 0, 1.0 / np.where(den > 0, den, 1.0), 0.0)
    rx = px[:, None] - ax[None, :]
    ry = py[:, None] - ay[None, :]
    t = np.clip((rx * ex + ry * ey) * inv, 0.0, 1.0)
    rx -= t * ex
    ry -= t * ey
    return rx * rx + ry * ry


class SegmentChecker:
    """Clearance of segments and points against S and circular obstacles.

    Parameters
    ----------
    region : shapely.Polygon or RouteCells
        The in-bounds area S (holes are supported). With a ``RouteCells``,
        its ``region`` is used.
    obstacles : sequence of Circle
        Obstacles, already inflated by half the vehicle width (and margin).
    search_radius_m : float, optional
        Upper bound of the distance from a point of S to the boundary of S, m.
        Default: ``RouteCells.inradius_m``, or for a bare polygon the radius of
        its largest inscribed circle (plus its tolerance). A larger value is
        always correct, only slower.

    Attributes
    ----------
    region : shapely.Polygon
        S.
    obstacles : tuple of Circle
    obstacles_m : (K, 3) array
        Obstacle centres and radii (x, y, r), m.
    boundary_vertices_m : (V, 2) array
        Vertices of the outer boundary ring of S, counter-clockwise, not closed.
    reflex_vertices_m : (R, 2) array
        The strictly concave boundary vertices (pivots, joints of legs of
        different widths, holes' corners): the only boundary points that can
        lie inside a triangle whose two sides from its apex lie in S, i.e. the
        candidates p of the smoothing tetragon q0 q1 q2 p.
    boundary_edges_m : (E, 2, 2) array
        Every boundary edge (start, end), interior on the left, m.
    search_radius_m : float

    Methods
    -------
    clearance_pairs(a, b) -> (Ma, Mb)
        The fast path for the dynamic programme: every gate of one stage to
        every gate of the next.
    clearance(p, q), boundary_clearance, obstacle_clearance, distances(p, q)
        Arbitrary segments (broadcast shapes).
    in_region(points), inside(points), point_clearance(points)
        Points.
    with_obstacles(obstacles)
        The same S with other obstacles, without recomputing the boundary tables.
    """

    def __init__(
        self,
        region,
        obstacles: Sequence[Circle] = (),
        *,
        search_radius_m: float | None = None,
    ):
        poly = getattr(region, "region", region)
        if not isinstance(poly, shapely.Polygon) or poly.is_empty:
            raise TypeError("region must be a non-empty shapely Polygon or a RouteCells")
        if search_radius_m is None and np.isfinite(getattr(region, "inradius_m", np.nan)):
            search_radius_m = float(region.inradius_m)
        self._setup_boundary(poly, search_radius_m)
        self._setup_obstacles(obstacles)

    # ------------------------------------------------------------------ setup

    def _setup_boundary(self, poly: shapely.Polygon, search_radius_m: float | None) -> None:
        self.region = poly
        shapely.prepare(poly)
        rings = _rings_ccw(poly)
        verts, a_idx, b_idx, reflex, strict = [], [], [], [], []
        off = 0
        for v in rings:
            m = v.shape[0]
            verts.append(v)
            a_idx.append(off + np.arange(m))
            b_idx.append(off + (np.arange(m) + 1) % m)
            turn = _turns(v)
            # For the distances, near-collinear vertices count too: a vertex that
            # is not reflex only adds a true boundary distance and never changes
            # the minimum, so err on the side of including.
            reflex.append(v[turn < 1e-9])
            strict.append(v[turn < -1e-9])
            off += m
        self._v = np.vstack(verts)
        self._ea = np.concatenate(a_idx)
        self._eb = np.concatenate(b_idx)
        a, b = self._v[self._ea], self._v[self._eb]
        self._ebox = np.stack(
            [
                np.minimum(a[:, 0], b[:, 0]),
                np.minimum(a[:, 1], b[:, 1]),
                np.maximum(a[:, 0], b[:, 0]),
                np.maximum(a[:, 1], b[:, 1]),
            ],
            axis=1,
        )
        self._reflex = np.vstack(reflex) if reflex else np.zeros((0, 2))
        self.boundary_vertices_m = frozen_array(rings[0])
        self.reflex_vertices_m = frozen_array(np.vstack(strict))
        self.boundary_edges_m = frozen_array(np.stack([a, b], axis=1))
        if search_radius_m is None:
            x0, y0, x1, y1 = poly.bounds
            tol = 1e-3 * max(x1 - x0, y1 - y0, 1e-9)
            mic = shapely.maximum_inscribed_circle(poly, tol)
            search_radius_m = float(mic.length) + 2.0 * tol
        if not np.isfinite(search_radius_m) or search_radius_m <= 0:
            raise ValueError(f"search_radius_m must be > 0, got {search_radius_m}")
        self.search_radius_m = float(search_radius_m)
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def _setup_obstacles(self, obstacles: Sequence[Circle]) -> None:
        self.obstacles = tuple(obstacles)
        obs = np.array(
            [(c.center_m[0], c.center_m[1], c.radius_m) for c in self.obstacles], float
        ).reshape(-1, 3)
        if np.any(~np.isfinite(obs)) or np.any(obs[:, 2] <= 0):
            raise ValueError("obstacles need finite centres and radii > 0")
        self.obstacles_m = frozen_array(obs)

    def with_obstacles(self, obstacles: Sequence[Circle]) -> SegmentChecker:
        """A checker for the same S with other obstacles (reuses the boundary tables)."""
        new = object.__new__(SegmentChecker)
        new.__dict__.update(self.__dict__)
        new._setup_obstacles(obstacles)
        return new

    # ------------------------------------------------------------------ points

    def in_region(self, points) -> np.ndarray:
        """True where a point lies in S (its boundary included)."""
        p = np.asarray(points, float)
        flat = p.reshape(-1, 2)
        res = shapely.intersects_xy(self.region, flat[:, 0], flat[:, 1])
        return res.reshape(p.shape[:-1])

    def inside(self, points) -> np.ndarray:
        """True where a point lies in S and strictly outside every obstacle."""
        p = np.asarray(points, float)
        ok = self.in_region(p)
        if self.obstacles_m.shape[0]:
            flat = p.reshape(-1, 2)
            o = self.obstacles_m
            d2 = (flat[:, None, 0] - o[None, :, 0]) ** 2 + (flat[:, None, 1] - o[None, :, 1]) ** 2
            ok &= np.all(d2 > o[None, :, 2] ** 2, axis=1).reshape(p.shape[:-1])
        return ok

    def _window_edges(self, box: np.ndarray) -> np.ndarray:
        x0, y0, x1, y1 = box
        e = self._ebox
        return np.flatnonzero((e[:, 2] >= x0) & (e[:, 0] <= x1) & (e[:, 3] >= y0) & (e[:, 1] <= y1))

    def _boundary_distance_points(self, flat: np.ndarray) -> np.ndarray:
        """Distance of points of S to the boundary (not checked for being in S)."""
        n = flat.shape[0]
        if n == 0:
            return np.zeros(0)
        r = self.search_radius_m
        box = np.array([*(flat.min(axis=0) - r), *(flat.max(axis=0) + r)])
        idx = self._window_edges(box)
        if idx.size == 0:
            return np.full(n, np.inf)
        a, b = self._v[self._ea[idx]], self._v[self._eb[idx]]
        out = np.empty(n)
        step = max(1, 200_000 // idx.size)
        for s in range(0, n, step):
            q = flat[s : s + step]
            d2 = _point_segment_d2(q[:, 0], q[:, 1], a[:, 0], a[:, 1], b[:, 0], b[:, 1])
            out[s : s + step] = np.sqrt(d2.min(axis=1))
        return out

    def point_clearance(self, points) -> np.ndarray:
        """Least distance of each point to the boundary of S and to the obstacles, m.

        ``-inf`` outside S; negative inside an obstacle (distance to its centre
        minus its radius).
        """
        p = np.asarray(points, float)
        flat = p.reshape(-1, 2)
        inside = self.in_region(flat)
        d = np.full(flat.shape[0], -np.inf)
        if np.any(inside):
            d[inside] = self._boundary_distance_points(flat[inside])
        if self.obstacles_m.shape[0]:
            o = self.obstacles_m
            do = (
                np.sqrt(
                    (flat[:, None, 0] - o[None, :, 0]) ** 2
                    + (flat[:, None, 1] - o[None, :, 1]) ** 2
                )
                - o[None, :, 2]
            )
            d = np.minimum(d, do.min(axis=1))
        return d.reshape(p.shape[:-1])

    # ------------------------------------------------------------------ segments

    def _segments(self, p, q, dp, dq, ip, iq):
        """(boundary, obstacle) parts for flat segment arrays with end-point data."""
        n = p.shape[0]
        bnd = np.minimum(dp, dq)
        obst = np.full(n, np.inf)
        if n == 0:
            return bnd, obst
        px, py, qx, qy = p[:, 0], p[:, 1], q[:, 0], q[:, 1]
        dx, dy = qx - px, qy - py
        lo = np.minimum(p.min(axis=0), q.min(axis=0))
        hi = np.maximum(p.max(axis=0), q.max(axis=0))
        valid = ip & iq
        r = self.search_radius_m

        # Reflex vertices near the batch: exact distance to each segment.
        rv = self._reflex
        if rv.shape[0]:
            m = np.all((rv >= lo - r) & (rv <= hi + r), axis=1)
            rv = rv[m]
        if rv.shape[0]:
            d2 = _point_segment_d2(rv[:, 0], rv[:, 1], px, py, qx, qy)  # (R, n)
            bnd = np.minimum(bnd, np.sqrt(d2.min(axis=0)))

        # Crossing: edges that meet the batch's bounding box and straddle a segment's line.
        idx = self._window_edges(np.array([lo[0], lo[1], hi[0], hi[1]]))
        if idx.size:
            ia, ib = self._ea[idx], self._eb[idx]
            verts = np.union1d(ia, ib)
            vx, vy = self._v[verts, 0], self._v[verts, 1]
            ja, jb = np.searchsorted(verts, ia), np.searchsorted(verts, ib)
            step = max(1, 400_000 // verts.size)
            crossed = np.zeros(n, dtype=bool)
            for s in range(0, n, step):
                sl = slice(s, s + step)
                c = dx[sl] * py[sl] - dy[sl] * px[sl]
                above = (dx[sl, None] * vy[None, :] - dy[sl, None] * vx[None, :]) > c[:, None]
                strad = above[:, ja] != above[:, jb]
                si, se = np.nonzero(strad)
                if si.size == 0:
                    continue
                si = si + s
                ax, ay = self._v[ia[se], 0], self._v[ia[se], 1]
                bx, by = self._v[ib[se], 0], self._v[ib[se], 1]
                ex, ey = bx - ax, by - ay
                sp = ex * (py[si] - ay) - ey * (px[si] - ax)
                sq = ex * (qy[si] - ay) - ey * (qx[si] - ax)
                # Strict crossing; touching cases give a zero distance anyway.
                hit = sp * sq <= 0
                crossed[si[hit]] = True
            bnd = np.where(crossed, 0.0, bnd)
        bnd = np.where(valid, bnd, -np.inf)

        # Obstacles near the batch.
        o = obstacles_near_box(self.obstacles_m, lo, hi, r)
        if o.shape[0]:
            d2 = _point_segment_d2(o[:, 0], o[:, 1], px, py, qx, qy)  # (K, n)
            obst = np.min(np.sqrt(d2) - o[:, 2:3], axis=0)
        return bnd, obst

    def _endpoint_data(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance to the boundary, in S) per point; cached per point set.

        A stage's gates are the end points of two batches in a row (as ``b``,
        then as ``a``): the cache computes their part once. It depends on S
        only, so checkers made by :meth:`with_obstacles` share it.
        """
        key = pts.tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        inside = self.in_region(pts)
        d = np.full(pts.shape[0], -np.inf)
        if np.any(inside):
            d[inside] = self._boundary_distance_points(pts[inside])
        d.setflags(write=False)
        inside.setflags(write=False)
        if len(self._cache) >= 512:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = (d, inside)
        return d, inside

    def distances(self, p, q) -> tuple[np.ndarray, np.ndarray]:
        """(boundary, obstacle) clearance parts of segments p -> q, each shaped like p[..., 0].

        See the module docstring for the conventions.
        """
        p, q = np.broadcast_arrays(np.asarray(p, float), np.asarray(q, float))
        shape = p.shape[:-1]
        fp, fq = p.reshape(-1, 2), q.reshape(-1, 2)
        n = fp.shape[0]
        both = np.vstack([fp, fq])
        uniq, inv = np.unique(both, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        d, inside = self._endpoint_data(uniq)
        bnd, obst = self._segments(fp, fq, d[inv[:n]], d[inv[n:]], inside[inv[:n]], inside[inv[n:]])
        return bnd.reshape(shape), obst.reshape(shape)

    def clearance(self, p, q) -> np.ndarray:
        """Least distance of each segment p -> q to the boundary of S and the obstacles, m.

        Parameters
        ----------
        p, q : (..., 2) array_like
            Segment end points, m (broadcast against each other).

        Returns
        -------
        ndarray, shape ``p.shape[:-1]``
            Not positive where the segment leaves S (``-inf`` for an end point
            outside S, ``0`` for a crossing) or meets an obstacle.
        """
        bnd, obst = self.distances(p, q)
        return np.minimum(bnd, obst)

    def boundary_clearance(self, p, q) -> np.ndarray:
        """The boundary part of :meth:`clearance` only (obstacles ignored), m."""
        return self.distances(p, q)[0]

    def obstacle_clearance(self, p, q) -> np.ndarray:
        """The obstacle part of :meth:`clearance` only (S ignored), m."""
        return self.distances(p, q)[1]

    def distances_pairs(self, a, b) -> tuple[np.ndarray, np.ndarray]:
        """(boundary, obstacle) parts for every segment a[i] -> b[j], each (Ma, Mb).

        Same numbers as :meth:`distances` on the flattened pairs, computed with
        the pair structure: every per-point term is computed once per gate.
        """
        a = np.asarray(a, float).reshape(-1, 2)
        b = np.asarray(b, float).reshape(-1, 2)
        ma, mb = a.shape[0], b.shape[0]
        if ma == 0 or mb == 0:
            return np.zeros((ma, mb)), np.full((ma, mb), np.inf)
        da, ia = self._endpoint_data(a)
        db, ib = self._endpoint_data(b)
        bnd = np.minimum(da[:, None], db[None, :])
        obst = np.full((ma, mb), np.inf)
        lo = np.minimum(a.min(axis=0), b.min(axis=0))
        hi = np.maximum(a.max(axis=0), b.max(axis=0))
        r = self.search_radius_m
        ax, ay = a[:, 0:1], a[:, 1:2]  # (Ma, 1)
        dx = b[None, :, 0] - ax  # (Ma, Mb)
        dy = b[None, :, 1] - ay
        l2 = dx * dx + dy * dy
        inv_l2 = np.where(l2 > 0, 1.0 / np.where(l2 > 0, l2, 1.0), 0.0)

        def to_points(pts: np.ndarray) -> np.ndarray:
            """Squared distance of points (K, 2) to every segment: (K, Ma, Mb)."""
            rx = pts[:, 0, None, None] - ax[None]  # (K, Ma, 1)
            ry = pts[:, 1, None, None] - ay[None]
            t = (rx * dx + ry * dy) * inv_l2
            np.clip(t, 0.0, 1.0, out=t)
            ex = rx - t * dx
            ey = ry - t * dy
            return ex * ex + ey * ey

        rv = self._reflex
        if rv.shape[0]:
            rv = rv[np.all((rv >= lo - r) & (rv <= hi + r), axis=1)]
        if rv.shape[0]:
            np.minimum(bnd, np.sqrt(to_points(rv).min(axis=0)), out=bnd)

        idx = self._window_edges(np.array([lo[0], lo[1], hi[0], hi[1]]))
        if idx.size:
            ea = self._v[self._ea[idx]]  # (E, 2)
            eb = self._v[self._eb[idx]]
            v = np.vstack([ea, eb])  # (2E, 2)
            ne = idx.size
            # Side of vertex v of the line a_i -> b_j: cross(b_j - a_i, v - a_i)
            #   = cross(b_j, v) - cross(a_i, v) - cross(b_j, a_i).
            cb = b[:, 0:1] * v[None, :, 1] - b[:, 1:2] * v[None, :, 0]  # (Mb, 2E)
            ca = a[:, 0:1] * v[None, :, 1] - a[:, 1:2] * v[None, :, 0]  # (Ma, 2E)
            cba = b[None, :, 0] * ay - b[None, :, 1] * ax  # (Ma, Mb)
            above = (cb[None, :, :] - ca[:, None, :]) > cba[:, :, None]  # (Ma, Mb, 2E)
            strad = above[:, :, :ne] != above[:, :, ne:]
            # Side of a_i and b_j of the edge's line.
            ex, ey = eb[:, 0] - ea[:, 0], eb[:, 1] - ea[:, 1]
            sa = ex[None, :] * (ay - ea[None, :, 1]) - ey[None, :] * (ax - ea[None, :, 0])
            sb = ex[None, :] * (b[:, 1:2] - ea[None, :, 1]) - ey[None, :] * (
                b[:, 0:1] - ea[None, :, 0]
            )
            opposite = (sa[:, None, :] * sb[None, :, :]) <= 0
            crossed = np.any(strad & opposite, axis=2)
            bnd[crossed] = 0.0
        bnd[~(ia[:, None] & ib[None, :])] = -np.inf

        o = obstacles_near_box(self.obstacles_m, lo, hi, r)
        if o.shape[0]:
            obst = np.min(np.sqrt(to_points(o[:, :2])) - o[:, 2, None, None], axis=0)
        return bnd, obst

    def clearance_pairs(self, a, b) -> np.ndarray:
        """:meth:`clearance` of every segment from a gate of ``a`` to a gate of ``b``.

        Parameters
        ----------
        a : (Ma, 2) array_like
        b : (Mb, 2) array_like

        Returns
        -------
        (Ma, Mb) ndarray
            ``out[i, j]`` is the clearance of a[i] -> b[j], m.
        """
        bnd, obst = self.distances_pairs(a, b)
        return np.minimum(bnd, obst)
