"""The companion's MAVLink client: the one place the companion speaks MAVLink.

:class:`AutopilotLink` talks to one autopilot over one transport. It is driven
by its caller: :meth:`AutopilotLink.update` reads what has arrived, handles it,
runs the protocol timers (heartbeats, command and mission retries) and returns
:class:`Event` objects. Time is an argument (``now_s``, any monotonic clock:
the wall clock in the field, simulated time in lockstep); nothing here reads a
clock or blocks.

What it does, as ArduPilot Rover expects of a companion computer:

* sends its own ``HEARTBEAT`` (``MAV_TYPE_ONBOARD_CONTROLLER``, component 191,
  the autopilot's system id once known) at 1 Hz, from the start, so that a
  ``udpin`` autopilot link learns where to reply;
* waits for the autopilot's heartbeat, then requests the telemetry it needs
  with ``MAV_CMD_SET_MESSAGE_INTERVAL`` and asks for ``HOME_POSITION``;
* downloads the mission with the mission protocol (``MISSION_REQUEST_LIST`` ->
  ``MISSION_COUNT`` -> ``MISSION_REQUEST_INT`` ... -> ``MISSION_ACK``), with
  per-item timeouts and retries, and again whenever ``MISSION_CURRENT.mission_id``
  (or, from an autopilot that reports no id, the item count) changes: a download
  under way when the id changes starts again, and one that failed with no mission
  held is tried again at the next ``MISSION_CURRENT``;
* sends velocity + yaw-rate setpoints: ``SET_POSITION_TARGET_LOCAL_NED``, type
  mask 1511, ``MAV_FRAME_LOCAL_NED``. ArduPilot Rover reads only the length of
  (vx, vy) as the speed and the sign of vx as the direction when a yaw rate is
  given (``GCS_MAVLINK_Rover::handle_set_position_target_local_ned``), so the
  speed goes in vx and vy is 0. Yaw rate: ENU (counter-clockwise positive) in
  the companion, NED (clockwise positive) on the wire;
* arms, switches mode (``MAV_CMD_DO_SET_MODE``) and waits for ``COMMAND_ACK``
  with retries; sends and joins chunked ``STATUSTEXT``.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Any

from companion.link.codec import Codec, mavlink
from companion.link.transport import Transport
from companion.mission_items import MissionItem
from companion.settings import param

__all__ = [
    "LinkParams",
    "RoverMode",
    "AutopilotLink",
    "Mission",
    "PositionFix",
    "AttitudeSample",
    "ObstacleScan",
    "Event",
    "AutopilotFound",
    "AutopilotLost",
    "ModeChanged",
    "MissionDownloaded",
    "MissionDownloadFailed",
    "MissionChanged",
    "ScanReceived",
    "StatusTextReceived",
    "CommandAcked",
    "SETPOINT_TYPE_MASK",
]

#: velocity + yaw rate; position, acceleration, yaw and vz ignored (0x5E7).
SETPOINT_TYPE_MASK = 1511


class RoverMode:
    """ArduPilot Rover custom mode numbers."""

    MANUAL = 0
    ACRO = 1
    STEERING = 3
    HOLD = 4
    LOITER = 5
    FOLLOW = 6
    SIMPLE = 7
    AUTO = 10
    RTL = 11
    SMART_RTL = 12
    GUIDED = 15
    INITIALISING = 16

    NAMES = {
        0: "MANUAL",
        1: "ACRO",
        3: "STEERING",
        4: "HOLD",
        5: "LOITER",
        6: "FOLLOW",
        7: "SIMPLE",
        10: "AUTO",
        11: "RTL",
        12: "SMART_RTL",
        15: "GUIDED",
        16: "INITIALISING",
    }

    @classmethod
    def name(cls, mode: int | None) -> str:
        if mode is None:
            return "UNKNOWN"
        return cls.NAMES.get(mode, f"MODE{mode}")

    @classmethod
    def number(cls, name: str) -> int:
        for k, v in cls.NAMES.items():
            if v == name.upper():
                return k
        raise ValueError(f"unknown Rover mode {name!r}; known: {', '.join(cls.NAMES.values())}")


@dataclasses.dataclass(frozen=True)
class LinkParams:
    """MAVLink client settings."""

    system_id: int = param(1, doc="system id used until the autopilot's is known", ge=1, le=255)
    component_id: int = param(
        191, doc="own component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)", ge=1, le=255
    )
    heartbeat_period_s: float = param(1.0, doc="own HEARTBEAT period", unit="s", gt=0, le=5)
    autopilot_timeout_s: float = param(
        2.0,
        doc="autopilot heartbeat silence after which the link is lost (the companion's link "
        "failsafe: no setpoints until it is back)",
        unit="s",
        gt=0,
    )
    autopilot_setpoint_timeout_s: float = param(
        3.0,
        doc="the autopilot's own setpoint timeout: it holds the last velocity setpoint this "
        "long, then stops (ArduPilot Rover: fixed 3 s); the pose filter predicts so while the "
        "link is lost",
        unit="s",
        gt=0,
    )
    command_timeout_s: float = param(
        1.0, doc="wait for COMMAND_ACK before resending", unit="s", gt=0
    )
    command_retries: int = param(5, doc="resends of a command before giving up", ge=0)
    mission_timeout_s: float = param(
        1.0, doc="wait for a mission reply before re-requesting", unit="s", gt=0
    )
    mission_retries: int = param(10, doc="re-requests of one mission step before giving up", ge=0)
    position_rate_hz: float = param(10.0, doc="GLOBAL_POSITION_INT rate requested", unit="Hz", gt=0)
    attitude_rate_hz: float = param(10.0, doc="ATTITUDE rate requested", unit="Hz", gt=0)
    status_rate_hz: float = param(
        1.0, doc="MISSION_CURRENT and SYS_STATUS rates requested", unit="Hz", gt=0
    )
    request_streams: bool = param(True, doc="request telemetry rates with SET_MESSAGE_INTERVAL")
    max_scans: int = param(8, doc="OBSTACLE_DISTANCE scans kept until consumed", ge=1)


@dataclasses.dataclass(frozen=True)
class Mission:
    """A downloaded mission (seq 0 is home)."""

    items: tuple[MissionItem, ...]
    mission_id: int
    downloaded_s: float


@dataclasses.dataclass(frozen=True)
class PositionFix:
    """A position report from the autopilot (GLOBAL_POSITION_INT)."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    north_speed_m_s: float
    east_speed_m_s: float
    heading_ned_rad: float | None
    time_boot_ms: int


@dataclasses.dataclass(frozen=True)
class AttitudeSample:
    """Yaw (NED, i.e. compass radians) and yaw rate (NED, clockwise positive)."""

    t_s: float
    yaw_ned_rad: float
    yaw_rate_ned_rad_s: float
    time_boot_ms: int


@dataclasses.dataclass(frozen=True)
class ObstacleScan:
    """An ``OBSTACLE_DISTANCE`` message, as numbers (no pymavlink types)."""

    t_s: float
    time_usec: int
    frame: int
    angle_offset_deg: float
    increment_deg: float
    min_distance_cm: int
    max_distance_cm: int
    distances_cm: tuple[int, ...]


@dataclasses.dataclass(frozen=True)
class Event:
    t_s: float


@dataclasses.dataclass(frozen=True)
class AutopilotFound(Event):
    system_id: int
    component_id: int


@dataclasses.dataclass(frozen=True)
class AutopilotLost(Event):
    silent_s: float


@dataclasses.dataclass(frozen=True)
class ModeChanged(Event):
    mode: int
    armed: bool
    previous_mode: int | None
    previous_armed: bool | None


@dataclasses.dataclass(frozen=True)
class MissionChanged(Event):
    """The autopilot reports a mission other than the one held (a download follows)."""

    mission_id: int


@dataclasses.dataclass(frozen=True)
class MissionDownloaded(Event):
    mission: Mission


@dataclasses.dataclass(frozen=True)
class MissionDownloadFailed(Event):
    reason: str


@dataclasses.dataclass(frozen=True)
class ScanReceived(Event):
    scan: ObstacleScan


@dataclasses.dataclass(frozen=True)
class StatusTextReceived(Event):
    severity: int
    text: str
    source: tuple[int, int]


@dataclasses.dataclass(frozen=True)
class CommandAcked(Event):
    command: int
    result: int
    accepted: bool


@dataclasses.dataclass
class _PendingCommand:
    command: int
    params: tuple[float, ...]
    sent_s: float
    attempts: int


@dataclasses.dataclass
class _Download:
    started_s: float
    count: int | None = None
    opaque_id: int = 0
    items: list[MissionItem] = dataclasses.field(default_factory=list)
    last_sent_s: float = -math.inf
    attempts: int = 0
    reported_id: int = 0  # MISSION_CURRENT.mission_id when the download began


class AutopilotLink:
    """MAVLink client for one autopilot over one transport (see the module docstring).

    Parameters
    ----------
    transport
        Where bytes go and come from.
    params
        :class:`LinkParams`.
    start_s
        Time origin for ``time_boot_ms`` in what this link sends.
    """

    def __init__(self, transport: Transport, *, params: LinkParams, start_s: float = 0.0):
        self.transport = transport
        self.params = params
        self.codec = Codec(params.system_id, params.component_id)
        self._start_s = start_s
        # what is known of the autopilot
        self.target_system: int | None = None
        self.target_component: int = 1
        self.last_heartbeat_s: float | None = None
        self.mode: int | None = None
        self.armed: bool | None = None
        self.position: PositionFix | None = None
        #: when the last position fix and MISSION_CURRENT arrived (the caller's clock), s
        self.position_rx_s: float = -math.inf
        self.mission_current_rx_s: float = -math.inf
        self.attitude: AttitudeSample | None = None
        self.home: tuple[float, float, float] | None = None
        self.mission: Mission | None = None
        self.reported_mission_id: int | None = None
        self.reported_mission_total: int | None = None
        self.mission_seq: int | None = None
        self.scans: collections.deque[ObstacleScan] = collections.deque(maxlen=params.max_scans)
        self.statustexts: collections.deque[tuple[float, int, str]] = collections.deque(maxlen=50)
        self.counters = collections.Counter()
        # protocol state
        self._events: list[Event] = []
        self._next_heartbeat_s = -math.inf
        self._lost = True
        self._streams_requested = False
        self._commands: dict[int, _PendingCommand] = {}  # in flight, by command id
        self._queued: collections.deque[_PendingCommand] = collections.deque()
        self._text_id = 0
        self._download: _Download | None = None
        self._download_wanted = False
        self._chunks: dict[tuple[int, int, int], dict[int, str]] = {}
        self._clock_offset_s: float | None = None
        self._offset_updated_s = 0.0
        self._last_boot_s: float | None = None

    # ------------------------------------------------------------------ queries
    @property
    def connected(self) -> bool:
        """An autopilot heartbeat has been heard and not lost since."""
        return self.target_system is not None and not self._lost

    @property
    def in_guided(self) -> bool:
        return self.mode == RoverMode.GUIDED

    @property
    def downloading(self) -> bool:
        return self._download is not None

    @property
    def mission_up_to_date(self) -> bool:
        """The mission held is the one the autopilot's last ``MISSION_CURRENT`` names.

        False with no mission, while a download is under way or due, or when the
        reported ``mission_id`` (from an autopilot that reports none: the item count)
        differs from the held mission's.
        """
        m = self.mission
        if m is None or self._download is not None or self._download_wanted:
            return False
        if self.reported_mission_id:
            return self.reported_mission_id == m.mission_id
        total = self.reported_mission_total
        return not total or total == len(m.items) - 1

    def time_boot_ms(self, now_s: float) -> int:
        return int(max(0.0, now_s - self._start_s) * 1000.0) & 0xFFFFFFFF

    # ------------------------------------------------------------------ main loop
    def update(self, now_s: float) -> list[Event]:
        """Read and handle everything that arrived, run timers; return the events."""
        for chunk in self.transport.read():
            for msg in self.codec.decode(chunk, end_of_datagram=self.transport.datagram):
                self._handle(now_s, msg)
        self._timers(now_s)
        events, self._events = self._events, []
        return events

    def _send(self, msg: Any) -> None:
        self.transport.write(self.codec.encode(msg))
        self.counters["sent_" + msg.get_type()] += 1

    def _timers(self, now_s: float) -> None:
        p = self.params
        if now_s >= self._next_heartbeat_s:
            self._send(
                self.codec.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                    mavlink.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mavlink.MAV_STATE_ACTIVE,
                )
            )
            self._next_heartbeat_s = now_s + p.heartbeat_period_s
        if self.last_heartbeat_s is not None and not self._lost:
            silent = now_s - self.last_heartbeat_s
            if silent > p.autopilot_timeout_s:
                self._lost = True
                self._streams_requested = False
                self._events.append(AutopilotLost(now_s, silent))
        if self.connected and not self._streams_requested:
            self._request_streams(now_s)
            self._streams_requested = True
            if self.mission is None:
                self._download_wanted = True
        for cmd in list(self._commands.values()):
            if now_s - cmd.sent_s >= p.command_timeout_s:
                if cmd.attempts > p.command_retries:
                    del self._commands[cmd.command]
                    self._events.append(
                        CommandAcked(now_s, cmd.command, mavlink.MAV_RESULT_FAILED, False)
                    )
                    self.counters["command_timeouts"] += 1
                else:
                    self._send_command(now_s, cmd)
        self._send_queued(now_s)
        if self._download_wanted and self._download is None and self.connected:
            self._download_wanted = False
            self._download = _Download(started_s=now_s, reported_id=self.reported_mission_id or 0)
        if self._download is not None:
            self._mission_timer(now_s, self._download)

    # ------------------------------------------------------------------ handlers
    def _from_autopilot(self, msg: Any) -> bool:
        return (
            self.target_system is not None
            and msg.get_srcSystem() == self.target_system
            and msg.get_srcComponent() == self.target_component
        )

    def _addressed_to_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.codec.system_id) and tc in (0, self.codec.component_id)

    def _handle(self, now_s: float, msg: Any) -> None:
        kind = msg.get_type()
        self.counters["recv_" + kind] += 1
        if kind == "HEARTBEAT":
            self._on_heartbeat(now_s, msg)
            return
        if kind == "STATUSTEXT":
            self._on_statustext(now_s, msg)
            return
        if not self._from_autopilot(msg):
            return
        handler = getattr(self, "_on_" + kind.lower(), None)
        if handler is not None:
            handler(now_s, msg)

    def _on_heartbeat(self, now_s: float, msg: Any) -> None:
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type in (
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        ):
            return  # a ground station or another companion
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if self.target_system is None:
            self.target_system, self.target_component = sysid, compid
            # A companion takes the system id of its autopilot.
            self.codec.mav.srcSystem = sysid
        elif (sysid, compid) != (self.target_system, self.target_component):
            return
        if self._lost:
            self._lost = False
            self._events.append(AutopilotFound(now_s, sysid, compid))
        self.last_heartbeat_s = now_s
        mode = int(msg.custom_mode)
        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if (mode, armed) != (self.mode, self.armed):
            self._events.append(ModeChanged(now_s, mode, armed, self.mode, self.armed))
            self.mode, self.armed = mode, armed

    def autopilot_time(self, now_s: float, time_boot_ms: int) -> float:
        """When a message stamped ``time_boot_ms`` was sent, on the caller's clock.

        The offset between the autopilot's boot clock and the caller's is the
        smallest ``now_s - time_boot_ms`` seen (the least-delayed message), let
        grow by 100 ppm of drift; a boot clock that jumps back (a reboot) resets
        it. Messages are read once per control period, so using the receive
        time instead would date a fix up to a period late (0.5 m at 10 m/s).
        """
        boot_s = time_boot_ms / 1000.0
        sample = now_s - boot_s
        last = self._last_boot_s
        if self._clock_offset_s is None or (last is not None and boot_s < last - 1.0):
            self._clock_offset_s = sample
        else:
            drift = 1e-4 * max(0.0, now_s - self._offset_updated_s)
            self._clock_offset_s = min(self._clock_offset_s + drift, sample)
        self._offset_updated_s = now_s
        self._last_boot_s = boot_s
        return min(now_s, boot_s + self._clock_offset_s)

    def _on_global_position_int(self, now_s: float, msg: Any) -> None:
        hdg = None if msg.hdg == 65535 else math.radians(msg.hdg / 100.0)
        self.position_rx_s = now_s
        self.position = PositionFix(
            t_s=self.autopilot_time(now_s, int(msg.time_boot_ms)),
            lat_deg=msg.lat * 1e-7,
            lon_deg=msg.lon * 1e-7,
            alt_m=msg.alt * 1e-3,
            north_speed_m_s=msg.vx / 100.0,
            east_speed_m_s=msg.vy / 100.0,
            heading_ned_rad=hdg,
            time_boot_ms=int(msg.time_boot_ms),
        )

    def _on_attitude(self, now_s: float, msg: Any) -> None:
        self.attitude = AttitudeSample(
            self.autopilot_time(now_s, int(msg.time_boot_ms)),
            float(msg.yaw),
            float(msg.yawspeed),
            int(msg.time_boot_ms),
        )

    def _on_home_position(self, now_s: float, msg: Any) -> None:
        self.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)

    def _on_obstacle_distance(self, now_s: float, msg: Any) -> None:
        inc = float(msg.increment_f) if msg.increment_f else float(msg.increment)
        scan = ObstacleScan(
            t_s=now_s,
            time_usec=int(msg.time_usec),
            frame=int(msg.frame),
            angle_offset_deg=float(msg.angle_offset),
            increment_deg=inc,
            min_distance_cm=int(msg.min_distance),
            max_distance_cm=int(msg.max_distance),
            distances_cm=tuple(int(d) for d in msg.distances),
        )
        self.scans.append(scan)
        self._events.append(ScanReceived(now_s, scan))

    def _on_mission_current(self, now_s: float, msg: Any) -> None:
        self.mission_seq = int(msg.seq)
        self.mission_current_rx_s = now_s
        mission_id = int(getattr(msg, "mission_id", 0))
        total = int(getattr(msg, "total", 0))
        if total == 0xFFFF:
            total = 0  # UINT16_MAX: no mission (home only)
        self.reported_mission_id = mission_id
        self.reported_mission_total = total
        d = self._download
        if d is not None:
            fetching = d.opaque_id or d.reported_id  # the id of the mission being fetched
            if mission_id and fetching and mission_id != fetching:
                # replaced by an upload since the download began: start it again
                self._download = None
                self._download_wanted = True
                self.counters["mission_download_restarts"] += 1
                self._events.append(MissionChanged(now_s, mission_id))
            return
        if self._download_wanted:
            return
        if self.mission is None:
            changed = True  # none held (the first download failed): try again
        elif mission_id:
            changed = mission_id != self.mission.mission_id
        else:
            # An autopilot that reports no id: a different item count means a new mission.
            changed = bool(total) and total != len(self.mission.items) - 1
        if changed:
            self._events.append(MissionChanged(now_s, mission_id))
            self._download_wanted = True

    def _on_command_ack(self, now_s: float, msg: Any) -> None:
        if not self._addressed_to_us(msg):
            return
        cmd = self._commands.pop(int(msg.command), None)
        if cmd is None:
            return
        if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
            self._commands[cmd.command] = cmd  # keep waiting
            return
        accepted = msg.result == mavlink.MAV_RESULT_ACCEPTED
        self._events.append(CommandAcked(now_s, cmd.command, int(msg.result), accepted))
        self._send_queued(now_s)

    def _on_statustext(self, now_s: float, msg: Any) -> None:
        text = msg.text.decode("utf-8", "replace") if isinstance(msg.text, bytes) else msg.text
        text = text.rstrip("\x00")
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        sid = int(getattr(msg, "id", 0))
        if sid == 0:
            self._emit_text(now_s, int(msg.severity), text, src)
            return
        key = (src[0], src[1], sid)
        parts = self._chunks.setdefault(key, {})
        parts[int(msg.chunk_seq)] = text
        if len(text) < 50:  # the last chunk is the one shorter than 50 characters
            whole = "".join(parts[k] for k in sorted(parts))
            del self._chunks[key]
            self._emit_text(now_s, int(msg.severity), whole, src)

    def _emit_text(self, now_s: float, severity: int, text: str, src: tuple[int, int]) -> None:
        self.statustexts.append((now_s, severity, text))
        self._events.append(StatusTextReceived(now_s, severity, text, src))

    # ------------------------------------------------------------------ mission download
    def request_mission(self) -> None:
        """Download the mission again (also done at connect and on mission change)."""
        self._download_wanted = True

    def _mission_timer(self, now_s: float, d: _Download) -> None:
        if now_s - d.last_sent_s < self.params.mission_timeout_s:
            return
        if d.attempts > self.params.mission_retries:
            step = "MISSION_COUNT" if d.count is None else f"item {len(d.items)}"
            self._download = None
            self.counters["mission_download_failures"] += 1
            self._events.append(
                MissionDownloadFailed(
                    now_s,
                    f"no reply for {step} after {self.params.mission_retries} retries",
                )
            )
            return
        if d.count is None:
            self._send(
                self.codec.mav.mission_request_list_encode(
                    self.target_system, self.target_component, mavlink.MAV_MISSION_TYPE_MISSION
                )
            )
        else:
            self._request_item(len(d.items))
        if d.attempts:
            self.counters["mission_retries"] += 1
        d.last_sent_s = now_s
        d.attempts += 1

    def _request_item(self, seq: int) -> None:
        self._send(
            self.codec.mav.mission_request_int_encode(
                self.target_system, self.target_component, seq, mavlink.MAV_MISSION_TYPE_MISSION
            )
        )

    def _on_mission_count(self, now_s: float, msg: Any) -> None:
        d = self._download
        if d is None or not self._addressed_to_us(msg):
            return
        if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
            return
        if d.count is not None:
            return  # a duplicate answer to a re-sent request
        d.count = int(msg.count)
        d.opaque_id = int(getattr(msg, "opaque_id", 0))
        if d.count == 0:
            self._finish_download(now_s, d)
            return
        self._request_item(0)
        d.last_sent_s, d.attempts = now_s, 1

    def _on_mission_item_int(self, now_s: float, msg: Any) -> None:
        d = self._download
        if d is None or d.count is None or not self._addressed_to_us(msg):
            return
        if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
            return
        if int(msg.seq) != len(d.items):
            self.counters["mission_out_of_sequence"] += 1
            return  # the timer re-requests the one we want
        d.items.append(MissionItem.from_message(msg))
        if len(d.items) == d.count:
            self._finish_download(now_s, d)
            return
        self._request_item(len(d.items))
        d.last_sent_s, d.attempts = now_s, 1

    _on_mission_item = _on_mission_item_int  # an autopilot answering with float items

    def _finish_download(self, now_s: float, d: _Download) -> None:
        self._send(
            self.codec.mav.mission_ack_encode(
                self.target_system,
                self.target_component,
                mavlink.MAV_MISSION_ACCEPTED,
                mavlink.MAV_MISSION_TYPE_MISSION,
            )
        )
        # the id of what was downloaded: MISSION_COUNT's opaque_id, else the id reported
        # when the download began (one reported since may name a mission uploaded meanwhile)
        mission_id = d.opaque_id or d.reported_id
        self.mission = Mission(tuple(d.items), mission_id, now_s)
        self._download = None
        self._events.append(MissionDownloaded(now_s, self.mission))
        if self.reported_mission_id and self.reported_mission_id != mission_id:
            self._download_wanted = True  # changed during the download: fetch the new one

    # ------------------------------------------------------------------ commands
    def _request_streams(self, now_s: float) -> None:
        p = self.params
        if p.request_streams:
            for msg_id, rate in (
                (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, p.position_rate_hz),
                (mavlink.MAVLINK_MSG_ID_ATTITUDE, p.attitude_rate_hz),
                (mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, p.status_rate_hz),
                (mavlink.MAVLINK_MSG_ID_SYS_STATUS, p.status_rate_hz),
            ):
                self.command(now_s, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate)
        self.command(now_s, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)

    def command(self, now_s: float, command: int, *params: float) -> None:
        """Send ``COMMAND_LONG``, resent until acknowledged (reported as :class:`CommandAcked`).

        A ``COMMAND_ACK`` names only the command id, so commands with the same
        id wait for the previous one to be acknowledged (or to time out).
        """
        if self.target_system is None:
            return
        padded = tuple(float(v) for v in params) + (0.0,) * (7 - len(params))
        self._queued.append(_PendingCommand(command, padded, now_s, 0))
        self._send_queued(now_s)

    def _send_queued(self, now_s: float) -> None:
        waiting: collections.deque[_PendingCommand] = collections.deque()
        while self._queued:
            cmd = self._queued.popleft()
            if cmd.command in self._commands:
                waiting.append(cmd)
                continue
            self._commands[cmd.command] = cmd
            self._send_command(now_s, cmd)
        self._queued = waiting

    def _send_command(self, now_s: float, cmd: _PendingCommand) -> None:
        self._send(
            self.codec.mav.command_long_encode(
                self.target_system,
                self.target_component,
                cmd.command,
                min(cmd.attempts, 255),
                *cmd.params,
            )
        )
        cmd.sent_s = now_s
        cmd.attempts += 1

    def set_mode(self, now_s: float, mode: int) -> None:
        """Ask for a Rover mode (``MAV_CMD_DO_SET_MODE`` with the custom mode)."""
        self.command(
            now_s, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode
        )

    def arm(self, now_s: float, arm: bool = True) -> None:
        self.command(now_s, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    # ------------------------------------------------------------------ setpoints and text
    def send_velocity_yaw_rate(
        self, now_s: float, speed_m_s: float, yaw_rate_enu_rad_s: float
    ) -> None:
        """Stream one velocity + yaw-rate setpoint (mask 1511, ``MAV_FRAME_LOCAL_NED``).

        Parameters
        ----------
        speed_m_s
            Forward speed, m/s (negative drives in reverse).
        yaw_rate_enu_rad_s
            Turn rate, rad/s, counter-clockwise positive (ENU); sent clockwise
            positive (NED) as MAVLink wants.
        """
        if self.target_system is None:
            return
        self._send(
            self.codec.mav.set_position_target_local_ned_encode(
                self.time_boot_ms(now_s),
                self.target_system,
                self.target_component,
                mavlink.MAV_FRAME_LOCAL_NED,
                SETPOINT_TYPE_MASK,
                0.0,
                0.0,
                0.0,
                float(speed_m_s),
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                -float(yaw_rate_enu_rad_s),
            )
        )

    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """Send ``STATUSTEXT``, split into 50-character chunks when longer."""
        data = text.encode("utf-8", "replace")
        if len(data) <= 50:
            self._send(self.codec.mav.statustext_encode(severity, data, 0, 0))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [data[i : i + 50] for i in range(0, len(data), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        for seq, chunk in enumerate(chunks):
            self._send(self.codec.mav.statustext_encode(severity, chunk, self._text_id, seq))
