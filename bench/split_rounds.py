"""Obstacle-map update time against ``obstacles.max_split_rounds``, side by side.

Per world, one lockstep run (:func:`companion.simulate.run_simulation`, hybrid) per
setting, the settings alternated and the whole repeated ``--repeat`` times; every
``ObstacleMap.update`` call (one per scan, 10 Hz) is timed in-process with
``perf_counter``. Worlds: ``bench/loop.py``'s dense fields of off-path posts (10 and 50
in the sensor's view), a pinch world (walls of posts) and the paper's Fig. 13.

Run from the repository root: ``.venv/bin/python bench/split_rounds.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._results import markdown_table, write_section  # noqa: E402
from bench.loop import view_scenario  # noqa: E402
from companion.config import Config  # noqa: E402
from companion.mission.scenario import load_scenario  # noqa: E402
from companion.simulate import run_simulation  # noqa: E402


def _worlds():
    return [
        ("view-50 seed 0 (bench/loop.py)", view_scenario(50, 0)),
        ("view-10 seed 0 (bench/loop.py)", view_scenario(10, 0)),
        (
            "moving-pinch-003",
            load_scenario(ROOT / "configs/scenarios/moving/moving-pinch-003.toml"),
        ),
        ("paper-fig13", load_scenario(ROOT / "configs/scenarios/paper-fig13.toml")),
    ]


def update_times(scenario, rounds: int) -> list[float]:
    """Wall time of every obstacle-map update of one hybrid run, s."""
    base = Config()
    config = dataclasses.replace(
        base, obstacles=dataclasses.replace(base.obstacles, max_split_rounds=rounds)
    ).with_vehicle(scenario.vehicle)
    times: list[float] = []

    def timed(app) -> None:
        update = app.obstacle_map.update

        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return update(*args, **kwargs)
            finally:
                times.append(time.perf_counter() - t0)

        app.obstacle_map.update = wrapper

    run_simulation(scenario, config, avoidance="hybrid", inject=timed)
    return times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", default="2,6", help="settings compared (comma-separated)")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    settings = [int(x) for x in args.rounds.split(",")]
    worlds = _worlds()
    got: dict[tuple[str, int], list[float]] = {}
    for _ in range(args.repeat):
        for name, scenario in worlds:
            for rounds in settings:
                got.setdefault((name, rounds), []).extend(update_times(scenario, rounds))
    rows = []
    for (name, rounds), times in got.items():
        ms = 1e3 * np.asarray(times)
        rows.append([name, rounds, ms.size, float(np.median(ms)), float(np.percentile(ms, 99))])
    body = (
        "Every `ObstacleMap.update` (one per 10 Hz scan) of hybrid lockstep runs, timed "
        f"in-process; the settings alternated, {args.repeat} repeats pooled.\n\n"
        + markdown_table(["world", "split rounds", "scans", "map update p50 ms", "p99 ms"], rows)
    )
    write_section(
        "split_rounds",
        "Obstacle-map update against split rounds (bench/split_rounds.py)",
        body,
        level=3,
        parent="Moving obstacles: hybrid, static, none and ORCA (bench/avoid.py)",
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
