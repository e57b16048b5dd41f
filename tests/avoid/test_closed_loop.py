"""Closed loop: the manoeuvre drives a unicycle among moving circles (tests/avoid/sim.py).

Paper Sec. 5 noise (0.2 m white on the observed centres, 1-sigma reported as 0.2 m).
A collision is a real overlap of the 3 x 2 m body with a circle; the body must also stay
inside the corridor.
"""

import math

import numpy as np
import pytest
import shapely

from companion.avoid import VOStatus
from companion.plan.types import Pose

HALF_WIDTH = 8.0  # corridor 16 m wide along +x
EDGES = np.array(
    [[[-20.0, -HALF_WIDTH], [220.0, -HALF_WIDTH]], [[-20.0, HALF_WIDTH], [220.0, HALF_WIDTH]]]
)
CORRIDOR = shapely.box(-20.0, -HALF_WIDTH, 220.0, HALF_WIDTH)
WALLS = dict(edges=EDGES, corridor=CORRIDOR)  # the raw corridor: edge offset 0


def _sides(run):
    return [d.side for d in run.decisions if d.side != 0]


@pytest.mark.parametrize("offset_m", [0.0, 0.4, -1.0])
@pytest.mark.parametrize("mover_speed", [3.0, 5.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_head_on_mover_is_passed_on_one_side(sim, offset_m, mover_speed, seed):
    run = sim.simulate(
        Pose(0.0, 0.0, 0.0, 5.0),
        (100.0, 0.0),
        [(60.0, offset_m)],
        [(-mover_speed, 0.0)],
        [1.0],
        seed=seed,
        **WALLS,
    )
    assert run.min_gap_m > 0.3  # never touched (the body clears the circle by > 0.3 m)
    assert run.min_wall_gap_m > 0.0
    sides = _sides(run)
    assert sides, "the mover was never engaged"
    assert all(s == sides[0] for s in sides), f"side flipped: {sides}"
    # and it is the side it really passed on: at the closest approach, the vehicle is on
    # the chosen side of the mover (+1: left of it, i.e. north, as both run along x)
    gaps = np.hypot(*(run.xy - run.obstacle_xy[:, 0]).T)
    k = int(np.argmin(gaps))
    assert np.sign(run.xy[k, 1] - run.obstacle_xy[k, 0, 1]) == sides[0]
    assert run.xy[-1, 0] > 95.0  # reached the goal (within 2 m + a step)


@pytest.mark.parametrize("spacing_m", [9.0, 13.0])
@pytest.mark.parametrize("n", [3, 4])
@pytest.mark.parametrize("speed", [2.5, 4.0])
@pytest.mark.parametrize("direction", [1, -1])
def test_convoy_of_crossers_is_waited_out_or_threaded_never_charged(
    sim, spacing_m, n, speed, direction
):
    # n crossers 1 m in radius, spacing_m apart along x = 30, crossing the path at `speed`;
    # the first reaches the centre line about 8 / speed s after the start, when the vehicle
    # (5 m/s) is still ~20 m short of the crossing
    ys = -direction * (HALF_WIDTH + spacing_m * np.arange(n))
    run = sim.simulate(
        Pose(0.0, 0.0, 0.0, 5.0),
        (80.0, 0.0),
        [(30.0, y) for y in ys],
        [(0.0, direction * speed)] * n,
        [1.0] * n,
        duration_s=60.0,
        seed=n,
        **WALLS,
    )
    assert run.min_gap_m > 0.3
    assert run.min_wall_gap_m > 0.0
    assert run.xy[-1, 0] > 75.0, "never got across"
    # never charged: a blocked velocity is only ever commanded as a brake or an escape,
    # and while some candidate was blocked by a crosser the vehicle never sped up into it
    for d in run.decisions:
        assert not d.blocked[d.chosen] or d.status in (VOStatus.BRAKING, VOStatus.ESCAPING)


def test_overtaken_by_a_faster_mover_from_behind(sim):
    # a mover at 7 m/s (faster than the vehicle can go) comes up from behind on the centre line
    run = sim.simulate(
        Pose(0.0, 0.0, 0.0, 4.0),
        (120.0, 0.0),
        [(-25.0, 0.0)],
        [(7.0, 0.0)],
        [1.0],
        duration_s=40.0,
        **WALLS,
    )
    assert run.min_gap_m > 0.3
    assert run.min_wall_gap_m > 0.0
    assert run.xy[-1, 0] > 115.0


def test_stopped_facing_a_wall_gets_out_of_the_way(sim):
    # stopped 2 m from the lower wall, facing it at -60 deg (a corner 0.2 m from it: the
    # body spans 1.5 sin 60 + 1.0 cos 60 = 1.8 m across it); a mover comes along the wall
    # from 10 m to the east at 3 m/s: staying put would be hit in about (10 - 2.8) / 3 = 2.4 s
    run = sim.simulate(
        Pose(50.0, -6.0, -math.radians(60), 0.0),
        (120.0, 0.0),
        [(60.0, -5.5)],
        [(-3.0, 0.0)],
        [1.0],
        duration_s=20.0,
        noise_m=0.0,
        sigma_m=0.0,
        **WALLS,
    )
    assert run.min_gap_m > 0.0
    assert run.min_wall_gap_m > 0.0


@pytest.mark.parametrize("seed", range(6))
def test_random_traffic(sim, seed):
    # 4-8 movers at 0.5-5 m/s on random headings, each timed to cross the vehicle's path
    rng = np.random.default_rng(seed + 500)
    n = int(rng.integers(4, 9))
    centers, vels, radii = [], [], []
    for _ in range(n):
        speed = rng.uniform(0.5, 5.0)
        meet_x = rng.uniform(15.0, 90.0)
        t_meet = meet_x / 5.0 + rng.uniform(-3.0, 3.0)
        ang = rng.uniform(0.0, 2.0 * math.pi)
        v = speed * np.array([math.cos(ang), math.sin(ang)])
        c = np.array([meet_x, rng.uniform(-5.0, 5.0)]) - v * t_meet
        if np.hypot(*c) < 12.0:
            c = c + np.array([15.0, 0.0])
        centers.append(c)
        vels.append(v)
        radii.append(rng.uniform(0.5, 1.5))
    run = sim.simulate(
        Pose(0.0, 0.0, 0.0, 4.0),
        (110.0, 0.0),
        centers,
        vels,
        radii,
        duration_s=60.0,
        seed=seed,
        **WALLS,
    )
    assert run.min_gap_m > 0.0
    assert run.min_wall_gap_m > 0.0
