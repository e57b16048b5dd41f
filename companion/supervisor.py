"""The supervisor: asks a planner backend for a command; on error or doubt, stops.

Frontend / backend split, as in ArduPilot: the :class:`Supervisor` owns the
failsafes (no mission, no trustworthy pose estimate, a backend that raises or
finds no path) and hands each control step to the first backend, in priority
order, that wants control. Backends implement :class:`Backend`:

* :class:`StaticPlannerBackend` — the paper's static planner (route cells, DP,
  Bezier smoothing, velocity profile) tracked by pure pursuit, replanned from
  the current pose (receding horizon, reusing the DP tables) when a static
  obstacle blocks the path ahead or the vehicle strays from it;
* a moving-obstacle backend (the velocity-obstacle manoeuvre, paper Sec. 4)
  plugs in ahead of it by wanting control while a moving obstacle is in range.

Everything here is pure: a :class:`WorldView` in (time, estimate, obstacles),
a :class:`Decision` out. No sockets, no clocks.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import math
from typing import Protocol

import numpy as np

from companion.control.braking import (
    arc_points,
    braking_arcs,
    clearance_m,
    clearances_m,
    first_blocked_m,
    rank_key,
    stoppable_speed_m_s,
    stopping_distance_m,
)
from companion.control.progress import ProgressParams
from companion.control.pure_pursuit import PathTracker, PurePursuitParams
from companion.estimate.obstacles import TrackedObstacle
from companion.estimate.pose import PoseEstimate
from companion.estimate.seen import SeenSpace
from companion.mission.scenario import VehicleSpec
from companion.plan.params import PlannerParams
from companion.plan.planner import (
    PlanRequest,
    PlanResult,
    blocking_obstacles,
    plan_path,
    replan_path,
)
from companion.plan.types import Circle, Limits, Pose
from companion.settings import param

__all__ = [
    "AvoidanceMode",
    "SupervisorParams",
    "MissionRoute",
    "WorldView",
    "Decision",
    "Backend",
    "StaticPlannerBackend",
    "Supervisor",
]


class AvoidanceMode(enum.StrEnum):
    """What the companion does about obstacles it senses.

    ``none``: plan once along the corridor and never replan (the baseline);
    ``static``: replan around every obstacle seen, moving ones frozen where
    they are seen; ``hybrid``: static replanning for static obstacles and, for
    moving ones, the moving-obstacle backends registered with the supervisor
    (until one is, moving obstacles are treated as in ``static``).
    """

    NONE = "none"
    STATIC = "static"
    HYBRID = "hybrid"


@dataclasses.dataclass(frozen=True, kw_only=True)
class SupervisorParams:
    """Failsafes and replanning triggers."""

    max_position_sigma_m: float = param(
        1.5, doc="stop when the estimate's position 1-sigma exceeds this", unit="m", gt=0
    )
    max_position_age_s: float = param(
        1.5, doc="stop when no position fix was used for this long", unit="s", gt=0
    )
    replan_cross_track_m: float = param(
        1.5, doc="replan from the current pose when this far off the path", unit="m", gt=0
    )
    retry_period_s: float = param(
        1.0, doc="while no path is found, try again this often", unit="s", gt=0
    )
    goal_radius_m: float = param(
        1.0, doc="within this of the goal the mission is done", unit="m", gt=0
    )
    obstacle_change_m: float = param(
        0.3,
        doc="an obstacle whose centre or radius moved this much is a new one for the planner",
        unit="m",
        gt=0,
    )
    obstacle_sigma_factor: float = param(
        1.0,
        doc="plan around each track's radius plus this many 1-sigma of its radius estimate "
        "(an obstacle seen by few rays grows as more of it is seen)",
        ge=0,
        le=5,
    )
    stop_margin_m: float = param(
        1.0,
        doc="the speed can always stop this far short of the first point not known free",
        unit="m",
        ge=0,
    )
    creep_speed_m_s: float = param(
        0.3,
        doc="below this speed a stop is at rest (speed 0, yaw rate 0), and a capped speed "
        "this low is 0 (no creeping towards what is not known free)",
        unit="m/s",
        gt=0,
    )
    braking_arcs: int = param(
        9,
        doc="constant-curvature braking arcs compared when the path cannot be braked along",
        ge=1,
        le=101,
    )
    drivable_tolerance_m_s: float = param(
        0.5,
        doc="a new path whose profile starts this much below the vehicle's speed asks for "
        "more braking than it has; it is not taken while the current path is clear",
        unit="m/s",
        gt=0,
    )
    undrivable_retry_s: float = param(
        0.2,
        doc="after refusing a path not drivable from the current speed, plan again this soon",
        unit="s",
        gt=0,
    )
    off_path_check_m: float = param(
        0.75,
        doc="this far off the path, the arc the vehicle steers must itself clear the obstacles "
        "while braking to rest, or it brakes on the clearest arc",
        unit="m",
        gt=0,
    )
    sensing_horizon: bool = param(
        True,
        doc="cap the speed so it stops before path not yet seen free by the range sensor "
        "(range, field of view, occlusion)",
    )


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class MissionRoute:
    """The route to drive, in the local ENU frame (from the mission's items)."""

    waypoints_m: np.ndarray
    widths_m: np.ndarray
    mission_id: int = 0
    goal_speed_m_s: float = 0.0


@dataclasses.dataclass(frozen=True, kw_only=True)
class WorldView:
    """What the companion believes at ``t_s``."""

    t_s: float
    estimate: PoseEstimate
    obstacles: tuple[TrackedObstacle, ...] = ()
    seen: SeenSpace | None = None


@dataclasses.dataclass(frozen=True, kw_only=True)
class Decision:
    """A supervisor output: a setpoint, or a stop with its reason.

    ``stop_reason`` is None while driving. ``done`` marks the stop at the goal
    (not a failure); ``alarm`` a stop for a problem (no path, an untrustworthy
    estimate, a failed backend) rather than an expected wait (no mission yet).
    ``replanned`` is True on the step a new path was adopted. ``warning`` says
    why the vehicle drives degraded (a failed replan, the current path kept
    because it is still clear).
    """

    t_s: float
    speed_m_s: float
    yaw_rate_rad_s: float
    backend: str
    stop_reason: str | None = None
    done: bool = False
    alarm: bool = False
    replanned: bool = False
    warning: str | None = None
    plan_version: int = 0
    cross_track_m: float = math.nan
    s_m: float = math.nan


@contextlib.contextmanager
def in_stage(stage: str):
    """Tag an exception raised inside with the stage it came from (``exc.stage``).

    The supervisor names the stage in the stop reason of a backend that raised
    ("static planner failed: ..."); the innermost tag wins.
    """
    try:
        yield
    except Exception as exc:
        if getattr(exc, "stage", None) is None:
            with contextlib.suppress(AttributeError):
                exc.stage = stage
        raise


def _stop(t_s: float, backend: str, reason: str, **kw) -> Decision:
    return Decision(
        t_s=t_s, speed_m_s=0.0, yaw_rate_rad_s=0.0, backend=backend, stop_reason=reason, **kw
    )


class Backend(Protocol):
    """A planner the supervisor can hand a control step to."""

    name: str

    def set_route(self, route: MissionRoute | None) -> None:
        """A new mission (or none)."""

    def wants_control(self, view: WorldView) -> bool:
        """Should this backend drive now?"""

    def step(self, view: WorldView) -> Decision:
        """The command for this step (may raise: the supervisor then stops)."""


class StaticPlannerBackend:
    """Static planner + pure pursuit, replanned as the world changes (paper Secs. 2-3).

    Parameters
    ----------
    vehicle : VehicleSpec
        Body width and limits.
    planner : PlannerParams
    pursuit : PurePursuitParams
    progress : ProgressParams
    params : SupervisorParams
    avoidance : AvoidanceMode
        ``none`` plans once and ignores obstacles.
    """

    name = "static"

    def __init__(
        self,
        *,
        vehicle: VehicleSpec,
        planner: PlannerParams,
        pursuit: PurePursuitParams,
        progress: ProgressParams,
        params: SupervisorParams,
        avoidance: AvoidanceMode = AvoidanceMode.HYBRID,
    ):
        self.vehicle = vehicle
        self.planner = planner
        self.pursuit = pursuit
        self.progress = progress
        self.params = params
        self.avoidance = avoidance
        self.limits = Limits(
            max_speed_m_s=vehicle.max_speed_m_s,
            max_tangential_accel_m_s2=vehicle.max_tangential_accel_m_s2,
            max_radial_accel_m_s2=vehicle.max_radial_accel_m_s2,
            max_yaw_rate_rad_s=vehicle.max_yaw_rate_rad_s,
            speed_lag_s=vehicle.speed_time_constant_s,
        )
        self.route: MissionRoute | None = None
        self.result: PlanResult | None = None
        self.tracker: PathTracker | None = None
        self.plan_version = 0
        self.plans: list[tuple[float, PlanResult]] = []  # every adopted plan, for reports
        self._planned_obstacles: tuple[Circle, ...] = ()
        self._failure: str | None = None
        self._last_attempt_s = -math.inf
        self._failed_obstacles: tuple[Circle, ...] | None = None
        self._speed_cmd = 0.0  # the last speed commanded, m/s
        self._speed_t = -math.inf
        # the obstacle map returns the same tuple until it changes: so do the circles
        self._seen_obstacles: tuple[TrackedObstacle, ...] | None = None
        self._seen_circles: tuple[Circle, ...] = ()
        self._unchanged_pair: tuple = (None, None)  # (circles, planned) found unchanged
        self._circle_of: dict = {}  # id(obstacle) -> (obstacle, its circle)
        self._than_ids: tuple = (None, set())  # a circle set and the ids of its circles
        self._seen_track_ids: tuple[int, ...] = ()
        self._seen_kept: tuple[TrackedObstacle, ...] = ()
        # with a moving-obstacle backend ahead of it, the tracks it handles (a predicate
        # on TrackedObstacle) are not planned around
        self.ignore_track = None
        self._replan_request: str | None = None
        self._planned_track_ids: frozenset[int] = frozenset()
        self._stopping = False
        # a stop for "no feasible path": until a plan is adopted (or the route changes; both
        # clear it, as they clear _failure) the speed never rises, whichever backend drove
        # in between and whether or not a step is capped
        self._failure_stop = False
        self._held = False  # at rest, held by the free distance ahead
        self._next_try_s = -math.inf
        self._rows_of: tuple = (None, np.zeros((0, 3)))  # (circles, their rows)
        self._free_memo: tuple = (None, math.inf)  # (step key, free distance)
        self._refits_counted: set[tuple[int, int]] = set()
        self.counters = dict.fromkeys(COUNTERS, 0)

    @property
    def replans(self) -> int:
        """Plans adopted after the first one of the current mission."""
        return max(0, len(self.plans) - 1)

    def set_route(self, route: MissionRoute | None) -> None:
        self.route = route
        self.result = None
        self.tracker = None
        self._speed_cmd, self._speed_t = 0.0, -math.inf
        self.plans = []
        self._failure = None
        self._last_attempt_s = -math.inf
        self._failed_obstacles = None
        self._stopping = False
        self._failure_stop = False
        self._next_try_s = -math.inf
        self._replan_request = None  # asked for on the route before

    def wants_control(self, view: WorldView) -> bool:
        return True

    def _circles(self, view: WorldView) -> tuple[Circle, ...]:
        if self.avoidance is AvoidanceMode.NONE:
            return ()
        if view.obstacles is not self._seen_obstacles:
            # an obstacle the map reports as the same object keeps its circle
            # planned with its radius plus its uncertainty (so that a refit rarely blocks)
            f = self.params.obstacle_sigma_factor
            before, now, out = self._circle_of, {}, []
            kept = view.obstacles
            if self.ignore_track is not None:
                # the moving-obstacle backend's tracks are its own (paper Sec. 4)
                kept = tuple(o for o in view.obstacles if not self.ignore_track(o))
            for o in kept:
                hit = before.get(id(o))
                if hit is not None and hit[0] is o:
                    c = hit[1]
                else:
                    grown = o.radius_m + f * max(o.radius_sigma_m, 0.0)
                    c = Circle(o.center_m, grown, bool(o.is_moving))
                now[id(o)] = (o, c)
                out.append(c)
            self._circle_of = now
            self._seen_obstacles = view.obstacles
            self._seen_circles = tuple(out)
            self._seen_track_ids = tuple(o.track_id for o in kept)
            self._seen_kept = kept
        return self._near_capped(view, self._seen_circles)

    def _near_capped(self, view: WorldView, circles: tuple[Circle, ...]) -> tuple[Circle, ...]:
        """The circles, an uncertainty growth that would reach the body cut back.

        Growing a track by its radius uncertainty must not make a body that is clear
        of the track's own circle overlap it (only a real overlap is a stop): such a
        growth stops 1 cm short of the body.
        """
        f = self.params.obstacle_sigma_factor
        if f == 0.0 or not circles:
            return circles
        est = view.estimate
        half = 0.5 * self.vehicle.width_m
        out = None
        for i, (o, c) in enumerate(zip(self._seen_kept, circles, strict=False)):
            gap = math.hypot(est.x_m - c.center_m[0], est.y_m - c.center_m[1]) - half
            if c.radius_m > o.radius_m and gap < c.radius_m:
                if out is None:
                    out = list(circles)
                out[i] = Circle(c.center_m, max(o.radius_m, min(c.radius_m, gap - 0.01)), c.moving)
        return circles if out is None else tuple(out)

    def _changed(self, circles: tuple[Circle, ...], than: tuple[Circle, ...]) -> bool:
        """Does ``circles`` hold an obstacle that ``than`` does not (within tolerance)?"""
        if not circles or circles is than:
            return False
        if not than:
            return True
        tol = self.params.obstacle_change_m
        # the circles of ``than`` themselves are known; compare the others
        if self._than_ids[0] is not than:
            self._than_ids = (than, {id(o) for o in than})
        known = self._than_ids[1]
        circles = [o for o in circles if id(o) not in known]
        if not circles:
            return False
        # all pairs at once (a Python double loop cost ~10 ms per step with ~80 tracks)
        c = np.array([[o.center_m[0], o.center_m[1], o.radius_m] for o in circles], float)
        o = np.array([[o.center_m[0], o.center_m[1], o.radius_m] for o in than], float)
        near = np.hypot(c[:, None, 0] - o[None, :, 0], c[:, None, 1] - o[None, :, 1]) <= tol
        known = near & (c[:, None, 2] <= o[None, :, 2] + tol)
        return not bool(known.any(axis=1).all())

    def _plan(self, view: WorldView, circles: tuple[Circle, ...]) -> PlanResult:
        est = view.estimate
        route = self.route
        request = PlanRequest(
            waypoints_m=route.waypoints_m,
            widths_m=route.widths_m,
            limits=self.limits,
            vehicle_width_m=self.vehicle.width_m,
            start=Pose(est.x_m, est.y_m, est.heading_rad, max(0.0, est.speed_m_s)),
            obstacles=circles,
            goal_speed_m_s=route.goal_speed_m_s,
            params=self.planner,
        )
        if self.result is not None and self.result.ok:
            return replan_path(self.result, request)
        return plan_path(request)

    def step(self, view: WorldView) -> Decision:
        t = view.t_s
        if self.route is None:
            return _stop(t, self.name, "no mission")
        est = view.estimate
        goal = self.route.waypoints_m[-1]
        if math.hypot(est.x_m - goal[0], est.y_m - goal[1]) <= self.params.goal_radius_m:
            return self._arrive(t, est)
        circles = self._circles(view)
        cmd = None
        why = self._blocked_reason(circles)
        if self.tracker is not None:
            with in_stage("tracker"):
                cmd = self.tracker.step(est.x_m, est.y_m, est.heading_rad, est.speed_m_s)
            if (
                why is None
                and abs(cmd.cross_track_m) > self.params.replan_cross_track_m
                and self.avoidance is not AvoidanceMode.NONE
            ):
                why = f"{abs(cmd.cross_track_m):.1f} m off the path"
        # handed back: from the current state, whatever the old path was (blocked or
        # not; it is where the vehicle was before the manoeuvre, not where it is), and
        # until a plan is adopted (_adopt clears the request)
        handed_back = self._replan_request is not None
        if handed_back:
            why = why or self._replan_request
            self._next_try_s = -math.inf
        if (
            why is None
            and self._held
            and t - self._last_attempt_s >= self.params.retry_period_s
            and self.avoidance is not AvoidanceMode.NONE
        ):
            why = "held short of what is not known free"  # a new path may see round it
        replanned = False
        bare_note = None  # why the plan ignored the uncertainty growth, when it did
        if why is not None and t >= self._next_try_s and self._should_try(t, circles):
            self._last_attempt_s = t
            at_rest = est.speed_m_s < self.params.creep_speed_m_s
            with in_stage("planner"):
                result = self._plan(view, circles)
                if not result.ok and self.tracker is None and at_rest:
                    result, bare_note = self._plan_without_growth(view, circles, result)
            if (
                result.ok
                and not handed_back
                and cmd is not None
                and (not self._drivable(result, est) or self._switches_side(result, cmd.s_m, est))
                and self._usable(view, cmd.s_m)
            ):
                # the new path asks for more braking than the vehicle has (a switch
                # of sides at speed): keep the current one while it is clear
                self.counters["undrivable_plans"] += 1
                self._next_try_s = t + self.params.undrivable_retry_s
                result = None
            if result is not None:
                replanned = self._adopt(t, result, circles)
            if replanned:
                with in_stage("tracker"):
                    cmd = self.tracker.step(est.x_m, est.y_m, est.heading_rad, est.speed_m_s)
        if self.tracker is None:
            # never had a path on this mission: brake (steering the best arc while moving)
            return self.brake(
                view, self._failure or why or "planning", alarm=self._failure is not None
            )
        if cmd.arrived:
            return self._arrive(t, est)
        decision = self._drive(view, cmd, replanned)
        if replanned and bare_note is not None and decision.warning is None:
            decision = dataclasses.replace(decision, warning=bare_note)
        return decision

    def _plan_without_growth(
        self, view: WorldView, circles: tuple[Circle, ...], failed: PlanResult
    ) -> tuple[PlanResult, str | None]:
        """A plan around the tracks' estimated radii, when their uncertainty growth blocks.

        Asked at rest with no path yet on the mission (at start-up, or a companion
        restarted beside a stopped rover). A track seen by few rays (at the edge of the
        sensor's sector, far off) grows by ``obstacle_sigma_factor`` of its radius
        sigma, and at rest it stays seen that way: grown, it can close the corridor for
        good, and a vehicle that never moves never sees it better. The path is planned
        around the bare estimates instead; the speed along it is still capped to stop
        short of the grown circles (:meth:`_free_distance`), so the vehicle closes in on
        them only as fast as it can stop, and replans as they shrink.

        Not asked with a path: a failed replan keeps the path, and its stop holds the
        vehicle short of the grown circles while the view changes. Asked there too, on
        held-out pinch worlds, a plan round the bare wall discs from rest led the body's
        corner into one.

        Returns the plan and what to tell the ground station, or ``(failed, None)`` when
        no circle is grown or the bare plan fails too.
        """
        pairs = tuple(zip(self._seen_kept, circles, strict=True))  # _circles: one per track
        if not any(c.radius_m > o.radius_m for o, c in pairs):
            return failed, None  # nothing grown: the bare plan is the one that failed
        result = self._plan(view, tuple(Circle(c.center_m, o.radius_m, c.moving) for o, c in pairs))
        if not result.ok:
            return failed, None
        self.counters["bare_radius_plans"] += 1
        return result, (
            f"{failed.reason}, with each obstacle grown by its radius uncertainty; planned "
            "around the estimated radii, held short of the grown ones"
        )

    def request_replan(self, reason: str) -> None:
        """Replan from the current state at the next step (a hand-back from another backend).

        The plan from there is taken even where a replan for another reason would be
        refused (not drivable from the speed now, or passing a near obstacle on the other
        side while the current path is clear): the current path is where the vehicle was
        before the other backend drove. Asked again each step until a plan is adopted.
        """
        self._replan_request = reason

    def note_command(self, t_s: float, speed_m_s: float) -> None:
        """Another backend commanded this speed: the next shaped command starts from it."""
        self._speed_cmd, self._speed_t = float(speed_m_s), float(t_s)
        self._stopping = False

    def _drivable(self, result: PlanResult, est: PoseEstimate) -> bool:
        """Can the vehicle, at its speed now, follow ``result``'s profile from its start?

        The velocity profile starts at the vehicle's speed when the limits allow it,
        and lower when a curve ahead is too close to brake for at at_max (see
        :func:`companion.plan.velocity.velocity_profile`): then the path is not
        drivable from here.
        """
        traj = result.trajectory
        if traj.speed_m_s.size == 0:
            return False
        v0 = min(max(est.speed_m_s, 0.0), self.limits.max_speed_m_s)
        return float(traj.speed_m_s[0]) >= v0 - self.params.drivable_tolerance_m_s

    def _switches_side(self, result: PlanResult, s_m: float, est: PoseEstimate) -> bool:
        """Does ``result`` pass a near obstacle on the other side than the current path?

        Near: within the stopping distance at top speed ahead of the vehicle. At speed,
        a switch of sides is a swerve across the obstacle's front that a lagging
        vehicle may not make; while the current path is still usable it is kept (the
        side is switched only when the current side is blocked).
        """
        if self.result is None or not self._seen_circles:
            return False
        at = self.limits.max_tangential_accel_m_s2
        reach = stopping_distance_m(
            self.limits.max_speed_m_s, at, self.vehicle.speed_time_constant_s
        )
        c = np.array([o.center_m for o in self._seen_circles], float)
        near = np.hypot(c[:, 0] - est.x_m, c[:, 1] - est.y_m) <= reach + 5.0
        if not near.any():
            return False
        c = c[near]
        old = _sides(self.result.trajectory, c, from_s_m=s_m, length_m=2.0 * reach)
        new = _sides(result.trajectory, c, from_s_m=0.0, length_m=2.0 * reach)
        return bool(np.any((old != 0) & (new != 0) & (old != new)))

    def _usable(self, view: WorldView, s_m: float) -> bool:
        """Can the vehicle still stop on the current path before anything not known free?"""
        v_now = max(view.estimate.speed_m_s, 0.0)
        at = self.limits.max_tangential_accel_m_s2
        lag = self.vehicle.speed_time_constant_s
        room = self._free_ahead(view, s_m) - self._stop_short_m
        return room >= stopping_distance_m(v_now, at, lag)

    def _drive(self, view: WorldView, cmd, replanned: bool) -> Decision:
        """Follow the current path at a speed that can stop before anything not known free.

        The free distance ahead ends at the first sample of the remaining path that
        lies in a grown obstacle or (with a sensor) outside the space seen free. When
        the vehicle can still stop within it, it follows the path at the capped
        speed; a failed replan keeps such a path (DESIGN.md, "a failed replan never
        drops a path that is still clear"). When it cannot, the path is no longer
        usable: it brakes on the braking arc (or the path) of largest clearance.
        """
        t, est = view.t_s, view.estimate
        sp = self.params
        v_now = max(est.speed_m_s, 0.0)
        at = self.limits.max_tangential_accel_m_s2
        lag = self.vehicle.speed_time_constant_s
        free_m = self._free_ahead(view, cmd.s_m)
        room = free_m - self._stop_short_m
        cap = (
            stoppable_speed_m_s(room, at, lag)
            if self.avoidance is not AvoidanceMode.NONE
            else math.inf
        )
        capped = cap < cmd.speed_m_s
        speed = min(cmd.speed_m_s, cap)
        if speed < sp.creep_speed_m_s and capped:
            speed = 0.0  # no creeping up to what is not known free
        self._held = speed == 0.0 and capped and v_now < sp.creep_speed_m_s
        failure = self._failure
        usable = room >= stopping_distance_m(v_now, at, lag) or v_now < sp.creep_speed_m_s
        if usable and abs(cmd.cross_track_m) > sp.off_path_check_m and v_now >= sp.creep_speed_m_s:
            # off the path, the path's clearance says little about where the vehicle goes:
            # the arc it is steering now, braked to rest, must clear the obstacles too
            usable = self._arc_clear(view, cmd.yaw_rate_rad_s / v_now, v_now)
        if not usable:
            why = failure or (
                "the path ahead is not known free "
                f"({max(free_m, 0.0):.1f} m, stopping takes {stopping_distance_m(v_now, at, lag):.1f} m)"
            )
            self._failure_stop = failure is not None
            return self.brake(view, why, alarm=failure is not None)
        if failure is not None and capped:
            self._failure_stop = True  # the failure is what slows it down: a stop begins
        hold = ((self._stopping and capped) or self._failure_stop) and not replanned
        if hold:
            # a stop in progress: the speed follows the stoppable curve down, never back up
            speed = min(speed, self._speed_cmd)
        else:
            self._stopping = False
        stop_reason = warning = None
        if failure is not None:
            text = f"{failure}; keeping the current path (clear for {min(free_m, 1e4):.0f} m)"
            if capped or self._failure_stop:
                stop_reason = text  # the failure is what slows it down
            else:
                warning = text
            self.counters["kept_path_steps"] += 1
        elif capped and math.isfinite(free_m):
            self.counters["horizon_capped_steps"] += 1
        return Decision(
            t_s=t,
            speed_m_s=self._shape(t, speed, est, at_most=self._speed_cmd if hold else math.inf),
            yaw_rate_rad_s=cmd.yaw_rate_rad_s,
            backend=self.name,
            stop_reason=stop_reason,
            alarm=stop_reason is not None,
            warning=warning,
            replanned=replanned,
            plan_version=self.plan_version,
            cross_track_m=cmd.cross_track_m,
            s_m=cmd.s_m,
        )

    @property
    def _stop_short_m(self) -> float:
        """How far short of the first point not known free the reference point stops, m.

        The margin, plus how far the body's corners reach beyond the disc of half its
        width that the planner grows obstacles by (half the diagonal less half the
        width: a vehicle stopping with an obstacle off its nose has a front corner
        half a diagonal from its reference point).
        """
        v = self.vehicle
        return self.params.stop_margin_m + max(
            0.0, 0.5 * (math.hypot(v.length_m, v.width_m) - v.width_m)
        )

    def _circle_rows(self) -> np.ndarray:
        """The seen circles (bare, with their uncertainty growth) as (O, 3) rows, m.

        Built once per tuple of circles (the map returns the same tuple until a scan
        changes it), not in every step's free-distance and braking checks.
        """
        circles = self._seen_circles
        if self._rows_of[0] is not circles:
            rows = np.array([[c.center_m[0], c.center_m[1], c.radius_m] for c in circles], float)
            self._rows_of = (circles, rows.reshape(-1, 3))
        return self._rows_of[1]

    def _free_ahead(self, view: WorldView, s_m: float) -> float:
        """Arc length from ``s_m`` to the first point of the path not known free, m.

        Asked twice in a step that weighs a new path against the current one: the
        second time it is the first's value.
        """
        key = (view.t_s, s_m, self.result, self._seen_circles, view.seen)
        if self._free_memo[0] == key:
            return self._free_memo[1]
        free = self._free_distance(view, s_m)
        self._free_memo = (key, free)
        return free

    def _free_distance(self, view: WorldView, s_m: float) -> float:
        if self.avoidance is AvoidanceMode.NONE or self.result is None:
            return math.inf
        traj = self.result.trajectory
        v_top = max(self.limits.max_speed_m_s, view.estimate.speed_m_s)
        at = self.limits.max_tangential_accel_m_s2
        window = stopping_distance_m(v_top, at, self.vehicle.speed_time_constant_s)
        window += 2.0 * self._stop_short_m
        k0 = max(0, int(np.searchsorted(traj.s_m, s_m, side="right")) - 1)
        k1 = int(np.searchsorted(traj.s_m, s_m + window, side="right")) + 1
        s, xy = traj.s_m[k0:k1], traj.xy_m[k0:k1]
        if s.size == 0:
            return math.inf
        # an obstacle that moved or grew by less than the replan tolerance does not
        # trigger a replan, so it does not block here either (the margin covers it), but
        # never closer than 10 cm beyond the body's side
        half = 0.5 * self.vehicle.width_m
        grow = max(self.result.request.grow_m - self.params.obstacle_change_m, half + 0.1)
        obs = None
        if self._seen_circles:
            obs = self._circle_rows().copy()
            obs[:, 2] += grow
        seen = None
        space = view.seen
        if space is not None and self.params.sensing_horizon:
            seen = space.seen(xy, t_s=view.t_s)
        lead = float(getattr(self.result, "lead_in_m", 0.0))
        if lead > 0.0 and s[0] < lead and obs is not None:
            # on a lead-in out of a margin only the bare body counts (as for path_blocked)
            on = s < lead
            bare = obs.copy()
            bare[:, 2] += half - grow
            first = first_blocked_m(
                s[on], xy[on], obstacles_m=bare, seen=seen[on] if seen is not None else None
            )
            if math.isfinite(first):
                return first + float(s[0]) - s_m
            rest = first_blocked_m(
                s[~on], xy[~on], obstacles_m=obs, seen=seen[~on] if seen is not None else None
            )
            if math.isfinite(rest):
                return rest + float(s[~on][0]) - s_m
            free = math.inf
        else:
            free = first_blocked_m(s, xy, obstacles_m=obs, seen=seen)
        if not math.isfinite(free):
            # known free over the whole window (longer than any stopping distance); a
            # window that reaches the path's end (the goal) is free for good
            return math.inf if s[-1] >= traj.s_m[-1] else float(s[-1]) - s_m
        return free + float(s[0]) - s_m

    def _arc_clear(self, view: WorldView, curvature_1_m: float, v_now: float) -> bool:
        """Does braking to rest on this arc keep the body (a disc of half its width) clear?"""
        circles = self._seen_circles
        if not circles:
            return True
        est = view.estimate
        at = self.limits.max_tangential_accel_m_s2
        length = stopping_distance_m(v_now, at, self.vehicle.speed_time_constant_s)
        pts = arc_points(est.x_m, est.y_m, est.heading_rad, np.array([curvature_1_m]), length, 16)
        obs = self._circle_rows()
        return bool(
            clearance_m(pts, obstacles_m=obs, body_radius_m=0.5 * self.vehicle.width_m)[0] > 0
        )

    def brake(self, view: WorldView, reason: str, *, alarm: bool = True) -> Decision:
        """A stop that keeps steering (DESIGN.md, "Safety invariants").

        The speed ramps down at the braking limit: each command is the vehicle's
        speed less ``at_max x max(tau, dt)``, which a first-order speed lag ``tau``
        turns into a deceleration of ``at_max``. The yaw rate follows whichever of
        the last path (pure pursuit on it) and a small set of constant-curvature
        braking arcs keeps the body farthest from the obstacles and the corridor's
        edges over the stopping distance; the path wins ties. At rest it is a plain
        stop (speed 0, yaw rate 0).
        """
        t, est = view.t_s, view.estimate
        v_now = max(est.speed_m_s, 0.0)
        at = self.limits.max_tangential_accel_m_s2
        lag = self.vehicle.speed_time_constant_s
        # the control period (a long gap since the last command is no period)
        dt = min(max(t - self._speed_t, 0.0), 0.25) if math.isfinite(self._speed_t) else 0.0
        speed = max(0.0, v_now - at * max(lag, dt))
        if self._stopping and math.isfinite(self._speed_t):
            # during a stop, never above the last command less a step of at_max (robust
            # to an estimate of the speed that lags the vehicle's)
            speed = max(0.0, min(speed, self._speed_cmd - at * dt))
        self._speed_cmd, self._speed_t = speed, t
        if v_now < self.params.creep_speed_m_s:
            return _stop(t, self.name, reason, alarm=alarm, plan_version=self.plan_version)
        if not self._stopping:
            self.counters["stops_while_moving"] += 1
        self._stopping = True
        try:
            yaw = self._braking_yaw_rate(view, v_now)
        except Exception:  # noqa: BLE001 - the brake must not fail: brake straight
            self.counters["brake_errors"] += 1
            yaw = 0.0
        return Decision(
            t_s=t,
            speed_m_s=speed,
            yaw_rate_rad_s=yaw,
            backend=self.name,
            stop_reason=reason,
            alarm=alarm,
            plan_version=self.plan_version,
        )

    def _braking_yaw_rate(self, view: WorldView, v_now: float) -> float:
        est = view.estimate
        at = self.limits.max_tangential_accel_m_s2
        lag = self.vehicle.speed_time_constant_s
        half = 0.5 * self.vehicle.width_m
        obs = self._circle_rows()
        region = None
        if self.result is not None and self.result.checker is not None:
            region = self.result.checker.region
        slack = self.planner.safety_margin_m
        path_cmd = None
        path_key = None
        if self.tracker is not None and self.result is not None:
            try:
                path_cmd = self.tracker.step(est.x_m, est.y_m, est.heading_rad, est.speed_m_s)
            except Exception:  # noqa: BLE001 - a failed tracker: brake on the arcs alone
                self.counters["brake_errors"] += 1
        if path_cmd is not None:
            traj = self.result.trajectory
            d_stop = stopping_distance_m(v_now, at, lag)
            s0 = path_cmd.s_m
            k0 = max(0, int(np.searchsorted(traj.s_m, s0, side="right")) - 1)
            k1 = int(np.searchsorted(traj.s_m, s0 + d_stop, side="right")) + 1
            pts = traj.xy_m[k0:k1]
            if pts.shape[0] and not path_cmd.arrived:
                if abs(path_cmd.cross_track_m) > self.params.off_path_check_m:
                    # off the path: what pursuing it does now is the arc it steers
                    k = path_cmd.yaw_rate_rad_s / max(v_now, 1e-3)
                    pts = arc_points(est.x_m, est.y_m, est.heading_rad, np.array([k]), d_stop, 16)
                else:
                    pts = np.vstack([[est.x_m, est.y_m], pts])[None]
                o_c, c_c = clearances_m(
                    pts, obstacles_m=obs, body_radius_m=half, region=region, region_slack_m=slack
                )
                path_key = rank_key(float(o_c[0]), float(c_c[0]))
        arcs = braking_arcs(
            x_m=est.x_m,
            y_m=est.y_m,
            heading_rad=est.heading_rad,
            speed_m_s=v_now,
            decel_m_s2=at,
            lag_s=lag,
            max_yaw_rate_rad_s=self.pursuit.max_yaw_rate_rad_s,
            max_radial_accel_m_s2=self.limits.max_radial_accel_m_s2,
            obstacles_m=obs,
            body_radius_m=half,
            region=region,
            region_slack_m=slack,
            n_arcs=self.params.braking_arcs,
        )
        best = arcs[0]
        if path_key is not None and path_key <= best.key:
            return path_cmd.yaw_rate_rad_s  # the path is as clear as the best arc: keep it
        self.counters["braking_arc_steps"] += 1
        w = best.curvature_1_m * v_now
        w_max = self.pursuit.max_yaw_rate_rad_s
        return float(max(-w_max, min(w_max, w)))

    def _shape(
        self, t: float, speed_m_s: float, est: PoseEstimate, at_most: float = math.inf
    ) -> float:
        """The speed command, kept within what the vehicle may do (paper eq. 2).

        The profile is looked up at the vehicle's position; a vehicle that lags its
        command (it always does) would be asked to brake harder than at_max, and
        to speed up out of a turn while its yaw rate still lags. So the command
        changes by at most at_max per second; it stays within at_max x tau of the
        vehicle's speed (a first-order lag tau then accelerates at most at_max);
        and it never exceeds ar_max divided by the yaw rate the vehicle has now.
        """
        dt = t - self._speed_t if math.isfinite(self._speed_t) else 0.0
        at = self.limits.max_tangential_accel_m_s2
        step = at * max(dt, 0.0)
        v = min(max(speed_m_s, self._speed_cmd - step), self._speed_cmd + step)
        band = at * max(self.vehicle.speed_time_constant_s, dt)
        v_now = max(est.speed_m_s, 0.0)
        v = min(max(v, v_now - band), v_now + band)
        w = abs(est.yaw_rate_rad_s)
        if w > 1e-3:
            v = min(v, max(self.limits.max_radial_accel_m_s2 / w, self._speed_cmd - step))
        v = max(0.0, min(v, at_most))
        self._speed_cmd, self._speed_t = v, t
        return v

    def _arrive(self, t: float, est: PoseEstimate) -> Decision:
        """At the goal: come to rest at the tangential limit, not with a step to zero."""
        v = self._shape(t, 0.0, est)
        return Decision(
            t_s=t,
            speed_m_s=v,
            yaw_rate_rad_s=0.0,
            backend=self.name,
            stop_reason="goal reached",
            done=True,
            plan_version=self.plan_version,
        )

    def _should_try(self, t: float, circles: tuple[Circle, ...]) -> bool:
        """Plan now? Always after a success; after a failure, when the world changed
        (an obstacle came or went) or the retry period passed."""
        if self._failure is None or self._failed_obstacles is None:
            return True
        if t - self._last_attempt_s >= self.params.retry_period_s:
            return True
        failed = self._failed_obstacles
        return self._changed(circles, failed) or self._changed(failed, circles)

    def _adopt(self, t: float, result: PlanResult, circles: tuple[Circle, ...]) -> bool:
        """Take a successful plan (True); remember a failure and drop the path (False)."""
        if result.ok:
            self.result = result
            self.tracker = PathTracker(result.trajectory, self.pursuit, self.progress)
            self.plan_version += 1
            # refits are counted once per path and track; the new path has none counted yet
            self._refits_counted.clear()
            self.plans.append((t, result))
            self._planned_obstacles = circles
            self._planned_track_ids = frozenset(self._seen_track_ids)
            self._failure = None
            self._replan_request = None  # a plan from the current state answers it
            self._failed_obstacles = None
            self._stopping = False
            self._failure_stop = False
            return True
        # keep the current path: _drive follows it while it can still stop before
        # anything not known free, and brakes along it (or on a braking arc) when not
        self.counters["failed_replans"] += 1
        self._failure = f"no feasible path: {result.reason}"
        self._failed_obstacles = circles
        return False

    def _blocked_reason(self, circles: tuple[Circle, ...]) -> str | None:
        """Why the current path cannot be kept (no path, or an obstacle on it), or None."""
        if self.tracker is None or self.result is None:
            return self._failure or "planning"
        if self.avoidance is AvoidanceMode.NONE:
            return None
        if self._failure is not None:
            return self._failure  # a kept path after a failed replan: keep retrying
        planned = self._planned_obstacles
        if self._unchanged_pair[0] is circles and self._unchanged_pair[1] is planned:
            return None  # the same comparison as in the last step
        if self._changed(circles, planned):
            prog = self.tracker.last_progress
            s = prog.s_m if prog is not None else 0.0
            hit = blocking_obstacles(self.result, circles, from_s_m=s)
            if hit:
                ids = self._seen_track_ids if circles is self._seen_circles else ()
                refit = {ids[i] for i in hit if i < len(ids) and ids[i] in self._planned_track_ids}
                new = {(self.plan_version, i) for i in refit} - self._refits_counted
                if new:
                    # an obstacle planned around grew or moved onto the path (a refit);
                    # counted once per path and track
                    self.counters["refit_blocks"] += 1
                    self._refits_counted |= new
                return "an obstacle blocks the path"
            # seen, and clear of the path: keep tracking it (paper Sec. 2.4)
            self._planned_obstacles = circles
        else:
            self._unchanged_pair = (circles, planned)
        return None


def _sides(traj, centers_m: np.ndarray, *, from_s_m: float, length_m: float) -> np.ndarray:
    """On which side of the path each centre lies at its closest point: +1 left, -1 right.

    Over the path's arc ``[from_s_m, from_s_m + length_m]``; 0 for a centre whose closest
    point is an end of that stretch (not passed beside).
    """
    k0 = max(0, int(np.searchsorted(traj.s_m, from_s_m, side="right")) - 1)
    k1 = int(np.searchsorted(traj.s_m, from_s_m + length_m, side="right")) + 1
    xy = traj.xy_m[k0:k1]
    out = np.zeros(centers_m.shape[0], int)
    if xy.shape[0] < 3:
        return out
    d = np.hypot(xy[None, :, 0] - centers_m[:, None, 0], xy[None, :, 1] - centers_m[:, None, 1])
    j = np.argmin(d, axis=1)
    inner = (j > 0) & (j < xy.shape[0] - 1)
    jj = np.clip(j, 1, xy.shape[0] - 2)
    t = xy[jj + 1] - xy[jj - 1]
    w = centers_m - xy[jj]
    cross = t[:, 0] * w[:, 1] - t[:, 1] * w[:, 0]
    out[inner] = np.sign(cross[inner]).astype(int)
    return out


# What the static backend counts over a mission (reports and benchmarks).
COUNTERS = (
    "failed_replans",  # plan attempts that found no path
    "refit_blocks",  # times a track already planned around blocked the path after a refit
    "stops_while_moving",  # stops begun while the vehicle moved
    "braking_arc_steps",  # stop steps steered by a braking arc rather than the path
    "kept_path_steps",  # steps driven on a path kept after a failed replan
    "undrivable_plans",  # new paths refused: not drivable from the speed now, current clear
    "horizon_capped_steps",  # steps whose speed was capped by the free distance ahead
    "brake_errors",  # braking steps whose path or arcs raised (see brake)
    "bare_radius_plans",  # plans around the bare radii: the uncertainty growth blocked
)


class Supervisor:
    """Picks the backend that drives; stops the vehicle when in doubt.

    Parameters
    ----------
    backends : list of Backend
        In priority order; the last one should always want control (the static
        planner).
    params : SupervisorParams
    """

    def __init__(self, backends: list[Backend], params: SupervisorParams):
        if not backends:
            raise ValueError("the supervisor needs at least one backend")
        self.backends = list(backends)
        self.params = params
        self.route: MissionRoute | None = None
        self.active: str | None = None
        self.last_error: str | None = None
        #: (stage, exception) of a backend that raised in the last step, else None
        self.fault: tuple[str, Exception] | None = None

    def set_route(self, route: MissionRoute | None) -> None:
        self.route = route
        for b in self.backends:
            b.set_route(route)

    def step(self, view: WorldView) -> Decision:
        t = view.t_s
        self.fault = None
        if self.route is None:
            return _stop(t, "supervisor", "no mission")
        est = view.estimate
        p = self.params
        if not est.initialized:
            return _stop(t, "supervisor", "waiting for a position and heading estimate")
        if not est.is_trustworthy(p.max_position_sigma_m, p.max_position_age_s):
            return self._safe_stop(
                view,
                f"position estimate not trustworthy (1-sigma {est.position_sigma_m:.1f} m, "
                f"last fix {est.position_age_s:.1f} s ago)",
            )
        for backend in self.backends:
            try:
                if not backend.wants_control(view):
                    continue
                decision = backend.step(view)
            except Exception as exc:  # noqa: BLE001 - any backend failure stops the vehicle
                stage = getattr(exc, "stage", None)
                where = backend.name if stage is None else f"{backend.name} {stage}"
                self.fault = (where, exc)
                self.last_error = f"{where} failed: {type(exc).__name__}: {_short(exc)}"
                return self._safe_stop(view, self.last_error)
            self.active = backend.name
            return decision
        return self._safe_stop(view, "no backend wants control")

    def safe_stop(self, view: WorldView, reason: str) -> Decision:
        """A stop with an alarm for a fault outside the supervisor (see :meth:`_safe_stop`)."""
        return self._safe_stop(view, reason)

    def _safe_stop(self, view: WorldView, reason: str) -> Decision:
        """Stop with an alarm, braking while steering along the last path if a backend can.

        The last backend with a ``brake`` method (the static planner) brakes along
        its path or on the clearest braking arc; if that fails too, a plain stop.
        """
        for backend in reversed(self.backends):
            brake = getattr(backend, "brake", None)
            if brake is None:
                continue
            try:
                d = brake(view, reason, alarm=True)
            except Exception as exc:  # noqa: BLE001 - the last resort is a plain stop
                self.last_error = f"{reason}; braking failed: {type(exc).__name__}: {exc}"
                break
            return dataclasses.replace(d, backend="supervisor")
        return _stop(view.t_s, "supervisor", reason, alarm=True)


def _short(exc: Exception, n: int = 60) -> str:
    """An exception's message cut to ``n`` characters (stop reasons go out as STATUSTEXT)."""
    text = str(exc)
    return text if len(text) <= n else text[: n - 3] + "..."
