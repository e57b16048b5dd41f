"""Cost of one velocity-obstacle decision (``companion.avoid.choose_velocity``).

Run from the repository root: ``.venv/bin/python bench/avoid_decision.py [--quick]``.

Scenes: the vehicle at 5 m/s in a 16 m corridor (two side edges) with 5 static circles
ahead, and 1, 5, 20 or 50 moving tracks placed in the sensor sector (120 deg, 40 m)
with random velocities up to 5 m/s (seeded; 64 scenes per count, cycled). The default
grid (7 x 21 = 147 candidates) and parameters. Each decision is timed in-process with
``time.perf_counter``; the table gives the median and the 99th percentile, the share of
decisions that found no clear velocity (they run the brake / escape judge, which
integrates every candidate's manoeuvre over the horizon), and, separately, scenes built
so that every velocity is blocked (a big track closing head-on), i.e. the judge's cost.
Target: 20 tracks under 2 ms.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._results import markdown_table, write_section  # noqa: E402
from companion.avoid import (  # noqa: E402
    MovingTracks,
    StaticScene,
    VehicleModel,
    VOStatus,
    choose_velocity,
)
from companion.plan.types import Pose  # noqa: E402

COUNTS = (1, 5, 20, 50)
VEHICLE = VehicleModel(
    max_speed_m_s=10.0,
    max_tangential_accel_m_s2=3.0,
    max_radial_accel_m_s2=5.0,
    max_yaw_rate_rad_s=1.5,
    length_m=3.0,
    width_m=2.0,
)
SCENE = StaticScene(
    circles_m=[
        (15.0, 4.0, 1.0),
        (25.0, -3.0, 0.8),
        (32.0, 5.0, 1.2),
        (40.0, 0.0, 1.0),
        (8.0, -6.0, 0.6),
    ],
    edges_m=[[(-20.0, -8.0), (200.0, -8.0)], [(-20.0, 8.0), (200.0, 8.0)]],
)
POSE = Pose(0.0, 0.0, 0.0, 5.0)


def scenes(n_tracks: int, n_scenes: int, seed: int = 0) -> list[MovingTracks]:
    """Random tracks in the sensor sector, outside the vehicle's grown disc."""
    rng = np.random.default_rng(seed + 1000 * n_tracks)
    out = []
    for _ in range(n_scenes):
        rng_r = rng.uniform(8.0, 40.0, n_tracks)
        bearing = rng.uniform(-math.radians(60), math.radians(60), n_tracks)
        centres = np.column_stack([rng_r * np.cos(bearing), rng_r * np.sin(bearing)])
        speed = rng.uniform(0.0, 5.0, n_tracks)
        course = rng.uniform(-math.pi, math.pi, n_tracks)
        vel = np.column_stack([speed * np.cos(course), speed * np.sin(course)])
        out.append(
            MovingTracks(
                centres,
                rng.uniform(0.4, 1.5, n_tracks),
                vel,
                rng.uniform(0.05, 0.5, n_tracks),
                np.arange(n_tracks),
            )
        )
    return out


def blocked_scene(n_tracks: int, seed: int = 0) -> MovingTracks:
    """A big track 12 m ahead closing head-on (every velocity blocked), plus random others."""
    rest = scenes(max(n_tracks - 1, 0), 1, seed)[0] if n_tracks > 1 else MovingTracks.empty()
    return MovingTracks(
        np.vstack([[[12.0, 1.0]], rest.centers_m]),
        np.concatenate([[3.0], rest.radii_m]),
        np.vstack([[[-3.0, 0.0]], rest.velocities_m_s]),
        np.concatenate([[0.1], rest.sigmas_m]),
        np.arange(n_tracks) + 1,
    )


def _decide(tracks: MovingTracks):
    return choose_velocity(
        POSE,
        VEHICLE,
        tracks,
        attractor_m=(100.0, 0.0),
        desired_velocity_m_s=(5.0, 0.0),
        scene=SCENE,
    )


def measure(n_tracks: int, repeat: int, n_scenes: int = 64) -> dict:
    """Median / p99 decision time (ms) over ``repeat`` decisions cycling the scenes."""
    pool = scenes(n_tracks, n_scenes)
    for t in pool[:4]:
        _decide(t)  # warm up
    times, judged = [], []
    for i in range(repeat):
        tracks = pool[i % n_scenes]
        t0 = time.perf_counter()
        d = _decide(tracks)
        times.append(time.perf_counter() - t0)
        judged.append(d.status in (VOStatus.BRAKING, VOStatus.ESCAPING))
    ms = np.array(times) * 1e3
    judged = np.array(judged)
    emergency = float(judged.mean())
    clear_ms = ms[~judged] if (~judged).any() else np.array([np.nan])
    blocked = blocked_scene(n_tracks)
    assert _decide(blocked).status in (VOStatus.BRAKING, VOStatus.ESCAPING)
    bt = []
    for _ in range(max(repeat // 4, 5)):
        t0 = time.perf_counter()
        _decide(blocked)
        bt.append(time.perf_counter() - t0)
    bms = np.array(bt) * 1e3
    return {
        "n": n_tracks,
        "p50": float(np.median(ms)),
        "p99": float(np.percentile(ms, 99)),
        "emergency": emergency,
        "clear_p50": float(np.median(clear_ms)),
        "clear_p99": float(np.percentile(clear_ms, 99)),
        "blocked_p50": float(np.median(bms)),
        "blocked_p99": float(np.percentile(bms, 99)),
    }


HEADERS = [
    "tracks",
    "p50 ms",
    "p99 ms",
    "no clear velocity",
    "clear: p50 ms",
    "clear: p99 ms",
    "all blocked: p50 ms",
    "all blocked: p99 ms",
]


def _row(m: dict) -> list:
    return [
        m["n"],
        m["p50"],
        m["p99"],
        f"{100 * m['emergency']:.0f}%",
        m["clear_p50"],
        m["clear_p99"],
        m["blocked_p50"],
        m["blocked_p99"],
    ]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few repetitions, no RESULTS.md update")
    args = ap.parse_args(argv)
    repeat = 50 if args.quick else 2000
    rows = [_row(measure(n, repeat)) for n in COUNTS]
    body = (
        "One `choose_velocity` call: 7 x 21 candidates, 2 corridor edges, 5 static circles, "
        f"{repeat} decisions per row over 64 seeded scenes (median and 99th percentile). "
        '"No clear velocity": share of those scenes whose decision ran the brake / escape '
        'judge; "clear": the decisions that found a clear velocity; the last two columns '
        "time scenes where every velocity is blocked (a 3 m track 12 m ahead closing head-on). "
        "Target: 20 tracks under 2 ms. 1-minute load average at the end of the run: "
        f"{os.getloadavg()[0]:.1f} (the p99 column is sensitive to other work on the "
        "machine).\n\n" + markdown_table(HEADERS, rows)
    )
    if args.quick:
        print(markdown_table(HEADERS, rows))
        return
    write_section("avoid_decision", "Velocity-obstacle decision (bench/avoid_decision.py)", body)


if __name__ == "__main__":
    main()
