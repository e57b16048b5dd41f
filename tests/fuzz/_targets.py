"""Fuzz targets: every parser of outside input, its seeds, and the errors it may raise.

Shared by ``tests/fuzz`` (hypothesis, a bounded number of cases in CI) and
``bench/fuzz.py`` (a longer seeded run that counts cases and failures).

A parser may raise only its documented error for bad input (``MissionError``
for mission files, ``SettingsError`` -- alias ``ScenarioError`` -- for scenario
and config TOML); the MAVLink path (``Codec.decode``, ``AutopilotLink.update``)
may raise nothing. Anything else a case raises is a failure.

Inputs are the repository's own files and valid frames as seeds, mutated at
the byte level (:func:`mutate`: flips, inserts, deletions, duplications,
splices of interesting values), plus structured cases (MAVLink messages of
every type with random field values: :func:`random_message`).
"""

from __future__ import annotations

import functools
import random
import struct
import tempfile
from collections.abc import Callable
from pathlib import Path

from companion.config import load_config
from companion.link.client import AutopilotLink, LinkParams
from companion.link.codec import Codec, mavlink
from companion.link.transport import pipe
from companion.mission.files import parse_mission
from companion.mission.items import MissionError
from companion.mission.scenario import load_scenario
from companion.settings import SettingsError

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"

_INTERESTING = [
    b"0",
    b"-1",
    b"1e309",
    b"-1e309",
    b"nan",
    b"inf",
    b"NaN",
    b"\x00",
    b"\xff",
    b"\xfd",
    b"\xfe",
    b'"',
    b"[",
    b"]",
    b"{",
    b"}",
    b"=",
    b"\n",
    b"\t",
    b",",
    b"null",
    b"true",
    b"99999999999999999999",
    b"\xef\xbb\xbf",
    b"[[obstacles]]",
    b"\xc3\x28",
]


def mutate(data: bytes, rng: random.Random, *, max_ops: int = 6) -> bytes:
    """``data`` changed by 1..``max_ops`` random byte-level edits."""
    b = bytearray(data)
    for _ in range(rng.randint(1, max_ops)):
        op = rng.randrange(7)
        pos = rng.randint(0, len(b))
        if op == 0 and b:  # flip bits of one byte
            i = min(pos, len(b) - 1)
            b[i] ^= 1 << rng.randrange(8)
        elif op == 1:  # insert random bytes
            b[pos:pos] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif op == 2 and b:  # delete a range
            del b[pos : pos + rng.randint(1, 32)]
        elif op == 3 and b:  # duplicate a range
            seg = b[pos : pos + rng.randint(1, 64)]
            b[pos:pos] = seg
        elif op == 4:  # an interesting token
            tok = rng.choice(_INTERESTING)
            if rng.random() < 0.5:
                b[pos:pos] = tok
            else:
                b[pos : pos + len(tok)] = tok
        elif op == 5 and b:  # a number changed in place
            i = min(pos, len(b) - 1)
            if chr(b[i]).isdigit():
                b[i] = ord(str(rng.randrange(10)))
            else:
                b[i] = rng.randrange(256)
        elif op == 6 and b:  # truncate
            del b[pos:]
    return bytes(b)


# ---------------------------------------------------------------- seeds


def _read(paths) -> tuple[bytes, ...]:
    return tuple(p.read_bytes() for p in sorted(paths))


@functools.cache
def seeds(name: str) -> tuple[bytes, ...]:
    """Valid inputs of parser ``name`` to mutate."""
    m = CONFIGS / "missions"
    if name == "wpl":
        return _read(m.glob("*.waypoints"))
    if name == "plan":
        return _read(m.glob("*.plan"))
    if name == "rddf":
        return _read(m.glob("*.rddf"))
    if name == "scenario":
        return _read(CONFIGS.glob("scenarios/*.toml")) + _read(
            sorted(CONFIGS.glob("scenarios/moving/*.toml"))[:4]
        )
    if name == "config":
        return _read([CONFIGS / "companion.toml"]) + (b"[planner]\n", b"")
    if name in ("codec", "link"):
        return tuple(valid_frames())
    raise KeyError(name)


def valid_frames() -> list[bytes]:
    """Frames an autopilot sends: heartbeat, position, attitude, scan, mission, text."""
    c = Codec(1, 1)
    e = c.mav
    msgs = [
        e.heartbeat_encode(10, 3, 1 | 128, 15, 4),
        e.global_position_int_encode(1000, 370000000, -1220000000, 0, 0, 100, 0, 0, 9000),
        e.attitude_encode(1000, 0.0, 0.0, 1.0, 0.0, 0.0, 0.1),
        e.obstacle_distance_encode(1, 0, [300] * 36 + [65535] * 36, 5, 20, 4000, 5.0, -90.0, 12),
        e.mission_count_encode(191, 191, 3, 0),
        e.mission_item_int_encode(191, 191, 0, 0, 16, 0, 1, 0, 0, 0, 0, 370000000, 0, 0, 0),
        e.mission_current_encode(1),
        e.home_position_encode(370000000, -1220000000, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0),
        e.command_ack_encode(511, 0),
        e.statustext_encode(4, b"x" * 50, 7, 0),
        e.statustext_encode(4, b"tail", 7, 1),
    ]
    return [c.encode(m) for m in msgs]


# ---------------------------------------------------------------- structured MAVLink


def _random_value(t: str, length: int, rng: random.Random):
    specials = {
        "float": [0.0, -0.0, float("nan"), float("inf"), -float("inf"), 1e38, -1e38, 3.5],
        "double": [0.0, float("nan"), float("inf"), 1e308, -2.5],
    }
    if t in specials:
        pick = lambda: rng.choice(specials[t])  # noqa: E731
    elif t == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randint(0, max(length, 1))))
    else:
        bits = int("".join(ch for ch in t if ch.isdigit()) or 8)
        signed = not t.startswith("uint")
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
        pick = lambda: rng.choice([lo, hi, 0, 1, rng.randint(lo, hi)])  # noqa: E731
    if length:
        return [pick() for _ in range(length)]
    return pick()


def random_message(rng: random.Random, *, sysid: int = 1) -> bytes:
    """One frame of a random message type of the dialect with random field values."""
    cls = rng.choice(list(mavlink.mavlink_map.values()))
    args = [
        _random_value(t.replace("_t", ""), n, rng)
        for t, n in zip(cls.fieldtypes, cls.array_lengths, strict=True)
    ]
    msg = cls(*args)
    codec = Codec(sysid, rng.choice([1, 1, 1, 190]))
    try:
        return codec.encode(msg)
    except (struct.error, TypeError, ValueError, OverflowError):
        return b""  # a value the packer refuses (cannot be sent at all)


# ---------------------------------------------------------------- targets


def _mission(fmt: str | None):
    def run(data: bytes) -> None:
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError:
            return  # load_mission reports that as a MissionError before parsing
        parse_mission(text, default_width_m=5.0, format=fmt, source="<fuzz>")

    return run


def _toml_file(loader):
    def run(data: bytes) -> None:
        with tempfile.NamedTemporaryFile(suffix=".toml") as f:
            f.write(data)
            f.flush()
            loader(f.name)

    return run


def _codec(data: bytes) -> None:
    c = Codec(1, 191)
    c.decode(data, end_of_datagram=True)
    # the same bytes as a stream, in two pieces
    s = Codec(1, 191)
    cut = len(data) // 2
    s.decode(data[:cut])
    s.decode(data[cut:])


class LinkFeed:
    """An :class:`AutopilotLink` on a pipe, fed datagrams (one per update)."""

    def __init__(self):
        self.mine, self.theirs = pipe("fuzz")
        self.link = AutopilotLink(self.mine, params=LinkParams())
        self.t_s = 0.0
        # connected, and a download under way, so that every handler is live
        hb = Codec(1, 1)
        self.theirs.write(hb.encode(hb.mav.heartbeat_encode(10, 3, 1 | 128, 15, 4)))
        self.link.update(self.t_s)
        self.link.request_mission()
        self.feed([])

    def feed(self, datagrams: list[bytes]) -> None:
        for d in datagrams:
            self.theirs.write(d)
        self.t_s += 0.05
        self.link.update(self.t_s)
        self.theirs.read()  # what the link sent: not needed


def _link(data: bytes) -> None:
    LinkFeed().feed([data])


TARGETS: dict[str, tuple[Callable[[bytes], None], tuple[type[BaseException], ...]]] = {
    "wpl": (_mission("wpl"), (MissionError,)),
    "plan": (_mission("plan"), (MissionError,)),
    "rddf": (_mission("rddf"), (MissionError,)),
    "mission (detected)": (_mission(None), (MissionError,)),
    "scenario": (_toml_file(load_scenario), (SettingsError,)),
    "config": (_toml_file(load_config), (SettingsError,)),
    "codec": (_codec, ()),
    "link": (_link, ()),
}

SEEDS_OF = {"mission (detected)": "wpl"}


def seeds_for(target: str) -> tuple[bytes, ...]:
    if target == "mission (detected)":
        return seeds("wpl") + seeds("plan") + seeds("rddf")
    return seeds(SEEDS_OF.get(target, target))


def run_case(target: str, data: bytes) -> BaseException | None:
    """Run one case; the unexpected exception it raised, or None."""
    fn, allowed = TARGETS[target]
    try:
        fn(data)
    except allowed:
        return None
    except Exception as exc:  # noqa: BLE001 - that is what is looked for
        return exc
    return None
