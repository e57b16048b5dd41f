"""Route decomposition: cells partition S, barricades, pivots, cutting edges, (k, tau, zeta)."""

import glob
import math

import numpy as np
import pytest
import shapely

from companion.mission.scenario import load_scenario
from companion.plan.cells import CellKind, decompose_route
from companion.plan.route import prepare_route
from companion.plan.types import PlanStatus, Route

SCENARIOS = sorted(glob.glob("configs/scenarios/*.toml"))


def shipped(path):
    sc = load_scenario(path)
    r = prepare_route(
        sc.mission.waypoints_m,
        sc.mission.widths_m,
        vehicle_width_m=sc.vehicle.width_m,
        margin_m=0.25,
    )
    assert r.ok, r.reason
    return r.route


def polar_route(lengths, turns_deg, widths, start=(0.0, 0.0), heading_deg=0.0):
    """Waypoints from leg lengths and turn angles (left positive), degrees."""
    w = [np.array(start, float)]
    psi = math.radians(heading_deg)
    for i, L in enumerate(lengths):
        if i:
            psi += math.radians(turns_deg[i - 1])
        w.append(w[-1] + L * np.array([math.cos(psi), math.sin(psi)]))
    return Route(waypoints_m=np.array(w), widths_m=np.asarray(widths, float))


def random_routes(n, seed):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        m = int(rng.integers(2, 9))
        widths = rng.uniform(3, 25, m - 1)
        lengths = rng.uniform(0.8, 4.0, m - 1) * np.maximum(widths, np.roll(widths, 1))
        turns = rng.uniform(-165, 165, max(m - 2, 0))
        route = polar_route(lengths, turns, widths, heading_deg=float(rng.uniform(-180, 180)))
        ok = prepare_route(route.waypoints_m, route.widths_m, vehicle_width_m=0, margin_m=0)
        if ok.ok:
            out.append(route)
    return out


SPECIAL = {
    "hairpin-165": polar_route([60, 60], [165], [10, 10]),
    "hairpin-175-right": polar_route([60, 60], [-175], [8, 8]),
    "nearly-straight-2deg": polar_route([40, 40, 40], [2, -3], [10, 10, 10]),
    "exactly-straight": polar_route([30, 30], [0], [10, 10]),
    "wide-then-narrow": polar_route([40, 40, 40], [30, -70], [24, 6, 18]),
    "narrow-then-wide-90": polar_route([40, 40], [90], [4, 20]),
    "short-leg-on-curve": polar_route([30, 3, 3, 3, 30], [12, 12, 12, 12], [12] * 5),
    "short-leg-swallowed": polar_route([30, 1.5, 30], [20, 20], [10, 4, 10]),
    "short-legs-zigzag": polar_route([25, 4, 25], [50, -50], [8, 8, 8]),
    "single-leg": polar_route([30], [], [6]),
    # Narrow, then a short wide leg, a short leg swallowed by its neighbours (a
    # zero-area straight cell) and a narrow leg: the last corner's edges fan onto
    # a short side, so the lines of some edges cross other parts of the cell.
    "fan-after-collapsed-leg": Route(
        waypoints_m=[[0.0, 0.0], [56.99, 0.0], [61.21, -5.61], [65.94, -6.11], [86.59, -59.23]],
        widths_m=[6.94, 19.0, 14.99, 4.52],
    ),
    "wide-short-narrow-wide": polar_route([60, 2, 60], [-16, 9], [19, 6, 19]),
}


def check_partition(rc):
    assert rc.status is PlanStatus.OK, rc.reason
    n = rc.route.n_waypoints
    assert rc.n_cells == 2 * n - 3
    kinds = [c.kind for c in rc.cells]
    assert kinds == [CellKind.STRAIGHT if k % 2 == 0 else CellKind.CORNER for k in range(2 * n - 3)]
    s_area = rc.region.area
    polys = [c.polygon for c in rc.cells if c.area_m2 > 0]
    for p in polys:
        assert p.is_valid
    union = shapely.union_all(polys)
    assert union.symmetric_difference(rc.region).area <= 1e-9 * s_area
    total = sum(p.area for p in polys)
    assert total == pytest.approx(s_area, rel=1e-9)  # sum = union: overlaps have zero area
    tree = shapely.STRtree(polys)
    for i, p in enumerate(polys):
        for j in tree.query(p):
            if j > i:
                assert p.intersection(polys[j]).area <= 1e-9 * s_area


def check_round_trip(rc, rng, n=300, outside_m=0.0):
    """point(k, tau, zeta) lies in cell k (or within ``outside_m`` of it) and locates back."""
    for c in rc.cells:
        if c.area_m2 <= 0:
            continue
        tau = rng.uniform(0.001, 0.999, n)
        zeta = rng.uniform(0.001, 0.999, n)
        p = rc.point(c.index, tau, zeta)
        # In the cell; rounding may put a point of an edge that runs along the
        # cell's boundary 1e-16 m outside it.
        inside = shapely.distance(c.polygon, shapely.points(p)) <= max(outside_m, 1e-9)
        assert np.all(inside)
        if outside_m:
            ok = shapely.intersects_xy(c.polygon, p[:, 0], p[:, 1])
            p, tau, zeta = p[ok], tau[ok], zeta[ok]
        k, t2, z2 = rc.locate(p)
        if outside_m:
            # Edges that cross near a concave corner: (tau, zeta) need not be
            # unique there, but what locate finds must give the point back.
            assert np.all(k == c.index)
            np.testing.assert_allclose(rc.point(k, t2, z2), p, atol=1e-6)
            continue
        width = np.hypot(*np.subtract(*rc.edge(c.index, tau)).T)
        same = k == c.index
        # Otherwise the point lies on the boundary this cell shares with cell k
        # (an edge that runs along it), and cell k's (tau, zeta) gives it back.
        other = ~same
        if np.any(other):
            on_rim = shapely.distance(c.polygon.exterior, shapely.points(p[other])) <= 1e-9
            assert np.all(on_rim | (np.abs(zeta[other] - 0.5) * width[other] < 1e-6))
            np.testing.assert_allclose(
                rc.point(k[other], t2[other], z2[other]), p[other], atol=1e-6
            )
        # Where the cell's first or last edges run along one line (a pivot in line
        # with a straight stretch of the far side), a point of that line is on
        # several edges: another tau is right if its edge is collinear and
        # gives the point back. Crossing edges still fail here.
        off = same & (np.abs(t2 - tau) > 1e-7)
        if np.any(off):
            d1 = np.subtract(*rc.edge(c.index, tau[off])[::-1])
            d2 = np.subtract(*rc.edge(c.index, t2[off])[::-1])
            cr = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
            assert np.all(np.abs(cr) <= 1e-9 * np.hypot(*d1.T) * np.hypot(*d2.T) + 1e-12)
            np.testing.assert_allclose(rc.point(c.index, t2[off], z2[off]), p[off], atol=1e-6)
        same &= ~off
        np.testing.assert_allclose(t2[same], tau[same], atol=1e-7)
        np.testing.assert_allclose((z2[same] - zeta[same]) * width[same], 0, atol=1e-6)


def end_caps(rc):
    """The half disks behind w_1 and beyond w_N (in the end cells, not swept by edges)."""
    w, h = rc.route.waypoints_m, 0.5 * rc.route.widths_m
    caps = []
    for a, b, hh in ((w[0], w[1], h[0]), (w[-1], w[-2], h[-1])):
        u = (b - a) / np.linalg.norm(b - a)
        nl = np.array([-u[1], u[0]])
        behind = shapely.Polygon(
            [
                a + 2 * hh * nl,
                a - 2 * hh * nl,
                a - 2 * hh * nl - 2 * hh * u,
                a + 2 * hh * nl - 2 * hh * u,
            ]
        )
        caps.append(shapely.Point(a).buffer(2 * hh).intersection(behind))
    return shapely.union_all(caps)


def sample_in(poly, n, rng):
    x0, y0, x1, y1 = poly.bounds
    out = np.zeros((0, 2))
    while out.shape[0] < n:
        p = rng.uniform([x0, y0], [x1, y1], (4 * n, 2))
        out = np.vstack([out, p[shapely.contains_xy(poly, p[:, 0], p[:, 1])]])
    return out[:n]


def check_sweep(rc, rng, n=400):
    """The cutting edges sweep each cell: every point of it (less the end caps) lies on
    the edge at its tau, i.e. point(locate(p)) == p."""
    caps = end_caps(rc)
    for c in rc.cells:
        if c.area_m2 <= 0:
            continue
        swept = c.polygon.difference(caps)
        if swept.area <= 1e-9 * c.area_m2:
            continue
        p = sample_in(swept, n, rng)
        k, t, z = rc.locate(p)
        assert np.all(k == c.index)
        np.testing.assert_allclose(rc.point(k, t, z), p, atol=1e-6)


def check_barricades(rc):
    w, h = rc.route.waypoints_m, 0.5 * rc.route.widths_m
    n = w.shape[0]
    a, b = w[:-1], w[1:]
    u = (b - a) / np.linalg.norm(b - a, axis=1)[:, None]
    nl = np.column_stack([-u[:, 1], u[:, 0]])
    tol = 1e-7 * (1 + np.max(np.abs(w)))
    ring = rc.region.exterior
    for i in range(n - 1):
        for e in (0, 1):
            for side, sgn in ((0, 1.0), (1, -1.0)):
                p = rc.barricades_m[i, e, side]
                # On the boundary of S and inside no other segment.
                assert ring.distance(shapely.Point(p)) < 1e-6
                for j in range(n - 1):
                    if j != i:
                        assert rc.segments[j].exterior.distance(
                            shapely.Point(p)
                        ) < 1e-6 or not rc.segments[j].contains(shapely.Point(p))
                # Largest straight cell: 1 mm further out along the side line the
                # point is inside another segment (or beyond the leg's end).
                s = (p - a[i] - sgn * h[i] * nl[i]) @ u[i]
                off_line = abs((p - a[i]) @ nl[i] - sgn * h[i]) > tol
                if off_line:
                    continue  # a collapsed side (short leg): the end is a ring point
                out = s - 1e-3 if e == 0 else s + 1e-3
                L = np.linalg.norm(b[i] - a[i])
                if (e == 0 and i == 0) or (e == 1 and i == n - 2) or out < 0 or out > L:
                    continue
                q = shapely.Point(a[i] + sgn * h[i] * nl[i] + out * u[i])
                assert any(rc.segments[j].contains(q) for j in range(n - 1) if j != i), (i, e, side)


@pytest.mark.parametrize("path", SCENARIOS)
def test_every_shipped_scenario_decomposes(path):
    rc = decompose_route(shipped(path))
    check_partition(rc)
    check_round_trip(rc, np.random.default_rng(3), n=100)
    check_barricades(rc)


@pytest.mark.parametrize("name", sorted(SPECIAL))
def test_hard_geometries_decompose(name):
    rc = decompose_route(SPECIAL[name])
    check_partition(rc)
    # In the fan case one side of the last corner has a concave corner in its
    # middle (two end caps crossing): edges ending just before it cut across it
    # by about 1 cm and cross each other (documented in companion.plan.cells).
    # Everywhere else the edges stay exactly inside their cells.
    check_round_trip(
        rc, np.random.default_rng(4), outside_m=0.02 if name == "fan-after-collapsed-leg" else 0.0
    )
    check_sweep(rc, np.random.default_rng(5))
    check_barricades(rc)


def folds(route):
    """Closed-form fold test: at a turn sharper than 90 deg, the wider leg's inside edge
    starts beyond the narrower corridor (h_wide |cos(turn)| > h_narrow) and runs across it."""
    h = 0.5 * route.widths_m
    d = np.diff(route.waypoints_m, axis=0)
    turn = np.diff(np.unwrap(np.arctan2(d[:, 1], d[:, 0])))
    c = np.abs(np.cos(turn))
    sharp = np.abs(turn) > np.pi / 2
    return bool(np.any(sharp & ((h[1:] * c > h[:-1]) | (h[:-1] * c > h[1:]))))


def test_random_routes_decompose():
    rng = np.random.default_rng(11)
    done = refused = 0
    for route in random_routes(80, seed=5):
        rc = decompose_route(route)
        if folds(route) and not rc.ok:
            # A fold is refused with a reason naming where.
            assert "leg " in rc.reason or "waypoint " in rc.reason, rc.reason
            refused += 1
            continue
        check_partition(rc)
        check_round_trip(rc, rng, n=60)
        check_barricades(rc)
        done += 1
    assert done >= 50 and refused >= 5  # the sample exercises both outcomes


def test_hairpin_folding_onto_a_narrow_leg_is_refused_with_a_reason():
    # Right turn of 165 deg from a 13.5 m leg into a 24 m leg: the wide leg's inside
    # edge starts 12 |cos 165| = 11.6 m > 6.75 m off leg 1's centre line and crosses it.
    rc = decompose_route(polar_route([44, 50], [-165], [13.5, 24]))
    assert rc.status is PlanStatus.INFEASIBLE
    assert rc.reason.startswith("at waypoint 2 the route turns back by 165 deg")
    assert "leg 1 (13.5 m" in rc.reason and "leg 2 (24 m" in rc.reason


def test_edges_sweep_the_cells_of_every_shipped_scenario():
    rng = np.random.default_rng(6)
    for path in SCENARIOS:
        check_sweep(decompose_route(shipped(path)), rng, n=100)


def test_right_angle_pivot_and_straight_cell_closed_form():
    # Leg 1 along +x to (50, 0), leg 2 along +y; half width 5 each. The inner
    # (left) boundaries y = 5 and x = 45 cross at the pivot (45, 5).
    rc = decompose_route(Route(waypoints_m=[[0, 0], [50, 0], [50, 50]], widths_m=[10, 10]))
    assert rc.ok
    np.testing.assert_allclose(rc.pivots_m[0], [45, 5], atol=1e-9)
    corner = rc.cells[1]
    assert corner.pivot_m is not None
    el, er = corner.edge(np.linspace(0, 1, 7))
    np.testing.assert_allclose(el, np.tile([45, 5], (7, 1)), atol=1e-9)  # every edge starts there
    # Outer ends sweep the angle about the corner (50, 0) uniformly from the
    # barricade d_1 (right end (50, -5), heading -90 deg) to c_2 (right end (55, 0), 0 deg).
    ang = np.degrees(np.arctan2(er[:, 1] - 0, er[:, 0] - 50))
    np.testing.assert_allclose(ang, np.linspace(-90, 0, 7), atol=1e-6)
    # Barricades of leg 1: c_1 at the start, d_1 = pivot (left) and (50, -5) (right).
    np.testing.assert_allclose(rc.barricades_m[0, 1], [[45, 5], [50, -5]], atol=1e-9)
    # Straight cell of leg 1: linear interpolation between c and d on each side.
    el, er = rc.edge(0, 0.5)
    np.testing.assert_allclose(el, [22.5, 5], atol=1e-9)  # (0 + 45) / 2
    np.testing.assert_allclose(er, [25, -5], atol=1e-9)  # (0 + 50) / 2
    np.testing.assert_allclose(rc.point(0, 0.5, 0.25), [23.125, 2.5], atol=1e-9)
    # Reflex (concave) boundary vertices: the pivot only.
    np.testing.assert_allclose(rc.reflex_m, [[45, 5]], atol=1e-9)


def test_no_pivot_when_a_narrow_leg_leaves_a_wide_one():
    # 20 m wide then 6 m wide, straight on: the narrow leg's sides start inside
    # the wide leg's end cap, the inner side is an arc, no pivot.
    rc = decompose_route(polar_route([40, 40], [5], [20, 6]))
    assert rc.ok
    assert np.all(np.isnan(rc.pivots_m[0]))
    c = rc.cells[1]
    assert c.pivot_m is None and len(c.left_m) > 2 and len(c.right_m) > 2
    # c_2 ends on the 10 m cap around waypoint 2: at distance 10 from it.
    d = np.linalg.norm(rc.barricades_m[1, 0] - rc.route.waypoints_m[1], axis=1)
    np.testing.assert_allclose(d, [10, 10], rtol=1e-3)


def test_locate_outside_and_in_end_caps():
    rc = decompose_route(Route(waypoints_m=[[0, 0], [50, 0], [50, 50]], widths_m=[10, 10]))
    k, t, z = rc.locate([[100, 100], [-3, 0], [50, 53], [20, -4]])
    assert k[0] == -1 and np.isnan(t[0]) and np.isnan(z[0])
    # Behind the start (in the start cap): first cell, tau clipped to 0.
    assert k[1] == 0 and t[1] == pytest.approx(0, abs=1e-9) and z[1] == pytest.approx(0.5)
    # Beyond the goal (in the end cap): last cell, tau clipped to 1.
    assert k[2] == 2 and t[2] == pytest.approx(1, abs=1e-9)
    # y = -4 in a 10 m corridor along +x: zeta = (5 + 4) / 10 from the left side.
    assert k[3] == 0 and z[3] == pytest.approx(0.9)


def test_vectorised_shapes():
    rc = decompose_route(shipped("configs/scenarios/paper-fig8.toml"))
    tau = np.linspace(0.1, 0.9, 12).reshape(3, 4)
    p = rc.point(3, tau, 0.5)
    assert p.shape == (3, 4, 2)
    k, t, z = rc.locate(p)
    assert k.shape == (3, 4) and np.all(k == 3)
    # k as an array
    q = rc.point(np.array([1, 3, 5]), 0.5, 0.5)
    assert q.shape == (3, 2)
    np.testing.assert_array_equal(rc.locate(q)[0], [1, 3, 5])


def test_loop_with_a_hole_is_infeasible():
    # A closed square loop: S has a hole in the middle.
    rc = decompose_route(
        Route(
            waypoints_m=[[0, 0], [40, 0], [40, 40], [0, 40], [0, 0.0001], [20, 0.0001]],
            widths_m=[6] * 5,
        )
    )
    assert rc.status is PlanStatus.INFEASIBLE
    assert "hole" in rc.reason or "leg" in rc.reason


def test_corner_whose_edges_would_leave_the_corridor_is_refused():
    # Short legs of very different widths (a 4.2 m track into a 14 m, 4.6 m long
    # leg at 76 deg, then a short 7.7 m leg): from a tiny side of the corner cell
    # at waypoint 2 the angle-swept edges would leave the cell by about 5 cm.
    rc = decompose_route(
        Route(
            waypoints_m=[[0.0, 0.0], [57.89, 0.0], [59.0, 4.44], [55.37, 9.31], [86.02, 58.43]],
            widths_m=[4.18, 14.23, 7.71, 19.3],
        )
    )
    assert rc.status is PlanStatus.INFEASIBLE
    assert rc.reason.startswith("the corner at waypoint 2 cannot be cut into cutting edges")
    assert "leave the corridor by 0.05 m" in rc.reason
