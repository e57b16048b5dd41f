"""A flood on the companion's UDP port while it drives (real sockets, real processes).

``python -m sitl --speedup 1`` (paper-fig13) and the companion in this process on
the ``companion run`` wall-clock loop (``bench/flood.py``'s :func:`drive`). Once
it drives, a flooder process sends 10 000 datagrams/s for 5 s to the companion's
port (foreign heartbeats and positions, bad CRCs, truncated frames, unknown ids,
junk). ``udpin``: the companion listens, the flood comes from another address
and is dropped unread; ``udpout``: the flood reaches the companion's ephemeral
port and is decoded and counted. Outcomes only (timings are bench/flood.py's):
no fault, still engaged and moving, the autopilot's heartbeats still heard, the
drops counted. Both processes are stopped by :func:`drive`.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest


def _load_flood():
    # by path: bench/ on sys.path would shadow the sitl package with bench/sitl.py
    path = Path(__file__).resolve().parents[2] / "bench" / "flood.py"
    if "bench_flood" not in sys.modules:
        spec = importlib.util.spec_from_file_location("bench_flood", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules["bench_flood"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["bench_flood"]


flood = _load_flood()


@pytest.mark.parametrize("mode", ["udpin", "udpout"])
def test_a_flood_on_the_companions_port_is_dropped_counted_and_it_still_drives(mode):
    r = flood.drive(rate_hz=10000.0, duration_s=5.0, mode=mode, warmup_timeout_s=60.0)
    assert r["faults"] == {}, r
    assert r["engaged"] and r["mean_speed_m_s"] > 1.0, r
    assert r["flood_sent"] > 10000, r
    assert r["autopilot_heartbeats"] >= 2, r  # 1 Hz: the autopilot still got through
    if mode == "udpin":
        assert r["dropped"]["foreign_datagrams"] > 10000, r
    else:
        for k in ("bad_crc", "truncated", "unknown_id", "other_system"):
            assert r["dropped"][k] > 0, (k, r)
