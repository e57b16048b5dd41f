"""Real time, real processes over UDP: the companion killed mid-route and started again.

The reported bug: ``python -m sitl``, a mission uploaded by MAVProxy as plain WPL
(no corridor items: 10 m corridors), ``companion run --engage`` driving; the companion
killed with SIGKILL at speed and started again without ``--engage`` never moved again
("no feasible path: start ... is outside the corridor shrunk for the vehicle's body"):
the rover had coasted on its last setpoint out of the shrunk corridor. Here:

* ``python -m sitl --speedup 1`` on paper-fig13 with a ground-station and a companion
  endpoint, ``--until-goal``, a report and a truth trace;
* ``companion run --engage`` waits; MAVProxy (headless) uploads the plain WPL;
* 8 s after the companion engaged (about 10 m/s on the first leg) it gets ``kill -9``;
* ``companion run`` without ``--engage`` starts on the same port: it finds the
  autopilot armed in GUIDED, downloads the mission, plans from where the rover is and
  drives to the goal without a person;
* the simulator's report: goal reached, no collision.

About 45 s of wall time.
"""

import csv
import json
import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest

from companion.missions import save_wpl
from companion.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS, Processes, scenario_mission  # noqa: E402

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
SCENARIO = SCENARIOS / "paper-fig13.toml"
WALL_LIMIT_S = 150.0
DRIVE_BEFORE_KILL_S = 8.0


@pytest.fixture
def processes():
    procs = Processes()
    try:
        yield procs
    finally:
        procs.stop_all()
        print(procs.output())  # shown by pytest when the test failed


def _log_time(line: str) -> float:
    """The ``t=`` of a companion log line (its monotonic clock, the test's too)."""
    return float(re.search(r"t=(-?\d+\.\d+)", line).group(1))


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed in the venv")
def test_a_companion_killed_at_speed_and_restarted_without_engage_reaches_the_goal(
    processes, tmp_path
):
    scenario = load_scenario(SCENARIO)
    wpl = save_wpl(scenario_mission(scenario, plain=True), tmp_path / "plain.waypoints")
    report_path, trace_path = tmp_path / "report.json", tmp_path / "trace.csv"
    sitl = processes.start(
        "sitl",
        [
            sys.executable, "-m", "sitl", "--scenario", str(SCENARIO),
            "--gcs", "udpin:127.0.0.1:0", "--companion", "udpin:127.0.0.1:0",
            "--speedup", "1", "--until-goal", "--duration-s", str(WALL_LIMIT_S),
            "--report", str(report_path), "--trace", str(trace_path),
        ],
    )  # fmt: skip
    sitl.wait_ready()
    t_ready = time.monotonic()  # simulated time 0, near enough (speedup 1)
    connect = f"udpout:127.0.0.1:{sitl.port('companion')}"
    first = processes.start(
        "companion-1", [sys.executable, "-m", "companion", "run", "--connect", connect, "--engage"]
    )
    first.wait_output(r"mission has no waypoint after home", 30)
    mavproxy = processes.start(
        "mavproxy",
        [
            sys.executable, str(MAVPROXY), f"--master=udpout:127.0.0.1:{sitl.port('gcs')}",
            "--target-system=1", "--target-component=1", "--non-interactive", "--no-state",
            f"--state-basedir={tmp_path}", "--cmd", f"wp load {wpl.name}",
        ],
        cwd=tmp_path,
    )  # fmt: skip
    mavproxy.wait_output(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 40)
    line = first.wait_output(r"mission \d+: 4 waypoints, widths 10, 10, 10 m", 20)
    mission_id = int(re.search(r"mission (\d+):", line).group(1))
    first.wait_output(r"engaged: armed and GUIDED, driving", 20)

    time.sleep(DRIVE_BEFORE_KILL_S)
    os.kill(first.proc.pid, signal.SIGKILL)
    assert first.proc.wait(10) == -signal.SIGKILL
    t_kill = time.monotonic()
    assert "companion: stopped" not in first.all_output()  # no goodbye: it was killed

    t_start = time.monotonic()
    second = processes.start(
        "companion-2", [sys.executable, "-m", "companion", "run", "--connect", connect]
    )
    engaged = second.wait_output(r"engaged: armed and GUIDED, driving", 30)
    planned = second.wait_output(rf"planned on mission {mission_id} from", 30)
    rc = sitl.wait_exit(WALL_LIMIT_S + 30)  # --until-goal: it stops at the goal
    assert rc == 0, processes.output()
    second.wait_output(r"companion: goal reached", 10)

    report = json.loads(report_path.read_text())
    why = processes.output() + "\n" + json.dumps(report, indent=1)
    assert report["reached_goal"], why
    assert report["collisions"] == 0, why
    assert report["mission_id"] == mission_id
    assert report["final_mode"] == "GUIDED" and report["armed"]
    assert report["handler_errors"] == 0 and report["bad_frames"] == 0
    # the kill came at speed (truth trace, simulated time ~ wall time since ready)
    with trace_path.open() as fh:
        rows = [(float(r["t_s"]), float(r["speed_m_s"])) for r in csv.DictReader(fh)]
    t_sim_kill = t_kill - t_ready
    near = [v for t, v in rows if abs(t - t_sim_kill) <= 0.5]
    assert near and min(near) > 7.0, (t_sim_kill, near[:3])
    print(
        f"killed at ~{t_sim_kill:.1f} s (speed {min(near):.1f} m/s); restarted companion "
        f"engaged {_log_time(engaged) - t_start:.2f} s and planned "
        f"{_log_time(planned) - t_start:.2f} s after its start; goal at {report['goal_time_s']} s"
    )
