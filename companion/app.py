"""The companion process: link -> estimate -> supervisor -> setpoints, one control step at a time.

:class:`Companion` is the whole product minus the clock: :meth:`Companion.step`
takes the time (``now_s``) and does one control period's work:

1. read the link (:class:`~companion.link.client.AutopilotLink`): telemetry,
   scans, mission downloads, mode changes;
2. a new mission: turn its items into the route in the local ENU frame around
   home (seq 0), with the corridor widths of its width items;
3. the pose filter: predict to ``now_s`` with the setpoint in force, then fuse
   the position fix, heading and velocity that arrived; on a slow link
   (``loop.latency_compensation``, the one-way delay ``d`` measured with
   ``TIMESYNC``) the filter runs at ``now_s - d`` (when the telemetry left the
   autopilot), each setpoint is dated ``now_s + d`` (when it reaches the
   autopilot), and the supervisor steers by the pose predicted to ``now_s + d``
   over that setpoint history;
4. a new ``OBSTACLE_DISTANCE`` scan: into the obstacle map, with the pose
   estimate;
5. the supervisor decides (drive, or stop with a reason);
6. only while the autopilot is armed and in GUIDED, stream the setpoint; the
   moment a person switches mode, nothing more is sent (hand back at once).
   A stop reason goes out once as ``STATUSTEXT`` and to the log.

Link failsafe: when the autopilot's heartbeat has been silent for
``link.autopilot_timeout_s`` (2 s) the link is lost and no setpoint is sent
(the log says so; ArduPilot Rover keeps the last GUIDED setpoint 3 s, then
stops). When heartbeats return, setpoints resume only once the autopilot is
armed and in GUIDED again, a position fix received after the return has been
used by the pose filter, and the mission held is the one the autopilot reports
(a ``MISSION_CURRENT`` received after the return; if its ``mission_id`` changed
meanwhile, the new mission downloaded and loaded); the static planner then
replans from the current pose.

Faults: every stage (the link, mission loading, a scan into the obstacle map, the
pose filter, the obstacle query, the supervisor and the backends it calls, the
setpoint) runs guarded. An exception in one does not leave :meth:`Companion.step`:
that step's decision is a safe stop (braking along the last path, see
:meth:`companion.supervisor.Supervisor.safe_stop`) with the reason
``fault in <stage>: <ExceptionType>``, which goes out as ``STATUSTEXT``; the
traceback goes to the log once per distinct error (repeats: one line per
``loop.statustext_period_s`` with their count); :attr:`Companion.faults` counts
them per stage. A stage that raised leaves no half-done state behind: the pose
filter and the obstacle map go back to their checkpoint from before it, a
mission that failed to load is tried again on the next step (stopped meanwhile).
The next step without a fault drives again.

The corridor fence: after each new mission the route's corridor, grown by
``fence.margin_m``, goes to the autopilot as an inclusion polygon fence
(:mod:`companion.mission.fence`; ``[fence] upload = false`` turns it off); the result
goes out as ``STATUSTEXT`` and to the log. ``fence_enable`` also sets the
autopilot's fence parameters (:data:`companion.mission.fence.ENABLE_PARAMS`) once the
first fence is accepted; without it no parameter is ever written.

``companion run`` calls it from a wall-clock loop on a real link;
``companion simulate`` from the lockstep harness with the simulator's clock.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from companion.avoid.backend import VOBackend
from companion.config import Config
from companion.estimate.obstacles import ObstacleMap
from companion.estimate.pose import PoseEstimate, PoseFilter, UpdateStatus
from companion.estimate.scan import ObstacleDistanceScan, ScanStatus, scan_to_points
from companion.estimate.seen import SeenSpace
from companion.link.client import (
    AutopilotFound,
    AutopilotLink,
    AutopilotLost,
    MissionDownloaded,
    MissionDownloadFailed,
    MissionUploaded,
    ModeChanged,
    ParamRequest,
    ParamSetDone,
    RoverMode,
    ScanReceived,
)
from companion.link.codec import mavlink
from companion.link.transport import Transport
from companion.mission.fence import ENABLE_PARAMS, corridor_fence_polygon, fence_items
from companion.mission.geodesy import LocalFrame, yaw_ned_to_enu
from companion.mission.items import MissionError, local_from_geo_route, route_from_items
from companion.supervisor import (
    AvoidanceMode,
    Backend,
    Decision,
    MissionRoute,
    StaticPlannerBackend,
    Supervisor,
    WorldView,
)

__all__ = ["Companion", "LinkFailsafe"]

log = logging.getLogger("companion")

#: pose-filter outcomes that count as a position used
_POSITION_USED = (UpdateStatus.ACCEPTED, UpdateStatus.INITIALIZED, UpdateStatus.RELOCATED)


@dataclasses.dataclass
class LinkFailsafe:
    """The link to the autopilot was lost: no setpoints until it is back and fresh.

    Attributes
    ----------
    lost_s : when the loss was noticed (the caller's clock), s
    silent_s : heartbeat silence at that moment, s
    driving : the companion was driving when the link was lost
    back_s : when heartbeats returned, s (None while still lost)
    resumed_s : when setpoints resumed, s
    waiting : what the resume still waits for, as last logged
    """

    lost_s: float
    silent_s: float
    driving: bool = False
    back_s: float | None = None
    resumed_s: float | None = None
    waiting: tuple[str, ...] = ()


class Companion:
    """The companion computer's logic for one autopilot link.

    Parameters
    ----------
    transport
        The link to the autopilot.
    config
        The companion's :class:`~companion.config.Config`.
    avoidance
        ``hybrid`` (default), ``static`` or ``none`` (see :class:`AvoidanceMode`).
    engage
        Arm and switch to GUIDED once a mission is loaded and the estimate is
        trustworthy. Done once: if a person later switches the mode away, the
        companion hands back and does not take control again by itself.
    moving_backends
        Backends for moving obstacles, tried before the static planner (``hybrid``
        only); default: the velocity-obstacle manoeuvre (:mod:`companion.avoid`).
    start_s
        Time origin of the link's ``time_boot_ms``.
    fence_enable
        Set the autopilot's fence parameters (``FENCE_ENABLE``, ``FENCE_TYPE``,
        ``FENCE_ACTION``, ``AVOID_ENABLE``) once the first corridor fence is
        accepted (at connect when ``[fence] upload = false``); without it the
        companion never sends ``PARAM_SET``.
    """

    def __init__(
        self,
        transport: Transport,
        *,
        config: Config,
        avoidance: AvoidanceMode = AvoidanceMode.HYBRID,
        engage: bool = False,
        moving_backends: tuple[Backend, ...] = (),
        start_s: float = 0.0,
        fence_enable: bool = False,
    ):
        self.config = config
        self.fence_enable = fence_enable
        self.avoidance = AvoidanceMode(avoidance)
        self.engage = engage
        self.link = AutopilotLink(transport, params=config.link, start_s=start_s)
        self.filter = PoseFilter(config.pose_filter, t0_s=start_s)
        self.obstacle_map = ObstacleMap(config.obstacles)
        self.seen = SeenSpace(config.seen)
        self.static_backend = StaticPlannerBackend(
            vehicle=config.vehicle,
            planner=config.planner,
            pursuit=config.pursuit,
            progress=config.progress,
            params=config.supervisor,
            avoidance=self.avoidance,
        )
        backends: list[Backend] = []
        if self.avoidance is AvoidanceMode.HYBRID:
            if not moving_backends:
                # the paper's second planner: velocity obstacles while a mover is close
                moving_backends = (
                    VOBackend(
                        vehicle=config.vehicle,
                        static=self.static_backend,
                        params=config.avoid,
                        switching=config.avoid_switching,
                        orbits=config.avoid_orbits,
                    ),
                )
            backends.extend(moving_backends)
        backends.append(self.static_backend)
        self.supervisor = Supervisor(backends, config.supervisor)
        self.frame: LocalFrame | None = None
        self.route: MissionRoute | None = None
        self.last_decision: Decision | None = None
        #: the world view the last step decided on (its pose: predicted over the link delay)
        self.last_view: WorldView | None = None
        self._delay_s = 0.0  # the link delay compensated in this step, s (_link_delay_s)
        self._used_fix = None
        self._used_attitude = None
        self._cmd = (0.0, 0.0)
        self._sent_s = -math.inf  # when the last setpoint went out
        self._engaged_once = False
        self._engage_sent_s = -math.inf
        self._last_text: tuple[str, float] = ("", -math.inf)
        self._was_engaged = False
        #: faults per stage ("pose_filter", "obstacle_map", "static planner", ...)
        self.faults: dict[str, int] = {}
        self._step_faults: list[str] = []  # stop reasons of this step's faults
        self._fault_logged: dict[tuple, list] = {}  # error -> [last logged s, repeats since]
        self._pending_mission = None  # a downloaded mission not loaded yet (its load raised)
        self._last_obstacles: tuple = ()
        #: the last fence polygon uploaded or being uploaded, (V, 2) ENU m (None: none)
        self.fence_vertices_m: np.ndarray | None = None
        #: "none", "uploading", "accepted" or "failed: <reason>"
        self.fence_status = "none"
        #: parameters the autopilot echoed after --fence-enable: name -> value
        self.params_set: dict[str, float] = {}
        self._params_asked = False
        #: observers of each step (flight records, :mod:`companion.records`): ``before_step(now_s)``
        #: and ``after_step(companion, now_s, decision)``; a hook that raises is logged, never
        #: a fault of the step
        self.hooks: list = []
        self._scan_reasons: set[str] = set()  # reasons of dropped scans already logged
        #: the link failsafe in force (None: the link is up, or was never there)
        self.link_failsafe: LinkFailsafe | None = None
        self._fix_used_s = -math.inf  # when the last fix the filter used arrived
        self._announce_plan = False  # log the next plan (the first on a mission, after a loss)
        #: every link loss the companion resumed from (``resumed_s`` set)
        self.link_losses: list[LinkFailsafe] = []

    # ------------------------------------------------------------------ state
    @property
    def engaged(self) -> bool:
        """The autopilot is armed and in GUIDED and the link is up: the companion drives.

        False while the link failsafe is in force (see the module docstring).
        """
        return (
            self.link_failsafe is None
            and self.link.connected
            and bool(self.link.armed)
            and self.link.mode == RoverMode.GUIDED
        )

    @property
    def estimate(self) -> PoseEstimate:
        return self.filter.estimate

    # ------------------------------------------------------------------ one step
    def step(self, now_s: float) -> Decision:
        """One control period (see the module docstring); never raises."""
        self._step_faults = []
        for hook in self.hooks:
            self._run_hook(hook.before_step, now_s)
        ok, events = self._guarded("link", now_s, self.link.update, now_s)
        self._delay_s = self._link_delay_s()  # one value for the whole step
        for event in events if ok else ():
            stage = "obstacle_map" if isinstance(event, ScanReceived) else "events"
            self._guarded(stage, now_s, self._on_event, now_s, event)
        if self._pending_mission is not None:
            self._guarded("mission", now_s, self._load_pending, now_s)
        checkpoint = self.filter.checkpoint()
        if not self._guarded("pose_filter", now_s, self._fuse, now_s)[0]:
            self.filter.restore(checkpoint)  # no half-done update: the state before it
        if self.link_failsafe is not None:
            self._guarded("link failsafe", now_s, self._link_resume, now_s)
        est = self.filter.estimate
        delay = self._delay_s
        if delay > 0.0 and est.initialized:
            # steer by the pose when this step's setpoint reaches the autopilot
            ok, ahead = self._guarded("pose_filter", now_s, self.filter.predicted, now_s + delay)
            if ok:
                est = ahead
        ok, obstacles = self._guarded("obstacle_query", now_s, self._obstacles, now_s)
        if ok:
            self._last_obstacles = obstacles
        view = WorldView(
            t_s=now_s,
            estimate=est,
            obstacles=self._last_obstacles,
            seen=None if self.avoidance is AvoidanceMode.NONE else self.seen,
        )
        self.last_view = view  # what this step decided on (flight records, plots)
        decision = None
        if not self._step_faults:
            ok, decision = self._guarded("supervisor", now_s, self.supervisor.step, view)
            fault = self.supervisor.fault
            if ok and fault is not None:
                # a backend raised: the supervisor has braked; count it, log the traceback
                self._count_fault(fault[0], now_s, fault[1])
                decision = dataclasses.replace(decision, stop_reason=self._step_faults[-1])
        if decision is None:  # a stage before the supervisor, or the supervisor, raised
            decision = self._safe_stop(view, self._step_faults[0])
        if decision.replanned:
            self._guarded("report", now_s, self._report_plan, now_s)
            if self._announce_plan:
                self._announce_plan = False
                self._guarded("report", now_s, self._report_first_plan, now_s, est)
        self._guarded("engage", now_s, self._maybe_engage, now_s, est)
        self._guarded("setpoint", now_s, self._command, now_s, decision)
        self._guarded("report", now_s, self._report_stop, now_s, decision)
        self.last_decision = decision
        for hook in self.hooks:
            self._run_hook(hook.after_step, self, now_s, decision)
        return decision

    def _run_hook(self, fn, *args) -> None:
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - a record that fails never stops the rover
            self.faults["record"] = self.faults.get("record", 0) + 1
            if self.faults["record"] == 1:
                log.error("recording failed (further failures not logged)", exc_info=exc)

    def _command(self, now_s: float, decision: Decision) -> None:
        engaged = self.engaged
        fs = self.link_failsafe
        if engaged:
            self.link.send_velocity_yaw_rate(now_s, decision.speed_m_s, decision.yaw_rate_rad_s)
            self._cmd = (decision.speed_m_s, decision.yaw_rate_rad_s)
            self._sent_s = now_s
            # in force at the vehicle once it gets there (now on a fast link)
            self.filter.schedule_commands(now_s + self._delay_s, *self._cmd)
        elif fs is not None and fs.driving:
            # the link is lost while driving: the autopilot holds the last setpoint for its
            # timeout, then stops; predict that (not the last speed for ever)
            if now_s - self._sent_s > self.config.link.autopilot_setpoint_timeout_s:
                self.filter.set_commands(0.0, 0.0)
        else:
            # somebody else drives: no setpoint, and no command to predict with
            self.filter.set_commands(None, None)
        if engaged != self._was_engaged:
            log.info(
                "t=%.2f %s",
                now_s,
                "engaged: armed and GUIDED, driving" if engaged else "not engaged: setpoints stop",
            )
            self._was_engaged = engaged

    # ------------------------------------------------------------------ faults
    def _guarded(self, stage: str, now_s: float, fn, *args) -> tuple[bool, object]:
        """``(True, fn(*args))``, or ``(False, None)`` with the fault recorded."""
        try:
            return True, fn(*args)
        except Exception as exc:  # noqa: BLE001 - no fault in a stage may stop the loop
            self._count_fault(stage, now_s, exc)
            return False, None

    def _count_fault(self, stage: str, now_s: float, exc: Exception) -> None:
        """Count a fault, log its traceback (rate-limited), make it this step's stop reason."""
        self.faults[stage] = self.faults.get(stage, 0) + 1
        name = stage.replace("_", " ")
        self._step_faults.append(f"fault in {name}: {type(exc).__name__}")
        tb = exc.__traceback__
        while tb is not None and tb.tb_next is not None:
            tb = tb.tb_next
        where = (tb.tb_frame.f_code.co_filename, tb.tb_lineno) if tb is not None else ()
        key = (stage, type(exc).__name__, where)  # a distinct error: its type and origin
        seen = self._fault_logged.get(key)
        if seen is None:
            if len(self._fault_logged) >= 100:
                self._fault_logged.clear()  # bounded; an old error may be logged again
            self._fault_logged[key] = [now_s, 0]
            log.error("t=%.2f fault in %s", now_s, name, exc_info=exc)
            return
        seen[1] += 1
        if now_s - seen[0] >= self.config.loop.statustext_period_s:
            log.error(
                "t=%.2f fault in %s again (%d times since %.1f s): %s: %s",
                now_s, name, seen[1], seen[0], type(exc).__name__, exc,
            )  # fmt: skip
            seen[0], seen[1] = now_s, 0

    def _safe_stop(self, view: WorldView, reason: str) -> Decision:
        """The decision of a step with a fault: brake along the last path, else stop."""
        try:
            if view.estimate.initialized:
                return self.supervisor.safe_stop(view, reason)
        except Exception as exc:  # noqa: BLE001 - the last resort is a plain stop
            log.error("t=%.2f safe stop failed: %s: %s", view.t_s, type(exc).__name__, exc)
        return Decision(
            t_s=view.t_s,
            speed_m_s=0.0,
            yaw_rate_rad_s=0.0,
            backend="supervisor",
            stop_reason=reason,
            alarm=True,
        )

    # ------------------------------------------------------------------ events
    def _on_event(self, now_s: float, event) -> None:
        if isinstance(event, AutopilotFound):
            log.info("t=%.2f autopilot %d/%d found", now_s, event.system_id, event.component_id)
            if not self.config.fence.upload:
                self._enable_fence(now_s)  # the autopilot's own fence, if it has one
            fs = self.link_failsafe
            if fs is not None:
                fs.back_s = now_s
                if self.filter.estimate.position_age_s > self.config.supervisor.max_position_age_s:
                    # the pose was predicted blind meanwhile: start afresh from the next fix
                    # (gating a fix against that guess would delay the resume by relocate_after
                    # fixes)
                    # (what arrived before the return is not fused again)
                    self.filter = PoseFilter(self.config.pose_filter, t0_s=now_s - self._delay_s)
                log.info(
                    "t=%.2f autopilot link back after %.1f s: resuming once armed in GUIDED, "
                    "with a fresh position and the current mission",
                    now_s,
                    now_s - fs.lost_s + fs.silent_s,
                )
        elif isinstance(event, MissionUploaded):
            self._on_fence_uploaded(now_s, event)
        elif isinstance(event, ParamSetDone):
            self._on_param_set(now_s, event)
        elif isinstance(event, AutopilotLost):
            fs = self.link_failsafe
            if fs is None:
                self.link_failsafe = LinkFailsafe(
                    lost_s=now_s, silent_s=event.silent_s, driving=self._was_engaged
                )
            else:
                fs.back_s, fs.waiting = None, ()  # lost again before it resumed
            self._say(
                now_s,
                f"companion: autopilot link lost (no heartbeat for {event.silent_s:.1f} s): "
                "setpoints stop",
                mavlink.MAV_SEVERITY_WARNING,
            )
        elif isinstance(event, ModeChanged):
            log.info(
                "t=%.2f mode %s%s",
                now_s,
                RoverMode.name(event.mode),
                " armed" if event.armed else " disarmed",
            )
        elif isinstance(event, MissionDownloaded):
            # loaded after the events (_load_pending): tried again on every step if it raises
            self._pending_mission = event.mission
        elif isinstance(event, MissionDownloadFailed):
            log.warning("t=%.2f mission download failed: %s", now_s, event.reason)
        elif isinstance(event, ScanReceived):
            self._on_scan(now_s, event.scan)

    def _link_resume(self, now_s: float) -> None:
        """Clear the link failsafe once everything the resume needs is fresh."""
        fs = self.link_failsafe
        if fs is None or fs.back_s is None or not self.link.connected:
            return
        link = self.link
        waits = []
        if not (link.armed and link.mode == RoverMode.GUIDED):
            waits.append("armed in GUIDED")
        if self._fix_used_s < fs.back_s:
            waits.append("a fresh position")
        if link.mission_current_rx_s < fs.back_s and link.mission_current_rx_s > -math.inf:
            # (an autopilot that never sent MISSION_CURRENT is not waited for)
            waits.append("the autopilot's mission id")
        elif not self._mission_current():
            waits.append("the new mission")
        if waits:
            if tuple(waits) != fs.waiting:
                fs.waiting = tuple(waits)
                log.info("t=%.2f link back, waiting for %s", now_s, ", ".join(waits))
            return
        self.link_failsafe = None
        fs.resumed_s = now_s
        self.link_losses.append(fs)
        self.static_backend.request_replan("the link is back")  # from the pose as it is now
        self._announce_plan = True
        self._say(
            now_s,
            f"companion: link back, driving again (lost for {now_s - fs.lost_s + fs.silent_s:.1f} s)",
            mavlink.MAV_SEVERITY_NOTICE,
        )

    def _mission_current(self) -> bool:
        """The route in use is the mission the autopilot reports (downloaded, loaded)."""
        link = self.link
        if not link.mission_up_to_date or self._pending_mission is not None:
            return False
        return self.route is None or self.route.mission_id == link.mission.mission_id

    def _load_pending(self, now_s: float) -> None:
        self._load_mission(now_s, self._pending_mission)
        self._pending_mission = None

    def _load_mission(self, now_s: float, mission) -> None:
        items = list(mission.items)
        try:
            geo = route_from_items(items, self.config.mission.default_width_m)
        except MissionError as exc:
            self._set_route(None)
            self._say(now_s, f"mission refused: {exc}", mavlink.MAV_SEVERITY_ERROR)
            return
        if len(geo.lat_deg) < 2:
            self._set_route(None)
            self._say(now_s, "mission has no waypoint after home", mavlink.MAV_SEVERITY_WARNING)
            return
        home = items[0]
        frame = LocalFrame(home.x_lat_deg, home.y_lon_deg, 0.0)
        waypoints, widths = local_from_geo_route(frame, geo)
        if self.frame is not None and self.frame != frame:
            # home moved: the pose filter's frame is another one; start it afresh
            self.filter = PoseFilter(self.config.pose_filter, t0_s=now_s - self._delay_s)
            self.obstacle_map = ObstacleMap(self.config.obstacles)
            self.seen = SeenSpace(self.config.seen)
            self._used_fix = self._used_attitude = None
        self.frame = frame
        route = MissionRoute(waypoints_m=waypoints, widths_m=widths, mission_id=mission.mission_id)
        self._set_route(route)
        self._announce_plan = True
        log.info(
            "t=%.2f mission %d: %d waypoints, widths %s m",
            now_s,
            mission.mission_id,
            len(waypoints),
            ", ".join(f"{w:g}" for w in widths),
        )
        if self.config.fence.upload:
            self._guarded("fence", now_s, self._upload_fence, now_s, route)

    # ------------------------------------------------------------------ fence
    def _upload_fence(self, now_s: float, route: MissionRoute) -> None:
        """The route's corridor, grown by the margin, to the autopilot as its fence."""
        p = self.config.fence
        est = self.filter.estimate
        here = (est.x_m, est.y_m) if est.initialized else None
        poly = corridor_fence_polygon(
            route.waypoints_m,
            route.widths_m,
            margin_m=p.margin_m,
            max_vertices=p.max_vertices,
            lead_in_from_m=here,
            lead_in_half_width_m=0.5 * self.config.vehicle.width_m,
        )
        self.fence_vertices_m = poly
        self.fence_status = "uploading"
        self.link.upload_mission(fence_items(self.frame, poly), mavlink.MAV_MISSION_TYPE_FENCE)
        log.info(
            "t=%.2f fence: uploading the corridor + %g m as an inclusion polygon, %d vertices",
            now_s, p.margin_m, len(poly),
        )  # fmt: skip

    def _enable_fence(self, now_s: float) -> None:
        """``--fence-enable``: set the fence parameters, once."""
        if not self.fence_enable or self._params_asked:
            return
        self._params_asked = True
        self.link.set_params([ParamRequest(name, value) for name, value, _ in ENABLE_PARAMS])

    def _on_fence_uploaded(self, now_s: float, event: MissionUploaded) -> None:
        if event.mission_type != mavlink.MAV_MISSION_TYPE_FENCE:
            return
        if event.accepted:
            self.fence_status = "accepted"
            # enabled only with our fence on board (an empty or stale one would refuse
            # arming or breach at once)
            self._enable_fence(now_s)
            self._say(
                now_s,
                f"companion: fence uploaded, {event.count} vertices, corridor + "
                f"{self.config.fence.margin_m:g} m",
                mavlink.MAV_SEVERITY_NOTICE,
            )
        else:
            self.fence_status = f"failed: {event.reason}"
            off = "; fence not enabled" if self.fence_enable and not self._params_asked else ""
            self._say(
                now_s,
                f"companion: fence upload failed: {event.reason}{off}",
                mavlink.MAV_SEVERITY_WARNING,
            )

    def _on_param_set(self, now_s: float, event: ParamSetDone) -> None:
        if event.accepted:
            self.params_set[event.name] = event.value
            was = "" if event.previous is None else f" (was {event.previous:g})"
            self._say(
                now_s,
                f"companion: set {event.name}={event.value:g}{was}",
                mavlink.MAV_SEVERITY_NOTICE,
            )
        else:
            self._say(
                now_s,
                f"companion: could not set {event.name}: {event.reason}",
                mavlink.MAV_SEVERITY_WARNING,
            )

    def _set_route(self, route: MissionRoute | None) -> None:
        self.route = route
        self.supervisor.set_route(route)

    # ------------------------------------------------------------------ estimation
    def _link_delay_s(self) -> float:
        """The one-way delay compensated (0: off, or not measured yet), s."""
        loop = self.config.loop
        d = self.link.one_way_delay_s
        if not loop.latency_compensation or d is None:
            return 0.0
        return min(d, loop.max_latency_s)

    def _fuse(self, now_s: float) -> None:
        f = self.filter
        delay = self._delay_s  # telemetry left the autopilot this long ago
        f.predict(now_s - delay)
        link = self.link
        fix = link.position
        if self.frame is None and link.home is not None:
            self.frame = LocalFrame(link.home[0], link.home[1], 0.0)
        if fix is not None and fix is not self._used_fix and self.frame is not None:
            self._used_fix = fix
            e, n = self.frame.to_enu(fix.lat_deg, fix.lon_deg)
            if f.update_position(fix.t_s - delay, float(e), float(n)) in _POSITION_USED:
                self._fix_used_s = link.position_rx_s  # when the fix used arrived
            f.update_velocity(fix.t_s - delay, fix.east_speed_m_s, fix.north_speed_m_s)
        att = link.attitude
        if att is not None and att is not self._used_attitude:
            self._used_attitude = att
            f.update_heading(att.t_s - delay, float(yaw_ned_to_enu(att.yaw_ned_rad)))
            f.update_yaw_rate(att.t_s - delay, -att.yaw_rate_ned_rad_s)
        if not f.finite:
            raise FloatingPointError("pose filter state is not finite")

    def _on_scan(self, now_s: float, scan) -> None:
        est = self.filter.estimate
        if not est.initialized:
            return
        s = ObstacleDistanceScan(
            t_s=scan.t_s,
            distances_cm=np.asarray(scan.distances_cm),
            min_distance_cm=scan.min_distance_cm,
            max_distance_cm=scan.max_distance_cm,
            increment_f_deg=scan.increment_deg,
            angle_offset_deg=scan.angle_offset_deg,
            frame=scan.frame,
        )
        pts = scan_to_points(s, est.x_m, est.y_m, est.heading_rad)
        checkpoint = self.obstacle_map.checkpoint()
        try:
            upd = self.obstacle_map.update(
                pts, position_sigma_m=est.position_sigma_m, heading_sigma_rad=est.heading_sigma_rad
            )
        except Exception:
            self.obstacle_map.restore(checkpoint)  # no half-folded scan
            raise
        if upd.status is not ScanStatus.OK:
            # refused by the map (malformed as a whole, a second scan stamped with the same
            # receive time, a pose uncertainty it cannot use): counted, said in the log once
            # per kind, and it clears no space
            self.link.counters["scans_dropped"] += 1
            kind = upd.reason.split(":", 1)[0]
            if kind not in self._scan_reasons and len(self._scan_reasons) < 32:
                self._scan_reasons.add(kind)
                log.warning("t=%.2f scan dropped: %s", now_s, upd.reason)
            return
        self.seen.add(pts)  # after the map: a scan the map refused does not clear space
        # where the body is, nothing static is: a track it overlaps is a mover gone by
        self.obstacle_map.forget_under((est.x_m, est.y_m), 0.5 * self.config.vehicle.width_m)

    def _obstacles(self, now_s: float):
        if self.avoidance is AvoidanceMode.NONE:
            return ()
        return self.obstacle_map.obstacles(now_s)

    # ------------------------------------------------------------------ engagement and text
    def _maybe_engage(self, now_s: float, est: PoseEstimate) -> None:
        if not self.engage or self._engaged_once or not self.link.connected:
            return
        if self.engaged:
            self._engaged_once = True
            return
        if self.route is None or not est.initialized:
            return
        if now_s - self._engage_sent_s < 2.0:
            return
        self._engage_sent_s = now_s
        if self.link.mode != RoverMode.GUIDED:
            self.link.set_mode(now_s, RoverMode.GUIDED)
        if not self.link.armed:
            self.link.arm(now_s)

    def _report_stop(self, now_s: float, decision: Decision) -> None:
        if self.link_failsafe is not None:
            return  # nothing is sent meanwhile; the failsafe says what it waits for
        reason = decision.stop_reason or decision.warning
        if reason is None:
            self._last_text = ("", -math.inf)
            return
        last, when = self._last_text
        if reason == last and now_s - when < self.config.loop.statustext_period_s:
            return
        if reason != last or decision.alarm or decision.warning:
            loud = decision.alarm or decision.warning is not None
            severity = mavlink.MAV_SEVERITY_WARNING if loud else mavlink.MAV_SEVERITY_INFO
            self._say(now_s, f"companion: {reason}", severity)
        self._last_text = (reason, now_s)

    def _report_first_plan(self, now_s: float, est: PoseEstimate) -> None:
        """The first plan on a mission (or after the link came back), in the log."""
        result = self.static_backend.result
        if result is None or not result.ok or self.route is None:
            return
        log.info(
            "t=%.2f planned on mission %d from (%.1f, %.1f) m: %.0f m to the goal",
            now_s,
            self.route.mission_id,
            est.x_m,
            est.y_m,
            result.trajectory.length_m,
        )

    def _report_plan(self, now_s: float) -> None:
        """A new plan that leads back into free space (an escape) is said, once."""
        result = self.static_backend.result
        if result is not None and result.lead_in_m > 0.0:
            for note in result.notes:
                self._say(now_s, f"companion: {note}", mavlink.MAV_SEVERITY_NOTICE)

    def _say(self, now_s: float, text: str, severity: int) -> None:
        # MAVLink severities count down: EMERGENCY 0 ... WARNING 4, NOTICE 5, INFO 6
        level = logging.INFO if severity >= mavlink.MAV_SEVERITY_NOTICE else logging.WARNING
        log.log(level, "t=%.2f %s", now_s, text)
        self.link.send_statustext(text, severity)
