"""Never stop into an obstacle, in lockstep with the simulator (the judge).

The reproduction of a collision found on a held-out static scenario: an obstacle
on the centre line 15-25 m past a 20-40 degree corner, a grown gap of 2-3 m each
side, the rover arriving at full speed (:mod:`companion.worlds.corner`, one
geometry per seed). Before the safe-stop work one in sixty of these collided
(seed 9: a replan refused its smoothing, the supervisor dropped the path and
straightened into the obstacle at 7.8 m/s).

Then fault injection: every replan after the first one that goes around the
obstacle fails, while the rover is on its curved path past it. The companion
must keep the clear path or brake along it; never collide.
"""

import pytest

from companion.config import Config
from companion.plan.planner import _infeasible
from companion.simulate import run_simulation
from companion.supervisor import AvoidanceMode
from companion.worlds.corner import corner_scenario

SEEDS = range(32)


@pytest.mark.parametrize("seed", SEEDS)
def test_corner_obstacle_reproduction(seed):
    rep = run_simulation(corner_scenario(seed), Config(), avoidance=AvoidanceMode.HYBRID).report
    why = {k: rep[k] for k in ("collisions", "min_clearance_m", "goal_time_s", "last_stop_reason")}
    assert rep["collisions"] == 0, why
    assert rep["min_clearance_m"] > 0.0, why
    assert rep["reached_goal"], why
    assert rep["max_corridor_excursion_m"] <= 0.3, why


def _fail_after_avoiding(app):
    """The planner fails on every call once a plan around an obstacle was adopted."""
    backend = app.static_backend
    plan = backend._plan
    calls = {"failed": 0}

    def flaky(view, circles):
        if backend.plan_version >= 2 or (backend.plan_version >= 1 and circles):
            calls["failed"] += 1
            return _infeasible(backend.result.request, "injected planner failure")
        return plan(view, circles)

    backend._plan = flaky
    app._injected = calls


@pytest.mark.parametrize("seed", range(0, 32, 3))
def test_planner_failing_on_every_replan_never_collides(seed):
    apps = []

    def inject(app):
        _fail_after_avoiding(app)
        apps.append(app)

    res = run_simulation(
        corner_scenario(seed), Config(), avoidance=AvoidanceMode.HYBRID, inject=inject
    )
    rep = res.report
    why = {k: rep[k] for k in ("collisions", "min_clearance_m", "reached_goal", "last_stop_reason")}
    assert apps[0]._injected["failed"] > 0  # the fault was really there
    assert rep["failed_replans"] > 0
    assert rep["collisions"] == 0, why
    assert rep["min_clearance_m"] > 0.0, why
