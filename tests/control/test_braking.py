"""Braking geometry: stopping distances, free distance along a path, braking arcs."""

import math

import numpy as np
import pytest
import shapely

from companion.control.braking import (
    arc_points,
    braking_arcs,
    clearance_m,
    first_blocked_m,
    stoppable_speed_m_s,
    stopping_distance_m,
)


def test_stopping_distance_closed_form_and_its_inverse():
    assert stopping_distance_m(10.0, 3.0) == pytest.approx(100.0 / 6.0)  # v^2 / (2 a)
    assert stopping_distance_m(10.0, 3.0, 0.3) == pytest.approx(100.0 / 6.0 + 3.0)  # + v tau
    for v in (0.5, 3.0, 9.0, 12.0):
        for tau in (0.0, 0.3):
            d = stopping_distance_m(v, 3.0, tau)
            assert stoppable_speed_m_s(d, 3.0, tau) == pytest.approx(v)
    assert stoppable_speed_m_s(-1.0, 3.0) == 0.0
    assert stoppable_speed_m_s(math.inf, 3.0) == math.inf


def test_arc_points_follow_the_circle():
    # curvature 0.1 from the origin heading east: a circle of radius 10 about (0, 10)
    pts = arc_points(0.0, 0.0, 0.0, np.array([0.1, 0.0]), 10.0 * math.pi / 2, 9)
    r = np.hypot(pts[0, :, 0], pts[0, :, 1] - 10.0)
    assert r == pytest.approx(np.full(9, 10.0))
    assert pts[0, -1] == pytest.approx([10.0, 10.0])  # a quarter turn
    assert pts[1, -1] == pytest.approx([10.0 * math.pi / 2, 0.0])  # straight


def test_first_blocked_by_obstacle_or_unseen():
    s = np.arange(0.0, 20.5, 0.5)
    xy = np.column_stack([s, np.zeros_like(s)])
    assert first_blocked_m(s, xy) == math.inf
    obs = np.array([[12.0, 0.5, 1.0]])  # reaches x = 12 - sqrt(1 - 0.25) = 11.13
    assert first_blocked_m(s, xy, obstacles_m=obs) == pytest.approx(11.5)
    seen = s < 8.2
    assert first_blocked_m(s, xy, obstacles_m=obs, seen=seen) == pytest.approx(8.5)
    assert first_blocked_m(s[4:], xy[4:], obstacles_m=obs) == pytest.approx(11.5 - 2.0)


def test_clearance_counts_corridor_and_obstacles():
    pts = np.array([[[0.0, 0.0], [5.0, 0.0]]])
    obs = np.array([[5.0, 3.0, 1.0]])
    # 3 m to the centre, minus the radius 1 and the body's 1
    assert clearance_m(pts, obstacles_m=obs, body_radius_m=1.0)[0] == pytest.approx(1.0)
    region = shapely.box(-10, -0.5, 10, 10)
    c = clearance_m(pts, obstacles_m=np.zeros((0, 3)), body_radius_m=1.0, region=region)
    assert c[0] == pytest.approx(0.5)
    outside = np.array([[[0.0, -2.0]]])
    c = clearance_m(outside, obstacles_m=np.zeros((0, 3)), body_radius_m=1.0, region=region)
    assert c[0] == pytest.approx(-1.5)


def test_braking_arcs_turn_away_and_stay_within_the_limits():
    # moving east at 8 m/s, an obstacle ahead and a little left: the best arc turns right
    obs = np.array([[10.0, 1.0, 1.5]])
    arcs = braking_arcs(
        x_m=0.0,
        y_m=0.0,
        heading_rad=0.0,
        speed_m_s=8.0,
        decel_m_s2=3.0,
        lag_s=0.3,
        max_yaw_rate_rad_s=1.5,
        max_radial_accel_m_s2=5.0,
        obstacles_m=obs,
        body_radius_m=1.0,
        n_arcs=9,
    )
    assert len(arcs) == 9
    k_max = min(1.5 / 8.0, 5.0 / 64.0)  # yaw-rate and radial limits at 8 m/s
    assert all(abs(a.curvature_1_m) <= k_max + 1e-12 for a in arcs)
    best = arcs[0]
    assert best.curvature_1_m < 0.0  # to the right, away from the obstacle
    # clearance ranks up to 0.3 m (rank_key), then the straighter arc wins
    assert best.clearance_m >= 0.3
    enough = [a for a in arcs if a.clearance_m >= 0.3]
    assert abs(best.curvature_1_m) == min(abs(a.curvature_1_m) for a in enough)
    straight = next(a for a in arcs if a.curvature_1_m == 0.0)
    assert straight.clearance_m < 0.0  # braking straight on hits it
    assert best.clearance_m > 0.0


def test_braking_arcs_prefer_the_given_curvature_on_a_tie():
    arcs = braking_arcs(
        x_m=0.0,
        y_m=0.0,
        heading_rad=0.0,
        speed_m_s=5.0,
        decel_m_s2=3.0,
        lag_s=0.0,
        max_yaw_rate_rad_s=1.5,
        max_radial_accel_m_s2=5.0,
        obstacles_m=np.zeros((0, 3)),
        body_radius_m=1.0,
        extra_curvatures_1_m=(0.05,),
    )
    assert arcs[0].curvature_1_m == pytest.approx(0.05)
