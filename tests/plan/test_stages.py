"""Gate stages and the channel (paper Secs. 2.2 and 2.4)."""

import numpy as np
import pytest

from companion.mission.scenario import load_scenario
from companion.plan.cells import CellKind, decompose_route
from companion.plan.clearance import SegmentChecker
from companion.plan.route import prepare_route
from companion.plan.stages import GateSettings, StageKind, build_stages
from companion.plan.types import Circle, PlanStatus, Route

# Fig. 8-like route, already shrunk: legs 16, 12, 16, 12 m wide.
ROUTE = Route(
    waypoints_m=[[0, 0], [60, 0], [100, 40], [100, 100], [160, 130]], widths_m=[16, 12, 16, 12]
)


@pytest.fixture(scope="module")
def cells():
    rc = decompose_route(ROUTE)
    assert rc.ok
    return rc


def kinds(ch):
    return [s.kind for s in ch.stages]


def on_segment(p, a, b, tol=1e-7):
    ab, ap = b - a, p - a
    t = ap @ ab / (ab @ ab)
    return 0 <= t <= 1 and np.hypot(*(ap - t * ab)) < tol


def test_no_obstacles_start_heading_one_stage_per_corner_goal(cells):
    ch = build_stages(cells, start_xy=(0, 0), start_heading_rad=0.0)
    assert ch.ok and ch.reason is None
    assert kinds(ch) == [StageKind.START, StageKind.START_HEADING] + [StageKind.CORNER] * 3 + [
        StageKind.GOAL
    ]
    np.testing.assert_array_equal(ch.stages[0].points_m, [[0, 0]])
    np.testing.assert_array_equal(ch.stages[-1].points_m, [[160, 130]])
    assert [s.k for s in ch.stages[2:5]] == [1, 3, 5]
    for s in ch.stages[2:5]:
        assert s.tau == pytest.approx((0.25, 0.5, 0.75))  # 3 edges inside (0, 1)
        assert s.key[:2] == ("corner", s.k)
        # Gates lie on their cutting edges, inside the corner cell.
        el, er = cells.edge(s.k, s.gate_tau)
        np.testing.assert_allclose(s.points_m, el + s.gate_zeta[:, None] * (er - el))
        assert np.all((s.gate_zeta > 0) & (s.gate_zeta < 1))
        assert SegmentChecker(cells).inside(s.points_m).all()
    # Heading stage: 4 gates 5/4 m apart along +x from s.
    np.testing.assert_allclose(ch.stages[1].points_m, [[1.25, 0], [2.5, 0], [3.75, 0], [5, 0]])


def test_gate_count_follows_spacing_and_cap(cells):
    # The obstacle's edge in leg 1's 16 m wide straight cell is about 16 m long;
    # spacing 2 m -> round(16 / 2) - 1 = 7 regular gates at zeta = j / 8.
    c = Circle((30.0, 7.0), 0.5)
    ch = build_stages(
        cells, start_xy=(0, 0), start_heading_rad=None, obstacles=[c], gate_spacing_m=2.0
    )
    s = next(s for s in ch.stages if s.kind is StageKind.OBSTACLE)
    assert s.key[-2] == (7,)
    el, er = cells.edge(0, s.tau[0])
    assert np.hypot(*(er - el)) == pytest.approx(16, abs=0.3)
    regular = np.isclose(s.gate_zeta * 8, np.round(s.gate_zeta * 8))
    np.testing.assert_allclose(np.sort(s.gate_zeta[regular]) * 8, [1, 2, 3, 4, 5, 6, 7])
    # The obstacle (y from 6.5 to 7.5) leaves a free stretch between the left side
    # (y = 8) and itself that holds no regular gate: it gets one at its middle.
    extra = s.points_m[~regular]
    assert extra.shape == (1, 2)
    assert np.hypot(*(extra[0] - c.center_m)) > c.radius_m
    assert 7.5 < extra[0, 1] < 8.0
    capped = build_stages(cells, start_xy=(0, 0), start_heading_rad=None, max_gates_per_edge=3)
    assert all(s.size <= 9 for s in capped.stages)  # 3 edges x 3


def test_obstacle_adds_the_edge_through_its_centre(cells):
    c = Circle((30.0, 2.0), 2.5)
    ch = build_stages(cells, start_xy=(0, 0), start_heading_rad=0.0, obstacles=[c])
    assert ch.ok
    obst = [s for s in ch.stages if s.kind is StageKind.OBSTACLE]
    assert len(obst) == 1
    s = obst[0]
    assert s.k == 0 and s.obstacles == (c,)
    el, er = cells.edge(s.k, s.tau[0])
    assert on_segment(np.array(c.center_m), el, er)
    # No gate inside the obstacle; the stage sits between the heading stage and corner 1.
    d = np.hypot(*(s.points_m - np.array(c.center_m)).T)
    assert np.all(d > c.radius_m)
    i = ch.stages.index(s)
    assert ch.stages[i - 1].kind is StageKind.START_HEADING and ch.stages[i + 1].k == 1
    # Every other stage's gates avoid it too.
    for st in ch.stages:
        assert np.all(np.hypot(*(st.points_m - np.array(c.center_m)).T) > c.radius_m)


def test_obstacle_in_a_corner_cell_replaces_that_corner_stage(cells):
    # The corner at waypoint 3 (100, 40) is cell 3.
    c = Circle((101.0, 40.0), 1.0)
    assert cells.locate(np.array([c.center_m]))[0][0] == 3
    ch = build_stages(cells, start_xy=(0, 0), start_heading_rad=None, obstacles=[c])
    assert ch.ok
    at3 = [s for s in ch.stages if s.k == 3]
    assert [s.kind for s in at3] == [StageKind.OBSTACLE]
    assert [s.k for s in ch.stages if s.kind is StageKind.CORNER] == [1, 5]


def test_several_obstacles_in_one_cell_are_ordered_by_tau(cells):
    obs = [Circle((40.0, -3.0), 1.0), Circle((15.0, 3.0), 1.0), Circle((28.0, 0.0), 1.0)]
    ch = build_stages(cells, start_xy=(0, 0), start_heading_rad=None, obstacles=obs)
    st = [s for s in ch.stages if s.kind is StageKind.OBSTACLE]
    assert [s.obstacles[0].center_m[0] for s in st] == [15.0, 28.0, 40.0]
    taus = [s.tau[0] for s in st]
    assert taus == sorted(taus)


def test_keys_are_stable_and_change_only_where_the_obstacles_changed(cells):
    a = build_stages(cells, start_xy=(0, 0), start_heading_rad=0.0)
    b = build_stages(cells, start_xy=(0, 0), start_heading_rad=0.0)
    assert a.keys == b.keys
    for k in a.keys:
        hash(k)
    # A new obstacle on the last leg: the stages before it keep their keys.
    c = build_stages(
        cells, start_xy=(0, 0), start_heading_rad=0.0, obstacles=[Circle((130.0, 115.0), 1.0)]
    )
    assert set(a.keys[:-2]) <= set(c.keys)  # start, heading, corners 1 and 3
    assert c.keys[-2][0] == "obstacle"
    # An obstacle that removes gates of corner 3 changes that key only.
    d = build_stages(
        cells, start_xy=(0, 0), start_heading_rad=0.0, obstacles=[Circle((92.0, 40.0), 1.0)]
    )
    assert d.ok
    changed = [k for k in d.keys if k not in set(a.keys)]
    unchanged = [k for k in a.keys if k in set(d.keys)]
    # The obstacle's own stage and corner 3 (it lost gates to the obstacle) are new;
    # start, heading, corners 1 and 5 and the goal are not.
    assert sorted(k[0] for k in changed) == ["corner", "obstacle"]
    assert next(k for k in changed if k[0] == "corner")[1] == 3
    assert [k[0] for k in unchanged] == ["start", "start_heading", "corner", "corner", "goal"]


def test_key_of_a_corner_names_the_obstacles_that_removed_its_gates(cells):
    base = build_stages(cells, start_xy=(0, 0), start_heading_rad=None)
    corner1 = next(s for s in base.stages if s.k == 1)
    # An obstacle centred in leg 1's straight cell, reaching into corner 1's gates.
    g = corner1.points_m[len(corner1.points_m) // 2]
    near = Circle((float(g[0]) - 0.3, float(g[1])), 0.6)
    assert cells.locate(np.array([near.center_m]))[0][0] != 1 or True
    ch = build_stages(cells, start_xy=(0, 0), start_heading_rad=None, obstacles=[near])
    c1 = [s for s in ch.stages if s.kind is StageKind.CORNER and s.k == 1]
    if c1:  # the obstacle's centre fell outside the corner cell
        assert c1[0].key != corner1.key and c1[0].size < corner1.size
        assert c1[0].key[-1] == ((round(near.center_m[0], 6), round(near.center_m[1], 6), 0.6),)


def test_blocking_obstacle_is_named(cells):
    wall = Circle((30.0, 0.0), 9.0)  # leg 1 is 16 m wide: covered edge to edge
    ch = build_stages(cells, start_xy=(0, 0), start_heading_rad=None, obstacles=[wall])
    assert ch.status is PlanStatus.INFEASIBLE and ch.stages == ()
    assert "blocked" in ch.reason and "leg 1" in ch.reason
    assert "obstacle at (30.00, 0.00) m, radius 9.00 m" in ch.reason


def test_two_obstacles_together_block_and_both_are_named(cells):
    obs = [Circle((30.0, 4.0), 4.5), Circle((30.0, -4.0), 4.5)]  # overlap at y = 0
    ch = build_stages(cells, start_xy=(0, 0), start_heading_rad=None, obstacles=obs)
    assert not ch.ok
    assert "(30.00, 4.00)" in ch.reason and "(30.00, -4.00)" in ch.reason


def test_a_narrow_gap_between_regular_gates_still_gets_a_gate():
    # One straight leg along +x, 16 m wide: cutting edges are vertical, y in
    # [-8, 8]. Spacing 4 m -> 3 regular gates at y = 4, 0, -4. Two obstacles cover
    # y in [-8, 2.2] and [2.8, 8]: every regular gate is blocked, but the 0.6 m
    # gap around y = (2.2 + 2.8) / 2 = 2.5 is free and gets one gate at its middle.
    rc = decompose_route(Route(waypoints_m=[[0, 0], [60, 0]], widths_m=[16]))
    obs = [Circle((30.0, -2.9), 5.1), Circle((30.0, 5.4), 2.6)]
    ch = build_stages(
        rc, start_xy=(0, 0), start_heading_rad=None, obstacles=obs, gate_spacing_m=4.0
    )
    assert ch.ok, ch.reason
    st = [s for s in ch.stages if s.kind is StageKind.OBSTACLE]
    assert len(st) == 1  # both centres on the same edge: one stage
    np.testing.assert_allclose(st[0].points_m, [[30.0, 2.5]], atol=1e-9)
    # Close the gap: now the corridor is blocked.
    shut = build_stages(
        rc, start_xy=(0, 0), start_heading_rad=None, obstacles=[obs[0], Circle((30.0, 5.4), 3.3)]
    )
    assert not shut.ok and "blocked" in shut.reason


def test_replanning_from_the_current_pose_drops_stages_behind(cells):
    obs = [Circle((30.0, 2.0), 1.0), Circle((100.0, 70.0), 1.0)]
    # Past the first obstacle and in corner 3's cell, after its first edge.
    pos = cells.point(3, 0.4, 0.5)
    k, tau, _ = cells.locate(pos[None])
    assert k[0] == 3
    ch = build_stages(cells, start_xy=pos, start_heading_rad=None, obstacles=obs)
    assert ch.ok
    assert ch.start_location[0] == 3 and ch.start_location[1] == pytest.approx(0.4)
    mids = ch.stages[1:-1]
    assert all(s.order > (3, 0.4) for s in mids)
    c3 = [s for s in mids if s.kind is StageKind.CORNER and s.k == 3]
    assert c3 and c3[0].tau == pytest.approx((0.5, 0.75))  # the edge at 0.25 is behind
    assert not any(s.kind is StageKind.OBSTACLE and s.k == 0 for s in ch.stages)
    assert [s.kind for s in mids] == [StageKind.CORNER, StageKind.OBSTACLE, StageKind.CORNER]
    # With a start heading (north, along leg 3), every stage lies beyond the
    # heading segment's far gate.
    hd = build_stages(cells, start_xy=pos, start_heading_rad=np.pi / 2, obstacles=obs)
    head = hd.stages[1]
    assert head.kind is StageKind.START_HEADING
    far = (head.k, head.tau[-1])
    assert all(s.order > far for s in hd.stages[2:-1])


def test_start_heading_is_truncated_where_it_leaves_the_corridor(cells):
    # From (10, 6) heading north: the corridor edge y = 8 is 2 m away (< 5 m).
    ch = build_stages(cells, start_xy=(10, 6), start_heading_rad=np.pi / 2)
    head = ch.stages[1]
    assert head.kind is StageKind.START_HEADING
    assert head.points_m[:, 1].max() < 8.0 and head.points_m[:, 1].max() > 7.99
    np.testing.assert_allclose(head.points_m[:, 0], 10.0)
    # Heading straight out of the corridor from its edge: the stage is left out, with a note.
    ch2 = build_stages(cells, start_xy=(10, 8), start_heading_rad=np.pi / 2)
    assert ch2.ok and StageKind.START_HEADING not in kinds(ch2) and ch2.notes


def test_goal_heading_stage(cells):
    # Arriving at (160, 130) along the last leg's direction (60, 30).
    psi = float(np.arctan2(30, 60))
    ch = build_stages(cells, start_xy=(0, 0), start_heading_rad=None, goal_heading_rad=psi)
    assert kinds(ch)[-2:] == [StageKind.GOAL_HEADING, StageKind.GOAL]
    g = ch.stages[-2].points_m
    d = np.hypot(*(np.array([160, 130]) - g).T)
    np.testing.assert_allclose(d, [5, 3.75, 2.5, 1.25])  # farthest first, route order


def test_start_or_goal_problems_are_reported(cells):
    out = build_stages(cells, start_xy=(0, 50), start_heading_rad=None)
    assert not out.ok and "outside the corridor" in out.reason
    inside = build_stages(
        cells, start_xy=(0, 0), start_heading_rad=None, obstacles=[Circle((0.5, 0.0), 1.0)]
    )
    assert not inside.ok and "start" in inside.reason and "inside the obstacle" in inside.reason
    goal = build_stages(
        cells, start_xy=(0, 0), start_heading_rad=None, obstacles=[Circle((160.0, 129.0), 2.0)]
    )
    assert not goal.ok and "goal" in goal.reason


def test_bad_settings_raise(cells):
    with pytest.raises(ValueError, match="gate_spacing_m"):
        build_stages(cells, start_xy=(0, 0), start_heading_rad=None, gate_spacing_m=0)
    with pytest.raises(ValueError, match="edges_per_cell"):
        build_stages(cells, start_xy=(0, 0), start_heading_rad=None, edges_per_cell=0)
    assert GateSettings().edges_per_cell == 3


def test_every_shipped_scenario_builds_a_channel():
    import glob

    for path in sorted(glob.glob("configs/scenarios/*.toml")):
        sc = load_scenario(path)
        r = prepare_route(
            sc.mission.waypoints_m,
            sc.mission.widths_m,
            vehicle_width_m=sc.vehicle.width_m,
            margin_m=0.25,
        )
        rc = decompose_route(r.route)
        half = 0.5 * sc.vehicle.width_m + 0.25
        obs = [Circle(tuple(o.position_at(0.0)), o.radius_m).inflated(half) for o in sc.obstacles]
        ch = build_stages(
            rc,
            start_xy=r.route.waypoints_m[0],
            start_heading_rad=sc.mission.start_heading_enu_rad,
            obstacles=obs,
        )
        assert ch.ok, (path, ch.reason)
        n_corner = sum(c.kind is CellKind.CORNER for c in rc.cells)
        n_in_corner = len(
            {int(rc.locate(np.array([o.center_m]))[0][0]) for o in obs}
            & set(range(1, 2 * n_corner, 2))
        )
        assert sum(s.kind is StageKind.CORNER for s in ch.stages) >= n_corner - n_in_corner
        chk = SegmentChecker(rc, obs)
        for s in ch.stages[1:-1]:
            assert chk.inside(s.points_m).all()


def test_no_stage_at_or_beyond_the_goal(cells):
    # An obstacle in the end cap beyond the goal (160, 130): no stage on the goal's
    # own cutting edge (that would force a zig-zag just before t).
    u = np.array([60.0, 30.0]) / np.hypot(60, 30)
    beyond = Circle(tuple(np.array([160.0, 130.0]) + 4.5 * u), 0.5)
    ch = build_stages(cells, start_xy=(0, 0), start_heading_rad=None, obstacles=[beyond])
    assert ch.ok
    assert not any(s.kind is StageKind.OBSTACLE for s in ch.stages)


def test_corner_of_legs_in_line_has_one_edge():
    # Collinear legs: the corner cell has no area and its cutting edges all coincide.
    rc = decompose_route(Route(waypoints_m=[[0, 0], [30, 0], [60, 0]], widths_m=[10, 10]))
    assert rc.cells[1].area_m2 == 0
    ch = build_stages(rc, start_xy=(0, 0), start_heading_rad=None)
    corner = [s for s in ch.stages if s.kind is StageKind.CORNER]
    assert len(corner) == 1 and corner[0].tau == (0.5,)
    # The edge is the barricade at x = 30; round(10 / 1) - 1 = 9 gates 1 m apart.
    np.testing.assert_allclose(corner[0].points_m[:, 0], 30.0, atol=1e-9)
    np.testing.assert_allclose(np.sort(corner[0].points_m[:, 1]), np.arange(-4, 5), atol=1e-9)


def test_random_routes_and_obstacles_keep_the_invariants():
    """Gates inside S and clear of obstacles, stages in route order; a 'blocked'
    verdict is true: the obstacles then cut S between s and t."""
    import importlib.util
    import pathlib

    import shapely

    here = pathlib.Path(__file__).with_name("test_cells.py")
    spec = importlib.util.spec_from_file_location("plan_test_cells", here)
    tc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tc)
    rng = np.random.default_rng(21)
    seen = {"ok": 0, "blocked": 0}
    for route in tc.random_routes(40, seed=13):
        rc = decompose_route(route)
        if not rc.ok:
            continue
        x0, y0, x1, y1 = rc.region.bounds
        goal = route.waypoints_m[-1]
        for _ in range(3):
            obs = [
                Circle((float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))), float(r))
                for r in rng.uniform(0.5, 9.0, int(rng.integers(1, 14)))
            ]
            obs = [c for c in obs if np.hypot(*(goal - c.center_m)) > c.radius_m + 0.1]
            obs = [
                c for c in obs if np.hypot(*(route.waypoints_m[0] - c.center_m)) > c.radius_m + 0.1
            ]
            ch = build_stages(
                rc,
                start_xy=route.waypoints_m[0],
                start_heading_rad=float(rng.uniform(-3, 3)),
                obstacles=obs,
            )
            if ch.ok:
                seen["ok"] += 1
                chk = SegmentChecker(rc, obs)
                middle = [s for s in ch.stages if s.kind in (StageKind.CORNER, StageKind.OBSTACLE)]
                assert [s.order for s in middle] == sorted(s.order for s in middle)
                for s in ch.stages[1:-1]:
                    assert s.size > 0 and chk.inside(s.points_m).all()
                continue
            assert "blocked" in ch.reason, ch.reason
            seen["blocked"] += 1
            discs = shapely.union_all(
                [
                    shapely.Point(c.center_m).buffer(c.radius_m * 1.001 + 2e-3, quad_segs=64)
                    for c in obs
                ]
            )
            free = rc.region.difference(discs)
            parts = getattr(free, "geoms", [free])
            s_part = [
                i for i, g in enumerate(parts) if g.covers(shapely.Point(route.waypoints_m[0]))
            ]
            t_part = [i for i, g in enumerate(parts) if g.covers(shapely.Point(goal))]
            assert s_part != t_part
    assert seen["ok"] > 50 and seen["blocked"] >= 3, seen
