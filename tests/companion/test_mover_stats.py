"""The run report's mover statistics (companion.simulate._MoverStats): phantom movers."""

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


def _track(x, y, moving=True):
    return SimpleNamespace(
        center_m=(x, y), is_moving=moving, first_seen_s=0.0, velocity_m_s=(1.0, 0.0)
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
