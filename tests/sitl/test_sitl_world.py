"""World geometry and the ground-truth checks, against closed forms."""

import math

import numpy as np
import pytest
from _sitl_helpers import scenario

from companion.mission.scenario import ObstacleKind, ObstacleSpec, parse_scenario
from sitl.world import Corridor, ObstacleField, TruthMonitor, body_clearances, body_outline


def test_obstacle_field_matches_the_scenario_format():
    specs = scenario("paper-fig20").obstacles
    field = ObstacleField(specs)
    for t in (0.0, 3.7, 41.0):
        pos = field.positions_at(t)
        vel = field.velocities_at(t)
        for i, s in enumerate(specs):
            assert tuple(pos[i]) == pytest.approx(s.position_at(t), abs=1e-12)
            assert tuple(vel[i]) == pytest.approx(s.velocity_at(t), abs=1e-12)


def test_body_clearance_closed_forms():
    # body 3 x 2 m at the origin facing east; circle radius 1
    c = lambda x, y, h=0.0: body_clearances(0, 0, h, 3.0, 2.0, [[x, y]], [1.0])[0]  # noqa: E731
    assert c(5.0, 0.0) == pytest.approx(5.0 - 1.5 - 1.0)  # ahead: centre - half length - r
    assert c(0.0, 4.0) == pytest.approx(4.0 - 1.0 - 1.0)  # beside: centre - half width - r
    assert c(3.5, 3.0) == pytest.approx(math.hypot(2.0, 2.0) - 1.0)  # off the corner
    assert c(2.0, 0.0) == pytest.approx(-0.5)  # overlapping by 0.5 m
    assert c(0.0, 0.0) == pytest.approx(-1.0 - 1.0)  # centre inside: nearest side 1 m + r
    # rotated 90 deg: the long side now points north
    assert c(0.0, 5.0, math.pi / 2) == pytest.approx(5.0 - 1.5 - 1.0)


def test_corridor_distance_outside_the_union_of_stadiums():
    cor = Corridor([(0, 0), (100, 0), (100, 100)], [20, 10])
    pts = np.array([[50, 0], [50, 10], [50, 14], [-15, 0], [120, -20], [100, 50], [108, 50]])
    d = cor.distances_outside(pts)
    # inside; on the edge; 4 m out; 5 m behind the start cap; the corner cap (r 10) at
    # hypot(20, 20); inside leg 2; 3 m outside leg 2 (half width 5)
    assert d == pytest.approx([0, 0, 4, 5, math.hypot(20, 20) - 10, 0, 3])


def test_outline_points_lie_on_the_rectangle():
    pts = body_outline(10.0, 5.0, math.pi / 2, 3.0, 2.0)  # facing north
    assert pts[:, 0].min() == pytest.approx(9.0) and pts[:, 0].max() == pytest.approx(11.0)
    assert pts[:, 1].min() == pytest.approx(3.5) and pts[:, 1].max() == pytest.approx(6.5)


def test_monitor_collisions_clearance_excursion_goal():
    data = {
        "name": "t",
        "origin": {"lat_deg": 37, "lon_deg": -122},
        "mission": {"waypoints_m": [[0, 0], [100, 0]], "widths_m": [10], "goal_radius_m": 2},
        "vehicle": {"length_m": 3, "width_m": 2},
        "obstacles": [{"kind": "static", "center_m": [50, 0], "radius_m": 1}],
    }
    sc = parse_scenario(data)
    mon = TruthMonitor(sc, sc.mission.goal_radius_m)
    centres = ObstacleField(sc.obstacles).positions_at(0.0)
    dt = 0.1
    for k in range(951):  # along y = 4.5 from x = 5: body edge 0.5 m outside the half width
        x = 5.0 + k * 0.1
        mon.update(k * dt, dt, x, 4.5 if x < 60 else 0.0, 0.0, 1.0, 0.0, 0.0, centres)
    assert mon.max_excursion_m == pytest.approx(0.5)  # 4.5 + 1 - 5
    assert mon.excursion_time_s == pytest.approx(55.0, abs=0.15)  # x in [5, 60) at 1 m/s
    assert mon.min_clearance_m == pytest.approx(4.5 - 1.0 - 1.0)  # passed beside it
    assert mon.events == []
    assert mon.goal_time_s == pytest.approx(93.0)  # first within 2 m of (100, 0): x = 98
    # 949 steps of 0.1 m plus the diagonal step (0.1, -4.5) at x = 60
    assert mon.distance_m == pytest.approx(94.9 + math.hypot(0.1, 4.5), abs=1e-6)
    # at x = 0 the start cap is round: the rear corner (-1.5, 5.5) is hypot(1.5, 5.5) - 5 out
    mon.update(0.0, dt, 0.0, 4.5, 0.0, 0.0, 0.0, 0.0, centres)
    assert mon.max_excursion_m == pytest.approx(math.hypot(1.5, 5.5) - 5.0)
    # now straight through the obstacle: one collision event, with its end
    mon2 = TruthMonitor(sc, 2.0)
    for k in range(1001):
        mon2.update(k * dt, dt, k * 0.1, 0.0, 0.0, 1.0, 0.0, 0.0, centres)
    assert len(mon2.events) == 1
    ev = mon2.events[0]
    # touching while |x - 50| < 1.5 + 1: from the first step past x = 47.5 to x = 52.5
    assert ev.t_s == pytest.approx(47.6) and ev.end_t_s == pytest.approx(52.5, abs=0.11)
    assert ev.max_penetration_m == pytest.approx(2.0)  # centre inside: 1 m to the side + r


def test_linear_obstacle_kind_parsed():
    s = ObstacleSpec(kind=ObstacleKind.LINEAR, radius_m=1, center_m=(0, 0), velocity_m_s=(1, 2))
    assert ObstacleField([s]).positions_at(2.0).tolist() == [[2.0, 4.0]]


def test_fast_excursion_equals_the_full_computation_on_a_long_route():
    sc = scenario("long-route-50")
    mon = TruthMonitor(sc, 2.0)
    rng = np.random.default_rng(4)
    wps = np.array(sc.mission.waypoints_m)
    # a wandering path along the route, in and out of the corridor (up to 40 m off)
    s = np.linspace(0, len(wps) - 1.001, 3000)
    i = s.astype(int)
    base = wps[i] + (wps[i + 1] - wps[i]) * (s - i)[:, None]
    off = np.cumsum(rng.normal(0, 0.8, size=base.shape), axis=0)
    off = np.clip(off, -40, 40)
    worst = 0.0
    for (x, y), h in zip(base + off, rng.uniform(-math.pi, math.pi, len(base)), strict=True):
        fast = mon._excursion(float(x), float(y), float(h))
        outline = body_outline(x, y, h, sc.vehicle.length_m, sc.vehicle.width_m)
        full = float(mon.corridor.distances_outside(outline).max())
        assert fast == pytest.approx(full, abs=1e-9)
        worst = max(worst, full)
    assert worst > 10.0  # the path did leave the corridor by a lot


def test_closest_approach_records_when_and_where_the_minimum_was():
    # a 3 x 2 m body driven east at 1 m/s along y = 0 but held at heading 45 deg, so the
    # minimum to an obstacle beside the line is at one corner (no flat side to tie on):
    # the corner (1.5, 1) of the body rotated by 45 deg is at ((1.5 - 1) / sqrt 2,
    # (1.5 + 1) / sqrt 2) = (0.354, 1.768) from the centre
    corner_x, corner_y = 0.5 / math.sqrt(2.0), 2.5 / math.sqrt(2.0)
    data = {
        "name": "t",
        "origin": {"lat_deg": 37.0, "lon_deg": -122.0},
        "mission": {"waypoints_m": [[0, 0], [100, 0]], "widths_m": [20], "goal_radius_m": 2},
        "vehicle": {"length_m": 3, "width_m": 2},
        "obstacles": [
            {"kind": "static", "center_m": [50, 4], "radius_m": 1},
            # oncoming at 1 m/s along y = -4, on the other side of the line
            {"kind": "linear", "center_m": [60, -4], "velocity_m_s": [-1, 0], "radius_m": 1},
        ],
    }
    sc = parse_scenario(data)
    field = ObstacleField(sc.obstacles)
    mon = TruthMonitor(sc, sc.mission.goal_radius_m)
    dt = 0.1
    for k in range(1001):
        t = k * dt
        mon.update(t, dt, t, 0.0, math.pi / 4, 1.0, 0.0, 0.0, field.positions_at(t))
    static, mover = mon.closest
    # static: the corner under (50, 4) at x = 50 - 0.354 = 49.646, sampled every 0.1 m:
    # x = 49.6 (0.046 m short) beats 49.7 (0.054 m past)
    assert static.t_s == pytest.approx(49.6)
    assert (static.x_m, static.y_m) == pytest.approx((49.6, 0.0))
    assert (static.obstacle_x_m, static.obstacle_y_m) == (50.0, 4.0)
    gap = math.hypot(50.0 - (49.6 + corner_x), 4.0 - corner_y) - 1.0  # corner to circle
    assert static.clearance_m == pytest.approx(gap, abs=1e-9)
    assert static.clearance_m == mon.min_clearance_per_obstacle_m[0]
    # the mover meets the lowest corner, (-1.5, -1) rotated = (-0.354, -1.768), where
    # t - 0.354 = 60 - t: t = 30.18 s; sampled, t = 30.2 puts the corner at 29.846 against
    # the centre at 29.8 (0.046 m), t = 30.1 at 29.746 against 29.9 (0.154 m)
    assert mover.t_s == pytest.approx(30.2)
    assert (mover.obstacle_x_m, mover.obstacle_y_m) == pytest.approx((29.8, -4.0))
    gap = math.hypot(29.8 - (30.2 - corner_x), -4.0 + corner_y) - 1.0
    assert mover.clearance_m == pytest.approx(gap, abs=1e-9)
    d = mover.as_dict(6, moving=True)
    assert d["obstacle"] == 1 and d["moving"] is True
    assert d["vehicle_xy_m"] == pytest.approx([30.2, 0.0])
    assert d["obstacle_xy_m"] == pytest.approx([29.8, -4.0])
