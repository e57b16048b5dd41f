"""A MAVLink flood on the companion's port: the control loop's period, loaded and not.

The simulator runs as a process at wall-clock speed (``python -m sitl --speedup 1``,
paper-fig13, mission preloaded) and sends to the companion's ``udpin`` port; the
companion runs in this process in the same wall-clock loop as ``companion run``
(20 Hz, ``--engage``). Once it drives, the loop is timed for ``--duration`` s;
then again while a flooder *process* sends ``--rate`` datagrams/s to the same
port: a mix of valid heartbeats and positions from another system id, frames
with a bad CRC, truncated frames, unknown message ids and junk. Printed and
recorded in bench/RESULTS.md: the loop period p50/p99 (time between step
starts), the step's own cost, what the link dropped, and whether it still drove.

    python bench/flood.py                       # 10 000 msg/s for 5 s
    python bench/flood.py --rate 20000 --duration 10

``--flood-to PORT`` runs only the flooder (used by the test and by this script).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.append(str(Path(__file__).parent))  # _results; after ROOT: bench/sitl.py is no sitl


def flood_frames(n: int = 64, seed: int = 0) -> list[bytes]:
    """A repertoire of bad and foreign datagrams (sent round-robin)."""
    from companion.link.codec import Codec

    rng = random.Random(seed)
    other = Codec(7, 1)  # another vehicle
    out = []
    for i in range(n):
        kind = i % 6
        if kind == 0:
            out.append(other.encode(other.mav.heartbeat_encode(10, 3, 129, 15, 4)))
        elif kind == 1:
            out.append(
                other.encode(other.mav.global_position_int_encode(i, 1, 2, 0, 0, 0, 0, 0, 0))
            )
        elif kind == 2:  # bad CRC
            b = bytearray(other.encode(other.mav.attitude_encode(i, 0, 0, 1, 0, 0, 0)))
            b[-1] ^= 0xA5
            out.append(bytes(b))
        elif kind == 3:  # truncated
            b = other.encode(other.mav.statustext_encode(4, b"flood" * 10, 0, 0))
            out.append(b[: rng.randrange(3, len(b) - 1)])
        elif kind == 4:  # an unknown message id
            out.append(
                bytes([0xFD, 3, 0, 0, i % 256, 7, 1]) + (0xABCDE).to_bytes(3, "little") + b"abc\0\0"
            )
        else:  # junk
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
    return out


def flood(port: int, rate_hz: float, duration_s: float) -> int:
    """Send ``rate_hz`` datagrams/s to 127.0.0.1:``port`` for ``duration_s``; the count."""
    frames = flood_frames()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent, t0 = 0, time.monotonic()
    try:
        while True:
            now = time.monotonic()
            if now - t0 >= duration_s:
                break
            due = int((now - t0) * rate_hz)
            while sent < due:
                with contextlib.suppress(OSError):
                    s.sendto(frames[sent % len(frames)], ("127.0.0.1", port))
                sent += 1
            time.sleep(0.001)
    finally:
        s.close()
    return sent


def start_flooder(port: int, rate_hz: float, duration_s: float) -> subprocess.Popen:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--flood-to", str(port)]
    cmd += ["--rate", str(rate_hz), "--duration", str(duration_s)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)


def start_sim(url: str, scenario: str = "paper-fig13") -> subprocess.Popen:
    cmd = [sys.executable, "-m", "sitl", "--scenario", f"configs/scenarios/{scenario}.toml"]
    cmd += ["--companion", url, "--speedup", "1", "--preload-mission"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def drive(
    *, rate_hz: float, duration_s: float, mode: str = "udpin", warmup_timeout_s: float = 30.0
) -> dict:
    """One run: start the simulator, drive until engaged and moving, then time the loop
    for ``duration_s`` (with a flood of ``rate_hz`` datagrams/s when > 0).

    ``mode`` ``udpin``: the companion listens and the simulator sends to it (the
    flood comes from another address: dropped unread once the autopilot is
    pinned); ``udpout``: the companion sends to the simulator from an ephemeral
    port, which the flood is aimed at (every datagram decoded)."""
    from companion.app import Companion
    from companion.config import Config
    from companion.link.transport import UdpTransport

    if mode == "udpin":
        transport = UdpTransport("127.0.0.1", 0, listen=True)
        sim = start_sim(f"udpout:127.0.0.1:{transport.local_port}")
    else:
        sim_port = _free_port()
        sim = start_sim(f"udpin:127.0.0.1:{sim_port}")
        transport = UdpTransport("127.0.0.1", sim_port, listen=False)
    port = transport.local_port
    flooder = None
    config = Config()
    period = 1.0 / config.loop.rate_hz
    start = time.monotonic()
    app = Companion(transport, config=config, engage=True, start_s=start)
    out: dict = {"rate_hz": rate_hz, "mode": mode}
    try:
        next_t = start
        phase, t_phase = "warmup", None
        starts, costs, speeds = [], [], []
        hb0 = 0
        while True:
            now = time.monotonic()
            if phase == "warmup" and app.engaged and app.estimate.speed_m_s > 1.0:
                phase, t_phase = "measure", now
                hb0 = app.link._autopilot_heartbeats
                c0 = dict(app.link.counters)
                if rate_hz > 0:
                    flooder = start_flooder(port, rate_hz, duration_s)
            if phase == "warmup" and now - start > warmup_timeout_s:
                raise RuntimeError("the companion did not start driving")
            if phase == "measure" and now - t_phase >= duration_s:
                break
            d = app.step(now)
            if phase == "measure":
                starts.append(now)
                costs.append(time.monotonic() - now)
                speeds.append(d.speed_m_s if app.engaged else 0.0)
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:
                next_t = time.monotonic()
            elif delay > 0:
                time.sleep(delay)
        periods = [b - a for a, b in zip(starts, starts[1:], strict=False)]
        q = statistics.quantiles(periods, n=100)
        qc = statistics.quantiles(costs, n=100)
        c = app.link.counters
        out.update(
            period_p50_ms=1e3 * statistics.median(periods),
            period_p99_ms=1e3 * q[98],
            step_p50_ms=1e3 * statistics.median(costs),
            step_p99_ms=1e3 * qc[98],
            steps=len(starts),
            mean_speed_m_s=statistics.fmean(speeds),
            engaged=app.engaged,
            autopilot_heartbeats=app.link._autopilot_heartbeats - hb0,
            dropped={
                k: c[k] - c0.get(k, 0)
                for k in (
                    "foreign_datagrams",
                    "bad_crc",
                    "truncated",
                    "garbage",
                    "unknown_id",
                    "other_system",
                )
            },
            faults=dict(app.faults),
        )
        if flooder is not None:
            flooder.wait(duration_s + 10.0)
            out["flood_sent"] = int(flooder.stdout.read().strip() or 0)
    finally:
        if flooder is not None:
            stop(flooder)
        stop(sim)
        transport.close()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rate", type=float, default=10000.0, help="flood datagrams/s")
    p.add_argument("--duration", type=float, default=5.0, help="measured (and flood) time, s")
    p.add_argument("--flood-to", type=int, metavar="PORT", help="only flood this port")
    p.add_argument("--no-write", action="store_true", help="print only")
    args = p.parse_args(argv)
    if args.flood_to is not None:
        print(flood(args.flood_to, args.rate, args.duration), flush=True)
        return 0
    from _results import markdown_table, write_section

    rows, runs = [], []
    for rate, mode in (
        (0.0, "udpin"),
        (args.rate, "udpin"),
        (0.0, "udpout"),
        (args.rate, "udpout"),
    ):
        r = drive(rate_hz=rate, duration_s=args.duration, mode=mode)
        runs.append(r)
        label = f"{mode}, " + ("unloaded" if rate == 0 else f"flood {rate:.0f} msg/s")
        dropped = sum(r["dropped"].values())
        rows.append(
            [
                label,
                r["steps"],
                r["period_p50_ms"],
                r["period_p99_ms"],
                r["step_p50_ms"],
                r["step_p99_ms"],
                r.get("flood_sent", 0),
                dropped,
                r["autopilot_heartbeats"],
                r["mean_speed_m_s"],
                "yes" if r["engaged"] and not r["faults"] else f"no {r['faults']}",
            ]
        )
    ratios = [runs[1]["period_p99_ms"] / runs[0]["period_p99_ms"]]
    ratios.append(runs[3]["period_p99_ms"] / runs[2]["period_p99_ms"])
    table = markdown_table(
        [
            "run",
            "steps",
            "period p50 ms",
            "period p99 ms",
            "step p50 ms",
            "step p99 ms",
            "flood sent",
            "dropped by the link",
            "autopilot heartbeats",
            "mean speed m/s",
            "still driving",
        ],
        rows,
    )
    body = (
        f"`python bench/flood.py --rate {args.rate:.0f} --duration {args.duration:g}`: the "
        "companion (in-process, the `companion run` loop at 20 Hz, `udpin`) against "
        "`python -m sitl --speedup 1` on paper-fig13, timed for the same span once driving, "
        "without and with a flooder process on the companion's port (foreign heartbeats and "
        "positions, bad CRCs, truncated frames, unknown ids, junk). `udpin`: the companion "
        "listens, the flood comes from another address than the autopilot's and is dropped "
        "unread; `udpout`: the flood is aimed at the companion's ephemeral port and every "
        "datagram is decoded. One read takes at most `link.max_datagrams_per_update` (1000) "
        "datagrams; the socket asks for a 4 MiB receive buffer. The flooder, the simulator "
        "and the companion share the machine's 2 cores (with other work).\n\n"
        f"{table}\n\nLoaded p99 period / unloaded p99: udpin {ratios[0]:.2f}, "
        f"udpout {ratios[1]:.2f}. Dropped while flooded: udpin {runs[1]['dropped']}; "
        f"udpout {runs[3]['dropped']}."
    )
    if args.no_write:
        print(body)
    else:
        write_section(
            "flood",
            "A flood on the companion's port (bench/flood.py)",
            body,
            level=4,
            parent="Bad input and fuzzing (issue 9)",
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
