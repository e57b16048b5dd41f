"""Seen-free space: field of view, occlusion behind a return, memory."""

import math

import numpy as np

from companion.estimate.scan import ScanPoints, ScanStatus
from companion.estimate.seen import SeenSpace, SeenSpaceParams


def scan(t_s=0.0, origin=(0.0, 0.0), heading=0.0, fov_deg=120.0, n=61, max_m=40.0, hits=None):
    """A body-aligned scan: rays across the sector, counter-clockwise from the right edge."""
    half = math.radians(fov_deg) / 2
    step = 2 * half / (n - 1)
    ang = heading - half + step * np.arange(n)
    rng = np.full(n, np.nan)
    for k, r in (hits or {}).items():
        rng[k] = r
    valid = np.isfinite(rng)
    o = np.asarray(origin, float)
    pts = np.where(
        valid[:, None], o + rng[:, None] * np.column_stack([np.cos(ang), np.sin(ang)]), np.nan
    )
    return ScanPoints(
        t_s=t_s,
        status=ScanStatus.OK,
        reason="",
        origin_m=o,
        heading_rad=heading,
        ray_angle_rad=ang,
        bearing_rad=ang - heading,
        range_m=rng,
        valid=valid,
        points_m=pts,
        min_range_m=0.2,
        max_range_m=max_m,
        step_rad=step,
    )


def test_sector_range_and_near_field():
    space = SeenSpace(SeenSpaceParams(near_m=2.0))
    space.add(scan())
    pts = np.array(
        [
            [10.0, 0.0],  # ahead, in range
            [39.0, 0.0],  # just in range
            [41.0, 0.0],  # beyond range
            [10.0, 10.0],  # 45 deg left: inside the 60 deg half-angle
            [5.0, 10.0],  # 63 deg left: outside the sector
            [-1.0, 1.0],  # behind but under the body (within near_m)
            [-5.0, 0.0],  # behind
        ]
    )
    assert space.seen(pts, t_s=0.5).tolist() == [True, True, False, True, False, True, False]


def test_occlusion_behind_a_return():
    # the middle ray (index 30, straight ahead) hits something at 15 m
    space = SeenSpace(SeenSpaceParams(occlusion_margin_m=0.5))
    space.add(scan(hits={30: 15.0}))
    pts = np.array([[14.0, 0.0], [14.6, 0.0], [20.0, 0.0], [20.0, 3.0]])
    # free up to 15 - 0.5; the shadow behind; a point off that ray's bearing is free
    assert space.seen(pts, t_s=0.0).tolist() == [True, False, False, True]


def test_memory_and_union_of_scans():
    space = SeenSpace(SeenSpaceParams(memory_s=1.0))
    space.add(scan(t_s=0.0))
    space.add(scan(t_s=0.5, origin=(0.0, 0.0), heading=math.pi / 2))  # looking north
    pts = np.array([[20.0, 0.0], [0.0, 20.0]])
    assert space.seen(pts, t_s=0.9).tolist() == [True, True]
    assert space.seen(pts, t_s=1.2).tolist() == [False, True]  # the first scan is too old
    assert space.seen(pts, t_s=2.0).tolist() == [False, False]
    assert not space.empty and space.last_scan_s == 0.5


def test_a_full_circle_of_rays_covers_every_bearing():
    n = 72
    step = 2 * math.pi / n
    sc = scan(fov_deg=360.0 - math.degrees(step), n=n)
    space = SeenSpace()
    space.add(sc)
    a = np.linspace(0, 2 * math.pi, 50, endpoint=False)
    pts = 10.0 * np.column_stack([np.cos(a), np.sin(a)])
    assert space.seen(pts, t_s=0.0).all()
