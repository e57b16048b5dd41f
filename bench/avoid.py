"""Moving obstacles: the companion's modes against ORCA, one run over the same set.

The set: every generated world in configs/scenarios/moving (64, ten classes, each
checked solvable and fair by :mod:`companion.worlds`) plus the shipped
``paper-fig20``. Each is driven

* by the companion in lockstep with the simulator (``companion sweep``'s engine,
  :mod:`companion.runs.sweep`, one process per run) under
  ``--avoidance hybrid`` (static planner + velocity-obstacle manoeuvre),
  ``static`` (movers frozen where seen, replanned) and ``none`` (the centre line);
* by ORCA (RVO2 through the ``pyrvo`` package, :mod:`bench.orca_peer`), the peer a
  roboticist would try first, driving the same vehicle within the same limits as
  the only reciprocating agent (movers are agents whose state is set each step),
  twice: with the same sensor sector, and with every obstacle known exactly. ORCA
  is given true positions and velocities (no tracker, no pose noise, no link), so
  its figures are an upper bound for a peer on this sensor.

Per mode: collision rate (runs with a collision, Wilson 95 % interval), goal rate,
mean time to goal, median least clearance (body rectangle to circle, from the
truth), runs leaving the corridor by more than 0.3 m. A last row drives hybrid over the
same worlds with one other simulator seed (``--other-seed``, 777) instead of each world's
own: the shipped worlds were made clean at their own seeds, and the noise alone changes
which of them collide. Then the decision time of
the velocity-obstacle manoeuvre at 1, 5, 20 and 50 tracked obstacles
(:mod:`bench.avoid_decision`, in-process). Figures other than times do not depend
on the machine.

    python bench/avoid.py [--jobs 2] [--quick]

Needs ``pip install -e '.[bench]'`` for ORCA (the ORCA rows are left out, and
say so, without it).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# bench/ itself must not be on the path: bench/sitl.py would shadow the sitl package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != REPO / "bench"]
sys.path.insert(0, str(REPO))

from bench._results import markdown_table, write_section  # noqa: E402
from companion.runs.sweep import wilson_interval  # noqa: E402

SETS = [*sorted((REPO / "configs" / "scenarios" / "moving").glob("*.toml"))]
SETS.append(REPO / "configs" / "scenarios" / "paper-fig20.toml")
MODES = ("hybrid", "static", "none", "orca-sensor", "orca-exact")


def _from_row(row: dict) -> dict:
    """The fields of a ``companion sweep`` row this table needs."""
    return {
        "name": row["scenario"],
        "mode": row["mode"],
        "collisions": int(row["collisions"]),
        "reached_goal": bool(row["reached_goal"]),
        "goal_time_s": row["goal_time_s"],
        "min_clearance_m": row["min_clearance_m"],
        "excursion_m": float(row.get("max_corridor_excursion_m") or 0.0),
        "wall_s": row["wall_time_s"],
    }


def run_companion(
    paths: list[Path],
    modes: list[str],
    jobs: int,
    sets: list[tuple[str, list]] = (),
    seed: int | None = None,
) -> list[dict]:
    """The companion's runs through ``companion sweep``'s engine (local processes);
    ``sets``: ``--set`` style overrides, e.g. ``[("avoid_orbits.enabled", [False])]``;
    ``seed``: the simulator seed of every run (``None``: each world's own)."""
    from companion.mission.scenario import load_scenario
    from companion.runs import sweep

    tasks = sweep.make_tasks(
        [(str(p), load_scenario(p)) for p in paths],
        seeds=None if seed is None else [seed],
        modes=modes,
        combos=sweep.override_configs(list(sets)),  # Config() defaults, or overridden
    )
    rows = sweep.run_tasks(tasks, workers=jobs)
    failed = [f"{r['scenario']} {r['mode']}: {r['error']}" for r in rows if r["error"]]
    if failed:
        raise SystemExit("runs failed:\n" + "\n".join(failed))
    return [_from_row(r) for r in rows]


def run_one(job: tuple[str, str]) -> dict:
    """One ORCA run (the peer is not a companion run, so not a sweep task)."""
    path, mode = job
    import logging

    logging.getLogger("companion").setLevel(logging.ERROR)  # the runs' stop reasons
    from companion.mission.scenario import load_scenario

    scenario = load_scenario(path)
    t0 = time.perf_counter()
    from bench.orca_peer import run_orca

    rep = run_orca(scenario, sensing=mode.removeprefix("orca-"))
    return {
        "name": scenario.name,
        "mode": mode,
        "collisions": int(rep["collisions"]),
        "reached_goal": bool(rep["reached_goal"]),
        "goal_time_s": rep["goal_time_s"],
        "min_clearance_m": rep["min_clearance_m"],
        "excursion_m": float(rep.get("max_corridor_excursion_m") or 0.0),
        "wall_s": time.perf_counter() - t0,
    }


def _row(mode: str, rows: list[dict]) -> list[object]:
    n = len(rows)
    hit = sum(r["collisions"] > 0 for r in rows)
    goal = sum(r["reached_goal"] for r in rows)
    lo, hi = wilson_interval(hit, n)
    times = [r["goal_time_s"] for r in rows if r["goal_time_s"] is not None]
    clear = [r["min_clearance_m"] for r in rows if r["min_clearance_m"] is not None]
    return [
        mode,
        n,
        f"{hit / n:.1%} ({hit}) [{lo:.1%}, {hi:.1%}]",
        f"{goal / n:.1%}",
        f"{statistics.mean(times):.1f}" if times else "-",
        f"{statistics.median(clear):.2f}" if clear else "-",
        sum(r["excursion_m"] > 0.3 for r in rows),
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="fewer decision-time repetitions")
    ap.add_argument(
        "--heldout-seeds",
        default="7,11,21",
        help="also run hybrid on worlds generated with these seeds (not shipped); '': skip",
    )
    ap.add_argument("--heldout-count", type=int, default=40)
    ap.add_argument(
        "--other-seed",
        type=int,
        default=777,
        help="also run hybrid on the shipped worlds with this simulator seed instead of "
        "each world's own (sensor and fix noise differ; the worlds do not); -1: skip",
    )
    args = ap.parse_args(argv)
    modes = list(MODES)
    note = ""
    try:
        import pyrvo  # noqa: F401
    except ImportError:
        modes = [m for m in modes if not m.startswith("orca")]
        note = "\n\nORCA rows left out: pyrvo is not installed (`pip install -e '.[bench]'`)."
    t0 = time.perf_counter()
    ours = [m for m in modes if not m.startswith("orca")]
    results = run_companion(SETS, ours, args.jobs)
    peers = [(str(p), m) for m in modes if m.startswith("orca") for p in SETS]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        results += list(pool.map(run_one, peers, chunksize=2))
    wall = time.perf_counter() - t0
    jobs = results
    by = {m: [r for r in results if r["mode"] == m] for m in modes}
    headers = [
        "mode",
        "runs",
        "runs with a collision [Wilson 95 %]",
        "goal reached",
        "mean time to goal s",
        "median min clearance m",
        "runs leaving the corridor > 0.3 m",
    ]
    table = [_row(m, by[m]) for m in modes]
    hybrid_hits = sorted(r["name"] for r in by["hybrid"] if r["collisions"] > 0)
    other = ""
    if args.other_seed >= 0:
        # the shipped worlds were made clean at their own seeds: the same worlds with
        # other noise say how much of that is the seed
        again = run_companion(SETS, ["hybrid"], args.jobs, seed=args.other_seed)
        table.append(_row(f"hybrid, simulator seed {args.other_seed}", again))
        hits = sorted(r["name"] for r in again if r["collisions"] > 0)
        other = (
            f" With simulator seed {args.other_seed} for every world instead of its own "
            f"(the same worlds; other sensor, fix and heading noise), hybrid collided in: "
            f"{', '.join(hits) or 'none'}."
        )
    body = markdown_table(headers, table)
    body += (
        f"\n\n{len(SETS)} worlds (configs/scenarios/moving and paper-fig20), "
        f"{len(jobs)} runs in {wall:.0f} s wall on {args.jobs} processes. "
        f"Collided under hybrid: {', '.join(hybrid_hits) or 'none'}." + other + note
    )
    # the ablations, one feature off each: (row label, --set overrides)
    offs = [
        ("hybrid, orbits off", [("avoid_orbits.enabled", [False])]),
        ("hybrid, narrow passages off", [("planner.narrow_room_m", [0.0])]),
    ]
    ablation = [
        ("shipped", _row(label, run_companion(SETS, ["hybrid"], args.jobs, off)))
        for label, off in offs
    ]
    pooled = []  # every held-out run, for the table by class
    for seed in [int(x) for x in args.heldout_seeds.split(",") if x.strip()]:
        import tempfile

        from companion.worlds.generate import generate

        with tempfile.TemporaryDirectory() as tmp:
            generate(Path(tmp), args.heldout_count, seed)
            held = sorted(Path(tmp).glob("*.toml"))
            got = run_companion(held, ["hybrid"], args.jobs)
            ablation += [
                (f"seed {seed}", _row(label, run_companion(held, ["hybrid"], args.jobs, off)))
                for label, off in offs
            ]
        pooled += got
        hits = sorted(r["name"] for r in got if r["collisions"] > 0)
        body += (
            f"\n\nHeld out: {len(got)} worlds generated with `--seed {seed}` "
            "(the same classes, not shipped), hybrid:\n\n"
            + markdown_table(headers, [_row("hybrid (held out)", got)])
            + f"\n\nCollided: {', '.join(hits) or 'none'}."
        )
    if pooled:
        body += (
            f"\n\nHeld out by class, the {len(pooled)} held-out runs above pooled "
            "(hybrid; where the collisions are):\n\n" + _by_class(pooled, headers)
        )
    body += (
        "\n\nAblations, the same worlds: hybrid with the orbit prediction off "
        "(`--set avoid_orbits.enabled=false`), and with no narrow-passage speed limit "
        "(`--set planner.narrow_room_m=0`):\n\n"
        + markdown_table(["set"] + headers, [[name, *row] for name, row in ablation])
    )
    from bench.avoid_decision import HEADERS, measure
    from bench.avoid_decision import _row as decision_row

    reps = 200 if args.quick else 2000
    timing = [decision_row(measure(n, reps)) for n in (1, 5, 20, 50)]
    body += (
        "\n\nDecision time of the velocity-obstacle manoeuvre (in-process, default 7 x 21 "
        f"grid, {reps} decisions over 64 seeded scenes per row):\n\n"
        + markdown_table(HEADERS, timing)
    )
    body += "\n\n" + _orbit_fit_times(reps)
    write_section("avoid", "Moving obstacles: hybrid, static, none and ORCA (bench/avoid.py)", body)
    return 0


def _by_class(rows: list[dict], headers: list[str]) -> str:
    """The runs grouped by scenario class (``moving-<class>-NNN``), one row each."""
    from bench.moving import class_of

    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(class_of(r["name"]), []).append(r)
    table = [[cls, *_row("hybrid", g)[1:]] for cls, g in sorted(groups.items())]
    return markdown_table(["class", *headers[1:]], table)


def _orbit_fit_times(reps: int) -> str:
    """Cost of the orbit test per moving track and step (companion.avoid.orbits), in-process."""
    import time

    import numpy as np

    from companion.avoid.orbits import OrbitParams, fit_orbit

    p = OrbitParams()
    t = np.arange(int(p.window_s / 0.05)) * 0.05  # the window at the 20 Hz control rate
    rng = np.random.default_rng(0)
    a = 0.3 + 0.5 * t
    cases = {
        "orbiter (6 m circle, 0.5 rad/s)": np.column_stack([6 * np.cos(a), 6 * np.sin(a)]),
        "straight mover (3 m/s, 3 cm noise)": np.column_stack([3 * t, 0.5 * t])
        + rng.normal(0.0, 0.03, (len(t), 2)),
    }
    rows = []
    for name, xy in cases.items():
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fit = fit_orbit(t, xy, p)
            times.append(time.perf_counter() - t0)
        us = 1e6 * np.array(times)
        rows.append([name, fit.status.value, float(np.median(us)), float(np.percentile(us, 99))])
    return (
        f"Orbit test per moving track and control step ({len(t)} centres, {reps} fits): "
        "at 20 moving tracks, 20 x these per step on top of the decision.\n\n"
        + markdown_table(["track", "verdict", "p50 us", "p99 us"], rows)
    )


if __name__ == "__main__":
    raise SystemExit(main())
