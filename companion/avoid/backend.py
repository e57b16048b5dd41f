"""The velocity-obstacle backend of the supervisor: it drives while a mover is close.

Frontend / backend (ArduPilot's split, :mod:`companion.supervisor`): this backend
sits ahead of the static planner in ``--avoidance hybrid``. Each control step it
says whether it wants control; while it does, :func:`companion.avoid.choose_velocity`
picks the velocity (paper Sec. 4) and the supervisor streams it.

Taking control. A moving track *threatens* when, with the vehicle holding its
velocity, the track's time to closest approach is within ``engage_tca_s`` and the
distance at that approach is under the track's radius plus the body radius (half
the diagonal) plus ``engage_miss_m``; or when it is within ``engage_miss_m`` of the
body now. The backend takes control on the first threat.

Handing back, with hysteresis: after ``release_s`` of decisions in a row with no
track threatening at ``release_factor`` times the engage horizon, and the
manoeuvre's own status ``CLEAR``. The threat test is made three times: at the
velocity the vehicle holds, at the static plan's velocity here (what the planner
would drive once handed back), and at rest (what the vehicle would meet if it
stopped); a manoeuvre backing away from a mover at its speed sees no threat at the
first, and would otherwise hand back to a plan that turns round into it. The static planner then replans from the
current state (receding horizon, DP tables reused); it never drives back to the
last waypoint. Both switches are logged with their reason
(:attr:`VOBackend.switches`).

What the manoeuvre is given: the moving tracks (their uncertainty grows the
cones; a track whose recent centres lie on a circle, an orbiter, is given its
chord velocity to where it will be when it can be met, :mod:`companion.avoid.orbits`), the static tracks as circles, the corridor's edges near the vehicle (the
corridor the static planner shrank for the body, with that offset), the attractor
(the midpoint of the current cell's leaving barricade; the goal in the last cell)
and the desired velocity (the static plan's: its profile's speed, as pure pursuit reads
it, towards pure pursuit's reference point).

Pure: a :class:`~companion.supervisor.WorldView` in, a
:class:`~companion.supervisor.Decision` out, no clock.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
from shapely.geometry.polygon import orient

from companion.avoid.manoeuvre import (
    VODecision,
    VOStatus,
    _distance_to_segments,
    choose_velocity,
)
from companion.avoid.orbits import OrbitParams, chord_velocity, fit_orbit
from companion.avoid.params import VOParams
from companion.avoid.types import MovingTracks, StaticScene, VehicleModel
from companion.plan.types import Pose
from companion.settings import param

__all__ = ["VOBackendParams", "VOBackend", "Switch"]

log = logging.getLogger("companion")


@dataclasses.dataclass(frozen=True, kw_only=True)
class VOBackendParams:
    """When the velocity-obstacle manoeuvre takes control from the static planner."""

    engage_tca_s: float = param(
        4.0,
        doc="take control when a moving track's time to closest approach is within this",
        unit="s",
        gt=0,
        le=60,
    )
    engage_miss_m: float = param(
        1.5,
        doc="... and it would pass closer than its radius plus the body's half diagonal plus "
        "this (or is this close now)",
        unit="m",
        ge=0,
    )
    release_s: float = param(
        1.5,
        doc="hand back after this long with no threat (at release_factor x the horizon; "
        "at the held velocity, the static plan's and at rest) and a clear manoeuvre",
        unit="s",
        gt=0,
    )
    release_factor: float = param(
        1.5, doc="the horizon of the hand-back test, as a multiple of engage_tca_s", ge=1, le=10
    )
    min_speed_m_s: float = param(
        1.0,
        doc="moving tracks slower than this are left to the static planner (planned around "
        "where they are, replanned as they move)",
        unit="m/s",
        ge=0,
    )
    edge_range_m: float = param(
        40.0,
        doc="corridor edges within this of the vehicle are given to the manoeuvre",
        unit="m",
        gt=0,
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class Switch:
    """A change of the backend in charge."""

    t_s: float
    to: str  # "vo" or "static"
    reason: str


def threats(
    x_m: float,
    y_m: float,
    velocity_m_s: np.ndarray,
    tracks: MovingTracks,
    *,
    horizon_s: float,
    body_radius_m: float,
    miss_m: float,
) -> np.ndarray:
    """Which moving tracks threaten the vehicle holding its velocity (see the module notes).

    Returns
    -------
    (O,) bool array
    """
    if tracks.n == 0:
        return np.zeros(0, bool)
    tca, miss, now = closest_approach(x_m, y_m, velocity_m_s, tracks, horizon_s=horizon_s)
    reach = tracks.radii_m + body_radius_m + miss_m
    near_now = now < reach
    coming = (tca >= 0.0) & (tca <= horizon_s) & (miss < reach)
    return near_now | coming


def closest_approach(
    x_m: float, y_m: float, velocity_m_s: np.ndarray, tracks: MovingTracks, *, horizon_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each moving track's closest approach to the vehicle holding its velocity.

    Returns
    -------
    tca_s : (O,) array
        Time to closest approach, s (negative: it is moving away; 0 for no relative motion).
    miss_m : (O,) array
        Centre distance at that time clipped to [0, ``horizon_s``], m.
    distance_m : (O,) array
        Centre distance now, m.
    """
    d = tracks.centers_m - np.array([x_m, y_m])  # track relative to the vehicle
    w = tracks.velocities_m_s - np.asarray(velocity_m_s, float)[None, :]  # its relative velocity
    ww = np.einsum("ij,ij->i", w, w)
    tca = np.where(ww > 1e-12, -np.einsum("ij,ij->i", d, w) / np.maximum(ww, 1e-12), 0.0)
    tca_c = np.clip(tca, 0.0, horizon_s)
    miss = np.hypot(d[:, 0] + w[:, 0] * tca_c, d[:, 1] + w[:, 1] * tca_c)
    return tca, miss, np.hypot(d[:, 0], d[:, 1])


class VOBackend:
    """The velocity-obstacle manoeuvre as a supervisor backend (name ``"vo"``).

    Parameters
    ----------
    vehicle : VehicleSpec
    static : StaticPlannerBackend
        The static planner it hands back to (its plan gives the desired velocity,
        the corridor and the cells; it is asked to replan at each hand-back).
    params : VOParams
    switching : VOBackendParams
    orbits : OrbitParams, optional
        When a track orbits (default :class:`OrbitParams`).
    """

    name = "vo"

    def __init__(
        self,
        *,
        vehicle,
        static,
        params: VOParams,
        switching: VOBackendParams,
        orbits: OrbitParams | None = None,
    ):
        self.vehicle = vehicle
        self.model = VehicleModel.from_spec(vehicle)
        self.static = static
        self.params = params
        self.switching = switching
        self.route = None
        self.active = False
        self.last_vo_decision: VODecision | None = None
        self.last_inputs: tuple[MovingTracks, np.ndarray] | None = None
        self.switches: list[Switch] = []
        # the static planner leaves this backend's tracks to it
        static.ignore_track = self._is_mine
        self._calm_since_s: float | None = None
        self.orbits = orbits if orbits is not None else OrbitParams()
        self._centres: dict[int, list[tuple[float, float, float]]] = {}  # id -> (t, x, y)
        self._centres_t_s: float | None = None
        self._orbit_cache: tuple[float, MovingTracks, MovingTracks] | None = None
        self._edges_key = None
        self._edges = np.zeros((0, 2, 2))
        self._targets_cache: tuple[tuple, tuple[np.ndarray, np.ndarray]] | None = None

    def set_route(self, route) -> None:
        self.route = route
        self.active = False
        self.last_vo_decision = None
        self._calm_since_s = None

    # ------------------------------------------------------------------ switching
    def _is_mine(self, o) -> bool:
        return o.is_moving and o.speed_m_s >= self.switching.min_speed_m_s

    def _moving(self, view) -> MovingTracks:
        tracks = MovingTracks.from_tracked([o for o in view.obstacles if self._is_mine(o)])
        if not self.orbits.enabled:
            return tracks
        return self._along_orbits(view, tracks)

    def _along_orbits(self, view, tracks: MovingTracks) -> MovingTracks:
        """The tracks, an orbiter's velocity replaced by its chord velocity.

        Each step the tracks' centres are kept for ``orbits.window_s``; a track
        whose centres :func:`~companion.avoid.orbits.fit_orbit` finds on a circle is
        given the constant velocity to the point of the circle it reaches when it
        can be met: after its distance over the closing speed (the vehicle's speed
        plus its own, at least 1 m/s), within 0.5 s and the manoeuvre's horizon.
        """
        t = view.t_s
        cached = self._orbit_cache
        if cached is not None and cached[0] == t and np.array_equal(cached[1].ids, tracks.ids):
            return cached[2]  # asked again in the same step (wants_control, then step)
        hist = self._centres
        if t != self._centres_t_s:
            self._centres_t_s = t
            for k, tid in enumerate(tracks.ids.tolist()):
                hist.setdefault(tid, []).append((t, *tracks.centers_m[k]))
            for tid in list(hist):
                rows = [r for r in hist[tid] if t - r[0] <= self.orbits.window_s]
                if rows:
                    hist[tid] = rows
                else:
                    del hist[tid]
        out = tracks
        if tracks.n:
            est = view.estimate
            vel = np.array(tracks.velocities_m_s, float)
            changed = False
            for k, tid in enumerate(tracks.ids.tolist()):
                rows = np.array(hist.get(tid, ()), float).reshape(-1, 3)
                fit = fit_orbit(rows[:, 0], rows[:, 1:], self.orbits)
                if not fit.ok:
                    continue
                closing = float(np.hypot(*vel[k])) + max(est.speed_m_s, 0.0)
                d = float(np.hypot(*(tracks.centers_m[k] - np.array([est.x_m, est.y_m]))))
                tau = min(max(d / max(closing, 1.0), 0.5), self.params.horizon_s)
                vel[k] = chord_velocity(
                    tracks.centers_m[k], fit.center_m, fit.angular_speed_rad_s, tau
                )
                changed = True
            if changed:
                out = dataclasses.replace(tracks, velocities_m_s=vel)
        self._orbit_cache = (t, tracks, out)
        return out

    def _threat(self, view, tracks: MovingTracks, factor: float = 1.0) -> bool:
        if tracks.n == 0:
            return False
        return bool(self._threatening(view, tracks, factor).any())

    def _held_velocity(self, view) -> np.ndarray:
        """The vehicle's velocity if it holds its speed and heading, m/s."""
        est = view.estimate
        v = max(est.speed_m_s, 0.0)
        return v * np.array([math.cos(est.heading_rad), math.sin(est.heading_rad)])

    def _threatening(
        self, view, tracks: MovingTracks, factor: float = 1.0, velocity_m_s=None
    ) -> np.ndarray:
        """(O,) bool: which of ``tracks`` threaten within ``factor`` x the engage horizon,
        the vehicle at ``velocity_m_s`` (default: the velocity it holds)."""
        est = view.estimate
        return threats(
            est.x_m,
            est.y_m,
            self._held_velocity(view) if velocity_m_s is None else velocity_m_s,
            tracks,
            horizon_s=factor * self.switching.engage_tca_s,
            body_radius_m=self.model.body_radius_m,
            miss_m=self.switching.engage_miss_m,
        )

    def wants_control(self, view) -> bool:
        if self.route is None or self.static.result is None:
            return False
        tracks = self._moving(view)
        t = view.t_s
        if not self.active:
            hit = self._threatening(view, tracks) if tracks.n else np.zeros(0, bool)
            if hit.any():
                self._switch(t, "vo", self._threat_reason(view, tracks, np.flatnonzero(hit)))
                self.active = True
                self._calm_since_s = None
                self.last_vo_decision = None
            return self.active
        calm = (
            not self._threat(view, tracks, self.switching.release_factor)
            and (self.last_vo_decision is None or self.last_vo_decision.status is VOStatus.CLEAR)
            and not self._plan_threatened(view, tracks)
        )
        if not calm:
            self._calm_since_s = None
            return True
        if self._calm_since_s is None:
            self._calm_since_s = t
        if t - self._calm_since_s >= self.switching.release_s:
            self.active = False
            self._switch(
                t, "static", f"no moving obstacle threatens for {self.switching.release_s:g} s"
            )
            self.static.request_replan("handed back by the velocity-obstacle manoeuvre")
            return False
        return True

    def _plan_threatened(self, view, tracks: MovingTracks) -> bool:
        """Would a moving track threaten the static planner once handed back, or the
        vehicle if it stopped? Tested at the static plan's velocity here and at rest,
        over ``release_factor`` x the engage horizon: a manoeuvre that is backing away
        from a mover at its speed sees no threat at the velocity it holds, but the plan
        it would hand back to may turn round into that mover."""
        if tracks.n == 0:
            return False
        _attractor, desired = self._targets(view)
        factor = self.switching.release_factor
        return any(
            self._threatening(view, tracks, factor, velocity).any()
            for velocity in (desired, np.zeros(2))
        )

    def _threat_reason(self, view, tracks: MovingTracks, hit: np.ndarray) -> str:
        """Names, of the threatening tracks ``hit`` (indices), the one that comes closest
        soonest (of two as soon, the nearer)."""
        est = view.estimate
        horizon = self.switching.engage_tca_s
        tca, _, dist = closest_approach(
            est.x_m, est.y_m, self._held_velocity(view), tracks, horizon_s=horizon
        )
        soon = np.maximum(tca[hit], 0.0)  # one already close and moving away: now
        k = int(hit[np.lexsort((dist[hit], soon))[0]])
        sp = float(np.hypot(*tracks.velocities_m_s[k]))
        return (
            f"moving obstacle (track {int(tracks.ids[k])}, {sp:.1f} m/s) {dist[k]:.0f} m away, "
            f"closest approach in {max(float(tca[k]), 0.0):.1f} s (within {horizon:g} s)"
        )

    def _switch(self, t_s: float, to: str, reason: str) -> None:
        self.switches.append(Switch(t_s=t_s, to=to, reason=reason))
        log.info(
            "t=%.2f %s drives: %s",
            t_s,
            "velocity-obstacle manoeuvre" if to == "vo" else "static planner",
            reason,
        )

    # ------------------------------------------------------------------ driving
    def step(self, view):
        from companion.supervisor import Decision

        est = view.estimate
        tracks = self._moving(view)
        statics = [o for o in view.obstacles if not self._is_mine(o)]
        # the manoeuvre's stopping distances assume the speed answers at once; the
        # vehicle's lag tau adds v tau of travel first: static things are that much nearer
        lag_m = max(est.speed_m_s, 0.0) * self.vehicle.speed_time_constant_s
        circles = np.array(
            [[o.center_m[0], o.center_m[1], o.radius_m + lag_m] for o in statics], float
        ).reshape(-1, 3)
        scene = StaticScene(
            circles_m=circles,
            edges_m=self._edges_near(est.x_m, est.y_m),
            edge_offset_m=max(self._edge_offset_m() - lag_m, 0.0),
            edges_inside_left=True,
        )
        attractor, desired = self._targets(view)
        pose = Pose(est.x_m, est.y_m, est.heading_rad, max(est.speed_m_s, 0.0))
        d = choose_velocity(
            pose,
            self.model,
            tracks,
            attractor_m=attractor,
            desired_velocity_m_s=desired,
            scene=scene,
            previous=self.last_vo_decision,
            params=self.params,
        )
        self.last_vo_decision = d
        self.last_inputs = (tracks, circles)  # what it decided with (the --vo-at plots)
        w_max = self.vehicle.max_yaw_rate_rad_s
        yaw = float(np.clip(d.yaw_rate_rad_s, -w_max, w_max))
        braking = d.status in (VOStatus.BRAKING, VOStatus.ESCAPING)
        speed = self._lead_lag(d.speed_m_s, pose.speed_m_s)
        self.static.note_command(view.t_s, speed)
        return Decision(
            t_s=view.t_s,
            speed_m_s=speed,
            yaw_rate_rad_s=yaw,
            backend=self.name,
            stop_reason=f"velocity obstacles: {d.reason or d.status.value}" if braking else None,
            alarm=False,
            plan_version=self.static.plan_version,
        )

    def _lead_lag(self, target_m_s: float, v_m_s: float) -> float:
        """The speed command that changes the speed at the rate the manoeuvre chose.

        The manoeuvre picks the speed ``v'`` for the end of its period ``dt``: an
        acceleration ``(v' - v) / dt`` (at most at_max). A vehicle that follows its
        speed demand with a first-order lag ``tau`` accelerates at ``(cmd - v) / tau``,
        so the command leads by ``tau / dt``: ``cmd = v + (v' - v) max(tau, dt) / dt``
        (without it, braking at at_max would be braking at at_max dt / tau).
        """
        dt = self.params.dt_s
        tau = self.vehicle.speed_time_constant_s
        cmd = v_m_s + (float(target_m_s) - v_m_s) * max(tau, dt) / dt
        return float(min(max(cmd, 0.0), self.vehicle.max_speed_m_s))

    def _edge_offset_m(self) -> float:
        result = self.static.result
        return float(result.request.grow_m) if result is not None else 0.0

    def _edges_near(self, x_m: float, y_m: float) -> np.ndarray:
        """Edges of the shrunk corridor within ``edge_range_m`` of the vehicle, (E, 2, 2)."""
        result = self.static.result
        checker = getattr(result, "checker", None) if result is not None else None
        if checker is None:
            return np.zeros((0, 2, 2))
        region = checker.region
        if self._edges_key is not region:
            # the corridor to the left of every edge (exterior counter-clockwise, holes
            # clockwise): a vehicle past an edge is outside, and must head back in
            ccw = orient(region, sign=1.0)
            rings = [np.asarray(ccw.exterior.coords, float)]
            rings += [np.asarray(r.coords, float) for r in ccw.interiors]
            segs = [np.stack([r[:-1], r[1:]], axis=1) for r in rings if r.shape[0] > 1]
            self._edges = np.concatenate(segs, axis=0) if segs else np.zeros((0, 2, 2))
            self._edges_key = region
        e = self._edges
        if e.shape[0] == 0:
            return e
        near = _distance_to_segments(np.array([x_m, y_m]), e) <= self.switching.edge_range_m
        return e[near]

    def _targets(self, view) -> tuple[np.ndarray, np.ndarray]:
        """(attractor, desired velocity): the leaving barricade's midpoint (the goal in the
        last cell), and pure pursuit's speed on the static plan towards its reference.

        Asked twice in a step while the manoeuvre drives (the hand-back test, then the
        decision): worked out once per step and plan."""
        key = (view.t_s, self.static.plan_version, id(self.static.tracker))
        if self._targets_cache is not None and self._targets_cache[0] == key:
            return self._targets_cache[1]
        out = self._work_out_targets(view)
        self._targets_cache = (key, out)
        return out

    def _work_out_targets(self, view) -> tuple[np.ndarray, np.ndarray]:
        est = view.estimate
        goal = np.asarray(self.route.waypoints_m[-1], float)
        attractor = goal
        result = self.static.result
        cells = getattr(result, "cells", None) if result is not None else None
        if cells is not None:
            try:
                k, _tau, _zeta = cells.locate(np.array([[est.x_m, est.y_m]]))
                k = int(np.asarray(k).reshape(-1)[0])
                if 0 <= k < cells.n_cells - 1:
                    left, right = cells.cells[k].edge(1.0)
                    attractor = 0.5 * (np.asarray(left, float) + np.asarray(right, float))
            except (ValueError, IndexError):
                attractor = goal
        desired = np.zeros(2)
        tracker = self.static.tracker
        if tracker is not None:
            cmd = tracker.step(est.x_m, est.y_m, est.heading_rad, est.speed_m_s)
            tx, ty = cmd.target_m
            if math.isfinite(tx) and math.isfinite(ty):
                dx, dy = tx - est.x_m, ty - est.y_m
                n = math.hypot(dx, dy)
                if n > 1e-6:
                    desired = cmd.profile_speed_m_s * np.array([dx / n, dy / n])
        if not desired.any():
            dx, dy = attractor[0] - est.x_m, attractor[1] - est.y_m
            n = math.hypot(dx, dy)
            if n > 1e-6:
                desired = self.vehicle.max_speed_m_s * np.array([dx / n, dy / n])
        return attractor, desired
