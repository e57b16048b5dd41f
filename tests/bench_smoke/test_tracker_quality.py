"""bench/tracker_quality.py: the table over the report's mover statistics."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import pytest  # noqa: E402

from bench.tracker_quality import of_classes, table  # noqa: E402


def test_table_takes_shares_and_percentiles_over_the_movers():
    movers = [
        {"first_seen_s": 1.0, "delay_to_moving_s": 0.5, "velocity_error_rms_m_s": 0.2},
        {"first_seen_s": 2.0, "delay_to_moving_s": None, "velocity_error_rms_m_s": None},
        {"first_seen_s": None, "delay_to_moving_s": None, "velocity_error_rms_m_s": None},
    ]
    rows = [{"name": "moving-pinch-000", "movers": movers, "phantom_s": 3.0}]
    text = table(rows)
    # 3 movers, 2 seen (67 %), 1 of those judged moving (50 %); 3 s of phantoms
    assert "| pinch | 1 | 3 | 67% | 50% | 0.5 | 0.5 | 0.2 | 0.2 | 3 |" in text


def test_classes_pick_their_worlds_and_an_unknown_class_is_refused():
    worlds = [("s7", Path(f"moving-{c}-000.toml")) for c in ("orbiter", "pinch", "fig19")]
    assert of_classes(worlds, "") == worlds
    assert of_classes(worlds, "fig19,orbiter") == [worlds[0], worlds[2]]
    with pytest.raises(SystemExit, match="orbitr"):
        of_classes(worlds, "orbitr")
