"""The velocity-obstacle manoeuvre: one velocity per decision period (paper Sec. 4).

:func:`choose_velocity` samples the admissible velocities of the next step
(:mod:`.admissible`), costs every candidate against every moving track, the static
circles, the corridor's side edges, the attractor and the static plan's velocity
(:mod:`.params` has the cost), and returns the choice as a :class:`VODecision`.

Selection, safety first:

1. A candidate is *blocked* when it is inside a moving track's cone with a time to
   collision within ``horizon_s``; or when its straight motion comes within the body's
   clearance of a static circle or a corridor edge within its stopping distance
   ``v' dt + v'^2 / (2 at_max)`` (held for one period, then braked); or when turning to
   its heading on the spot would swing a corner onto an edge. Circles grow by half the
   body's diagonal (it may turn while passing); an edge needs ``hl |sin a| + hw |cos a|``
   at heading ``a`` to it (half the width along a wall, half the length facing it).
2. If some candidate is not blocked, the cheapest of those is commanded
   (``CLEAR`` when no moving cone blocks any candidate, ``AVOIDING`` otherwise).
3. If every candidate is blocked, the braking, middle and fastest rows are judged as the
   manoeuvres they start (:mod:`.profiles`: brake to a stop, hold, accelerate away, each
   steering on; a braking candidate that steers pulls off once turned) by their first
   collision with the body itself (margins given up) over the horizon. The vehicle
   brakes: the bottom of the speed window (at_max dt below the speed now), steering to
   the heading whose first collision is the latest (``BRAKING``). Stopping must never be
   what causes the collision: when a faster candidate delays the first collision by more
   than ``escape_gain_s`` (a track closing from behind or across), that one is taken
   (``ESCAPING``).

Side hysteresis: for each engaged track (time to possible collision at the velocity
held now below ``side_memory_s``, and closing) the decision records on which side the
chosen relative velocity passes it (+1 the vehicle goes left of it, -1 right). In the
next decision, candidates that would switch to the other side of a remembered, still
engaged track *through its cone* (the relative velocity swinging across the line of
sight in front) pay ``side_switch_cost``; so a head-on track is passed on the side first
chosen unless that side becomes blocked (a blocked side is never forced). Switching
round behind a track, or by slowing to let it draw ahead, crosses no cone and is free;
a track that is passed, or no longer closing in soon, is forgotten.

The paper's selection is the unconstrained least cost; the blocking rule above is
added so that a velocity with a counted collision is never chosen while one without
exists, whatever the weights.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from companion.avoid.admissible import AdmissibleSet, admissible_set
from companion.avoid.cones import (
    edge_hit_times,
    edges_passed,
    grown_radius,
    passing_terms,
    velocity_obstacles,
)
from companion.avoid.params import VOParams
from companion.avoid.profiles import first_collision_s, profile_positions
from companion.avoid.types import MovingTracks, StaticScene, VehicleModel
from companion.plan.types import Pose

__all__ = ["VOStatus", "VODecision", "choose_velocity"]

_EMPTY_SCENE = StaticScene()
_DEFAULT_PARAMS = VOParams()


class VOStatus(enum.StrEnum):
    """What the manoeuvre decided (an expected outcome, not an error)."""

    CLEAR = "clear"  # no moving cone blocks any admissible velocity
    AVOIDING = "avoiding"  # some are blocked; an unblocked one was chosen
    BRAKING = "braking"  # all blocked: bottom of the speed window, latest collision
    ESCAPING = "escaping"  # all blocked, and braking would collide sooner


@dataclasses.dataclass(frozen=True, eq=False)
class VODecision:
    """One decision of :func:`choose_velocity`.

    Attributes
    ----------
    status : VOStatus
    speed_m_s : commanded speed (the end of the step), m/s
    heading_rad : commanded heading, ENU rad
    yaw_rate_rad_s : heading change / dt, rad/s
    side : +1 the vehicle passes its most pressing track on the left, -1 right, 0 none
    min_ttc_s : first collision time of the chosen velocity (any obstacle), s (inf: none)
    chosen : (row, column) of the choice in the grid
    grid : the admissible set (for plots)
    cost : (nt, nr) total cost of each candidate
    blocked : (nt, nr) bool, candidates with a counted collision
    ttc_s : (nt, nr) first collision time of each candidate (tracks, circles, edges), s
    track_ids : (O,) ids of the tracks, in input order
    track_sides : (O,) int8 side remembered for each track (0: not engaged, or passed)
    track_ttc_s : (O,) time to collision of the choice with each track, s (inf: none)
    manoeuvre_ttc_s : (nt, nr) when every candidate is blocked, the first real collision of
        the candidates of the braking, middle and fastest rows continued as the manoeuvres
        they start (:mod:`.profiles`), s (NaN in the rows not judged); else shape (0, 0)
    reason : short human-readable explanation
    """

    status: VOStatus
    speed_m_s: float
    heading_rad: float
    yaw_rate_rad_s: float
    side: int
    min_ttc_s: float
    chosen: tuple[int, int]
    grid: AdmissibleSet
    cost: np.ndarray
    blocked: np.ndarray
    ttc_s: np.ndarray
    track_ids: np.ndarray
    track_sides: np.ndarray
    track_ttc_s: np.ndarray
    manoeuvre_ttc_s: np.ndarray
    reason: str = ""

    @property
    def velocity_m_s(self) -> np.ndarray:
        """Commanded velocity (east, north), m/s."""
        return self.speed_m_s * np.array([math.cos(self.heading_rad), math.sin(self.heading_rad)])


def _tpc_now(distance_m, radii_m, closing_m_s) -> np.ndarray:
    """(O,) time to possible collision at the velocity held now, s (inf: no relative motion)."""
    gap = np.maximum(np.asarray(distance_m) - radii_m, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(closing_m_s > 1e-9, gap / np.maximum(closing_m_s, 1e-9), np.inf)


def _urgency(tpc_s, horizon_s: float) -> np.ndarray:
    """(O,) weight min(1, H / tpc) of each obstacle (the paper's 1 / tpc, capped)."""
    with np.errstate(divide="ignore"):
        return np.minimum(1.0, horizon_s / np.maximum(tpc_s, 1e-12))


def _cone_cost(margin_rad, urgency, c_in: float, c_out: float, margin_scale: float) -> np.ndarray:
    """(C, O) cost of each candidate against each obstacle (see :mod:`.params`)."""
    theta = margin_rad / margin_scale
    shape = np.where(theta >= 0.0, c_out * np.exp(-np.maximum(theta, 0.0)), c_out - c_in * theta)
    return shape * urgency[None, :]


def _distance_to_segments(point_m: np.ndarray, edges_m: np.ndarray) -> np.ndarray:
    """(E,) distance from a point to each segment, m."""
    p0 = edges_m[:, 0, :]
    seg = edges_m[:, 1, :] - p0
    r = point_m[None, :] - p0
    q = (r * seg).sum(axis=1) / np.maximum((seg * seg).sum(axis=1), 1e-12)
    q = np.minimum(np.maximum(q, 0.0), 1.0)
    d = r - q[:, None] * seg
    return np.hypot(d[:, 0], d[:, 1])


def _through_the_cone(
    a, v, v_now, tracks: MovingTracks, radii, memory_s: float, remembered
) -> np.ndarray:
    """(C, O) the change of relative velocity from now to the candidate crosses the cone.

    Changing sides (passing left of a track instead of right) is only a flip-flop risk when
    the relative velocity w swings across the line of sight *in front* of the vehicle,
    through the cone; swinging round behind, or through w = 0 (slowing to let a track that
    paces the vehicle draw ahead), crosses no cone and is free. The straight change from
    w_now to w_cand meets the line of sight at w*; it counts when w* closes in on the track
    fast enough to meet it within ``memory_s``. A relative velocity on the line of sight
    now (no side yet) counts as on the remembered side.
    """
    b = tracks.centers_m
    lx, ly = b[:, 0] - a[0], b[:, 1] - a[1]
    dist = np.hypot(lx, ly)
    lx, ly = lx / np.maximum(dist, 1e-12), ly / np.maximum(dist, 1e-12)
    wnx = v_now[0] - tracks.velocities_m_s[:, 0]  # (O,)
    wny = v_now[1] - tracks.velocities_m_s[:, 1]
    wcx = v[:, 0:1] - tracks.velocities_m_s[None, :, 0]  # (C, O)
    wcy = v[:, 1:2] - tracks.velocities_m_s[None, :, 1]
    c_now = lx * wny - ly * wnx
    c_cand = lx * wcy - ly * wcx
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.minimum(np.maximum(c_now / (c_now - c_cand), 0.0), 1.0)
    closing = (lx * wnx + ly * wny) + s * ((lx * wcx + ly * wcy) - (lx * wnx + ly * wny))
    gap = np.maximum(dist - radii, 0.0)
    return (c_now * remembered >= 0) & (c_cand * remembered < 0) & (closing * memory_s > gap)


def _outward_speed(a, v, edges_m) -> np.ndarray:
    """(C,) how fast each velocity heads further out past the edges the vehicle is beyond
    (:func:`.cones.edges_passed`), m/s; 0 for every velocity when it is past none."""
    beyond, inward = edges_passed(a, edges_m)
    if not beyond.any():
        return np.zeros(v.shape[0])
    return np.maximum(-(v @ inward[beyond].T), 0.0).max(axis=1)


def _previous_sides(previous: VODecision | None, ids: np.ndarray) -> np.ndarray:
    """The side remembered for each current track id (0 if none)."""
    out = np.zeros(ids.shape[0], np.int8)
    if previous is None or previous.track_ids.size == 0 or ids.size == 0:
        return out
    order = np.argsort(previous.track_ids, kind="stable")
    sorted_ids = previous.track_ids[order]
    pos = np.clip(np.searchsorted(sorted_ids, ids), 0, sorted_ids.size - 1)
    hit = sorted_ids[pos] == ids
    out[hit] = previous.track_sides[order[pos[hit]]]
    return out


def choose_velocity(
    pose: Pose,
    vehicle: VehicleModel,
    tracks: MovingTracks,
    *,
    attractor_m,
    desired_velocity_m_s,
    scene: StaticScene = _EMPTY_SCENE,
    previous: VODecision | None = None,
    params: VOParams | None = None,
) -> VODecision:
    """The velocity for the next decision period among moving tracks (paper Sec. 4).

    Parameters
    ----------
    pose : Pose
        Vehicle position (m), heading (ENU rad) and speed (m/s) now.
    vehicle : VehicleModel
        Limits (v_max, at_max, ar_max, yaw rate) and body radius (half diagonal), m.
    tracks : MovingTracks
        Moving obstacles: centres, radii, velocities, position sigmas, ids.
    attractor_m : (2,) array_like
        Midpoint of the current cell's leaving barricade, or the goal in the last cell, m.
    desired_velocity_m_s : (2,) array_like
        The static plan's velocity here (speed along its tangent), m/s.
    scene : StaticScene
        Static circles and the corridor's side edges.
    previous : VODecision, optional
        The last decision (side hysteresis follows the tracks by id).
    params : VOParams, optional
        Grid, horizon, margins and weights (defaults if omitted).

    Returns
    -------
    VODecision
    """
    p = params if params is not None else _DEFAULT_PARAMS
    for name in ("x_m", "y_m", "heading_rad", "speed_m_s"):
        if not math.isfinite(getattr(pose, name)):
            raise ValueError(f"pose.{name} must be finite, got {getattr(pose, name)!r}")
    dt, horizon = p.dt_s, p.horizon_s
    grid = admissible_set(
        pose.speed_m_s,
        pose.heading_rad,
        vehicle,
        n_speed=p.n_speed,
        n_heading=p.n_heading,
        dt_s=dt,
        v_min_m_s=p.v_min_m_s,
    )
    nt, nr = grid.shape
    v = grid.velocities_m_s.reshape(-1, 2)
    speed = np.repeat(grid.speeds_m_s, nr)
    a = np.array([pose.x_m, pose.y_m])
    v_max = vehicle.max_speed_m_s

    # -- moving tracks (and the cones of the static circles, obstacles at rest: the O
    # tracks' columns, then the S circles', in one pass)
    radii = grown_radius(
        tracks.radii_m, vehicle.body_radius_m, p.safety_margin_m, tracks.sigmas_m, p.sigma_factor
    )
    circles = scene.circles_m
    n_o, n_s = tracks.n, circles.shape[0]
    r_s = grown_radius(circles[:, 2], vehicle.body_radius_m, p.safety_margin_m)
    radii_all = np.concatenate([radii, r_s])
    obstacle_v = np.concatenate([tracks.velocities_m_s, np.zeros((n_s, 2))])
    cones = velocity_obstacles(
        a,
        v,
        np.concatenate([tracks.centers_m, circles[:, :2]]),
        radii_all,
        obstacle_v,
        tpc_and_side=False,
    )  # (C, O + S)
    counted = cones.inside[:, :n_o] & (cones.tc_s[:, :n_o] <= horizon)  # (C, O)
    blocked_moving = counted.any(axis=1)
    v_now = max(pose.speed_m_s, 0.0) * np.array(
        [math.cos(pose.heading_rad), math.sin(pose.heading_rad)]
    )
    rel_now = v_now[None, :] - obstacle_v  # (O + S, 2)
    tpc_all = _tpc_now(cones.distance_m, radii_all, np.hypot(rel_now[:, 0], rel_now[:, 1]))
    tpc_now = tpc_all[:n_o]
    cone_cost = _cone_cost(
        cones.margin_rad,
        _urgency(tpc_all, horizon),
        p.weight_inside,
        p.weight_outside,
        p.margin_scale_rad,
    )  # (C, O + S)
    cost = cone_cost[:, :n_o].sum(axis=1)
    ttc = cones.tc_s.min(axis=1, initial=np.inf)  # the circles' included

    # -- side hysteresis
    # a track is engaged while it could be met soon; only then is its side held
    engaged = tpc_now <= p.side_memory_s
    prev_sides = np.where(engaged, _previous_sides(previous, tracks.ids), 0)
    if p.side_switch_cost > 0 and np.any(prev_sides):
        switched = _through_the_cone(a, v, v_now, tracks, radii, p.side_memory_s, prev_sides)
        switched &= prev_sides != 0
        cost = cost + p.side_switch_cost * switched.sum(axis=1)

    # -- static circles and corridor edges: blocked within the stopping distance
    at = vehicle.max_tangential_accel_m_s2
    t_stop = dt + speed / (2.0 * at)  # time at speed v' covering v' dt + v'^2 / (2 at)
    blocked = blocked_moving.copy()
    if n_s:
        hit_s = cones.inside[:, n_o:] & (cones.tc_s[:, n_o:] <= t_stop[:, None])
        blocked |= hit_s.any(axis=1)
        cost = cost + p.weight_static * cone_cost[:, n_o:].sum(axis=1)
    edges = scene.edges_m
    edge_dir = scene.edge_directions_rad
    if edges.shape[0]:
        # the body is narrower along a wall than across it: the clearance each candidate
        # needs depends on its heading against each edge (C, E)
        need = np.maximum(
            vehicle.half_extent_m(grid.headings_rad.reshape(-1, 1) - edge_dir[None, :])
            - scene.edge_offset_m,
            0.0,
        )
        te = edge_hit_times(
            a, v, edges, need + p.safety_margin_m, inside_left=scene.edges_inside_left
        )
        blocked |= (te <= t_stop[:, None]).any(axis=1)
        # turning on the spot must not swing a corner onto an edge (into its margin is
        # allowed: a vehicle stopped in the margin facing a wall must be able to turn away)
        need_now = np.maximum(
            vehicle.half_extent_m(pose.heading_rad - edge_dir) - scene.edge_offset_m, 0.0
        )
        d_now = _distance_to_segments(a, edges)
        swings = (d_now[None, :] < need) & (need > need_now[None, :] + 1e-9)
        blocked |= swings.any(axis=1)
        with np.errstate(divide="ignore"):
            je = np.where(te <= horizon, horizon / np.maximum(te, dt) - 1.0, 0.0)
        cost = cost + p.weight_corridor * je.sum(axis=1)
        if scene.edges_inside_left:
            # past an edge (outside the corridor) every velocity that does not head back
            # in is blocked alike: the more it heads out, the more it costs, so that a
            # vehicle braking out there turns back in
            out_speed = _outward_speed(a, v, edges)
            cost = cost + p.weight_corridor * (horizon / dt) * out_speed / v_max
        ttc = np.minimum(ttc, te.min(axis=1))

    # -- attraction and deviation
    to_goal = np.asarray(attractor_m, float).reshape(2) - a
    dist_goal = math.hypot(to_goal[0], to_goal[1])
    v_des = np.asarray(desired_velocity_m_s, float).reshape(1, 2)
    if dist_goal > 1e-9 and p.weight_attraction > 0:
        # progress toward the attractor, no credit beyond the plan's speed
        u = to_goal / dist_goal
        cap = math.hypot(v_des[0, 0], v_des[0, 1])
        cost = cost - p.weight_attraction * np.minimum(v @ u, cap) / v_max
    if p.weight_deviation > 0:
        dv = v - v_des
        cost = cost + p.weight_deviation * np.hypot(dv[:, 0], dv[:, 1]) / v_max

    # a stopped vehicle's candidates all cost the same whatever their heading: break such
    # ties toward the plan's direction (1e-6 does not change any other choice)
    psi_des = math.atan2(v_des[0, 1], v_des[0, 0]) if np.any(v_des) else pose.heading_rad
    cost = cost + 1e-6 * (1.0 - np.cos(grid.headings_rad.reshape(-1) - psi_des))

    # -- selection
    manoeuvre_ttc = np.zeros((0, 0))
    if not blocked.all():
        k = int(np.argmin(np.where(blocked, np.inf, cost)))
        if blocked_moving.any():
            status, reason = VOStatus.AVOIDING, "least cost outside every counted cone"
        else:
            status, reason = VOStatus.CLEAR, "no moving cone reaches the admissible set"
    else:
        # every candidate collides: judge the braking, holding and fastest rows as the
        # manoeuvres they start (brake to a stop / hold / accelerate away, each steering
        # on) by their first collision over the horizon
        rows = np.array(sorted({0, nt // 2, nt - 1}))
        sel = (rows[:, None] * nr + np.arange(nr)[None, :]).reshape(-1)
        times = np.arange(1, int(math.ceil(horizon / dt)) + 1) * dt
        unit = grid.heading_offsets_rad / np.maximum(grid.omega_max_rad_s * dt, 1e-12)[:, None]
        go_after = np.zeros((nt, nr), bool)
        go_after[0] = unit[0] != 0.0  # the braking row: turn away, then pull off
        pts, psi = profile_positions(
            a,
            max(pose.speed_m_s, 0.0),
            pose.heading_rad,
            speed[sel],
            unit.reshape(-1)[sel],
            dt_s=dt,
            n_steps=len(times),
            v_lo=min(p.v_min_m_s, v_max),
            v_hi=v_max,
            max_tangential_accel_m_s2=at,
            max_radial_accel_m_s2=vehicle.max_radial_accel_m_s2,
            max_yaw_rate_rad_s=vehicle.max_yaw_rate_rad_s,
            turn_cap_rad=p.escape_turn_rad,
            go_after_turn=go_after.reshape(-1)[sel],
        )
        # checked every period for the first 2 s, every ~0.25 s after that (a later
        # collision is judged again, more finely, at the next decisions)
        k_all = np.arange(times.size)
        stride = max(1, int(round(0.25 / dt)))
        check = k_all[
            (times <= 2.0 + 1e-9) | ((k_all + 1) % stride == 0) | (k_all == times.size - 1)
        ]
        times, pts, psi = times[check], pts[:, check], psi[:, check]
        # judged against the body itself (no margin, no sigma): in an emergency the margins
        # are what may be given up; the margins break ties between real-collision times
        if edges.shape[0]:
            # parallel edges (a cell's two sides, often) share a direction: each distinct
            # one is computed once
            dirs, which = np.unique(edge_dir, return_inverse=True)
            across = psi[:, None, :] - dirs[None, :, None]  # (C', D, K)
            edge_need = np.maximum(vehicle.half_extent_m(across) - scene.edge_offset_m, 0.0)
            edge_need = edge_need[:, which, :]  # (C', E, K)
        else:
            edge_need = 0.0
        # only tracks that some manoeuvre can reach: one whose path stays farther from the
        # vehicle's start than the farthest any manoeuvre has got by then, plus its radius,
        # cannot be met (the paths' own extents give that reach, sample by sample)
        reach = np.hypot(pts[..., 0] - a[0], pts[..., 1] - a[1]).max(axis=0)  # (K,)
        bx = tracks.centers_m[:, 0:1] + tracks.velocities_m_s[:, 0:1] * times[None, :]
        by = tracks.centers_m[:, 1:2] + tracks.velocities_m_s[:, 1:2] * times[None, :]
        near = (np.hypot(bx - a[0], by - a[1]) <= reach[None, :] + radii[:, None]).any(axis=1)
        hard, soft = first_collision_s(
            pts,
            times,
            tracks.centers_m[near],
            np.stack([tracks.radii_m[near] + vehicle.body_radius_m, radii[near]]),
            tracks.velocities_m_s[near],
            circles[:, :2],
            np.stack([circles[:, 2] + vehicle.body_radius_m, r_s]),
            edges,
            (edge_need, edge_need + p.safety_margin_m),
        )
        turn = np.abs(grid.heading_offsets_rad.reshape(-1))[sel]
        row = np.repeat(rows, nr)
        # latest real collision, then latest margin violation, then least cost, then the
        # least turn (a stopped vehicle's headings all tie); lexsort: last key is primary
        c_sel = cost[sel]
        kb = int(np.lexsort((turn[:nr], c_sel[:nr], -soft[:nr], -hard[:nr]))[0])  # brake
        ka = int(np.lexsort((turn, c_sel, row, -soft, -hard))[0])
        man = np.full(nt * nr, np.nan)
        man[sel] = hard
        manoeuvre_ttc = man.reshape(nt, nr)
        kb, ka = int(sel[kb]), int(sel[ka])
        if man[ka] > man[kb] + p.escape_gain_s:
            k, status = ka, VOStatus.ESCAPING
            reason = (
                f"every velocity collides; braking would within {man[kb]:.1f} s, "
                f"this one not before {man[ka]:.1f} s"
            )
        else:
            k, status = kb, VOStatus.BRAKING
            reason = f"every velocity collides; braking, first collision in {man[kb]:.1f} s"

    # -- sides to remember
    keep = engaged & cones.approaching[k, :n_o]
    sides = np.zeros(tracks.n, np.int8)
    side = 0
    if keep.any():
        tpc_k, side_k = passing_terms(a, v[k], tracks.centers_m, radii, tracks.velocities_m_s)
        sides = np.where(keep, side_k, 0).astype(np.int8)
        if np.any(sides):
            tpc_k = np.where(sides != 0, tpc_k, np.inf)
            side = int(sides[int(np.argmin(tpc_k))])

    i, j = divmod(k, nr)
    offset = float(grid.heading_offsets_rad[i, j])
    return VODecision(
        status=status,
        speed_m_s=float(grid.speeds_m_s[i]),
        heading_rad=float(grid.headings_rad[i, j]),
        yaw_rate_rad_s=offset / dt,
        side=side,
        min_ttc_s=float(ttc[k]),
        chosen=(i, j),
        grid=grid,
        cost=cost.reshape(nt, nr),
        blocked=blocked.reshape(nt, nr),
        ttc_s=ttc.reshape(nt, nr),
        track_ids=tracks.ids,
        track_sides=sides,
        track_ttc_s=cones.tc_s[k, :n_o].copy(),
        manoeuvre_ttc_s=manoeuvre_ttc,
        reason=reason,
    )
