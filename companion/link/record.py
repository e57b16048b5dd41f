"""Telemetry logs (``.tlog``): a recording transport, a replay transport, and the file format.

A ``.tlog`` is what MAVProxy writes with ``--logfile`` and what MAVExplorer and
pymavlink's ``mavlogdump.py`` read (:class:`pymavlink.mavutil.mavlogfile`): a
sequence of records, each an 8-byte big-endian unsigned count of microseconds
since the Unix epoch followed by one raw MAVLink frame (v1 or v2, signature
included). Nothing else: no header, no direction flag. As in MAVProxy's logs,
both directions are mixed and told apart by the frame's source ids: what the
companion sent carries its component id (191, ``MAV_COMP_ID_ONBOARD_COMPUTER``),
everything else is inbound.

:class:`RecordingTransport` wraps any :class:`~companion.link.transport.Transport`
and writes every frame read from it and written to it, a datagram that holds
several frames as several records. Its clock is set from outside
(:attr:`RecordingTransport.now_s`, by :class:`companion.records.Recorder` at the
start of each control step), so every frame a control step reads or writes is
stamped with that step's instant: a replay that steps at the recorded instants
hands the companion exactly the frames it had then. :class:`TimeBase` maps that
clock (``time.monotonic()`` in ``companion run``, the simulated clock in
``companion simulate``) to epoch microseconds.

:class:`ReplayTransport` is the other side: it yields the inbound frames of a log
once the replay's clock has reached their time, and keeps what is written to it.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path

from companion.link.codec import Codec, frame_length
from companion.link.transport import Transport

__all__ = [
    "LOCKSTEP_EPOCH_US",
    "TimeBase",
    "TlogRecord",
    "TlogWriter",
    "read_tlog",
    "frame_source",
    "RecordingTransport",
    "ReplayTransport",
    "iter_frames",
]

#: Where simulated t = 0 s lies on the epoch in a lockstep record: 2000-01-01T00:00:00Z.
#: A fixed origin keeps a lockstep record the same, byte for byte, for the same seed.
LOCKSTEP_EPOCH_US = 946_684_800_000_000

_STAMP = struct.Struct(">Q")


@dataclasses.dataclass(frozen=True)
class TimeBase:
    """The map from a caller's clock (s) to epoch microseconds.

    ``us(t_s) = origin_us + round((t_s - origin_s) * 1e6)``: integer arithmetic
    after one rounding, so the recorder and a replay given the same ``t_s`` get
    the same microsecond.

    Attributes
    ----------
    origin_us : int
        Epoch microseconds of the instant ``origin_s``.
    origin_s : float
        That instant on the caller's clock, s.
    """

    origin_us: int
    origin_s: float = 0.0

    def us(self, t_s: float) -> int:
        return self.origin_us + round((t_s - self.origin_s) * 1e6)

    def seconds(self, t_us: int) -> float:
        """The caller's clock at epoch microsecond ``t_us``, s."""
        return self.origin_s + (t_us - self.origin_us) / 1e6

    @classmethod
    def lockstep(cls) -> TimeBase:
        """Simulated seconds from :data:`LOCKSTEP_EPOCH_US`."""
        return cls(LOCKSTEP_EPOCH_US, 0.0)

    def as_dict(self) -> dict:
        return {"origin_us": self.origin_us, "origin_s": self.origin_s}


@dataclasses.dataclass(frozen=True)
class TlogRecord:
    """One record: epoch microseconds and one raw frame."""

    t_us: int
    frame: bytes

    @property
    def source(self) -> tuple[int, int]:
        return frame_source(self.frame)


def frame_source(frame: bytes) -> tuple[int, int]:
    """(system id, component id) from a frame's header (v2 or v1)."""
    if frame[0] == 0xFD:
        return frame[5], frame[6]
    return frame[3], frame[4]


def _split(data: bytes) -> list[bytes] | None:
    """The frames ``data`` is made of, by their headers; None unless it is whole frames."""
    out = []
    pos, n = 0, len(data)
    while pos < n:
        length = frame_length(data, pos)
        if length == 0 or pos + length > n:
            return None
        out.append(bytes(data[pos : pos + length]))
        pos += length
    return out


class TlogWriter:
    """Appends records to a ``.tlog`` through pymavlink's :class:`mavutil.mavlogfile`.

    Parameters
    ----------
    path
        The file (created, or truncated).
    flush_every
        Records between flushes (a crash loses at most these).
    """

    def __init__(self, path: str | Path, *, flush_every: int = 200):
        from pymavlink import mavutil  # the format's own writer

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.path = Path(path)
        self._log = mavutil.mavlogfile(str(path), write=True)
        self._flush_every = flush_every
        self._pending = 0
        self.records = 0
        self.bytes = 0

    def write(self, t_us: int, frame: bytes) -> None:
        buf = _STAMP.pack(t_us) + frame
        self._log.write(buf)
        self.records += 1
        self.bytes += len(buf)
        self._pending += 1
        if self._pending >= self._flush_every:
            self._log.f.flush()
            self._pending = 0

    def close(self) -> None:
        if not self._log.f.closed:
            self._log.f.flush()
            self._log.close()


def read_tlog(path: str | Path) -> list[TlogRecord]:
    """Every record of a ``.tlog``, in file order.

    A record whose frame is cut short by the end of the file (a log written by a
    process that was killed) is dropped; bytes that are not a frame marker after
    a timestamp end the read (the rest of the file cannot be framed reliably).
    """
    data = Path(path).read_bytes()
    out: list[TlogRecord] = []
    pos, n = 0, len(data)
    while pos + 9 <= n:
        (t_us,) = _STAMP.unpack_from(data, pos)
        length = frame_length(data, pos + 8)
        if length == 0 or pos + 8 + length > n:
            break
        out.append(TlogRecord(t_us, bytes(data[pos + 8 : pos + 8 + length])))
        pos += 8 + length
    return out


class RecordingTransport:
    """A transport that writes every frame read and written to a :class:`TlogWriter`.

    A datagram (UDP, pipe) that is whole frames back to back is split by the
    frames' headers (no CRC check: a frame the link drops for a bad CRC is still
    logged, as it arrived); any other chunk (a stream's, or one with bytes that
    are not frames) goes through a :class:`~companion.link.codec.Codec` of its
    own, which keeps only the good frames (and those of unknown ids). Writes are
    split by their headers (the link writes whole frames). Every record is
    stamped with :attr:`now_s` mapped by ``timebase``.

    Parameters
    ----------
    inner
        The transport to record.
    writer
        Where the records go.
    timebase
        Maps :attr:`now_s` to epoch microseconds.
    """

    def __init__(self, inner: Transport, writer: TlogWriter, timebase: TimeBase):
        self.inner = inner
        self.writer = writer
        self.timebase = timebase
        self.url = getattr(inner, "url", "")
        self.datagram = inner.datagram
        #: the instant stamped on what is read and written now (the control step's), s
        self.now_s = timebase.origin_s
        self._codec = Codec(0, 0, keep_unknown=True)

    def read(self) -> list[bytes]:
        chunks = self.inner.read()
        if chunks:
            self._log_read(chunks)
        return chunks

    def _log_read(self, chunks: list[bytes]) -> None:
        t_us = self.timebase.us(self.now_s)
        for chunk in chunks:
            frames = _split(chunk) if self.datagram else None
            if frames is None:  # not whole frames (a stream, garbage): parse it
                frames = [
                    bytes(m.get_msgbuf())
                    for m in self._codec.decode(chunk, end_of_datagram=self.datagram)
                ]
            for frame in frames:
                self.writer.write(t_us, frame)

    def write(self, data: bytes) -> None:
        self.inner.write(data)
        self._log_write(data)

    def _log_write(self, data: bytes) -> None:
        t_us = self.timebase.us(self.now_s)
        for frame in _split(data) or ():  # the link writes whole frames; else nothing is logged
            self.writer.write(t_us, frame)

    def fileno(self) -> int:
        return self.inner.fileno()

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name):  # local_port, counters ... of the wrapped transport
        return getattr(self.inner, name)


class ReplayTransport:
    """Yields recorded inbound frames once the clock has reached their time.

    The replay driver sets :attr:`now_us` before each control step; :meth:`read`
    returns, one chunk per frame, every frame not yet delivered whose time is at or
    before it. What the companion writes is kept in :attr:`written` as
    ``(now_us, bytes)``.
    """

    datagram = True

    def __init__(self, inbound: Iterable[TlogRecord]):
        self.url = "replay:"
        self._records = sorted(inbound, key=lambda r: r.t_us)  # stable: file order kept
        self._next = 0
        self.now_us = -(2**63)
        self.written: list[tuple[int, bytes]] = []

    @property
    def remaining(self) -> int:
        return len(self._records) - self._next

    def read(self) -> list[bytes]:
        recs, i, n = self._records, self._next, len(self._records)
        j = i
        while j < n and recs[j].t_us <= self.now_us:
            j += 1
        self._next = j
        return [r.frame for r in recs[i:j]]

    def write(self, data: bytes) -> None:
        self.written.append((self.now_us, bytes(data)))

    def fileno(self) -> int:
        return -1

    def close(self) -> None:
        pass


def iter_frames(records: Iterable[TlogRecord]) -> Iterator[tuple[int, object]]:
    """``(t_us, message)`` for every record that decodes (each record a whole datagram)."""
    codec = Codec(0, 0)
    for r in records:
        for msg in codec.decode(r.frame, end_of_datagram=True):
            yield r.t_us, msg
