"""A longer fuzz run over every parser of outside input: cases run and failures, per parser.

The same targets, seeds and mutations as ``tests/fuzz`` (``tests/fuzz/_targets.py``),
driven by a seeded ``random.Random`` rather than hypothesis so that every case
counts: byte mutations of the repository's own files and of valid frames, and
for the MAVLink path also well-formed frames of random types with random field
values (whole or cut). A failure is any exception other than the parser's
documented error (``MissionError``, ``SettingsError``; none at all for the
codec and the link). Printed and recorded in bench/RESULTS.md.

    python bench/fuzz.py --cases 20000
"""

from __future__ import annotations

import argparse
import collections
import random
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.append(str(ROOT / "tests" / "fuzz"))
sys.path.append(str(Path(__file__).parent))

import _targets as T  # noqa: E402

DOCUMENTED = {
    "wpl": "MissionError",
    "plan": "MissionError",
    "rddf": "MissionError",
    "mission (detected)": "MissionError",
    "scenario": "SettingsError",
    "config": "SettingsError",
    "codec": "none",
    "link": "none",
}


def case(target: str, rng: random.Random) -> bytes:
    if target in ("codec", "link") and rng.random() < 0.5:
        data = b"".join(T.random_message(rng) for _ in range(rng.randint(1, 3)))
        if data and rng.random() < 0.3:
            data = data[: rng.randrange(len(data))]
        return data
    return T.mutate(rng.choice(T.seeds_for(target)), rng)


def run(target: str, n: int, seed: int) -> dict:
    rng = random.Random(f"{seed}:{target}")
    fails: collections.Counter = collections.Counter()
    first: dict = {}
    accepted = 0
    fn, allowed = T.TARGETS[target]
    t0 = time.perf_counter()
    for _ in range(n):
        data = case(target, rng)
        try:
            fn(data)
            accepted += 1
        except allowed:
            pass
        except Exception as exc:  # noqa: BLE001 - a failure, counted
            tb = traceback.extract_tb(exc.__traceback__)[-1]
            key = f"{type(exc).__name__} at {Path(tb.filename).name}:{tb.lineno}"
            fails[key] += 1
            first.setdefault(key, data[:200])
    return {
        "target": target,
        "cases": n,
        "accepted": accepted,
        "failures": sum(fails.values()),
        "kinds": dict(fails),
        "first": first,
        "s": time.perf_counter() - t0,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=20000, help="cases per parser")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-write", action="store_true", help="print only")
    args = p.parse_args(argv)
    from _results import markdown_table, write_section

    rows, bad = [], []
    for target in T.TARGETS:
        r = run(target, args.cases, args.seed)
        rows.append(
            [
                target,
                DOCUMENTED[target],
                len(T.seeds_for(target)),
                r["cases"],
                f"{100.0 * r['accepted'] / r['cases']:.0f}%",
                r["failures"],
                round(r["s"], 1),
            ]
        )
        for k, v in r["kinds"].items():
            bad.append(f"- {target}: {k} ({v} cases), first input {r['first'][k]!r}")
        print(f"{target}: {r['cases']} cases, {r['failures']} failures", file=sys.stderr)
    table = markdown_table(
        ["parser", "may raise", "seeds", "cases", "accepted", "failures", "s"], rows
    )
    body = (
        f"`python bench/fuzz.py --cases {args.cases} --seed {args.seed}`: byte mutations of "
        "the repository's mission files, scenarios, config and valid frames (1-6 edits each: "
        "bit flips, inserted, deleted, duplicated and truncated ranges, interesting tokens), "
        "and for the codec and the link also well-formed frames of every message type with "
        "random field values (NaN, infinities, extremes), whole or cut. *accepted*: the share "
        "the parser took as valid input; *failures*: any exception other than the one "
        "documented.\n\n" + table + "\n\n" + ("\n".join(bad) if bad else "No failures.")
    )
    if args.no_write:
        print(body)
    else:
        write_section(
            "fuzz",
            "Fuzzing the parsers (bench/fuzz.py)",
            body,
            level=4,
            parent="Bad input and fuzzing (issue 9)",
        )
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
