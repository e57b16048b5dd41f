"""Every shipped scenario plans collision-free and in bounds (checked with shapely, independently).

All of a scenario's obstacles are treated as known and static at their t = 0 positions.
The check does not use the planner's own geometry: it rebuilds the corridor from the
scenario's numbers and asks whether the vehicle's body (a disc of half its width
around each point of the sampled path) stays inside it and away from every obstacle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely

from companion.mission.scenario import load_scenario
from companion.plan.planner import PlanRequest, plan_path
from companion.plan.types import Circle, Limits, Pose

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "configs" / "scenarios").glob("*.toml"))


def test_the_shipped_scenarios_are_there():
    names = {p.stem for p in SCENARIOS}
    assert {"paper-fig8", "paper-fig13", "paper-fig20", "hairpin", "narrow-corridor"} <= names
    assert any("long" in n for n in names)


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_scenario_plans_collision_free_and_in_bounds(path):
    sc = load_scenario(path)
    wp = np.asarray(sc.mission.waypoints_m, float)
    widths = np.asarray(sc.mission.widths_m, float)
    obstacles = tuple(Circle(tuple(o.position_at(0.0)), o.radius_m) for o in sc.obstacles)
    req = PlanRequest(
        waypoints_m=wp,
        widths_m=widths,
        start=Pose(float(wp[0, 0]), float(wp[0, 1]), sc.mission.start_heading_enu_rad, 0.0),
        obstacles=obstacles,
        vehicle_width_m=sc.vehicle.width_m,
        limits=Limits(
            max_speed_m_s=sc.vehicle.max_speed_m_s,
            max_tangential_accel_m_s2=sc.vehicle.max_tangential_accel_m_s2,
            max_radial_accel_m_s2=sc.vehicle.max_radial_accel_m_s2,
        ),
    )
    res = plan_path(req)
    assert res.ok, res.reason
    t = res.trajectory
    xy = t.xy_m
    assert np.diff(t.s_m).max() <= 0.5 + 1e-9
    np.testing.assert_allclose(xy[-1], wp[-1], atol=1e-9)
    half = 0.5 * sc.vehicle.width_m
    corridor = shapely.union_all(
        [
            shapely.LineString([a, b]).buffer(0.5 * w, quad_segs=64)
            for a, b, w in zip(wp[:-1], wp[1:], widths, strict=True)
            if np.linalg.norm(b - a) > 0
        ]
    )
    path_line = shapely.LineString(xy)
    # The body stays in bounds: the whole path lies in the corridor eroded by half the
    # vehicle width (the planner keeps a further 0.25 m margin; 1 cm of slack here).
    eroded = corridor.buffer(-(half - 0.01), quad_segs=64)
    assert eroded.covers(path_line), "the vehicle's body leaves the corridor"
    edge = float(np.min(shapely.distance(corridor.boundary, shapely.points(xy))))
    assert edge >= half
    # ...and clear of every obstacle (distance from its centre to the path polyline).
    for i, ob in enumerate(obstacles):
        d = shapely.distance(shapely.Point(ob.center_m), path_line)
        assert d >= ob.radius_m + half, f"obstacle {i + 1} at {ob.center_m} is hit"
    # Limits hold along the profile.
    assert t.speed_m_s.max() <= sc.vehicle.max_speed_m_s + 1e-9
    assert np.all(
        t.speed_m_s**2 * np.abs(t.curvature_1_m) <= sc.vehicle.max_radial_accel_m_s2 + 1e-6
    )
