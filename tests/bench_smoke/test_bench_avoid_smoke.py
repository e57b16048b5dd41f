"""The velocity-obstacle decision benchmark runs (small and quick): no timing is asserted."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import bench.avoid_decision as bench_avoid  # noqa: E402


def test_bench_rows_for_few_and_many_tracks():
    for n in (1, 20):
        m = bench_avoid.measure(n, repeat=4, n_scenes=4)
        assert m["n"] == n and m["p50"] > 0 and m["blocked_p50"] > 0
        assert 0.0 <= m["emergency"] <= 1.0
        assert len(bench_avoid._row(m)) == len(bench_avoid.HEADERS)


def test_bench_scenes_are_seeded():
    a, b = bench_avoid.scenes(5, 2), bench_avoid.scenes(5, 2)
    assert all((x.centers_m == y.centers_m).all() for x, y in zip(a, b, strict=True))


def test_held_out_runs_are_tabled_by_class():
    import bench.avoid as bench_moving

    def run(name, hit, goal):
        return {
            "name": name,
            "collisions": hit,
            "reached_goal": goal,
            "goal_time_s": 20.0 if goal else None,
            "min_clearance_m": 1.0,
            "excursion_m": 0.0,
        }

    rows = [
        run("moving-pinch-000", 1, True),
        run("moving-pinch-001", 0, False),
        run("moving-crosser-perp-000", 0, True),
    ]
    table = bench_moving._by_class(rows, ["mode", "runs", "hits", "goal", "t", "c", "x"])
    lines = table.splitlines()
    # a header, a rule, then one row per class in name order: crosser-perp, pinch
    assert [line.split("|")[1].strip() for line in lines[2:]] == ["crosser-perp", "pinch"]
    pinch = [c.strip() for c in lines[3].split("|")[1:-1]]
    assert pinch[1] == "2" and pinch[2].startswith("50.0% (1)") and pinch[3] == "50.0%"
