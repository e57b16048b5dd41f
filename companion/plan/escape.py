"""Escape: a drivable lead-in from a start that is not free back into the free region.

The planner plans in the free region F: the corridor shrunk for the vehicle's body (S)
minus the obstacles grown by half the vehicle width plus the safety margin. A vehicle
can find itself outside F while its body is clear of everything: after a near miss
(an obstacle seen late, inside its margin), after a companion restart, a manual drive
or a coast on the last setpoint (outside S, even beyond the corridor's edge). Waiting
there helps nobody; this module finds the way back in.

A lead-in leaves the start p along the vehicle's heading theta, turns by an angle beta
(0 to 180 degrees, left or right) at the tightest radius the vehicle drives
(``PlannerParams.min_turn_radius_m``, R), then runs straight, and ends at the first
point q where it is inside F (a few centimetres in). So it is drivable from the pose
as it is (heading continuous at p), and the planned path from q, started along the
lead-in's final heading, continues it without a kink at q.

Of the candidates (beta every 10 degrees, both ways), each no longer than
``escape_max_m``, only those that keep the bare body clear (the centre farther than
radius + half the vehicle width from every obstacle, as they are) count. Among them:

1. the least *closing*: for each obstacle, how much nearer than
   min(its gap at the start, the safety margin) the lead-in takes the bare body to it;
   the largest over the obstacles (0: it never comes closer to an obstacle than the
   start already is, and stays a full margin from the others);
2. then the cheapest: length + arc length (a turn counts twice: turning near an
   obstacle swings a long body's ends towards it, going straight does not).

Pure: arrays in, arrays out.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.plan.types import frozen_array

__all__ = ["LeadIn", "body_overlap", "lead_ins", "start_gaps"]

#: Candidate turns: every 10 degrees from 0 to 180, both ways.
_TURN_STEP_RAD = math.radians(10.0)
#: Arc-length step of the search for the entry into F, m.
_SEARCH_STEP_M = 0.05
#: How far past its first point in F the lead-in ends (when still in F), m.
_PUSH_M = 0.05
#: Candidates with a closing this close to the best are ranked by cost alone, m.
_CLOSING_TOL_M = 0.01


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class LeadIn:
    """A lead-in from the start p to a free point q, sampled along its arc length.

    Attributes
    ----------
    s_m, x_m, y_m, heading_rad, curvature_1_m : (n,) arrays
        Samples from p (s = 0) to q (the last), at most the spacing asked for apart;
        curvature signed (left positive), 0 on the straight piece (the sample where
        the arc meets the straight belongs to the straight).
    limit_curvature_1_m : (n,) array
        |curvature| of the pieces meeting at each sample (1 / R at the arc's end).
    turn_rad : float
        Signed heading change over the lead-in, rad (left positive).
    arc_m : float
        Length of its arc, m (the rest is straight).
    min_gap_m : float
        Least distance of the bare body (a disc of half the vehicle width) to an
        obstacle along it, m (inf without obstacles).
    closing_m : float
        The ranking's closing (see the module docstring), m.
    """

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    curvature_1_m: np.ndarray
    limit_curvature_1_m: np.ndarray
    turn_rad: float
    arc_m: float
    min_gap_m: float
    closing_m: float

    def __post_init__(self) -> None:
        for name in ("s_m", "x_m", "y_m", "heading_rad", "curvature_1_m", "limit_curvature_1_m"):
            object.__setattr__(self, name, frozen_array(getattr(self, name)))

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    @property
    def end_m(self) -> np.ndarray:
        """q, m."""
        return np.array([self.x_m[-1], self.y_m[-1]])

    @property
    def end_heading_rad(self) -> float:
        return float(self.heading_rad[-1])

    @property
    def cost_m(self) -> float:
        return self.length_m + self.arc_m


def start_gaps(start_xy, circles_m: np.ndarray, half_width_m: float) -> np.ndarray:
    """Gap (K,) between the bare body at ``start_xy`` and each obstacle, m (< 0: overlap).

    ``circles_m``: (K, 3) rows (x, y, radius) of the obstacles as they are (not grown).
    """
    c = np.asarray(circles_m, float).reshape(-1, 3)
    p = np.asarray(start_xy, float).reshape(2)
    return np.hypot(c[:, 0] - p[0], c[:, 1] - p[1]) - c[:, 2] - float(half_width_m)


def body_overlap(start_xy, circles_m: np.ndarray, half_width_m: float) -> int | None:
    """The first obstacle the bare body at ``start_xy`` touches or overlaps, else None."""
    gaps = start_gaps(start_xy, circles_m, half_width_m)
    hit = np.flatnonzero(gaps <= 0.0)
    return int(hit[0]) if hit.size else None


def _curve_at(p, theta, sign, arc, radius, u):
    """(x, y, heading) at arc lengths ``u`` of 'an arc of length ``arc`` turning ``sign``
    (+1 left) at ``radius`` from (p, theta), then straight'."""
    on_arc = u <= arc
    phi = np.where(on_arc, theta + sign * u / radius, theta + sign * arc / radius)
    # the arc's centre c = p + sign R (-sin theta, cos theta); its points c + sign R (sin, -cos)
    cx = p[0] - sign * radius * math.sin(theta)
    cy = p[1] + sign * radius * math.cos(theta)
    ex = cx + sign * radius * math.sin(theta + sign * arc / radius)
    ey = cy - sign * radius * math.cos(theta + sign * arc / radius)
    x = np.where(on_arc, cx + sign * radius * np.sin(phi), ex + (u - arc) * np.cos(phi))
    y = np.where(on_arc, cy - sign * radius * np.cos(phi), ey + (u - arc) * np.sin(phi))
    return x, y, phi


def _grid(arc: float, length: float, step: float) -> np.ndarray:
    """Arc lengths 0 .. length at most ``step`` apart, with ``arc`` (if < length) among them."""
    arc = min(arc, length)
    n_arc = int(math.ceil(arc / step - 1e-9)) if arc > 0 else 0
    rest = length - arc
    n_str = int(math.ceil(rest / step - 1e-9)) if rest > 1e-12 else 0
    return np.concatenate(
        [
            np.linspace(0.0, arc, n_arc + 1) if n_arc else np.zeros(1),
            arc + np.linspace(0.0, rest, n_str + 1)[1:] if n_str else np.zeros(0),
        ]
    )


def _gaps_along(xy: np.ndarray, circles_m: np.ndarray, half_width_m: float) -> np.ndarray:
    """(K,) least distance of the bare body on the polyline ``xy`` to each obstacle, m."""
    c = circles_m
    if c.shape[0] == 0:
        return np.zeros(0)
    if xy.shape[0] == 1:
        return start_gaps(xy[0], c, half_width_m)
    a, d = xy[:-1], np.diff(xy, axis=0)
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-18)
    wx = c[:, None, 0] - a[None, :, 0]
    wy = c[:, None, 1] - a[None, :, 1]
    t = np.clip((wx * d[None, :, 0] + wy * d[None, :, 1]) / dd[None], 0.0, 1.0)
    dist = np.hypot(wx - t * d[None, :, 0], wy - t * d[None, :, 1]).min(axis=1)
    return dist - c[:, 2] - float(half_width_m)


def lead_ins(
    start_xy,
    heading_rad: float,
    *,
    is_free,
    circles_m: np.ndarray,
    half_width_m: float,
    margin_m: float,
    radius_m: float,
    max_length_m: float,
    spacing_m: float,
) -> list[LeadIn]:
    """The admissible lead-ins from ``start_xy`` into F, best first (module docstring).

    Parameters
    ----------
    start_xy : (2,) array
        The start p, m (not in F).
    heading_rad : float
        The vehicle's heading at p, ENU rad.
    is_free : callable
        ``is_free(points (P, 2)) -> (P,) bool``: inside S and strictly outside every
        grown obstacle (``SegmentChecker.inside``).
    circles_m : (K, 3) array
        The obstacles as they are: (x, y, radius), m.
    half_width_m : float
        Half the vehicle width (the bare body's radius), m.
    margin_m : float
        The safety margin, m (caps the gap a lead-in is asked to keep).
    radius_m : float
        Turning radius of the arcs, m (> 0).
    max_length_m : float
        Longest lead-in, m.
    spacing_m : float
        Largest distance between the returned samples, m.

    Returns
    -------
    list of LeadIn
        Possibly empty (no candidate reaches F within ``max_length_m`` with the bare
        body clear).
    """
    p = np.asarray(start_xy, float).reshape(2)
    c = np.asarray(circles_m, float).reshape(-1, 3)
    if not max_length_m > 0.0:
        return []
    want = np.minimum(start_gaps(p, c, half_width_m), float(margin_m))
    n_turn = int(round(math.pi / _TURN_STEP_RAD))
    found: list[LeadIn] = []
    entered_on_arc: set[float] = set()  # turn directions for which larger turns add nothing
    for j in range(n_turn + 1):
        beta = min(j * _TURN_STEP_RAD, math.pi)
        for sign in (1.0, -1.0) if j else (1.0,):
            if sign in entered_on_arc:
                continue
            arc = min(radius_m * beta, max_length_m)
            u = _grid(arc, max_length_m, _SEARCH_STEP_M)
            x, y, _ = _curve_at(p, float(heading_rad), sign, arc, radius_m, u)
            xy = np.column_stack([x, y])
            free = np.asarray(is_free(xy), bool)
            free[0] = False
            hits = np.flatnonzero(free)
            if hits.size == 0:
                continue
            i = int(hits[0])
            # end a little past the entry, where still free
            push = int(np.searchsorted(u, u[i] + _PUSH_M - 1e-9))
            if push < u.size and bool(np.all(free[i : push + 1])):
                i = push
            length = float(u[i])
            arc_q = min(arc, length)
            if arc_q < arc:
                entered_on_arc.add(sign)  # F is reached while turning: so for any larger turn
            s = _grid(arc_q, length, spacing_m)
            lx, ly, lh = _curve_at(p, float(heading_rad), sign, arc_q, radius_m, s)
            gaps = np.minimum(
                _gaps_along(xy[: i + 1], c, half_width_m),
                _gaps_along(np.column_stack([lx, ly]), c, half_width_m),
            )
            if gaps.size and not bool(np.all(gaps > 0.0)):
                continue  # the bare body would touch an obstacle
            closing = float(np.max(np.maximum(want - gaps, 0.0))) if gaps.size else 0.0
            if arc_q > 0:  # the sample where the arc meets the straight belongs to the straight
                lk = np.where(s < arc_q - 1e-12, sign / radius_m, 0.0)
                limit = np.where(s <= arc_q + 1e-12, 1.0 / radius_m, 0.0)
            else:
                lk = limit = np.zeros(s.size)
            found.append(
                LeadIn(
                    s_m=s,
                    x_m=lx,
                    y_m=ly,
                    heading_rad=np.angle(np.exp(1j * lh)),
                    curvature_1_m=lk,
                    limit_curvature_1_m=limit,
                    turn_rad=sign * arc_q / radius_m,
                    arc_m=arc_q,
                    min_gap_m=float(gaps.min()) if gaps.size else math.inf,
                    closing_m=closing,
                )
            )
    if not found:
        return []
    best = min(f.closing_m for f in found)
    good = sorted(
        (f for f in found if f.closing_m <= best + _CLOSING_TOL_M),
        key=lambda f: (f.cost_m, abs(f.turn_rad)),
    )
    rest = sorted(
        (f for f in found if f.closing_m > best + _CLOSING_TOL_M),
        key=lambda f: (f.closing_m, f.cost_m),
    )
    return good + rest
