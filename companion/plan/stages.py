"""Gate stages and the channel (paper Secs. 2.2 and 2.4).

The channel is the sequence of stages g_1 .. g_nc the dynamic programme walks
through, from the start s to the goal t (the last waypoint):

* g_1 = {s} and g_nc = {t};
* after s, a start heading stage: gates on the segment from s along the start
  heading, of length ``heading_segment_m``, cut short where it leaves S or meets
  an obstacle (paper Fig. 11a, b); the same before t when a goal heading is
  given;
* one stage per corner cell: ``edges_per_cell`` cutting edges (tau equally
  spaced inside (0, 1)), each with np gates (zeta equally spaced inside (0, 1),
  np such that the gates are about ``gate_spacing_m`` apart, at most
  ``max_gates_per_edge``);
* one stage per obstacle: the cutting edge through its centre, with its gates.
  When an obstacle's centre lies in a corner cell, that corner's stage is
  replaced by the obstacle's edge (the paper: "when an obstacle intersects with
  a corner cell, the gate stage of the cell is replaced by the points on the
  line segment through the obstacle"). An obstacle that only overlaps a corner
  cell from a neighbouring straight cell does not remove the corner's stage;
  its gates inside the obstacle are dropped instead. Dropping the corner there
  would leave no gate at the corner, and a straight segment from the
  obstacle's edge to the next stage would then have to cut the inside of the
  turn. Obstacles whose centres lie outside S but whose bodies reach into it
  get the edge through the nearest point of S.

Gates inside an obstacle or outside S are removed; a corner or obstacle stage
left with no gate makes the problem infeasible, and the reason names the
obstacles that block it. When replanning from the current pose, stages at or
behind the start's (k, tau) are left out (and the edges of the start's own
corner cell behind it).

Keys. Every stage has a hashable ``key`` that fixes its gates given the same
cells: ``("corner", k, taus, nps, blockers)``, ``("obstacle", k, tau, obstacles,
nps, blockers)``, ``("start", x, y)``, ``("goal", x, y)``,
``("start_heading", ...)``, ``("goal_heading", ...)``, where ``blockers`` are
the obstacles that removed at least one of the stage's gates (centres and radii
rounded to 1e-6 m). Two calls give equal keys exactly when they give the same
gates, so a dynamic programme can reuse the tables of the stages ahead of a
change. A key identifies the gate set only: a new obstacle between two
unchanged stages changes the cost between them without changing either key.

Memo. The cells carry a memo (``RouteCells._gate_cache``) of what depends on the
cells alone: the obstacle-free gate layout of each (k, taus), each edge stage keyed
by (kind, k, taus, its own obstacles, and the exact obstacles that reach the bounding
box of its edges: the only ones its gates depend on), and the location of each
obstacle and of the goal. A replan on the same cells takes an unchanged stage as the
same ``Stage`` object and lays out only the stages an obstacle change reaches.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence

import numpy as np
import shapely
import shapely.ops

from companion.plan.cells import CellKind, RouteCells
from companion.plan.clearance import SegmentChecker, ray_circle_roots, ray_segment_hits
from companion.plan.types import Circle, PlanStatus, frozen_array
from companion.settings import param

__all__ = ["StageKind", "Stage", "Channel", "GateSettings", "build_stages"]

_R = 6  # decimals of the rounded numbers in keys
#: A stretch of a cutting edge between obstacles narrower than this gets no gate of
#: its own (the corridor and obstacles are already grown for the vehicle's body).
_MIN_GAP_M = 1e-3


class StageKind(enum.StrEnum):
    START = "start"
    START_HEADING = "start_heading"
    CORNER = "corner"
    OBSTACLE = "obstacle"
    GOAL_HEADING = "goal_heading"
    GOAL = "goal"


@dataclasses.dataclass(frozen=True, eq=False)
class Stage:
    """One stage of the channel: a group of gates the path passes through one of.

    Attributes
    ----------
    key : tuple
        Hashable identity of how the stage was made (see the module docstring).
    kind : StageKind
    k : int
        Cell index of the stage (heading stages: the cell of the gate farthest
        from s or t).
    tau : tuple of float
        Longitudinal ratios of the stage's cutting edges (start/goal: of the
        point; heading stages: of each gate).
    points_m : (M, 2) array
        The gates, m, read-only.
    gate_tau, gate_zeta : (M,) arrays
        (tau, zeta) of each gate in cell ``k`` (heading stages: in the cell
        each gate lies in, see ``gate_k``).
    gate_k : (M,) int array
        Cell of each gate.
    obstacles : tuple of Circle
        Obstacle stage: the obstacle(s) whose centre the edge passes through.
    """

    key: tuple
    kind: StageKind
    k: int
    tau: tuple[float, ...]
    points_m: np.ndarray
    gate_k: np.ndarray
    gate_tau: np.ndarray
    gate_zeta: np.ndarray
    obstacles: tuple[Circle, ...] = ()

    @property
    def size(self) -> int:
        return int(self.points_m.shape[0])

    @property
    def order(self) -> tuple[int, float]:
        """(k, tau) used to sort the stages along the route."""
        return (self.k, float(np.mean(self.tau)) if self.tau else 0.0)


@dataclasses.dataclass(frozen=True)
class Channel:
    """Result of :func:`build_stages`.

    Attributes
    ----------
    status : PlanStatus
    reason : str or None
        Why no channel exists (start outside S, blocked corridor, ...).
    stages : tuple of Stage
        g_1 (the start) .. g_nc (the goal) in route order; empty if infeasible.
    start_location : (int, float, float)
        (k, tau, zeta) of the start.
    notes : tuple of str
        Things worth telling a person that do not stop planning (a heading
        stage left out because the heading points out of the corridor).
    """

    status: PlanStatus
    reason: str | None
    stages: tuple[Stage, ...] = ()
    start_location: tuple[int, float, float] = (-1, float("nan"), float("nan"))
    notes: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    @property
    def keys(self) -> tuple[tuple, ...]:
        return tuple(s.key for s in self.stages)


@dataclasses.dataclass(frozen=True, kw_only=True)
class GateSettings:
    """How gates are laid out (paper Sec. 2.2, Fig. 7 and Sec. 2.4, Fig. 11)."""

    edges_per_cell: int = param(
        3, doc="cutting edges per corner cell (n_e); tau equally spaced inside (0, 1)", ge=1, le=64
    )
    gate_spacing_m: float = param(
        1.0,
        doc="wanted distance between gates on a cutting edge (the paper: half the vehicle width)",
        unit="m",
        gt=0,
    )
    max_gates_per_edge: int = param(
        17, doc="upper bound of the gates on one cutting edge (n_p)", ge=1, le=1000
    )
    heading_segment_m: float = param(
        5.0, doc="length of the start/goal heading segment (d_v)", unit="m", gt=0
    )
    heading_gates: int = param(4, doc="gates on a heading segment", ge=1, le=1000)


def _exact_circle(c: Circle) -> tuple[float, float, float]:
    return (float(c.center_m[0]), float(c.center_m[1]), float(c.radius_m))


def _round_circle(c: Circle) -> tuple[float, float, float]:
    return (round(float(c.center_m[0]), _R), round(float(c.center_m[1]), _R), round(c.radius_m, _R))


def _fmt_circle(c: Circle) -> str:
    return f"obstacle at ({c.center_m[0]:.2f}, {c.center_m[1]:.2f}) m, radius {c.radius_m:.2f} m"


def _describe_cell(cells: RouteCells, k: int) -> str:
    c = cells.cells[k]
    if c.kind is CellKind.CORNER:
        return f"the corner at waypoint {c.waypoint + 1}"
    return f"leg {c.leg + 1} (waypoint {c.leg + 1} to {c.leg + 2})"


def _n_gates(length_m: np.ndarray, spacing_m: float, cap: int) -> np.ndarray:
    """n_p per edge: gates strictly inside, about ``spacing_m`` apart, 1..cap."""
    n = np.rint(np.asarray(length_m) / spacing_m).astype(int) - 1
    return np.clip(n, 1, cap)


def _ray_exit(checker: SegmentChecker, o: np.ndarray, d: np.ndarray, max_len: float) -> float:
    """How far the ray o + s d (|d| = 1) runs inside S and clear of obstacles, up to max_len."""
    s = ray_segment_hits(o[None, :], d[None, :], checker.boundary_edges_m)[0]
    hits = np.sort(s[np.isfinite(s)])
    # The first stretch between crossings that has length: inside S if its middle is.
    best = max_len
    prev = 0.0
    for h in np.append(hits, max_len):
        if h > prev + 1e-9:
            mid = o + 0.5 * (prev + min(h, max_len)) * d
            best = min(h, max_len) if checker.in_region(mid[None])[0] else 0.0
            break
        prev = h
    obs = checker.obstacles_m
    if obs.shape[0]:
        r1, _ = ray_circle_roots(o[None, :], d[None, :], obs)
        best = min(best, float(np.min(np.where(r1 > 0, r1, np.inf))))  # nan > 0 is False
    return best


def build_stages(
    cells: RouteCells,
    *,
    start_xy,
    start_heading_rad: float | None,
    goal_heading_rad: float | None = None,
    obstacles: Sequence[Circle] = (),
    edges_per_cell: int = 3,
    gate_spacing_m: float = 1.0,
    max_gates_per_edge: int = 17,
    heading_segment_m: float = 5.0,
    heading_gates: int = 4,
    checker: SegmentChecker | None = None,
) -> Channel:
    """Lay out the gate stages from the start to the goal.

    Parameters
    ----------
    cells : RouteCells
        The decomposition of S.
    start_xy : (2,) array_like
        Start s (the vehicle's current position when replanning), m.
    start_heading_rad : float or None
        ENU heading at s, rad; None leaves the start heading stage out.
    goal_heading_rad : float or None
        ENU heading wanted on arrival at t, rad; None (default) leaves the
        goal heading stage out.
    obstacles : sequence of Circle
        Obstacles already inflated by half the vehicle width (and margin).
    edges_per_cell, gate_spacing_m, max_gates_per_edge, heading_segment_m, heading_gates
        See :class:`GateSettings` (same defaults).
    checker : SegmentChecker, optional
        A checker for the same S and obstacles, to reuse one already built.

    Returns
    -------
    Channel
        ``OK`` with the stages, or ``INFEASIBLE`` with a reason.

    Raises
    ------
    ValueError
        For gate settings out of range (a configuration error).
    """
    settings = GateSettings(
        edges_per_cell=int(edges_per_cell),
        gate_spacing_m=float(gate_spacing_m),
        max_gates_per_edge=int(max_gates_per_edge),
        heading_segment_m=float(heading_segment_m),
        heading_gates=int(heading_gates),
    )
    _check_settings(settings)
    if not cells.ok:
        return Channel(status=PlanStatus.INFEASIBLE, reason=cells.reason)
    obstacles = tuple(obstacles)
    if checker is None:
        checker = SegmentChecker(cells, obstacles)
    elif tuple(checker.obstacles) != obstacles:
        checker = checker.with_obstacles(obstacles)
    return _Builder(cells, checker, obstacles, settings).run(
        np.asarray(start_xy, float).reshape(2), start_heading_rad, goal_heading_rad
    )


def _check_settings(s: GateSettings) -> None:
    for f in dataclasses.fields(s):
        v = getattr(s, f.name)
        meta = f.metadata
        if not np.isfinite(v):
            raise ValueError(f"{f.name} must be finite, got {v}")
        if meta.get("gt") is not None and not v > meta["gt"]:
            raise ValueError(f"{f.name} must be > {meta['gt']}, got {v}")
        if meta.get("ge") is not None and not v >= meta["ge"]:
            raise ValueError(f"{f.name} must be >= {meta['ge']}, got {v}")
        if meta.get("le") is not None and not v <= meta["le"]:
            raise ValueError(f"{f.name} must be <= {meta['le']}, got {v}")


class _Builder:
    def __init__(self, cells, checker, obstacles, settings):
        self.cells = cells
        self.checker = checker
        self.obstacles = obstacles
        self.s = settings
        self.notes: list[str] = []

    def fail(self, reason: str, start_loc=(-1, np.nan, np.nan)) -> Channel:
        return Channel(status=PlanStatus.INFEASIBLE, reason=reason, start_location=start_loc)

    # -- gates on edges -------------------------------------------------------

    def _layout(self, k: int, taus: np.ndarray):
        """Obstacle-free gate layout of edges (k, taus), cached on the cells.

        Returns el, er (E, 2), n_p (E,), and the regular gates: points (M, 2),
        edge index (M,), zeta (M,), inside-S flags (M,). Depends only on the
        cells and the gate settings, so a replan on the same cells reuses it.
        """
        key = (
            int(k),
            tuple(np.round(np.asarray(taus, float), 12).tolist()),
            self.s.gate_spacing_m,
            self.s.max_gates_per_edge,
        )
        cache = self.cells._gate_cache
        hit = cache.get(key)
        if hit is not None:
            return hit
        el, er = self.cells.edge(k, taus)
        length = np.hypot(*(er - el).T)
        nps = _n_gates(length, self.s.gate_spacing_m, self.s.max_gates_per_edge)
        jj = np.repeat(np.arange(len(nps)), nps)
        zeta = np.concatenate([(np.arange(n) + 1.0) / (n + 1.0) for n in nps])
        pts = el[jj] + zeta[:, None] * (er[jj] - el[jj])
        inside = self.checker.in_region(pts)
        lo = np.minimum(el.min(axis=0), er.min(axis=0))  # bounding box of the edges
        hi = np.maximum(el.max(axis=0), er.max(axis=0))
        out = (el, er, nps, pts, jj, zeta, inside, lo, hi)
        for a in out:
            a.setflags(write=False)
        if len(cache) > 4096:
            cache.clear()
        cache[key] = out
        return out

    def _near(self, k: int, taus: np.ndarray) -> np.ndarray:
        """Indices of the obstacles that reach the bounding box of the edges (k, taus)."""
        lo, hi = self._layout(k, taus)[7:9]
        box = self.__dict__.get("_obstacle_boxes")
        if box is None:
            o = self.checker.obstacles_m
            box = (o[:, 0] + o[:, 2], o[:, 1] + o[:, 2], o[:, 0] - o[:, 2], o[:, 1] - o[:, 2])
            self._obstacle_boxes = box
        return np.flatnonzero(
            (box[0] >= lo[0]) & (box[1] >= lo[1]) & (box[2] <= hi[0]) & (box[3] <= hi[1])
        )

    def edge_gates(self, k: int, taus: np.ndarray, near: np.ndarray | None = None):
        """Gates on the edges (k, taus): points, tau, zeta, n_p per edge, blocker indices.

        Regular gates sit at zeta = (j + 1) / (n_p + 1). Every stretch of an edge
        left free by the obstacles that holds no regular gate gets one gate at
        its middle, so a stage comes out empty only when obstacles cover its
        cutting edges completely, but for gaps under 1 mm (no path can cross
        a covered edge: every path from s to t crosses every cutting edge).

        Only the obstacles that reach the bounding box of the edges (``near``,
        :meth:`_near`) take part: the gates are a function of the cells, the
        settings, (k, taus) and those obstacles alone.
        """
        taus = np.asarray(taus, float)
        el, er, nps, pts0, jj0, zeta0, inside0 = self._layout(k, taus)[:7]
        if near is None:
            near = self._near(k, taus)
        obs = self.checker.obstacles_m[near]
        if obs.shape[0] == 0:
            keep = inside0
            return (
                pts0[keep],
                taus[jj0][keep],
                zeta0[keep],
                tuple(int(n) for n in nps),
                (),
            )
        all_tau, all_zeta, all_j = [], [], []
        blockers: set[int] = set()
        for j, t in enumerate(taus):
            a, b = el[j], er[j]
            zeta = zeta0[jj0 == j]
            # Stretches [z0, z1] of this edge inside each obstacle.
            ab = b - a
            den = float(ab @ ab)
            cover = []
            if obs.shape[0] and den > 0:
                rel = a - obs[:, :2]
                bq = rel @ ab / den
                cq = (np.sum(rel * rel, axis=1) - obs[:, 2] ** 2) / den
                disc = bq * bq - cq
                for i in np.flatnonzero(disc > 0):
                    z0, z1 = -bq[i] - np.sqrt(disc[i]), -bq[i] + np.sqrt(disc[i])
                    if z1 > 0 and z0 < 1:
                        cover.append((max(z0, 0.0), min(z1, 1.0), int(i)))
            if cover:
                cover.sort()
                blocked = np.zeros(zeta.shape, dtype=bool)
                for z0, z1, i in cover:
                    hit = (zeta >= z0) & (zeta <= z1)
                    if np.any(hit & ~blocked):
                        blockers.add(int(near[i]))
                    blocked |= hit
                # Free stretches between the covered ones.
                free, cur = [], 0.0
                for z0, z1, _ in cover:
                    if z0 > cur:
                        free.append((cur, z0))
                    cur = max(cur, z1)
                if cur < 1.0:
                    free.append((cur, 1.0))
                min_gap = _MIN_GAP_M / np.sqrt(den)
                extra = [
                    0.5 * (f0 + f1)
                    for f0, f1 in free
                    if f1 - f0 > min_gap and not np.any((zeta > f0) & (zeta < f1) & ~blocked)
                ]
                zeta = np.sort(np.concatenate([zeta[~blocked], extra]))
                if zeta.size == 0:
                    blockers.update(int(near[i]) for _, _, i in cover)
            all_tau.append(np.full(zeta.shape, float(t)))
            all_zeta.append(zeta)
            all_j.append(np.full(zeta.shape, j))
        tau = np.concatenate(all_tau)
        zeta = np.concatenate(all_zeta)
        jj = np.concatenate(all_j).astype(int)
        pts = el[jj] + zeta[:, None] * (er[jj] - el[jj])
        keep = self.checker.in_region(pts)
        if obs.shape[0]:
            d2 = (pts[:, None, 0] - obs[None, :, 0]) ** 2 + (pts[:, None, 1] - obs[None, :, 1]) ** 2
            keep &= np.all(d2 > obs[None, :, 2] ** 2, axis=1)
        return pts[keep], tau[keep], zeta[keep], tuple(int(n) for n in nps), tuple(sorted(blockers))

    def make_edge_stage(self, kind, k, taus, key_head, own=()):
        """The stage on the edges (k, taus) and the obstacles that removed gates from it.

        Memoised on the cells (like the gate layout): the stage is a pure function of
        the cells, the settings, (kind, k, taus, key_head), the stage's own obstacles
        and the obstacles that reach the edges' bounding box (exact values), so a
        replan that leaves those unchanged takes the same Stage object again.
        """
        taus = np.asarray(taus, float)
        near = self._near(k, taus)
        memo_key = (
            "stage",
            str(kind),
            int(k),
            taus.tobytes(),
            key_head,
            tuple(_exact_circle(c) for c in own),
            self.checker.obstacles_m[near].tobytes(),
            self.s.gate_spacing_m,
            self.s.max_gates_per_edge,
        )
        cache = self.cells._gate_cache
        hit = cache.get(memo_key)
        if hit is not None:
            stage, blocker_pos = hit
            return stage, tuple(self.obstacles[near[p]] for p in blocker_pos)
        pts, tau, zeta, nps, blocker_idx = self.edge_gates(k, taus, near)
        blockers = tuple(self.obstacles[i] for i in blocker_idx)
        rounded_taus = tuple(round(float(t), _R) for t in taus)
        other = tuple(sorted(_round_circle(c) for c in blockers if c not in own))
        key = (*key_head, rounded_taus, nps, other)
        stage = Stage(
            key=key,
            kind=kind,
            k=int(k),
            tau=tuple(float(t) for t in taus),
            points_m=frozen_array(pts.reshape(-1, 2)),
            gate_k=frozen_array(np.full(pts.shape[0], k), dtype=int),
            gate_tau=frozen_array(tau),
            gate_zeta=frozen_array(zeta),
            obstacles=tuple(own),
        )
        blocker_pos = tuple(int(p) for p in np.searchsorted(near, blocker_idx))
        if len(cache) > 4096:
            cache.clear()
        cache[memo_key] = (stage, blocker_pos)
        return stage, blockers

    def point_stage(self, kind, xy, loc, key) -> Stage:
        k, t, z = loc
        return Stage(
            key=key,
            kind=kind,
            k=int(k),
            tau=(float(t),),
            points_m=frozen_array(np.asarray(xy, float).reshape(1, 2)),
            gate_k=frozen_array([k], dtype=int),
            gate_tau=frozen_array([t]),
            gate_zeta=frozen_array([z]),
        )

    def heading_stage(self, kind, origin, heading, sign, located=None):
        """Gates on the heading segment; sign +1 leaves s forward, -1 arrives at t.

        ``located``: :meth:`heading_points` and their ``cells.locate``, if already
        done (the start heading's gates are located with the start, in one call).
        """
        got = self.heading_points(kind, origin, heading, sign) if located is None else located
        if got is None:
            return None
        pts, length, (k, tau, zeta) = got
        what = "start" if sign > 0 else "goal"
        keep = k >= 0
        pts, k, tau, zeta = pts[keep], k[keep], tau[keep], zeta[keep]
        if pts.shape[0] == 0:
            self.notes.append(
                f"no gate of the {what} heading segment lies in the corridor; "
                f"the {what} heading stage is left out"
            )
            return None
        far = -1 if sign > 0 else 0
        key = (
            kind.value,
            round(float(origin[0]), _R),
            round(float(origin[1]), _R),
            round(float(heading), _R),
            round(float(length), _R),
            self.s.heading_gates,
        )
        return Stage(
            key=key,
            kind=kind,
            k=int(k[far]),
            tau=tuple(float(t) for t in tau),
            points_m=frozen_array(pts),
            gate_k=frozen_array(k, dtype=int),
            gate_tau=frozen_array(tau),
            gate_zeta=frozen_array(zeta),
        )

    def heading_points(self, kind, origin, heading, sign, locate=True):
        """(gates, segment length, their (k, tau, zeta) or None) of a heading segment,
        or None (with a note) when the segment has no length."""
        d = sign * np.array([np.cos(heading), np.sin(heading)])
        want = self.s.heading_segment_m
        reach = _ray_exit(self.checker, origin, d, want)
        length = reach if reach >= want else reach * (1.0 - 1e-3)
        what = "start" if sign > 0 else "goal"
        if not np.isfinite(length) or length <= 1e-6 * (1.0 + want):
            self.notes.append(
                f"the {what} heading points out of the corridor or into an obstacle at once; "
                f"the {what} heading stage is left out"
            )
            return None
        n = self.s.heading_gates
        dist = length * np.arange(1, n + 1) / n
        if sign < 0:
            dist = dist[::-1]  # route order: farthest from t first
        pts = origin + dist[:, None] * d
        return pts, length, (self.cells.locate(pts) if locate else None)

    # -- locations (memoised on the cells: pure functions of the cells) --------

    def _locate_goal(self, goal: np.ndarray) -> tuple[int, float, float]:
        cache = self.cells._gate_cache
        key = ("locate_goal", goal.tobytes())
        hit = cache.get(key)
        if hit is None:
            hit = tuple(v.item() for v in self.cells.locate(goal[None]))
            cache[key] = hit
        return hit

    def _locate_obstacles(self) -> list[tuple[int, float]]:
        """(k, tau) of each obstacle's centre, or of the point of S nearest to it for a
        centre outside S; k = -1 for an obstacle that does not reach into S.

        Each obstacle's location depends on its centre and radius alone (``locate`` is
        point-wise), so it is memoised per obstacle on the cells.
        """
        cache = self.cells._gate_cache
        obs = self.checker.obstacles_m
        keys = [("locate_obstacle", tuple(row)) for row in obs.tolist()]
        todo = [i for i, key in enumerate(keys) if key not in cache]
        if todo:
            centres = obs[todo, :2]
            radii = obs[todo, 2]
            inside = self.checker.in_region(centres)
            where = centres.copy()
            region = self.cells.region
            for j in np.flatnonzero(~inside):
                pt = shapely.Point(centres[j])
                if region.distance(pt) >= radii[j]:
                    where[j] = np.nan  # does not reach into S
                else:
                    near = shapely.ops.nearest_points(region, pt)[0]
                    where[j] = (near.x, near.y)
            found = [(-1, float("nan"))] * len(todo)
            use = np.flatnonzero(np.isfinite(where[:, 0]))
            if use.size:
                ks, ts, _ = self.cells.locate(where[use])
                for j, k, t in zip(use, ks, ts, strict=True):
                    found[j] = (int(k), float(t)) if k >= 0 else (-1, float("nan"))
            if len(cache) > 4096:
                cache.clear()
            for j, i in enumerate(todo):
                cache[keys[i]] = found[j]
        return [cache[key] for key in keys]

    # -- main -----------------------------------------------------------------

    def run(self, start, start_heading, goal_heading) -> Channel:
        cells = self.cells
        goal = np.asarray(cells.route.waypoints_m[-1], float)
        if not np.all(np.isfinite(start)):
            return self.fail(f"the start position {tuple(start)} is not a finite point")
        # The start and its heading segment's gates, located in one call (locate is
        # point-wise, so this is what two calls would give).
        head_pts = None
        if start_heading is not None:
            head_pts = self.heading_points(
                StageKind.START_HEADING, start, float(start_heading), +1, locate=False
            )
        if head_pts is None:
            ks, ts, zs = (v.item() for v in cells.locate(start[None]))
        else:
            kk, tt, zz = cells.locate(np.vstack([start[None], head_pts[0]]))
            ks, ts, zs = kk[0].item(), tt[0].item(), zz[0].item()
            head_pts = (head_pts[0], head_pts[1], (kk[1:], tt[1:], zz[1:]))
        if ks < 0:
            return self.fail(
                f"the start ({start[0]:.2f}, {start[1]:.2f}) m lies outside the corridor"
            )
        start_loc = (int(ks), float(ts), float(zs))
        for c in self.obstacles:
            if np.hypot(*(start - np.asarray(c.center_m))) < c.radius_m:
                return self.fail(
                    f"the start ({start[0]:.2f}, {start[1]:.2f}) m lies inside the {_fmt_circle(c)}",
                    start_loc,
                )
            if np.hypot(*(goal - np.asarray(c.center_m))) < c.radius_m:
                return self.fail(
                    f"the goal (last waypoint) lies inside the {_fmt_circle(c)}", start_loc
                )
        kg, tg, zg = self._locate_goal(goal)
        start_stage = self.point_stage(
            StageKind.START,
            start,
            start_loc,
            ("start", round(float(start[0]), _R), round(float(start[1]), _R)),
        )
        goal_stage = self.point_stage(
            StageKind.GOAL,
            goal,
            (kg, tg, zg),
            ("goal", round(float(goal[0]), _R), round(float(goal[1]), _R)),
        )

        # The part of the route the middle stages may occupy: (k, tau) strictly
        # after lo and strictly before hi.
        lo = (int(ks), float(ts))
        hi = (int(kg), float(tg))  # nothing at or beyond the goal's own edge (end cap)
        head = None
        if head_pts is not None:
            head = self.heading_stage(
                StageKind.START_HEADING, start, float(start_heading), +1, located=head_pts
            )
            if head is not None:
                lo = max(lo, (head.k, float(head.gate_tau[-1])))
        tail = None
        if goal_heading is not None:
            tail = self.heading_stage(StageKind.GOAL_HEADING, goal, float(goal_heading), -1)
            if tail is not None:
                hi = (tail.k, float(tail.gate_tau[0]))

        def ahead(k, tau):
            return lo < (k, tau) < hi

        # Obstacles that reach into S, located at their centre (or the nearest point of S).
        located = [
            (k, t, c)
            for c, (k, t) in zip(self.obstacles, self._locate_obstacles(), strict=True)
            if k >= 0
        ]
        located.sort(key=lambda x: (x[0], x[1]))

        middle: list[Stage] = []
        # Obstacle stages (merged when two obstacles share one cutting edge).
        groups: list[list] = []
        for k, t, c in located:
            if groups and groups[-1][0] == k and abs(groups[-1][1] - t) < 1e-9:
                groups[-1][2].append(c)
            else:
                groups.append([k, t, [c]])
        replaced = set()
        for k, t, cs in groups:
            if cells.cells[k].kind is CellKind.CORNER:
                replaced.add(k)
            if not ahead(k, t):
                continue
            own = tuple(cs)
            stage, blockers = self.make_edge_stage(
                StageKind.OBSTACLE,
                k,
                [t],
                ("obstacle", k, tuple(sorted(_round_circle(c) for c in own))),
                own=own,
            )
            if stage.size == 0:
                names = "; ".join(_fmt_circle(c) for c in dict.fromkeys(own + blockers))
                return self.fail(
                    f"the corridor is blocked in {_describe_cell(cells, k)}: no gap on the "
                    f"cutting edge through the {names}",
                    start_loc,
                )
            middle.append(stage)

        # Corner stages.
        ne = self.s.edges_per_cell
        taus_all = (np.arange(ne) + 1.0) / (ne + 1.0)
        for cell in cells.cells:
            if cell.kind is not CellKind.CORNER or cell.index in replaced:
                continue
            # A corner without area (legs in line) has one distinct edge.
            taus = [
                t for t in (taus_all if cell.area_m2 > 0 else [0.5]) if ahead(cell.index, float(t))
            ]
            if not taus:
                continue
            stage, blockers = self.make_edge_stage(
                StageKind.CORNER, cell.index, taus, ("corner", cell.index)
            )
            if stage.size == 0:
                if blockers:
                    names = "; ".join(_fmt_circle(c) for c in blockers)
                    why = f"the {names} block{'s' if len(blockers) == 1 else ''} it"
                else:
                    why = "no gate of its cutting edges lies inside the corridor"
                return self.fail(
                    f"{_describe_cell(cells, cell.index)} is blocked: {why}", start_loc
                )
            middle.append(stage)

        middle.sort(key=lambda s: s.order)
        stages = [start_stage]
        if head is not None:
            stages.append(head)
        stages += middle
        if tail is not None:
            stages.append(tail)
        stages.append(goal_stage)
        return Channel(
            status=PlanStatus.OK,
            reason=None,
            stages=tuple(stages),
            start_location=start_loc,
            notes=tuple(self.notes),
        )
