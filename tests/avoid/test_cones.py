"""Collision-cone geometry against closed-form cases (paper Sec. 4, DESIGN "Velocity obstacles")."""

import math

import numpy as np
import pytest

from companion.avoid import edge_hit_times, grown_radius, velocity_obstacles


def _one(va, center=(10.0, 0.0), radius=1.0, vb=(0.0, 0.0), a=(0.0, 0.0)):
    c = velocity_obstacles(a, np.array([va], float), np.array([center]), [radius], np.array([vb]))
    return {k: getattr(c, k)[0, 0] for k in ("inside", "tc_s", "tpc_s", "margin_rad", "side")}


def test_cone_membership_along_and_across_the_line_of_sight():
    # obstacle at (10, 0), R = 1: straight at it is inside, perpendicular is outside
    assert _one((1.0, 0.0))["inside"]
    assert not _one((0.0, 1.0))["inside"]
    assert not _one((-1.0, 0.0))["inside"]  # away from it


def test_cone_edge_is_at_asin_r_over_d():
    half = math.asin(1.0 / 10.0)  # cone half angle asin(R / |d|) = 5.74 deg
    for eps, inside in ((-1e-6, True), (1e-6, False)):
        ang = half + eps
        t = _one((math.cos(ang), math.sin(ang)))
        assert bool(t["inside"]) == inside
        assert t["margin_rad"] == pytest.approx(eps, abs=1e-9)  # theta_m = beta - alpha


def test_margin_of_a_perpendicular_velocity():
    # beta = 90 deg between w = (0, 1) and the line of sight (1, 0); alpha = asin(0.1)
    assert _one((0.0, 1.0))["margin_rad"] == pytest.approx(math.pi / 2 - math.asin(0.1))


def test_time_to_collision_head_on():
    # closing at 2 m/s (1 + 1) from 10 m, R = 1: tc = (10 - 1) / 2 = 4.5 s
    t = _one((1.0, 0.0), vb=(-1.0, 0.0))
    assert t["inside"]
    assert t["tc_s"] == pytest.approx(4.5)


def test_time_to_collision_off_centre():
    # static obstacle at (10, 0.5), R = 1, vA = (1, 0): (t - 10)^2 + 0.25 = 1 -> t = 10 - sqrt(0.75)
    assert _one((1.0, 0.0), center=(10.0, 0.5))["tc_s"] == pytest.approx(10.0 - math.sqrt(0.75))


def test_time_to_possible_collision():
    # outside the cone: tpc = (|A - b| - R) / |vA - vB| = (10 - 1) / |(0, 2)| = 4.5 s
    t = _one((0.0, 2.0))
    assert not t["inside"]
    assert t["tc_s"] == math.inf
    assert t["tpc_s"] == pytest.approx(4.5)
    # with a relative velocity of (0, 2) - (-1, 0) = (1, 2): tpc = 9 / sqrt(5)
    assert _one((0.0, 2.0), vb=(-1.0, 0.0))["tpc_s"] == pytest.approx(9.0 / math.sqrt(5.0))


def test_same_velocity_as_the_obstacle_never_collides():
    t = _one((1.0, 0.0), vb=(1.0, 0.0))
    assert not t["inside"] and t["tpc_s"] == math.inf and t["side"] == 0


def test_inside_the_grown_disc_only_closing_velocities_are_in_the_cone():
    # A at 0.5 m from the centre of a 1 m disc: going deeper collides now, leaving does not
    deeper = _one((1.0, 0.0), center=(0.5, 0.0))
    assert deeper["inside"] and deeper["tc_s"] == 0.0
    leaving = _one((-1.0, 0.0), center=(0.5, 0.0))
    assert not leaving["inside"]
    # the margin is measured from the tangent: leaving straight away is 90 deg clear
    assert leaving["margin_rad"] == pytest.approx(math.pi / 2)


def test_side_is_the_side_the_vehicle_passes_on():
    # heading a little left of an obstacle dead ahead: A passes left of it (+1)
    assert _one((1.0, 0.3))["side"] == 1
    assert _one((1.0, -0.3))["side"] == -1


def test_vectorised_shapes_and_agreement_with_single_cases():
    rng = np.random.default_rng(3)
    va = rng.normal(0, 3, (40, 2))
    centers = rng.uniform(-20, 20, (7, 2))
    vb = rng.normal(0, 2, (7, 2))
    radii = rng.uniform(0.5, 3, 7)
    c = velocity_obstacles((1.0, -2.0), va, centers, radii, vb)
    assert c.inside.shape == c.tc_s.shape == c.tpc_s.shape == (40, 7)
    for i in (0, 13, 39):
        for j in (0, 6):
            one = _one(va[i], centers[j], radii[j], vb[j], a=(1.0, -2.0))
            assert one["inside"] == c.inside[i, j]
            assert one["tc_s"] == pytest.approx(c.tc_s[i, j])
            assert one["margin_rad"] == pytest.approx(c.margin_rad[i, j])
    # every inside pair really reaches the disc at tc: |d + w tc| = R
    i, j = np.nonzero(c.inside & (c.tc_s > 0))
    d = np.array([1.0, -2.0]) - centers[j]
    w = va[i] - vb[j]
    reach = np.hypot(*(d + w * c.tc_s[i, j][:, None]).T)
    np.testing.assert_allclose(reach, radii[j], rtol=1e-9)


def test_position_uncertainty_grows_the_cone_and_settling_shrinks_it():
    # R = r + body + margin + k sigma = 1 + 1.8 + 0.3 + 2 * 0.5 = 4.1
    assert grown_radius([1.0], 1.8, 0.3, [0.5], 2.0)[0] == pytest.approx(4.1)
    settled = grown_radius([1.0], 1.8, 0.3, [0.05], 2.0)[0]  # 3.2
    uncertain = grown_radius([1.0], 1.8, 0.3, [0.5], 2.0)[0]
    # centre 12 m away: half angles asin(3.2 / 12) = 15.5 deg (settled) and asin(4.1 / 12) =
    # 20.0 deg (uncertain); a velocity 18 deg off the line of sight is outside one, inside the other
    ang = math.radians(18.0)
    va = np.array([[math.cos(ang), math.sin(ang)]])
    assert not velocity_obstacles((0, 0), va, [(12.0, 0.0)], [settled]).inside[0, 0]
    assert velocity_obstacles((0, 0), va, [(12.0, 0.0)], [uncertain]).inside[0, 0]


WALL = np.array([[[-10.0, 5.0], [10.0, 5.0]]])


@pytest.mark.parametrize(
    ("v", "expected"),
    [
        ((0.0, 1.0), 4.0),  # straight at the wall y = 5, clearance 1: (5 - 1) / 1
        ((1.0, 1.0), 4.0),  # at 45 deg: the offset line y = 4 is reached at t = 4 (x = 4)
        ((1.0, 0.0), math.inf),  # parallel
        ((0.0, -1.0), math.inf),  # away
        ((0.0, 0.0), math.inf),  # stopped
    ],
)
def test_edge_hit_time_against_a_wall(v, expected):
    t = edge_hit_times((0.0, 0.0), np.array([v]), WALL, 1.0)[0, 0]
    assert t == pytest.approx(expected)


def test_edge_hit_time_through_the_end_cap():
    # edge from (2, 5) to (10, 5); moving up along x = 0 misses its extent, and with a
    # clearance of 1 (cap at distance 2) misses the cap too; with 2.5 it meets the cap where
    # (0 - 2)^2 + (y - 5)^2 = 2.5^2 -> y = 5 - 1.5 = 3.5, t = 3.5 s at 1 m/s
    edge = np.array([[[2.0, 5.0], [10.0, 5.0]]])
    assert edge_hit_times((0, 0), [(0.0, 1.0)], edge, 1.0)[0, 0] == math.inf
    assert edge_hit_times((0, 0), [(0.0, 1.0)], edge, 2.5)[0, 0] == pytest.approx(3.5)


def test_edge_within_clearance_closing_is_now_leaving_is_never():
    a = (0.0, 4.5)  # 0.5 m from the wall, clearance 1
    t = edge_hit_times(a, [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0)], WALL, 1.0)[:, 0]
    assert t[0] == 0.0 and t[1] == math.inf and t[2] == math.inf


def test_past_an_edge_of_a_region_on_its_left_only_heading_back_in_is_free():
    # WALL runs east along y = 5; with the region on its left (y > 5), a centre at y = 4.8
    # is 0.2 m outside it. Unsigned, moving further out (south) or along it never comes
    # within the clearance; knowing the inside, both are 0 and only heading in is free.
    a = (0.0, 4.8)
    v = [(0.0, -1.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
    plain = edge_hit_times(a, v, WALL, 1.0)[:, 0]
    signed = edge_hit_times(a, v, WALL, 1.0, inside_left=True)[:, 0]
    assert list(plain) == [math.inf, math.inf, 0.0, 0.0]  # (closing on the segment)
    assert list(signed) == [0.0, 0.0, math.inf, math.inf]
    # far outside too (3 m past it, beyond the clearance)
    far = edge_hit_times((0.0, 2.0), [(0.0, -1.0), (0.0, 1.0)], WALL, 1.0, inside_left=True)
    assert list(far[:, 0]) == [0.0, math.inf]
    # inside the region nothing changes
    inside = edge_hit_times((0.0, 7.0), v, WALL, 1.0, inside_left=True)[:, 0]
    np.testing.assert_array_equal(inside, edge_hit_times((0.0, 7.0), v, WALL, 1.0)[:, 0])
