"""The static path planner, end to end (paper Secs. 2-3): ``plan_path`` and ``replan_path``.

Pipeline::

    prepare_route   shrink each leg by the vehicle width + 2 margins, merge repeats, validate
    decompose_route 2N-3 straight and corner cells, cutting edges (H2)
    build_stages    start, start heading, corner / obstacle-edge stages, goal (H2)
    segment costs   E_j = cl L / L_ref + cc C~ over every gate pair of consecutive stages,
                    from the vectorised SegmentChecker (inf when a segment leaves S or
                    touches a grown obstacle)
    solve_dp        exact DP with (previous gate, gate) state, kept tables (dp.py)
    smooth_path     curvature-minimising quadratic Bezier corners (H3)
    repair_corners  a corner whose sampled curve is not clear (or that no curve fits)
                    shrunk towards its node until it is: the primitive corner, which
                    the DP found clear, is the last resort (a note names it)
    trajectory      highest allowable velocity profile (H3), samples <= 0.5 m apart
    verify          every sample inside S and every sample-to-sample segment clear of
                    the grown obstacles, else INFEASIBLE: an unsafe path is never OK

Obstacles arrive as they are (``Circle``) and are grown here by half the vehicle width
plus the safety margin, the same amount the corridor is shrunk by, so the vehicle's
body, not only its centre, stays in bounds.

A start that is not free (inside a grown obstacle, or outside S by more than
``start_snap_m``) with its bare body clear is escaped from (:func:`_escape`,
:mod:`companion.plan.escape`): the pipeline runs from the free point q at the end of a
drivable lead-in, and the lead-in (checked against the bare body only, its speed capped
at ``escape_speed_m_s``) is put in front of the trajectory. A free start never takes
this branch: its plan is what it was before escapes existed, to the bit.

Replanning (paper Sec. 2.4): :func:`replan_path` takes the previous result and a new
request on the same route (new start pose, new obstacles). Cells are reused; segment
cost matrices are reused for stage pairs that did not change and that no added or
removed obstacle comes within h = max(l) / 2 of (beyond h an obstacle changes neither
a segment's feasibility nor its proximity penalty); DP tables are reused for the
stages ahead of the first change. The result equals a fresh plan and counts what it
recomputed (``stages_recomputed``, ``segment_pairs_recomputed``).

What else a replan takes as it is, each a memo of a pure function keyed by everything
the function reads (so a reused value is the value a fresh plan computes, bit for bit;
``tests/plan/test_reuse.py`` checks this):

* on the cells (shared by every plan on the route): gate layouts, the stages of cutting
  edges whose nearby obstacles did not change, obstacle and goal locations
  (:mod:`companion.plan.stages`);
* on the checker: each stage's per-gate boundary distances (:mod:`companion.plan.clearance`);
* on the previous smoothed path (HALF allocation only, where a corner depends on its
  three nodes alone): every corner whose nodes, position and nearby obstacles did not
  change, with its curve samples; the samples of the path are re-stitched and the
  velocity profile is recomputed over the whole path (:mod:`companion.plan.smooth`).
  A corner the smoothing repair shrank is memoised under a key of its own (its
  unrepaired solution stays under the corner's key): a replan takes the unrepaired
  corner and repairs it again, which depends on that corner alone and gives the same
  numbers.

The final verification of the sampled path is never skipped.

The core never reads a clock: the caller measures ``compute_ms``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.plan.dp import CostModel, DPSolution, segment_costs, solve_dp
from companion.plan.escape import LeadIn
from companion.plan.params import PlannerParams
from companion.plan.trajectory import trajectory_from_samples
from companion.plan.types import Circle, Limits, PlanStatus, Pose, Route, Trajectory, frozen_array

__all__ = [
    "PlanRequest",
    "PlanResult",
    "plan_path",
    "replan_path",
    "path_blocked",
    "blocking_obstacles",
]


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class PlanRequest:
    """What to plan: the route, the world as known, the vehicle, the parameters.

    Parameters
    ----------
    waypoints_m : (N, 2) array
        Route waypoints [east, north], m; the last is the goal t.
    widths_m : (N-1,) array
        Full corridor width of each leg, m.
    limits : Limits
        Speed and tangential / radial acceleration limits.
    vehicle_width_m : float
        Body width, m: the corridor shrinks and obstacles grow by half of it plus
        ``params.safety_margin_m``.
    start : Pose, optional
        Current pose and speed; default: the first waypoint, heading along the first
        leg, at rest.
    obstacles : tuple of Circle
        Known static obstacles, as they are (not grown).
    goal_speed_m_s : float
        Speed wanted at the goal, m/s.
    goal_heading_rad : float, optional
        Heading wanted at the goal (ENU rad); adds a goal heading stage.
    params : PlannerParams
    """

    waypoints_m: np.ndarray
    widths_m: np.ndarray
    limits: Limits
    vehicle_width_m: float
    start: Pose | None = None
    obstacles: tuple[Circle, ...] = ()
    goal_speed_m_s: float = 0.0
    goal_heading_rad: float | None = None
    params: PlannerParams = dataclasses.field(default_factory=PlannerParams)

    def __post_init__(self) -> None:
        object.__setattr__(self, "waypoints_m", frozen_array(self.waypoints_m))
        object.__setattr__(self, "widths_m", frozen_array(self.widths_m))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))

    @property
    def start_pose(self) -> Pose:
        """The start pose, defaulting to the first waypoint, along the first leg, at rest."""
        if self.start is not None:
            return self.start
        wp = np.asarray(self.waypoints_m, float).reshape(-1, 2)
        heading = 0.0
        if wp.shape[0] >= 2:
            d = wp[1:] - wp[0]
            far = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) > 1e-9)
            if far.size:
                heading = math.atan2(d[far[0], 1], d[far[0], 0])
        x, y = (float(wp[0, 0]), float(wp[0, 1])) if wp.shape[0] else (0.0, 0.0)
        return Pose(x, y, heading, 0.0)

    @property
    def grow_m(self) -> float:
        """How much obstacles grow (and each side of the corridor shrinks), m."""
        return 0.5 * float(self.vehicle_width_m) + self.params.safety_margin_m


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class PlanResult:
    """The outcome of a plan: a status, and on success the path and its trajectory.

    Attributes
    ----------
    status, reason
        ``PlanStatus.OK`` (reason None) or ``PlanStatus.INFEASIBLE`` with a reason a
        person understands, naming the leg, obstacle or stage at fault.
    request : PlanRequest
    primitive_path_m : (K, 2) array
        The DP's piecewise linear path s, gates..., t (empty when infeasible).
    trajectory : Trajectory
        The smoothed path sampled at most ``params.sample_spacing_m`` apart, with
        curvature, speed profile and times (empty when infeasible).
    turning_points_m : (T, 2) array
        Where each corner curve's curvature peaks (the velocity profile's minima).
    stages : tuple
        The gate stages used (``Stage`` of :mod:`companion.plan.stages`).
    gate_indices : tuple of int
        The gate chosen in every stage.
    route : Route or None
        The shrunk route planned in.
    cells : RouteCells or None
        Its decomposition (for plots and for replanning).
    inflated_obstacles : tuple of Circle
        The obstacles grown by ``request.grow_m``.
    cost : float
        Optimal DP cost J; ``cost_terms`` its (length, clearance, curvature) parts.
    stages_recomputed, segment_pairs_recomputed : int
        DP tables and segment-cost matrices computed (not reused) by this call.
    smoothed : object or None
        H3's smoothed path (corners, alpha/beta), for plots.
    notes : tuple of str
        What was done about the start (moved onto S, or an escape), for people.
    lead_in_m : float
        Arc length of the escape lead-in at the head of ``trajectory``, m (0: none).
        A start in an obstacle's grown margin or outside the shrunk corridor is
        planned from the free point q at the lead-in's end (``primitive_path_m``,
        ``stages`` and ``smoothed`` start there); the trajectory starts at the
        vehicle, its speed capped at ``params.escape_speed_m_s`` up to q.
    """

    status: PlanStatus
    reason: str | None
    request: PlanRequest
    primitive_path_m: np.ndarray
    trajectory: Trajectory
    turning_points_m: np.ndarray
    stages: tuple = ()
    gate_indices: tuple[int, ...] = ()
    route: Route | None = None
    cells: object | None = None
    inflated_obstacles: tuple[Circle, ...] = ()
    cost: float = math.inf
    cost_terms: tuple[float, float, float] = (math.inf, math.inf, math.inf)
    stages_recomputed: int = 0
    segment_pairs_recomputed: int = 0
    smoothed: object | None = None
    notes: tuple[str, ...] = ()
    checker: object | None = None
    dp: DPSolution | None = None
    edge_costs: tuple[np.ndarray, ...] = ()
    model: CostModel | None = None
    lead_in_m: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    @property
    def length_m(self) -> float:
        return self.trajectory.length_m

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s

    @property
    def max_curvature_1_m(self) -> float:
        return self.trajectory.max_curvature_1_m

    @property
    def stage_keys(self) -> tuple:
        return tuple(s.key for s in self.stages)


def _empty_trajectory() -> Trajectory:
    z = np.zeros(0)
    return Trajectory(s_m=z, x_m=z, y_m=z, heading_rad=z, curvature_1_m=z, speed_m_s=z, t_s=z)


def _infeasible(request: PlanRequest, reason: str, **partial) -> PlanResult:
    return PlanResult(
        status=PlanStatus.INFEASIBLE,
        reason=reason,
        request=request,
        primitive_path_m=frozen_array(np.zeros((0, 2))),
        trajectory=_empty_trajectory(),
        turning_points_m=frozen_array(np.zeros((0, 2))),
        **partial,
    )


def plan_path(request: PlanRequest) -> PlanResult:
    """Plan from ``request.start_pose`` to the last waypoint (paper Secs. 2-3).

    Returns
    -------
    PlanResult
        ``OK`` with a verified trajectory, or ``INFEASIBLE`` with a reason. Never
        raises for a bad route, a blocked corridor or an impossible start.
    """
    return _plan(request, None)


def replan_path(previous: PlanResult, request: PlanRequest) -> PlanResult:
    """Plan again (new start pose, new obstacles) reusing what ``previous`` computed.

    Falls back to a fresh plan when the route, vehicle width or parameters differ, or
    when ``previous`` failed before its DP. The path equals that of
    ``plan_path(request)``.
    """
    if not _compatible(previous, request):
        return _plan(request, None)
    return _plan(request, previous)


def _compatible(previous: PlanResult | None, request: PlanRequest) -> bool:
    if previous is None or previous.dp is None or previous.cells is None:
        return False
    old = previous.request
    return (
        old.params == request.params
        and float(old.vehicle_width_m) == float(request.vehicle_width_m)
        and old.waypoints_m.shape == request.waypoints_m.shape
        and old.widths_m.shape == request.widths_m.shape
        and bool(np.array_equal(old.waypoints_m, request.waypoints_m))
        and bool(np.array_equal(old.widths_m, request.widths_m))
        and old.goal_heading_rad == request.goal_heading_rad
    )


def _check_request(request: PlanRequest) -> str | None:
    """Reasons to refuse a request before any geometry (route checks are prepare_route's)."""
    pose = request.start_pose
    vals = (pose.x_m, pose.y_m, pose.heading_rad, pose.speed_m_s)
    if not all(math.isfinite(float(v)) for v in vals):
        return f"start pose must be finite, got x={pose.x_m}, y={pose.y_m}, heading={pose.heading_rad}, speed={pose.speed_m_s}"
    if pose.speed_m_s < 0:
        return f"start speed must be >= 0 m/s, got {pose.speed_m_s:g}"
    w = float(request.vehicle_width_m)
    if not (math.isfinite(w) and w > 0):
        return f"vehicle width must be > 0 m, got {w:g}"
    lim = request.limits
    for name in ("max_speed_m_s", "max_tangential_accel_m_s2", "max_radial_accel_m_s2"):
        v = float(getattr(lim, name))
        if not (math.isfinite(v) and v > 0):
            return f"limits.{name} must be > 0, got {v:g}"
    g = float(request.goal_speed_m_s)
    if not (math.isfinite(g) and 0 <= g <= lim.max_speed_m_s):
        return f"goal speed must be in 0..{lim.max_speed_m_s:g} m/s, got {g:g}"
    for i, ob in enumerate(request.obstacles):
        cx, cy = ob.center_m
        if not all(math.isfinite(float(v)) for v in (cx, cy, ob.radius_m)) or ob.radius_m <= 0:
            return f"obstacle {i + 1}: centre must be finite and radius > 0, got {ob}"
    return None


def _length_scale(route: Route) -> float:
    """L_ref: ||w1 - wN|| (the paper's ||s - t||), or the centre-line length for a loop."""
    wp = route.waypoints_m
    chord = float(np.linalg.norm(wp[-1] - wp[0]))
    line = float(np.sum(np.linalg.norm(np.diff(wp, axis=0), axis=1)))
    return chord if chord >= 0.01 * line else max(line, 1e-6)


def _cost_model(route: Route, params: PlannerParams) -> CostModel:
    cl, cc, ck = params.weights
    return CostModel(
        weight_length=cl,
        weight_clearance=cc,
        weight_curvature=ck,
        length_scale_m=_length_scale(route),
        clearance_scale_m=0.5 * float(np.max(route.widths_m)),
        kappa_max_1_m=params.kappa_max_1_m,
        **_SHARES,
    )


# Bounds of a corner's alpha / beta as fractions of its segments: half of a segment
# shared by two curves, the whole of the first and last (no curve at s or t): the
# HALF allocation of companion.plan.smooth (PlannerParams.smoothing_allocation).
_SHARES = dict(share_in=0.5, share_out=0.5, first_share=1.0, last_share=1.0)


def _pair_cost(checker, p: np.ndarray, q: np.ndarray, model: CostModel) -> np.ndarray:
    """E for every gate pair p[a] -> q[b], shape (A, B)."""
    d = q[None, :, :] - p[:, None, :]
    length = np.hypot(d[..., 0], d[..., 1])
    clearance = np.asarray(checker.clearance_pairs(p, q), float)
    return segment_costs(length, clearance, model)


def _constraint_points(checker, points: list[np.ndarray]) -> list[np.ndarray | None]:
    """Per inner stage, the reflex boundary vertex (pivot) nearest each gate, for K.

    The smoother keeps every corner curve clear of the boundary vertices in its
    control triangle; the DP's curvature term models the nearest one (see
    :func:`companion.plan.dp.least_max_curvature`), so that a gate hugging a pivot
    is charged the tight curve it will get.
    """
    reflex = np.asarray(checker.reflex_vertices_m, float).reshape(-1, 2)
    out: list[np.ndarray | None] = [None] * len(points)
    if reflex.shape[0] == 0:
        return out
    for i in range(1, len(points) - 1):
        g = points[i]
        d2 = (g[:, None, 0] - reflex[None, :, 0]) ** 2 + (g[:, None, 1] - reflex[None, :, 1]) ** 2
        out[i] = reflex[np.argmin(d2, axis=1)]
    return out


def _pairs_near(points: list[np.ndarray], circles, h: float) -> np.ndarray:
    """For every pair of consecutive stages: does a circle come within h of the bounding
    box of the two stages' gates? (Beyond h an added or removed obstacle changes neither
    a segment's feasibility nor its proximity penalty.)"""
    n = len(points)
    if n < 2 or not circles:
        return np.zeros(max(n - 1, 0), dtype=bool)
    lo = np.array([p.min(axis=0) for p in points])
    hi = np.array([p.max(axis=0) for p in points])
    lo = np.minimum(lo[:-1], lo[1:])  # (n - 1, 2): the box of both stages' gates
    hi = np.maximum(hi[:-1], hi[1:])
    c = np.asarray(circles, float)
    dx = np.maximum(0.0, np.maximum(lo[:, None, 0] - c[None, :, 0], c[None, :, 0] - hi[:, None, 0]))
    dy = np.maximum(0.0, np.maximum(lo[:, None, 1] - c[None, :, 1], c[None, :, 1] - hi[:, None, 1]))
    return np.any(np.hypot(dx, dy) - c[None, :, 2] < h * (1 + 1e-9) + 1e-9, axis=1)


def _same_stage(a, b) -> bool:
    return a is b or (a.key == b.key and bool(np.array_equal(a.points_m, b.points_m)))


def _plan(request: PlanRequest, previous: PlanResult | None) -> PlanResult:
    bad = _check_request(request)
    if bad:
        return _infeasible(request, bad)
    params = request.params
    pose = request.start_pose
    if previous is not None:
        route, cells = previous.route, previous.cells
    else:
        prepared = _prepare(request)
        if isinstance(prepared, str):
            return _infeasible(request, prepared)
        route, cells = prepared
    inflated = tuple(o.inflated(request.grow_m) for o in request.obstacles)
    checker = _make_checker(cells, inflated, previous)
    partial = dict(route=route, cells=cells, inflated_obstacles=inflated, checker=checker)
    start_xy = np.array([pose.x_m, pose.y_m])
    notes: list[str] = []
    snapped = _snap_start(checker, start_xy, params.start_snap_m)
    if snapped is not None:
        notes.append(
            f"start moved {float(np.linalg.norm(snapped - start_xy)):.2f} m into the corridor "
            f"shrunk for the vehicle's body, to ({snapped[0]:.2f}, {snapped[1]:.2f}) m"
        )
        start_xy = snapped
        partial["notes"] = tuple(notes)
    where = _start_problem(checker, start_xy, inflated)
    if where:
        return _escape(request, previous, checker, where, partial)
    return _plan_from(request, previous, start_xy, float(pose.heading_rad), partial)


def _plan_from(
    request: PlanRequest,
    previous: PlanResult | None,
    start_xy: np.ndarray,
    heading_rad: float,
    partial: dict,
    lead: LeadIn | None = None,
) -> PlanResult:
    """Stages, segment costs, DP, smoothing, trajectory and verification from ``start_xy``.

    ``lead``: an escape lead-in from the vehicle's pose to ``start_xy`` (see
    :func:`_escape`), put in front of the trajectory; the part from ``start_xy`` is
    verified as any plan, the lead-in against the bare body only.
    """
    params = request.params
    route, cells, checker = partial["route"], partial["cells"], partial["checker"]
    inflated = partial["inflated_obstacles"]
    stages = _build_stages(request, cells, start_xy, inflated, checker, heading_rad)
    if isinstance(stages, str):
        return _infeasible(request, stages, **partial)
    partial["stages"] = stages
    model = _cost_model(route, params)
    points = [np.asarray(s.points_m, float).reshape(-1, 2) for s in stages]
    n = len(points)

    # Segment costs, reusing unchanged pairs of the previous plan.
    old_pairs: dict = {}
    changed: list[tuple[float, float, float]] = []
    if previous is not None and previous.dp is not None:
        for j in range(len(previous.stages) - 1):
            key = (previous.stages[j].key, previous.stages[j + 1].key)
            old_pairs[key] = (previous.stages[j], previous.stages[j + 1], previous.edge_costs[j])
        old_c = {(o.center_m[0], o.center_m[1], o.radius_m) for o in previous.inflated_obstacles}
        new_c = {(o.center_m[0], o.center_m[1], o.radius_m) for o in inflated}
        changed = sorted(old_c ^ new_c)
    edges: list[np.ndarray] = []
    reused_edge = np.zeros(max(n - 1, 0), dtype=bool)
    near = _pairs_near(points, changed, model.clearance_scale_m) if old_pairs else None
    for j in range(n - 1):
        hit = old_pairs.get((stages[j].key, stages[j + 1].key))
        if (
            hit is not None
            and _same_stage(hit[0], stages[j])
            and _same_stage(hit[1], stages[j + 1])
            and not near[j]
        ):
            edges.append(hit[2])
            reused_edge[j] = True
        else:
            edges.append(_pair_cost(checker, points[j], points[j + 1], model))
    pairs_recomputed = int(n - 1 - reused_edge.sum())

    # DP, reusing the tables ahead of the first change (aligned from the goal).
    reuse_from = None
    if previous is not None and previous.dp is not None:
        old = previous.stages
        offset = len(old) - n
        # V_i is reusable when stages i-1 .. n-1 and segment costs E_(i-1) .. E_(n-2)
        # are unchanged (aligned from the goal).
        if n - 1 + offset >= 0 and _same_stage(stages[n - 1], old[n - 1 + offset]):
            i = n - 1
            while i >= 1:
                j = i - 1
                if (
                    j + offset < 0
                    or not reused_edge[j]
                    or (j == 0) != (j + offset == 0)
                    or not _same_stage(stages[j], old[j + offset])
                ):
                    break
                reuse_from = i
                i -= 1
    dp = solve_dp(
        points,
        edges,
        model,
        reuse=previous.dp if reuse_from is not None else None,
        reuse_from=reuse_from,
        constraints=_constraint_points(checker, points),
    )
    partial.update(
        dp=dp,
        edge_costs=tuple(edges),
        model=model,
        stages_recomputed=dp.stages_recomputed,
        segment_pairs_recomputed=pairs_recomputed,
    )
    if dp.status is not PlanStatus.OK:
        blocked = dp.blocked_stage if dp.blocked_stage is not None else n - 1
        return _infeasible(
            request,
            _blocked_reason(cells, stages, blocked, inflated),
            **partial,
        )
    nodes = np.asarray(dp.nodes_m)
    terms = _cost_terms(points, edges, dp.gate_indices, model, dp.cost)
    smoothed = _smooth(
        request, nodes, checker, inflated, previous.smoothed if previous is not None else None
    )
    if isinstance(smoothed, str):
        return _infeasible(request, smoothed, **partial)
    path, samples, turning, repair_notes = smoothed
    if repair_notes:
        partial["notes"] = (*partial.get("notes", ()), *repair_notes)
    pose, lim = request.start_pose, request.limits
    v0 = min(float(pose.speed_m_s), lim.max_speed_m_s)
    vf = float(request.goal_speed_m_s)
    if lead is None:
        cap = _narrow_cap(checker, samples, params, lim.max_tangential_accel_m_s2)
        trajectory = trajectory_from_samples(samples, lim, v0_m_s=v0, vf_m_s=vf, v_cap_m_s=cap)
        unsafe = _verify(checker, trajectory)
    else:
        # the part from the free point exactly as any plan; then the whole, led in
        unsafe = _verify(checker, trajectory_from_samples(samples, lim, v0_m_s=v0, vf_m_s=vf))
        joined, cap = _with_lead_in(lead, samples, params.escape_speed_m_s)
        cap = np.minimum(cap, _narrow_cap(checker, joined, params, lim.max_tangential_accel_m_s2))
        trajectory = trajectory_from_samples(joined, lim, v0_m_s=v0, vf_m_s=vf, v_cap_m_s=cap)
        partial["lead_in_m"] = lead.length_m
    partial.update(cost=dp.cost, cost_terms=terms, gate_indices=dp.gate_indices, smoothed=path)
    if unsafe:
        return _infeasible(request, unsafe, **partial)
    return PlanResult(
        status=PlanStatus.OK,
        reason=None,
        request=request,
        primitive_path_m=frozen_array(nodes),
        trajectory=trajectory,
        turning_points_m=frozen_array(np.asarray(turning, float).reshape(-1, 2)),
        **partial,
    )


def _cost_terms(points, edges, gates, model: CostModel, total: float) -> tuple[float, float, float]:
    """The (length, clearance, curvature) parts of the optimal cost ``total``."""
    nodes = np.array([p[g] for p, g in zip(points, gates, strict=True)])
    seg = np.diff(nodes, axis=0)
    t_len = (
        model.weight_length * float(np.sum(np.hypot(seg[:, 0], seg[:, 1]))) / model.length_scale_m
    )
    e_sum = float(sum(e[gates[j], gates[j + 1]] for j, e in enumerate(edges)))
    t_clear = e_sum - t_len
    return (t_len, t_clear, total - e_sum)


def blocking_obstacles(result: PlanResult, obstacles, *, from_s_m: float = 0.0) -> tuple[int, ...]:
    """Indices of the obstacles (as they are, not grown) that the path runs into.

    An obstacle blocks when, grown by ``result.request.grow_m``, it comes closer than
    its radius to any piece of the sampled path at or beyond arc length ``from_s_m``
    (the vehicle's progress); on an escape lead-in (``result.lead_in_m``), grown by
    half the vehicle width only (the bare body, as the lead-in was planned). Cheap: a
    bounding-box filter, then vectorised point-to-segment distances.
    """
    traj = result.trajectory
    obs = list(obstacles)
    if not obs or traj.s_m.size < 2:
        return ()
    k0 = max(0, int(np.searchsorted(traj.s_m, from_s_m, side="right")) - 1)
    xy = traj.xy_m[k0:]
    if xy.shape[0] < 2:
        return ()
    grow = result.request.grow_m
    c = np.array([[o.center_m[0], o.center_m[1], o.radius_m + grow] for o in obs], float)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    near = (
        (c[:, 0] + c[:, 2] >= lo[0])
        & (c[:, 0] - c[:, 2] <= hi[0])
        & (c[:, 1] + c[:, 2] >= lo[1])
        & (c[:, 1] - c[:, 2] <= hi[1])
    )
    out = []
    p, d = xy[:-1], np.diff(xy, axis=0)
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-18)
    lead = float(result.lead_in_m)
    if lead > 0.0:  # pieces on the lead-in: the bare body
        on_lead = traj.s_m[k0 + 1 :] <= lead + 1e-9
        less = np.where(on_lead, grow - 0.5 * float(result.request.vehicle_width_m), 0.0)
    for i in np.flatnonzero(near):
        w = c[i, :2] - p
        t = np.clip(np.einsum("ij,ij->i", w, d) / dd, 0.0, 1.0)
        gap = np.hypot(w[:, 0] - t * d[:, 0], w[:, 1] - t * d[:, 1])
        if np.any(gap < (c[i, 2] if lead <= 0.0 else c[i, 2] - less)):
            out.append(int(i))
    return tuple(out)


def path_blocked(result: PlanResult, obstacles, *, from_s_m: float = 0.0) -> bool:
    """Does any of ``obstacles`` (not grown) intersect the remaining path? (replan trigger)."""
    return bool(blocking_obstacles(result, obstacles, from_s_m=from_s_m))


# ---------------------------------------------------------------------------
# The parts other modules provide (route cells and checks: H2; smoothing: H3)
# ---------------------------------------------------------------------------


def _prepare(request: PlanRequest):
    """(shrunk route, cells) or a reason."""
    from companion.plan.cells import decompose_route
    from companion.plan.route import prepare_route

    prepared = prepare_route(
        request.waypoints_m,
        request.widths_m,
        vehicle_width_m=float(request.vehicle_width_m),
        margin_m=request.params.safety_margin_m,
    )
    if not prepared.ok:
        return prepared.reason
    cells = decompose_route(prepared.route)
    if not cells.ok:
        return cells.reason
    return prepared.route, cells


def _make_checker(cells, inflated, previous: PlanResult | None = None):
    from companion.plan.clearance import SegmentChecker

    if previous is not None and previous.checker is not None and previous.cells is cells:
        return previous.checker.with_obstacles(inflated)
    return SegmentChecker(cells, inflated)


def _snap_start(checker, start_xy: np.ndarray, snap_m: float) -> np.ndarray | None:
    """A point just inside S near a start that lies at most ``snap_m`` outside it, else None.

    A pose estimate near the shrunk corridor's edge (0.2 m of position noise, a path
    that touches a pivot) may fall just outside; planning from the nearest point of
    S is what the vehicle would do anyway, and keeps it within the safety margin.
    """
    if snap_m <= 0 or bool(checker.in_region(start_xy[None, :])[0]):
        return None
    import shapely
    import shapely.ops

    region = checker.region
    p = shapely.Point(float(start_xy[0]), float(start_xy[1]))
    q = np.asarray(shapely.ops.nearest_points(region.boundary, p)[0].coords[0], float)
    d = float(np.linalg.norm(q - start_xy))
    if d > snap_m or d == 0.0:
        return None
    inward = (q - start_xy) / d
    for eps in (1e-3, 1e-2, 5e-2):
        cand = q + eps * inward
        if bool(checker.in_region(cand[None, :])[0]):
            return cand
    return None


def _start_problem(checker, start_xy: np.ndarray, inflated) -> str | None:
    """Why the start cannot be planned from (outside the shrunk corridor, in an obstacle)."""
    x, y = float(start_xy[0]), float(start_xy[1])
    if not bool(checker.in_region(start_xy[None, :])[0]):
        return (
            f"start ({x:.2f}, {y:.2f}) m is outside the corridor shrunk for the vehicle's body "
            f"(half the vehicle width plus the safety margin from each edge)"
        )
    for i, ob in enumerate(inflated):
        if math.hypot(x - ob.center_m[0], y - ob.center_m[1]) <= ob.radius_m:
            return (
                f"start ({x:.2f}, {y:.2f}) m is inside obstacle {i + 1} at "
                f"({ob.center_m[0]:.2f}, {ob.center_m[1]:.2f}) m (grown to {ob.radius_m:.2f} m)"
            )
    return None


#: Escape lead-ins tried (best first) before giving up on a start that is not free.
_ESCAPE_TRIES = 3


def _escape(request: PlanRequest, previous, checker, where: str, partial: dict) -> PlanResult:
    """Plan from a start that is not free (``where`` says why): lead in, then plan.

    A start inside an obstacle's grown margin or outside the shrunk corridor S (by more
    than ``start_snap_m``, even beyond the corridor's edge) whose bare body is clear is
    planned from a free point q reached by a drivable lead-in
    (:func:`companion.plan.escape.lead_ins`: the vehicle's heading, a turn at
    ``min_turn_radius_m``, a straight; at most ``escape_max_m`` long, the bare body
    clear) and driven at no more than ``escape_speed_m_s`` until q. The path from q
    starts along the lead-in's final heading and is verified as any plan. A body that
    overlaps an obstacle is a stop, and so is a start with no clear lead-in.
    """
    from companion.plan.escape import body_overlap, lead_ins, start_gaps

    params = request.params
    pose = request.start_pose
    p = np.array([pose.x_m, pose.y_m])
    if not params.escape_max_m > 0.0:
        return _infeasible(request, where, **partial)
    half = 0.5 * float(request.vehicle_width_m)
    bare = np.array(
        [[o.center_m[0], o.center_m[1], o.radius_m] for o in request.obstacles], float
    ).reshape(-1, 3)
    partial = {k: v for k, v in partial.items() if k != "notes"}  # the snap does not apply
    hit = body_overlap(p, bare, half)
    if hit is not None:
        cx, cy, r = bare[hit]
        return _infeasible(
            request,
            f"the vehicle's body at ({p[0]:.2f}, {p[1]:.2f}) m overlaps obstacle {hit + 1} at "
            f"({cx:.2f}, {cy:.2f}) m (radius {r:.2f} m): its centre is "
            f"{math.hypot(p[0] - cx, p[1] - cy):.2f} m away, less than the radius plus half "
            f"the vehicle width ({r + half:.2f} m); stopped",
            **partial,
        )
    leads = lead_ins(
        p,
        float(pose.heading_rad),
        is_free=checker.inside,
        circles_m=bare,
        half_width_m=half,
        margin_m=params.safety_margin_m,
        radius_m=params.min_turn_radius_m,
        max_length_m=params.escape_max_m,
        spacing_m=params.sample_spacing_m,
    )
    if not leads:
        return _infeasible(
            request,
            f"{where}; no way out: no lead-in (a turn of radius {params.min_turn_radius_m:g} m "
            f"then straight, at most {params.escape_max_m:g} m) reaches free space with the "
            "vehicle's body clear of the obstacles",
            **partial,
        )
    import shapely

    outside = float(checker.region.distance(shapely.Point(float(p[0]), float(p[1]))))
    why = []
    if outside > 0.0:
        edge = " (beyond the corridor's edge)" if outside > request.grow_m else ""
        why.append(
            f"start {outside:.1f} m outside the corridor shrunk for the vehicle's body{edge}"
        )
    gaps = start_gaps(p, bare, half)
    for i, o in enumerate(request.obstacles):
        depth = float(params.safety_margin_m - gaps[i])
        if depth >= 0.0:
            why.append(
                f"start {depth:.2f} m inside the grown margin of obstacle {i + 1} at "
                f"({o.center_m[0]:.2f}, {o.center_m[1]:.2f}) m (the body clear by "
                f"{gaps[i]:.2f} m)"
            )
    first = None
    for lead in leads[:_ESCAPE_TRIES]:
        q = lead.end_m
        turn = math.degrees(lead.turn_rad)
        how = f", turning {abs(turn):.0f} deg {'left' if turn > 0 else 'right'}" if turn else ""
        note = (
            f"{'; '.join(why)}: planning {'back in' if outside > 0.0 else 'out'} from "
            f"({q[0]:.2f}, {q[1]:.2f}) m at <= {params.escape_speed_m_s:g} m/s "
            f"(a {lead.length_m:.1f} m lead-in{how})"
        )
        got = _plan_from(
            request,
            previous,
            q,
            lead.end_heading_rad,
            dict(partial, notes=(note,)),
            lead=lead,
        )
        if got.ok:
            return got
        if first is None:
            first = dataclasses.replace(
                got,
                reason=f"{where}; planning from the free point ({q[0]:.2f}, {q[1]:.2f}) m "
                f"failed: {got.reason}",
            )
    return first


def _narrow_cap(checker, samples, params, decel_m_s2: float) -> np.ndarray:
    """The narrow-passage speed cap on each sample (:mod:`companion.plan.narrow`), m/s."""
    from companion.plan.narrow import narrow_speed_cap

    return narrow_speed_cap(
        np.stack([samples.x_m, samples.y_m], axis=1),
        samples.heading_rad,
        samples.s_m,
        circles_m=checker.obstacles_m[[not o.moving for o in checker.obstacles]],
        edges_m=checker.boundary_edges_m,
        room_m=params.narrow_room_m,
        speed_m_s=params.narrow_speed_m_s,
        reaction_s=params.narrow_reaction_s,
        decel_m_s2=decel_m_s2,
    )


def _with_lead_in(lead: LeadIn, samples, speed_cap_m_s: float):
    """The samples of ``lead`` followed by ``samples`` (the path from its end), and the
    speed cap per sample (``speed_cap_m_s`` up to and including the join, inf after)."""
    from companion.plan.smooth import PathSamples

    n = lead.s_m.size - 1  # the lead-in's last sample is the path's first
    off = lead.length_m
    limit = np.array(samples.limit_curvature_1_m, float)
    limit[0] = max(limit[0], float(lead.limit_curvature_1_m[-1]))
    turning = np.asarray(samples.turning_indices, int)
    joined = PathSamples(
        s_m=np.concatenate([lead.s_m[:-1], off + samples.s_m]),
        x_m=np.concatenate([lead.x_m[:-1], samples.x_m]),
        y_m=np.concatenate([lead.y_m[:-1], samples.y_m]),
        heading_rad=np.concatenate([lead.heading_rad[:-1], samples.heading_rad]),
        curvature_1_m=np.concatenate([lead.curvature_1_m[:-1], samples.curvature_1_m]),
        limit_curvature_1_m=np.concatenate([lead.limit_curvature_1_m[:-1], limit]),
        corner_index=np.concatenate([np.full(n, -1), samples.corner_index]),
        turning_indices=np.where(turning >= 0, turning + n, -1),
    )
    cap = np.full(joined.s_m.size, math.inf)
    cap[: n + 1] = speed_cap_m_s
    return joined, cap


def _build_stages(
    request: PlanRequest, cells, start_xy, inflated, checker, heading_rad: float | None = None
):
    """The channel's stages from ``start_xy`` along ``heading_rad`` (default: the start
    pose's heading), or a reason."""
    from companion.plan.stages import build_stages

    if heading_rad is None:
        heading_rad = request.start_pose.heading_rad
    p = request.params
    channel = build_stages(
        cells,
        start_xy=start_xy,
        start_heading_rad=float(heading_rad),
        goal_heading_rad=request.goal_heading_rad,
        obstacles=inflated,
        edges_per_cell=p.edges_per_cell,
        gate_spacing_m=p.gate_spacing_m,
        max_gates_per_edge=p.max_gates_per_edge,
        heading_segment_m=p.heading_segment_m,
        heading_gates=p.heading_gates,
        checker=checker,
    )
    if not channel.ok:
        return channel.reason
    return channel.stages


def _describe_stage(cells, stage) -> str:
    kind = str(getattr(stage, "kind", "stage"))
    if kind == "goal":
        return "the goal"
    if kind == "start":
        return "the start"
    if kind == "obstacle" and getattr(stage, "obstacles", ()):
        c = stage.obstacles[0]
        return (
            f"the cutting edge through the obstacle at ({c.center_m[0]:.1f}, {c.center_m[1]:.1f}) m"
        )
    k = int(getattr(stage, "k", -1))
    if 0 <= k < len(cells.cells):
        cell = cells.cells[k]
        if cell.waypoint is not None:
            return f"the {kind.replace('_', ' ')} stage at waypoint {cell.waypoint + 1}"
        return f"the {kind.replace('_', ' ')} stage on leg {cell.leg + 1}"
    return f"the {kind.replace('_', ' ')} stage"


def _blocked_reason(cells, stages, blocked: int, inflated) -> str:
    """'corridor blocked ...' naming the two stages and the obstacles between them."""
    a, b = stages[max(blocked - 1, 0)], stages[blocked]
    pts = np.vstack([a.points_m, b.points_m])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    near = [
        i
        for i, o in enumerate(inflated)
        if lo[0] - o.radius_m <= o.center_m[0] <= hi[0] + o.radius_m
        and lo[1] - o.radius_m <= o.center_m[1] <= hi[1] + o.radius_m
    ]
    who = ""
    if near:
        who = (
            " (in the way: "
            + ", ".join(
                f"obstacle {i + 1} at ({inflated[i].center_m[0]:.1f}, {inflated[i].center_m[1]:.1f})"
                f" m, grown to radius {inflated[i].radius_m:.2f} m"
                for i in near
            )
            + ")"
        )
    return (
        f"corridor blocked: no collision-free segment from {_describe_stage(cells, a)} "
        f"reaches {_describe_stage(cells, b)}{who}"
    )


def _smooth(request: PlanRequest, nodes: np.ndarray, checker, inflated, reuse=None):
    """(smoothed path, its samples, turning points, repair notes) or a reason.

    ``reuse``: the previous plan's smoothed path; its unchanged corners (same three
    nodes, same position, same obstacles near them) and their samples are taken as
    they are, which gives the same numbers as solving and sampling them again.

    Every corner whose sampled curve is not clear by the verification's own test (a
    sample outside S, a chord more than ``VERIFY_OBSTACLE_TOL_M`` into a grown
    obstacle), or that no curve fits, is shrunk towards its node until it is
    (:func:`companion.plan.smooth.repair_corners`): the primitive path's corner, which
    the DP found clear, is the last resort, driven at the low speed its curvature
    allows. The notes name each repaired corner.
    """
    from companion.plan.smooth import repair_corners, smooth_path

    path = smooth_path(
        nodes,
        boundary_points_m=checker.reflex_vertices_m,
        obstacles=inflated,
        allocation=str(request.params.smoothing_allocation),
        reuse=reuse,
    )
    repaired = repair_corners(
        path,
        spacing_m=request.params.sample_spacing_m,
        in_region=checker.in_region,
        obstacles_m=checker.obstacles_m,
        tolerance_m=VERIFY_OBSTACLE_TOL_M,
        boundary_points_m=checker.reflex_vertices_m,
    )
    path = repaired.path
    if not path.ok or repaired.samples is None:
        return f"the primitive path cannot be smoothed: {path.reason}"
    turning = [c.turning_point_m for c in path.corners if not c.is_straight]
    notes = tuple(r.describe() for r in repaired.repairs)
    return path, repaired.samples, np.asarray(turning, float).reshape(-1, 2), notes


#: How far a piece of the sampled path may reach into a grown obstacle, m: a
#: millimetre, inside the safety margin the obstacles were grown by (the verification's
#: slack, and the smoothing repair's target).
VERIFY_OBSTACLE_TOL_M = 1e-3


def _verify(
    checker, trajectory: Trajectory, obstacle_tol_m: float = VERIFY_OBSTACLE_TOL_M
) -> str | None:
    """Why the sampled path is unsafe: a sample outside S, or a piece into a grown obstacle.

    Samples are at most 0.5 m apart; a chord between two samples of a curve that
    touches a boundary vertex (an active constraint of the smoothing) may graze that
    vertex by its sagitta, so S is judged on the samples, and the pieces between
    samples by their distance to the grown obstacles, with ``obstacle_tol_m`` of
    slack (a millimetre, inside the safety margin the obstacles were grown by).
    """
    xy = trajectory.xy_m
    if xy.shape[0] < 2:
        return "the smoothed path has fewer than two samples"
    inside = np.asarray(checker.in_region(xy), bool)
    if not inside.all():
        k = int(np.flatnonzero(~inside)[0])
        return (
            f"the smoothed path leaves the corridor near ({xy[k, 0]:.2f}, {xy[k, 1]:.2f}) m "
            f"(s = {trajectory.s_m[k]:.1f} m); refusing an unsafe path"
        )
    obs = np.asarray(checker.obstacles_m, float).reshape(-1, 3)
    if obs.shape[0]:
        p, d = xy[:-1], np.diff(xy, axis=0)
        dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-18)
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        for cx, cy, r in obs:
            if cx + r < lo[0] or cx - r > hi[0] or cy + r < lo[1] or cy - r > hi[1]:
                continue
            wx, wy = cx - p[:, 0], cy - p[:, 1]
            t = np.clip((wx * d[:, 0] + wy * d[:, 1]) / dd, 0.0, 1.0)
            gap = np.hypot(wx - t * d[:, 0], wy - t * d[:, 1]) - r
            if gap.min() < -obstacle_tol_m:
                k = int(np.argmin(gap))
                return (
                    f"the smoothed path runs into the obstacle at ({cx:.2f}, {cy:.2f}) m near "
                    f"({xy[k, 0]:.2f}, {xy[k, 1]:.2f}) m (s = {trajectory.s_m[k]:.1f} m); "
                    "refusing an unsafe path"
                )
    return None
