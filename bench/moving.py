"""Outcomes on the generated moving-obstacle scenarios (configs/scenarios/moving), per mode.

Runs every scenario through the lockstep simulation (``companion.simulate``) with
avoidance ``none``, ``static`` and ``hybrid``, and tabulates, per mode and per
class: runs, goals reached, runs with a collision, collisions in all, and the
median of the least body-to-obstacle clearance. The figures come from the
simulator's ground truth; they do not depend on the machine (only the wall
time does). Runs through the ``companion sweep`` engine
(:func:`companion.runs.sweep.run_tasks`) in ``--jobs`` processes (default 2).

    python bench/moving.py [--jobs 2] [--modes none,static,hybrid] [--dir DIR]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# bench/ itself must not be on the path: bench/sitl.py would shadow the sitl package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != REPO / "bench"]
sys.path.insert(0, str(REPO))

from bench._results import markdown_table, write_section  # noqa: E402
from companion.mission.scenario import load_scenario  # noqa: E402
from companion.runs import sweep  # noqa: E402

MOVING = REPO / "configs" / "scenarios" / "moving"


def class_of(name: str) -> str:
    """The class of a generated world from its name (``moving-<class>-NNN``)."""
    return name.removeprefix("moving-").rsplit("-", 1)[0]


def _row(label: str, rows: list[dict]) -> list[object]:
    clear = [r["min_clearance_m"] for r in rows if r["min_clearance_m"] is not None]
    return [
        label,
        len(rows),
        sum(r["reached_goal"] for r in rows),
        sum(r["collisions"] > 0 for r in rows),
        sum(r["collisions"] for r in rows),
        f"{statistics.median(clear):.2f}" if clear else "-",
    ]


def run(directory: Path, modes: list[str], jobs: int) -> str:
    paths = sorted(directory.glob("*.toml"))
    tasks = sweep.make_tasks(
        [(str(p), load_scenario(p)) for p in paths],
        seeds=None,  # each scenario's own seed
        modes=modes,
        combos=sweep.override_configs([]),  # Config() defaults
    )
    t0 = time.perf_counter()
    rows = sweep.run_tasks(tasks, workers=jobs)
    wall = time.perf_counter() - t0
    results = [r for r in rows if not r["error"]]
    failed = [f"{r['scenario']} {r['mode']}: {r['error']}" for r in rows if r["error"]]
    headers = [
        "mode",
        "runs",
        "goal",
        "runs with a collision",
        "collisions",
        "median min clearance m",
    ]
    body = [
        markdown_table(headers, [_row(m, [r for r in results if r["mode"] == m]) for m in modes])
    ]
    classes = sorted({class_of(r["scenario"]) for r in results})
    per_class = []
    for c in classes:
        row: list[object] = [c, sum(1 for p in paths if class_of(p.stem) == c)]
        for m in modes:
            rs = [r for r in results if r["mode"] == m and class_of(r["scenario"]) == c]
            row.append(
                f"{sum(r['reached_goal'] for r in rs)} / {sum(r['collisions'] > 0 for r in rs)}"
            )
        per_class.append(row)
    body.append(
        "Per class, goal reached / runs with a collision:\n\n"
        + markdown_table(["class", "scenarios", *modes], per_class)
    )
    hit = sorted({r["scenario"] for r in results if r["collisions"] > 0 and r["mode"] == modes[-1]})
    body.append(
        f"{len(paths)} scenarios from `{directory.relative_to(REPO)}` "
        "(`python -m companion.worlds.generate --out configs/scenarios/moving --count 64 "
        "--seed 0`), each solvable with full knowledge and fair to the sensor "
        "(`companion.worlds.check`); `Config()` defaults; one lockstep run per scenario and "
        f"mode; {jobs} processes, {wall:.0f} s wall in all. A collision counts the contacts of "
        "the body with an obstacle (simulator truth). "
        f"Colliding under `{modes[-1]}`: {', '.join(hit) if hit else 'none'}. "
        f"Runs that failed (not counted above): {'; '.join(failed) if failed else 'none'}."
    )
    return "\n\n".join(body)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--dir", type=Path, default=MOVING, help="scenario directory")
    ap.add_argument("--modes", default="none,static,hybrid", help="comma-separated modes")
    ap.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    args = ap.parse_args()
    body = run(args.dir.resolve(), [m for m in args.modes.split(",") if m], args.jobs)
    write_section("moving", "Generated moving-obstacle scenarios (bench/moving.py)", body)


if __name__ == "__main__":
    main()
