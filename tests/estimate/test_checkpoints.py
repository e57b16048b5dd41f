"""Checkpoints: a stage that raised part-way is rolled back (companion.app faults)."""

import math

import numpy as np
import pytest

from companion.estimate.obstacles import ObstacleMap, ObstacleMapParams
from companion.estimate.pose import PoseFilter
from companion.estimate.scan import scan_to_points


def _driven_filter():
    f = PoseFilter()
    for k in range(20):
        t = 0.1 * k
        f.predict(t, 5.0, 0.1)
        f.update_position(t, 5.0 * t, 0.0)
        f.update_heading(t, 0.0)
    return f


def test_a_pose_filter_restored_from_a_checkpoint_is_as_it_was():
    f = _driven_filter()
    before = f.estimate
    cp = f.checkpoint()
    f._ekf.x[:] = math.nan  # an update that failed half-way
    f._ekf.P[0, 0] = math.nan
    f._last_t["position"] = 99.0
    assert not f.finite
    f.restore(cp)
    assert f.finite
    after = f.estimate
    assert (after.x_m, after.y_m, after.heading_rad, after.t_s) == (
        before.x_m,
        before.y_m,
        before.heading_rad,
        before.t_s,
    )
    np.testing.assert_array_equal(after.cov, before.cov)
    # and it goes on as a filter that never saw the failure: the next fix is accepted
    f.predict(2.1)
    assert f.update_position(2.1, 10.5, 0.0).name == "ACCEPTED"


def test_a_non_finite_measurement_raises_and_leaves_the_state_alone():
    f = _driven_filter()
    x = f.estimate.x_m
    with pytest.raises(ValueError, match="not finite"):
        f.update_position(2.1, math.nan, 0.0)
    assert f.finite and f.estimate.x_m == pytest.approx(x, abs=1.0)


def test_an_obstacle_map_restored_from_a_checkpoint_reports_the_same_tracks(synth):
    m = ObstacleMap(ObstacleMapParams())
    rng = np.random.default_rng(3)
    obstacles = [((20.0, 3.0), 2.0), ((25.0, -4.0), 1.5)]
    for k in range(5):
        scan = synth.raycast_scan(0.1 * (k + 1), (0.0, 0.0), 0.0, obstacles, rng=rng)
        m.update(scan_to_points(scan, 0.0, 0.0, 0.0))
    before = m.obstacles(0.5)
    assert len(before) == 2
    cp = m.checkpoint()
    scan = synth.raycast_scan(0.6, (0.0, 0.0), 0.0, [((10.0, 0.0), 1.0)], rng=rng)
    m.update(scan_to_points(scan, 0.0, 0.0, 0.0))
    m._x[:] = math.nan  # a half-folded scan
    m.restore(cp)
    after = m.obstacles(0.5)
    assert [(o.track_id, tuple(o.center_m), o.radius_m) for o in after] == [
        (o.track_id, tuple(o.center_m), o.radius_m) for o in before
    ]
    assert m.t_s == pytest.approx(0.5)


def test_an_obstacle_map_restored_goes_on_exactly_as_a_twin_that_never_saw_the_scan(synth):
    """The checkpoint keeps each track's own state (a shallow save of its attributes): after
    a scan that moved every track, changed its hits and turned one moving, a restored map
    and an untouched twin fold the same later scans to the same tracks, bit for bit."""
    import copy

    m = ObstacleMap(ObstacleMapParams())
    rng = np.random.default_rng(5)

    def obstacles(t):  # one post, one mover at 2 m/s across the view
        return [((20.0, 3.0), 2.0), ((25.0, -6.0 + 2.0 * t), 1.0)]

    for k in range(12):
        t = 0.1 * (k + 1)
        m.update(
            scan_to_points(
                synth.raycast_scan(t, (0.0, 0.0), 0.0, obstacles(t), rng=rng), 0.0, 0.0, 0.0
            )
        )
    twin = copy.deepcopy(m)
    cp = m.checkpoint()
    # a scan that moves the tracks and adds one, then a half-folded state
    scan = synth.raycast_scan(
        1.3,
        (0.0, 0.0),
        0.0,
        [((20.6, 3.4), 2.0), ((25.4, -2.9), 1.0), ((10.0, 0.0), 1.0)],
        rng=np.random.default_rng(9),
    )
    m.update(scan_to_points(scan, 0.0, 0.0, 0.0))
    assert [o.center_m for o in m.obstacles(1.3)] != [o.center_m for o in twin.obstacles(1.3)]
    m._x[:] = math.nan
    m.restore(cp)
    for k in range(12, 20):
        t = 0.1 * (k + 1)
        scan = synth.raycast_scan(t, (0.0, 0.0), 0.0, obstacles(t), rng=np.random.default_rng(k))
        for mm in (m, twin):
            mm.update(scan_to_points(scan, 0.0, 0.0, 0.0))

    def state(mm):
        return [
            (o.track_id, o.center_m, o.velocity_m_s, o.radius_m, o.is_moving)
            for o in mm.obstacles(2.0)
        ]

    assert state(m) == state(twin)
    assert any(o.is_moving for o in m.obstacles(2.0))  # the mover was tracked as one
