"""Test-side helpers: a simulator process, MAVLink peers, a spec-following mission client.

The peers use the project's codec and transports (a real UDP socket, or an
in-memory pipe stepped in lockstep with an in-process simulator). The mission
client follows the MAVLink mission protocol independently of ``sitl`` (its
own retries and timeouts), so it checks the simulator rather than mirrors it.
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from companion.link.codec import Codec, mavlink
from companion.link.transport import open_transport, pipe, wait_readable
from companion.mission.items import MissionItem
from companion.mission.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "configs" / "scenarios"
M = mavlink


def scenario(name: str = "paper-fig20"):
    return load_scenario(SCENARIOS / f"{name}.toml")


class Process:
    """A command in its own process group, its output collected; :meth:`stop` ends it."""

    def __init__(self, cmd: list[str], cwd: Path = REPO, stdin: bool = False):
        self.cmd = cmd
        self.proc = subprocess.Popen(
            cmd,
            cwd=cwd,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self.err_lines: list[str] = []
        self._cv = threading.Condition()
        self._threads = [
            threading.Thread(target=self._pump, args=(self.proc.stdout, self.lines), daemon=True),
            threading.Thread(
                target=self._pump, args=(self.proc.stderr, self.err_lines), daemon=True
            ),
        ]
        for t in self._threads:
            t.start()
        self.endpoints: dict[str, str] = {}

    def _pump(self, stream, sink):
        for line in stream:
            with self._cv:
                sink.append(line.rstrip("\n"))
                self._cv.notify_all()

    def wait_line(self, pattern: str, timeout_s: float = 30.0) -> str:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for line in self.lines:
                    if rx.search(line):
                        return line
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._alive_threads()):
                    raise AssertionError(
                        f"no line matching {pattern!r}; stdout={self.lines!r} stderr={self.err_lines!r}"
                    )
                self._cv.wait(min(left, 0.2))

    def _alive_threads(self) -> bool:
        return any(t.is_alive() for t in self._threads)

    def write(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def wait_ready(self, timeout_s: float = 30.0) -> dict[str, str]:
        line = self.wait_line(r"^sitl: ready", timeout_s)
        self.endpoints = dict(re.findall(r"(\w+)=(\S+)", line))
        return self.endpoints

    def port(self, name: str) -> int:
        return int(self.endpoints[name].rsplit(":", 1)[1])

    def wait_exit(self, timeout_s: float = 30.0) -> int:
        rc = self.proc.wait(timeout_s)
        for t in self._threads:
            t.join(5)
        return rc

    def stop(self) -> int | None:
        """SIGTERM the process group, then SIGKILL if it lingers."""
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
            except ProcessLookupError:
                pass
        for t in self._threads:
            t.join(5)
        return self.proc.returncode

    @property
    def stdout(self) -> str:
        return "\n".join(self.lines)


class SitlProcess(Process):
    """``python -m sitl ARGS``."""

    def __init__(self, args: list[str], cwd: Path = REPO):
        super().__init__([sys.executable, "-m", "sitl", *args], cwd=cwd)


class Peer:
    """A MAVLink peer: send messages, wait for the ones wanted (inbox kept)."""

    def __init__(self, transport, sysid: int = 255, compid: int = 190):
        self.tr = transport
        self.codec = Codec(sysid, compid)
        self.mav = self.codec.mav
        self.inbox: collections.deque = collections.deque()
        self.received: list = []  # everything, for assertions

    def send(self, msg) -> None:
        self.tr.write(self.codec.encode(msg))

    def send_raw(self, data: bytes) -> None:
        self.tr.write(data)

    def poll(self) -> None:
        for chunk in self.tr.read():
            for m in self.codec.decode(chunk, end_of_datagram=getattr(self.tr, "datagram", True)):
                self.inbox.append(m)
                self.received.append(m)

    def now(self) -> float:
        raise NotImplementedError

    def wait(self) -> None:
        raise NotImplementedError

    def heartbeat(self) -> None:
        self.send(
            self.mav.heartbeat_encode(
                M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3
            )
        )

    def recv(self, types, timeout_s: float, cond=lambda m: True):
        """First message of one of ``types`` (str or tuple) meeting ``cond``, or None."""
        if isinstance(types, str):
            types = (types,)
        deadline = self.now() + timeout_s
        while True:
            self.poll()
            for m in list(self.inbox):
                if m.get_type() in types and cond(m):
                    self.inbox.remove(m)
                    return m
            if self.now() >= deadline:
                return None
            self.wait()

    def drain(self) -> None:
        self.poll()
        self.inbox.clear()

    def close(self) -> None:
        self.tr.close()


class UdpPeer(Peer):
    """A peer on a real UDP socket, waiting on the wall clock (test side only)."""

    def __init__(self, url: str, sysid: int = 255, compid: int = 190):
        super().__init__(open_transport(url), sysid, compid)
        self._last_hb = 0.0

    def now(self) -> float:
        return time.monotonic()

    def wait(self) -> None:
        t = time.monotonic()
        if t - self._last_hb > 1.0:
            self._last_hb = t
            self.heartbeat()
        wait_readable([self.tr], 0.02)

    def connect(self, timeout_s: float = 20.0):
        """Send heartbeats until the vehicle's heartbeat arrives (udpin peers need one first)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.heartbeat()
            hb = self.recv("HEARTBEAT", 0.5, lambda m: m.get_srcComponent() == 1)
            if hb is not None:
                return hb
        raise AssertionError("no heartbeat from the simulator")


class LockstepPeer(Peer):
    """A peer on a pipe to an in-process simulator: waiting = stepping it."""

    def __init__(self, sim, name: str = "gcs", sysid: int = 255, compid: int = 190, **kw):
        mine, theirs = pipe(name)
        super().__init__(mine, sysid, compid)
        self.sim = sim
        sim.add_endpoint(name, theirs, **kw)

    def now(self) -> float:
        return self.sim.t_s

    def wait(self) -> None:
        self.sim.step()

    def run(self, duration_s: float) -> None:
        end = self.sim.t_s + duration_s
        while self.sim.t_s < end - 1e-9:
            self.sim.step()
        self.poll()


class MissionClient:
    """The ground-station side of the mission protocol, with its own retries.

    Upload: MISSION_COUNT, then answer each MISSION_REQUEST / _INT with
    MISSION_ITEM_INT until MISSION_ACK; with no request for ``timeout_s``, resend
    MISSION_COUNT (nothing requested yet) or the last item sent. Download:
    MISSION_REQUEST_LIST until MISSION_COUNT, MISSION_REQUEST_INT per item with
    retries, then MISSION_ACK.
    """

    def __init__(self, peer: Peer, target=(1, 1), timeout_s: float = 1.0, retries: int = 25):
        self.peer = peer
        self.target = target
        self.timeout_s = timeout_s
        self.retries = retries
        self.resends = 0

    def upload(self, items: list[MissionItem], mission_type: int = 0):
        """Returns the MISSION_ACK (or raises after too many retries)."""
        p, (ts, tc) = self.peer, self.target
        count = p.mav.mission_count_encode(ts, tc, len(items), mission_type)
        p.drain()
        p.send(count)
        last = None
        misses = 0
        while True:
            m = p.recv(
                ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"),
                self.timeout_s,
                lambda m: int(getattr(m, "mission_type", 0)) == mission_type,
            )
            if m is None:
                misses += 1
                self.resends += 1
                if misses > self.retries:
                    raise AssertionError("upload: no answer from the vehicle")
                p.send(count if last is None else self._item(items[last], mission_type))
                continue
            misses = 0
            if m.get_type() == "MISSION_ACK":
                if len(items) == 0 or last == len(items) - 1 or m.type != M.MAV_MISSION_ACCEPTED:
                    return m
                continue  # a stale ACK
            seq = int(m.seq)
            if 0 <= seq < len(items):
                last = seq
                p.send(self._item(items[seq], mission_type))

    def _item(self, it: MissionItem, mission_type: int):
        f = it.to_int_fields()
        f["mission_type"] = mission_type
        return self.peer.mav.mission_item_int_encode(*self.target, **f)

    def download(self, mission_type: int = 0) -> tuple[list[MissionItem], object]:
        """(items, MISSION_COUNT message)."""
        p, (ts, tc) = self.peer, self.target
        p.drain()
        count_msg = None
        for _ in range(self.retries):
            p.send(p.mav.mission_request_list_encode(ts, tc, mission_type))
            count_msg = p.recv(
                "MISSION_COUNT",
                self.timeout_s,
                lambda m: int(getattr(m, "mission_type", 0)) == mission_type,
            )
            if count_msg is not None:
                break
            self.resends += 1
        if count_msg is None:
            raise AssertionError("download: no MISSION_COUNT")
        items = []
        for seq in range(int(count_msg.count)):
            got = None
            for _ in range(self.retries):
                p.send(p.mav.mission_request_int_encode(ts, tc, seq, mission_type))
                got = p.recv(
                    "MISSION_ITEM_INT",
                    self.timeout_s,
                    lambda m, s=seq: int(m.seq) == s and int(m.mission_type) == mission_type,
                )
                if got is not None:
                    break
                self.resends += 1
            if got is None:
                raise AssertionError(f"download: item {seq} never arrived")
            items.append(MissionItem.from_message(got))
        p.send(p.mav.mission_ack_encode(ts, tc, M.MAV_MISSION_ACCEPTED, mission_type))
        return items, count_msg


def command_long(peer: Peer, command: int, *params: float, target=(1, 1)):
    p = list(params) + [0.0] * (7 - len(params))
    peer.send(peer.mav.command_long_encode(target[0], target[1], command, 0, *p))


def wait_ack(peer: Peer, command: int, timeout_s: float = 5.0):
    return peer.recv("COMMAND_ACK", timeout_s, lambda m: int(m.command) == command)


def set_mode(peer: Peer, mode: int):
    command_long(peer, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
    return wait_ack(peer, M.MAV_CMD_DO_SET_MODE)


def arm(peer: Peer, on: bool = True):
    command_long(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if on else 0.0)
    return wait_ack(peer, M.MAV_CMD_COMPONENT_ARM_DISARM)


def velocity_yaw_rate(
    peer: Peer, vx: float, vy: float, yaw_rate: float, mask: int = 1511, frame=None
):
    frame = M.MAV_FRAME_LOCAL_NED if frame is None else frame
    peer.send(
        peer.mav.set_position_target_local_ned_encode(
            0, 1, 1, frame, mask, 0, 0, 0, vx, vy, 0, 0, 0, 0, 0, yaw_rate
        )
    )


def wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)
