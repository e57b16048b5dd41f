"""The moving-obstacle suite: every generated world in configs/scenarios/moving, hybrid.

64 seeded worlds of ten classes (crossers perpendicular and diagonal, head-on,
overtaking, convoys, orbiters, several at once, movers among static obstacles,
pinch points, the paper's Fig. 19 corridor), each checked solvable and fair by
their generator (:mod:`companion.worlds`). Driven by the companion under
``--avoidance hybrid``: the static planner, and the velocity-obstacle manoeuvre
while a mover is close (:mod:`companion.avoid.backend`).

Every run must stay in the corridor (excursion at most 0.3 m), keep the
accelerations within 5 % of the limits, and (but for the worlds listed in
``KNOWN_COLLIDING``, measured on this version and kept honest with ``xfail``, not
strict) finish with no collision. The suite's totals are in bench/RESULTS.md
(``python bench/avoid.py``).
"""

import json
import sys
from pathlib import Path

import pytest

from companion.config import Config
from companion.mission.scenario import load_scenario
from companion.simulate import run_simulation
from companion.supervisor import AvoidanceMode

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS  # noqa: E402

WORLDS = sorted(p.stem for p in (SCENARIOS / "moving").glob("*.toml"))

# Failed under hybrid when measured (bench/RESULTS.md, section avoid). Empty since pure
# pursuit's speed regulation: moving-pinch-003, a pinch point with a mover in the gap,
# had collided, then (with the narrow-passage limit) left the corridor by 1.04 m turning
# round at 2.7 m/s with the yaw rate clamped; 0.14 m now. Not an excuse list: a world
# here would be xfail (not strict) so that the rest of the suite guards against
# regressions (moving-fig19-005 left it with the orbit prediction of
# companion.avoid.orbits; moving-pinch-004 when a stale hand-back replan request was
# cleared on adopting a plan; both now guard those).
KNOWN_COLLIDING: set[str] = set()


def test_the_suite_holds_every_class():
    assert len(WORLDS) >= 60
    classes = {n.split("-", 1)[1].rsplit("-", 1)[0] for n in WORLDS}
    assert classes >= {
        "crosser-perp",
        "crosser-diag",
        "head-on",
        "overtake",
        "convoy",
        "orbiter",
        "several",
        "among-static",
        "pinch",
        "fig19",
    }


@pytest.mark.parametrize("name", WORLDS)
def test_moving_world_under_hybrid(name, request):
    if name in KNOWN_COLLIDING:
        request.applymarker(pytest.mark.xfail(reason="collided when measured", strict=False))
    scenario = load_scenario(SCENARIOS / "moving" / f"{name}.toml")
    rep = run_simulation(scenario, Config(), avoidance=AvoidanceMode.HYBRID).report
    v = scenario.vehicle
    keys = ("collisions", "reached_goal", "min_clearance_m", "goal_time_s", "planner_share")
    why = json.dumps({k: rep[k] for k in keys})
    assert rep["max_corridor_excursion_m"] <= 0.3, why
    assert rep["max_tangential_accel_m_s2"] <= 1.05 * v.max_tangential_accel_m_s2, why
    assert rep["max_radial_accel_m_s2"] <= 1.05 * v.max_radial_accel_m_s2, why
    assert rep["collisions"] == 0, why
    assert rep["reached_goal"], why
