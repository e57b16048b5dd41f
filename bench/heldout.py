"""Held-out moving-obstacle worlds at two simulator seeds: is a change better, or noise?

The held-out set is not shipped and no one tunes on it: 40 worlds for each generator
seed of ``--gen-seeds`` (default 7, 11, 31, 41, 51, 61, 71, 81, 91, 101, 111, 121: the
ten classes of :mod:`companion.worlds.generate`, each world checked solvable and fair)
and ``--pinch-count`` (30) pinch-only worlds of seed 21, 510 in all. They are generated
into ``--cache`` (default ``out/heldout``) unless already there. Every world is driven
under ``--avoidance hybrid`` twice: at its own simulator seed, and at ``--other-seed``
(777; the same world, other sensor, fix and heading noise). The table gives, per class:
worlds, runs with a collision at the own seed, at the other seed, at both and at either,
goal missed, and runs leaving the corridor by more than 0.3 m.

About one run in sixteen collides, and few worlds collide at both seeds: the count over
510 runs moves by about 5 (one standard deviation) with the noise alone. To compare two
versions, run this from each checkout with ``--json``, then ``--compare A.json B.json``:
the totals of both and every world whose outcome changed.

    python bench/heldout.py [--jobs 2] [--other-seed 777] [--set SEC.FIELD=VALUE]
                            [--json OUT.json] [--no-write]
    python bench/heldout.py --compare A.json B.json

Figures do not depend on the machine (lockstep runs); the wall time does. Writes the
section "Held-out worlds at two seeds" of bench/RESULTS.md unless ``--no-write``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# bench/ itself must not be on the path: bench/sitl.py would shadow the sitl package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != REPO / "bench"]
sys.path.insert(0, str(REPO))

from bench._results import markdown_table, write_section  # noqa: E402

GEN_SEEDS = (7, 11, 31, 41, 51, 61, 71, 81, 91, 101, 111, 121)
PINCH_SEED = 21
#: the RESULTS.md section the held-out tables go under
AVOID_SECTION = "Moving obstacles: hybrid, static, none and ORCA (bench/avoid.py)"
HEADERS = [
    "class",
    "worlds",
    "collide, own seed",
    "collide, other seed",
    "collide at both",
    "collide at either",
    "goal missed (of 2 runs each)",
    "leaving the corridor > 0.3 m (of 2 runs each)",
]


def world_sets(cache: Path, gen_seeds, count: int, pinch_count: int) -> list[tuple[str, Path]]:
    """``(set name, world file)`` of the held-out set, generated into ``cache`` if missing."""
    from companion.worlds.generate import generate

    plan = [(f"s{s}", s, count, None) for s in gen_seeds]
    if pinch_count > 0:
        plan.append((f"pinch{PINCH_SEED}", PINCH_SEED, pinch_count, ("pinch",)))
    out = []
    for name, seed, n, classes in plan:
        d = cache / f"{name}-n{n}"
        files = sorted(d.glob("*.toml"))
        if len(files) != n:
            generate(d, n, seed, classes)
            files = sorted(d.glob("*.toml"))
        out += [(name, f) for f in files]
    return out


def drive(worlds: list[tuple[str, Path]], jobs: int, sets, seed: int | None) -> list[dict]:
    """One hybrid run per world (``seed``: the simulator seed of all; None: each world's):
    :func:`bench.avoid.run_companion`'s row, with the world's set."""
    from bench.avoid import run_companion

    rows = run_companion([p for _, p in worlds], ["hybrid"], jobs, sets, seed=seed)
    return [{"set": s, **r} for (s, _), r in zip(worlds, rows, strict=True)]


def table(own: list[dict], other: list[dict]) -> str:
    """Per class and in all: the outcomes at the two seeds, world by world."""
    from bench.moving import class_of

    pairs: dict[str, list[tuple[dict, dict]]] = {}
    for a, b in zip(own, other, strict=True):
        pairs.setdefault(class_of(a["name"]), []).append((a, b))
    every = [p for ps in pairs.values() for p in ps]

    def row(label, ps):
        hit_a = [a["collisions"] > 0 for a, _ in ps]
        hit_b = [b["collisions"] > 0 for _, b in ps]
        missed = sum((not a["reached_goal"]) + (not b["reached_goal"]) for a, b in ps)
        wide = sum((a["excursion_m"] > 0.3) + (b["excursion_m"] > 0.3) for a, b in ps)
        return [
            label,
            len(ps),
            sum(hit_a),
            sum(hit_b),
            sum(x and y for x, y in zip(hit_a, hit_b, strict=True)),
            sum(x or y for x, y in zip(hit_a, hit_b, strict=True)),
            missed,
            wide,
        ]

    rows = [row(c, ps) for c, ps in sorted(pairs.items())]
    rows.append(row("**all**", every))
    return markdown_table(HEADERS, rows)


def totals(runs: dict) -> str:
    """One line: collisions at each seed and in all, goal missed, excursions."""
    parts = []
    for key in ("own", "other"):
        rs = runs[key]
        parts.append(f"{key} seed: {sum(r['collisions'] > 0 for r in rs)} collide")
    all_runs = runs["own"] + runs["other"]
    hits = sum(r["collisions"] > 0 for r in all_runs)
    missed = sum(not r["reached_goal"] for r in all_runs)
    wide = sum(r["excursion_m"] > 0.3 for r in all_runs)
    return (
        f"{'; '.join(parts)}; {hits} of {len(all_runs)} runs in all, goal missed {missed}, "
        f"leaving the corridor > 0.3 m {wide}"
    )


def compare(a: dict, b: dict) -> str:
    """The totals of two ``--json`` files and every run whose outcome changed."""
    lines = [f"A {a.get('label', '')}: {totals(a)}", f"B {b.get('label', '')}: {totals(b)}"]
    for key in ("own", "other"):
        ka = {(r["set"], r["name"]): r for r in a[key]}
        kb = {(r["set"], r["name"]): r for r in b[key]}
        if ka.keys() != kb.keys():
            raise SystemExit(f"the two files hold different worlds ({key} seed)")
        for k in sorted(ka):
            x, y = ka[k], kb[k]
            changed = [
                f"{what} {f(x)} -> {f(y)}"
                for what, f in (
                    ("collisions", lambda r: r["collisions"]),
                    ("goal", lambda r: r["reached_goal"]),
                    ("excursion > 0.3 m", lambda r: r["excursion_m"] > 0.3),
                )
                if f(x) != f(y)
            ]
            if changed:
                lines.append(f"{key} seed  {k[0]}/{k[1]}: " + ", ".join(changed))
    return "\n".join(lines)


def _parse_sets(items: list[str]) -> list[tuple[str, list]]:
    """``--set`` as ``companion sweep`` reads it (:func:`companion.runs.sweep.parse_sets`),
    one value per field: the table pairs each world's two runs."""
    from companion.runs.sweep import parse_sets

    sets = parse_sets(items)
    for key, values in sets:
        if len(values) != 1:
            raise SystemExit(f"--set {key}: one value here (run once per value)")
    return sets


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--gen-seeds", default=",".join(map(str, GEN_SEEDS)))
    ap.add_argument("--count", type=int, default=40, help="worlds per generator seed")
    ap.add_argument("--pinch-count", type=int, default=30, help="pinch-only worlds (seed 21)")
    ap.add_argument("--other-seed", type=int, default=777)
    ap.add_argument("--cache", type=Path, default=REPO / "out" / "heldout")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    ap.add_argument("--json", type=Path, help="keep every run here (for --compare)")
    ap.add_argument("--label", default="", help="a name for this run in --json / --compare")
    ap.add_argument("--no-write", action="store_true", help="do not write bench/RESULTS.md")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("A.json", "B.json"))
    args = ap.parse_args(argv)
    if args.compare:
        a, b = (json.loads(p.read_text()) for p in args.compare)
        print(compare(a, b))
        return 0
    gen_seeds = [int(x) for x in args.gen_seeds.split(",") if x.strip()]
    sets = _parse_sets(args.set)
    worlds = world_sets(args.cache, gen_seeds, args.count, args.pinch_count)
    t0 = time.perf_counter()
    runs = {
        "label": args.label,
        "sets": args.set,
        "own": drive(worlds, args.jobs, sets, None),
        "other": drive(worlds, args.jobs, sets, args.other_seed),
    }
    wall = time.perf_counter() - t0
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(runs, indent=1))
    body = (
        table(runs["own"], runs["other"])
        + f"\n\n{len(worlds)} held-out worlds (generator seeds {', '.join(map(str, gen_seeds))}"
        + f" x {args.count}"
        + (f", and {args.pinch_count} pinch-only of seed {PINCH_SEED}" if args.pinch_count else "")
        + f"), hybrid at each world's own simulator seed and at seed {args.other_seed}"
        + (f", with `--set {' --set '.join(args.set)}`" if args.set else "")
        + f"; {2 * len(worlds)} runs in {wall:.0f} s wall on {args.jobs} processes. "
        + totals(runs)
        + "."
    )
    if args.no_write:
        print(body)
        hits = [
            f"{r['set']}/{r['name']}" for k in ("own", "other") for r in runs[k] if r["collisions"]
        ]
        print("collided:", ", ".join(hits) or "none")
    else:
        write_section(
            "heldout",
            "Held-out worlds at two seeds (bench/heldout.py)",
            body,
            level=3,
            parent=AVOID_SECTION,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
