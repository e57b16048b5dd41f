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
