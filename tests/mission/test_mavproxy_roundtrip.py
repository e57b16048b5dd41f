"""MAVProxy ``wp load`` then ``wp save`` through a running ``python -m sitl``.

A real ground station (MAVProxy 1.8.75, headless) uploads a QGC WPL 110 file
written by :func:`companion.mission.files.save_wpl` to the simulator over UDP on
127.0.0.1, downloads it again with ``wp save``, and the file it writes reads
back to the same route: the corridor widths survive the autopilot.

What the round trip may change, and the tolerances below:

* lat/lon: MAVProxy uploads ``int(deg * 1e7)`` (truncation, < 1e-7 deg) and
  ``wp save`` prints ``%f`` (6 decimals, rounding error <= 5e-7 deg): < 6e-7
  deg in all, 6.7 cm of latitude; compared at 1e-6 deg.
* params travel as float32 and come back printed with 6 decimals: 9110 and
  whole-metre widths are exact; compared at 1e-6 relative.
* seq 0 is the vehicle's home (ArduPilot overwrites it on upload); a
  ``NAV_WAYPOINT`` keeps only param1 (ours are all 0); frames of non-navigation
  items and ``current`` may differ, so they are not compared.
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from companion.mission.files import load_mission, mission_to_local, save_wpl, scenario_to_items
from companion.mission.items import MAV_CMD_NAV_WAYPOINT
from companion.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
SITL_PRESENT = (ROOT / "sitl" / "__main__.py").exists()

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed in the venv"),
]
if not SITL_PRESENT:
    pytestmark.append(pytest.mark.xfail(strict=False, reason="needs sitl (python -m sitl)"))

WAIT_S = 90.0  # generous: a hang guard, not a performance bound


class Proc:
    """A child process in its own process group, its output collected line by line."""

    def __init__(self, args, *, cwd, env, stdin=False):
        self.args = args
        self.popen = subprocess.Popen(
            args,
            cwd=cwd,
            env=env,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self.popen.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def wait_for(self, text: str, timeout_s: float = WAIT_S) -> str:
        """The first new output line containing ``text``; fails with the output so far."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            try:
                line = self._queue.get(timeout=max(left, 0.0))
            except queue.Empty:
                line = ""
                left = 0.0
            if line is None:
                pytest.fail(f"{self.args[0]} exited before {text!r}:\n" + "\n".join(self.lines))
            if line:
                self.lines.append(line)
                if text in line:
                    return line
            if left <= 0:
                pytest.fail(f"no {text!r} within {timeout_s} s:\n" + "\n".join(self.lines))

    def send(self, command: str) -> None:
        self.popen.stdin.write(command + "\n")
        self.popen.stdin.flush()

    def stop(self) -> None:
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGTERM)
                self.popen.wait(timeout=10)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(timeout=10)
        if self.popen.stdin:
            self.popen.stdin.close()
        self._thread.join(timeout=5)


def test_mavproxy_wp_load_then_wp_save_keeps_route_and_widths(tmp_path):
    scenario = load_scenario(ROOT / "configs" / "scenarios" / "paper-fig20.toml")
    items = scenario_to_items(scenario)
    upload = save_wpl(items, tmp_path / "upload.waypoints")
    env = dict(os.environ, HOME=str(tmp_path), PYTHONPATH=str(ROOT))
    env.setdefault("MAVLINK20", "1")
    env.setdefault("MAVLINK_DIALECT", "ardupilotmega")
    sitl = Proc(
        [
            sys.executable,
            "-m",
            "sitl",
            "--scenario",
            str(ROOT / "configs" / "scenarios" / "paper-fig20.toml"),
            "--gcs",
            "udpin:127.0.0.1:0",  # sitl binds a free port and names it
        ],
        cwd=tmp_path,
        env=env,
    )
    gcs = None
    try:
        ready = sitl.wait_for("sitl: ready")
        port = int(re.search(r"gcs=udpin:127\.0\.0\.1:(\d+)", ready).group(1))
        gcs = Proc(
            [
                sys.executable,
                str(MAVPROXY),
                f"--master=udpout:127.0.0.1:{port}",
                "--target-system=1",
                "--target-component=1",
                f"--state-basedir={tmp_path}",
                "--no-state",
            ],
            cwd=tmp_path,
            env=env,
            stdin=True,
        )
        gcs.wait_for("Detected vehicle 1:1")
        gcs.send(f"wp load {upload.name}")
        gcs.wait_for("MISSION_ACK: TYPE_MISSION: ACCEPTED")
        gcs.send("wp save download.waypoints")
        saved = gcs.wait_for("download.waypoints")
        assert saved.startswith(f"Saved {len(items)} "), saved
        gcs.send("exit")
    finally:
        if gcs is not None:
            gcs.stop()
        sitl.stop()

    sent = load_mission(upload, default_width_m=1.0)
    back = load_mission(tmp_path / "download.waypoints", default_width_m=1.0)
    assert [it.command for it in back.items] == [it.command for it in sent.items]
    for a, b in zip(sent.items[1:], back.items[1:], strict=True):
        assert b.seq == a.seq
        for p in ("param1", "param2", "param3", "param4"):
            assert getattr(b, p) == pytest.approx(getattr(a, p), rel=1e-6, abs=1e-6), (a.seq, p)
        if a.command == MAV_CMD_NAV_WAYPOINT:
            assert b.x_lat_deg == pytest.approx(a.x_lat_deg, abs=1e-6)
            assert b.y_lon_deg == pytest.approx(a.y_lon_deg, abs=1e-6)
    assert back.route.widths_m == sent.route.widths_m == scenario.mission.widths_m
    # home = the scenario's first waypoint; 1e-6 deg is <= 0.11 m
    local = mission_to_local(back, frame=sent.origin)
    np.testing.assert_allclose(local.waypoints_m, scenario.mission.waypoints_m, atol=0.12)
