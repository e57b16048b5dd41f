"""Bad input on the companion's link: dropped or ignored, counted, never raised.

The autopilot is the real simulator on a pipe; what goes wrong is put between
the two by a transport that garbles, duplicates, reorders or adds datagrams on
the companion's side (:class:`Impaired`), or by a second MAVLink endpoint
writing into the companion's pipe (another system, junk).
"""

from __future__ import annotations

import math
import random
import socket
from pathlib import Path

from companion.link.client import AutopilotLink, LinkParams, MissionDownloaded
from companion.link.codec import Codec
from companion.link.transport import UdpTransport, pipe
from companion.mission.scenario import load_scenario
from sitl import SimOptions, Simulator

REPO = Path(__file__).parents[2]
FIG20 = REPO / "configs" / "scenarios" / "paper-fig20.toml"
CONTROL_DT_S = 0.05


class Impaired:
    """The companion's end of a pipe, with datagrams changed on the way in."""

    datagram = True

    def __init__(self, inner, change):
        self.inner = inner
        self.change = change  # list[bytes] -> list[bytes]
        self.url = inner.url

    def read(self):
        return self.change(self.inner.read())

    def write(self, data):
        self.inner.write(data)

    def fileno(self):
        return -1

    def close(self):
        self.inner.close()


def _rig(change=None):
    sim = Simulator(scenario=load_scenario(FIG20), options=SimOptions(preload_mission=True))
    mine, theirs = pipe("companion")
    sim.add_endpoint("companion", theirs)
    transport = Impaired(mine, change) if change is not None else mine
    link = AutopilotLink(transport, params=LinkParams())
    return sim, link, mine


def _run(sim, link, duration_s, until=None):
    events = []
    end, tick = sim.t_s + duration_s, sim.t_s
    while sim.t_s < end:
        sim.step()
        if sim.t_s >= tick:
            new = link.update(sim.t_s)
            events += new
            tick += CONTROL_DT_S
            if until is not None and any(until(e) for e in new):
                break
    return events


def _downloaded(events):
    return [e for e in events if isinstance(e, MissionDownloaded)]


def test_truncated_bad_crc_and_unknown_frames_are_dropped_and_counted():
    rng = random.Random(1)

    def garble(chunks):
        out = []
        for c in chunks:
            r = rng.random()
            if r < 0.1:
                out.append(c[: rng.randrange(1, len(c))])  # truncated
            elif r < 0.2:
                b = bytearray(c)
                b[-1] ^= 0x5A  # bad CRC
                out.append(bytes(b))
            else:
                out.append(c)
        # a frame of an id the dialect does not know (0xABCDE), well formed
        hdr = bytes([0xFD, 3, 0, 0, 7, 1, 1]) + (0xABCDE).to_bytes(3, "little")
        out.append(hdr + b"abc" + b"\x00\x00")
        return out

    sim, link, _ = _rig(garble)
    events = _run(sim, link, 30.0, until=lambda e: isinstance(e, MissionDownloaded))
    assert _downloaded(events)  # the protocol still completes through retries
    c = link.counters
    assert c["truncated"] > 0 and c["bad_crc"] > 0 and c["unknown_id"] > 0
    assert link.connected and link.position is not None


def test_messages_from_another_system_are_ignored_and_counted():
    sim, link, mine = _rig()
    _run(sim, link, 3.0, until=lambda e: isinstance(e, MissionDownloaded))
    assert link.target_system == 1
    other = Codec(7, 1)
    # another vehicle's heartbeat and position, written into the companion's pipe
    mine.inbox.append(other.encode(other.mav.heartbeat_encode(10, 3, 1 | 128, 15, 4)))
    mine.inbox.append(other.encode(other.mav.global_position_int_encode(1, 0, 0, 0, 0, 0, 0, 0, 0)))
    link.update(sim.t_s)
    assert link.counters["other_system"] == 2
    assert link.target_system == 1 and link.mode != 15  # still the autopilot's mode
    assert link.position is None or link.position.lat_deg != 0.0


def test_a_non_finite_attitude_is_dropped_and_counted_not_fused():
    sim, link, mine = _rig()
    _run(sim, link, 3.0, until=lambda e: isinstance(e, MissionDownloaded))
    good = link.attitude
    assert good is not None
    # the autopilot's own ids: a NaN yaw, then an infinite yaw rate
    ap = Codec(1, 1)
    mine.inbox.append(ap.encode(ap.mav.attitude_encode(99999, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0)))
    mine.inbox.append(ap.encode(ap.mav.attitude_encode(99999, 0.0, 0.0, 0.1, 0.0, 0.0, math.inf)))
    link.update(sim.t_s)
    assert link.counters["non_finite"] == 2
    assert link.attitude is good  # the last finite sample stands


def test_duplicated_and_reordered_mission_items_still_give_the_whole_mission():
    """Every datagram twice, each read's datagrams in reverse order, and a stray item."""
    stray = Codec(1, 1)
    sent = {"stray": 0}

    def shuffle(chunks):
        out = [c for c in reversed(chunks) for _ in (0, 1)]
        if chunks and sent["stray"] < 3:  # an item far beyond the count
            sent["stray"] += 1
            out.append(
                stray.encode(
                    stray.mav.mission_item_int_encode(
                        1, 191, 99, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0
                    )
                )
            )
        return out

    sim, link, _ = _rig(shuffle)
    events = _run(sim, link, 30.0, until=lambda e: isinstance(e, MissionDownloaded))
    (done,) = _downloaded(events)
    want = sim.mission_items()
    got = done.mission.items
    assert [it.seq for it in got] == list(range(len(want)))
    assert [it.command for it in got] == [it.command for it in want]
    assert link.counters["mission_duplicates"] > 0
    assert link.counters["mission_out_of_sequence"] > 0


def test_a_udp_read_takes_at_most_the_cap_and_leaves_the_rest_queued():
    rx = UdpTransport("127.0.0.1", 0, listen=True, max_datagrams_per_read=50)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i in range(120):
            tx.sendto(bytes([i]), ("127.0.0.1", rx.local_port))
        got = []
        for _ in range(10):
            n = rx.read()
            assert len(n) <= 50
            got += n
            if len(got) == 120:
                break
        assert len(got) == 120 and len(rx.sources) == len(n)
    finally:
        tx.close()
        rx.close()


def test_udpin_replies_go_to_the_autopilot_not_to_a_flooder():
    rx = UdpTransport("127.0.0.1", 0, listen=True)
    link = AutopilotLink(rx, params=LinkParams(max_datagrams_per_update=77))
    assert rx.max_datagrams_per_read == 77
    ap, flood = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    ap.bind(("127.0.0.1", 0))
    flood.bind(("127.0.0.1", 0))
    ap.settimeout(2.0)
    codec = Codec(1, 1)
    try:
        hb = codec.encode(codec.mav.heartbeat_encode(10, 3, 1, 0, 4))
        ap.sendto(hb, ("127.0.0.1", rx.local_port))
        flood.sendto(b"\xfd junk", ("127.0.0.1", rx.local_port))
        for _ in range(100):
            if link.update(0.0) or link.connected:
                break
        assert link.connected
        assert rx.peer == ap.getsockname()  # pinned: the flooder came later
        link.send_statustext("hello")
        data, _ = ap.recvfrom(1024)
        assert data  # the reply reached the autopilot
    finally:
        for s in (ap, flood):
            s.close()
        rx.close()
