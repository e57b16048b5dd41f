"""A GPS dropout in real time over UDP: the companion brakes, says why, and drives on.

``python -m sitl --speedup 1 --gps-dropout 10:2`` on paper-fig13 with the mission
stored, armed in GUIDED, and ``companion run`` (no ``--engage``) on its port: two
seconds into the drive at speed the fixes stop for 2 s. The companion must stop
on the stale pose with its reason in the log (``position estimate not
trustworthy``), drive again once fixes return, and the run must end at the goal
with no collision (the simulator's truth report). About 35 s of wall time.
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS  # noqa: E402


def test_a_gps_dropout_at_speed_is_braked_through_and_the_goal_reached(processes, tmp_path):
    report = tmp_path / "report.json"
    sitl = processes.start(
        "sitl",
        [
            sys.executable, "-m", "sitl",
            "--scenario", str(SCENARIOS / "paper-fig13.toml"),
            "--companion", "udpin:127.0.0.1:0",
            "--preload-mission", "--arm", "--mode", "GUIDED",
            "--gps-dropout", "10:2",
            "--speedup", "1", "--until-goal", "--duration-s", "120",
            "--report", str(report),
        ],
    )  # fmt: skip
    sitl.wait_ready()
    companion = processes.start(
        "companion",
        [
            sys.executable, "-m", "companion", "run",
            "--connect", f"udpout:127.0.0.1:{sitl.port('companion')}",
        ],
    )  # fmt: skip
    companion.wait_output(r"engaged: armed and GUIDED, driving", 60)
    companion.wait_output(r"position estimate not trustworthy", 60)
    assert sitl.wait_exit(150) == 0
    rep = json.loads(report.read_text())
    assert rep["reached_goal"], rep
    assert rep["collisions"] == 0, rep["collision_events"]
