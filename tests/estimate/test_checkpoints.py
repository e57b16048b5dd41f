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
