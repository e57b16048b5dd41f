"""The world a scenario describes, and the ground-truth checks made every step.

* :class:`ObstacleField`: the scenario's circles, static, moving on straight
  lines or on circles, evaluated for all obstacles at once.
* :class:`Corridor`: the in-bounds area S, the union over legs of the centre
  line inflated by half the leg's width (a stadium per leg, DARPA style).
* :func:`body_clearances`: signed distance from the rover's rectangular body
  to each obstacle's circle (negative: they overlap, a collision).
* :class:`TruthMonitor`: collisions, clearance, corridor excursion,
  accelerations, distance driven and goal time, accumulated step by step.

The body is the rectangle ``length_m`` x ``width_m`` centred on the truth
position and aligned with the heading. Its corridor excursion is measured at
12 points of its outline (corners, edge midpoints and the points between);
the excursion of a point is its distance to S (0 inside).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.mission.scenario import ObstacleKind, ObstacleSpec, Scenario

__all__ = [
    "ObstacleField",
    "Corridor",
    "body_outline",
    "body_clearances",
    "CollisionEvent",
    "ClosestApproach",
    "TruthMonitor",
]


class ObstacleField:
    """All obstacles of a scenario, positions evaluated together.

    Positions agree with :meth:`companion.mission.scenario.ObstacleSpec.position_at`.
    """

    def __init__(self, specs: tuple[ObstacleSpec, ...] | list[ObstacleSpec]):
        self.specs = tuple(specs)
        n = len(self.specs)
        self.radii_m = np.array([s.radius_m for s in self.specs], float)
        self._base = np.zeros((n, 2))
        self._vel = np.zeros((n, 2))
        self._orbit_r = np.zeros(n)
        self._omega = np.zeros(n)
        self._phase = np.zeros(n)
        self._circ = np.zeros(n, bool)
        for i, s in enumerate(self.specs):
            if s.kind is ObstacleKind.CIRCULAR:
                self._base[i] = s.orbit_center_m
                self._orbit_r[i] = s.orbit_radius_m
                self._omega[i] = s.angular_speed_rad_s
                self._phase[i] = s.phase_rad
                self._circ[i] = True
            else:
                self._base[i] = s.center_m
                if s.kind is ObstacleKind.LINEAR:
                    self._vel[i] = s.velocity_m_s
        self.any_moving = any(s.is_moving for s in self.specs)
        self._static_pos = self._base.copy()

    def __len__(self) -> int:
        return len(self.specs)

    def positions_at(self, t_s: float) -> np.ndarray:
        """Centres (N, 2) [east, north] in m at time ``t_s``."""
        if not self.any_moving:
            return self._static_pos
        pos = self._base + self._vel * t_s
        if self._circ.any():
            a = self._phase + self._omega * t_s
            c = self._circ
            pos[c, 0] += self._orbit_r[c] * np.cos(a[c])
            pos[c, 1] += self._orbit_r[c] * np.sin(a[c])
        return pos

    def velocities_at(self, t_s: float) -> np.ndarray:
        """Velocities (N, 2) [east, north] in m/s at time ``t_s``."""
        vel = self._vel.copy()
        if self._circ.any():
            a = self._phase + self._omega * t_s
            c = self._circ
            w, r = self._omega[c], self._orbit_r[c]
            vel[c, 0] = -r * w * np.sin(a[c])
            vel[c, 1] = r * w * np.cos(a[c])
        return vel


class Corridor:
    """The in-bounds area S: the union of one stadium per leg.

    Parameters
    ----------
    waypoints_m
        (N, 2) centre-line vertices [east, north], m.
    widths_m
        (N-1,) full width of each leg, m.
    """

    def __init__(self, waypoints_m, widths_m):
        pts = np.asarray(waypoints_m, float)
        self.a = pts[:-1]
        self.b = pts[1:]
        self.half_width_m = 0.5 * np.asarray(widths_m, float)
        d = self.b - self.a
        self._d = d
        self._len2 = np.maximum((d * d).sum(axis=1), 1e-12)

    def subset(self, legs) -> Corridor:
        """The union of only the given legs (indices)."""
        sub = Corridor.__new__(Corridor)
        sub.a, sub.b = self.a[legs], self.b[legs]
        sub.half_width_m = self.half_width_m[legs]
        sub._d = self._d[legs]
        sub._len2 = self._len2[legs]
        return sub

    def distances_signed(self, points_m: np.ndarray) -> np.ndarray:
        """(P, L) distance of each point to each leg's stadium, m (negative inside)."""
        p = np.asarray(points_m, float)
        rel = p[:, None, :] - self.a[None, :, :]  # (P, L, 2)
        t = (rel * self._d[None]).sum(axis=2) / self._len2[None]
        np.clip(t, 0.0, 1.0, out=t)
        q = rel - t[..., None] * self._d[None]
        return np.sqrt((q * q).sum(axis=2)) - self.half_width_m[None]

    def distances_outside(self, points_m: np.ndarray) -> np.ndarray:
        """Distance (P,) of each point to S, m; 0 for points inside S."""
        return np.maximum(self.distances_signed(points_m).min(axis=1), 0.0)


# Outline sample points of a unit body (x forward, y left), in half-lengths/half-widths.
_OUTLINE = np.array(
    [
        (1.0, 1.0),
        (1.0, 0.0),
        (1.0, -1.0),
        (0.0, -1.0),
        (-1.0, -1.0),
        (-1.0, 0.0),
        (-1.0, 1.0),
        (0.0, 1.0),
        (0.5, 1.0),
        (0.5, -1.0),
        (-0.5, 1.0),
        (-0.5, -1.0),
    ]
)


def body_outline(x_m, y_m, heading_rad, length_m, width_m) -> np.ndarray:
    """(12, 2) points of the body's outline in ENU: corners, edge midpoints, between."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    fx = _OUTLINE[:, 0] * (0.5 * length_m)
    fy = _OUTLINE[:, 1] * (0.5 * width_m)
    return np.column_stack([x_m + c * fx - s * fy, y_m + s * fx + c * fy])


def body_clearances(x_m, y_m, heading_rad, length_m, width_m, centres_m, radii_m) -> np.ndarray:
    """Signed distance (N,) from the rectangular body to each obstacle circle, m.

    Positive: the gap between body and circle. Negative: they overlap (the
    depth is exact while the centre is outside the body, and the distance
    from the centre to the nearest side minus the radius once inside).
    """
    centres = np.asarray(centres_m, float)
    if centres.size == 0:
        return np.zeros(0)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    dx = centres[:, 0] - x_m
    dy = centres[:, 1] - y_m
    bx = np.abs(c * dx + s * dy) - 0.5 * length_m  # along the heading
    by = np.abs(-s * dx + c * dy) - 0.5 * width_m  # across
    outside = np.hypot(np.maximum(bx, 0.0), np.maximum(by, 0.0))
    inside = np.minimum(np.maximum(bx, by), 0.0)
    return outside + inside - np.asarray(radii_m, float)


@dataclasses.dataclass
class CollisionEvent:
    """The body touching an obstacle, from ``t_s`` to ``end_t_s`` (None: still touching).

    One event per episode: it starts on the first step the body overlaps the obstacle's
    circle and ends on the first step it no longer does. ``x_m``, ``y_m``, ``heading_rad``
    and ``speed_m_s`` are the vehicle's, ``obstacle_x_m``, ``obstacle_y_m`` the obstacle
    centre's, all at ``t_s`` (m, ENU rad, m/s); ``max_penetration_m`` is the deepest
    overlap over the episode, m.
    """

    t_s: float
    obstacle: int
    x_m: float
    y_m: float
    speed_m_s: float
    obstacle_x_m: float
    obstacle_y_m: float
    max_penetration_m: float = 0.0
    end_t_s: float | None = None
    heading_rad: float = 0.0

    def as_dict(self, ndigits: int) -> dict:
        return {
            "t_s": round(self.t_s, ndigits),
            "end_t_s": None if self.end_t_s is None else round(self.end_t_s, ndigits),
            "obstacle": self.obstacle,
            "x_m": round(self.x_m, ndigits),
            "y_m": round(self.y_m, ndigits),
            "heading_rad": round(self.heading_rad, ndigits),
            "speed_m_s": round(self.speed_m_s, ndigits),
            "obstacle_x_m": round(self.obstacle_x_m, ndigits),
            "obstacle_y_m": round(self.obstacle_y_m, ndigits),
            "max_penetration_m": round(self.max_penetration_m, ndigits),
        }


@dataclasses.dataclass
class ClosestApproach:
    """Where and when the body came nearest to one obstacle (the first time, on a tie).

    ``clearance_m`` is the signed body-to-circle distance (negative: overlap); the
    vehicle's pose and the obstacle's centre are those at ``t_s`` (m, ENU rad).
    """

    obstacle: int
    t_s: float
    clearance_m: float
    x_m: float
    y_m: float
    heading_rad: float
    obstacle_x_m: float
    obstacle_y_m: float

    def as_dict(self, ndigits: int, moving: bool) -> dict:
        def r(x):
            return round(x, ndigits)

        return {
            "obstacle": self.obstacle,
            "moving": moving,
            "t_s": r(self.t_s),
            "clearance_m": r(self.clearance_m),
            "vehicle_xy_m": [r(self.x_m), r(self.y_m)],
            "vehicle_heading_rad": r(self.heading_rad),
            "obstacle_xy_m": [r(self.obstacle_x_m), r(self.obstacle_y_m)],
        }


class TruthMonitor:
    """Ground-truth checks, accumulated once per physics step.

    Call :meth:`update` after each step with the truth state and the obstacle
    positions at the same time.

    The checks are exact but skip work that cannot change a result: the
    corridor excursion is computed against the legs that can be nearest to
    the body (chosen again every few metres), and is 0 without computing the
    outline when the body's bounding circle lies inside one stadium; an
    obstacle's exact clearance is computed only when its centre distance
    could give a new minimum or a contact.
    """

    _REFRESH_M = 5.0  # the candidate legs are chosen again after this much travel

    def __init__(self, scenario: Scenario, goal_radius_m: float):
        self.scenario = scenario
        v = scenario.vehicle
        self.length_m = v.length_m
        self.width_m = v.width_m
        self.half_diag_m = 0.5 * math.hypot(v.length_m, v.width_m)
        self.corridor = Corridor(scenario.mission.waypoints_m, scenario.mission.widths_m)
        self.radii_m = np.array([o.radius_m for o in scenario.obstacles], float)
        self._radii = self.radii_m.tolist()
        self.goal_m = tuple(float(c) for c in scenario.mission.waypoints_m[-1])
        self.goal_radius_m = goal_radius_m
        n = len(scenario.obstacles)
        self._touching: list[CollisionEvent | None] = [None] * n  # ongoing event per obstacle
        self.events: list[CollisionEvent] = []
        self.min_clearance_per_obstacle_m = [math.inf] * n
        self.closest: list[ClosestApproach | None] = [None] * n  # at each minimum above
        self.max_excursion_m = 0.0
        self.excursion_time_s = 0.0
        self.max_tangential_accel_m_s2 = 0.0
        self.max_radial_accel_m_s2 = 0.0
        self.max_speed_m_s = 0.0
        self.distance_m = 0.0
        self.goal_time_s: float | None = None
        self.min_goal_distance_m = math.inf
        self._last_xy: tuple[float, float] | None = None
        self._cand_c0: tuple[float, float] | None = None
        self._cand: Corridor | None = None
        self._cand_legs: list[tuple[float, float, float, float, float, float]] = []
        # cross-track from the route's centre line, while moving before the goal
        self.route_cross_track_sq_s = 0.0  # integral of the squared distance, m^2 s
        self.route_cross_track_time_s = 0.0
        self.max_route_cross_track_m = 0.0
        self._cl_c0: tuple[float, float] | None = None
        self._cl_legs: list[tuple[float, float, float, float, float]] = []

    @property
    def min_clearance_m(self) -> float:
        """Smallest body-to-obstacle distance so far, m (inf without obstacles)."""
        return min(self.min_clearance_per_obstacle_m, default=math.inf)

    def _refresh_candidates(self, x: float, y: float) -> None:
        # For any outline point p of a body centred within _REFRESH_M of (x, y), the leg
        # nearest to p is among the legs whose stadium is within d_min + 2 (h + refresh) of
        # (x, y): any other leg j has d_j(p) >= d_j(c0) - refresh - h > d_min + h + refresh,
        # which the leg nearest to c0 beats. So the subset gives the exact distance to S.
        cor = self.corridor
        d = cor.distances_signed(np.array([[x, y]]))[0]
        d_min = max(float(d.min()), -self.half_diag_m)
        keep = d <= d_min + 2.0 * (self.half_diag_m + self._REFRESH_M) + 1e-9
        idx = np.nonzero(keep)[0]
        sub = cor.subset(idx)
        self._cand = sub
        self._cand_c0 = (x, y)
        self._cand_legs = [
            (float(a[0]), float(a[1]), float(dd[0]), float(dd[1]), float(l2), float(hw))
            for a, dd, l2, hw in zip(sub.a, sub._d, sub._len2, sub.half_width_m, strict=True)
        ]

    @property
    def route_cross_track_rms_m(self) -> float | None:
        """Time-weighted RMS distance of the centre from the route's centre line, m.

        Over the steps while moving (``|speed| > 0.05 m/s``) until the goal is
        reached; the nearest leg's segment (including the offsets an avoidance
        takes on purpose). None before any such step.
        """
        if self.route_cross_track_time_s <= 0.0:
            return None
        return math.sqrt(self.route_cross_track_sq_s / self.route_cross_track_time_s)

    def _centre_line_distance(self, x: float, y: float) -> float:
        # The legs whose segment is within d_min + 2 refresh of c0 hold the nearest one
        # for every point within refresh of c0 (triangle inequality), as above.
        c0 = self._cl_c0
        if c0 is None or math.hypot(x - c0[0], y - c0[1]) > self._REFRESH_M:
            cor = self.corridor
            rel = np.array([x, y]) - cor.a
            t = np.clip((rel * cor._d).sum(axis=1) / cor._len2, 0.0, 1.0)
            d = np.hypot(rel[:, 0] - t * cor._d[:, 0], rel[:, 1] - t * cor._d[:, 1])
            keep = np.nonzero(d <= d.min() + 2.0 * self._REFRESH_M + 1e-9)[0]
            self._cl_legs = [
                (float(cor.a[i, 0]), float(cor.a[i, 1]), float(cor._d[i, 0]), float(cor._d[i, 1]),
                 float(cor._len2[i]))
                for i in keep
            ]  # fmt: skip
            self._cl_c0 = (x, y)
        best = math.inf
        for ax, ay, dx, dy, l2 in self._cl_legs:
            t = ((x - ax) * dx + (y - ay) * dy) / l2
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            best = min(best, math.hypot(x - ax - t * dx, y - ay - t * dy))
        return best

    def _excursion(self, x: float, y: float, heading: float) -> float:
        c0 = self._cand_c0
        if c0 is None or math.hypot(x - c0[0], y - c0[1]) > self._REFRESH_M:
            self._refresh_candidates(x, y)
        h = self.half_diag_m
        for ax, ay, dx, dy, l2, hw in self._cand_legs:
            t = ((x - ax) * dx + (y - ay) * dy) / l2
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            if math.hypot(x - ax - t * dx, y - ay - t * dy) + h <= hw:
                return 0.0  # the body's bounding circle is inside this stadium
        outline = body_outline(x, y, heading, self.length_m, self.width_m)
        return float(self._cand.distances_outside(outline).max())

    def update(self, t_s, dt_s, x_m, y_m, heading_rad, speed_m_s, a_t, a_r, centres_m) -> None:
        if self._last_xy is not None:
            self.distance_m += math.hypot(x_m - self._last_xy[0], y_m - self._last_xy[1])
        self._last_xy = (x_m, y_m)
        if abs(a_t) > self.max_tangential_accel_m_s2:
            self.max_tangential_accel_m_s2 = abs(a_t)
        if abs(a_r) > self.max_radial_accel_m_s2:
            self.max_radial_accel_m_s2 = abs(a_r)
        if abs(speed_m_s) > self.max_speed_m_s:
            self.max_speed_m_s = abs(speed_m_s)

        exc = self._excursion(x_m, y_m, heading_rad)
        if exc > 0.0:
            self.excursion_time_s += dt_s
            if exc > self.max_excursion_m:
                self.max_excursion_m = exc

        if self.goal_time_s is None and abs(speed_m_s) > 0.05:
            xt = self._centre_line_distance(x_m, y_m)
            self.route_cross_track_sq_s += xt * xt * dt_s
            self.route_cross_track_time_s += dt_s
            if xt > self.max_route_cross_track_m:
                self.max_route_cross_track_m = xt

        gd = math.hypot(x_m - self.goal_m[0], y_m - self.goal_m[1])
        if gd < self.min_goal_distance_m:
            self.min_goal_distance_m = gd
        if self.goal_time_s is None and gd <= self.goal_radius_m:
            self.goal_time_s = t_s

        if not self._radii:
            return
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        hl, hw = 0.5 * self.length_m, 0.5 * self.width_m
        h = self.half_diag_m
        mins = self.min_clearance_per_obstacle_m
        for i, (ox, oy) in enumerate(np.asarray(centres_m).tolist()):
            dx, dy = ox - x_m, oy - y_m
            r = self._radii[i]
            ev = self._touching[i]
            lower = math.hypot(dx, dy) - h - r  # the body is within h of its centre
            if ev is None and lower >= 0.0 and lower >= mins[i]:
                continue  # cannot touch, cannot be a new minimum
            bx = abs(c * dx + s * dy) - hl
            by = abs(-s * dx + c * dy) - hw
            outside = math.hypot(bx if bx > 0.0 else 0.0, by if by > 0.0 else 0.0)
            inside = min(max(bx, by), 0.0)
            ci = outside + inside - r
            if ci < mins[i]:
                mins[i] = ci
                self.closest[i] = ClosestApproach(i, t_s, ci, x_m, y_m, heading_rad, ox, oy)
            if ci < 0.0:
                if ev is None:
                    ev = CollisionEvent(
                        t_s=t_s,
                        obstacle=i,
                        x_m=x_m,
                        y_m=y_m,
                        speed_m_s=speed_m_s,
                        obstacle_x_m=ox,
                        obstacle_y_m=oy,
                        heading_rad=heading_rad,
                    )
                    self._touching[i] = ev
                    self.events.append(ev)
                if -ci > ev.max_penetration_m:
                    ev.max_penetration_m = -ci
            elif ev is not None:
                ev.end_t_s = t_s
                self._touching[i] = None
