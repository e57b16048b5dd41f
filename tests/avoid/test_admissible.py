"""The admissible set AV(vA[k]) never breaks a limit (paper Sec. 4, eq. 2)."""

import math

import numpy as np
import pytest

from companion.avoid import VehicleModel, admissible_set, speed_window

VEHICLE = VehicleModel(
    max_speed_m_s=6.0,
    max_tangential_accel_m_s2=3.0,
    max_radial_accel_m_s2=5.0,
    max_yaw_rate_rad_s=1.5,
    length_m=3.0,
    width_m=2.0,  # body radius 0.5 * hypot(3, 2) = 1.80 m
)


def test_window_at_cruise_speed():
    # v = 5, at_max dt = 3 * 0.1 = 0.3: speeds 4.7 .. 5.3; omega = min(1.5, 5 / max(5, v'))
    g = admissible_set(5.0, 0.2, VEHICLE, n_speed=7, n_heading=21, dt_s=0.1)
    np.testing.assert_allclose(g.speeds_m_s, np.linspace(4.7, 5.3, 7))
    assert g.shape == (7, 21)
    # braking and holding rows: ar_max / 5 = 1.0 rad/s; the fastest row: 5 / 5.3
    assert g.omega_max_rad_s[0] == pytest.approx(1.0)
    assert g.omega_max_rad_s[3] == pytest.approx(1.0)
    assert g.omega_max_rad_s[-1] == pytest.approx(5.0 / 5.3)
    # ends included, the middle column is straight on
    assert g.heading_offsets_rad[0, 0] == pytest.approx(-0.1)  # -1.0 rad/s * 0.1 s
    assert g.heading_offsets_rad[0, -1] == pytest.approx(0.1)
    assert g.heading_offsets_rad[0, 10] == 0.0
    np.testing.assert_allclose(g.headings_rad, 0.2 + g.heading_offsets_rad)


def test_window_when_stopped_uses_the_yaw_rate_limit():
    # v = 0: speeds 0 .. 0.3, omega = yaw_rate_max = 1.5 (ar_max / 0.3 = 16.7 is looser)
    g = admissible_set(0.0, 0.0, VEHICLE, n_speed=4, n_heading=5, dt_s=0.1)
    np.testing.assert_allclose(g.speeds_m_s, [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(g.omega_max_rad_s, 1.5)


def test_window_clipped_to_v_min_and_v_max():
    assert speed_window(5.9, VEHICLE, 0.1) == pytest.approx((5.6, 6.0))
    assert speed_window(0.1, VEHICLE, 0.1) == pytest.approx((0.0, 0.4))
    assert speed_window(2.0, VEHICLE, 0.1, v_min_m_s=1.9) == pytest.approx((1.9, 2.3))
    # above v_max by more than a step: brake at at_max, never faster than allowed
    assert speed_window(7.0, VEHICLE, 0.1) == pytest.approx((6.7, 6.7))
    # below v_min by more than a step: speed up at at_max
    assert speed_window(0.5, VEHICLE, 0.1, v_min_m_s=1.0) == pytest.approx((0.8, 0.8))
    # a negative speed estimate counts as stopped
    assert speed_window(-0.2, VEHICLE, 0.1) == pytest.approx((0.0, 0.3))


@pytest.mark.parametrize("dt", [0.02, 0.1, 0.25])
@pytest.mark.parametrize("v_min", [0.0, 1.0])
def test_no_candidate_breaks_a_limit(dt, v_min):
    rng = np.random.default_rng(int(dt * 1000) + int(v_min))
    at, ar, yaw = 3.0, 5.0, 1.5
    speeds = np.concatenate(
        [[0.0, 1e-9, 0.05, 3.0, 5.0, 5.99, 6.0, 6.5, 9.0], rng.uniform(0, 7, 30)]
    )
    for v in speeds:
        h = float(rng.uniform(-math.pi, math.pi))
        g = admissible_set(v, h, VEHICLE, n_speed=7, n_heading=21, dt_s=dt, v_min_m_s=v_min)
        vp = g.speeds_m_s
        tol = 1e-9
        # tangential: |v' - v| <= at_max dt
        assert np.all(np.abs(vp - v) <= at * dt + tol)
        # speed band, unless the speed now is outside it by more than a step (then one step
        # toward it)
        lo, hi = max(v_min, v - at * dt), min(6.0, v + at * dt)
        if lo <= hi:
            assert np.all((vp >= v_min - tol) & (vp <= 6.0 + tol))
        else:
            assert np.allclose(np.abs(vp - v), at * dt)
        # heading window: |dpsi| / dt <= yaw_rate_max and max(v, v') |dpsi| / dt <= ar_max
        rate = np.abs(g.heading_offsets_rad) / dt
        assert np.all(rate <= yaw + tol)
        assert np.all(np.maximum(vp, v)[:, None] * rate <= ar + 1e-9)
        # the velocities are the speeds along the headings
        np.testing.assert_allclose(
            np.hypot(*np.moveaxis(g.velocities_m_s, -1, 0)),
            vp[:, None] * np.ones((1, 21)),
            atol=1e-12,
        )
        ang = np.arctan2(g.velocities_m_s[..., 1], g.velocities_m_s[..., 0])
        moving = vp[:, None] * np.ones((1, 21)) > 1e-6
        diff = np.angle(np.exp(1j * (ang - g.headings_rad)))
        assert np.all(np.abs(diff[moving]) < 1e-9)
