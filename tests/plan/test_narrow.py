"""Narrow passages: the lateral room against closed forms, and the planner's speed cap there."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from companion.plan.narrow import lateral_room, narrow_speed_cap
from companion.plan.params import PlannerParams
from companion.plan.planner import plan_path
from companion.plan.types import Circle, PlanStatus
from tests.plan.test_planner import _request

# a straight strip |y| <= 5 m, 0 <= x <= 100 m, interior on the left of each edge
STRIP = np.array(
    [
        [[0.0, -5.0], [100.0, -5.0]],
        [[100.0, -5.0], [100.0, 5.0]],
        [[100.0, 5.0], [0.0, 5.0]],
        [[0.0, 5.0], [0.0, -5.0]],
    ]
)


def test_room_in_an_open_strip_is_its_width():
    pts = np.array([[10.0, 0.0], [20.0, 3.0], [30.0, -4.5]])
    room = lateral_room(pts, np.zeros(3), circles_m=np.zeros((0, 3)), edges_m=STRIP, reach_m=50)
    np.testing.assert_allclose(room, 10.0)  # 5 + 5, wherever across the strip


def test_room_between_two_circles_is_the_gap():
    # circles of radius 2 at y = +-4: surfaces at y = +-2, so 4 m across at x = 50
    circles = np.array([[50.0, 4.0, 2.0], [50.0, -4.0, 2.0]])
    room = lateral_room(
        np.array([[50.0, 0.5]]), np.array([0.0]), circles_m=circles, edges_m=STRIP, reach_m=50
    )
    assert room[0] == pytest.approx(4.0)  # (4 - 2 - 0.5) + (4 - 2 + 0.5)
    # heading north: the rays run along x and meet the strip's ends, 50 m each way
    room_n = lateral_room(
        np.array([[50.0, 0.0]]), np.array([np.pi / 2]), circles_m=circles, edges_m=STRIP, reach_m=60
    )
    assert room_n[0] == pytest.approx(100.0)


def test_beside_one_circle_the_room_is_to_the_circle_and_the_wall():
    # a circle of radius 1 at y = 2: the point at y = -2 has 3 m to its surface (left, +y)
    # and 3 m to the wall at y = -5 (right)
    circles = np.array([[50.0, 2.0, 1.0]])
    room = lateral_room(
        np.array([[50.0, -2.0]]), np.array([0.0]), circles_m=circles, edges_m=STRIP, reach_m=50
    )
    assert room[0] == pytest.approx(3.0 + 3.0)


def test_reach_bounds_each_side():
    room = lateral_room(
        np.array([[10.0, 0.0]]),
        np.array([0.0]),
        circles_m=np.zeros((0, 3)),
        edges_m=STRIP,
        reach_m=2.0,
    )
    assert room[0] == pytest.approx(4.0)  # 2 + 2


def test_cap_only_where_narrow_and_off_at_zero_room():
    circles = np.array([[50.0, 4.0, 2.0], [50.0, -4.0, 2.0]])
    pts = np.array([[10.0, 0.0], [50.0, 0.0]])
    cap = narrow_speed_cap(
        pts, np.zeros(2), circles_m=circles, edges_m=STRIP, room_m=5.0, speed_m_s=3.0
    )
    assert cap[0] == np.inf and cap[1] == 3.0  # 10 m of room, then 4 m < 5 m
    off = narrow_speed_cap(
        pts, np.zeros(2), circles_m=circles, edges_m=STRIP, room_m=0.0, speed_m_s=3.0
    )
    assert np.all(np.isinf(off))


def test_before_a_narrow_passage_the_cap_lets_the_vehicle_stop_short_of_it():
    # narrow from x = 50 m (two circles leave 4 m); 20 m before it, reacting after 1.5 s and
    # braking at 3 m/s^2: v 1.5 + v^2 / 6 = 20 gives v = 3 (sqrt(1.5^2 + 40 / 3) - 1.5) = 7.34
    circles = np.array([[55.0, 4.0, 2.0], [55.0, -4.0, 2.0]])
    x = np.arange(0.0, 56.0, 0.5)
    pts = np.stack([x, np.zeros_like(x)], axis=1)
    room = lateral_room(pts, np.zeros_like(x), circles_m=circles, edges_m=STRIP, reach_m=5.0)
    first = x[np.argmax(room < 5.0)]
    cap = narrow_speed_cap(
        pts, np.zeros_like(x), x, circles_m=circles, edges_m=STRIP, room_m=5.0, speed_m_s=3.0,
        reaction_s=1.5, decel_m_s2=3.0,
    )  # fmt: skip
    at = int(np.argmin(np.abs(x - (first - 20.0))))
    assert cap[at] == pytest.approx(3.0 * (np.sqrt(1.5**2 + 40.0 / 3.0) - 1.5))
    assert cap[at] * 1.5 + cap[at] ** 2 / 6.0 == pytest.approx(20.0)
    assert np.all(cap[x >= first] == 3.0)  # in it
    assert cap[0] > 10.0  # 50 m before it: above a 10 m/s rover's top speed
    assert np.all(np.diff(cap[x < first]) <= 1e-12)  # falling towards it, to the narrow speed
    assert cap[x < first].min() >= 3.0


def _through_a_gap(params: PlannerParams):
    # paper-fig8 leg 1 is 20 m wide; two discs leave a 5 m gap at x = 40 m
    obstacles = (Circle((40.0, 6.5), 4.0), Circle((40.0, -6.5), 4.0))
    res = plan_path(_request("paper-fig8", obstacles=obstacles, params=params))
    assert res.status is PlanStatus.OK
    return res.trajectory


def test_the_planner_slows_through_a_gap_and_not_without_the_cap():
    params = PlannerParams(narrow_room_m=4.0, narrow_speed_m_s=3.0)
    tr = _through_a_gap(params)
    at_gap = np.abs(tr.x_m - 40.0) < 1.0
    # room at the gap: 5 m between the surfaces less 2 x 1.25 m (half width + margin) = 2.5 m
    assert tr.speed_m_s[at_gap].max() <= 3.0 + 1e-9
    free = _through_a_gap(dataclasses.replace(params, narrow_room_m=0.0))
    assert free.speed_m_s[at_gap].max() > 6.0
    assert tr.duration_s > free.duration_s


def test_a_slow_mover_planned_round_is_no_part_of_a_narrow_passage():
    # the same two discs, flagged moving (slow movers the static planner goes round where
    # they are): they do not stay, so no cap (a rover behind one would crawl after it)
    obstacles = (Circle((40.0, 6.5), 4.0, moving=True), Circle((40.0, -6.5), 4.0, moving=True))
    params = PlannerParams(narrow_room_m=4.0, narrow_speed_m_s=3.0)
    res = plan_path(_request("paper-fig8", obstacles=obstacles, params=params))
    assert res.status is PlanStatus.OK
    tr = res.trajectory
    assert tr.speed_m_s[np.abs(tr.x_m - 40.0) < 1.0].max() > 6.0


def test_casting_in_runs_against_what_is_near_equals_casting_against_everything(monkeypatch):
    import companion.plan.narrow as nw

    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(0, 100, 300), rng.uniform(-5, 5, 300)])
    hd = rng.uniform(-np.pi, np.pi, 300)
    circles = np.column_stack(
        [rng.uniform(0, 100, 25), rng.uniform(-5, 5, 25), rng.uniform(0.3, 3, 25)]
    )
    got = lateral_room(pts, hd, circles_m=circles, edges_m=STRIP, reach_m=4.0)
    monkeypatch.setattr(nw, "_RUN", 10**9)  # one run: every circle and edge
    np.testing.assert_array_equal(
        got, lateral_room(pts, hd, circles_m=circles, edges_m=STRIP, reach_m=4.0)
    )
