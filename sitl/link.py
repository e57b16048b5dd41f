"""Endpoints of the simulated autopilot: a transport, a codec, streams, impairment.

* :class:`ImpairedTransport` wraps any :class:`companion.link.transport.Transport`:
  each chunk written or read is dropped with probability ``loss`` and the
  others are delayed by ``latency_s``, both in simulated time and seeded.
  For datagram transports (UDP, the in-memory pipe) a chunk is one MAVLink
  packet, so the impairment is per packet; on a byte stream (TCP, serial) a
  dropped chunk may cut a frame, which the parser then drops as well.
* :class:`Endpoint` is one named link: its transport (impaired or not), its
  own :class:`~companion.link.codec.Codec` (system 1, component 1: its own
  sequence numbers and parser) and its own telemetry intervals, as each
  ArduPilot serial port has its own stream rates. With signing, the endpoints
  of one simulator share one :class:`~companion.link.signing.Signing` (key,
  timestamp, streams heard) and each signs with its own link id.
"""

from __future__ import annotations

import collections
import random
from collections.abc import Callable

from companion.link.codec import Codec, mavlink
from companion.link.signing import Signing

__all__ = ["ImpairedTransport", "Endpoint", "STREAM_GROUPS", "MESSAGE_IDS"]


class ImpairedTransport:
    """A transport that loses and delays chunks, in simulated time (seeded).

    Parameters
    ----------
    inner
        The real transport.
    loss
        Probability in [0, 1) that a chunk is dropped, each direction.
    latency_s
        Delay of every chunk that is not dropped, each direction, s.
    seed
        Seed of this wrapper's draws (one stream per direction).
    clock
        Returns the simulated time, s.
    """

    def __init__(
        self,
        inner,
        *,
        loss: float,
        latency_s: float,
        seed: int,
        clock: Callable[[], float],
    ):
        self.inner = inner
        self.url = inner.url
        self.datagram = getattr(inner, "datagram", True)
        self.loss = loss
        self.latency_s = latency_s
        self.clock = clock
        self._rng_in = random.Random(seed * 2 + 1)
        self._rng_out = random.Random(seed * 2 + 2)
        self._in: collections.deque[tuple[float, bytes]] = collections.deque()
        self._out: collections.deque[tuple[float, bytes]] = collections.deque()
        self.dropped_in = 0
        self.dropped_out = 0

    @property
    def dropped(self) -> int:
        return self.dropped_in + self.dropped_out

    def read(self) -> list[bytes]:
        t = self.clock()
        ready: list[bytes] = []
        for chunk in self.inner.read():
            if self.loss > 0.0 and self._rng_in.random() < self.loss:
                self.dropped_in += 1
                continue
            if self.latency_s > 0.0:
                self._in.append((t + self.latency_s, chunk))
            else:
                ready.append(chunk)
        while self._in and self._in[0][0] <= t + 1e-9:
            ready.append(self._in.popleft()[1])
        return ready

    def write(self, data: bytes) -> None:
        if self.loss > 0.0 and self._rng_out.random() < self.loss:
            self.dropped_out += 1
            return
        if self.latency_s > 0.0:
            self._out.append((self.clock() + self.latency_s, bytes(data)))
        else:
            self.inner.write(data)

    def flush(self) -> None:
        """Deliver delayed outgoing chunks whose time has come."""
        t = self.clock()
        while self._out and self._out[0][0] <= t + 1e-9:
            self.inner.write(self._out.popleft()[1])

    def fileno(self) -> int:
        return self.inner.fileno()

    def close(self) -> None:
        self.inner.close()


def _msg_id(name: str) -> int:
    return getattr(mavlink, f"MAVLINK_MSG_ID_{name}")


#: Messages the simulator can send (by name), with their ids.
MESSAGE_IDS: dict[str, int] = {
    name: _msg_id(name)
    for name in (
        "HEARTBEAT",
        "SYS_STATUS",
        "MISSION_CURRENT",
        "GPS_RAW_INT",
        "GLOBAL_POSITION_INT",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "VFR_HUD",
        "EKF_STATUS_REPORT",
        "HOME_POSITION",
        "OBSTACLE_DISTANCE",
        "GPS_GLOBAL_ORIGIN",
        "AUTOPILOT_VERSION",
        "SYSTEM_TIME",
    )
}

#: REQUEST_DATA_STREAM groups, as ArduPilot maps them (MAV_DATA_STREAM id -> messages).
STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "MISSION_CURRENT", "GPS_RAW_INT"),
    mavlink.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mavlink.MAV_DATA_STREAM_EXTRA3: ("EKF_STATUS_REPORT", "SYSTEM_TIME"),
}


class Endpoint:
    """One named link of the autopilot.

    Attributes
    ----------
    intervals_s : dict[str, float]
        Interval of each streamed message (0: not streamed), s.
    next_due_s : dict[str, float]
        Simulated time each streamed message is next due, s.
    """

    def __init__(
        self,
        name: str,
        transport,
        default_rates_hz: dict[str, float],
        *,
        signing: Signing | None = None,
        link_id: int = 0,
    ):
        self.name = name
        self.transport = transport
        self.codec = Codec(1, 1, keep_unknown=True, signing=signing, link_id=link_id)
        self.datagram = bool(getattr(transport, "datagram", True))
        self.defaults_s = {k: (1.0 / v if v > 0 else 0.0) for k, v in default_rates_hz.items()}
        self.intervals_s: dict[str, float] = dict(self.defaults_s)
        self.next_due_s: dict[str, float] = {k: 0.0 for k in self.intervals_s}
        self.packets_in = 0
        self.packets_out = 0
        #: a link outage (``SimOptions.link_outages_s``): nothing is read or sent
        self.muted = False
        self.packets_muted = 0  # frames not sent or not heard because of an outage
        #: frames the endpoint did not hear are counted by a parser of their own
        #: (a fresh one each outage), which never touches ``codec``'s state
        self._muted_codec: Codec | None = None

    def set_interval(self, name: str, interval_s: float, t_s: float) -> None:
        """Stream ``name`` every ``interval_s`` (0 stops it), from ``t_s`` on."""
        self.intervals_s[name] = max(0.0, interval_s)
        self.next_due_s[name] = t_s

    def reset_interval(self, name: str, t_s: float) -> None:
        self.set_interval(name, self.defaults_s.get(name, 0.0), t_s)

    def send(self, msg) -> None:
        if self.muted:
            self.packets_muted += 1
            return
        self.transport.write(self.codec.encode(msg))
        self.packets_out += 1

    def send_raw(self, data: bytes) -> None:
        if self.muted:
            self.packets_muted += 1
            return
        self.transport.write(bytes(data))
        self.packets_out += 1

    def receive(self) -> list:
        out = []
        if not self.muted:
            self._muted_codec = None  # the outage is over: its partial frame is lost too
        for chunk in self.transport.read():
            if self.muted:  # lost on the way: never decoded, never answered
                self._count_muted(chunk)
                continue
            out.extend(self.codec.decode(chunk, end_of_datagram=self.datagram))
        self.packets_in += len(out)
        return out

    def _count_muted(self, chunk: bytes) -> None:
        """Count the frames in a chunk lost to an outage (a stream chunk may hold several)."""
        if self._muted_codec is None:
            self._muted_codec = Codec(1, 1, keep_unknown=True)
        self.packets_muted += len(self._muted_codec.decode(chunk, end_of_datagram=self.datagram))

    @property
    def dropped(self) -> int:
        return getattr(self.transport, "dropped", 0)

    def flush(self) -> None:
        f = getattr(self.transport, "flush", None)
        if f is not None:
            f()

    def close(self) -> None:
        self.transport.close()
