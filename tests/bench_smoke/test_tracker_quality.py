"""bench/tracker_quality.py: phantom movers counted against the truth, and the table."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.tracker_quality import PhantomClock, table  # noqa: E402


def _track(x, y, moving=True):
    return SimpleNamespace(center_m=(x, y), is_moving=moving)


def test_phantoms_are_moving_tracks_far_from_every_true_mover():
    # a true mover (radius 1) going east at 1 m/s from (0, 0), and a true post at (50, 0)
    clock = PhantomClock(lambda t: np.array([[t, 0.0], [50.0, 0.0]]), [1.0, 1.0], [True, False])
    near = _track(2.9, 0.0)  # 2.9 m from the mover at t = 0: within 1 + 2 m
    post = _track(50.0, 0.5)  # moving, on the post: a phantom (the post is no mover)
    still = _track(30.0, 0.0, moving=False)  # not moving: never a phantom
    assert clock.phantoms(0.0, [near, post, still]) == 1
    assert clock.phantoms(10.0, [near]) == 1  # the mover is at (10, 0) by then: 7.1 m off


def test_phantom_time_is_counted_from_one_step_to_the_next():
    clock = PhantomClock(lambda t: np.zeros((0, 2)), [], [])  # no true mover at all
    two = [_track(0.0, 0.0), _track(5.0, 5.0)]
    clock.observe(0.0, two)
    clock.observe(0.5, two)  # 2 phantoms for 0.5 s
    clock.observe(0.5, [])  # the same time again (a second caller): ignored
    clock.observe(1.5, [])  # 2 more for 1 s, then none
    clock.observe(2.0, two)
    assert clock.track_s == pytest.approx(2 * 0.5 + 2 * 1.0)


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
