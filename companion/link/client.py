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
  held is tried again at the next ``MISSION_CURRENT``; a download that ran out of
  retries is reported and started again (a lossy link);
* measures the link's round trip with ``TIMESYNC`` (a request every
  ``timesync_period_s``; the smallest of the last ``timesync_window`` round
  trips, :attr:`AutopilotLink.round_trip_s`): half of it is the one-way delay
  (:attr:`AutopilotLink.one_way_delay_s`) the companion predicts its pose over,
  and the mission retry timeout follows it;
* sends velocity + yaw-rate setpoints: ``SET_POSITION_TARGET_LOCAL_NED``, type
  mask 1511, ``MAV_FRAME_LOCAL_NED``. ArduPilot Rover reads only the length of
  (vx, vy) as the speed and the sign of vx as the direction when a yaw rate is
  given (``GCS_MAVLINK_Rover::handle_set_position_target_local_ned``), so the
  speed goes in vx and vy is 0. Yaw rate: ENU (counter-clockwise positive) in
  the companion, NED (clockwise positive) on the wire;
* arms, switches mode (``MAV_CMD_DO_SET_MODE``) and waits for ``COMMAND_ACK``
  with retries; sends and joins chunked ``STATUSTEXT``;
* listens to one autopilot only: the system ``autopilot_system_id`` (or, when
  0, the first autopilot heard), and from then on that system and component;
  heartbeats, telemetry and mission replies of any other system are ignored;
* with a signing key (``signing_key_env`` / ``signing_key_file``) signs every
  frame it sends (MAVLink 2 signing, :mod:`companion.link.signing`) and drops
  every frame received that is not signed with the same key, or is replayed.
* uploads items of another mission type (the corridor fence) with the mission
  upload protocol and sets parameters with ``PARAM_SET`` (both only when asked;
  :mod:`companion.link.upload`), reported as :class:`MissionUploaded` and
  :class:`ParamSetDone`.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from typing import Any

from companion.link.codec import Codec, decode_param_id, mavlink
from companion.link.signing import (
    TICKS_PER_S,
    Signing,
    SigningKey,
    load_key,
    timestamp_from_unix,
)
from companion.link.transport import Transport
from companion.link.upload import MissionUpload, ParamRequest, ParamSetter
from companion.mission.items import MissionItem
from companion.settings import SettingsError, param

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
    "MissionUploaded",
    "ParamSetDone",
    "ParamRequest",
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
    autopilot_system_id: int = param(
        0,
        doc="system id of the autopilot to obey; other systems' heartbeats, telemetry and "
        "missions are ignored (0: the first autopilot heard)",
        ge=0,
        le=255,
    )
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
        1.0,
        doc="wait for a mission reply before re-requesting (until the round trip is measured)",
        unit="s",
        gt=0,
    )
    mission_retries: int = param(
        10, doc="re-requests of one mission step before the download starts again", ge=0
    )
    mission_timeout_margin_s: float = param(
        0.25,
        doc="once the round trip is measured, a mission reply is waited for this plus "
        "2 x the round trip instead of mission_timeout_s",
        unit="s",
        gt=0,
    )
    timesync_period_s: float = param(
        1.0, doc="TIMESYNC request period (measures the link's round trip)", unit="s", gt=0
    )
    timesync_window: int = param(
        10, doc="TIMESYNC round trips kept; the link's round trip is their minimum", ge=1
    )
    position_rate_hz: float = param(10.0, doc="GLOBAL_POSITION_INT rate requested", unit="Hz", gt=0)
    attitude_rate_hz: float = param(10.0, doc="ATTITUDE rate requested", unit="Hz", gt=0)
    status_rate_hz: float = param(
        1.0, doc="MISSION_CURRENT and SYS_STATUS rates requested", unit="Hz", gt=0
    )
    request_streams: bool = param(True, doc="request telemetry rates with SET_MESSAGE_INTERVAL")
    max_scans: int = param(8, doc="OBSTACLE_DISTANCE scans kept until consumed", ge=1)
    signing_key_env: str = param(
        "",
        doc="MAVLink 2 signing: environment variable holding the key (64 hex digits, or a "
        "passphrase hashed with SHA-256 as MAVProxy does); sign all sent, accept only signed",
    )
    signing_key_file: str = param(
        "", doc="MAVLink 2 signing: file holding the key (as signing_key_env); one of the two"
    )
    signing_link_id: int = param(
        0, doc="link id written into this companion's signatures", ge=0, le=255
    )
    max_datagrams_per_update: int = param(
        1000,
        doc="datagrams read per update at most (a flood costs a bounded time per control "
        "step; the rest wait in the socket buffer, or the kernel drops them)",
        ge=1,
    )

    def __post_init__(self) -> None:
        if self.signing_key_env and self.signing_key_file:
            raise SettingsError("signing_key_env", "give signing_key_env or signing_key_file")


@dataclasses.dataclass(frozen=True)
class Mission:
    """A downloaded mission (seq 0 is home)."""

    items: tuple[MissionItem, ...]
    mission_id: int
    downloaded_s: float
    started_s: float = math.nan  # when the download (its first attempt) started, s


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


@dataclasses.dataclass(frozen=True)
class MissionUploaded(Event):
    """An upload (:meth:`AutopilotLink.upload_mission`) finished: accepted, or why not."""

    mission_type: int
    count: int
    accepted: bool
    reason: str
    resends: int


@dataclasses.dataclass(frozen=True)
class ParamSetDone(Event):
    """A parameter set (:meth:`AutopilotLink.set_params`): the value the autopilot echoed."""

    name: str
    value: float
    accepted: bool
    reason: str
    previous: float | None


@dataclasses.dataclass
class _PendingCommand:
    command: int
    params: tuple[float, ...]
    sent_s: float
    attempts: int


@dataclasses.dataclass
class _Download:
    started_s: float  # the first attempt's start (kept when a download starts again)
    count: int | None = None
    opaque_id: int = 0
    items: list[MissionItem] = dataclasses.field(default_factory=list)
    last_sent_s: float = -math.inf
    attempts: int = 0
    reported_id: int = 0  # MISSION_CURRENT.mission_id when the download began


_FROM_PARAMS = object()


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
    signing_key
        The MAVLink 2 signing key; default: the one ``params`` names
        (``signing_key_env`` / ``signing_key_file``, read here; none if neither
        is set). None: no signing.
    signing_unix_s
        Wall-clock time (Unix, s) at ``start_s``, the origin of the signing
        timestamps, which then advance with ``now_s``; default: read once here
        (``time.time()``), as pymavlink's ``setup_signing`` does.

    Raises
    ------
    SettingsError
        The key's environment variable is unset or its file unreadable.
    """

    def __init__(
        self,
        transport: Transport,
        *,
        params: LinkParams,
        start_s: float = 0.0,
        signing_key: SigningKey | None | object = _FROM_PARAMS,
        signing_unix_s: float | None = None,
    ):
        self.transport = transport
        self.params = params
        if signing_key is _FROM_PARAMS:
            signing_key = load_key(env=params.signing_key_env, file=params.signing_key_file)
        self.codec = Codec(params.system_id, params.component_id)
        self.signing: Signing | None = None
        self._signing_t0 = 0
        if signing_key is not None:
            if signing_unix_s is None:
                import time  # the one wall-clock read: the origin of the signing timestamps

                signing_unix_s = time.time()
            self._signing_t0 = timestamp_from_unix(signing_unix_s)
            self.signing = Signing(signing_key, timestamp=self._signing_t0)
            self.codec.enable_signing(self.signing, link_id=params.signing_link_id)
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
        #: what was sent and received, and what was dropped and why: ``bad_crc``,
        #: ``truncated``, ``garbage``, ``unknown_id`` (the codec's counts),
        #: ``other_system`` (messages from another system id than the autopilot's),
        #: ``foreign_datagrams`` (UDP from another address than the autopilot's),
        #: ``mission_out_of_sequence``, ``mission_duplicates``, ``scans_dropped``,
        #: ``rejected_signing`` (unsigned, wrongly signed or replayed, with a key),
        #: ``non_finite`` (telemetry with NaN or infinite values, dropped)
        self.counters = collections.Counter()
        inner = getattr(transport, "inner", transport)  # through a recording wrapper
        if hasattr(inner, "max_datagrams_per_read"):
            inner.max_datagrams_per_read = params.max_datagrams_per_update
        self._autopilot_heartbeats = 0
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
        self._upload: MissionUpload | None = None
        self._upload_wanted: tuple[list[MissionItem], int] | None = None
        self._params: ParamSetter | None = None
        self._params_wanted: list[ParamRequest] = []
        self._next_timesync_s = -math.inf
        self._timesync_sent: dict[int, float] = {}  # ts1 (ns) -> sent at, s
        self._round_trips: collections.deque[float] = collections.deque(
            maxlen=params.timesync_window
        )
        self._failed_download_started_s: float | None = None
        self._read_since_s: float | None = None  # the update before this one: arrivals after it
        self._last_update_s: float | None = None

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
    def round_trip_s(self) -> float | None:
        """The link's round trip: the smallest of the recent ``TIMESYNC`` ones, s (None: unknown).

        A reply read by :meth:`update` arrived after the update before it: its round
        trip is counted from the request to that earlier update (a lower bound,
        short by at most one update period; the time a reply waits to be read is
        the caller's, not the link's). The smallest of the window: the
        least-delayed exchange.
        """
        return min(self._round_trips) if self._round_trips else None

    @property
    def one_way_delay_s(self) -> float | None:
        """Half the round trip (the link taken as symmetric), s; None until measured."""
        rtt = self.round_trip_s
        return None if rtt is None else 0.5 * rtt

    @property
    def mission_up_to_date(self) -> bool:
        """The mission held is the one the autopilot's last ``MISSION_CURRENT`` names.

        False with no mission, while a download is under way or due, or when the
        reported ``mission_id`` (from an autopilot that reports none: the item count)
        differs from the held mission's.
        """
        if self._download is not None or self._download_wanted:
            return False
        return self._held_mission_is_reported()

    def _held_mission_is_reported(self) -> bool:
        """The mission held is the one the last ``MISSION_CURRENT`` names (False if none held).

        By ``mission_id``; from an autopilot that reports none, by the item count
        (``total``, home not counted; no count reported: taken as the same).
        """
        m = self.mission
        if m is None:
            return False
        if self.reported_mission_id:
            return self.reported_mission_id == m.mission_id
        total = self.reported_mission_total
        return not total or total == len(m.items) - 1

    def time_boot_ms(self, now_s: float) -> int:
        return int(max(0.0, now_s - self._start_s) * 1000.0) & 0xFFFFFFFF

    # ------------------------------------------------------------------ main loop
    def update(self, now_s: float) -> list[Event]:
        """Read and handle what arrived, run timers; return the events.

        Bad input never raises here: frames that fail to decode are counted and
        dropped by the codec (``counters``), a message the client cannot use is
        counted and ignored. A UDP transport hands over at most
        ``max_datagrams_per_update`` datagrams per call.
        """
        self._read_since_s, self._last_update_s = self._last_update_s, now_s
        if self.signing is not None:
            elapsed_s = max(0.0, now_s - self._start_s)
            self.signing.advance(self._signing_t0 + int(elapsed_s * TICKS_PER_S))
        t = self.transport
        chunks = t.read()
        sources = getattr(t, "sources", None)
        pin = getattr(t, "pin_peer", None)
        for i, chunk in enumerate(chunks):
            heard = self._autopilot_heartbeats
            for msg in self.codec.decode(chunk, end_of_datagram=t.datagram):
                self._handle(now_s, msg)
            if pin is not None and self._autopilot_heartbeats != heard and sources:
                pin(sources[i])  # replies go where the autopilot speaks from
        c, codec = self.counters, self.codec
        c["bad_crc"], c["truncated"] = codec.bad_crc, codec.truncated
        c["garbage"], c["unknown_id"] = codec.garbage, codec.unknown_frames
        c["rejected_signing"] = codec.rejected_frames
        if hasattr(t, "foreign_datagrams"):
            c["foreign_datagrams"] = t.foreign_datagrams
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
                self._round_trips.clear()  # measured again once it is back
                unpin = getattr(self.transport, "unpin", None)
                if unpin is not None:
                    unpin()  # the autopilot may speak from another address now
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
        if self.connected and now_s >= self._next_timesync_s:
            self._send_timesync(now_s)
        if self._download_wanted and self._download is None and self.connected:
            self._download_wanted = False
            started = self._failed_download_started_s
            self._failed_download_started_s = None
            self._download = _Download(
                started_s=now_s if started is None else started,
                reported_id=self.reported_mission_id or 0,
            )
        if self._download is not None and self.connected:
            self._mission_timer(now_s, self._download)
        self._upload_timer(now_s)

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
            if self.target_system is not None and msg.get_srcSystem() != self.target_system:
                self.counters["other_system"] += 1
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
        wanted = self.params.autopilot_system_id
        if wanted and sysid != wanted:
            self.counters["ignored_other_autopilot"] += 1
            return  # not the autopilot this companion obeys
        if self.target_system is None:
            self.target_system, self.target_component = sysid, compid
            # A companion takes the system id of its autopilot.
            self.codec.mav.srcSystem = sysid
        elif (sysid, compid) != (self.target_system, self.target_component):
            self.counters["ignored_other_autopilot"] += 1
            if sysid != self.target_system:
                self.counters["other_system"] += 1
            return
        self._autopilot_heartbeats += 1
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
        if not (math.isfinite(msg.yaw) and math.isfinite(msg.yawspeed)):
            self.counters["non_finite"] += 1  # dropped: one bad sample must not stop the rover
            return
        self.attitude = AttitudeSample(
            self.autopilot_time(now_s, int(msg.time_boot_ms)),
            float(msg.yaw),
            float(msg.yawspeed),
            int(msg.time_boot_ms),
        )

    def _send_timesync(self, now_s: float) -> None:
        ts1 = int(round(now_s * 1e9))
        # requests unanswered for a window's length are taken as lost
        horizon = now_s - self.params.timesync_period_s * self.params.timesync_window
        for k in [k for k, sent in self._timesync_sent.items() if sent < horizon]:
            del self._timesync_sent[k]
        self._timesync_sent[ts1] = now_s
        self._send(self.codec.mav.timesync_encode(0, ts1))
        self._next_timesync_s = now_s + self.params.timesync_period_s

    def _on_timesync(self, now_s: float, msg: Any) -> None:
        if int(msg.tc1) == 0:
            return  # a request from the autopilot, not a reply to ours
        sent = self._timesync_sent.pop(int(msg.ts1), None)
        if sent is None:
            return  # not ours, or answered already
        arrived_after = self._read_since_s if self._read_since_s is not None else now_s
        self._round_trips.append(max(0.0, min(now_s, arrived_after) - sent))

    def _mission_reply_timeout_s(self) -> float:
        p = self.params
        rtt = self.round_trip_s
        if rtt is None:
            return p.mission_timeout_s
        return 2.0 * rtt + p.mission_timeout_margin_s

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
        # none held (the first download failed): try again; else a new id (or count)
        if not self._held_mission_is_reported():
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
        if key not in self._chunks and len(self._chunks) >= 16:
            del self._chunks[next(iter(self._chunks))]  # bounded: the oldest unfinished text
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
        if now_s - d.last_sent_s < self._mission_reply_timeout_s():
            return
        if d.attempts > self.params.mission_retries:
            step = "MISSION_COUNT" if d.count is None else f"item {len(d.items)}"
            self._download = None
            self.counters["mission_download_failures"] += 1
            # start again from MISSION_REQUEST_LIST: the companion needs the mission
            self._download_wanted = True
            self._failed_download_started_s = d.started_s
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
        seq, want = int(msg.seq), len(d.items)
        if seq < want:
            self.counters["mission_duplicates"] += 1  # already held: ignored
            return
        if seq != want:
            # Out of order (or beyond the count): ignored, and the item wanted asked
            # for again at once, once per update (the retry budget still applies).
            self.counters["mission_out_of_sequence"] += 1
            if now_s > d.last_sent_s:
                self._request_item(want)
                self.counters["mission_retries"] += 1
                d.last_sent_s = now_s
                d.attempts += 1
            return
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
        self.mission = Mission(tuple(d.items), mission_id, now_s, started_s=d.started_s)
        self._download = None
        self._events.append(MissionDownloaded(now_s, self.mission))
        if self.reported_mission_id and self.reported_mission_id != mission_id:
            self._download_wanted = True  # changed during the download: fetch the new one

    # ------------------------------------------------------------------ upload, parameters
    def upload_mission(self, items: list[MissionItem], mission_type: int) -> None:
        """Upload ``items`` as ``mission_type`` (started once connected; a newer call
        replaces an upload in progress). Reported as :class:`MissionUploaded`."""
        self._upload_wanted = (list(items), int(mission_type))
        self._upload = None

    def set_params(self, requests: list[ParamRequest]) -> None:
        """Set parameters (once connected), one :class:`ParamSetDone` each."""
        self._params_wanted.extend(requests)

    def _upload_timer(self, now_s: float) -> None:
        if not self.connected:
            return
        target = (self.target_system, self.target_component)
        p = self.params
        if self._upload_wanted is not None:
            items, mtype = self._upload_wanted
            self._upload_wanted = None
            self._upload = MissionUpload(
                self._send, self.codec.mav, target, items, mtype,
                timeout_s=self._mission_reply_timeout_s(), retries=p.mission_retries,
            )  # fmt: skip
        up = self._upload
        if up is not None:
            up.timer(now_s)
            self._finish_upload(now_s)
        if self._params_wanted:
            if self._params is None:
                self._params = ParamSetter(
                    self._send, self.codec.mav, target,
                    timeout_s=p.command_timeout_s, retries=p.command_retries,
                )  # fmt: skip
            for req in self._params_wanted:
                self._params.add(req)
            self._params_wanted = []
        if self._params is not None:
            self._params.timer(now_s)
            self._param_results(now_s)

    def _finish_upload(self, now_s: float) -> None:
        up = self._upload
        if up is None or up.outcome is None:
            return
        self._upload = None
        ok, reason = up.outcome
        self.counters["uploads_accepted" if ok else "upload_failures"] += 1
        self._events.append(
            MissionUploaded(now_s, up.mission_type, up.count, ok, reason, up.resends)
        )

    def _param_results(self, now_s: float) -> None:
        ps = self._params
        for name, value, ok, reason, prev in ps.results:
            self._events.append(ParamSetDone(now_s, name, value, ok, reason, prev))
        ps.results.clear()

    def _on_mission_request_int(self, now_s: float, msg: Any) -> None:
        if self._upload is not None and self._addressed_to_us(msg):
            self._upload.on_request(now_s, int(msg.seq), int(getattr(msg, "mission_type", 0)))

    _on_mission_request = _on_mission_request_int  # ArduPilot asks with MISSION_REQUEST

    def _on_mission_ack(self, now_s: float, msg: Any) -> None:
        if self._upload is not None and self._addressed_to_us(msg):
            self._upload.on_ack(now_s, int(msg.type), int(getattr(msg, "mission_type", 0)))
            self._finish_upload(now_s)

    def _on_param_value(self, now_s: float, msg: Any) -> None:
        if self._params is None:
            return
        name = decode_param_id(msg.param_id)
        self._params.on_param_value(now_s, name, float(msg.param_value))
        self._param_results(now_s)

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
