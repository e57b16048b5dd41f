"""bench/heldout.py: the two-seed table, the comparison of two runs, and one tiny real run."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import bench.heldout as heldout  # noqa: E402


def run(name, hit=0, goal=True, exc=0.0, set_="s7"):
    return {
        "set": set_,
        "name": name,
        "collisions": hit,
        "reached_goal": goal,
        "goal_time_s": 20.0 if goal else None,
        "min_clearance_m": 1.0 - hit,
        "excursion_m": exc,
    }


def test_the_table_counts_both_and_either_seed_per_class():
    own = [run("moving-pinch-000", 1), run("moving-pinch-001", 1), run("moving-convoy-000")]
    other = [
        run("moving-pinch-000", 2),
        run("moving-pinch-001", 0, goal=False),
        run("moving-convoy-000", 1, exc=0.5),
    ]
    lines = heldout.table(own, other).splitlines()
    rows = {ln.split(" | ")[0].strip("| "): ln.split(" | ")[1:] for ln in lines[2:]}
    # worlds, own, other, both, either, goal missed, excursions
    assert [c.strip(" |") for c in rows["pinch"]] == ["2", "2", "1", "1", "2", "1", "0"]
    assert [c.strip(" |") for c in rows["convoy"]] == ["1", "0", "1", "0", "1", "0", "1"]
    assert [c.strip(" |") for c in rows["**all**"]] == ["3", "2", "2", "1", "3", "1", "1"]


def test_compare_lists_the_worlds_whose_outcome_changed():
    a = {"label": "a", "own": [run("moving-pinch-000", 1)], "other": [run("moving-pinch-000")]}
    b = {"label": "b", "own": [run("moving-pinch-000", 0)], "other": [run("moving-pinch-000")]}
    out = heldout.compare(a, b).splitlines()
    assert out[0].startswith("A a: own seed: 1 collide; other seed: 0 collide; 1 of 2 runs")
    assert out[1].startswith("B b: own seed: 0 collide")
    assert out[2:] == ["own seed  s7/moving-pinch-000: collisions 1 -> 0"]


def test_a_set_is_parsed_as_the_sweep_parses_it_one_value_each():
    assert heldout._parse_sets(["avoid.sigma_factor=3.0"]) == [("avoid.sigma_factor", [3.0])]
    with pytest.raises(SystemExit, match="one value here"):
        heldout._parse_sets(["avoid.sigma_factor=2,3"])


def test_a_tiny_held_out_run_end_to_end(tmp_path, capsys):
    out = tmp_path / "runs.json"
    args = ["--gen-seeds", "7", "--count", "1", "--pinch-count", "0", "--jobs", "1"]
    args += ["--cache", str(tmp_path / "cache"), "--json", str(out), "--no-write"]
    assert heldout.main(args) == 0
    runs = json.loads(out.read_text())
    assert len(runs["own"]) == len(runs["other"]) == 1
    assert runs["own"][0]["name"] == runs["other"][0]["name"] == "moving-crosser-perp-000"
    printed = capsys.readouterr().out
    assert "| **all** | 1 |" in printed and "at seed 777" in printed
    # the cached worlds are reused, not regenerated
    cached = sorted((tmp_path / "cache").rglob("*.toml"))
    assert len(cached) == 1
    stamp = cached[0].stat().st_mtime_ns
    heldout.world_sets(tmp_path / "cache", [7], 1, 0)
    assert cached[0].stat().st_mtime_ns == stamp
