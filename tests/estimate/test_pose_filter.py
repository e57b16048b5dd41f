"""The pose filter on synthetic drives: accuracy, outliers, dropouts, wrap-around, time."""

import math

import numpy as np
import pytest

from companion.estimate.pose import (
    PoseFilter,
    PoseFilterParams,
    UpdateStatus,
    velocity_enu_from_ned_cm_s,
    yaw_rate_enu_from_ned,
)
from companion.mission.geodesy import wrap_angle, yaw_enu_to_ned, yaw_ned_to_enu
from companion.settings import SettingsError, build


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_rms_error_at_most_0_6_of_raw_noise(synth, seed):
    drive = synth.simulate_drive(seed)
    meas = synth.measure_drive(drive, seed)
    run = synth.run_filter(drive, meas)
    # 0.2 m white noise per axis: the raw 2-D RMS is about 0.2 * sqrt(2) = 0.28 m.
    assert 0.24 < run.raw_rms_m < 0.32
    assert run.rms_m <= 0.6 * run.raw_rms_m
    est = run.estimates[-1]
    assert est.rejected_updates <= 3  # a clean drive: (almost) nothing gated
    assert est.relocations == 0


@pytest.mark.parametrize(
    ("use_commands", "use_velocity"), [(False, True), (True, False), (False, False)]
)
def test_rms_target_holds_with_fewer_inputs(synth, use_commands, use_velocity):
    # Without the commands (a constant-velocity model) or without the ground
    # velocity (GPS_RAW_INT has none), the filter still beats the raw fixes.
    drive = synth.simulate_drive(5)
    meas = synth.measure_drive(drive, 5)
    run = synth.run_filter(drive, meas, use_commands=use_commands, use_velocity=use_velocity)
    assert run.rms_m <= 0.6 * run.raw_rms_m


def test_model_mismatch_in_the_lags_is_tolerated(synth):
    # The vehicle is twice as sluggish as the filter believes.
    drive = synth.simulate_drive(6, tau_v_s=0.6, tau_w_s=0.3, at_max=1.5)
    meas = synth.measure_drive(drive, 6)
    run = synth.run_filter(drive, meas)
    assert run.rms_m <= 0.6 * run.raw_rms_m
    assert run.estimates[-1].relocations == 0


def test_a_5_m_gps_jump_is_rejected_and_not_followed(synth):
    drive = synth.simulate_drive(7)
    meas = synth.measure_drive(drive, 7)
    jumps = {200, 201, 202, 350}  # three fixes in a row at 20 s, one at 35 s

    def corrupt(i, e, n):
        return (e + 5.0, n) if i in jumps else (e, n)

    run = synth.run_filter(drive, meas, position_override=corrupt)
    clean = synth.run_filter(drive, meas)
    near = (run.times_s > 19.5) & (run.times_s < 22.0) | (run.times_s > 34.5) & (run.times_s < 37.0)
    assert np.max(run.errors_m[near]) < 0.5
    assert run.estimates[-1].rejected_updates >= clean.estimates[-1].rejected_updates + 4
    # Without the gate the jump is followed (the test can fail).
    loose = PoseFilterParams(position_gate_chi2=1e9)
    ungated = synth.run_filter(drive, meas, loose, position_override=corrupt)
    assert np.max(ungated.errors_m[near]) > 1.0


def test_a_persistent_jump_is_accepted_after_consistent_rejections(synth):
    # From 30 s on every fix is 5 m east of where it was: a real relocation
    # (e.g. a new RTK base). After relocate_after gated fixes the filter follows.
    drive = synth.simulate_drive(8)
    meas = synth.measure_drive(drive, 8)
    params = PoseFilterParams(relocate_after=5)

    def shift(i, e, n):
        return (e + 5.0, n) if meas.t_s[i] >= 30.0 else (e, n)

    run = synth.run_filter(drive, meas, params, position_override=shift)
    est = run.estimates[-1]
    assert est.relocations == 1
    after = run.times_s > 32.0
    truth = np.array([drive.at(t)[:2] for t in run.times_s[after]])
    pos = np.array([[e.x_m, e.y_m] for e in np.array(run.estimates, dtype=object)[after]])
    err_shifted = np.hypot(pos[:, 0] - (truth[:, 0] + 5.0), pos[:, 1] - truth[:, 1])
    assert np.sqrt(np.mean(err_shifted**2)) < 0.2
    # Before the relocation (30 s to 30.4 s: 4 fixes gated) it held on to the truth.
    window = (run.times_s > 30.0) & (run.times_s < 30.45)
    assert np.max(run.errors_m[window]) < 0.5


def test_inconsistent_outliers_never_relocate():
    f = PoseFilter(PoseFilterParams(relocate_after=3))
    f.update_position(0.0, 0.0, 0.0)
    f.update_heading(0.0, 0.0)
    statuses = []
    for k in range(1, 30):
        t = 0.1 * k
        f.predict(t, 0.0, 0.0)
        # Every other fix is an outlier, alternating 6 m east and 6 m west.
        if k % 2:
            statuses.append(f.update_position(t, 6.0 * (-1) ** (k // 2), 0.0))
        else:
            statuses.append(f.update_position(t, 0.0, 0.0))
    assert UpdateStatus.RELOCATED not in statuses
    assert statuses.count(UpdateStatus.REJECTED) == 15  # k = 1, 3, ..., 29
    assert abs(f.estimate.x_m) < 0.1


def test_dropout_predicts_with_growing_covariance_and_recovers(synth):
    drive = synth.simulate_drive(9)
    meas = synth.measure_drive(drive, 9)
    run = synth.run_filter(drive, meas, skip=lambda t: 20.0 <= t < 23.0)
    t = run.times_s
    sig = np.array([e.position_sigma_m for e in run.estimates])
    age = np.array([e.position_age_s for e in run.estimates])
    during = (t > 20.0) & (t < 23.0)
    # The covariance grows monotonically while nothing arrives ...
    assert np.all(np.diff(sig[during]) > 0.0)
    assert sig[during][-1] > 3.0 * sig[t < 19.9][-1]
    # ... the age of the fix tells the supervisor how stale it is ...
    # last step before 23 s is 22.95 s; the last fix was taken at 19.9 s
    assert age[during][-1] == pytest.approx(22.95 - 19.9, abs=1e-9)
    # ... dead reckoning with the commands keeps the estimate near the truth ...
    assert np.max(run.errors_m[during]) < 1.5
    # ... and it recovers after the dropout.
    after = t > 24.0
    assert np.sqrt(np.mean(run.errors_m[after] ** 2)) <= 0.6 * run.raw_rms_m
    assert sig[after][-1] < 0.2
    assert run.estimates[-1].rejected_updates <= 3
    assert not run.estimates[int(np.flatnonzero(during)[-1])].is_trustworthy(0.3, 1.0)
    assert run.estimates[-1].is_trustworthy(0.3, 1.0)


def _straight_drive(heading_rad, seed=11):
    """Noisy fixes and compass of a vehicle driving straight at 5 m/s; errors after 2 s."""
    rng = np.random.default_rng(seed)
    f = PoseFilter()
    v = 5.0
    errs, hd_errs, statuses = [], [], []
    for k in range(300):
        t = 0.1 * k
        f.predict(t, v, 0.0)
        x_true, y_true = v * t * math.cos(heading_rad), v * t * math.sin(heading_rad)
        yaw_ned = yaw_enu_to_ned(heading_rad + rng.normal(0.0, 0.01))  # ATTITUDE.yaw
        # Noise drawn along and across the track, so that the two drives are
        # exact rotations of each other.
        n_along, n_across = rng.normal(0, 0.2, 2)
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        f.update_position(
            t, x_true + c * n_along - s * n_across, y_true + s * n_along + c * n_across
        )
        statuses.append(f.update_heading(t, float(yaw_ned_to_enu(yaw_ned))))
        e = f.estimate
        assert -math.pi <= e.heading_rad < math.pi
        if t > 2.0:
            errs.append(math.hypot(e.x_m - x_true, e.y_m - y_true))
            hd_errs.append(abs(float(wrap_angle(e.heading_rad - heading_rad))))
    return np.array(errs), np.array(hd_errs), statuses, f.estimate


def test_heading_wrap_across_pi_does_not_disturb_the_estimate():
    # Straight west (ENU heading pi): the measured yaw flips between +pi and -pi
    # from one sample to the next. The filter must do exactly as well as going east.
    west = _straight_drive(math.pi)
    east = _straight_drive(0.0)
    assert UpdateStatus.REJECTED not in west[2]
    assert west[3].rejected_updates == 0
    assert np.max(west[1]) < 0.035  # compass noise 0.01 rad
    np.testing.assert_allclose(west[1], east[1], atol=1e-9)
    np.testing.assert_allclose(west[0], east[0], atol=1e-9)
    assert np.sqrt(np.mean(west[0] ** 2)) < 0.6 * 0.2 * math.sqrt(2)


def test_turning_through_pi_keeps_the_heading_continuous(synth):
    # Drives whose heading sweeps through +/-pi many times: gating never fires on it.
    for seed in (12, 13):
        drive = synth.simulate_drive(seed, duration_s=40.0, heading0_rad=3.0)
        wraps = np.sum(np.abs(np.diff(drive.state[:, 2])) > math.pi)
        meas = synth.measure_drive(drive, seed)
        run = synth.run_filter(drive, meas)
        heading_err = [
            abs(float(wrap_angle(e.heading_rad - drive.at(t)[2])))
            for e, t in zip(run.estimates, run.times_s, strict=True)
            if t > 2.0
        ]
        assert wraps >= 1
        assert max(heading_err) < 0.05
        assert run.estimates[-1].rejected_updates <= 3


def test_enu_ned_conversions_of_the_message_fields():
    # GLOBAL_POSITION_INT.vx is north, vy east (cm/s); ENU is (east, north) m/s.
    assert velocity_enu_from_ned_cm_s(100, 0) == pytest.approx((0.0, 1.0))
    assert velocity_enu_from_ned_cm_s(0, -250) == pytest.approx((-2.5, 0.0))
    # ATTITUDE.yawspeed is clockwise-positive about down; ENU yaw rate the opposite.
    assert yaw_rate_enu_from_ned(0.3) == pytest.approx(-0.3)
    # ATTITUDE.yaw 0 (north) is ENU pi/2; pi/2 (east) is ENU 0; -pi/2 (west) is ENU pi.
    assert float(yaw_ned_to_enu(0.0)) == pytest.approx(math.pi / 2)
    assert float(yaw_ned_to_enu(math.pi / 2)) == pytest.approx(0.0)
    assert abs(float(wrap_angle(yaw_ned_to_enu(-math.pi / 2) - math.pi))) < 1e-12


def test_velocity_update_informs_the_heading():
    # A vehicle moving north-east at 3 m/s: the velocity alone initialises the heading.
    f = PoseFilter()
    f.update_position(0.0, 0.0, 0.0)
    ve, vn = 3.0 * math.cos(0.7), 3.0 * math.sin(0.7)
    assert f.update_velocity(0.0, ve, vn) == UpdateStatus.INITIALIZED
    e = f.estimate
    assert e.initialized
    assert e.heading_rad == pytest.approx(0.7)
    assert e.speed_m_s == pytest.approx(3.0)


def test_filter_starts_uninitialised():
    f = PoseFilter()
    e = f.estimate
    assert not e.initialized
    assert math.isinf(e.position_sigma_m)
    assert math.isinf(e.position_age_s)
    assert f.update_position(1.0, 3.0, 4.0, 0.5) == UpdateStatus.INITIALIZED
    assert not f.estimate.initialized  # no heading yet
    assert f.estimate.position_sigma_m == pytest.approx(0.5)
    assert f.update_heading(1.0, 0.2) == UpdateStatus.INITIALIZED
    assert f.estimate.initialized
    assert (f.estimate.x_m, f.estimate.y_m) == (3.0, 4.0)
    assert f.estimate.heading_rad == pytest.approx(0.2)


def _rolling_filter():
    f = PoseFilter()
    f.update_position(0.0, 0.0, 0.0, 0.05)
    f.update_heading(0.0, 0.0)
    f.update_speed(0.0, 4.0, 0.01)
    f.predict(1.0, 4.0, 0.0)
    return f


def test_stale_repeated_and_late_measurements():
    f = _rolling_filter()
    assert not f.predict(0.5, 4.0, 0.0)  # back in time: ignored
    assert f.t_s == 1.0
    assert f.update_position(1.0, 4.0, 0.0) == UpdateStatus.ACCEPTED
    assert f.update_position(1.0, 4.0, 0.0) == UpdateStatus.STALE  # repeated
    assert f.update_position(0.9, 3.6, 0.0) == UpdateStatus.STALE  # older than the last
    f.predict(2.0, 4.0, 0.0)
    # Older than max_measurement_lag_s (0.25 s): stale.
    assert f.update_heading(1.7, 0.0) == UpdateStatus.STALE
    assert f.estimate.stale_updates == 3
    assert f.t_s == 2.0


def test_a_late_fix_is_moved_forward_along_the_motion():
    # Two identical filters at 2 s, driving east at 4 m/s. One receives the fix
    # x = 8.3 taken at 2.0 s; the other x = 8.3 - 0.4 taken 0.1 s earlier (where
    # the vehicle then was). Moved forward by 4 m/s * 0.1 s, both agree.
    a, b = _rolling_filter(), _rolling_filter()
    for f in (a, b):
        f.predict(2.0, 4.0, 0.0)
    assert a.update_position(2.0, 8.3, 0.0, 0.1) == UpdateStatus.ACCEPTED
    assert b.update_position(1.9, 7.9, 0.0, 0.1) == UpdateStatus.ACCEPTED
    assert b.estimate.x_m == pytest.approx(a.estimate.x_m, abs=0.01)
    assert b.t_s == 2.0
    # A filter that ignored the lag would be 0.4 m * gain behind: the test can fail.
    c = _rolling_filter()
    c.predict(2.0, 4.0, 0.0)
    c.update_position(2.0, 7.9, 0.0, 0.1)
    assert a.estimate.x_m - c.estimate.x_m > 0.1


def test_measurements_newer_than_the_state_predict_first():
    f = PoseFilter()
    f.update_position(0.0, 0.0, 0.0, 0.05)
    f.update_heading(0.0, math.pi / 2)
    f.update_speed(0.0, 2.0, 0.01)
    f.set_commands(2.0, 0.0)
    # A fix at 1.5 s, with no predict call in between: the filter moves to 1.5 s.
    assert f.update_position(1.5, 0.0, 3.0, 0.05) == UpdateStatus.ACCEPTED
    e = f.estimate
    assert e.t_s == 1.5
    assert e.y_m == pytest.approx(3.0, abs=0.05)  # 2 m/s * 1.5 s north


def test_prediction_follows_the_lagged_model():
    # Commanded 5 m/s from rest with tau = 0.3 s and a 3 m/s^2 limit: the speed
    # ramps at 3 m/s^2 until the lag takes over (v_cmd - v < 3 * 0.3 = 0.9 m/s).
    f = PoseFilter(PoseFilterParams(speed_time_constant_s=0.3, max_accel_m_s2=3.0))
    f.update_position(0.0, 0.0, 0.0)
    f.update_heading(0.0, 0.0)
    f.update_speed(0.0, 0.0, 0.01)
    f.predict(1.0, 5.0, 0.0)
    assert f.estimate.speed_m_s == pytest.approx(3.0, abs=0.01)  # 3 m/s^2 * 1 s
    f.predict(10.0, 5.0, 0.0)
    assert f.estimate.speed_m_s == pytest.approx(5.0, abs=1e-3)
    # Yaw rate: first-order, tau 0.15 s; after 0.15 s it reached 1 - 1/e of the command.
    g = PoseFilter(PoseFilterParams(yaw_rate_time_constant_s=0.15))
    g.update_position(0.0, 0.0, 0.0)
    g.update_heading(0.0, 0.0)
    g.update_yaw_rate(0.0, 0.0, 0.01)
    g.predict(0.15, 0.0, 1.0)
    assert g.estimate.yaw_rate_rad_s == pytest.approx(1.0 - math.exp(-1.0), abs=1e-6)


def test_params_are_validated_with_the_field_named():
    with pytest.raises(SettingsError, match="position_gate_chi2"):
        build(PoseFilterParams, {"position_gate_chi2": -1.0})
    with pytest.raises(SettingsError, match="relocate_after"):
        build(PoseFilterParams, {"relocate_after": 0})
    p = build(PoseFilterParams, {"max_accel_m_s2": None, "speed_time_constant_s": 0.5})
    assert p.max_accel_m_s2 is None and p.speed_time_constant_s == 0.5


def test_bad_sigma_is_refused():
    f = PoseFilter()
    with pytest.raises(ValueError, match="sigma_m"):
        f.update_position(0.0, 0.0, 0.0, 0.0)


def test_a_long_gap_is_predicted_in_bounded_time_and_flagged():
    f = PoseFilter()
    f.update_position(0.0, 0.0, 0.0)
    f.update_heading(0.0, 0.0)
    f.update_speed(0.0, 0.0, 0.01)
    f.predict(3600.0, 0.0, 0.0)  # an hour without data: 200 sub-steps, not 72000
    e = f.estimate
    assert e.t_s == 3600.0
    assert e.position_age_s == 3600.0
    assert not e.is_trustworthy(1.0, 1.0)
    assert e.position_sigma_m > 10.0  # 0.05 m/sqrt(s) random walk alone: 3 m; speed noise more
