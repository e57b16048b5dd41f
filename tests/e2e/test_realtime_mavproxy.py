"""End to end in real time, real processes over UDP: the issue's first test bullet.

* ``python -m sitl`` (the autopilot) on the wall clock (``--speedup 1``: the
  companion's ``run`` loop reads the wall clock, and the link dates fixes on
  it, so the simulator must keep real time), with a ground-station and a
  companion endpoint on ports it picks (``udpin:127.0.0.1:0``) and no mission
  stored: a fresh vehicle lists home only;
* ``companion run --connect udpout:... --engage`` starts first: it finds the
  autopilot, downloads the home-only mission and waits;
* MAVProxy, headless, uploads the scenario's mission as a QGC WPL 110 file
  (written by ``companion.mission.files.write_scenario_missions``, with the
  corridor-width items), as a ground station would;
* the companion sees ``MISSION_CURRENT.mission_id`` change, downloads the new
  mission, arms, switches to GUIDED, and drives the paper's Fig. 13 route
  past three unknown static obstacles to the goal;
* the simulator stops at the goal (``--until-goal``) and writes its
  ground-truth report: goal reached, no collision, inside the corridor.

About 30 s of wall time (28 s of driving).
"""

import json
import re
import sys
from pathlib import Path

import pytest

from companion.mission.files import write_scenario_missions
from companion.mission.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS  # noqa: E402

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
SCENARIO = SCENARIOS / "paper-fig13.toml"
WALL_LIMIT_S = 120.0  # simulated = wall time; the run itself takes about 28 s


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed in the venv")
def test_mavproxy_uploads_and_companion_run_drives_to_the_goal(processes, tmp_path):
    scenario = load_scenario(SCENARIO)
    wpl = write_scenario_missions(scenario, tmp_path)["wpl"]
    report_path = tmp_path / "report.json"

    sitl = processes.start(
        "sitl",
        [
            sys.executable,
            "-m",
            "sitl",
            "--scenario",
            str(SCENARIO),
            "--gcs",
            "udpin:127.0.0.1:0",
            "--companion",
            "udpin:127.0.0.1:0",
            "--speedup",
            "1",
            "--until-goal",
            "--duration-s",
            str(WALL_LIMIT_S),
            "--report",
            str(report_path),
        ],
    )
    sitl.wait_ready()

    companion = processes.start(
        "companion",
        [
            sys.executable,
            "-m",
            "companion",
            "run",
            "--connect",
            f"udpout:127.0.0.1:{sitl.port('companion')}",
            "--engage",
        ],
    )
    # a fresh vehicle lists home only: nothing to drive yet
    companion.wait_output(r"autopilot 1/1 found", 30)
    companion.wait_output(r"mission has no waypoint after home", 30)
    assert "engaged" not in companion.all_output()

    mavproxy = processes.start(
        "mavproxy",
        [
            sys.executable,
            str(MAVPROXY),
            f"--master=udpout:127.0.0.1:{sitl.port('gcs')}",
            "--target-system=1",
            "--target-component=1",
            "--non-interactive",
            "--no-state",
            f"--state-basedir={tmp_path}",
            "--cmd",
            f"wp load {wpl.name}",
        ],
        cwd=tmp_path,
    )
    mavproxy.wait_output(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 40)

    # the companion notices the new mission id, downloads the route with its widths
    line = companion.wait_output(r"mission \d+: 4 waypoints, widths 16, 16, 16 m", 20)
    mission_id = int(re.search(r"mission (\d+):", line).group(1))
    companion.wait_output(r"engaged: armed and GUIDED, driving", 20)
    mavproxy.wait_output(r"(^|> )ARMED$", 10)  # the ground station sees the vehicle armed

    rc = sitl.wait_exit(WALL_LIMIT_S + 30)  # --until-goal: stops at the goal
    assert rc == 0, processes.output()
    companion.wait_output(r"companion: goal reached", 10)
    assert companion.stop() == 0  # SIGTERM: zero setpoint, STATUSTEXT, clean exit
    assert "companion: stopped (SIGTERM)" in companion.all_output()

    report = json.loads(report_path.read_text())
    why = processes.output() + "\n" + json.dumps(report, indent=1)
    assert report["reached_goal"], why
    assert report["collisions"] == 0, why
    assert report["min_clearance_m"] > 0.0, why
    assert report["max_corridor_excursion_m"] <= 0.3, why
    assert report["mission_id"] == mission_id  # the companion drove the uploaded mission
    assert report["final_mode"] == "GUIDED" and report["armed"]
    assert report["setpoints_accepted"] > 100  # 20 Hz for about 25 s
    assert report["guided_timeouts"] == 0, why
    assert report["handler_errors"] == 0 and report["bad_frames"] == 0
