"""Weights one at a time (paper Fig. 8): length, clearance, curvature; and the 3% oracle."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from companion.mission.scenario import load_scenario
from companion.plan.planner import PlanRequest, plan_path
from companion.plan.types import Circle, Limits, Pose

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.baselines import problem_from_request, visibility_shortest_path  # noqa: E402


def _request(name: str, weights) -> PlanRequest:
    sc = load_scenario(ROOT / "configs" / "scenarios" / f"{name}.toml")
    wp = np.asarray(sc.mission.waypoints_m, float)
    from companion.plan.params import PlannerParams

    return PlanRequest(
        waypoints_m=wp,
        widths_m=np.asarray(sc.mission.widths_m, float),
        start=Pose(float(wp[0, 0]), float(wp[0, 1]), sc.mission.start_heading_enu_rad, 0.0),
        obstacles=tuple(Circle(tuple(o.position_at(0.0)), o.radius_m) for o in sc.obstacles),
        vehicle_width_m=sc.vehicle.width_m,
        limits=Limits(
            max_speed_m_s=sc.vehicle.max_speed_m_s,
            max_tangential_accel_m_s2=sc.vehicle.max_tangential_accel_m_s2,
            max_radial_accel_m_s2=sc.vehicle.max_radial_accel_m_s2,
        ),
        params=PlannerParams().with_weights(*weights),
    )


def _corridor(req: PlanRequest):
    wp, w = np.asarray(req.waypoints_m), np.asarray(req.widths_m)
    legs = [
        shapely.LineString([a, b]).buffer(0.5 * x, quad_segs=64)
        for a, b, x in zip(wp[:-1], wp[1:], w, strict=True)
    ]
    return shapely.union_all(legs)


def _min_clearance(req: PlanRequest, xy: np.ndarray) -> float:
    """Least distance of the sampled path to the corridor's edge and the obstacles, m."""
    corridor = _corridor(req)
    pts = shapely.points(xy)
    d = float(np.min(shapely.distance(corridor.boundary, pts)))
    for o in req.obstacles:
        d = min(d, float(np.min(np.hypot(*(xy - np.asarray(o.center_m)).T))) - o.radius_m)
    return d


@pytest.fixture(scope="module")
def fig8():
    return {w: plan_path(_request("paper-fig8", w)) for w in [(1, 0, 0), (0, 1, 0), (0, 0, 1)]}


@pytest.mark.parametrize("name", ["paper-fig8", "paper-fig13", "paper-fig20-static"])
def test_length_weight_is_within_3_percent_of_the_exact_shortest_path(name):
    req = _request(name, (1, 0, 0))
    res = plan_path(req)
    assert res.ok, res.reason
    exact = visibility_shortest_path(problem_from_request(req))
    assert exact.found
    primitive = float(np.sum(np.linalg.norm(np.diff(res.primitive_path_m, axis=0), axis=1)))
    # Both paths lie in the shrunk corridor, so neither can beat the oracle by more than
    # its polygonisation (circumscribed 48-gons: < 0.3% around an obstacle).
    assert exact.length_m * 0.997 <= res.trajectory.length_m <= 1.03 * exact.length_m
    assert exact.length_m * 0.997 <= primitive <= 1.03 * exact.length_m


def _dense(polyline: np.ndarray, step_m: float = 0.25) -> np.ndarray:
    out = [polyline[:1]]
    for a, b in zip(polyline[:-1], polyline[1:], strict=True):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step_m)) + 1)
        out.append(np.linspace(a, b, n)[1:])
    return np.vstack(out)


def test_clearance_weight_keeps_farther_from_the_edges(fig8):
    req = _request("paper-fig8", (1, 0, 0))
    # The DP's own objective, on the primitive path: metres more room.
    p_len = _min_clearance(req, _dense(fig8[(1, 0, 0)].primitive_path_m))
    p_clear = _min_clearance(req, _dense(fig8[(0, 1, 0)].primitive_path_m))
    assert p_clear > p_len + 3.0
    # The smoothed path too, though less: its long corner curves cut towards the pivots
    # (the smoother may touch a pivot of the shrunk corridor, 1.25 m from the edge).
    c_len = _min_clearance(req, fig8[(1, 0, 0)].trajectory.xy_m)
    c_clear = _min_clearance(req, fig8[(0, 1, 0)].trajectory.xy_m)
    assert c_clear > c_len + 0.05


def test_curvature_weight_turns_more_gently(fig8):
    k_len = fig8[(1, 0, 0)].trajectory.max_curvature_1_m
    k_curv = fig8[(0, 0, 1)].trajectory.max_curvature_1_m
    assert k_curv < 0.8 * k_len


def test_length_weight_gives_the_shortest_of_the_three(fig8):
    lengths = {w: r.trajectory.length_m for w, r in fig8.items()}
    assert lengths[(1, 0, 0)] == min(lengths.values())
