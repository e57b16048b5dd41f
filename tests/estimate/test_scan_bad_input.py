"""Absurd OBSTACLE_DISTANCE fields: dropped as a whole, or rays that say nothing."""

import math

import numpy as np
import pytest

from companion.estimate.scan import ObstacleDistanceScan, ScanStatus, scan_to_points
from companion.estimate.seen import SeenSpace


def _scan(d, **kw):
    args = dict(t_s=1.0, distances_cm=d, min_distance_cm=20, max_distance_cm=4000)
    args.update(kw)
    args.setdefault("increment_f_deg", 5.0)
    return ObstacleDistanceScan(**args)


@pytest.mark.parametrize(
    "kw, why",
    [
        (dict(increment_f_deg=0.0, increment_deg=0), "both 0"),
        (dict(increment_f_deg=math.nan), "not a ray step"),
        (dict(increment_f_deg=-math.inf), "not a ray step"),
        (dict(increment_f_deg=1e30), "not a ray step"),
        (dict(angle_offset_deg=math.inf), "angle offset"),
        (dict(frame=7), "unsupported frame"),
        (dict(min_distance_cm=500, max_distance_cm=100), "empty range window"),
        (dict(max_distance_cm=0), "empty range window"),
    ],
)
def test_a_scan_malformed_as_a_whole_is_invalid(kw, why):
    pts = scan_to_points(_scan([300] * 72, **kw), 0.0, 0.0, 0.0)
    assert pts.status is ScanStatus.INVALID and why in pts.reason
    assert pts.n_rays == 0


def test_no_distances_is_invalid():
    pts = scan_to_points(_scan(np.zeros(0, int)), 0.0, 0.0, 0.0)
    assert pts.status is ScanStatus.INVALID and "no distances" in pts.reason


def test_zero_and_below_the_window_are_blind_uint16_max_and_beyond_max_are_clear():
    d = [0, 5, 65535, 4001, 300] + [65535] * 67
    pts = scan_to_points(_scan(d), 0.0, 0.0, 0.0)
    assert pts.status is ScanStatus.OK
    assert pts.valid[:5].tolist() == [False, False, False, False, True]
    assert pts.blind[:5].tolist() == [True, True, False, False, False]
    # a field of view over one turn: rays past 360 deg are not used
    wide = scan_to_points(_scan([300] * 72, increment_f_deg=10.0), 0.0, 0.0, 0.0)
    assert wide.n_rays == 36


def test_a_blind_ray_frees_no_space_a_clear_one_frees_its_range():
    # body frame, heading east (0): ray 0 straight ahead, ray 1 five degrees to the right
    d = [0, 65535] + [300] * 70
    pts = scan_to_points(_scan(d), 0.0, 0.0, 0.0)
    space = SeenSpace()
    space.add(pts)
    ahead = np.array([[10.0, 0.0]])  # along the blind ray 0
    right = np.array([[10.0 * math.cos(-math.radians(5)), 10.0 * math.sin(-math.radians(5))]])
    assert not space.seen(ahead, t_s=1.0)[0]
    assert space.seen(right, t_s=1.0)[0]
