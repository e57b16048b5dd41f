"""The simulated autopilot: world, vehicle, MAVLink endpoints, one physics step at a time.

See :mod:`sitl` for the overview and the public API. Nothing here reads a
clock: simulated time advances by ``physics_dt_s`` per :meth:`Simulator.step`;
wall-clock pacing lives in :mod:`sitl.runner`.

The autopilot's own controllers (AUTO, GUIDED heading hold, position targets)
act on the true state, as an ideal EKF would; only what is published carries
noise.

Geofence (:mod:`sitl.fence`), as Rover's ``fence_check``: with ``FENCE_ENABLE``
1 the vehicle's position is checked at 10 Hz against the enabled fences
(``FENCE_TYPE``: the circle of ``FENCE_RADIUS`` around home, the uploaded
polygons and circles). A new breach while armed: ``STATUSTEXT`` "Polygon
fence breached" (NOTICE; the text Copter and Plane send, Rover sends only the
``FENCE_STATUS`` below), ``FENCE_STATUS``, and ``FENCE_ACTION``: 0 report only,
1 RTL (else HOLD), 2 HOLD, 3 RTL (no SmartRTL here, else HOLD), 4 and 6 HOLD
(no SmartRTL or Loiter here), 5 disarm. Arming with the fence enabled is
refused while breached ("PreArm: Vehicle breaching Polygon fence") or with no
enabled fence present ("PreArm: Fences enabled, but none selected"). The
report counts the breaches (``fence_breaches``, ``fence_breach_t_s`` of the
first, ``fence_breach_xy_m`` where it was).
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import struct
import zlib
from collections.abc import Mapping

import numpy as np

from companion.link.codec import decode_param_id, mavlink
from companion.link.signing import READ_ONLY_MESSAGES, TICKS_PER_S, Signing
from companion.mission.geodesy import LocalFrame
from companion.mission.items import (
    MissionItem,
    geo_route_from_local,
    items_from_route,
)
from companion.mission.scenario import Scenario

from . import guided as G
from .fence import GeoFence, fence_names
from .link import MESSAGE_IDS, STREAM_GROUPS, Endpoint, ImpairedTransport
from .missions import FENCE, MISSION, RALLY, MissionProtocol, MissionStore, store_item
from .missions import item_from_message as _wire_from_msg
from .options import DEFAULT_RATES_HZ, Mode, SimOptions
from .params import ParameterTable
from .sensor import MIN_DISTANCE_CM, RangeSensor
from .trace import Trace
from .vehicle import VehicleModel
from .world import ObstacleField, TruthMonitor

__all__ = ["Simulator", "Truth", "Fix", "StatusText"]

M = mavlink
_NAMES_BY_ID = {v: k for k, v in MESSAGE_IDS.items()}
_HEADING_P = 2.0  # ATC_STR_ANG_P: yaw rate demand per rad of heading error, 1/s
_REPORT_DIGITS = 6

_CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
#: What a GPS dropout (``SimOptions.gps_dropouts_s``) silences.
_GPS_MESSAGES = ("GPS_RAW_INT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")

_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
)
_EKF_GOOD = (
    M.EKF_ATTITUDE
    | M.EKF_VELOCITY_HORIZ
    | M.EKF_VELOCITY_VERT
    | M.EKF_POS_HORIZ_REL
    | M.EKF_POS_HORIZ_ABS
    | M.EKF_POS_VERT_ABS
    | M.EKF_PRED_POS_HORIZ_REL
    | M.EKF_PRED_POS_HORIZ_ABS
)


@dataclasses.dataclass(frozen=True)
class Truth:
    """Ground truth at ``t_s`` (ENU, SI). Never published."""

    t_s: float
    x_m: float
    y_m: float
    heading_rad: float
    speed_m_s: float
    yaw_rate_rad_s: float


@dataclasses.dataclass(frozen=True)
class Fix:
    """The last published (noisy) position fix: what GPS_RAW_INT etc. carry."""

    t_s: float
    x_m: float
    y_m: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    heading_rad: float  # ENU
    vx_m_s: float  # east
    vy_m_s: float  # north


@dataclasses.dataclass(frozen=True)
class StatusText:
    t_s: float
    severity: int
    text: str


def _wrap(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


def _int(v: float, default: int = -1) -> int:
    """An integer command parameter; ``default`` for NaN, infinities and huge values."""
    if not math.isfinite(v) or abs(v) > 2**31:
        return default
    return int(v)


def _in_windows(windows, t_s: float) -> bool:
    """Is ``t_s`` inside one of the ``(start, duration)`` windows (start included)?"""
    return any(t0 <= t_s < t0 + d for t0, d in windows)


def _sub_seed(seed: int, label: str) -> int:
    return (seed * 1_000_003 + zlib.crc32(label.encode())) & 0xFFFFFFFF


class Simulator:
    """A simulated ArduPilot-Rover-like autopilot in a scenario's world.

    Parameters
    ----------
    scenario
        The world, vehicle and mission (:func:`companion.mission.scenario.load_scenario`).
    options
        Clock, impairment, start-up state and autopilot settings.
    endpoints
        Initial endpoints by name (``"gcs"``, ``"companion"`` ...), each a
        :class:`companion.link.transport.Transport`; more can be added with
        :meth:`add_endpoint`.
    """

    def __init__(
        self,
        *,
        scenario: Scenario,
        options: SimOptions | None = None,
        endpoints: Mapping[str, object] | None = None,
    ):
        opts = options if options is not None else SimOptions()
        self.scenario = scenario
        self.options = opts
        self.seed = int(opts.seed if opts.seed is not None else scenario.seed)
        self.dt_s = opts.physics_dt_s
        self._n = 0
        o = scenario.origin
        self.frame = LocalFrame(o.lat_deg, o.lon_deg, o.alt_m)
        wp = scenario.mission.waypoints_m
        self.home_enu_m = (float(wp[0][0]), float(wp[0][1]))
        lat, lon, alt = self.frame.to_geodetic(*self.home_enu_m)
        self.home = (float(lat), float(lon), float(alt))
        #: EKF origin (LOCAL_POSITION_NED and LOCAL_NED setpoints are relative to it)
        self.origin_enu_m = self.home_enu_m
        self.origin_geo = self.home

        v = scenario.vehicle
        start = scenario.mission.start_xy_m  # the first waypoint unless the scenario says
        self.vehicle = VehicleModel(
            v,
            x_m=start[0],
            y_m=start[1],
            heading_rad=scenario.mission.start_heading_enu_rad,
            max_steer_angle_rad=opts.max_steer_angle_rad,
        )
        self.obstacles = ObstacleField(scenario.obstacles)
        self.monitor = TruthMonitor(scenario, scenario.mission.goal_radius_m)
        self._rng_gps = random.Random(_sub_seed(self.seed, "gps"))
        self._rng_ahrs = random.Random(_sub_seed(self.seed, "ahrs"))
        self.sensor = RangeSensor(
            scenario.sensor,
            scenario.noise.range_sigma_m,
            random.Random(_sub_seed(self.seed, "range")),
        )
        wp_speed = opts.wp_speed_m_s if opts.wp_speed_m_s is not None else v.max_speed_m_s
        self.params = ParameterTable(
            wp_speed_m_s=min(wp_speed, v.max_speed_m_s),
            wp_radius_m=opts.wp_radius_m,
            max_speed_m_s=v.max_speed_m_s,
        )
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        #: MAVLink 2 signing shared by every endpoint (None: no signing)
        self.signing: Signing | None = None
        if opts.signing_key is not None:
            allow = READ_ONLY_MESSAGES.__contains__ if opts.signing_allow_unsigned_reads else None
            self.signing = Signing(
                opts.signing_key, timestamp=opts.signing_timestamp, allow_unsigned=allow
            )

        # autopilot state
        self.mode = Mode.INITIALISING
        self.armed = False
        self.ready = False
        self.status_log: list[StatusText] = []
        self._statustext_id = 0
        self._guided: G.GuidedTarget | None = None
        self._guided_t_s = 0.0
        self._guided_prev: tuple[float, float] | None = None
        self._desired_speed_m_s: float | None = None  # DO_CHANGE_SPEED in GUIDED/AUTO
        self.handler_errors = 0
        self.setpoints_accepted = 0
        self.setpoints_ignored = 0
        self.guided_timeouts = 0
        # AUTO
        self.mission_current = 0
        self.mission_started = False
        self.mission_complete = False
        self.items_reached: list[int] = []
        self._auto_target: tuple[float, float] | None = None
        self._auto_prev: tuple[float, float] | None = None
        self._auto_delay_s = 0.0
        self._auto_hold_until: float | None = None
        self._auto_speed: float | None = None
        self._xy_cache: dict[tuple[float, float], tuple[float, float]] = {}
        self._jumps_done: dict[int, int] = {}  # DO_JUMP seq -> times taken
        self._turn_cache: tuple[object, float] = (None, 0.0)

        # geofence
        self.fence_breaches = 0
        self.fence_breach_t_s: float | None = None
        self.fence_breach_xy_m: tuple[float, float] | None = None
        self._fence_breached = 0  # bitmask of the fences breached now
        self._fence: tuple[int, GeoFence] | None = None  # (plan_id, areas)
        self._fence_period_steps = max(1, round(0.1 / self.dt_s))  # Rover checks at 10 Hz

        self.stores = {
            MISSION: MissionStore(MISSION, opts.mission_capacity, self._home_item),
            FENCE: MissionStore(FENCE, opts.fence_capacity, self._home_item),
            RALLY: MissionStore(RALLY, opts.rally_capacity, self._home_item),
        }
        self.protocols = {
            k: MissionProtocol(
                s,
                mav=self.mav,
                send=self._send_to,
                statustext=self.statustext,
                resend_s=opts.mission_resend_s,
                timeout_s=opts.mission_timeout_s,
                can_clear=(lambda k=k: k != MISSION or not self._mission_running()),
                on_change=self._on_plan_change,
            )
            for k, s in self.stores.items()
        }
        if opts.preload_mission:
            self._preload_mission()
        else:
            self.stores[MISSION].put(self._home_item())  # a fresh vehicle lists home only

        # telemetry
        self._rates = dict(DEFAULT_RATES_HZ)
        self._rates["OBSTACLE_DISTANCE"] = scenario.sensor.rate_hz
        self.endpoints: dict[str, Endpoint] = {}
        self.routes: dict[tuple[int, int], str] = {}
        self.last_fix: Fix | None = None
        self._next_fix_n = 0
        self._fix_err2 = 0.0
        self._head_err2 = 0.0
        self.fixes_published = 0
        self._scan: list[int] | None = None
        self._next_scan_n = 0
        self._fix_period_steps = max(1, round(1.0 / (opts.gps_rate_hz * self.dt_s)))
        self._scan_period_steps = max(1, round(1.0 / (scenario.sensor.rate_hz * self.dt_s)))
        self._built: dict[str, object] = {}
        self.trace = Trace(len(self.obstacles)) if opts.record_trace else None
        self._last_accels = (0.0, 0.0)
        centres0 = self.obstacles.positions_at(0.0)
        veh = self.vehicle
        self.monitor.update(0.0, 0.0, veh.x_m, veh.y_m, veh.heading_rad, 0.0, 0.0, 0.0, centres0)
        self._record_trace(centres0)
        for name, tr in (endpoints or {}).items():
            self.add_endpoint(name, tr)

    # ------------------------------------------------------------------ public
    @property
    def t_s(self) -> float:
        """Simulated time, s (steps x physics_dt_s)."""
        return self._n * self.dt_s

    @property
    def steps(self) -> int:
        return self._n

    @property
    def reached_goal(self) -> bool:
        """True once the vehicle's centre came within goal_radius_m of the last waypoint."""
        return self.monitor.goal_time_s is not None

    @property
    def truth(self) -> Truth:
        v = self.vehicle
        return Truth(self.t_s, v.x_m, v.y_m, v.heading_rad, v.speed_m_s, v.yaw_rate_rad_s)

    def obstacle_positions(self) -> np.ndarray:
        """Obstacle centres (N, 2) [east, north] m at ``t_s`` (a copy)."""
        return np.array(self.obstacles.positions_at(self.t_s), float)

    def obstacle_velocities(self) -> np.ndarray:
        return self.obstacles.velocities_at(self.t_s)

    def add_endpoint(self, name: str, transport, *, loss=None, latency_s=None) -> Endpoint:
        """Attach a transport as endpoint ``name``; impaired with the run's loss/latency
        unless ``loss`` / ``latency_s`` say otherwise."""
        if name in self.endpoints:
            raise ValueError(f"endpoint {name!r} exists already")
        loss = self.options.loss if loss is None else float(loss)
        lat = self.options.latency_s if latency_s is None else float(latency_s)
        if loss > 0.0 or lat > 0.0:
            transport = ImpairedTransport(
                transport,
                loss=loss,
                latency_s=lat,
                seed=_sub_seed(self.seed, "link:" + name),
                clock=lambda: self.t_s,
            )
        ep = Endpoint(
            name, transport, self._rates, signing=self.signing, link_id=len(self.endpoints) % 256
        )
        self.endpoints[name] = ep
        return ep

    def mission_items(self, mission_type: int = MISSION) -> list[MissionItem]:
        """Stored items as a download returns them (seq 0 of the mission is home)."""
        return self.stores[mission_type].all_items()

    def close(self) -> None:
        for ep in self.endpoints.values():
            ep.close()

    # ------------------------------------------------------------------ step
    def step(self) -> None:
        """Advance one physics step: read endpoints, control, integrate, check, publish."""
        t0 = self.t_s
        if self.signing is not None:
            self.signing.advance(self.options.signing_timestamp + int(t0 * TICKS_PER_S))
        self._mute(t0)  # what arrived during an outage is lost
        for ep in list(self.endpoints.values()):
            for msg in ep.receive():
                self._receive(ep, msg, t0)
        self._update_state(t0)
        v_dem, r_dem = self._control(t0)
        a_t, a_r = self.vehicle.step(self.dt_s, v_dem, r_dem)
        self._last_accels = (a_t, a_r)
        self._n += 1
        t1 = self.t_s
        centres = self.obstacles.positions_at(t1)
        veh = self.vehicle
        self.monitor.update(
            t1, self.dt_s, veh.x_m, veh.y_m, veh.heading_rad, veh.speed_m_s, a_t, a_r, centres
        )
        self._record_trace(centres)
        if self._n % self._fence_period_steps == 0:
            self._fence_check(t1)
        self._mute(t1)  # and nothing is sent during one
        for prot in self.protocols.values():
            prot.update(t1)
        self._publish(t1, centres)
        for ep in self.endpoints.values():
            ep.flush()

    def run(self, duration_s: float, *, until_goal: bool = False) -> None:
        """Step (lockstep, as fast as the CPU allows) for ``duration_s`` simulated seconds."""
        n_end = self._n + int(round(duration_s / self.dt_s))
        while self._n < n_end:
            self.step()
            if until_goal and self.monitor.goal_time_s is not None:
                break

    # ------------------------------------------------------------------ report
    def report(self) -> dict:
        """Ground truth of the run so far, JSON-serialisable, rounded (byte-stable)."""
        m = self.monitor
        nd = _REPORT_DIGITS

        def r(x):
            if x is None or not math.isfinite(x):
                return None
            return round(float(x), nd)

        n = self.fixes_published
        veh = self.vehicle
        dropped = sum(ep.dropped for ep in self.endpoints.values())
        return {
            "scenario": self.scenario.name,
            "seed": self.seed,
            "physics_dt_s": r(self.dt_s),
            "duration_s": r(self.t_s),
            "steps": self._n,
            "reached_goal": m.goal_time_s is not None,
            "goal_time_s": r(m.goal_time_s),
            "goal_radius_m": r(m.goal_radius_m),
            "min_goal_distance_m": r(m.min_goal_distance_m),
            "collisions": len(m.events),
            "collision_events": [e.as_dict(nd) for e in m.events],
            "min_clearance_m": r(m.min_clearance_m),
            "min_clearance_per_obstacle_m": [r(c) for c in m.min_clearance_per_obstacle_m],
            "closest_approach": [
                c.as_dict(nd, self.scenario.obstacles[c.obstacle].is_moving)
                for c in m.closest
                if c is not None
            ],
            "max_corridor_excursion_m": r(m.max_excursion_m),
            "corridor_excursion_time_s": r(m.excursion_time_s),
            "route_cross_track_rms_m": r(m.route_cross_track_rms_m),
            "max_route_cross_track_m": r(m.max_route_cross_track_m),
            "max_tangential_accel_m_s2": r(m.max_tangential_accel_m_s2),
            "max_radial_accel_m_s2": r(m.max_radial_accel_m_s2),
            "limit_tangential_accel_m_s2": r(self.scenario.vehicle.max_tangential_accel_m_s2),
            "limit_radial_accel_m_s2": r(self.scenario.vehicle.max_radial_accel_m_s2),
            "distance_driven_m": r(m.distance_m),
            "max_speed_m_s": r(m.max_speed_m_s),
            "published_fixes": n,
            "published_position_error_rms_m": r(math.sqrt(self._fix_err2 / n)) if n else None,
            "published_heading_error_rms_rad": r(math.sqrt(self._head_err2 / n)) if n else None,
            "packets_in": sum(ep.packets_in for ep in self.endpoints.values()),
            "packets_out": sum(ep.packets_out for ep in self.endpoints.values()),
            "packets_dropped": dropped,
            "packets_muted": sum(ep.packets_muted for ep in self.endpoints.values()),
            "bad_frames": sum(ep.codec.bad_frames for ep in self.endpoints.values()),
            "unknown_frames": sum(ep.codec.unknown_frames for ep in self.endpoints.values()),
            "signing": self._signing_report(),
            "handler_errors": self.handler_errors,
            "setpoints_accepted": self.setpoints_accepted,
            "setpoints_ignored": self.setpoints_ignored,
            "guided_timeouts": self.guided_timeouts,
            "fence_breaches": self.fence_breaches,
            "fence_breach_t_s": r(self.fence_breach_t_s),
            "fence_breach_xy_m": (
                None if self.fence_breach_xy_m is None else [r(v) for v in self.fence_breach_xy_m]
            ),
            "mission_id": self.stores[MISSION].plan_id,
            "mission_items_reached": list(self.items_reached),
            "mission_complete": self.mission_complete,
            "final_mode": self.mode.name,
            "armed": self.armed,
            "final_state": {
                "x_m": r(veh.x_m),
                "y_m": r(veh.y_m),
                "heading_rad": r(veh.heading_rad),
                "speed_m_s": r(veh.speed_m_s),
            },
        }

    def _signing_report(self) -> dict | None:
        """Signing counters (:class:`companion.link.signing.Signing` ``stats``); None unsigned."""
        if self.signing is None:
            return None
        keys = (
            "signed_ok",
            "unsigned_allowed",
            "rejected_unsigned",
            "rejected_bad_signature",
            "rejected_replay",
            "rejected_stale",
        )
        return {k: int(self.signing.stats[k]) for k in keys}

    def report_json(self) -> str:
        """:meth:`report` as JSON text (sorted keys): the same bytes for the same run."""
        return json.dumps(self.report(), sort_keys=True, indent=2) + "\n"

    def write_trace(self, path) -> None:
        if self.trace is None:
            raise ValueError("trace not recorded (SimOptions.record_trace is False)")
        self.trace.write_csv(path)

    # ------------------------------------------------------------------ sending
    def _send_to(self, ep_name: str, msg) -> None:
        ep = self.endpoints.get(ep_name)
        if ep is not None:
            ep.send(msg)

    def _broadcast(self, msg) -> None:
        for ep in self.endpoints.values():
            ep.send(msg)

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """Broadcast a STATUSTEXT (split into 50-character chunks when longer)."""
        self.status_log.append(StatusText(self.t_s, severity, text))
        data = text.encode("utf-8", errors="replace")
        if len(data) <= 50:
            self._broadcast(self.mav.statustext_encode(severity, data, 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        for k in range(0, len(data), 50):
            chunk = data[k : k + 50]
            self._broadcast(
                self.mav.statustext_encode(severity, chunk, self._statustext_id, k // 50)
            )

    def _ack(self, ep: Endpoint, msg, command: int, result: int) -> None:
        ep.send(
            self.mav.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    # ------------------------------------------------------------------ receive / route
    def _receive(self, ep: Endpoint, msg, t_s: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (1, 1):
            return  # our own id: a loop, or an impostor
        kind = msg.get_type()
        if self.signing is not None and not msg.get_signed():
            # Unsigned read-only traffic a signing autopilot still answers: handled
            # here, but neither routed nor forwarded (it could claim any id).
            self._dispatch(ep, msg, t_s)
            return
        self.routes[src] = ep.name
        unknown = kind.startswith("UNKNOWN")
        tsys = None if unknown else getattr(msg, "target_system", None)
        tcomp = None if unknown else getattr(msg, "target_component", None)
        local = not unknown
        fwd: list[str]
        others = [n for n in self.endpoints if n != ep.name]
        if tsys is None or tsys == 0:
            fwd = others
        elif tsys == 1:
            if tcomp in (None, 0):
                fwd = [
                    n for n in others if any(k[0] == 1 and r == n for k, r in self.routes.items())
                ]
            elif tcomp == 1:
                fwd = []
            else:
                local = False
                route = self.routes.get((1, tcomp))
                fwd = [route] if route is not None and route != ep.name else []
        else:
            local = False
            fwd = sorted({r for k, r in self.routes.items() if k[0] == tsys and r != ep.name})
        if fwd:
            raw = msg.get_msgbuf()
            for name in fwd:
                self.endpoints[name].send_raw(raw)
        if local:
            self._dispatch(ep, msg, t_s)

    def _dispatch(self, ep: Endpoint, msg, t_s: float) -> None:
        handler = self._HANDLERS.get(msg.get_type())
        if handler is not None:
            try:
                handler(self, ep, msg, t_s)
            except (ValueError, TypeError, OverflowError, IndexError, KeyError, struct.error):
                # a message whose values no handler expected: dropped, counted (tests
                # assert this stays 0 for the inputs they know)
                self.handler_errors += 1

    # -- commands -----------------------------------------------------------------
    def _h_command(self, ep: Endpoint, msg, t_s: float) -> None:
        cmd = int(msg.command)
        p = [float(getattr(msg, f"param{i}")) for i in range(1, 5)]
        if msg.get_type() == "COMMAND_INT":
            p += [float(msg.x), float(msg.y), float(msg.z)]
        else:
            p += [float(msg.param5), float(msg.param6), float(msg.param7)]
        result = self._command(ep, msg, cmd, p, t_s)
        if result is not None:
            self._ack(ep, msg, cmd, result)

    def _command(self, ep: Endpoint, msg, cmd: int, p: list[float], t_s: float) -> int | None:
        R = M
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                return R.MAV_RESULT_ACCEPTED if self.arm() else R.MAV_RESULT_FAILED
            if p[0] == 0.0:
                self.disarm()
                return R.MAV_RESULT_ACCEPTED
            return R.MAV_RESULT_DENIED
        if cmd == M.MAV_CMD_DO_SET_MODE:
            return self._set_mode_common(_int(p[0], 0), _int(p[1]))
        if cmd == M.MAV_CMD_MISSION_START:
            return R.MAV_RESULT_ACCEPTED if self.set_mode(Mode.AUTO) else R.MAV_RESULT_FAILED
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return R.MAV_RESULT_ACCEPTED if self.set_mode(Mode.RTL) else R.MAV_RESULT_FAILED
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _NAMES_BY_ID.get(_int(p[0]))
            if name is None or name in ("AUTOPILOT_VERSION", "GPS_GLOBAL_ORIGIN"):
                return R.MAV_RESULT_FAILED
            us = p[1]
            if not math.isfinite(us):
                return R.MAV_RESULT_DENIED
            if us == -1:
                ep.set_interval(name, 0.0, t_s)
            elif us == 0:
                ep.reset_interval(name, t_s)
            elif us > 0:
                ep.set_interval(name, us * 1e-6, t_s)
            else:
                return R.MAV_RESULT_DENIED
            return R.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = _NAMES_BY_ID.get(_int(p[0]))
            if name is None:
                return R.MAV_RESULT_FAILED
            iv = ep.intervals_s.get(name, 0.0)
            ep.send(self.mav.message_interval_encode(_int(p[0]), int(iv * 1e6) if iv > 0 else -1))
            return R.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            name = _NAMES_BY_ID.get(_int(p[0]))
            if name is None:
                return R.MAV_RESULT_FAILED
            built = self._build(name, self.t_s)
            if built is None:
                return R.MAV_RESULT_FAILED
            self._ack(ep, msg, cmd, R.MAV_RESULT_ACCEPTED)
            ep.send(built)
            return None
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(ep, msg, cmd, R.MAV_RESULT_ACCEPTED)
            ep.send(self._build("AUTOPILOT_VERSION", self.t_s))
            return None
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            if self.mode not in (Mode.AUTO, Mode.GUIDED, Mode.RTL) or not p[1] > 0:
                return R.MAV_RESULT_FAILED
            self._desired_speed_m_s = min(p[1], self.scenario.vehicle.max_speed_m_s)
            return R.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            return (
                R.MAV_RESULT_ACCEPTED
                if self.set_mission_current(_int(p[0]))
                else R.MAV_RESULT_FAILED
            )
        if cmd == M.MAV_CMD_DO_SET_HOME:
            if p[0] == 1.0:
                lat, lon, alt = self.frame.to_geodetic(self.vehicle.x_m, self.vehicle.y_m)
            else:
                lat, lon, alt = p[4], p[5], p[6]
                if msg.get_type() == "COMMAND_INT":
                    lat, lon = lat * 1e-7, lon * 1e-7
                if not (-90 <= lat <= 90 and -180 <= lon <= 180) or (lat == 0 and lon == 0):
                    return R.MAV_RESULT_DENIED
            self.home = (float(lat), float(lon), float(alt))
            e, n = self.frame.to_enu(lat, lon)
            self.home_enu_m = (float(e), float(n))
            self._send_now("HOME_POSITION")
            return R.MAV_RESULT_ACCEPTED
        return R.MAV_RESULT_UNSUPPORTED

    def _set_mode_common(self, base_mode: int, custom_mode: int) -> int:
        if base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            try:
                mode = Mode(custom_mode)
            except ValueError:
                return M.MAV_RESULT_FAILED
            return M.MAV_RESULT_ACCEPTED if self.set_mode(mode) else M.MAV_RESULT_FAILED
        return M.MAV_RESULT_FAILED

    def _h_set_mode(self, ep: Endpoint, msg, t_s: float) -> None:
        result = self._set_mode_common(int(msg.base_mode), int(msg.custom_mode))
        self._ack(ep, msg, M.MAVLINK_MSG_ID_SET_MODE, result)  # as ArduPilot does

    # -- guided ---------------------------------------------------------------
    def _yaw_ned(self) -> float:
        return _wrap(math.pi / 2.0 - self.vehicle.heading_rad)

    def _pos_ned(self) -> tuple[float, float]:
        return (self.vehicle.y_m - self.origin_enu_m[1], self.vehicle.x_m - self.origin_enu_m[0])

    def _accept_setpoint(self, target: G.GuidedTarget | None, t_s: float) -> None:
        if target is None or self.mode is not Mode.GUIDED or not self.armed or not self.ready:
            self.setpoints_ignored += 1
            return
        self.setpoints_accepted += 1
        if target.kind is G.GuidedKind.POSITION and target.position_is_global:
            e, n = self.frame.to_enu(target.position[0], target.position[1])
            target = dataclasses.replace(
                target,
                position=(float(n) - self.origin_enu_m[1], float(e) - self.origin_enu_m[0]),
                position_is_global=False,
            )
        if target.kind is G.GuidedKind.POSITION:
            self._guided_prev = (self.vehicle.x_m, self.vehicle.y_m)
        self._guided = target
        self._guided_t_s = t_s

    def _h_position_target(self, ep: Endpoint, msg, t_s: float) -> None:
        if self.mode is not Mode.GUIDED:
            self.setpoints_ignored += 1
            return
        target = G.from_position_target(
            msg,
            yaw_ned_rad=self._yaw_ned(),
            position_ned_m=self._pos_ned(),
            speed_max_m_s=self._speed_default(),
        )
        self._accept_setpoint(target, t_s)

    def _h_attitude_target(self, ep: Endpoint, msg, t_s: float) -> None:
        if self.mode is not Mode.GUIDED:
            self.setpoints_ignored += 1
            return
        self._accept_setpoint(G.from_attitude_target(msg, speed_max_m_s=self._speed_default()), t_s)

    def _speed_default(self) -> float:
        return float(self.params["WP_SPEED"])

    # -- missions -----------------------------------------------------------------
    def _prot(self, ep: Endpoint, msg) -> MissionProtocol | None:
        mtype = int(getattr(msg, "mission_type", 0))
        prot = self.protocols.get(mtype)
        if prot is None:
            ep.send(
                M.MAVLink_mission_ack_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_UNSUPPORTED, mtype
                )
            )
        return prot

    def _h_mission_count(self, ep, msg, t_s):
        prot = self._prot(ep, msg)
        if prot is not None:
            prot.handle_count(
                ep.name, msg.get_srcSystem(), msg.get_srcComponent(), int(msg.count), t_s
            )

    def _h_mission_item(self, ep, msg, t_s):
        prot = self._prot(ep, msg)
        if prot is not None:
            prot.handle_item(ep.name, msg.get_srcSystem(), msg.get_srcComponent(), msg, t_s)

    def _h_mission_request_list(self, ep, msg, t_s):
        prot = self._prot(ep, msg)
        if prot is not None:
            prot.handle_request_list(ep.name, msg.get_srcSystem(), msg.get_srcComponent())

    def _h_mission_request(self, ep, msg, t_s):
        prot = self._prot(ep, msg)
        if prot is not None:
            prot.handle_request(
                ep.name,
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                int(msg.seq),
                want_int=msg.get_type() == "MISSION_REQUEST_INT",
            )

    def _h_mission_clear(self, ep, msg, t_s):
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype == M.MAV_MISSION_TYPE_ALL:
            ok = not self._mission_running() and not any(
                p.receiving for p in self.protocols.values()
            )
            if ok:
                for k, s in self.stores.items():
                    s.clear()
                    self._on_plan_change(k)
            result = M.MAV_MISSION_ACCEPTED if ok else M.MAV_MISSION_ERROR
            ep.send(
                M.MAVLink_mission_ack_message(
                    msg.get_srcSystem(), msg.get_srcComponent(), result, mtype
                )
            )
            return
        prot = self._prot(ep, msg)
        if prot is not None:
            prot.handle_clear(ep.name, msg.get_srcSystem(), msg.get_srcComponent())

    def _h_mission_set_current(self, ep, msg, t_s):
        self.set_mission_current(int(msg.seq))
        self._send_now("MISSION_CURRENT")

    def _home_item(self) -> MissionItem:
        lat, lon, alt = self.home
        return MissionItem(
            seq=0,
            command=M.MAV_CMD_NAV_WAYPOINT,
            frame=M.MAV_FRAME_GLOBAL,
            x_lat_deg=round(lat * 1e7) * 1e-7,
            y_lon_deg=round(lon * 1e7) * 1e-7,
            z_alt_m=int(alt * 100) / 100.0,
        )

    def _preload_mission(self) -> None:
        m = self.scenario.mission
        route = geo_route_from_local(self.frame, m.waypoints_m, m.widths_m)
        items = items_from_route(route, alt_m=0.0)
        stored = []
        for it in items:
            f = it.to_int_fields()
            wire = self.mav.mission_item_int_encode(1, 1, **f)
            w, _ = _wire_from_msg(wire)
            s, result = store_item(w, MISSION)
            if s is None:  # pragma: no cover - our own items are always valid
                raise ValueError(f"preloaded item {it.seq} refused: {result}")
            stored.append(s)
        self.stores[MISSION].replace_all(stored)

    def _mission_running(self) -> bool:
        return self.mode is Mode.AUTO and self.mission_started and not self.mission_complete

    def _on_plan_change(self, mission_type: int) -> None:
        if mission_type != MISSION:
            return
        count = self.stores[MISSION].count
        if self.mission_current >= count:
            self.mission_current = 0
        self._jumps_done.clear()
        self.mission_complete = False
        if self.mode is Mode.AUTO:
            self._auto_target = None
            self._auto_load(max(self.mission_current, 1))
        self._send_now("MISSION_CURRENT")

    def set_mission_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: continue the mission from ``seq``."""
        count = self.stores[MISSION].count
        if not 0 <= seq < count:
            return False
        self.mission_current = seq
        self.mission_complete = False
        if self.mode is Mode.AUTO:
            self._auto_load(max(seq, 1))
        return True

    # -- parameters --------------------------------------------------------------
    def _h_param_request_list(self, ep, msg, t_s):
        for i in range(len(self.params)):
            ep.send(self.params.value_message(self.mav, i))

    def _h_param_request_read(self, ep, msg, t_s):
        idx = int(msg.param_index)
        if idx < 0:
            idx = self.params.index_of(decode_param_id(msg.param_id))
        if 0 <= idx < len(self.params):
            ep.send(self.params.value_message(self.mav, idx))

    def _h_param_set(self, ep, msg, t_s):
        name = decode_param_id(msg.param_id)
        idx, err = self.params.set(name, float(msg.param_value))
        if err:
            self.statustext(err, M.MAV_SEVERITY_WARNING)
        if idx >= 0:
            self._broadcast(self.params.value_message(self.mav, idx))

    # -- streams, time, ftp ----------------------------------------------------------
    def _h_request_data_stream(self, ep, msg, t_s):
        sid = int(msg.req_stream_id)
        groups = list(STREAM_GROUPS) if sid == M.MAV_DATA_STREAM_ALL else [sid]
        rate = float(msg.req_message_rate)
        on = int(msg.start_stop) != 0 and rate > 0
        for g in groups:
            for name in STREAM_GROUPS.get(g, ()):
                ep.set_interval(name, 1.0 / rate if on else 0.0, t_s)

    def _h_timesync(self, ep, msg, t_s):
        if int(msg.tc1) == 0:
            ep.send(self.mav.timesync_encode(int(round(t_s * 1e9)), int(msg.ts1)))

    def _h_ftp(self, ep, msg, t_s):
        payload = bytes(msg.payload)
        if len(payload) < 12:
            return
        seq = payload[0] | (payload[1] << 8)
        session, opcode = payload[2], payload[3]
        if opcode in (1, 2):  # TerminateSession, ResetSessions: fine
            reply_op, size, data = 128, 0, b""
        else:
            err = 10 if opcode in (4, 6, 11, 12) else 1  # FileNotFound / Fail
            reply_op, size, data = 129, 1, bytes([err])
        nseq = (seq + 1) & 0xFFFF
        hdr = bytes([nseq & 0xFF, nseq >> 8, session, reply_op, size, opcode, 0, 0, 0, 0, 0, 0])
        body = (hdr + data).ljust(251, b"\x00")
        ep.send(
            self.mav.file_transfer_protocol_encode(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(body)
            )
        )

    _HANDLERS = {
        "COMMAND_LONG": _h_command,
        "COMMAND_INT": _h_command,
        "SET_MODE": _h_set_mode,
        "SET_POSITION_TARGET_LOCAL_NED": _h_position_target,
        "SET_POSITION_TARGET_GLOBAL_INT": _h_position_target,
        "SET_ATTITUDE_TARGET": _h_attitude_target,
        "MISSION_COUNT": _h_mission_count,
        "MISSION_ITEM_INT": _h_mission_item,
        "MISSION_ITEM": _h_mission_item,
        "MISSION_REQUEST_LIST": _h_mission_request_list,
        "MISSION_REQUEST_INT": _h_mission_request,
        "MISSION_REQUEST": _h_mission_request,
        "MISSION_CLEAR_ALL": _h_mission_clear,
        "MISSION_SET_CURRENT": _h_mission_set_current,
        "PARAM_REQUEST_LIST": _h_param_request_list,
        "PARAM_REQUEST_READ": _h_param_request_read,
        "PARAM_SET": _h_param_set,
        "REQUEST_DATA_STREAM": _h_request_data_stream,
        "TIMESYNC": _h_timesync,
        "FILE_TRANSFER_PROTOCOL": _h_ftp,
    }

    # ------------------------------------------------------------------ geofence
    def geofence(self) -> GeoFence:
        """The stored fence areas (rebuilt when the fence upload changes)."""
        store = self.stores[FENCE]
        if self._fence is None or self._fence[0] != store.plan_id:
            self._fence = (store.plan_id, GeoFence(store.all_items(), self.frame))
        return self._fence[1]

    def _fence_breaches_now(self) -> int:
        p = self.params
        return self.geofence().breached(
            self.vehicle.x_m,
            self.vehicle.y_m,
            fence_type=int(p["FENCE_TYPE"]),
            home_m=self.home_enu_m,
            radius_m=float(p["FENCE_RADIUS"]),
        )

    def _fence_check(self, t_s: float) -> None:
        """Rover's fence_check: a new breach while armed takes FENCE_ACTION."""
        if int(self.params["FENCE_ENABLE"]) != 1 or not self.ready:
            self._fence_breached = 0
            return
        now = self._fence_breaches_now()
        new = now & ~self._fence_breached
        self._fence_breached = now
        if not new or not self.armed:
            return
        self.fence_breaches += 1
        if self.fence_breach_t_s is None:
            self.fence_breach_t_s = t_s
            self.fence_breach_xy_m = (self.vehicle.x_m, self.vehicle.y_m)
        self.statustext(f"{fence_names(new)} breached", M.MAV_SEVERITY_NOTICE)
        self._broadcast(
            self.mav.fence_status_encode(
                1, min(self.fence_breaches, 65535), M.FENCE_BREACH_BOUNDARY, self._ms(t_s)
            )
        )
        action = int(self.params["FENCE_ACTION"])
        if action == 0:
            return
        if action == 5:
            self.disarm()
            return
        if action in (1, 3) and self.set_mode(Mode.RTL):
            return
        self.set_mode(Mode.HOLD)

    # ------------------------------------------------------------------ modes
    def arm(self) -> bool:
        """Arm (refused until the estimate is ready, and by the fence pre-arm checks)."""
        if not self.ready or self.mode is Mode.INITIALISING:
            self.statustext("PreArm: EKF not ready", M.MAV_SEVERITY_CRITICAL)
            return False
        if int(self.params["FENCE_ENABLE"]) == 1:
            fence_type = int(self.params["FENCE_TYPE"])
            if not self.geofence().present(fence_type):
                self.statustext(
                    "PreArm: Fences enabled, but none selected", M.MAV_SEVERITY_CRITICAL
                )
                return False
            breached = self._fence_breaches_now()
            if breached:
                self.statustext(
                    f"PreArm: Vehicle breaching {fence_names(breached)}", M.MAV_SEVERITY_CRITICAL
                )
                return False
        self.armed = True
        return True

    def disarm(self) -> None:
        self.armed = False

    def set_mode(self, mode: Mode) -> bool:
        """Change mode as Rover's set_mode does; False (with a STATUSTEXT) when refused."""
        mode = Mode(mode)
        if mode is Mode.INITIALISING or not self.ready:
            self.statustext(f"Mode change to {mode.name} failed: not initialised", 4)
            return False
        if mode is Mode.AUTO and not any(
            it.command == M.MAV_CMD_NAV_WAYPOINT for it in self.stores[MISSION].items[1:]
        ):
            self.statustext("Mode change to AUTO failed: no mission", M.MAV_SEVERITY_WARNING)
            return False
        if mode is self.mode:
            return True
        self.mode = mode
        self._guided = None
        self._desired_speed_m_s = None
        if mode is Mode.AUTO:
            if self.mission_complete:  # a finished mission starts again from the beginning
                self.mission_current = 0
                self._jumps_done.clear()
            self.mission_started = True
            self.mission_complete = False
            self._auto_target = None  # the leg starts where the vehicle is
            self._auto_load(max(self.mission_current, 1))
        elif mode is Mode.RTL:
            self._auto_prev = (self.vehicle.x_m, self.vehicle.y_m)
        self._send_now("HEARTBEAT")
        return True

    def _update_state(self, t_s: float) -> None:
        if not self.ready and t_s >= self.options.ready_after_s - 1e-9:
            self.ready = True
            self.mode = Mode.MANUAL
            self.statustext("EKF3 IMU0 is using GPS", M.MAV_SEVERITY_INFO)
            self._send_now("HOME_POSITION")
            self._send_now("GPS_GLOBAL_ORIGIN")
            if self.options.mode is not None:
                self.set_mode(self.options.mode)
            if self.options.arm:
                self.arm()
        g = self._guided
        if (
            g is not None
            and g.times_out
            and self.mode is Mode.GUIDED
            and t_s - self._guided_t_s > G.GUIDED_TIMEOUT_S
        ):
            self.statustext("target not received last 3secs, stopping", M.MAV_SEVERITY_WARNING)
            self._guided = None
            self.guided_timeouts += 1

    # ------------------------------------------------------------------ control
    def _control(self, t_s: float) -> tuple[float, float]:
        """Speed (m/s, signed) and ENU yaw-rate (rad/s) demands of the current mode."""
        if not self.armed or self.mode in (Mode.INITIALISING, Mode.HOLD, Mode.MANUAL):
            return 0.0, 0.0
        veh = self.vehicle
        if self.mode is Mode.GUIDED:
            g = self._guided
            if g is None:
                return 0.0, 0.0
            if g.kind is G.GuidedKind.TURN_RATE_AND_SPEED:
                return g.speed_m_s, -g.turn_rate_ned_rad_s
            if g.kind is G.GuidedKind.HEADING_AND_SPEED:
                want = _wrap(math.pi / 2.0 - g.heading_ned_rad)
                # the nose holds the heading, also when reversing (as Rover steers)
                err = _wrap(want - veh.heading_rad)
                return g.speed_m_s, _HEADING_P * err
            n, e = g.position
            target = (self.origin_enu_m[0] + e, self.origin_enu_m[1] + n)
            prev = self._guided_prev or (veh.x_m, veh.y_m)
            speed = self._desired_speed_m_s or self._speed_default()
            v, r, done = self._track(prev, target, speed, 0.0)
            return (0.0, 0.0) if done else (v, r)
        if self.mode is Mode.RTL:
            speed = self._desired_speed_m_s or self._speed_default()
            prev = self._auto_prev or (veh.x_m, veh.y_m)
            v, r, done = self._track(prev, self.home_enu_m, speed, 0.0)
            return (0.0, 0.0) if done else (v, r)
        return self._auto_control(t_s)

    def _track(self, a, b, speed: float, v_end: float) -> tuple[float, float, bool]:
        """Follow the line a -> b (pure pursuit); (speed, yaw rate, reached b)."""
        veh = self.vehicle
        x, y, h, v = veh.x_m, veh.y_m, veh.heading_rad, veh.speed_m_s
        radius = float(self.params["WP_RADIUS"])
        bx, by = b
        dist_b = math.hypot(bx - x, by - y)
        dx, dy = bx - a[0], by - a[1]
        seg = math.hypot(dx, dy)
        if seg > 1e-6:
            ux, uy = dx / seg, dy / seg
            along = (x - a[0]) * ux + (y - a[1]) * uy
        else:
            ux, uy, along = 0.0, 0.0, 0.0
        if dist_b <= radius or (seg > 1e-6 and along >= seg):
            return v_end, 0.0, True
        look = max(2.0, abs(v) * 1.0)
        if dist_b <= look or seg <= 1e-6:
            tx, ty = bx, by
        else:
            s = min(max(along + look, 0.0), seg)
            tx, ty = a[0] + ux * s, a[1] + uy * s
        eta = _wrap(math.atan2(ty - y, tx - x) - h)
        # pure pursuit; a target behind turns at the tightest pursuit curvature (sin eta -> 0
        # would otherwise drive straight away from it)
        curv = 2.0 * (math.sin(eta) if abs(eta) <= math.pi / 2 else math.copysign(1.0, eta)) / look
        sp = self.scenario.vehicle
        r_dem = max(abs(v), 0.5) * curv
        a_dec = 0.5 * sp.max_tangential_accel_m_s2
        v_dem = min(
            speed, math.sqrt(v_end * v_end + 2.0 * a_dec * max(dist_b - radius, 0.0) + 0.25)
        )
        if abs(curv) > 1e-6:
            v_dem = min(v_dem, math.sqrt(sp.max_radial_accel_m_s2 / abs(curv)))
        v_dem *= max(0.2, math.cos(eta)) if abs(eta) < math.pi / 2 else 0.2
        return v_dem, r_dem, False

    # -- AUTO --------------------------------------------------------------------
    def _nav_xy(self, it: MissionItem) -> tuple[float, float]:
        key = (it.x_lat_deg, it.y_lon_deg)
        xy = self._xy_cache.get(key)
        if xy is None:
            e, n = self.frame.to_enu(it.x_lat_deg, it.y_lon_deg)
            xy = self._xy_cache[key] = (float(e), float(n))
        return xy

    def _auto_load(self, start_seq: int) -> None:
        """Load the next navigation command at or after ``start_seq``; DO items on the way run."""
        items = self.stores[MISSION].items
        veh = self.vehicle
        self._auto_prev = (veh.x_m, veh.y_m) if self._auto_target is None else self._auto_target
        seq = start_seq
        hops = 0
        while seq < len(items):
            it = items[seq]
            if it.command == M.MAV_CMD_DO_JUMP and hops < 64:  # 64: ArduPilot's loop guard
                hops += 1
                target, times = int(it.param1), int(it.param2)
                done = self._jumps_done.get(seq, 0)
                if 0 < target < len(items) and (times < 0 or done < times):
                    self._jumps_done[seq] = done + 1
                    seq = target
                    continue
            elif it.command == M.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
                self._auto_speed = min(it.param2, self.scenario.vehicle.max_speed_m_s)
            elif it.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_SPLINE_WAYPOINT) or (
                it.command in (M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_UNLIM)
            ):
                if it.x_lat_deg == 0.0 and it.y_lon_deg == 0.0:
                    self._auto_target = (veh.x_m, veh.y_m)
                else:
                    self._auto_target = self._nav_xy(it)
                self._auto_delay_s = (
                    it.param1 if it.command != M.MAV_CMD_NAV_LOITER_UNLIM else math.inf
                )
                self._auto_hold_until = None
                if seq != self.mission_current:
                    self.mission_current = seq
                    self._send_now("MISSION_CURRENT")
                return
            elif it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._auto_target = self.home_enu_m
                self._auto_delay_s = 0.0
                self._auto_hold_until = None
                if seq != self.mission_current:
                    self.mission_current = seq
                    self._send_now("MISSION_CURRENT")
                return
            seq += 1
        self._auto_target = None
        if not self.mission_complete:
            self.mission_complete = True
            self.statustext("Mission Complete", M.MAV_SEVERITY_INFO)
            self._send_now("MISSION_CURRENT")

    def _next_turn_speed(self, speed: float) -> float:
        """Speed wanted at the current waypoint, from the turn onto the next leg."""
        key = (self.mission_current, speed, self.stores[MISSION].plan_id, self._auto_prev)
        if self._turn_cache[0] == key:
            return self._turn_cache[1]
        v = self._turn_speed(speed)
        self._turn_cache = (key, v)
        return v

    def _turn_speed(self, speed: float) -> float:
        if self._auto_delay_s > 0:
            return 0.0
        items = self.stores[MISSION].items
        a, b = self._auto_prev, self._auto_target
        nxt = None
        for it in items[self.mission_current + 1 :]:
            if it.command == M.MAV_CMD_NAV_WAYPOINT:
                nxt = self._nav_xy(it)
                break
        if nxt is None or a is None or b is None:
            return 0.0
        h1 = math.atan2(b[1] - a[1], b[0] - a[0])
        h2 = math.atan2(nxt[1] - b[1], nxt[0] - b[0])
        turn = abs(_wrap(h2 - h1))
        if turn < math.radians(10):
            return speed
        radius = max(float(self.params["WP_RADIUS"]), 1.0) / math.tan(turn / 2.0)
        return min(speed, math.sqrt(self.scenario.vehicle.max_radial_accel_m_s2 * max(radius, 0.5)))

    def _auto_control(self, t_s: float) -> tuple[float, float]:
        if self._auto_target is None:
            return 0.0, 0.0
        if self._auto_hold_until is not None:
            if t_s < self._auto_hold_until:
                return 0.0, 0.0
            self._auto_hold_until = None
            self._auto_reached()
            return 0.0, 0.0
        speed = self._desired_speed_m_s or self._auto_speed or self._speed_default()
        v_end = self._next_turn_speed(speed)
        v, r, done = self._track(self._auto_prev, self._auto_target, speed, v_end)
        if done:
            if self._auto_delay_s > 0:
                self._auto_hold_until = t_s + self._auto_delay_s
                return 0.0, 0.0
            self._auto_reached()
            if self._auto_target is None:
                return 0.0, 0.0
            v, r, _ = self._track(self._auto_prev, self._auto_target, speed, v_end)
        return v, r

    def _auto_reached(self) -> None:
        seq = self.mission_current
        veh = self.vehicle
        d = math.hypot(self._auto_target[0] - veh.x_m, self._auto_target[1] - veh.y_m)
        self.items_reached.append(seq)
        self._broadcast(self.mav.mission_item_reached_encode(seq))
        self.statustext(f"Reached waypoint #{seq} dist {int(round(d))}m", M.MAV_SEVERITY_INFO)
        self._auto_load(seq + 1)

    # ------------------------------------------------------------------ publish
    def _record_trace(self, centres=None) -> None:
        if self.trace is None:
            return
        v = self.vehicle
        if centres is None:
            centres = self.obstacles.positions_at(self.t_s)
        row = (self.t_s, v.x_m, v.y_m, v.heading_rad, v.speed_m_s, v.yaw_rate_rad_s)
        if len(self.obstacles):
            row = row + tuple(np.asarray(centres).ravel().tolist())
        self.trace.append(row)

    def _new_fix(self, t_s: float) -> None:
        veh = self.vehicle
        nz = self.scenario.noise
        rng = self._rng_gps
        ex = rng.gauss(0.0, nz.position_sigma_m) if nz.position_sigma_m > 0 else 0.0
        ey = rng.gauss(0.0, nz.position_sigma_m) if nz.position_sigma_m > 0 else 0.0
        eh = rng.gauss(0.0, nz.heading_sigma_rad) if nz.heading_sigma_rad > 0 else 0.0
        es = rng.gauss(0.0, nz.speed_sigma_m_s) if nz.speed_sigma_m_s > 0 else 0.0
        x, y = veh.x_m + ex, veh.y_m + ey
        lat, lon, alt = self.frame.to_geodetic(x, y)
        spd = veh.speed_m_s + es
        c, s = math.cos(veh.heading_rad), math.sin(veh.heading_rad)
        self.last_fix = Fix(
            t_s=t_s,
            x_m=x,
            y_m=y,
            lat_deg=float(lat),
            lon_deg=float(lon),
            alt_m=float(alt),
            heading_rad=_wrap(veh.heading_rad + eh),
            vx_m_s=spd * c,
            vy_m_s=spd * s,
        )
        self.fixes_published += 1
        self._fix_err2 += ex * ex + ey * ey
        self._head_err2 += eh * eh

    def _send_now(self, name: str) -> None:
        if name in _GPS_MESSAGES and self.gps_out(self.t_s):
            return  # a GPS dropout: nothing to send
        msg = self._build(name, self.t_s)
        if msg is not None:
            self._broadcast(msg)

    def gps_out(self, t_s: float) -> bool:
        """Is ``t_s`` inside one of the options' GPS dropouts (``gps_dropouts_s``)?"""
        return _in_windows(self.options.gps_dropouts_s, t_s)

    def _mute(self, t_s: float) -> None:
        """Silence the outage endpoints (``link_outage_endpoints``) while ``t_s`` is in one."""
        if not self.options.link_outages_s:
            return
        out = self.link_out(t_s)
        names = self.options.link_outage_endpoints
        for ep in self.endpoints.values():
            ep.muted = out and (not names or ep.name in names)

    def link_out(self, t_s: float) -> bool:
        """Is ``t_s`` inside one of the options' link outages (``link_outages_s``)?"""
        return _in_windows(self.options.link_outages_s, t_s)

    def _publish(self, t_s: float, centres) -> None:
        self._built = {}
        gps_out = self.gps_out(t_s)
        if gps_out:
            # a receiver without a fix: no new fix, and no position message goes out
            self._built = dict.fromkeys(_GPS_MESSAGES)
        if self.ready and self._n >= self._next_fix_n and not gps_out:
            self._new_fix(t_s)
            self._next_fix_n = self._n + self._fix_period_steps
        if self._n >= self._next_scan_n:
            veh = self.vehicle
            self._scan = self.sensor.distances_cm(
                veh.x_m, veh.y_m, veh.heading_rad, centres, self.obstacles.radii_m
            )
            self._next_scan_n = self._n + self._scan_period_steps
        for ep in self.endpoints.values():
            due = ep.next_due_s
            for name, iv in ep.intervals_s.items():
                if iv <= 0.0 or due[name] > t_s + 1e-9:
                    continue
                nd = due[name] + iv
                due[name] = nd if nd > t_s else t_s + iv
                if name in self._built:
                    msg = self._built[name]
                    if msg is None:
                        continue  # not published now (a GPS dropout)
                else:
                    msg = self._build(name, t_s)
                    if msg is None:
                        continue
                    self._built[name] = msg
                ep.send(msg)

    # -- message builders --------------------------------------------------------
    def _build(self, name: str, t_s: float):
        fn = getattr(self, "_b_" + name.lower(), None)
        return None if fn is None else fn(t_s)

    def _ms(self, t_s: float) -> int:
        return int(round(t_s * 1000.0)) & 0xFFFFFFFF

    def _b_heartbeat(self, t_s):
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode is Mode.MANUAL:
            base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.mode in (Mode.AUTO, Mode.GUIDED, Mode.RTL):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode is Mode.INITIALISING:
            state = M.MAV_STATE_CALIBRATING
        elif self.mode is Mode.HOLD:
            state = M.MAV_STATE_STANDBY
        else:
            state = M.MAV_STATE_ACTIVE
        return self.mav.heartbeat_encode(
            M.MAV_TYPE_GROUND_ROVER, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(self.mode), state, 3
        )

    def _b_sys_status(self, t_s):
        health = (
            _SENSORS
            if self.ready
            else _SENSORS & ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS)
        )
        if self.ready:
            health |= M.MAV_SYS_STATUS_PREARM_CHECK
        present = _SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK
        enabled = present
        if self.geofence().present(int(self.params["FENCE_TYPE"])):
            present |= M.MAV_SYS_STATUS_GEOFENCE
            if int(self.params["FENCE_ENABLE"]) == 1 and int(self.params["FENCE_ACTION"]) != 0:
                enabled |= M.MAV_SYS_STATUS_GEOFENCE
        if not self._fence_breached:
            health |= M.MAV_SYS_STATUS_GEOFENCE  # no fence breached (ground stations read this bit)
        return self.mav.sys_status_encode(
            present, enabled, health, 100, 12600, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )

    def _b_mission_current(self, t_s):
        store = self.stores[MISSION]
        n = store.count
        if n <= 1:
            state = M.MISSION_STATE_NO_MISSION
        elif self.mission_complete:
            state = M.MISSION_STATE_COMPLETE
        elif not self.mission_started:
            state = M.MISSION_STATE_NOT_STARTED
        elif self.mode is Mode.AUTO:
            state = M.MISSION_STATE_ACTIVE
        else:
            state = M.MISSION_STATE_PAUSED
        return M.MAVLink_mission_current_message(
            self.mission_current,
            max(n - 1, 0) if n > 1 else 0xFFFF,
            state,
            1 if self.mode is Mode.AUTO else 0,
            mission_id=store.plan_id,
            fence_id=self.stores[FENCE].plan_id,
            rally_points_id=self.stores[RALLY].plan_id,
        )

    def _b_gps_raw_int(self, t_s):
        f = self.last_fix
        sigma = self.scenario.noise.position_sigma_m
        if f is None or not self.ready:
            return self.mav.gps_raw_int_encode(
                int(t_s * 1e6), M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535, 0, 65535, 0
            )
        speed = math.hypot(f.vx_m_s, f.vy_m_s)
        cog = math.degrees(math.atan2(f.vx_m_s, f.vy_m_s)) % 360.0 if speed > 0.1 else 0.0
        return self.mav.gps_raw_int_encode(
            int(round(f.t_s * 1e6)),
            M.GPS_FIX_TYPE_3D_FIX,
            int(round(f.lat_deg * 1e7)),
            int(round(f.lon_deg * 1e7)),
            int(round(f.alt_m * 1000)),
            121,  # eph: HDOP x 100, as ArduPilot's SITL GPS reports it
            200,  # epv: VDOP x 100
            int(round(speed * 100)),
            int(round(cog * 100)) % 36000,
            12,
            int(round(f.alt_m * 1000)),
            int(round(max(sigma, 0.01) * 1000)),
            int(round(max(sigma, 0.01) * 1500)),
            int(round(max(self.scenario.noise.speed_sigma_m_s, 0.01) * 1000)),
            0,
            0,
        )

    def _b_global_position_int(self, t_s):
        f = self.last_fix
        if f is None:
            return None
        hdg = int(round((90.0 - math.degrees(f.heading_rad)) * 100)) % 36000
        # Stamped with the time of the fix it carries (not the send time): a
        # position repeated between fixes must not look newer than it is.
        return self.mav.global_position_int_encode(
            self._ms(f.t_s),
            int(round(f.lat_deg * 1e7)),
            int(round(f.lon_deg * 1e7)),
            int(round(f.alt_m * 1000)),
            int(round((f.alt_m - self.home[2]) * 1000)),
            int(round(f.vy_m_s * 100)),  # north
            int(round(f.vx_m_s * 100)),  # east
            0,
            hdg,
        )

    def _b_local_position_ned(self, t_s):
        f = self.last_fix
        if f is None:
            return None
        return self.mav.local_position_ned_encode(
            self._ms(f.t_s),
            f.y_m - self.origin_enu_m[1],
            f.x_m - self.origin_enu_m[0],
            0.0,
            f.vy_m_s,
            f.vx_m_s,
            0.0,
        )

    def _b_attitude(self, t_s):
        veh = self.vehicle
        sigma = self.scenario.noise.heading_sigma_rad
        noise = self._rng_ahrs.gauss(0.0, sigma) if sigma > 0 else 0.0
        yaw = _wrap(math.pi / 2.0 - (veh.heading_rad + noise))
        return self.mav.attitude_encode(self._ms(t_s), 0.0, 0.0, yaw, 0.0, 0.0, -veh.yaw_rate_rad_s)

    def _b_vfr_hud(self, t_s):
        f = self.last_fix
        veh = self.vehicle
        speed = abs(veh.speed_m_s) if f is None else math.hypot(f.vx_m_s, f.vy_m_s)
        heading = int(round((90.0 - math.degrees(veh.heading_rad)) % 360.0)) % 360
        vmax = self.scenario.vehicle.max_speed_m_s
        throttle = int(round(100 * min(1.0, abs(veh.speed_m_s) / vmax))) if self.armed else 0
        return self.mav.vfr_hud_encode(speed, speed, heading, throttle, self.home[2], 0.0)

    def _b_ekf_status_report(self, t_s):
        flags = _EKF_GOOD if self.ready else (M.EKF_ATTITUDE | M.EKF_CONST_POS_MODE)
        return self.mav.ekf_status_report_encode(flags, 0.05, 0.05, 0.05, 0.02, 0.0, 0.0)

    def _b_home_position(self, t_s):
        if not self.ready:
            return None
        lat, lon, alt = self.home
        hx = self.home_enu_m[0] - self.origin_enu_m[0]
        hy = self.home_enu_m[1] - self.origin_enu_m[1]
        return self.mav.home_position_encode(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000)),
            hy,
            hx,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(round(t_s * 1e6)),
        )

    def _b_gps_global_origin(self, t_s):
        if not self.ready:
            return None
        lat, lon, alt = self.origin_geo
        return self.mav.gps_global_origin_encode(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000)),
            int(round(t_s * 1e6)),
        )

    def _b_obstacle_distance(self, t_s):
        if self._scan is None:
            return None
        s = self.sensor
        return self.mav.obstacle_distance_encode(
            int(round(t_s * 1e6)),
            M.MAV_DISTANCE_SENSOR_LASER,
            self._scan,
            s.increment_int_deg,
            MIN_DISTANCE_CM,
            s.max_distance_cm,
            float(s.increment_deg),
            float(s.angle_offset_deg),
            M.MAV_FRAME_BODY_FRD,
        )

    def _b_autopilot_version(self, t_s):
        version = (4 << 24) | (5 << 16) | (0 << 8) | 255
        return self.mav.autopilot_version_encode(
            _CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0, [0] * 18
        )

    def _b_system_time(self, t_s):
        return self.mav.system_time_encode(0, self._ms(t_s))
