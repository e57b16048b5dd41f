"""The run report's mover statistics (companion.simulate._MoverStats): the one-to-one
matching of tracks to movers, and phantom movers."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from companion.simulate import _MoverStats


def _obstacle(moving, at, radius=1.0, velocity=(0.0, 0.0)):
    return SimpleNamespace(
        is_moving=moving,
        radius_m=radius,
        position_at=at,
        velocity_at=lambda t: velocity,
    )


def _track(x, y, moving=True, track_id=0, velocity=(1.0, 0.0), first_seen=0.0):
    return SimpleNamespace(
        track_id=track_id,
        center_m=(x, y),
        is_moving=moving,
        first_seen_s=first_seen,
        velocity_m_s=velocity,
    )


def _two_movers():
    # A (radius 1) at (0, 0) going east, B (radius 1) at (3, 0) going west, 1 m/s each
    # (held in place: only the matching is tested)
    return SimpleNamespace(
        obstacles=[
            _obstacle(True, lambda t: (0.0, 0.0), velocity=(1.0, 0.0)),
            _obstacle(True, lambda t: (3.0, 0.0), velocity=(-1.0, 0.0)),
        ]
    )


def test_tracks_are_matched_to_movers_one_to_one_by_least_total_distance():
    stats = _MoverStats(_two_movers())
    # both tracks are nearest A (1.0 and 1.4 m, against 2.0 and 1.6 m from B), but
    # one to one, A's is the first and B's the second: 1.0 + 1.6 < 2.0 + 1.4
    a = _track(1.0, 0.0, track_id=1, velocity=(1.0, 0.0))
    b = _track(1.4, 0.0, track_id=2, velocity=(-1.0, 0.0), first_seen=0.5)
    stats.observe(1.0, (a, b))
    rep = stats.report()
    assert [r["velocity_error_rms_m_s"] for r in rep] == [0.0, 0.0]
    assert [r["first_seen_s"] for r in rep] == [0.0, 0.5]


def test_a_track_keeps_its_mover_while_it_stays_near_it():
    stats = _MoverStats(_two_movers())
    a = _track(0.2, 0.0, track_id=1, velocity=(1.0, 0.0))
    b = _track(2.9, 0.0, track_id=2, velocity=(-1.0, 0.0))
    stats.observe(0.0, (a, b))
    # A's track drifts to 1.6 m from A, 1.4 m from B, and B's to 2.9 m from B, 0.1 m
    # from A: each still within its own mover's 1 + 2 m, so each stays its own
    # (least total distance alone would swap them: 1.4 + 0.1 < 1.6 + 2.9)
    a = _track(1.6, 0.0, track_id=1, velocity=(1.0, 0.0))
    b = _track(0.1, 0.0, track_id=2, velocity=(-1.0, 0.0))
    stats.observe(0.5, (a, b))
    assert [r["velocity_error_rms_m_s"] for r in stats.report()] == [0.0, 0.0]
    # a third track near A once A's is gone takes A: a new match
    c = _track(0.5, 0.0, track_id=3, velocity=(0.0, 0.0))
    stats.observe(1.0, (c,))
    assert stats.report()[0]["velocity_error_rms_m_s"] == pytest.approx(
        (2 * 0.0 + 1.0) ** 0.5 / 3**0.5  # errors 0, 0, 1 m/s
    )


def _world():
    # a mover (radius 1) going east at 1 m/s from (0, 0), and a post at (50, 0)
    return SimpleNamespace(
        obstacles=[
            _obstacle(True, lambda t: (t, 0.0), velocity=(1.0, 0.0)),
            _obstacle(False, lambda t: (50.0, 0.0)),
        ]
    )


def test_a_moving_track_far_from_every_mover_is_a_phantom_until_the_next_step():
    stats = _MoverStats(_world())
    near = _track(2.9, 0.0)  # 2.9 m from the mover at t = 0: within its 1 + 2 m
    post = _track(50.0, 0.5)  # judged moving, on the post: no mover's
    still = _track(30.0, 0.0, moving=False)  # not moving: never a phantom
    stats.observe(0.0, (near, post, still))
    stats.observe(0.5, (near, post, still))  # 1 phantom for 0.5 s
    stats.observe(1.5, (near,))  # 1 more for 1 s; now the mover is at (1.5, 0): near is its
    stats.observe(2.0, (post,))
    assert stats.phantom_s == pytest.approx(1 * 0.5 + 1 * 1.0)
    stats.observe(10.0, (near,))  # the post's phantom counted 8 s; near is 7.1 m off now
    stats.observe(11.0, ())
    assert stats.phantom_s == pytest.approx(1.5 + 8.0 + 1.0)
    assert stats.report()[0]["first_seen_s"] == 0.0  # near was the mover's


def test_without_movers_every_moving_track_is_a_phantom():
    stats = _MoverStats(SimpleNamespace(obstacles=[_obstacle(False, lambda t: (5.0, 0.0))]))
    stats.observe(0.0, (_track(5.0, 0.0), _track(9.0, 0.0), _track(1.0, 1.0, moving=False)))
    stats.observe(0.25, ())
    assert stats.phantom_s == pytest.approx(2 * 0.25)
    assert stats.report() == []
