"""SegmentChecker against shapely and closed forms."""

import glob

import numpy as np
import pytest
import shapely

from companion.mission.scenario import load_scenario
from companion.plan.cells import decompose_route
from companion.plan.clearance import SegmentChecker
from companion.plan.route import prepare_route
from companion.plan.types import Circle, Route


def scenario_checker(path, margin=0.25):
    sc = load_scenario(path)
    r = prepare_route(
        sc.mission.waypoints_m,
        sc.mission.widths_m,
        vehicle_width_m=sc.vehicle.width_m,
        margin_m=margin,
    )
    rc = decompose_route(r.route)
    assert rc.ok, rc.reason
    half = 0.5 * sc.vehicle.width_m + margin
    obs = [Circle(tuple(o.position_at(0.0)), o.radius_m).inflated(half) for o in sc.obstacles]
    return rc, SegmentChecker(rc, obs)


def random_points_in(poly, n, rng):
    x0, y0, x1, y1 = poly.bounds
    out = np.zeros((0, 2))
    while out.shape[0] < n:
        p = rng.uniform([x0, y0], [x1, y1], (4 * n, 2))
        out = np.vstack([out, p[shapely.contains_xy(poly, p[:, 0], p[:, 1])]])
    return out[:n]


def shapely_reference(region, obstacles, p, q):
    """(boundary, obstacle) parts computed one segment at a time with shapely."""
    ring = region.exterior
    bnd = np.empty(len(p))
    obst = np.full(len(p), np.inf)
    for i, (a, b) in enumerate(zip(p, q, strict=True)):
        line = shapely.LineString([a, b])
        if not (region.covers(shapely.Point(a)) and region.covers(shapely.Point(b))):
            bnd[i] = -np.inf
        elif region.covers(line):
            bnd[i] = ring.distance(line)
        else:
            bnd[i] = 0.0
        for c in obstacles:
            # The distance to a circle is the distance to its centre minus the radius.
            obst[i] = min(obst[i], shapely.Point(c.center_m).distance(line) - c.radius_m)
    return bnd, obst


@pytest.mark.parametrize(
    "path",
    [
        "configs/scenarios/paper-fig20-static.toml",
        "configs/scenarios/hairpin.toml",
        "configs/scenarios/narrow-corridor.toml",
        "configs/scenarios/long-route-50.toml",
    ],
)
def test_agrees_with_shapely_on_random_segments(path):
    rc, chk = scenario_checker(path)
    rng = np.random.default_rng(7)
    n = 1000
    p = random_points_in(rc.region, 2 * n, rng)
    # Hops of 2, 10 and 40 m (some leave S) and chords between two points of S
    # (some cut across a bend of the corridor).
    hop = p[:n] + rng.normal(0, 1, (n, 2)) * rng.choice([2.0, 10.0, 40.0], (n, 1))
    other = random_points_in(rc.region, 20 * n, rng)
    near = np.array([other[np.argmin(np.abs(np.hypot(*(other - x).T) - 30))] for x in p[n:]])
    p, q = p, np.vstack([hop, near])
    bnd, obst = chk.distances(p, q)
    ref_b, ref_o = shapely_reference(rc.region, chk.obstacles, p, q)
    inside = np.isfinite(ref_b) & (ref_b > 0)
    assert inside.sum() > 300 and (ref_b == 0).sum() > 20 and np.isinf(ref_b).sum() > 50
    # Same polygon, so the same numbers up to rounding.
    np.testing.assert_allclose(bnd[inside], ref_b[inside], atol=1e-9)
    assert np.all(bnd[ref_b == 0] <= 0)
    assert np.all(bnd[np.isinf(ref_b)] == -np.inf)
    np.testing.assert_allclose(obst, ref_o, atol=1e-9)
    c = chk.clearance(p, q)
    np.testing.assert_array_equal(c, np.minimum(bnd, obst))


def test_pairs_equal_flat_segments():
    rc, chk = scenario_checker("configs/scenarios/paper-fig13.toml")
    a = rc.point(1, np.repeat([0.25, 0.5, 0.75], 9), np.tile(np.linspace(0.05, 0.95, 9), 3))
    b = rc.point(3, np.repeat([0.25, 0.5, 0.75], 9), np.tile(np.linspace(0.05, 0.95, 9), 3))
    pairs = chk.clearance_pairs(a, b)
    assert pairs.shape == (27, 27)
    flat = chk.clearance(np.repeat(a, 27, axis=0), np.tile(b, (27, 1))).reshape(27, 27)
    np.testing.assert_array_equal(pairs, flat)
    assert np.any(pairs > 0) and np.any(pairs <= 0)


def test_closed_form_in_a_straight_corridor():
    # Corridor along +x, 10 m wide (y in [-5, 5]); an obstacle of radius 1 at (30, -2).
    rc = decompose_route(Route(waypoints_m=[[0, 0], [60, 0]], widths_m=[10]))
    chk = SegmentChecker(rc, [Circle((30.0, -2.0), 1.0)])
    p = np.array([[10, 1], [10, 4], [10, 3], [10, 0], [29, 4], [-3, 0]])
    q = np.array([[20, 1], [20, 4], [50, 3], [50, 0], [31, 4], [3, 0]])
    b, o = chk.distances(p, q)
    # 5 - 1; 5 - 4; 5 - 3; 5; 1.
    np.testing.assert_allclose(b[:5], [4, 1, 2, 5, 1], atol=1e-9)
    # Behind the start the cap (radius 5) is nearest: 5 - 3 = 2, less at most the
    # polygon's sagitta 5 (1 - cos(pi / 64)) = 0.006.
    assert 2 - 0.0061 <= b[5] <= 2
    # Obstacle: |(30, -2) - segment| - 1: far, far, 5 - 1 = 4, 2 - 1 = 1, 6 - 1, far.
    np.testing.assert_allclose(o[2:5], [4, 1, 5], atol=1e-9)
    # Straight through the obstacle; ending outside S; starting outside S.
    c = chk.clearance([[25, -2], [10, 0], [10, 9]], [[35, -2], [10, 7], [20, 0]])
    assert c[0] == pytest.approx(-1.0)  # passes through the centre: 0 - 1
    assert c[1] == -np.inf and c[2] == -np.inf


def test_inside_corner_cut_is_detected():
    # 90 deg left turn, half width 5: the pivot is (45, 5). A segment from (40, 0)
    # to (50, 10) passes at distance |(45,5) - line| = 0 from the pivot: it touches;
    # one from (40, 2) to (48, 12) cuts the inside of the turn.
    rc = decompose_route(Route(waypoints_m=[[0, 0], [50, 0], [50, 50]], widths_m=[10, 10]))
    chk = SegmentChecker(rc)
    np.testing.assert_allclose(chk.reflex_vertices_m, [[45, 5]], atol=1e-9)
    b = chk.boundary_clearance([[40, 0], [40, 2], [40, -2]], [[50, 10], [48, 12], [52, 10]])
    assert b[0] == pytest.approx(0.0, abs=1e-9)
    assert b[1] <= 0
    # (40, -2) -> (52, 10) along y = x - 42: distance from the pivot (45, 5)
    # is |45 - 5 - 42| / sqrt(2) = sqrt(2); the outer boundary is farther.
    assert b[2] == pytest.approx(np.sqrt(2), abs=1e-9)


def test_points_and_obstacles():
    rc = decompose_route(Route(waypoints_m=[[0, 0], [60, 0]], widths_m=[10]))
    chk = SegmentChecker(rc, [Circle((30.0, 0.0), 2.0)])
    pts = np.array([[10, 0], [30, 1], [30, 6], [30, 3], [32, 0]])
    np.testing.assert_array_equal(chk.in_region(pts), [True, True, False, True, True])
    # (32, 0) is on the obstacle's rim: not strictly outside.
    np.testing.assert_array_equal(chk.inside(pts), [True, False, False, True, False])
    d = chk.point_clearance(pts)
    np.testing.assert_allclose(d[[0, 1, 3]], [5, -1, 1], atol=1e-9)  # 5; 1 - 2; min(2, 3 - 2)
    assert d[2] == -np.inf
    # Same S, other obstacles: the boundary tables are shared, the obstacles are not.
    free = chk.with_obstacles([])
    assert free.inside(pts).tolist() == [True, True, False, True, True]
    assert free.search_radius_m == chk.search_radius_m


def test_search_radius_bounds_every_point_of_S():
    # The window is only exact if no point of S is farther than search_radius_m
    # from the boundary: check on many points of every shipped corridor.
    rng = np.random.default_rng(9)
    for path in sorted(glob.glob("configs/scenarios/*.toml")):
        rc, chk = scenario_checker(path)
        p = random_points_in(rc.region, 2000, rng)
        d = shapely.distance(rc.region.exterior, shapely.points(p))
        assert d.max() <= chk.search_radius_m


def test_boundary_vertices_exposed():
    rc, chk = scenario_checker("configs/scenarios/paper-fig20-static.toml")
    v = chk.boundary_vertices_m
    assert v.ndim == 2 and v.shape[1] == 2 and not v.flags.writeable
    ring = np.asarray(rc.region.exterior.coords)[:-1]
    assert shapely.Polygon(v).symmetric_difference(shapely.Polygon(ring)).area < 1e-9
    # Each pivot is a reflex vertex.
    for piv in rc.pivots_m[np.isfinite(rc.pivots_m[:, 0])]:
        assert np.min(np.hypot(*(chk.reflex_vertices_m - piv).T)) < 1e-9


def test_pairs_equal_flat_segments_on_random_point_sets():
    # Point sets straddling S's edge and the obstacles, across a bend.
    rc, chk = scenario_checker("configs/scenarios/paper-fig20-static.toml")
    rng = np.random.default_rng(12)
    for _ in range(20):
        c = rng.uniform([100, -10], [190, 100])
        a = c + rng.normal(0, 8, (int(rng.integers(1, 40)), 2))
        b = c + rng.normal(0, 25, (int(rng.integers(1, 40)), 2))
        bp, op = chk.distances_pairs(a, b)
        n, m = len(a), len(b)
        bf, of = chk.distances(np.repeat(a, m, axis=0), np.tile(b, (n, 1)))
        np.testing.assert_allclose(bp, bf.reshape(n, m), atol=1e-9)
        np.testing.assert_allclose(op, of.reshape(n, m), atol=1e-9)
    # A second call hits the per-point cache and gives the same numbers.
    np.testing.assert_array_equal(chk.distances_pairs(a, b)[0], bp)


def test_checker_from_cells_uses_their_inradius():
    rc, _ = scenario_checker("configs/scenarios/paper-fig8.toml")
    chk = SegmentChecker(rc)
    assert chk.search_radius_m == rc.inradius_m
    # The largest inscribed circle of S: no point of S is farther from the boundary.
    centre = shapely.maximum_inscribed_circle(rc.region, 0.01)
    assert centre.length <= rc.inradius_m
