"""Vehicle physics: lags, limits and closed-form motion."""

import math

import pytest

from companion.mission.scenario import VehicleSpec
from sitl.vehicle import VehicleModel


def run(model, demand_v, demand_r, duration_s, dt=0.01):
    at, ar = [], []
    for _ in range(int(round(duration_s / dt))):
        a, b = model.step(dt, demand_v, demand_r)
        at.append(a)
        ar.append(b)
    return at, ar


def test_speed_ramp_is_accel_limited_then_first_order():
    spec = VehicleSpec(max_speed_m_s=10, max_tangential_accel_m_s2=3, speed_time_constant_s=0.3)
    m = VehicleModel(spec, x_m=0, y_m=0, heading_rad=0)
    at, _ = run(m, 6.0, 0.0, 1.0)
    # The lag asks for (6 - v) / 0.3 > 3 m/s^2 while v < 5.1 m/s: the limit holds the ramp at
    # 3 m/s^2, so after 1 s v = 3 m/s exactly (3 * 1.0), driven 1.5 m (0.5 * 3 * 1^2).
    assert m.speed_m_s == pytest.approx(3.0, abs=1e-9)
    assert m.x_m == pytest.approx(1.5, abs=1e-6)
    assert max(abs(a) for a in at) == pytest.approx(3.0)
    run(m, 6.0, 0.0, 5.0)
    assert m.speed_m_s == pytest.approx(6.0, abs=1e-3)  # converges to the demand
    assert m.y_m == pytest.approx(0.0, abs=1e-9) and m.heading_rad == 0.0


def test_speed_capped_at_max_speed_and_reverse():
    spec = VehicleSpec(max_speed_m_s=4, speed_time_constant_s=0.0)
    m = VehicleModel(spec, x_m=0, y_m=0, heading_rad=math.pi / 2)
    run(m, 50.0, 0.0, 5.0)
    assert m.speed_m_s == pytest.approx(4.0)
    run(m, -2.0, 0.0, 10.0)
    assert m.speed_m_s == pytest.approx(-2.0)
    # heading north, reversing: y decreases at the end
    y0 = m.y_m
    run(m, -2.0, 0.0, 1.0)
    assert m.y_m == pytest.approx(y0 - 2.0, abs=1e-6)


def test_steady_circle_radius_is_v_over_r():
    spec = VehicleSpec(max_speed_m_s=10, max_radial_accel_m_s2=5, max_yaw_rate_rad_s=1.5)
    m = VehicleModel(spec, x_m=0, y_m=0, heading_rad=0)
    run(m, 2.0, 0.2, 5.0)  # settle the lags
    pts = []
    for _ in range(40):
        run(m, 2.0, 0.2, 0.5)
        pts.append((m.x_m, m.y_m))
    assert m.yaw_rate_rad_s == pytest.approx(0.2, abs=1e-6)
    # circle through the points: centre = mean (a full turn takes 2 pi / 0.2 = 31.4 s, we
    # sampled 20 s), so fit the centre as the point equidistant from three samples
    (x1, y1), (x2, y2), (x3, y3) = pts[0], pts[13], pts[26]
    d = 2 * (x1 * (y2 - y3) + x2 * (y3 - y1) + x3 * (y1 - y2))
    ux = (
        (x1**2 + y1**2) * (y2 - y3) + (x2**2 + y2**2) * (y3 - y1) + (x3**2 + y3**2) * (y1 - y2)
    ) / d
    uy = (
        (x1**2 + y1**2) * (x3 - x2) + (x2**2 + y2**2) * (x1 - x3) + (x3**2 + y3**2) * (x2 - x1)
    ) / d
    radii = [math.hypot(x - ux, y - uy) for x, y in pts]
    assert max(radii) - min(radii) < 1e-3
    assert sum(radii) / len(radii) == pytest.approx(2.0 / 0.2, rel=1e-3)  # v / r = 10 m


def test_yaw_rate_limited_by_radial_accel_and_steering_limit():
    spec = VehicleSpec(max_speed_m_s=10, max_radial_accel_m_s2=5, max_yaw_rate_rad_s=1.5)
    m = VehicleModel(spec, x_m=0, y_m=0, heading_rad=0)
    _, ar = run(m, 8.0, 1.5, 6.0)
    assert m.speed_m_s == pytest.approx(8.0, abs=1e-3)
    assert m.yaw_rate_rad_s == pytest.approx(5.0 / 8.0, rel=1e-6)  # a_r / v
    assert max(abs(a) for a in ar) <= 5.0 + 1e-9
    m2 = VehicleModel(spec, x_m=0, y_m=0, heading_rad=0)
    run(m2, 1.0, 9.0, 3.0)
    assert m2.yaw_rate_rad_s == pytest.approx(1.5)  # max_yaw_rate (1 * 1.5 < 5)


def test_steering_lag_first_order():
    spec = VehicleSpec(steering_time_constant_s=0.15, speed_time_constant_s=0.0)
    m = VehicleModel(spec, x_m=0, y_m=0, heading_rad=0)
    run(m, 1.0, 0.0, 0.5)
    run(m, 1.0, 0.5, 0.15)
    # after one time constant a first-order lag covers 1 - 1/e of the step
    assert m.yaw_rate_rad_s == pytest.approx(0.5 * (1 - math.exp(-1)), rel=1e-6)


def test_bicycle_yaw_rate_is_v_tan_delta_over_wheelbase():
    spec = VehicleSpec(wheelbase_m=2.0, max_radial_accel_m_s2=50, max_yaw_rate_rad_s=5)
    m = VehicleModel(spec, x_m=0, y_m=0, heading_rad=0, max_steer_angle_rad=0.5)
    run(m, 3.0, 0.6, 5.0)
    # demand 0.6 rad/s at 3 m/s needs atan(2 * 0.6 / 3) = 0.381 rad of steering
    assert m.steer_angle_rad == pytest.approx(math.atan(2.0 * 0.6 / 3.0), rel=1e-4)
    assert m.yaw_rate_rad_s == pytest.approx(
        m.speed_m_s * math.tan(m.steer_angle_rad) / 2.0, rel=1e-9
    )
    run(m, 3.0, 5.0, 5.0)  # beyond the steering limit: delta = 0.5 rad
    assert m.steer_angle_rad == pytest.approx(0.5, rel=1e-6)
    assert m.yaw_rate_rad_s == pytest.approx(3.0 * math.tan(0.5) / 2.0, rel=1e-6)
    m0 = VehicleModel(spec, x_m=0, y_m=0, heading_rad=0)
    run(m0, 0.0, 1.0, 2.0)
    assert m0.yaw_rate_rad_s == 0.0  # a car does not turn on the spot
