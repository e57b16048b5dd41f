"""Lossy and slow links: tracking and goal time against packet loss and one-way latency.

Runs static scenarios through the lockstep simulation (:func:`companion.simulate.run_simulation`)
with the companion link impaired by the simulator (``SimOptions.loss``, ``latency_s``: each
direction), at every latency x loss of the grid, with the companion's latency compensation
(``loop.latency_compensation``) on and off side by side in one run, seeds 0..N-1, in a process
pool. Per row and setting: runs, goal reached, collisions, mean goal time, the mean of the
runs' cross-track RMS against the route's centre line (``route_cross_track_rms_m``, the
simulator's truth: the centre's distance from the nearest leg while moving, before the goal;
it includes the offsets an avoidance takes on purpose) and against the path the companion
was following (``cross_track_rms_m``), and the mean mission download time.

``python bench/links.py [--scenarios paper-fig13,hairpin] [--seeds 5] [--workers 2]``
prints the tables and writes them to bench/RESULTS.md (section ``links``, a subsection of
"Reliability (issue 9)" at the end of the file).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.append(str(Path(__file__).parent))  # _results; after the repository (bench/sitl.py)
sys.path.insert(0, str(ROOT))

from _results import RELIABILITY, markdown_table, write_section  # noqa: E402

LATENCIES_MS = (0, 50, 150, 300)
LOSSES = (0.0, 0.1, 0.3)


def run_one(task: tuple[str, int, float, float, bool]) -> dict:
    """One lockstep run: (scenario, seed, latency ms, loss, compensation) -> its figures."""
    from companion.config import Config
    from companion.mission.scenario import load_scenario
    from companion.simulate import run_simulation

    name, seed, latency_ms, loss, comp = task
    config = Config()
    config = dataclasses.replace(
        config, loop=dataclasses.replace(config.loop, latency_compensation=comp)
    )
    scenario = load_scenario(ROOT / "configs" / "scenarios" / f"{name}.toml")
    t0 = time.perf_counter()
    rep = run_simulation(
        scenario,
        config,
        seed=seed,
        loss=loss,
        latency_s=latency_ms / 1000.0,
    ).report
    return {
        "task": task,
        "reached": rep["reached_goal"],
        "goal_s": rep["goal_time_s"],
        "collisions": rep["collisions"],
        "route_xt": rep["route_cross_track_rms_m"],
        "path_xt": rep["cross_track_rms_m"],
        "download_s": rep["mission_download_s"],
        "rtt_s": rep["link_round_trip_s"],
        "wall_s": time.perf_counter() - t0,
    }


def _mean(values) -> float:
    vals = [v for v in values if v is not None]
    return statistics.fmean(vals) if vals else float("nan")


def _cell(runs: list[dict]) -> list[object]:
    reached = sum(r["reached"] for r in runs)
    return [
        f"{reached}/{len(runs)}",
        sum(r["collisions"] for r in runs),
        _mean(r["goal_s"] for r in runs),
        _mean(r["route_xt"] for r in runs),
        _mean(r["path_xt"] for r in runs),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="paper-fig13,hairpin")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    names = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    tasks = [
        (name, seed, lat, loss, comp)
        for name in names
        for lat in LATENCIES_MS
        for loss in LOSSES
        for comp in (True, False)
        for seed in range(args.seeds)
    ]
    wall0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(run_one, tasks, chunksize=2))
    wall = time.perf_counter() - wall0
    by: dict[tuple, list[dict]] = {}
    for r in results:
        name, _seed, lat, loss, comp = r["task"]
        by.setdefault((name, lat, loss, comp), []).append(r)

    headers = ["latency ms", "loss"]
    for which in ("on", "off"):
        headers += [
            f"goal ({which})",
            f"collisions ({which})",
            f"goal time s ({which})",
            f"route xtrack RMS m ({which})",
            f"path xtrack RMS m ({which})",
        ]
    headers += ["download s (on)", "download s (off)"]
    parts = [
        f"`python bench/links.py --scenarios {','.join(names)} --seeds {args.seeds}` "
        f"({len(tasks)} lockstep runs, {wall:.0f} s wall with {args.workers} workers). "
        "Latency is one-way, added to every packet in each direction; loss drops that "
        "share of packets, each direction. (on) / (off): `loop.latency_compensation`. "
        "Means over seeds 0-"
        f"{args.seeds - 1}: goal time over the runs that reached the goal; route xtrack: "
        "the simulator's RMS distance of the centre from the route's centre line (includes "
        "the planned detours around obstacles); path xtrack: from the path being followed; "
        "download: first MISSION_REQUEST_LIST to the last item.",
    ]
    for name in names:
        rows = []
        for lat in LATENCIES_MS:
            for loss in LOSSES:
                row: list[object] = [lat, f"{loss:.0%}"]
                for comp in (True, False):
                    row += _cell(by[(name, lat, loss, comp)])
                row += [
                    _mean(r["download_s"] for r in by[(name, lat, loss, True)]),
                    _mean(r["download_s"] for r in by[(name, lat, loss, False)]),
                ]
                rows.append(row)
        parts += ["", f"`{name}`:", "", markdown_table(headers, rows)]
    body = "\n".join(parts) + "\n"
    if args.no_write:
        print(body)
    else:
        write_section("links", "Lossy and slow links (issue 9)", body, level=3, parent=RELIABILITY)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
