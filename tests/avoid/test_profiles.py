"""The brake / escape judge's manoeuvres and their first collision (companion.avoid.profiles)."""

import math

import numpy as np
import pytest

from companion.avoid.profiles import first_collision_s, profile_positions

KW = dict(
    dt_s=0.1,
    n_steps=50,
    v_lo=0.0,
    v_hi=6.0,
    max_tangential_accel_m_s2=3.0,
    max_radial_accel_m_s2=5.0,
    max_yaw_rate_rad_s=1.5,
    turn_cap_rad=math.pi / 2,
)


def test_braking_straight_stops_after_v_squared_over_2a():
    # from 5 m/s at 3 m/s^2 (target 4.7 m/s after 0.1 s): stops after 5^2 / 6 = 4.17 m
    pts, psi = profile_positions((0.0, 0.0), 5.0, 0.0, [4.7], [0.0], **KW)
    assert pts[0, -1, 0] == pytest.approx(25.0 / 6.0, abs=0.01)
    assert np.all(pts[0, :, 1] == 0.0) and np.all(psi == 0.0)
    # at 1 s: 5 - 0.5 * 3 = 3.5 m
    assert pts[0, 9, 0] == pytest.approx(3.5)


def test_accelerating_holds_at_v_max():
    # from 5 m/s at 3 m/s^2 to 6 m/s (after 1/3 s), then held: at 5 s, 5 * 5 + 1/6 ... =
    # 6 * 5 - (1 / 3) * 1 / 2 = 29.83 m
    pts, _ = profile_positions((0.0, 0.0), 5.0, 0.0, [5.3], [0.0], **KW)
    assert pts[0, -1, 0] == pytest.approx(6.0 * 5.0 - 0.5 * (1.0 / 3.0) * 1.0, abs=0.02)


def test_a_stopped_turn_then_pull_off():
    # stopped, steering fully left: turns on the spot at 1.5 rad/s up to pi/2 (1.05 s), then
    # pulls off at 3 m/s^2 along +y; without go_after_turn it stays where it is
    pts, psi = profile_positions(
        (0.0, 0.0), 0.0, 0.0, [0.0, 0.0], [1.0, 1.0], **KW, go_after_turn=[True, False]
    )
    assert psi[0, -1] == pytest.approx(math.pi / 2)
    assert psi[0, 5] == pytest.approx(0.9)  # 1.5 rad/s * 0.6 s
    assert np.allclose(pts[1], 0.0)
    assert abs(pts[0, -1, 0]) < 0.05
    # pulled off at the first sample past the turn (1.1 s), at 3 m/s^2 up to 6 m/s (2 s),
    # then held: 0.5 * 3 * 2^2 + 6 * (3.9 - 2) = 17.4 m along +y by 5 s
    assert pts[0, -1, 1] == pytest.approx(0.5 * 3.0 * 2.0**2 + 6.0 * 1.9, rel=0.01)


def test_the_turn_is_cut_to_ar_max_over_v():
    # at 5 m/s the yaw rate allowed is 5 / 5 = 1 rad/s: a quarter turn takes pi / 2 s
    _, psi = profile_positions((0.0, 0.0), 5.0, 0.0, [5.0], [1.0], **KW)
    assert psi[0, 9] == pytest.approx(1.0)  # after 1 s
    assert psi[0, -1] == pytest.approx(math.pi / 2)


def test_first_collision_against_a_closed_form():
    # straight along +x at 1 m/s; a static circle at (10, 0) with R = 1: reached at t = 9 s;
    # a track from (20, 0) at -1 m/s: |20 - t - t| = 1 -> t = 9.5 s, then at R = 2: t = 9 s
    t = np.arange(1, 121) * 0.1
    pts = np.zeros((1, t.size, 2))
    pts[0, :, 0] = t
    hit = first_collision_s(
        pts, t, np.zeros((0, 2)), np.zeros((1, 0)), np.zeros((0, 2)), [(10.0, 0.0)], [[1.0]]
    )
    assert hit[0, 0] == pytest.approx(9.0)
    hard, soft = first_collision_s(pts, t, [(20.0, 0.0)], [[1.0], [2.0]], [(-1.0, 0.0)])
    assert hard[0] == pytest.approx(9.5) and soft[0] == pytest.approx(9.0)
    # a wall at y = 1 with clearance 0.5 is never reached; with clearance 1.2 at once
    wall = np.array([[[-50.0, 1.0], [50.0, 1.0]]])
    never, now = first_collision_s(
        pts,
        t,
        np.zeros((0, 2)),
        np.zeros((2, 0)),
        np.zeros((0, 2)),
        edges_m=wall,
        edge_clearance_m=(0.5, 1.2),
    )
    assert never[0] == math.inf and now[0] == pytest.approx(0.1)
