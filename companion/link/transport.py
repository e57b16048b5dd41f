"""Byte transports for MAVLink: UDP, TCP, serial, and an in-memory pipe.

A transport moves opaque chunks of bytes; it knows nothing of MAVLink (that is
:mod:`companion.link.codec`). Every transport is non-blocking: :meth:`read`
returns the chunks that have arrived (possibly none) and :meth:`write` never
waits. :func:`wait_readable` blocks on several socket transports at once for
wall-clock loops; lockstep loops never block.

URLs follow pymavlink's conventions:

``udpin:HOST:PORT``
    Listen; replies go to the last peer heard from. Nothing can be sent
    until a peer has sent something (writes before that are dropped).
``udpout:HOST:PORT`` (also ``udp:``)
    Send to HOST:PORT from an ephemeral port; receive the replies.
``tcp:HOST:PORT``
    Connect to a TCP server (reconnects after a loss).
``tcpin:HOST:PORT``
    Accept one TCP client at a time.
``/dev/ttyUSB0,57600`` or ``/dev/ttyUSB0:57600`` or ``serial:/dev/ttyUSB0:57600``
    A serial device at the given baud rate (default 115200).
"""

from __future__ import annotations

import collections
import contextlib
import errno
import select
import socket
from typing import Protocol

__all__ = [
    "Transport",
    "UdpTransport",
    "TcpTransport",
    "TcpServerTransport",
    "SerialTransport",
    "PipeEnd",
    "pipe",
    "open_transport",
    "TransportError",
    "wait_readable",
]

_MAX_DATAGRAM = 65535


class TransportError(ValueError):
    """A connection URL is malformed or its endpoint cannot be opened."""


class Transport(Protocol):
    """What the link layer needs from a byte channel."""

    url: str
    #: True when each chunk from :meth:`read` is a whole datagram (UDP, pipe), so a
    #: frame cut at its end is truncated for good: pass it to
    #: ``Codec.decode(chunk, end_of_datagram=transport.datagram)``.
    datagram: bool

    def read(self) -> list[bytes]:
        """Chunks received since the last call (datagrams for UDP); never blocks."""
        ...

    def write(self, data: bytes) -> None:
        """Send ``data``; drops it (never blocks, never raises) if it cannot be sent."""
        ...

    def fileno(self) -> int:
        """A selectable file descriptor, or -1 when there is none (pipes)."""
        ...

    def close(self) -> None: ...


def _split_host_port(rest: str, url: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise TransportError(f"{url!r}: expected HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise TransportError(f"{url!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise TransportError(f"{url!r}: port {p} out of range 0..65535")
    return host, p


class UdpTransport:
    """A UDP socket, listening (``udpin``) or sending to a fixed peer (``udpout``).

    One :meth:`read` takes at most ``max_datagrams_per_read`` datagrams, so a
    flood costs a bounded time per call; the rest wait in the socket's buffer
    (and what does not fit there the kernel drops: the buffer asked for,
    ``recv_buffer_bytes``, holds some 4000 small datagrams, 0.4 s of a
    10 000/s flood, where Linux's default holds about 200; the kernel caps the
    request at ``net.core.rmem_max``). :attr:`sources` holds the
    sender of each datagram of the last read. A listening socket replies to the
    last sender until :meth:`pin_peer` names its peer (the link pins its
    autopilot's address); from then on datagrams from any other address are
    dropped unread (counted in ``foreign_datagrams``: they neither take the
    replies away nor cost a decode) until :meth:`unpin` (the link unpins when
    the autopilot falls silent, so an autopilot that moved is heard again).
    """

    datagram = True

    def __init__(
        self,
        host: str,
        port: int,
        listen: bool,
        url: str = "",
        max_datagrams_per_read: int = 1000,
        recv_buffer_bytes: int = 4 << 20,
    ):
        self.url = url or f"{'udpin' if listen else 'udpout'}:{host}:{port}"
        self.listen = listen
        self.max_datagrams_per_read = max_datagrams_per_read
        self.sources: list[tuple[str, int]] = []
        self._pinned = False
        self.foreign_datagrams = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        with contextlib.suppress(OSError):  # best effort: the kernel caps it (rmem_max)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, recv_buffer_bytes)
        self.sent_packets = 0
        self.dropped_writes = 0
        try:
            if listen:
                self.sock.bind((host, port))
                self.peer: tuple[str, int] | None = None
            else:
                self.sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else host, 0))
                self.peer = (socket.gethostbyname(host), port)
        except OSError as exc:
            self.sock.close()
            raise TransportError(f"{self.url!r}: {exc.strerror or exc}") from None

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def read(self) -> list[bytes]:
        out: list[bytes] = []
        sources: list[tuple[str, int]] = []
        refused = 0
        for _ in range(self.max_datagrams_per_read):
            try:
                data, addr = self.sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                # ECONNREFUSED after sending to a closed port: not fatal for UDP.
                if exc.errno == errno.ECONNREFUSED and refused < 16:
                    refused += 1
                    continue
                break
            if self.listen:
                if self._pinned and addr != self.peer:
                    self.foreign_datagrams += 1
                    continue
                self.peer = addr
            out.append(data)
            sources.append(addr)
        self.sources = sources
        return out

    def pin_peer(self, addr: tuple[str, int]) -> None:
        """Reply to ``addr`` from now on (a listening socket; ignored by ``udpout``)."""
        if self.listen:
            self.peer = addr
            self._pinned = True

    def unpin(self) -> None:
        """Accept datagrams from anyone again (and reply to the last sender)."""
        self._pinned = False

    def write(self, data: bytes) -> None:
        if self.peer is None:
            self.dropped_writes += 1
            return
        try:
            self.sock.sendto(data, self.peer)
            self.sent_packets += 1
        except OSError:
            self.dropped_writes += 1

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


class TcpTransport:
    """A TCP client; reconnects on the next write after the server went away."""

    datagram = False

    def __init__(self, host: str, port: int, url: str = "", connect_timeout_s: float = 5.0):
        self.url = url or f"tcp:{host}:{port}"
        self.addr = (host, port)
        self.connect_timeout_s = connect_timeout_s
        self.sock: socket.socket | None = None
        self._connect(raise_errors=True)

    def _connect(self, raise_errors: bool) -> None:
        try:
            s = socket.create_connection(self.addr, timeout=self.connect_timeout_s)
        except OSError as exc:
            if raise_errors:
                raise TransportError(f"{self.url!r}: {exc.strerror or exc}") from None
            return
        s.setblocking(False)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = s

    def read(self) -> list[bytes]:
        if self.sock is None:
            return []
        out: list[bytes] = []
        while True:
            try:
                data = self.sock.recv(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop()
                break
            if not data:
                self._drop()
                break
            out.append(data)
        return out

    def _drop(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.sock = None

    def write(self, data: bytes) -> None:
        if self.sock is None:
            self._connect(raise_errors=False)
            if self.sock is None:
                return
        try:
            self.sock.sendall(data)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._drop()

    def fileno(self) -> int:
        return self.sock.fileno() if self.sock is not None else -1

    def close(self) -> None:
        self._drop()


class TcpServerTransport:
    """A TCP server that talks to one client at a time (``tcpin:``)."""

    datagram = False

    def __init__(self, host: str, port: int, url: str = ""):
        self.url = url or f"tcpin:{host}:{port}"
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((host, port))
        except OSError as exc:
            self.server.close()
            raise TransportError(f"{self.url!r}: {exc.strerror or exc}") from None
        self.server.listen(1)
        self.server.setblocking(False)
        self.client: socket.socket | None = None

    def _accept(self) -> None:
        try:
            c, _ = self.server.accept()
        except (BlockingIOError, InterruptedError):
            return
        if self.client is not None:
            self.client.close()
        c.setblocking(False)
        self.client = c

    def read(self) -> list[bytes]:
        self._accept()
        if self.client is None:
            return []
        out: list[bytes] = []
        while True:
            try:
                data = self.client.recv(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                data = b""
            if not data:
                self.client.close()
                self.client = None
                break
            out.append(data)
        return out

    def write(self, data: bytes) -> None:
        if self.client is None:
            return
        with contextlib.suppress(OSError):
            self.client.sendall(data)

    def fileno(self) -> int:
        return self.client.fileno() if self.client is not None else self.server.fileno()

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        self.server.close()


class SerialTransport:
    """A serial port (telemetry radio, USB to the autopilot), via pyserial."""

    datagram = False

    def __init__(self, device: str, baud: int, url: str = ""):
        import serial  # pyserial; imported here so sockets-only users never need it

        self.url = url or f"{device},{baud}"
        try:
            self.port = serial.Serial(device, baudrate=baud, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError) as exc:
            raise TransportError(f"{self.url!r}: {exc}") from None

    def read(self) -> list[bytes]:
        n = self.port.in_waiting
        return [self.port.read(n)] if n else []

    def write(self, data: bytes) -> None:
        with contextlib.suppress(Exception):
            self.port.write(data)

    def fileno(self) -> int:
        return self.port.fileno()

    def close(self) -> None:
        self.port.close()


class PipeEnd:
    """One end of an in-memory duplex pipe (tests, lockstep simulation).

    Each :meth:`write` arrives as one chunk, like a datagram.
    """

    datagram = True

    def __init__(self, name: str):
        self.url = f"pipe:{name}"
        self.inbox: collections.deque[bytes] = collections.deque()
        self.peer: PipeEnd | None = None
        self.closed = False

    def read(self) -> list[bytes]:
        out = list(self.inbox)
        self.inbox.clear()
        return out

    def write(self, data: bytes) -> None:
        if self.peer is not None and not self.peer.closed and not self.closed:
            self.peer.inbox.append(bytes(data))

    def fileno(self) -> int:
        return -1

    def close(self) -> None:
        self.closed = True


def pipe(name: str = "pipe") -> tuple[PipeEnd, PipeEnd]:
    """Two connected :class:`PipeEnd` objects: what one writes the other reads."""
    a, b = PipeEnd(f"{name}-a"), PipeEnd(f"{name}-b")
    a.peer, b.peer = b, a
    return a, b


def open_transport(url: str) -> Transport:
    """Open a transport from a pymavlink-style URL (see the module docstring).

    Raises
    ------
    TransportError
        The URL is malformed or the endpoint cannot be opened; the message
        names the URL and the reason.
    """
    if not isinstance(url, str) or not url:
        raise TransportError("empty connection URL")
    scheme, sep, rest = url.partition(":")
    scheme = scheme.lower()
    if sep and scheme in ("udpin", "udp", "udpout"):
        host, port = _split_host_port(rest, url)
        return UdpTransport(host, port, listen=(scheme == "udpin"), url=url)
    if sep and scheme == "tcp":
        host, port = _split_host_port(rest, url)
        return TcpTransport(host, port, url=url)
    if sep and scheme == "tcpin":
        host, port = _split_host_port(rest, url)
        return TcpServerTransport(host, port, url=url)
    device = rest if scheme == "serial" else url
    if device.startswith("/") or device.upper().startswith("COM"):
        baud = 115200
        for s in (",", ":"):
            if s in device:
                dev, _, b = device.rpartition(s)
                if b.isdigit():
                    device, baud = dev, int(b)
                break
        return SerialTransport(device, baud, url=url)
    raise TransportError(
        f"{url!r}: unknown connection; use udpin:HOST:PORT, udpout:HOST:PORT, "
        "tcp:HOST:PORT, tcpin:HOST:PORT or /dev/DEVICE,BAUD"
    )


def wait_readable(transports: list[Transport], timeout_s: float) -> None:
    """Block until one of the socket transports has data or ``timeout_s`` passes."""
    fds = [t.fileno() for t in transports if t.fileno() >= 0]
    if not fds or timeout_s <= 0:
        return
    with contextlib.suppress(OSError, ValueError):
        select.select(fds, [], [], timeout_s)
