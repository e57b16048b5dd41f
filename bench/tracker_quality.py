"""How well the obstacle map tracks the held-out worlds' movers, against the simulator's truth.

The held-out collision counts are noisy: a change to the tracker moves 20-30 runs each
way of 1020, so a gain of a few runs cannot be seen (bench/heldout.py). These figures
are the tracker's own, averaged over every mover of every world, and move much less
from run to run: a low-noise proxy to steer tracker changes by, before the collision
counts judge them.

Per class, over hybrid runs of the 510 held-out worlds (``companion.simulate``'s
``moving_obstacles`` report: tracks and movers matched one to one each step, a track
being a mover's only while its centre is within the mover's radius + 2 m of the
mover's true centre):

* movers, and the share of them ever seen, and ever judged moving;
* the delay from first sight to "moving", p50 and p90, s;
* the RMS error of the tracks' velocity while judged moving, p50 and p90 over movers, m/s;
* phantom movers: track-seconds per run of tracks judged moving with no true mover
  within its radius + 2 m (the report's ``phantom_moving_track_s``), s.

    python bench/tracker_quality.py [--jobs 2] [--seed S] [--set SEC.FIELD=VALUE]
                                    [--classes orbiter,fig19] [--no-write]

Writes the section "Tracker quality" of bench/RESULTS.md unless ``--no-write``.
"""

from __future__ import annotations

import argparse
import sys
import time
from multiprocessing import Pool
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != REPO / "bench"]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from bench._results import markdown_table, write_section  # noqa: E402


def run_one(job: tuple[str, str, int | None, list]) -> dict:
    """One hybrid run of a world: the report's mover statistics and phantom movers."""
    set_name, path, seed, sets = job
    import logging

    logging.getLogger("companion").setLevel(logging.ERROR)
    from companion.mission.scenario import load_scenario
    from companion.runs.sweep import override_configs
    from companion.simulate import run_simulation

    scenario = load_scenario(path)
    config = override_configs(sets)[0][1]
    rep = run_simulation(scenario, config, seed=seed).report
    return {
        "set": set_name,
        "name": scenario.name,
        "movers": rep["moving_obstacles"],
        "phantom_s": rep["phantom_moving_track_s"],
        "collisions": int(rep["collisions"]),
    }


def table(rows: list[dict]) -> str:
    """Per class and in all: the figures listed in the module notes."""
    from bench.moving import class_of

    def pct(xs, q):
        return round(float(np.percentile(xs, q)), 2) if xs else "-"

    headers = [
        "class",
        "worlds",
        "movers",
        "seen",
        "judged moving",
        "delay to moving p50 s",
        "p90 s",
        "velocity error RMS p50 m/s",
        "p90 m/s",
        "phantom movers s per run",
    ]
    body = []
    classes = sorted({class_of(r["name"]) for r in rows})
    for c in [*classes, None]:
        rs = [r for r in rows if c is None or class_of(r["name"]) == c]
        ms = [m for r in rs for m in r["movers"]]
        seen = [m for m in ms if m["first_seen_s"] is not None]
        delay = [m["delay_to_moving_s"] for m in ms if m["delay_to_moving_s"] is not None]
        err = [m["velocity_error_rms_m_s"] for m in ms if m["velocity_error_rms_m_s"] is not None]
        body.append(
            [
                c or "**all**",
                len(rs),
                len(ms),
                f"{len(seen) / max(len(ms), 1):.0%}",
                f"{len(delay) / max(len(seen), 1):.0%}",
                pct(delay, 50),
                pct(delay, 90),
                pct(err, 50),
                pct(err, 90),
                round(float(np.mean([r["phantom_s"] for r in rs])), 2) if rs else "-",
            ]
        )
    return markdown_table(headers, body)


def of_classes(worlds: list[tuple[str, Path]], classes: str) -> list[tuple[str, Path]]:
    """The worlds (set, path) of the comma-separated ``classes`` ("": all of them)."""
    from bench.moving import class_of

    if not classes:
        return worlds
    keep = set(classes.split(","))
    unknown = keep - {class_of(p.stem) for _, p in worlds}
    if unknown:
        raise SystemExit(f"--classes: no held-out world of class {', '.join(sorted(unknown))}")
    return [(s, p) for s, p in worlds if class_of(p.stem) in keep]


def main(argv=None) -> int:
    from bench.heldout import AVOID_SECTION, GEN_SEEDS, _parse_sets, world_sets

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=None, help="simulator seed (default: each world's)")
    ap.add_argument("--cache", type=Path, default=REPO / "out" / "heldout")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    ap.add_argument(
        "--classes", default="", help="comma-separated classes only (e.g. orbiter,fig19)"
    )
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    sets = _parse_sets(args.set)
    worlds = world_sets(args.cache, GEN_SEEDS, 40, 30)
    worlds = of_classes(worlds, args.classes)
    jobs = [(s, str(p), args.seed, sets) for s, p in worlds]
    t0 = time.perf_counter()
    with Pool(args.jobs) as pool:
        rows = pool.map(run_one, jobs, chunksize=1)
    wall = time.perf_counter() - t0
    body = table(rows) + (
        f"\n\n{len(worlds)} held-out worlds of bench/heldout.py, hybrid, simulator seed "
        + ("each world's own" if args.seed is None else str(args.seed))
        + (f", with `--set {' --set '.join(args.set)}`" if args.set else "")
        + f"; {len(rows)} runs in {wall:.0f} s wall on {args.jobs} processes "
        f"({sum(r['collisions'] > 0 for r in rows)} of them collided)."
    )
    if args.no_write or args.classes:  # a subset is never written as the section
        print(body)
    else:
        write_section(
            "tracker_quality",
            "Tracker quality on the held-out worlds (bench/tracker_quality.py)",
            body,
            level=3,
            parent=AVOID_SECTION,
        )
        print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
