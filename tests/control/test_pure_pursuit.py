"""Pure pursuit (L1): convergence, circle steady state, look-ahead schedule, clamps, goal."""

import dataclasses
import math

import numpy as np
import pytest

from companion.control.progress import project
from companion.control.pure_pursuit import (
    PathTracker,
    PurePursuitParams,
    lookahead_distance,
    pure_pursuit,
    steerable_speed,
)
from companion.settings import SettingsError, build

PARAMS = PurePursuitParams()


@pytest.mark.parametrize("offset_m", [3.0, -1.0])
def test_lateral_offset_on_a_straight_line_decays(paths, offset_m):
    traj = paths.straight(200.0, speed_m_s=5.0)
    log = paths.drive(traj, (0.0, offset_m, 0.0), duration_s=20.0)
    cte = log["cte"]
    t = log["t"]
    assert cte[0] == pytest.approx(offset_m)
    # Decays: under 10 % of the offset after 3 s, under 1 cm after 8 s ...
    assert np.max(np.abs(cte[t >= 3.0])) < 0.1 * abs(offset_m)
    assert np.max(np.abs(cte[t >= 8.0])) < 0.01
    # ... with little overshoot to the other side (L1 at 5 m/s is 3 m; the law alone
    # has damping 0.707, about 4 % overshoot; the 0.15 s steering lag adds some).
    assert np.max(-np.sign(offset_m) * cte) < 0.15 * abs(offset_m)


@pytest.mark.parametrize(("radius_m", "speed_m_s"), [(10.0, 5.0), (20.0, 8.0), (40.0, 3.0)])
def test_circle_steady_state_curvature_is_one_over_r(paths, radius_m, speed_m_s):
    # v^2 / R <= 5 m/s^2 in every case, so the yaw rate is never clamped. The path
    # is 1.5 turns: half way round the first turn the vehicle passes the path's
    # end point, which must not count as arriving.
    traj = paths.circle(radius_m, turns=1.5, speed_m_s=speed_m_s)
    log = paths.drive(traj, (0.0, 0.0, 0.0), duration_s=2 * math.pi * radius_m / speed_m_s)
    half = slice(len(log["t"]) // 2, None)
    assert np.mean(log["k"][half]) * radius_m == pytest.approx(1.0, abs=0.02)
    assert np.max(np.abs(log["cte"][half])) < 0.05


def test_curvature_is_exact_on_the_circle():
    # Vehicle on a circle of radius R, heading along it: the reference point at
    # chord L1 makes eta = asin(L1 / 2R), so k = 2 sin(eta) / L1 = 1 / R exactly.
    R = 15.0
    a = np.linspace(0.0, math.pi, 2001)
    from companion.plan.types import Trajectory

    traj = Trajectory(
        s_m=R * a,
        x_m=R * np.sin(a),
        y_m=R * (1 - np.cos(a)),
        heading_rad=a,
        curvature_1_m=np.full_like(a, 1 / R),
        speed_m_s=np.full_like(a, 4.0),
        t_s=R * a / 4.0,
    )
    prog = project(traj, 0.0, 0.0)
    cmd = pure_pursuit(traj, 0.0, 0.0, 0.0, 4.0, prog, PARAMS)
    assert cmd.lookahead_m == pytest.approx(2.4)  # 0.6 s x 4 m/s
    assert cmd.eta_rad == pytest.approx(math.asin(2.4 / (2 * R)), abs=1e-4)
    assert cmd.curvature_1_m == pytest.approx(1 / R, rel=1e-4)
    assert cmd.yaw_rate_rad_s == pytest.approx(4.0 / R, rel=1e-4)
    assert math.dist(cmd.target_m, (0.0, 0.0)) == pytest.approx(2.4, abs=1e-6)


def test_lookahead_schedule():
    p = PurePursuitParams(lookahead_min_m=2.0, lookahead_max_m=12.0, lookahead_time_s=1.2)
    assert lookahead_distance(0.5, 0.0, p) == 2.0  # 0.6 m clamped up
    assert lookahead_distance(5.0, 0.0, p) == pytest.approx(6.0)  # 1.2 s x 5 m/s
    assert lookahead_distance(20.0, 0.0, p) == 12.0  # clamped down
    # Quarter of the local wavelength 2 pi / k: k = 0.5 1/m gives pi / 4 ... 0.785 m,
    # which wins over lookahead_min_m near such a tight turn.
    assert lookahead_distance(5.0, 0.5, p) == pytest.approx(0.25 * 2 * math.pi / 0.5)
    assert lookahead_distance(5.0, 0.1, p) == pytest.approx(6.0)  # 15.7 m bound: inactive


def test_lookahead_is_bounded_before_a_tight_turn(paths):
    # 30 m straight, then a 4 m radius arc: at 15 m/s the scheduled L1 is 9 m; within
    # L1 of the turn the bound pi/2 x 4 = 6.28 m applies.
    straight = np.column_stack([np.arange(0.0, 30.0, 0.1), np.zeros(300)])
    a = np.arange(0.0, math.pi, 0.1 / 4.0)
    arc = np.column_stack([30.0 + 4.0 * np.sin(a), 4.0 - 4.0 * np.cos(a)])
    traj = paths.trajectory_from_xy(np.vstack([straight, arc]), speed_m_s=10.0)
    far = pure_pursuit(traj, 5.0, 0.0, 0.0, 15.0, project(traj, 5.0, 0.0), PARAMS)
    near = pure_pursuit(traj, 25.0, 0.0, 0.0, 15.0, project(traj, 25.0, 0.0), PARAMS)
    assert far.lookahead_m == pytest.approx(9.0)
    assert near.lookahead_m <= 0.25 * 2 * math.pi * 4.0 * 1.02  # sampled curvature


def test_yaw_rate_is_clamped_to_the_vehicle_and_radial_limits(paths):
    traj = paths.straight(100.0, speed_m_s=8.0)
    # Heading 60 deg off the path at 8 m/s: k = 2 sin(eta) / L1 asks for more than
    # ar_max / v = 5 / 8 = 0.625 rad/s.
    prog = project(traj, 10.0, 0.0)
    cmd = pure_pursuit(traj, 10.0, 0.0, math.radians(60.0), 8.0, prog, PARAMS)
    assert cmd.yaw_rate_limited
    assert cmd.yaw_rate_rad_s == pytest.approx(-5.0 / 8.0)  # turn right, back to the path
    assert 8.0 * abs(cmd.curvature_1_m) > 5.0 / 8.0
    # At 1.5 m/s the vehicle limit (1.5 rad/s here 0.8) binds instead of ar_max / v = 3.3.
    p = dataclasses.replace(PARAMS, max_yaw_rate_rad_s=0.8, lookahead_min_m=1.0)
    cmd = pure_pursuit(traj, 10.0, 0.0, math.radians(120.0), 1.5, prog, p)
    assert cmd.yaw_rate_rad_s == pytest.approx(-0.8)
    # Behind the vehicle (|eta| > 90 deg) the law turns as hard as it allows: sin -> 1.
    assert cmd.curvature_1_m == pytest.approx(-2.0 / cmd.lookahead_m)


def test_speed_is_regulated_by_the_curvature_demanded():
    # The steerable speed: min(w_max / |k|, sqrt(ar_max / |k|)), at least the floor.
    assert steerable_speed(0.0, PARAMS) == math.inf  # a straight line: no limit
    assert steerable_speed(0.1, PARAMS) == pytest.approx(math.sqrt(5.0 / 0.1))  # 7.07 < 15
    assert steerable_speed(1.0, PARAMS) == pytest.approx(1.5)  # 1.5 / 1 < sqrt(5)
    assert steerable_speed(-4.0, PARAMS) == pytest.approx(0.5)  # 1.5 / 4 = 0.375: the floor
    off = dataclasses.replace(PARAMS, regulated_min_speed_m_s=math.inf)
    assert steerable_speed(4.0, off) == math.inf


def test_heading_away_from_the_path_the_speed_drops_to_what_turns(paths):
    # At 8 m/s facing 90 deg off a straight path of profile 8 m/s: L1 = 0.6 x 8 = 4.8 m,
    # k = 2 sin(90 deg) / 4.8 = 0.417 1/m: the speed that turns at k is
    # min(1.5 / 0.417, sqrt(5 / 0.417)) = min(3.6, 3.46) = 3.46 m/s.
    traj = paths.straight(100.0, speed_m_s=8.0)
    prog = project(traj, 10.0, 0.0)
    cmd = pure_pursuit(traj, 10.0, 0.0, math.radians(90.0), 8.0, prog, PARAMS)
    assert cmd.lookahead_m == pytest.approx(4.8)
    assert cmd.profile_speed_m_s == pytest.approx(8.0)
    assert cmd.speed_m_s == pytest.approx(math.sqrt(5.0 / (2.0 / 4.8)))
    # On the path, heading along it, the regulation does not bind.
    on = pure_pursuit(traj, 10.0, 0.0, 0.0, 8.0, prog, PARAMS)
    assert on.speed_m_s == on.profile_speed_m_s == pytest.approx(8.0)


def test_turning_round_stays_tight_with_the_regulation(paths):
    # Facing backwards on a straight path of profile 6 m/s: the vehicle must turn round.
    # Unregulated, the speed command follows the profile while the yaw rate sits at its
    # clamp and the turn swings wide; regulated, it turns round at walking pace.
    traj = paths.straight(120.0, speed_m_s=6.0)
    start = (20.0, 0.0, math.pi)
    off = dataclasses.replace(PARAMS, regulated_min_speed_m_s=math.inf)
    wide = paths.drive(traj, start, params=off, duration_s=10.0, speed0=0.5)
    tight = paths.drive(traj, start, params=PARAMS, duration_s=10.0, speed0=0.5)
    swing = {k: float(np.max(np.abs(log["cte"]))) for k, log in (("off", wide), ("on", tight))}
    back = {k: float(20.0 - np.min(log["x"])) for k, log in (("off", wide), ("on", tight))}
    assert swing["on"] < 0.6 * swing["off"]
    assert back["on"] < 0.6 * back["off"]
    # and both end on the path, driving on
    for log in (wide, tight):
        assert abs(log["cte"][-1]) < 0.2 and log["v"][-1] > 5.0


def test_stops_at_the_goal_without_overshoot(paths):
    traj = paths.straight(60.0, speed_m_s=6.0, v_end=0.0, decel=3.0)
    log = paths.drive(traj, (0.0, 0.5, 0.0), duration_s=25.0)
    end_x = float(traj.x_m[-1])
    assert log["arrived"][-1]
    assert log["v"][-1] < 0.05
    assert np.max(log["x"]) < end_x + 0.3  # never past the goal by more than the tolerance
    assert abs(log["x"][-1] - end_x) < 0.5
    assert log["vcmd"][-1] == 0.0 and log["wcmd"][-1] == 0.0


def test_reference_point_never_beyond_the_end(paths):
    traj = paths.straight(30.0, speed_m_s=5.0, v_end=0.0)
    for x in (20.0, 25.0, 28.0, 29.5):
        cmd = pure_pursuit(traj, x, 0.4, 0.0, 5.0, project(traj, x, 0.4), PARAMS)
        assert cmd.target_m[0] <= 30.0 + 1e-9
        if x >= 28.0:  # the end is within L1 = 3 m (from x = 25 it is 5.02 m away)
            assert cmd.target_m == pytest.approx((30.0, 0.0))
    past = pure_pursuit(traj, 30.5, 0.0, 0.0, 0.5, project(traj, 30.5, 0.0), PARAMS)
    assert past.arrived and past.speed_m_s == 0.0 and past.yaw_rate_rad_s == 0.0


def test_far_off_the_path_the_reference_stays_ahead(paths):
    # 10 m off a straight path with L1 = 3 m: L1 grows to sqrt(2) x 10 m, the
    # reference lies 10 m ahead of the projection: a 45 degree intercept.
    traj = paths.straight(100.0, speed_m_s=5.0)
    cmd = pure_pursuit(traj, 20.0, 10.0, 0.0, 5.0, project(traj, 20.0, 10.0), PARAMS)
    assert cmd.lookahead_m == pytest.approx(math.sqrt(2) * 10.0)
    assert cmd.target_m == pytest.approx((30.0, 0.0), abs=1e-6)
    assert cmd.eta_rad == pytest.approx(-math.pi / 4)


def test_speed_leads_the_profile_by_the_lag(paths):
    traj = paths.straight(100.0, speed_m_s=8.0, v_end=0.0, decel=2.0)
    x = 90.0  # 10 m before the end: profile sqrt(2 * 2 * 10) = 6.32 m/s
    prog = project(traj, x, 0.0)
    cmd = pure_pursuit(traj, x, 0.0, 0.0, 6.0, prog, PARAMS)
    # 0.3 s x 6 m/s = 1.8 m further on: sqrt(2 * 2 * 8.2) = 5.73 m/s
    assert cmd.speed_m_s == pytest.approx(math.sqrt(2 * 2.0 * 8.2), abs=0.02)
    no_lead = dataclasses.replace(PARAMS, speed_lead_time_s=0.0)
    assert pure_pursuit(traj, x, 0.0, 0.0, 6.0, prog, no_lead).speed_m_s == pytest.approx(
        prog.speed_m_s
    )


def test_sine_path_with_lookahead_below_a_quarter_wavelength(paths):
    # A 40 m wavelength sine: at 8 m/s the scheduled L1 is 4.8 m < 40 / 4; tracking is tight.
    traj = paths.sine(length_m=300.0, amplitude_m=3.0, wavelength_m=40.0, speed_m_s=8.0)
    log = paths.drive(traj, (0.0, 0.0, math.atan(3.0 * 2 * math.pi / 40.0)), duration_s=30.0)
    steady = log["t"] > 5.0
    assert np.sqrt(np.mean(log["cte"][steady] ** 2)) < 0.3


def test_tracker_keeps_the_arc_position(paths):
    traj = paths.hairpin(leg_m=40.0, gap_m=4.0, speed_m_s=3.0)
    tracker = PathTracker(traj)
    tracker.step(0.0, 0.0, 0.0, 3.0)
    for x in np.arange(1.0, 21.0, 1.0):
        cmd = tracker.step(x, 2.2, 0.0, 3.0)  # nearer the other leg, but on this one
        assert cmd.s_m == pytest.approx(x, abs=1e-6)
        assert cmd.cross_track_m == pytest.approx(2.2)


def test_params_are_validated():
    with pytest.raises(SettingsError, match="lookahead_max_m"):
        build(PurePursuitParams, {"lookahead_min_m": 5.0, "lookahead_max_m": 2.0})
    with pytest.raises(SettingsError, match="wavelength_fraction"):
        build(PurePursuitParams, {"wavelength_fraction": 0.0})


def test_lookahead_has_a_floor_at_a_corner_of_a_few_centimetres():
    # a kink of 4 cm radius (k = 25 1/m): a quarter wavelength is 2 pi / 25 / 4 = 6 cm,
    # a reference too near to steer by; L1 stays at lookahead_floor_m (0.5 m)
    p = PurePursuitParams()
    assert lookahead_distance(0.5, 25.0, p) == pytest.approx(p.lookahead_floor_m)
    assert lookahead_distance(0.5, 2.0, p) == pytest.approx(math.pi / 4)  # above the floor
    with pytest.raises(SettingsError, match="lookahead_floor_m"):
        PurePursuitParams(lookahead_floor_m=3.0)
