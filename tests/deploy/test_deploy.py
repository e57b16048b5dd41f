"""The deployment files in ``configs/deploy/`` are what they say they are.

* ``companion.service`` is a valid systemd unit (``systemd-analyze verify``, when
  the machine has it, with ExecStart pointed at this venv's ``companion``), whose
  ExecStart is a ``companion run`` command line the real parser accepts, and
  which restarts on failure only (a clean stop exits 0: not restarted);
* ``mavlink-router.conf`` parses as mavlink-router's INI and sends the
  companion's traffic to the address the unit listens on;
* end to end: the unit's ExecStart, run as written (the port changed to a free
  one, the config to the repo's), receives an autopilot that sends to it as
  mavlink-router's ``Mode = Normal`` endpoint does (``python -m sitl`` with a
  ``udpout:`` companion endpoint), downloads the mission, drives while a person
  has armed the rover in GUIDED (here the simulator starts so), and exits 0 on
  SIGTERM (so systemd's ``Restart=on-failure`` leaves a clean stop alone) and
  non-zero when killed (so a crash is restarted).
"""

from __future__ import annotations

import configparser
import shlex
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from companion.cli import build_parser

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "e2e"))
from _e2e_helpers import SCENARIOS  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "configs" / "deploy"
UNIT = DEPLOY / "companion.service"
ROUTER = DEPLOY / "mavlink-router.conf"


def _unit() -> configparser.ConfigParser:
    cp = configparser.ConfigParser(interpolation=None, strict=True)
    cp.optionxform = str  # systemd keys are case-sensitive
    cp.read(UNIT)
    return cp


def _exec_start() -> list[str]:
    return shlex.split(_unit()["Service"]["ExecStart"])


def _router() -> configparser.ConfigParser:
    cp = configparser.ConfigParser(interpolation=None, strict=True)
    cp.optionxform = str.lower  # mavlink-router keys are case-insensitive
    cp.read(ROUTER)
    return cp


def test_unit_runs_companion_run_with_arguments_the_parser_accepts():
    argv = _exec_start()
    assert Path(argv[0]).name == "companion"
    args = build_parser().parse_args(argv[1:])
    assert args.command == "run"
    assert args.connect == "udpin:127.0.0.1:14551"
    assert not args.engage  # a person arms; a restart resumes by itself


def test_unit_restarts_on_failure_and_logs_to_the_journal():
    svc = _unit()["Service"]
    assert svc["Restart"] == "on-failure"
    assert svc["StandardOutput"] == svc["StandardError"] == "journal"
    assert svc["KillSignal"] == "SIGTERM"  # the companion's clean stop
    assert _unit()["Install"]["WantedBy"] == "multi-user.target"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_analyze_verify_finds_nothing_wrong(tmp_path):
    exe = Path(sys.executable).with_name("companion")
    if not exe.exists():
        pytest.skip("the companion console script is not installed in this venv")
    text = UNIT.read_text().replace("/opt/companion/.venv/bin/companion", str(exe))
    # the unit's user and group exist on the rover, not on a test machine
    text = "\n".join(ln for ln in text.splitlines() if not ln.startswith(("User=", "Group=")))
    unit = tmp_path / "companion.service"
    unit.write_text(text + "\n")
    out = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    complaints = [ln for ln in (out.stdout + out.stderr).splitlines() if str(unit) in ln]
    assert out.returncode == 0 and not complaints, out.stdout + out.stderr


def test_router_sends_the_companions_traffic_where_the_unit_listens():
    cp = _router()
    sections = {s.split()[0].lower(): s for s in cp.sections()}
    comp = cp["UdpEndpoint companion"]
    assert comp["mode"].lower() == "normal"  # the router sends; the companion listens
    host, port = _exec_start()[_exec_start().index("--connect") + 1].split(":")[1:]
    assert (comp["address"], comp["port"]) == (host, port)
    uart = cp["UartEndpoint autopilot"]
    assert uart["device"].startswith("/dev/")
    assert int(uart["baud"]) in (57600, 115200, 230400, 460800, 921600, 1500000)
    assert "general" in sections and int(cp["General"]["tcpserverport"]) == 5760


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_the_units_command_line_runs_behind_a_router_style_sender(processes, how):
    port = _free_udp_port()
    argv = _exec_start()
    argv = [sys.executable, "-m", "companion", *argv[1:]]
    argv[argv.index("--connect") + 1] = f"udpin:127.0.0.1:{port}"
    argv[argv.index("--config") + 1] = str(REPO / "configs" / "companion.toml")
    companion = processes.start("companion", argv)
    companion.wait_output(r"companion: link udpin", 60)
    sitl = processes.start(
        "sitl",
        [
            sys.executable, "-m", "sitl",
            "--scenario", str(SCENARIOS / "paper-fig13.toml"),
            "--companion", f"udpout:127.0.0.1:{port}",
            "--preload-mission", "--arm", "--mode", "GUIDED",
            "--speedup", "1", "--duration-s", "120",
        ],
    )  # fmt: skip
    sitl.wait_ready()
    companion.wait_output(r"autopilot 1/1 found", 60)
    companion.wait_output(r"mission \d+: \d+ waypoints", 60)
    companion.wait_output(r"engaged: armed and GUIDED, driving", 60)  # without --engage
    sig = getattr(signal, how)
    companion.proc.send_signal(sig)
    rc = companion.proc.wait(timeout=30)
    if how == "SIGTERM":
        assert rc == 0  # a clean stop: Restart=on-failure does not restart it
        companion.wait_output(r"companion: stopped \(SIGTERM\)", 10)
    else:
        assert rc != 0  # killed: systemd restarts it
