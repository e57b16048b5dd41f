"""Flight records in real time, real processes over real UDP on 127.0.0.1.

* ``companion run --tlog --decisions`` against ``python -m sitl`` (wall clock,
  mission preloaded): a few seconds of driving, then both are stopped. The tlog
  reads back with pymavlink's ``mavlogdump.py`` (a subprocess), and ``companion
  replay`` with the decision log re-derives the same setpoints at every step.
* MAVProxy's own ``--logfile`` while the simulator drives its mission in AUTO: a
  ground station's log, with no frame from the companion; ``companion replay``
  re-derives the companion's decisions and says there is nothing to compare.
"""

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "e2e"))
from _e2e_helpers import REPO, SCENARIOS  # noqa: E402

BIN = Path(sys.executable).parent
MAVLOGDUMP = BIN / "mavlogdump.py"
MAVPROXY = BIN / "mavproxy.py"
SCENARIO = SCENARIOS / "paper-fig13.toml"


def _sitl(processes, *extra):
    sitl = processes.start(
        "sitl",
        [
            sys.executable, "-m", "sitl", "--scenario", str(SCENARIO),
            "--gcs", "udpin:127.0.0.1:0", "--companion", "udpin:127.0.0.1:0",
            "--speedup", "1", "--duration-s", "120", *extra,
        ],
    )  # fmt: skip
    sitl.wait_ready()
    return sitl


def _mavlogdump(path: Path, *types: str) -> list[str]:
    cmd = [sys.executable, str(MAVLOGDUMP)]
    if types:
        cmd += ["--types", ",".join(types)]
    out = subprocess.run(
        [*cmd, str(path)], capture_output=True, text=True, timeout=120, check=True
    ).stdout
    return [ln for ln in out.splitlines() if ln.strip()]


def _replay(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "companion", "replay", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
    )


@pytest.mark.skipif(not MAVLOGDUMP.exists(), reason="pymavlink's mavlogdump.py not installed")
def test_run_tlog_reads_back_with_mavlogdump_and_replays_without_difference(processes, tmp_path):
    tlog, decisions = tmp_path / "run.tlog", tmp_path / "run.jsonl"
    sitl = _sitl(processes, "--preload-mission")
    companion = processes.start(
        "companion",
        [
            sys.executable, "-m", "companion", "run",
            "--connect", f"udpout:127.0.0.1:{sitl.port('companion')}", "--engage",
            "--tlog", str(tlog), "--decisions", str(decisions),
        ],
    )  # fmt: skip
    companion.wait_output(r"engaged: armed and GUIDED, driving", 60)
    time.sleep(3.0)  # a few seconds of driving
    assert companion.stop() == 0  # SIGTERM: zero setpoint, records closed
    sitl.stop()

    # pymavlink reads it: both directions, dated on the wall clock of today
    lines = _mavlogdump(tlog)
    kinds = {re.search(r": (\w+) \{", ln).group(1) for ln in lines if " {" in ln}
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "OBSTACLE_DISTANCE", "MISSION_ITEM_INT"} <= kinds
    assert {"SET_POSITION_TARGET_LOCAL_NED", "MISSION_REQUEST_INT", "COMMAND_LONG"} <= kinds
    year = time.gmtime().tm_year
    assert all(ln.startswith((str(year), str(year - 1))) for ln in lines if " {" in ln)
    setpoints = _mavlogdump(tlog, "SET_POSITION_TARGET_LOCAL_NED")
    assert len(setpoints) > 20  # 20 Hz for about 3 s
    speeds = [float(re.search(r"vx : ([-\d.e]+)", ln).group(1)) for ln in setpoints]
    assert max(speeds) > 1.0  # it drove

    steps = [json.loads(ln) for ln in decisions.read_text().splitlines()]
    assert steps[0]["kind"] == "header" and steps[0]["source"] == "run"
    assert all(s["schema_version"] == 1 for s in steps)
    assert sum(1 for s in steps[1:] if s["engaged"]) > 20

    rep_path = tmp_path / "replay.json"
    r = _replay(str(tlog), "--decisions", str(decisions), "--report", str(rep_path))
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(rep_path.read_text())
    assert rep["steps"] == len(steps) - 1
    assert rep["steps_compared"] > 20
    assert rep["steps_differing"] == 0, rep["first_difference"]
    assert rep["decision_steps_differing"] == 0, rep["first_decision_difference"]
    assert "0 differing" in r.stdout

    # from the tlog alone the steps are inferred: every step that sent a setpoint is there
    r = _replay(str(tlog), "--report", str(rep_path))
    rep = json.loads(rep_path.read_text())
    assert rep["step_instants"] == "inferred from the tlog"
    assert rep["steps_compared"] > 20, r.stdout + r.stderr


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed in the venv")
def test_replay_of_a_mavproxy_tlog_has_no_commands_to_compare(processes, tmp_path):
    sitl = _sitl(processes, "--preload-mission", "--arm", "--mode", "AUTO")
    tlog = tmp_path / "mav.tlog"
    mavproxy = processes.start(
        "mavproxy",
        [
            sys.executable, str(MAVPROXY),
            f"--master=udpout:127.0.0.1:{sitl.port('gcs')}",
            "--target-system=1", "--target-component=1", "--non-interactive",
            f"--state-basedir={tmp_path}", f"--logfile={tlog}", "--cmd", "set flushlogs True",
        ],
        cwd=tmp_path,
    )  # fmt: skip
    mavproxy.wait_output(r"(^|> )ARMED$|AUTO>", 40)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # a few seconds of the vehicle driving its mission
        if tlog.exists() and sum(1 for _ in _mavlogdump(tlog, "GLOBAL_POSITION_INT")) > 40:
            break
        time.sleep(1.0)
    mavproxy.stop()
    sitl.stop()

    fixes = _mavlogdump(tlog, "GLOBAL_POSITION_INT")
    assert len(fixes) > 40
    rep_path, plot = tmp_path / "replay.json", tmp_path / "replay.png"
    r = _replay(str(tlog), "--report", str(rep_path), "--plot", str(plot))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "no recorded commands to compare" in r.stdout
    rep = json.loads(rep_path.read_text())
    assert rep["recorded_outbound_frames"] == 0 and rep["steps_compared"] == 0
    assert rep["steps"] > 40  # stepped at the loop period over the log
    assert rep["inbound_frames"] > 100
    assert plot.stat().st_size > 10_000
