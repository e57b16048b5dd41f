"""A GPS dropout in real time over UDP: the companion brakes, says why, and drives on.

``python -m sitl --speedup 1 --gps-dropout 10:2`` on paper-fig13 with the mission
stored, armed in GUIDED, and ``companion run`` (no ``--engage``) on its port: two
seconds into the drive at speed the fixes stop for 2 s. The companion must stop
on the stale pose with its reason in the log (``position estimate not
trustworthy``), drive again once fixes return, and the run must end at the goal
with no collision (the simulator's truth report). About 35 s of wall time.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import SCENARIOS, _finish_sitl, _start_sitl  # noqa: E402


def test_a_gps_dropout_at_speed_is_braked_through_and_the_goal_reached(processes, tmp_path):
    sitl, _, report, trace = _start_sitl(
        processes,
        SCENARIOS / "paper-fig13.toml",
        tmp_path,
        "--preload-mission", "--arm", "--mode", "GUIDED", "--gps-dropout", "10:2",
    )  # fmt: skip
    companion = processes.start(
        "companion",
        [
            sys.executable, "-m", "companion", "run",
            "--connect", f"udpout:127.0.0.1:{sitl.port('companion')}",
        ],
    )  # fmt: skip
    companion.wait_output(r"engaged: armed and GUIDED, driving", 60)
    companion.wait_output(r"position estimate not trustworthy", 60)
    rep, _ = _finish_sitl(processes, sitl, report, trace)
    assert rep["reached_goal"], rep
    assert rep["collisions"] == 0, rep["collision_events"]
