"""Range sensor ray-casting and the OBSTACLE_DISTANCE geometry."""

import math
import random

import pytest
from _sitl_helpers import LockstepPeer, scenario

from companion.link.codec import mavlink as M
from companion.mission.scenario import SensorSpec, parse_scenario
from sitl import SimOptions, Simulator
from sitl.sensor import NO_RETURN_CM, RangeSensor


def sensor(**kw):
    return RangeSensor(SensorSpec(**kw), 0.0, random.Random(1))


def test_ray_bearings_span_the_fov_bisected_by_the_heading():
    s = sensor(fov_deg=120, num_rays=72)
    assert s.angle_offset_deg == -60.0
    assert s.increment_deg == pytest.approx(120 / 71)
    assert math.degrees(s.bearings_rad[0]) == pytest.approx(-60)
    assert math.degrees(s.bearings_rad[-1]) == pytest.approx(60)
    assert s.increment_int_deg == 2  # round(1.69)


def test_obstacle_ahead_and_to_the_right_clockwise_positive():
    s = sensor(range_m=40, fov_deg=120, num_rays=72)
    # facing east (ENU heading 0); circle r 2 at 20 m ahead, another at (20, -10): to the right
    d = s.ranges(0.0, 0.0, 0.0, [[20.0, 0.0], [20.0, -10.0]], [2.0, 2.0])
    mid = s.bearings_rad
    i0 = int(abs(mid).argmin())
    b = mid[i0]  # the ray nearest the heading, 0.845 deg off
    assert d[i0] == pytest.approx(20 * math.cos(b) - math.sqrt(4 - (20 * math.sin(b)) ** 2))
    right = math.atan2(10, 20)  # bearing of the second centre, clockwise from the heading
    j = int(abs(mid - right).argmin())
    assert math.isfinite(d[j]) and mid[j] > 0
    assert d[j] == pytest.approx(math.hypot(20, 10) - 2.0, abs=0.05)
    jl = int(abs(mid + right).argmin())  # the mirror bearing, to the left: nothing there
    assert d[jl] == math.inf


def test_no_return_out_of_range_and_unused_entries():
    s = sensor(range_m=10, fov_deg=90, num_rays=31)  # odd: ray 15 is on the heading
    cm = s.distances_cm(0.0, 0.0, math.pi / 2, [[0.0, 30.0], [0.0, 5.0]], [1.0, 0.5])
    assert len(cm) == 72
    assert all(v == NO_RETURN_CM for v in cm[31:])  # beyond num_rays
    hits = [v for v in cm[:31] if v != NO_RETURN_CM]
    assert min(hits) == 450  # 5 m - 0.5 m, facing north; the far one (29 m) is out of range
    inside = s.distances_cm(0.0, 5.0, math.pi / 2, [[0.0, 5.0]], [1.0])
    assert set(inside[:31]) == {20}  # centre inside a circle: 0 m, reported as min_distance


def test_obstacle_distance_message_fields():
    sc = scenario("paper-fig20")
    sim = Simulator(scenario=sc, options=SimOptions())
    peer = LockstepPeer(sim, "companion", sysid=1, compid=191)
    peer.run(1.2)
    peer.drain()
    od = peer.recv("OBSTACLE_DISTANCE", 1.0)
    assert od.frame == M.MAV_FRAME_BODY_FRD
    assert od.increment_f == pytest.approx(sc.sensor.fov_deg / (sc.sensor.num_rays - 1))
    assert od.angle_offset == pytest.approx(-sc.sensor.fov_deg / 2)
    assert od.min_distance == 20 and od.max_distance == int(sc.sensor.range_m * 100)
    assert len(od.distances) == 72
    assert od.time_usec == pytest.approx(sim.t_s * 1e6, abs=0.2e6)
    n = len([m for m in peer.received if m.get_type() == "OBSTACLE_DISTANCE"])
    peer.run(10.0)
    n10 = len([m for m in peer.received if m.get_type() == "OBSTACLE_DISTANCE"]) - n
    assert n10 == pytest.approx(10 * sc.sensor.rate_hz, abs=1)  # 10 Hz


def test_scan_sees_the_scenario_obstacle_ahead():
    data = {
        "name": "t",
        "origin": {"lat_deg": 37, "lon_deg": -122},
        "mission": {"waypoints_m": [[0, 0], [100, 0]], "widths_m": [10]},
        "noise": {"range_sigma_m": 0.0},
        "obstacles": [{"kind": "static", "center_m": [15, 0], "radius_m": 1}],
    }
    sim = Simulator(scenario=parse_scenario(data), options=SimOptions())
    peer = LockstepPeer(sim, "companion", sysid=1, compid=191)
    od = peer.recv("OBSTACLE_DISTANCE", 1.0)
    b = math.radians(120 / 71 / 2)  # no ray on the heading: the nearest two are 0.845 deg off
    expect_m = 15 * math.cos(b) - math.sqrt(1 - (15 * math.sin(b)) ** 2)  # 14.02 m
    assert min(od.distances) == round(expect_m * 100)
