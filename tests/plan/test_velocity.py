"""Highest allowable velocity profile: limits, closed forms, optimality, and toppra as the oracle."""

import dataclasses

import numpy as np
import pytest

from companion.plan import smooth as sm
from companion.plan.trajectory import build_trajectory, trajectory_from_samples
from companion.plan.types import Limits
from companion.plan.velocity import max_speed_for_curvature, time_along, velocity_profile

LIM = Limits(max_speed_m_s=10.0, max_tangential_accel_m_s2=3.0, max_radial_accel_m_s2=5.0)

PATHS = {
    "corner": np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0]]),
    "s-bend": np.array([[0.0, 0.0], [30.0, 0.0], [40.0, 15.0], [70.0, 15.0]]),
    "hairpin": np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 8.0], [0.0, 8.0]]),
}


def assert_within_limits(s, k, v, *, v_max, at_max, ar_max, v0, vf, exact_ends=True):
    eps = 1e-9
    assert np.all(v >= 0.0)
    assert np.all(v <= v_max * (1 + eps))
    assert np.all(v * v * np.abs(k) <= ar_max * (1 + eps))
    assert np.all(np.abs(np.diff(v * v)) <= 2 * at_max * np.diff(s) * (1 + eps) + 1e-12)
    if exact_ends:
        assert v[0] == pytest.approx(v0) and v[-1] == pytest.approx(vf)
    else:  # v0 and vf are reached when the limits allow, never exceeded
        assert v[0] <= v0 * (1 + eps) and v[-1] <= vf * (1 + eps)


def test_profile_respects_every_limit_on_random_curvature():
    rng = np.random.default_rng(8)
    for _ in range(30):
        n = rng.integers(2, 400)
        s = np.cumsum(rng.uniform(0.01, 0.5, n)) - 0.3
        k = rng.normal(0.0, 0.3, n) * (rng.uniform(size=n) < 0.5)
        v_max, at_max, ar_max = rng.uniform(1, 15), rng.uniform(0.5, 4), rng.uniform(1, 8)
        v0 = min(rng.uniform(0, v_max), max_speed_for_curvature(k[0], ar_max, v_max))
        vf = min(rng.uniform(0, v_max), max_speed_for_curvature(k[-1], ar_max, v_max))
        v = velocity_profile(s, k, v_max=v_max, at_max=at_max, ar_max=ar_max, v0=v0, vf=vf)
        assert_within_limits(
            s, k, v, v_max=v_max, at_max=at_max, ar_max=ar_max, v0=v0, vf=vf, exact_ends=False
        )
        # optimality certificate: at every sample some limit is active (no sample can rise)
        w = v * v
        cap = max_speed_for_curvature(k, ar_max, v_max) ** 2
        cap[0], cap[-1] = min(cap[0], v0 * v0), min(cap[-1], vf * vf)
        ds = np.diff(s)
        active = np.isclose(w, cap, rtol=1e-9, atol=1e-12)
        active[1:] |= np.isclose(w[1:], w[:-1] + 2 * at_max * ds, rtol=1e-9, atol=1e-12)
        active[:-1] |= np.isclose(w[:-1], w[1:] + 2 * at_max * ds, rtol=1e-9, atol=1e-12)
        assert active.all()


def test_straight_line_closed_forms():
    s = np.linspace(0.0, 20.0, 401)
    k = np.zeros_like(s)
    # triangle: peak sqrt(a L) = sqrt(2 * 20) at the middle, time 2 sqrt(L / a) = 2 sqrt(10)
    v = velocity_profile(s, k, v_max=100.0, at_max=2.0, ar_max=1.0)
    assert v.max() == pytest.approx(np.sqrt(40.0))
    assert time_along(s, v)[-1] == pytest.approx(2 * np.sqrt(10.0))
    # trapezoid with v_max = 4: 4 m to accelerate (16 / (2 * 2)), 12 m cruise, 4 m to stop:
    # 2 + 3 + 2 = 7 s
    v = velocity_profile(s, k, v_max=4.0, at_max=2.0, ar_max=1.0)
    assert time_along(s, v)[-1] == pytest.approx(7.0)
    # start at speed, end at rest: the last 4 m (16 / 4) decelerate
    v = velocity_profile(s, k, v_max=4.0, at_max=2.0, ar_max=1.0, v0=4.0, vf=0.0)
    assert v[0] == 4.0 and v[s < 16.0].min() == pytest.approx(4.0)


def test_constant_curvature_arc_and_turning_point_speed():
    s = np.linspace(0.0, 50.0, 201)
    k = np.where((s > 20) & (s < 30), 0.2, 0.0)
    v = velocity_profile(s, k, v_max=10.0, at_max=3.0, ar_max=5.0, v0=10.0, vf=10.0)
    assert v[(s > 20) & (s < 30)] == pytest.approx(np.sqrt(5.0 / 0.2))  # sqrt(ar / k) = 5
    assert v[0] == 10.0 and v[-1] == 10.0


def test_turning_points_of_a_smoothed_path_get_their_curvature_limited_speed():
    path = sm.smooth_path(PATHS["s-bend"])
    traj = build_trajectory(path, LIM, v0_m_s=0.0, vf_m_s=0.0, spacing_m=0.5)
    samples = path.sample(0.5)
    assert np.all(np.diff(traj.s_m) <= 0.5 + 1e-12)
    v_tp = [max_speed_for_curvature(c.kappa_max_1_m, 5.0, 10.0) for c in path.corners]
    for vt, i in zip(v_tp, samples.turning_indices, strict=True):
        assert traj.speed_m_s[i] <= vt * (1 + 1e-12)
        # the turning point is a local minimum of the profile
        assert (
            traj.speed_m_s[i] <= traj.speed_m_s[i - 1]
            and traj.speed_m_s[i] <= traj.speed_m_s[i + 1]
        )
    # the tightest corner, far from both ends, is driven exactly at its limit
    tightest = int(np.argmin(v_tp))
    assert traj.speed_m_s[samples.turning_indices[tightest]] == pytest.approx(v_tp[tightest])
    assert_within_limits(
        traj.s_m, traj.curvature_1_m, traj.speed_m_s, v_max=10, at_max=3, ar_max=5, v0=0, vf=0
    )


def test_time_along_is_exact_for_constant_acceleration():
    a = 1.5
    t_true = np.linspace(0.0, 4.0, 9)
    s = 0.5 * a * t_true**2
    assert time_along(s, a * t_true) == pytest.approx(t_true)
    # never reached: zero speed at both ends of an interval
    assert time_along(np.array([0.0, 1.0]), np.zeros(2))[-1] == np.inf


def test_speed_for_curvature_and_input_checks():
    assert max_speed_for_curvature(0.0, 5.0, 10.0) == 10.0
    assert max_speed_for_curvature(-0.2, 5.0, 10.0) == pytest.approx(5.0)  # sqrt(5 / 0.2)
    assert max_speed_for_curvature(np.array([0.05, 1.25]), 5.0, 8.0) == pytest.approx([8.0, 2.0])
    s, k = np.linspace(0, 10, 11), np.full(11, 0.2)
    # vf = 9 cannot be reached 1 m after a 0.2 1/m curve (sqrt(5 / 0.2) = 5): the profile
    # ends as fast as it can, sqrt(25 + 2 * 3 * 1) = sqrt(31)
    k2 = np.where(s < 9.5, 0.2, 0.0)
    v = velocity_profile(s, k2, v_max=10, at_max=3, ar_max=5, v0=0.0, vf=9.0)
    assert v[-1] == pytest.approx(np.sqrt(31.0))
    # v0 above the curvature limit sqrt(5 / 0.2) = 5 is lowered to it
    assert velocity_profile(s, k, v_max=10, at_max=3, ar_max=5, v0=9.0)[0] == pytest.approx(5.0)
    with pytest.raises(ValueError, match="at_max"):
        velocity_profile(s, k, v_max=10, at_max=0, ar_max=5)
    with pytest.raises(ValueError, match="v0"):
        velocity_profile(s, k, v_max=10, at_max=1, ar_max=5, v0=-1)
    with pytest.raises(ValueError, match="increasing"):
        velocity_profile(s[::-1], k, v_max=10, at_max=1, ar_max=5)


# --------------------------------------------------------------------------- toppra oracle


def toppra_duration(traj, *, v0, vf, gridpoints=2001):
    """Time-optimal duration from toppra on a spline through our samples.

    Mapping: the geometric path is q(s) = (x(s), y(s)), a cubic spline over our arc
    length. With path velocity sd and acceleration sdd, the vehicle's tangential and
    radial accelerations are

        a_t = |q'| sdd + (q'.q'' / |q'|) sd^2,    a_r = (|q' x q''| / |q'|) sd^2,

    linear in (u, x) = (sdd, sd^2): toppra's canonical linear constraint
    a u + b x + c in {F v <= g} with |a_t| <= at_max, |a_r| <= ar_max, and
    x <= v_max^2 / |q'|^2 as the bound on x. Duration from sd on toppra's grid with
    the same constant-acceleration formula 2 ds / (sd_i + sd_(i+1)).
    """
    toppra = pytest.importorskip("toppra")
    from toppra.constraint.linear_constraint import LinearConstraint

    toppra.setup_logging("WARNING")

    class TangentialRadialAccel(LinearConstraint):
        def __init__(self):
            super().__init__()
            self.dof = 2
            self.identical = True

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            d1, d2 = path(gridpoints, 1), path(gridpoints, 2)
            speed = np.hypot(d1[:, 0], d1[:, 1])
            cross = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
            n = gridpoints.size
            a = np.column_stack([speed, np.zeros(n)])
            b = np.column_stack([np.sum(d1 * d2, 1) / speed, cross / speed])
            c = np.zeros((n, 2))
            F = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
            at, ar = LIM.max_tangential_accel_m_s2, LIM.max_radial_accel_m_s2
            g = np.array([at, at, ar, ar])
            xbound = np.column_stack([np.zeros(n), LIM.max_speed_m_s**2 / speed**2])
            return a, b, c, F, g, None, xbound

    geo = toppra.SplineInterpolator(traj.s_m, traj.xy_m)
    grid = np.linspace(0.0, traj.s_m[-1], gridpoints)
    inst = toppra.algorithm.TOPPRA(
        [TangentialRadialAccel()], geo, gridpoints=grid, parametrizer="ParametrizeConstAccel"
    )
    _, sd, _ = inst.compute_parameterization(v0, vf)
    assert sd is not None, "toppra found no parametrisation"
    return float(np.sum(2.0 * np.diff(grid) / (sd[:-1] + sd[1:])))


@pytest.mark.parametrize("name", sorted(PATHS))
@pytest.mark.parametrize(("v0", "vf"), [(0.0, 0.0), (4.0, 2.0)])
def test_traversal_time_within_one_percent_of_toppra(name, v0, vf):
    path = sm.smooth_path(PATHS[name])
    traj = build_trajectory(path, LIM, v0_m_s=v0, vf_m_s=vf, spacing_m=0.25)
    assert_within_limits(
        traj.s_m, traj.curvature_1_m, traj.speed_m_s, v_max=10, at_max=3, ar_max=5, v0=v0, vf=vf
    )
    reference = toppra_duration(traj, v0=v0, vf=vf)
    assert traj.duration_s == pytest.approx(reference, rel=0.01)


def test_trajectory_from_samples_matches_build_trajectory():
    path = sm.smooth_path(PATHS["hairpin"])
    a = build_trajectory(path, LIM, spacing_m=0.4)
    b = trajectory_from_samples(path.sample(0.4), LIM)
    assert a.t_s == pytest.approx(b.t_s) and a.duration_s > 0
    assert a.max_curvature_1_m == pytest.approx(path.max_curvature_1_m)
    assert a.length_m == pytest.approx(path.length_m)


def test_a_speed_cap_over_part_of_the_path():
    """v_cap (the escape lead-in's): kept where given, left at at_max after, and None or an
    all-inf cap changes nothing, to the bit."""
    s = np.linspace(0.0, 50.0, 101)  # a straight 50 m, samples 0.5 m apart
    k = np.zeros_like(s)
    kw = dict(v_max=10.0, at_max=3.0, ar_max=5.0, v0=0.0, vf=0.0)
    plain = velocity_profile(s, k, **kw)
    np.testing.assert_array_equal(velocity_profile(s, k, v_cap=None, **kw), plain)
    np.testing.assert_array_equal(
        velocity_profile(s, k, v_cap=np.full(s.size, np.inf), **kw), plain
    )
    cap = np.where(s <= 5.0, 2.0, np.inf)  # 2 m/s over the first 5 m
    v = velocity_profile(s, k, v_cap=cap, **kw)
    assert v[s <= 5.0].max() == pytest.approx(2.0)
    # from rest at 3 m/s^2, 2 m/s after 2^2 / (2 x 3) = 0.667 m
    assert v[s == 0.5][0] == pytest.approx(np.sqrt(2 * 3.0 * 0.5))
    assert v[s == 1.0][0] == pytest.approx(2.0)
    # after the cap, up from 2 m/s at 3 m/s^2: v^2 = 4 + 6 (s - 5) until braking for the end
    after = (s > 5.0) & (s < 20.0)
    np.testing.assert_allclose(v[after], np.sqrt(4.0 + 6.0 * (s[after] - 5.0)))
    assert_within_limits(s, k, v, v_max=10.0, at_max=3.0, ar_max=5.0, v0=0.0, vf=0.0)
    with pytest.raises(ValueError, match="v_cap"):
        velocity_profile(s, k, v_cap=np.ones(3), **kw)


def test_the_yaw_rate_limit_caps_the_speed_on_tight_curves():
    """v |k| <= max_yaw_rate. The hairpin's tightest curvature is 0.325 1/m (radius 3.08 m):
    ar_max alone allows sqrt(5 / 0.325) = 3.92 m/s there; 1 rad/s allows 3.08 m/s (it
    binds), 1.5 rad/s 4.62 m/s (it does not). With no yaw-rate limit (inf, the default) the
    profile is the paper's."""
    path = sm.smooth_path(PATHS["hairpin"])
    samples = path.sample(0.4)
    plain = trajectory_from_samples(samples, LIM)
    k = np.abs(samples.limit_curvature_1_m)
    tight = int(np.argmax(k))
    assert k[tight] == pytest.approx(0.325, abs=1e-3)
    assert plain.speed_m_s[tight] == pytest.approx(np.sqrt(5.0 / k[tight]))
    for w_max, at_tight in ((1.0, 1.0 / k[tight]), (1.5, np.sqrt(5.0 / k[tight]))):
        lim = dataclasses.replace(LIM, max_yaw_rate_rad_s=w_max)
        v = trajectory_from_samples(samples, lim).speed_m_s
        assert np.all(v * k <= w_max * (1 + 1e-9))
        assert np.all(v <= plain.speed_m_s + 1e-12)
        assert v[tight] == pytest.approx(at_tight)


def test_the_yaw_rate_cap_is_held_from_a_lag_s_travel_before_the_curve():
    """With a speed lag of 0.3 s and v_max 10 m/s the cap of the tightest sample holds over
    the 0.3 x 10 = 3 m before it (a lagging vehicle is still slowing a lag's travel after its
    command), and nowhere is the speed above the cap without the lag."""
    path = sm.smooth_path(PATHS["hairpin"])
    samples = path.sample(0.4)
    s, k = samples.s_m, np.abs(samples.limit_curvature_1_m)
    tight = int(np.argmax(k))
    no_lag = dataclasses.replace(LIM, max_yaw_rate_rad_s=1.0)
    lag = dataclasses.replace(no_lag, speed_lag_s=0.3)
    v0 = trajectory_from_samples(samples, no_lag).speed_m_s
    v1 = trajectory_from_samples(samples, lag).speed_m_s
    before = (s >= s[tight] - 3.0 + 1e-9) & (s <= s[tight])
    assert np.all(v1[before] <= 1.0 / k[tight] * (1 + 1e-9))  # 3.08 m/s, held 3 m early
    assert np.all(v1 <= v0 + 1e-12)
    assert v1[s < s[tight] - 3.0].max() > 1.0 / k[tight] + 0.5  # and not further back


def test_a_kink_is_taken_at_the_least_curve_speed_not_crawled():
    """A smoothed turn-back can leave a kink of a few cm radius (51 1/m seen in a run): the
    yaw-rate cap alone, 1.5 / 51 = 0.03 m/s held over the 3 m before it, left the rover
    crawling for 100 s. The cap never asks for less than ``min_curve_speed_m_s`` (0.5 m/s);
    at the kink itself the radial limit still binds, sqrt(5 / 51) = 0.31 m/s."""
    s = np.arange(0.0, 20.0, 0.5)
    k = np.zeros_like(s)
    kink = 20
    k[kink] = 51.0
    from companion.plan.smooth import PathSamples

    samples = PathSamples(
        s_m=s,
        x_m=s,
        y_m=np.zeros_like(s),
        heading_rad=np.zeros_like(s),
        curvature_1_m=k,
        limit_curvature_1_m=k,
        corner_index=np.full(s.size, -1),
        turning_indices=np.zeros(0, int),
    )
    lim = dataclasses.replace(LIM, max_yaw_rate_rad_s=1.5, speed_lag_s=0.3)
    v = trajectory_from_samples(samples, lim).speed_m_s
    assert v[kink] == pytest.approx(np.sqrt(5.0 / 51.0))  # the radial limit
    held = (s >= s[kink] - 3.0) & (s < s[kink])
    # 0.5 m/s over the 3 m before it (0.5 m back, the profile allows sqrt(0.31^2 + 2 3 0.5))
    np.testing.assert_allclose(v[held], 0.5)
    crawl = dataclasses.replace(lim, min_curve_speed_m_s=0.0)
    assert trajectory_from_samples(samples, crawl).speed_m_s[held].max() < 0.04  # 1.5 / 51
