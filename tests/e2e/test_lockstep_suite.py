"""The lockstep scenario suite: every static scenario shipped, driven by the companion.

The issue: "Lockstep scenario suite (every static scenario shipped): goal
reached, no collision, corridor excursion at most 0.3 m, accelerations within
5% of the limits, cross-track RMS at most 0.3 m with 0.2 m position noise",
and the estimate's RMS error at most 0.6 times the raw fixes'. Every figure
comes from the simulator's ground truth (:func:`companion.simulate.run_simulation`).

Then ``companion simulate`` as a user runs it: exit codes, the report's
fields, the trace's columns, and the report recomputed from the trace.
"""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.config import Config
from companion.mission.scenario import ObstacleKind, load_scenario
from companion.simulate import run_simulation
from companion.supervisor import AvoidanceMode
from sitl.trace import read_trace

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import REPO, SCENARIOS, LockstepRig  # noqa: E402

STATIC = sorted(
    p.stem
    for p in SCENARIOS.glob("*.toml")
    if all(o.kind is ObstacleKind.STATIC for o in load_scenario(p).obstacles)
)

# What the issue asks of every run.
MAX_EXCURSION_M = 0.3
ACCEL_MARGIN = 1.05  # "within 5 % of the limits"
MAX_CROSS_TRACK_RMS_M = 0.3  # with 0.2 m position noise
MAX_ESTIMATE_ERROR_RATIO = 0.6

REPORT_FIELDS = (
    "reached_goal",
    "collisions",
    "min_clearance_m",
    "max_corridor_excursion_m",
    "max_tangential_accel_m_s2",
    "max_radial_accel_m_s2",
    "duration_s",
    "path_length_m",
    "replans",
    "cross_track_rms_m",
    "position_error_rms_m",
    "raw_position_error_rms_m",
    "loop_ms_p50",
    "loop_ms_p99",
)


def test_the_suite_is_every_static_scenario_shipped():
    # paper-fig20 has moving obstacles; everything else in configs/scenarios is static
    assert "paper-fig20" not in STATIC
    assert {"hairpin", "narrow-corridor", "paper-fig13", "paper-fig20-static"} <= set(STATIC)


MOVING = sorted(p.stem for p in SCENARIOS.glob("*.toml") if p.stem not in STATIC)

# every shipped scenario: the static ones under both replanning modes, the ones with
# movers (paper-fig20) under hybrid, which hands movers to the velocity-obstacle backend
CASES = [(n, m) for n in STATIC for m in (AvoidanceMode.STATIC, AvoidanceMode.HYBRID)]
CASES += [(n, AvoidanceMode.HYBRID) for n in MOVING]


def test_the_moving_shipped_scenarios_are_in_the_suite():
    assert "paper-fig20" in MOVING


@pytest.mark.parametrize(("name", "avoidance"), CASES)
def test_shipped_scenario_in_lockstep(name, avoidance):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    assert scenario.noise.position_sigma_m == pytest.approx(0.2)  # the bound below assumes it
    rep = run_simulation(scenario, Config(), avoidance=avoidance).report
    v = scenario.vehicle
    why = json.dumps({k: rep[k] for k in (*REPORT_FIELDS, "last_stop_reason")}, indent=1)
    assert rep["reached_goal"], why
    assert rep["collisions"] == 0, why
    if scenario.obstacles:
        assert rep["min_clearance_m"] > 0.0, why
    assert rep["max_corridor_excursion_m"] <= MAX_EXCURSION_M, why
    assert rep["max_tangential_accel_m_s2"] <= ACCEL_MARGIN * v.max_tangential_accel_m_s2, why
    assert rep["max_radial_accel_m_s2"] <= ACCEL_MARGIN * v.max_radial_accel_m_s2, why
    assert rep["cross_track_rms_m"] <= MAX_CROSS_TRACK_RMS_M, why
    ratio = rep["position_error_rms_m"] / rep["raw_position_error_rms_m"]
    assert ratio <= MAX_ESTIMATE_ERROR_RATIO, why
    assert rep["truth"]["guided_timeouts"] == 0, why  # setpoints streamed without a gap


# The simulated vehicle clips its accelerations at the scenario's limits, so the
# check above cannot see a companion that asks for more. Here the plant may do
# 1.5 times the limits while the companion plans with the scenario's: what the
# truth shows is what the companion demanded.
HEADROOM = 1.5


@pytest.mark.parametrize("name", ["hairpin", "paper-fig13", "narrow-corridor"])
def test_companion_demands_stay_within_the_limits_given_plant_headroom(name):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    v = scenario.vehicle
    plant = dataclasses.replace(
        scenario,
        vehicle=dataclasses.replace(
            v,
            max_tangential_accel_m_s2=HEADROOM * v.max_tangential_accel_m_s2,
            max_radial_accel_m_s2=HEADROOM * v.max_radial_accel_m_s2,
        ),
    )
    rig = LockstepRig(scenario, plant=plant)
    rig.run(scenario.time_limit_s, until=lambda: rig.sim.reached_goal)
    rig.run(1.0)  # and the stop
    rep = rig.sim.report()
    assert rep["reached_goal"] and rep["collisions"] == 0
    assert rep["max_tangential_accel_m_s2"] <= ACCEL_MARGIN * v.max_tangential_accel_m_s2
    assert rep["max_radial_accel_m_s2"] <= ACCEL_MARGIN * v.max_radial_accel_m_s2


# ---------------------------------------------------------------------------- the CLI

CLI_SCENARIO = "paper-fig13"


def _simulate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "companion", "simulate", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_companion_simulate_report_and_trace_agree(tmp_path):
    scenario = load_scenario(SCENARIOS / f"{CLI_SCENARIO}.toml")
    report, trace = tmp_path / "run.json", tmp_path / "run.csv"
    done = _simulate(
        str(SCENARIOS / f"{CLI_SCENARIO}.toml"),
        "--report",
        str(report),
        "--trace",
        str(trace),
    )
    out = f"stdout:\n{done.stdout}\nstderr:\n{done.stderr}"
    assert done.returncode == 0, out
    assert "goal reached" in done.stdout, out
    rep = json.loads(report.read_text())
    missing = [k for k in REPORT_FIELDS if k not in rep]
    assert missing == [], out
    assert rep["reached_goal"] is True and rep["collisions"] == 0
    assert rep["replans"] >= 1  # three obstacles found on the way (paper Fig. 13)
    assert 0 < rep["loop_ms_p50"] <= rep["loop_ms_p99"]

    n_obs = len(scenario.obstacles)
    header = trace.read_text().split("\n", 1)[0].split(",")
    want = ["t_s", "x_m", "y_m", "heading_rad", "speed_m_s"]
    assert header[: len(want)] == want
    for i in range(n_obs):
        assert f"obs{i}_x_m" in header and f"obs{i}_y_m" in header
    cols = {k: np.array(v) for k, v in read_trace(trace).items()}
    t, x, y, speed = cols["t_s"], cols["x_m"], cols["y_m"], cols["speed_m_s"]
    dt = 0.01  # the default physics step
    assert np.diff(t) == pytest.approx(dt, abs=2e-6)

    # distance driven: the sum of the steps (the CSV keeps 6 decimals)
    assert float(np.sum(np.hypot(np.diff(x), np.diff(y)))) == pytest.approx(
        rep["path_length_m"], abs=1e-3
    )
    # tangential acceleration dv/dt per step: 1e-6 m/s rounding / 0.01 s = 1e-4 m/s^2
    assert float(np.max(np.abs(np.diff(speed)) / dt)) == pytest.approx(
        rep["max_tangential_accel_m_s2"], abs=1e-3
    )
    # radial acceleration v * r at each step
    assert float(np.max(np.abs(speed * cols["yaw_rate_rad_s"]))) == pytest.approx(
        rep["max_radial_accel_m_s2"], abs=1e-3
    )
    # the goal time: first row within goal_radius_m of the last waypoint
    gx, gy = scenario.mission.waypoints_m[-1]
    inside = np.nonzero(np.hypot(x - gx, y - gy) <= scenario.mission.goal_radius_m)[0]
    assert t[inside[0]] == pytest.approx(rep["duration_s"], abs=dt + 1e-6)
    # the obstacles are static and where the scenario put them
    for i, o in enumerate(scenario.obstacles):
        assert cols[f"obs{i}_x_m"] == pytest.approx(o.center_m[0], abs=1e-6)
        assert cols[f"obs{i}_y_m"] == pytest.approx(o.center_m[1], abs=1e-6)
    # clearance: centre distance minus the radius is an upper bound of the body's
    # distance; it minus the body's half diagonal a lower bound
    half_diag = 0.5 * math.hypot(scenario.vehicle.length_m, scenario.vehicle.width_m)
    for i, o in enumerate(scenario.obstacles):
        d = np.hypot(x - o.center_m[0], y - o.center_m[1]) - o.radius_m
        per = rep["truth"]["min_clearance_per_obstacle_m"][i]
        assert float(d.min()) - half_diag - 1e-6 <= per <= float(d.min()) + 1e-6


def test_companion_simulate_exits_1_when_the_goal_is_not_reached(tmp_path):
    report = tmp_path / "short.json"
    done = _simulate(
        str(SCENARIOS / f"{CLI_SCENARIO}.toml"),
        "--time-limit-s",
        "3",
        "--report",
        str(report),
    )
    assert done.returncode == 1, f"stdout:\n{done.stdout}\nstderr:\n{done.stderr}"
    assert "goal NOT reached" in done.stdout
    rep = json.loads(report.read_text())
    assert rep["reached_goal"] is False
    assert rep["simulated_s"] == pytest.approx(3.0, abs=0.011)
