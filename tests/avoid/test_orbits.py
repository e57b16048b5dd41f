"""Orbit detection and the chord velocity (companion.avoid.orbits), in closed form."""

import math

import numpy as np
import pytest

from companion.avoid.orbits import OrbitParams, OrbitStatus, chord_velocity, fit_orbit
from companion.settings import SettingsError


def _orbit(center=(3.0, -2.0), r=6.0, w=0.5, phase=0.3, n=50, dt=0.05):
    t = np.arange(n) * dt
    a = phase + w * t
    return t, np.column_stack([center[0] + r * np.cos(a), center[1] + r * np.sin(a)])


def test_an_exact_circle_gives_its_centre_radius_and_angular_speed():
    t, xy = _orbit(w=0.5)  # 50 centres over 2.45 s: 1.225 rad of arc
    fit = fit_orbit(t, xy)
    assert fit.status is OrbitStatus.OK
    assert fit.center_m == pytest.approx((3.0, -2.0), abs=1e-6)
    assert fit.radius_m == pytest.approx(6.0, abs=1e-6)
    assert fit.angular_speed_rad_s == pytest.approx(0.5, abs=1e-6)


def test_clockwise_is_negative():
    t, xy = _orbit(w=-0.8)
    assert fit_orbit(t, xy).angular_speed_rad_s == pytest.approx(-0.8, abs=1e-6)


def test_a_noisy_orbit_is_still_one():
    rng = np.random.default_rng(0)
    t, xy = _orbit(r=7.0, w=0.5)
    fit = fit_orbit(t, xy + rng.normal(0.0, 0.03, xy.shape))
    assert fit.ok
    assert fit.radius_m == pytest.approx(7.0, abs=0.3)
    assert fit.angular_speed_rad_s == pytest.approx(0.5, abs=0.05)


@pytest.mark.parametrize("seed", range(20))
def test_a_straight_mover_with_noise_is_never_an_orbit(seed):
    # 3 m/s for 2.45 s, 3 cm of noise: an arc fits about as well as the line
    rng = np.random.default_rng(seed)
    t = np.arange(50) * 0.05
    xy = np.column_stack([3.0 * t, 0.5 * t]) + rng.normal(0.0, 0.03, (50, 2))
    assert not fit_orbit(t, xy).ok


def test_too_few_centres_short_arcs_and_big_circles_are_refused():
    t, xy = _orbit(n=8)
    assert fit_orbit(t, xy).status is OrbitStatus.TOO_FEW  # 8 < 12
    t, xy = _orbit(w=0.1)  # 0.1 rad/s x 2.45 s = 0.245 rad < 0.4
    assert fit_orbit(t, xy).status is OrbitStatus.SHORT_ARC
    t, xy = _orbit(r=50.0, w=0.5)
    assert fit_orbit(t, xy).status is OrbitStatus.RADIUS  # 50 m > 30 m


def test_the_chord_velocity_reaches_the_point_round_the_circle():
    # a quarter turn: from (r, 0) about the origin to (0, r), chord r sqrt 2
    r, w = 6.0, 0.5
    tau = (math.pi / 2) / w
    v = chord_velocity((r, 0.0), (0.0, 0.0), w, tau)
    assert v == pytest.approx([-r / tau, r / tau])
    assert np.hypot(*v) == pytest.approx(2 * r * math.sin(w * tau / 2) / tau)


def test_the_chord_velocity_tends_to_the_tangent_velocity():
    # tau -> 0: the velocity on the circle, w r along the tangent
    v = chord_velocity((0.0, -4.0), (0.0, 0.0), 0.5, 1e-6)
    assert v == pytest.approx([2.0, 0.0], abs=1e-5)  # 0.5 * 4, counter-clockwise at the bottom


def test_the_radius_range_is_validated():
    with pytest.raises(SettingsError):
        OrbitParams(min_radius_m=10.0, max_radius_m=5.0)
