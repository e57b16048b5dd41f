"""Geodesy: pymap3d conversions, ENU <-> NED, yaw conventions, closed-form checks."""

import math

import numpy as np
import pytest

from companion.mission.geodesy import (
    LocalFrame,
    enu_to_ned,
    ned_to_enu,
    wrap_angle,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)


def test_round_trip_local_geodetic_cm():
    f = LocalFrame(37.0, -122.0, 10.0)
    e = np.array([0.0, 120.0, 180.0, -300.0, 1500.0])
    n = np.array([0.0, 0.0, 90.0, 45.0, -800.0])
    lat, lon, _ = f.to_geodetic(e, n)
    e2, n2 = f.to_enu(lat, lon)
    assert np.allclose(e2, e, atol=1e-6) and np.allclose(n2, n, atol=1e-6)


def test_one_arc_second_north_is_about_30_m():
    f = LocalFrame(0.0, 0.0)
    # meridian arc at the equator: M = a (1 - e^2) / (1 - e^2 sin^2 phi)^1.5 = 6335439 m/rad
    _, n = f.to_enu(1.0 / 3600.0, 0.0)
    assert float(n) == pytest.approx(6335439.3 * math.radians(1 / 3600), rel=1e-4)  # 30.71 m


def test_east_at_latitude_60_is_half_the_equator():
    # the parallel's radius is N cos(phi); near the origin east distance ~ N cos(phi) dlon
    f = LocalFrame(60.0, 10.0)
    e, _ = f.to_enu(60.0, 10.001)
    a, e2 = 6378137.0, 6.69437999014e-3
    big_n = a / math.sqrt(1 - e2 * math.sin(math.radians(60)) ** 2)
    assert float(e) == pytest.approx(
        big_n * math.cos(math.radians(60)) * math.radians(0.001), rel=1e-5
    )


def test_enu_ned_axes():
    assert enu_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)  # east 1, north 2, up 3
    assert ned_to_enu(2.0, 1.0, -3.0) == (1.0, 2.0, 3.0)
    f = LocalFrame(37.0, -122.0)
    lat, lon, _ = f.to_geodetic(10.0, 20.0)  # 10 m east, 20 m north
    n, e, d = f.to_ned(lat, lon)
    assert (float(n), float(e)) == pytest.approx((20.0, 10.0), abs=1e-6)
    assert float(d) == pytest.approx(0.0, abs=1e-4)


@pytest.mark.parametrize(
    ("enu", "ned"),
    [
        (0.0, math.pi / 2),  # facing east: compass 90 deg
        (math.pi / 2, 0.0),  # facing north: compass 0
        (math.pi, -math.pi / 2),  # facing west: compass 270 = -90 deg
        (-math.pi / 2, -math.pi),  # facing south: compass 180 (wrapped to -pi)
    ],
)
def test_yaw_conventions(enu, ned):
    assert float(yaw_enu_to_ned(enu)) == pytest.approx(ned)
    assert float(wrap_angle(yaw_ned_to_enu(ned) - enu)) == pytest.approx(0.0, abs=1e-12)


def test_wrap_angle_range():
    a = wrap_angle(np.linspace(-20, 20, 1001))
    assert np.all(a >= -math.pi) and np.all(a < math.pi)
