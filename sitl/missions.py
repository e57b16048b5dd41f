"""Mission storage and the MAVLink mission protocol, as ArduPilot Rover does them.

Storage (:func:`store_item`) keeps what ArduPilot's ``AP_Mission`` keeps:

* ``NAV_WAYPOINT`` keeps only param1 (the delay, whole seconds); param2..4
  come back as 0; ``DO_SEND_SCRIPT_MESSAGE`` keeps param1 (as an integer id)
  and param2..4; ``DO_CHANGE_SPEED`` keeps param1 (an integer) .. param3;
  the other supported commands keep what ArduPilot keeps of them;
* a command that stores a location keeps lat/lon as degrees x 1e7 and the
  altitude in whole centimetres; frames ``GLOBAL``/``GLOBAL_INT``/``MISSION``
  come back as ``GLOBAL``, ``*_RELATIVE_ALT*`` as ``GLOBAL_RELATIVE_ALT``,
  ``*_TERRAIN_ALT*`` as ``GLOBAL_TERRAIN_ALT``; other frames are refused
  (``MAV_MISSION_UNSUPPORTED_FRAME``);
* a command without a location comes back with frame 0 and x = y = z = 0;
  ``current`` always comes back 0 and ``autocontinue`` 1;
* refusals: an unknown command ``MAV_MISSION_UNSUPPORTED``; a NaN or infinite
  param ``MAV_MISSION_INVALID_PARAM1..4`` (NaN allowed in param4 of
  NAV_WAYPOINT and DO_CHANGE_SPEED); a latitude beyond +-90 deg
  ``MAV_MISSION_INVALID_PARAM5_X``; a longitude beyond +-180 deg
  ``..._PARAM6_Y``; a NaN or absurd altitude ``..._PARAM7``.

Seq 0 of the mission is home: whatever is uploaded there is stored, and a
download returns the current home instead (frame ``GLOBAL``, absolute
altitude). Fence (``MAV_MISSION_TYPE_FENCE``) and rally points are stored
too, without a home item.

Protocol (:class:`MissionProtocol`, one per mission type), as in ArduPilot's
``MissionItemProtocol``: an upload (``MISSION_COUNT``) is driven by the
vehicle, which asks for each item with ``MISSION_REQUEST`` (id 40, like
ArduPilot; answering with ``MISSION_ITEM_INT`` or ``MISSION_ITEM`` both work),
re-asks after ``mission_resend_s`` without an answer and gives up with
``MAV_MISSION_OPERATION_CANCELLED`` after ``mission_timeout_s`` without an
item. Items out of order get ``MAV_MISSION_INVALID_SEQUENCE``; more items than
storage ``MAV_MISSION_NO_SPACE``; a second uploader ``MAV_MISSION_DENIED``; a
``DO_JUMP`` to item 0 or beyond the mission ``MAV_MISSION_ERROR``. STATUSTEXTs
"Flight plan received" and "Mission upload timeout" as on ArduPilot.
Mission uploads write into storage as they go (not atomic, as on
ArduPilot); fence and rally uploads replace the stored list when complete.
A download is stateless: each request is answered from storage (a request
beyond the end gets ``MISSION_COUNT`` then ``MAV_MISSION_ERROR``), in the type
of the request (``MISSION_REQUEST_INT`` -> ``MISSION_ITEM_INT``,
``MISSION_REQUEST`` -> ``MISSION_ITEM``); the final ``MISSION_ACK`` is not
awaited.

Two tolerances ArduPilot lacks, both harmless to a spec-following client
and both useful on a lossy link: a repeat of the item just accepted is
ignored and the next one re-requested at once (ArduPilot answers
``INVALID_SEQUENCE``), and a repeat of an upload's last item after it
completed is answered with the same ``MISSION_ACK`` (ArduPilot ignores it).
"""

from __future__ import annotations

import dataclasses
import math
import struct
import zlib
from collections.abc import Callable

from companion.link.codec import mavlink
from companion.mission.items import MissionItem

__all__ = [
    "store_item",
    "item_from_message",
    "MissionStore",
    "MissionProtocol",
    "mission_result_name",
]

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY

_LOCATION_ALT_MAX_M = 83000.0


def mission_result_name(code: int) -> str:
    """``MAV_MISSION_ACCEPTED`` etc. for a result code."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else str(code)


def _u16(v: float) -> float:
    return float(min(max(int(v), 0), 65535))


def _u8(v: float) -> float:
    return float(min(max(int(v), 0), 255))


def _i16(v: float) -> float:
    return float(min(max(int(v), -32768), 32767))


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _sign1(v: float) -> float:
    return -1.0 if v < 0 else 1.0


def _flag(v: float) -> float:
    return 1.0 if v > 0 else 0.0


def _radius_signed(v: float) -> float:
    r = min(int(abs(v)), 65535)
    return float(-r if v < 0 else r)


C = mavlink
# command -> (stores a location, converters of param1..4 (None: dropped, comes back 0))
_MISSION_COMMANDS: dict[int, tuple[bool, tuple]] = {
    C.MAV_CMD_NAV_WAYPOINT: (True, (_u16, None, None, None)),
    C.MAV_CMD_NAV_LOITER_UNLIM: (True, (None, None, _radius_signed, None)),
    C.MAV_CMD_NAV_LOITER_TIME: (True, (_u16, None, _sign1, _flag)),
    C.MAV_CMD_NAV_RETURN_TO_LAUNCH: (False, (None, None, None, None)),
    C.MAV_CMD_NAV_SPLINE_WAYPOINT: (True, (_u16, None, None, None)),
    C.MAV_CMD_NAV_GUIDED_ENABLE: (True, (_u16, None, None, None)),
    C.MAV_CMD_NAV_DELAY: (False, (_f32, _f32, _f32, _f32)),
    C.MAV_CMD_CONDITION_DELAY: (False, (_f32, None, None, None)),
    C.MAV_CMD_CONDITION_DISTANCE: (False, (_f32, None, None, None)),
    C.MAV_CMD_CONDITION_YAW: (False, (_f32, _f32, _f32, _f32)),
    C.MAV_CMD_DO_SET_MODE: (False, (_u16, None, None, None)),
    C.MAV_CMD_DO_JUMP: (False, (_u16, _i16, None, None)),
    C.MAV_CMD_DO_CHANGE_SPEED: (False, (_u8, _f32, _f32, None)),
    C.MAV_CMD_DO_SET_HOME: (True, (_u16, None, None, None)),
    C.MAV_CMD_DO_SET_RELAY: (False, (_u8, _u8, None, None)),
    C.MAV_CMD_DO_SET_SERVO: (False, (_u8, _u16, None, None)),
    C.MAV_CMD_DO_SET_ROI: (True, (_u16, None, None, None)),
    C.MAV_CMD_DO_SET_REVERSE: (False, (_u16, None, None, None)),
    C.MAV_CMD_DO_SEND_SCRIPT_MESSAGE: (False, (_u16, _f32, _f32, _f32)),
}
_FENCE_COMMANDS: dict[int, tuple[bool, tuple]] = {
    C.MAV_CMD_NAV_FENCE_RETURN_POINT: (True, (None, None, None, None)),
    C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: (True, (_u8, None, None, None)),
    C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: (True, (_u8, None, None, None)),
    C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: (True, (_f32, None, None, None)),
    C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: (True, (_f32, None, None, None)),
}
_RALLY_COMMANDS: dict[int, tuple[bool, tuple]] = {
    C.MAV_CMD_NAV_RALLY_POINT: (True, (None, None, None, None)),
}
_COMMANDS = {MISSION: _MISSION_COMMANDS, FENCE: _FENCE_COMMANDS, RALLY: _RALLY_COMMANDS}
_NAN_OK_PARAM4 = {C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_DO_CHANGE_SPEED}
_FRAME_STORED = {
    C.MAV_FRAME_MISSION: C.MAV_FRAME_GLOBAL,
    C.MAV_FRAME_GLOBAL: C.MAV_FRAME_GLOBAL,
    C.MAV_FRAME_GLOBAL_INT: C.MAV_FRAME_GLOBAL,
    C.MAV_FRAME_GLOBAL_RELATIVE_ALT: C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: C.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    C.MAV_FRAME_GLOBAL_TERRAIN_ALT: C.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: C.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}
_INVALID_PARAM = (
    C.MAV_MISSION_INVALID_PARAM1,
    C.MAV_MISSION_INVALID_PARAM2,
    C.MAV_MISSION_INVALID_PARAM3,
    C.MAV_MISSION_INVALID_PARAM4,
)


@dataclasses.dataclass(frozen=True)
class WireItem:
    """A received item, as ArduPilot sees it: lat/lon as integers (deg x 1e7)."""

    seq: int
    command: int
    frame: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float
    mission_type: int


def item_from_message(msg) -> tuple[WireItem | None, int]:
    """A :class:`WireItem` from ``MISSION_ITEM_INT`` or ``MISSION_ITEM``.

    ``MISSION_ITEM`` carries degrees as floats; they are checked and scaled by
    1e7 as ArduPilot does. Returns (item, MAV_MISSION_ACCEPTED) or (None, code).
    """
    params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
    mtype = int(getattr(msg, "mission_type", 0))
    if msg.get_type() == "MISSION_ITEM":
        x, y = float(msg.x), float(msg.y)
        if not (math.isfinite(x) and -90.0 <= x <= 90.0):
            return None, C.MAV_MISSION_INVALID_PARAM5_X
        if not (math.isfinite(y) and -180.0 <= y <= 180.0):
            return None, C.MAV_MISSION_INVALID_PARAM6_Y
        xi, yi = int(x * 1e7), int(y * 1e7)
    else:
        xi, yi = int(msg.x), int(msg.y)
    item = WireItem(
        seq=int(msg.seq),
        command=int(msg.command),
        frame=int(msg.frame),
        params=params,
        x=xi,
        y=yi,
        z=float(msg.z),
        mission_type=mtype,
    )
    return item, C.MAV_MISSION_ACCEPTED


def store_item(item: WireItem, mission_type: int = MISSION) -> tuple[MissionItem | None, int]:
    """What storage keeps of ``item``: (stored item, MAV_MISSION_ACCEPTED) or (None, code).

    The stored item is what a download returns (see the module docstring).
    """
    table = _COMMANDS.get(mission_type)
    if table is None:
        return None, C.MAV_MISSION_UNSUPPORTED
    for i, p in enumerate(item.params):
        if math.isinf(p) or (math.isnan(p) and not (i == 3 and item.command in _NAN_OK_PARAM4)):
            return None, _INVALID_PARAM[i]
    spec = table.get(item.command)
    if spec is None:
        return None, C.MAV_MISSION_UNSUPPORTED
    has_loc, convs = spec
    kept = [0.0 if conv is None else conv(p) for conv, p in zip(convs, item.params, strict=True)]
    frame = 0
    lat = lon = 0.0
    z = 0.0
    if has_loc:
        if not -900_000_000 <= item.x <= 900_000_000:
            return None, C.MAV_MISSION_INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return None, C.MAV_MISSION_INVALID_PARAM6_Y
        if math.isnan(item.z) or abs(item.z) >= _LOCATION_ALT_MAX_M:
            return None, C.MAV_MISSION_INVALID_PARAM7
        stored = _FRAME_STORED.get(item.frame)
        if stored is None:
            return None, C.MAV_MISSION_UNSUPPORTED_FRAME
        frame = stored
        lat, lon = item.x * 1e-7, item.y * 1e-7
        z = int(item.z * 100.0) / 100.0  # whole centimetres, truncated like ArduPilot
        if mission_type == FENCE:
            z = 0.0
            frame = C.MAV_FRAME_GLOBAL
    out = MissionItem(
        seq=item.seq,
        command=item.command,
        frame=frame,
        current=0,
        autocontinue=1,
        param1=kept[0],
        param2=kept[1],
        param3=kept[2],
        param4=kept[3],
        x_lat_deg=lat,
        y_lon_deg=lon,
        z_alt_m=z,
        mission_type=mission_type,
    )
    return out, C.MAV_MISSION_ACCEPTED


def _item_key(it: MissionItem) -> bytes:
    f = it.to_int_fields()
    return struct.pack(
        "<HHBffffiif",
        f["seq"],
        f["command"],
        f["frame"],
        f["param1"],
        f["param2"],
        f["param3"],
        f["param4"],
        f["x"],
        f["y"],
        f["z"],
    )


class MissionStore:
    """Stored items of one mission type, and the id that changes with them.

    For the mission (type 0), seq 0 is home: :meth:`get` returns
    ``home_item()`` for it.
    """

    def __init__(self, mission_type: int, capacity: int, home_item: Callable[[], MissionItem]):
        self.mission_type = mission_type
        self.capacity = capacity
        self._home_item = home_item
        self.items: list[MissionItem] = []
        self.plan_id = 0

    @property
    def count(self) -> int:
        return len(self.items)

    def get(self, seq: int) -> MissionItem:
        if self.mission_type == MISSION and seq == 0:
            return dataclasses.replace(self._home_item(), seq=0)
        return self.items[seq]

    def all_items(self) -> list[MissionItem]:
        """Every stored item as a download returns it (home at seq 0 for the mission)."""
        return [self.get(i) for i in range(self.count)]

    def _changed(self) -> None:
        n = len(self.items)
        if n == 0 or (self.mission_type == MISSION and n == 1):
            self.plan_id = 0
            return
        start = 1 if self.mission_type == MISSION else 0
        crc = zlib.crc32(struct.pack("<HB", n, self.mission_type))
        for it in self.items[start:]:
            crc = zlib.crc32(_item_key(it), crc)
        self.plan_id = crc or 1

    def truncate(self, n: int) -> None:
        if len(self.items) > n:
            del self.items[n:]
            self._changed()

    def put(self, item: MissionItem) -> int:
        """Replace (seq < count) or append (seq == count); returns a MAV_MISSION_RESULT."""
        if item.seq < len(self.items):
            self.items[item.seq] = item
        elif item.seq == len(self.items):
            if len(self.items) >= self.capacity:
                return C.MAV_MISSION_NO_SPACE
            self.items.append(item)
        else:
            return C.MAV_MISSION_ERROR
        self._changed()
        return C.MAV_MISSION_ACCEPTED

    def replace_all(self, items: list[MissionItem]) -> None:
        self.items = [dataclasses.replace(it, seq=i) for i, it in enumerate(items)]
        self._changed()

    def clear(self) -> None:
        self.items = []
        self._changed()


@dataclasses.dataclass
class _Upload:
    endpoint: str
    sysid: int
    compid: int
    request_i: int
    request_last: int
    t_last_receive_s: float
    t_last_request_s: float
    buffer: list[MissionItem] | None  # fence/rally: committed when complete


@dataclasses.dataclass
class _Completed:
    endpoint: str
    sysid: int
    compid: int
    last_seq: int
    plan_id: int


# send(endpoint, message) ; note(text, severity)
Sender = Callable[[str, object], None]


class MissionProtocol:
    """The mission protocol for one mission type (see the module docstring).

    Parameters
    ----------
    store
        Where the items live.
    send
        ``send(endpoint_name, message)`` queues a message on one endpoint.
    statustext
        ``statustext(text, severity)`` broadcasts a STATUSTEXT.
    resend_s, timeout_s
        Upload re-request interval and give-up time, s (simulated).
    can_clear
        Returns False while the mission is running (AUTO): clearing is refused.
    on_change
        Called after the stored items changed (upload complete, clear).
    """

    def __init__(
        self,
        store: MissionStore,
        *,
        mav: mavlink.MAVLink,
        send: Sender,
        statustext: Callable[[str, int], None],
        resend_s: float,
        timeout_s: float,
        can_clear: Callable[[], bool] = lambda: True,
        on_change: Callable[[int], None] = lambda mission_type: None,
    ):
        self.store = store
        self.mission_type = store.mission_type
        self.mav = mav
        self.send = send
        self.statustext = statustext
        self.resend_s = resend_s
        self.timeout_s = timeout_s
        self.can_clear = can_clear
        self.on_change = on_change
        self.upload: _Upload | None = None
        self.completed: _Completed | None = None
        self.uploads_accepted = 0
        self.uploads_failed = 0

    @property
    def receiving(self) -> bool:
        return self.upload is not None

    # -- replies -----------------------------------------------------------------
    def _ack(self, ep: str, sysid: int, compid: int, result: int) -> None:
        msg = mavlink.MAVLink_mission_ack_message(
            sysid, compid, result, self.mission_type, opaque_id=self.store.plan_id
        )
        self.send(ep, msg)

    def _request(self, t_s: float) -> None:
        up = self.upload
        if up is None:
            return
        up.t_last_request_s = t_s
        self.send(
            up.endpoint,
            self.mav.mission_request_encode(up.sysid, up.compid, up.request_i, self.mission_type),
        )

    # -- handlers ----------------------------------------------------------------
    def handle_count(self, ep: str, sysid: int, compid: int, count: int, t_s: float) -> None:
        up = self.upload
        if up is not None and (up.sysid, up.compid) != (sysid, compid):
            self._ack(ep, sysid, compid, C.MAV_MISSION_DENIED)
            return
        self.upload = None
        if count > self.store.capacity:
            self._ack(ep, sysid, compid, C.MAV_MISSION_NO_SPACE)
            self.statustext(f"Only {self.store.capacity} items are supported", 4)
            return
        self.completed = None
        atomic = self.mission_type != MISSION
        if not atomic:
            self.store.truncate(count)
        if count == 0:
            if atomic:
                self.store.clear()
            self._finish(ep, sysid, compid, -1)
            return
        self.upload = _Upload(
            endpoint=ep,
            sysid=sysid,
            compid=compid,
            request_i=0,
            request_last=count - 1,
            t_last_receive_s=t_s,
            t_last_request_s=t_s,
            buffer=[] if atomic else None,
        )
        self._request(t_s)

    def _finish(self, ep: str, sysid: int, compid: int, last_seq: int) -> None:
        up = self.upload
        if up is not None and up.buffer is not None:
            self.store.replace_all(up.buffer)
        self.upload = None
        self.uploads_accepted += 1
        self.completed = _Completed(ep, sysid, compid, last_seq, self.store.plan_id)
        if self.mission_type == MISSION:
            self.statustext("Flight plan received", 6)
        self._ack(ep, sysid, compid, C.MAV_MISSION_ACCEPTED)
        self.on_change(self.mission_type)

    def _abort(self, ep: str, sysid: int, compid: int, result: int) -> None:
        self._ack(ep, sysid, compid, result)
        self.upload = None
        self.uploads_failed += 1
        self.on_change(self.mission_type)

    def handle_item(self, ep: str, sysid: int, compid: int, msg, t_s: float) -> None:
        up = self.upload
        seq = int(msg.seq)
        if up is None:
            done = self.completed
            if done is not None and (done.endpoint, done.sysid, done.compid, done.last_seq) == (
                ep,
                sysid,
                compid,
                seq,
            ):
                self._ack(ep, sysid, compid, C.MAV_MISSION_ACCEPTED)
            return
        if (sysid, compid) != (up.sysid, up.compid):
            self._ack(ep, sysid, compid, C.MAV_MISSION_DENIED)
            return
        if seq != up.request_i:
            if seq == up.request_i - 1:
                self._request(t_s)  # a repeat of the item just stored
            else:
                self._ack(ep, sysid, compid, C.MAV_MISSION_INVALID_SEQUENCE)
            return
        wire, result = item_from_message(msg)
        stored = None
        if wire is not None:
            stored, result = store_item(wire, self.mission_type)
        if stored is None:
            self._abort(ep, sysid, compid, result)
            return
        if stored.command == C.MAV_CMD_DO_JUMP:  # ArduPilot's sanity check of the target
            target = int(stored.param1)
            if target == 0 or (target >= self.store.count and target > up.request_last):
                self._abort(ep, sysid, compid, C.MAV_MISSION_ERROR)
                return
        if up.buffer is not None:
            up.buffer.append(stored)
        else:
            result = self.store.put(stored)
            if result != C.MAV_MISSION_ACCEPTED:
                self._abort(ep, sysid, compid, result)
                return
        up.t_last_receive_s = t_s
        up.request_i += 1
        if up.request_i > up.request_last:
            self._finish(ep, sysid, compid, seq)
            return
        self._request(t_s)

    def handle_request_list(self, ep: str, sysid: int, compid: int) -> None:
        if self.receiving:
            self._ack(ep, sysid, compid, C.MAV_MISSION_DENIED)
            return
        msg = mavlink.MAVLink_mission_count_message(
            sysid, compid, self.store.count, self.mission_type, opaque_id=self.store.plan_id
        )
        self.send(ep, msg)

    def handle_request(self, ep: str, sysid: int, compid: int, seq: int, want_int: bool) -> None:
        if self.receiving:
            self._ack(ep, sysid, compid, C.MAV_MISSION_DENIED)
            return
        home_ok = self.mission_type == MISSION and seq == 0  # home can always be read
        if not home_ok and not 0 <= seq < self.store.count:
            if self.mission_type == MISSION:  # tell the ground station the real size first
                msg = mavlink.MAVLink_mission_count_message(
                    sysid, compid, self.store.count, self.mission_type, opaque_id=self.store.plan_id
                )
                self.send(ep, msg)
            self._ack(ep, sysid, compid, C.MAV_MISSION_ERROR)
            return
        it = self.store.get(seq)
        f = it.to_int_fields()
        if want_int:
            msg = self.mav.mission_item_int_encode(sysid, compid, **f)
        else:
            x = f["x"] * 1e-7 if it.is_global else float(f["x"])
            y = f["y"] * 1e-7 if it.is_global else float(f["y"])
            f.update(x=x, y=y)
            msg = self.mav.mission_item_encode(sysid, compid, **f)
        self.send(ep, msg)

    def handle_clear(self, ep: str, sysid: int, compid: int) -> None:
        if self.receiving or not self.can_clear():
            self._ack(ep, sysid, compid, C.MAV_MISSION_ERROR)
            return
        self.store.clear()
        self.completed = None
        self._ack(ep, sysid, compid, C.MAV_MISSION_ACCEPTED)
        self.on_change(self.mission_type)

    def update(self, t_s: float) -> None:
        up = self.upload
        if up is None:
            return
        if t_s - up.t_last_receive_s > self.timeout_s:
            if self.mission_type == MISSION:
                self.statustext("Mission upload timeout", 4)
            self._abort(up.endpoint, up.sysid, up.compid, C.MAV_MISSION_OPERATION_CANCELLED)
            return
        if t_s - up.t_last_request_s > self.resend_s:
            self._request(t_s)
