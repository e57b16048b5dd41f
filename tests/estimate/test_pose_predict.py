"""The pose filter's prediction over a slow link, against the closed-form arc.

With no lags (the vehicle follows its setpoint at once) a constant speed ``v`` and
yaw rate ``w`` drive an arc: from (x0, y0, psi0), after ``T``::

    x = x0 + v / w (sin(psi0 + w T) - sin psi0)
    y = y0 - v / w (cos(psi0 + w T) - cos psi0)
    psi = psi0 + w T
"""

import math

import pytest

from companion.estimate.pose import PoseFilter, PoseFilterParams

V, W = 2.0, 0.4


def _arc(x0, y0, psi0, v, w, t):
    return (
        x0 + v / w * (math.sin(psi0 + w * t) - math.sin(psi0)),
        y0 - v / w * (math.cos(psi0 + w * t) - math.cos(psi0)),
        psi0 + w * t,
    )


def _moving_filter(step_s: float = 0.05):
    """A filter at t = 0.1 s, driving at V, W (its state's speed and yaw rate exactly)."""
    p = PoseFilterParams(
        speed_time_constant_s=0.0,
        yaw_rate_time_constant_s=0.0,
        max_accel_m_s2=None,
        max_predict_step_s=step_s,
    )
    f = PoseFilter(p, t0_s=0.0)
    f.update_position(0.0, 1.0, -2.0)
    f.update_heading(0.0, 0.3)
    f.set_commands(V, W)
    f.predict(0.1)  # the lags are 0: the speed and yaw rate are the commands from here on
    return f


@pytest.mark.parametrize("delay_s", [0.05, 0.15, 0.3, 0.6])
def test_predicted_pose_is_the_arc(delay_s):
    f = _moving_filter()
    e0 = f.estimate
    assert e0.speed_m_s == pytest.approx(V) and e0.yaw_rate_rad_s == pytest.approx(W)
    ahead = f.predicted(e0.t_s + delay_s)
    x, y, psi = _arc(e0.x_m, e0.y_m, e0.heading_rad, V, W, delay_s)
    assert ahead.t_s == pytest.approx(e0.t_s + delay_s)
    assert math.hypot(ahead.x_m - x, ahead.y_m - y) < 1e-4
    assert ahead.heading_rad == pytest.approx(psi, abs=1e-9)
    # the filter itself did not move
    assert f.t_s == e0.t_s and f.estimate.x_m == e0.x_m and f.estimate.y_m == e0.y_m


def test_a_scheduled_setpoint_takes_effect_when_it_arrives():
    # a step change is averaged over one integration sub-step (mid-point rule): 1 ms here
    f = _moving_filter(step_s=0.001)
    e0 = f.estimate
    t0 = e0.t_s
    # sent now, reaching the vehicle 0.15 s later: straight ahead at 1 m/s from then on
    f.schedule_commands(t0 + 0.15, 1.0, 0.0)
    ahead = f.predicted(t0 + 0.45)
    x1, y1, psi1 = _arc(e0.x_m, e0.y_m, e0.heading_rad, V, W, 0.15)  # the old command
    x, y = x1 + 0.3 * math.cos(psi1), y1 + 0.3 * math.sin(psi1)
    assert math.hypot(ahead.x_m - x, ahead.y_m - y) < 1e-3
    assert ahead.heading_rad == pytest.approx(psi1, abs=1e-3)
    assert ahead.speed_m_s == pytest.approx(1.0) and ahead.yaw_rate_rad_s == pytest.approx(0.0)
    # the schedule survives the prediction, and the filter takes it on the way
    f.predict(t0 + 0.45)
    assert math.hypot(f.estimate.x_m - ahead.x_m, f.estimate.y_m - ahead.y_m) < 1e-9


def test_a_setpoint_dated_in_the_past_is_in_force_at_once():
    f = _moving_filter()
    t0 = f.t_s
    f.schedule_commands(t0 - 0.2, 0.0, 0.0)
    f.predict(t0 + 0.5)
    assert f.estimate.speed_m_s == pytest.approx(0.0)


def test_a_setpoint_cannot_overtake_an_earlier_one():
    f = _moving_filter()
    t0 = f.t_s
    f.schedule_commands(t0 + 0.3, 1.0, 0.0)
    f.schedule_commands(t0 + 0.1, 0.5, 0.0)  # dated before the previous: taken as t0 + 0.3
    assert f.predicted(t0 + 0.2).speed_m_s == pytest.approx(V)
    assert f.predicted(t0 + 0.4).speed_m_s == pytest.approx(0.5)
