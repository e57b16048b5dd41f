"""Obstacle map: circle fits against ground truth, tracks, moving/static, expiry."""

import dataclasses
import math

import numpy as np
import pytest

from companion.estimate.obstacles import (
    ObstacleMap,
    ObstacleMapParams,
    _propagate,
    _Track,
    cluster_scan,
    fit_clusters,
)
from companion.estimate.scan import ScanStatus, scan_to_points
from companion.settings import SettingsError, build

PARAMS = ObstacleMapParams()


def _single_fit(synth, rng, radius, surface_range, bearing, heading):
    centre = np.array([math.cos(heading + bearing), math.sin(heading + bearing)])
    centre *= surface_range + radius
    scan = synth.raycast_scan(0.0, (0.0, 0.0), heading, [(tuple(centre), radius)], rng=rng)
    fits = fit_clusters(scan_to_points(scan, 0.0, 0.0, heading), PARAMS)
    assert len(fits) == 1
    return np.hypot(*(fits[0].center_m - centre)), abs(fits[0].radius_m - radius)


@pytest.mark.parametrize("radius", [1.0, 2.0, 3.0])
def test_single_scan_circle_fit_accuracy(synth, radius):
    # One scan (72 rays over 120 deg, 2 cm range noise), random bearing and heading.
    # At 35 m a 1 m obstacle spans 2 or 3 rays (2 asin(1/36) = 3.2 deg, 1.67 deg a
    # ray): the width is then only known to a ray, so the bound is on the 80th
    # percentile; tracking over scans does better (next test).
    rng = np.random.default_rng(int(radius * 10))
    for surface_range in (5.0, 10.0, 20.0, 35.0):
        errs = np.array(
            [
                _single_fit(
                    synth, rng, radius, surface_range, rng.uniform(-0.8, 0.8), rng.uniform(-3, 3)
                )
                for _ in range(60)
            ]
        )
        assert np.percentile(errs[:, 0], 80) <= 0.3, surface_range
        assert np.percentile(errs[:, 1], 80) <= 0.3, surface_range
        if surface_range <= 20.0:
            assert np.max(errs) <= 0.3, surface_range


@pytest.mark.parametrize("radius", [1.0, 2.0, 3.0])
def test_tracked_circle_within_0_3_m_from_35_m_in(synth, radius):
    # Approaching at 5 m/s with a slight weave: once the obstacle's near side is
    # within 35 m, the track's centre and radius stay within 0.3 m of the truth.
    rng = np.random.default_rng(int(radius * 100))
    for bearing in (-0.4, 0.05, 0.35):
        centre = 45.0 * np.array([math.cos(bearing), math.sin(bearing)])
        m = ObstacleMap(PARAMS)
        checked = 0
        for k in range(1, 90):
            t = 0.1 * k
            x, h = 5.0 * t, 0.05 * math.sin(2.0 * t)
            surface = math.hypot(centre[0] - x, centre[1]) - radius
            if surface < 5.0:
                break
            scan = synth.raycast_scan(t, (x, 0.0), h, [(tuple(centre), radius)], rng=rng)
            m.update(scan_to_points(scan, x, 0.0, h))
            obs = m.obstacles(t)
            assert len(obs) <= 1
            if obs and surface <= 35.0:
                o = obs[0]
                assert math.dist(o.center_m, centre) <= 0.3
                assert abs(o.radius_m - radius) <= 0.3
                assert not o.is_moving
                checked += 1
        assert checked >= 50


def test_two_close_obstacles_are_two_tracks(synth):
    # Two 1 m circles whose surfaces are 1 m apart, 15 m ahead: one ray passes
    # between them (1 m / 16 m = 3.6 deg, 2 rays' spacing).
    circles = [((16.0, 1.5), 1.0), ((16.0, -1.5), 1.0)]
    rng = np.random.default_rng(3)
    m = ObstacleMap(PARAMS)
    for k in range(1, 11):
        scan = synth.raycast_scan(0.1 * k, (0.0, 0.0), 0.0, circles, rng=rng)
        m.update(scan_to_points(scan, 0.0, 0.0, 0.0))
    obs = sorted(m.obstacles(1.0), key=lambda o: o.center_m[1])
    assert len(obs) == 2
    for o, (c, r) in zip(obs, sorted(circles, key=lambda c: c[0][1]), strict=True):
        assert math.dist(o.center_m, c) < 0.2
        assert abs(o.radius_m - r) < 0.2


def test_an_obstacle_partly_hidden_by_a_nearer_one_is_one_track(synth):
    # A small post in front of a large drum: the drum's returns come in two arcs
    # (left and right of the post). Still one drum, one post, no duplicate.
    circles = [((14.0, 0.3), 0.4), ((22.0, 0.0), 2.5)]
    rng = np.random.default_rng(4)
    m = ObstacleMap(PARAMS)
    for k in range(1, 21):
        t = 0.1 * k
        scan = synth.raycast_scan(t, (0.2 * k, 0.0), 0.0, circles, rng=rng)
        m.update(scan_to_points(scan, 0.2 * k, 0.0, 0.0))
    obs = sorted(m.obstacles(2.0), key=lambda o: o.radius_m)
    assert len(obs) == 2
    assert math.dist(obs[0].center_m, (14.0, 0.3)) < 0.3
    assert math.dist(obs[1].center_m, (22.0, 0.0)) < 0.3
    assert abs(obs[1].radius_m - 2.5) < 0.3


def test_two_joined_objects_are_split(synth):
    # A post 3 m in front of a drum's middle: the range jumps (14 m -> 16.8 m) are
    # within the breakpoint gap (0.3 m + 14 m x 0.2), so the returns form one
    # cluster; the circle fit's residual reveals the join and it is split at the
    # jumps: drum, post, drum.
    circles = [((14.0, -2.9), 0.35), ((17.2, -4.0), 1.5)]
    rng = np.random.default_rng(5)
    scan = synth.raycast_scan(0.0, (0.0, 0.0), 0.0, circles, rng=rng)
    pts = scan_to_points(scan, 0.0, 0.0, 0.0)
    assert len(cluster_scan(pts, PARAMS)) == 1  # joined by the gap rule
    fits = fit_clusters(pts, PARAMS)
    assert len(fits) == 3
    post = fits[1]
    assert math.dist(post.center_m, (14.0, -2.9)) < 0.2
    assert all(math.dist(f.center_m, (17.2, -4.0)) < 0.3 for f in (fits[0], fits[2]))
    no_split = fit_clusters(pts, dataclasses.replace(PARAMS, max_split_rounds=0))
    assert len(no_split) == 1 and no_split[0].rms_residual_m > PARAMS.split_residual_m


def _moving_run(synth, seed, velocity, duration_s=4.0):
    """Vehicle driving a noisy-GPS filtered pose past an obstacle moving at ``velocity``."""
    drive = synth.simulate_drive(seed, duration_s=duration_s + 1.0, heading0_rad=0.0)
    meas = synth.measure_drive(drive, seed)
    run = synth.run_filter(drive, meas, warmup_s=0.0)
    rng = np.random.default_rng(seed)
    # Start the obstacle 25 m ahead of the vehicle's 1 s position, 6 m to the right.
    x1 = drive.at(1.0)
    h = x1[2]
    start = (
        x1[:2]
        + 25.0 * np.array([math.cos(h), math.sin(h)])
        + 6.0 * np.array([math.sin(h), -math.cos(h)])
    )
    v = np.asarray(velocity, float)
    m = ObstacleMap(PARAMS)
    history = []
    for k in range(20, int(duration_s / 0.05), 2):
        est = run.estimates[k]
        t = est.t_s
        truth = drive.at(t)
        centre = start + v * (t - 1.0)
        scan = synth.raycast_scan(t, truth[:2], truth[2], [(tuple(centre), 1.2)], rng=rng)
        pts = scan_to_points(scan, est.x_m, est.y_m, est.heading_rad)
        m.update(
            pts, position_sigma_m=est.position_sigma_m, heading_sigma_rad=est.heading_sigma_rad
        )
        history.append((t, centre.copy(), m.obstacles(t)))
    return history


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_a_moving_obstacle_is_flagged_with_its_velocity_after_about_1_s(synth, seed):
    # 1.5 m/s across the vehicle's path (to its left).
    h0 = synth.simulate_drive(seed, duration_s=5.0, heading0_rad=0.0).at(1.0)[2]
    v = 1.5 * np.array([-math.sin(h0), math.cos(h0)])
    history = _moving_run(synth, seed, v)
    first = min(t for t, _, obs in history if obs)
    for t, centre, obs in history:
        if t < first + 1.2:
            continue
        assert len(obs) == 1
        o = obs[0]
        assert o.is_moving, t - first
        assert math.dist(o.velocity_m_s, v) <= 0.3
        assert math.dist(o.center_m, centre) <= 0.5


def test_an_obstacle_moving_on_a_circle_is_tracked(synth):
    # 1.5 m/s on a 6 m orbit (0.375 m/s^2 centripetal), seen while driving at 0.5 m/s
    # from a pose with 5 cm / 3 mrad error.
    rng = np.random.default_rng(24)
    m = ObstacleMap(PARAMS)
    orbit, r_orb = np.array([25.0, 0.0]), 6.0
    om = 1.5 / r_orb
    errs = []
    for k in range(1, 100):
        t = 0.1 * k
        c = orbit + r_orb * np.array([math.cos(om * t), math.sin(om * t)])
        v = r_orb * om * np.array([-math.sin(om * t), math.cos(om * t)])
        pose = (0.5 * t + rng.normal(0, 0.05), rng.normal(0, 0.05), rng.normal(0, 0.003))
        scan = synth.raycast_scan(t, (0.5 * t, 0.0), 0.0, [(tuple(c), 1.0)], rng=rng)
        m.update(scan_to_points(scan, *pose), position_sigma_m=0.07, heading_sigma_rad=0.003)
        obs = m.obstacles(t)
        assert len(obs) <= 1
        if t > 1.2:
            assert obs and obs[0].is_moving
            errs.append(math.dist(obs[0].velocity_m_s, v))
    assert np.median(errs) <= 0.3


def _orbit_out_of_view(synth, params, out_s=2.5):
    """An orbiter (2.5 m/s counter-clockwise on a 5 m circle: 0.5 rad/s) watched from a
    still sensor for 6 s, then out of view for ``out_s`` (the sensor looks away), then
    in view again for one scan. Returns (the last report in view, the report after
    ``out_s`` out of view with the truth then, the reports once back in view)."""
    rng = np.random.default_rng(31)
    m = ObstacleMap(params)
    centre, r_orb, om = np.array([16.0, 6.0]), 5.0, 0.5

    def truth(t):
        return centre + r_orb * np.array([math.cos(om * t), math.sin(om * t)])

    def scan(t, heading):
        s = synth.raycast_scan(t, (0.0, 0.0), heading, [(tuple(truth(t)), 1.0)], rng=rng)
        m.update(scan_to_points(s, 0.0, 0.0, heading))

    t = 0.0
    while t < 6.0 - 1e-9:
        t += 0.1
        scan(t, 0.0)
    (seen,) = m.obstacles(t)
    while t < 6.0 + out_s - 1e-9:
        t += 0.1
        scan(t, math.pi)  # looking away: the orbit is behind the sensor
    (away,) = m.obstacles(t)
    t += 0.1
    scan(t, 0.0)
    return seen, (away, truth(t - 0.1)), m.obstacles(t)


def test_an_orbiter_out_of_view_is_carried_round_its_circle_and_found_again(synth):
    seen, (away, true_c), back = _orbit_out_of_view(synth, PARAMS)
    assert seen.is_moving
    assert seen.turn_rate_rad_s == pytest.approx(0.5, abs=0.1)  # 2.5 m/s / 5 m
    # 2.5 s out of view: 1.25 rad round the circle. Straight on, the track would be
    # |6.25 (1, 0) - 2 x 5 sin(0.625) (cos 0.625, sin 0.625)| = 3.7 m off the truth
    # (in the frame of its last velocity), beyond the association gate (2 m).
    assert math.dist(away.center_m, true_c) <= 0.8
    # and its track is the one the orbiter's cluster updates when back in view
    (again,) = (o for o in back if o.track_id == seen.track_id)
    assert again.last_seen_s > away.last_seen_s


def test_with_no_turn_rate_an_orbiter_is_carried_straight(synth):
    # the cross-check of the two above: max_turn_rate_rad_s 0 is the constant-velocity
    # model, 3.7 m off after 2.5 s (see above) and a new track once back in view
    p = dataclasses.replace(PARAMS, max_turn_rate_rad_s=0.0)
    seen, (away, true_c), back = _orbit_out_of_view(synth, p)
    assert seen.turn_rate_rad_s == 0.0
    assert math.dist(away.center_m, true_c) > 3.0
    # its track is not updated back in view (the cluster starts a new, tentative one)
    (again,) = (o for o in back if o.track_id == seen.track_id)
    assert again.last_seen_s == away.last_seen_s


def test_a_straight_mover_is_predicted_straight(synth):
    # the crosser of the test above: its turn rate stays near 0 once it is moving
    h0 = synth.simulate_drive(22, duration_s=5.0, heading0_rad=0.0).at(1.0)[2]
    v = 1.5 * np.array([-math.sin(h0), math.cos(h0)])
    rates = [o.turn_rate_rad_s for _, _, obs in _moving_run(synth, 22, v) for o in obs]
    assert max(abs(w) for w in rates) <= 0.1


def test_the_coordinated_turn_prediction_against_closed_form():
    # from (5, 0) at (0, 2.5) m/s turning at 0.5 rad/s: round the circle of radius
    # 2.5 / 0.5 = 5 m about the origin; a quarter turn (pi s) ends at (0, 5), (-2.5, 0)
    x = np.array([[5.0, 0.0, 0.0, 2.5]])
    P = np.eye(4)[None]
    out, _ = _propagate(x, P, np.array([math.pi]), np.array([0.5]), 0.0)
    np.testing.assert_allclose(out[0], [0.0, 5.0, -2.5, 0.0], atol=1e-12)
    # at 0 rad/s, and at a rate too small to divide by, it is constant velocity
    for w in (0.0, 1e-9):
        out, Pn = _propagate(x, P, np.array([2.0]), np.array([w]), 0.0)
        np.testing.assert_allclose(out[0], [5.0, 5.0, 0.0, 2.5], atol=1e-8)
        F = np.eye(4)
        F[:2, 2:] = 2.0 * np.eye(2)
        np.testing.assert_allclose(Pn[0], F @ F.T, atol=1e-8)


@pytest.mark.parametrize("w", [0.0, 0.5, -0.8])
def test_a_tracks_own_prediction_is_the_maps_batch_prediction(w):
    # the two implementations (one track in scalars, each control step; the batch in
    # arrays, each scan) cross-checked
    rng = np.random.default_rng(5)
    a = rng.normal(size=(4, 4))
    tr = _Track(
        track_id=1,
        t_s=1.0,
        x=np.array([3.0, -2.0, 1.5, 2.0]),
        P=a @ a.T,
        radius_m=1.0,
        radius_var=0.01,
        first_seen_s=0.0,
        last_seen_s=1.0,
        turn_rate_rad_s=w,
    )
    x1, P1 = tr.predicted(2.7, 0.5)
    xb, Pb = _propagate(tr.x[None], tr.P[None], np.array([1.7]), np.array([w]), 0.5)
    np.testing.assert_allclose(x1, xb[0], atol=1e-12)
    np.testing.assert_allclose(P1, Pb[0], atol=1e-12)


@pytest.mark.parametrize("raw_pose", [False, True])
def test_static_obstacles_are_never_flagged_moving(synth, raw_pose):
    # 60 s through a field of 40 static obstacles, 1-3 m radius, seen from a pose
    # with 0.2 m position noise: the filtered estimate (what the supervisor
    # passes) or, the worst case, the raw noisy fix and compass.
    seed = 31
    rng = np.random.default_rng(seed)
    drive = synth.simulate_drive(seed, duration_s=60.0)
    meas = synth.measure_drive(drive, seed)
    run = synth.run_filter(drive, meas, warmup_s=0.0)
    xy = drive.state[:, :2]
    lo, hi = xy.min(0) - 30.0, xy.max(0) + 30.0
    circles = []
    while len(circles) < 40:
        c, r = rng.uniform(lo, hi), rng.uniform(1.0, 3.0)
        if np.min(np.hypot(*(xy - c).T)) < r + 3.0:
            continue
        if any(math.dist(c, q) < r + s + 1.0 for q, s in circles):
            continue
        circles.append((tuple(c), r))
    m = ObstacleMap(PARAMS)
    seen = set()
    for k in range(0, len(run.estimates), 2):
        est = run.estimates[k]
        if not est.initialized:
            continue
        t = est.t_s
        truth = drive.at(t)
        scan = synth.raycast_scan(t, truth[:2], truth[2], circles, rng=rng)
        if raw_pose:
            pose = truth[:3] + rng.normal(0.0, [0.2, 0.2, 0.01])
            sig = (0.2, 0.01)
        else:
            pose = (est.x_m, est.y_m, est.heading_rad)
            sig = (est.position_sigma_m, est.heading_sigma_rad)
        m.update(scan_to_points(scan, *pose), position_sigma_m=sig[0], heading_sigma_rad=sig[1])
        for o in m.obstacles(t):
            assert not o.is_moving, (t, o)
            seen.add(o.track_id)
    assert len(seen) >= 15  # the drive did see a good part of the field


def test_tracks_expire_in_view_and_are_kept_out_of_view(synth):
    rng = np.random.default_rng(41)
    a, b = ((20.0, 0.0), 1.0), ((20.0, 8.0), 1.0)
    p = dataclasses.replace(PARAMS, ttl_s=1.0, out_of_view_ttl_s=5.0)
    m = ObstacleMap(p)

    def scan(t, circles, heading=0.0):
        s = synth.raycast_scan(t, (0.0, 0.0), heading, circles, rng=rng)
        return m.update(scan_to_points(s, 0.0, 0.0, heading))

    t = 0.0
    for _ in range(10):
        t += 0.1
        scan(t, [a, b])
    ids = {o.center_m[1] > 4.0: o.track_id for o in m.obstacles(t)}
    assert len(ids) == 2
    # Obstacle a disappears (it was a person who walked off) while in full view:
    # dropped once it has been missed for ttl_s (1 s) of in-view scans.
    for _ in range(9):  # 0.9 s
        t += 0.1
        scan(t, [b])
        assert ids[False] in {o.track_id for o in m.obstacles(t)}
    for _ in range(3):  # 1.2 s
        t += 0.1
        scan(t, [b])
    assert {o.track_id for o in m.obstacles(t)} == {ids[True]}
    # The vehicle turns its back on b: out of view it is kept past ttl_s ...
    last_seen = m.obstacles(t)[0].last_seen_s
    while t < last_seen + 4.5:
        t += 0.1
        scan(t, [b], heading=math.pi)
    assert {o.track_id for o in m.obstacles(t)} == {ids[True]}
    # ... until out_of_view_ttl_s (5 s) since it was last seen.
    while t < last_seen + 5.3:
        t += 0.1
        scan(t, [b], heading=math.pi)
    assert m.obstacles(t) == ()


def test_a_hidden_obstacle_is_kept(synth):
    # b is behind a (in the shadow) after a moves in front of it: not "in view",
    # so missing returns from b do not expire it.
    rng = np.random.default_rng(42)
    m = ObstacleMap(PARAMS)
    b = ((25.0, 0.0), 1.0)
    t = 0.0
    for _ in range(5):
        t += 0.1
        m.update(scan_to_points(synth.raycast_scan(t, (0, 0), 0.0, [b], rng=rng), 0, 0, 0.0))
    wall = ((12.0, 0.0), 2.5)
    for _ in range(30):
        t += 0.1
        m.update(scan_to_points(synth.raycast_scan(t, (0, 0), 0.0, [wall, b], rng=rng), 0, 0, 0.0))
    centres = sorted(o.center_m[0] for o in m.obstacles(t))
    assert len(centres) == 2 and centres[1] == pytest.approx(25.0, abs=0.3)


def test_refused_scans(synth):
    m = ObstacleMap()
    s = synth.raycast_scan(1.0, (0, 0), 0.0, [((10.0, 0.0), 1.0)])
    assert m.update(scan_to_points(s, 0, 0, 0.0)).n_clusters == 1
    stale = m.update(scan_to_points(s, 0, 0, 0.0))  # same time again
    assert stale.status == ScanStatus.INVALID and "stale" in stale.reason
    s2 = synth.raycast_scan(1.1, (0, 0), 0.0, [((10.0, 0.0), 1.0)])
    bad = m.update(scan_to_points(s2, 0, 0, 0.0), position_sigma_m=math.inf)
    assert bad.status == ScanStatus.INVALID and "pose uncertainty" in bad.reason


def test_the_map_is_deterministic(synth):
    rng = np.random.default_rng(43)
    scans = [
        synth.raycast_scan(0.1 * k, (0.5 * k, 0), 0.0, [((20, 2), 1.0), ((30, -5), 2.0)], rng=rng)
        for k in range(1, 20)
    ]
    maps = [ObstacleMap(), ObstacleMap()]
    for mp in maps:
        for k, s in enumerate(scans, start=1):
            mp.update(scan_to_points(s, 0.5 * k, 0.0, 0.0))
    assert maps[0].obstacles(2.0) == maps[1].obstacles(2.0)
    assert len(maps[0].obstacles(2.0)) == 2


def test_params_are_validated():
    with pytest.raises(SettingsError, match="max_radius_m"):
        build(ObstacleMapParams, {"min_radius_m": 3.0, "max_radius_m": 2.0})
    with pytest.raises(SettingsError, match="stationary_speed_m_s"):
        build(ObstacleMapParams, {"stationary_speed_m_s": 0.9, "moving_speed_m_s": 0.5})
    with pytest.raises(SettingsError, match="ttl_s"):
        build(ObstacleMapParams, {"ttl_s": 0})
    with pytest.raises(SettingsError, match="min_turn_rate_rad_s"):
        build(ObstacleMapParams, {"min_turn_rate_rad_s": 0.5, "max_turn_rate_rad_s": 0.4})
    build(ObstacleMapParams, {"min_turn_rate_rad_s": 0.5, "max_turn_rate_rad_s": 0.0})  # off


def test_a_mover_that_stops_turns_static_after_its_dwell_and_keeps_its_moving_time(synth):
    # 2 m/s across the sensor's view for 3 s, then stopped: moving, then static again,
    # and never a switch sooner than moving_min_dwell_s after the last one
    rng = np.random.default_rng(51)
    p = dataclasses.replace(PARAMS, moving_min_dwell_s=1.5)
    m = ObstacleMap(p)
    start, v = np.array([20.0, -6.0]), np.array([0.0, 2.0])
    flags, since = [], set()
    for k in range(1, 90):
        t = 0.1 * k
        c = start + v * min(t, 3.0)
        scan = synth.raycast_scan(t, (0.0, 0.0), 0.0, [(tuple(c), 1.0)], rng=rng)
        m.update(
            scan_to_points(scan, 0.0, 0.0, 0.0), position_sigma_m=0.05, heading_sigma_rad=0.003
        )
        obs = m.obstacles(t)
        if obs:
            flags.append((t, obs[0].is_moving))
            if obs[0].moving_since_s is not None:
                since.add(obs[0].moving_since_s)
    assert any(f for _, f in flags[:30])  # it was judged moving while it moved
    assert not flags[-1][1]  # and static once it stopped
    switches = [t for (t, f), (_, g) in zip(flags, flags[1:], strict=False) if f != g]
    assert all(b - a >= 1.5 - 1e-9 for a, b in zip(switches, switches[1:], strict=False))
    assert len(since) == 1 and min(since) <= 3.0  # the first time it turned moving


@pytest.mark.parametrize("lateral_m", [0.0, 2.5])
def test_a_wall_of_posts_is_never_flagged_moving(synth, lateral_m):
    # Five 2 m posts 3.5 m apart (overlapping by 0.5 m: one wall, 18 m long) across
    # the path, approached from 42 m at 5 m/s. The wall is one cluster cut into
    # pieces whose fits change from scan to scan; a piece whose centre slides along
    # the wall has a speed, but the rest of the wall still hides where it was, so
    # no piece turns moving (each did, at up to 5 m/s, with the speed test alone).
    rng = np.random.default_rng(41)
    wall = [((45.0, y + lateral_m), 2.0) for y in (-7.0, -3.5, 0.0, 3.5, 7.0)]
    m = ObstacleMap(PARAMS)
    hits = 0
    for k in range(70):
        t = 0.1 * (k + 1)
        x = 3.0 + 5.0 * t
        scan = synth.raycast_scan(t, (x, 0.0), 0.0, wall, rng=rng)
        m.update(scan_to_points(scan, x, 0.0, 0.0), position_sigma_m=0.05, heading_sigma_rad=0.003)
        obs = m.obstacles(t)
        hits += len(obs)
        assert not any(o.is_moving for o in obs), (t, [o for o in obs if o.is_moving])
    assert hits > 100  # the wall was seen all along


def test_a_track_turns_moving_only_once_it_has_left_its_anchor_free(synth):
    # A track fitted at (20, 0), radius 1, seen from the origin; where it was static
    # (its anchor) decides whether its speed may mean motion.
    scan = synth.raycast_scan(1.0, (0.0, 0.0), 0.0, [((20.0, 0.0), 1.0)])
    pts = scan_to_points(scan, 0.0, 0.0, 0.0)
    m = ObstacleMap(PARAMS)

    def vacated(anchor):
        tr = _Track(
            track_id=1, t_s=1.0, x=np.zeros(4), P=np.eye(4), radius_m=1.0, radius_var=0.0,
            first_seen_s=0.0, last_seen_s=1.0, anchor_m=anchor,
        )  # fmt: skip
        return bool(m._vacated([tr], np.array([[20.0, 0.0]]), np.array([1.0]), pts)[0])

    assert vacated((20.0, 3.0))  # the rays to where it was pass beyond: it left it free
    assert vacated((20.5, 0.3))  # the rays to it meet only the track itself, where it is
    assert vacated((-5.0, 0.0))  # out of the sector: the scan says nothing of it
    assert vacated(None)  # no anchor: the speed test alone decides
    # something else in front of where it was: still filled or hidden (a wall piece)
    scan = synth.raycast_scan(1.0, (0.0, 0.0), 0.0, [((20.0, 0.0), 1.0), ((22.0, 4.0), 1.0)])
    pts = scan_to_points(scan, 0.0, 0.0, 0.0)
    assert not vacated((23.0, 4.2))


def test_the_pieces_of_a_split_cluster_are_marked(synth):
    # Four 2 m posts 3.5 m apart (one wall) seen from 20 m: one cluster, cut into pieces;
    # a lone post is one cluster, fitted whole.
    wall = [((20.0, y), 2.0) for y in (-5.25, -1.75, 1.75, 5.25)]
    for circles, pieces in ((wall, True), ([((20.0, 0.0), 2.0)], False)):
        scan = synth.raycast_scan(0.0, (0.0, 0.0), 0.0, circles, rng=np.random.default_rng(5))
        fits = fit_clusters(scan_to_points(scan, 0.0, 0.0, 0.0), PARAMS)
        assert len(fits) >= (2 if pieces else 1)
        assert all(f.piece == pieces for f in fits), fits


def test_static_tracks_under_the_body_are_forgotten_once_out_of_the_scan(synth):
    # Posts seen ahead at (20, 0) r 1 and (20, 6) r 1, then the vehicle "is" at (20, 0.5):
    # its body (a disc of 1 m) overlaps the first by 1 + 1 - 0.5 = 1.5 m, more than
    # body_overlap_m (0.5): nothing static can be there (a mover that stood there has
    # left). The second is 5.5 m away and stays; so does the first while the latest scan
    # still sees it, and a shallow overlap (0.4 m at 20, 1.6) is not enough.
    m = ObstacleMap(PARAMS)
    posts = [((20.0, 0.0), 1.0), ((20.0, 6.0), 1.0)]
    for k in range(3):
        scan = synth.raycast_scan(0.1 * k, (0.0, 0.0), 0.0, posts, rng=np.random.default_rng(k))
        m.update(
            scan_to_points(scan, 0.0, 0.0, 0.0), position_sigma_m=0.05, heading_sigma_rad=0.003
        )
    assert len(m.obstacles(0.2)) == 2
    assert m.forget_under((20.0, 0.5), 1.0) == 0  # both in the latest scan
    scan = synth.raycast_scan(0.3, (0.0, 0.0), math.pi, posts)  # looking away
    m.update(
        scan_to_points(scan, 0.0, 0.0, math.pi), position_sigma_m=0.05, heading_sigma_rad=0.003
    )
    assert m.forget_under((20.0, 1.6), 1.0) == 0  # 1 + 1 - 1.6 = 0.4 m: kept
    assert m.forget_under((20.0, 0.5), 1.0) == 1
    (left,) = m.obstacles(0.3)
    assert math.dist(left.center_m, (20.0, 6.0)) < 0.3
