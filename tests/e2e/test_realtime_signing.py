"""MAVLink 2 signing in real time, real processes over UDP.

* ``python -m sitl --speedup 1`` with a signing key (from an environment
  variable, never on the command line) and the scenario's mission stored;
* an attacker socket without the key on the simulator's *companion* port
  sends arm, mode changes, setpoints, a mission upload and clear and a
  parameter write for 2 s: nothing is obeyed (read through the telemetry the
  attacker itself receives: still MANUAL, disarmed, not moving, same mission);
* ``companion run --engage`` with the same key (``[link] signing_key_env``)
  arms, takes GUIDED and drives, while the attacker keeps trying on the
  ground-station port (disarm, HOLD, reverse setpoints, mission clear);
* the simulator's report: the rover drove, is still armed in GUIDED, the
  mission is the one stored at start, and the unsigned frames were refused.

About 20 s of wall time.
"""

import json
import math
import sys
import time
from pathlib import Path

from companion.link.codec import mavlink

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1] / "sitl"))
from _e2e_helpers import SCENARIOS  # noqa: E402
from _sitl_helpers import UdpPeer, command_long  # noqa: E402

M = mavlink
SCENARIO = SCENARIOS / "paper-fig13.toml"
PASSPHRASE = "realtime signing test passphrase"
# The attacker has 3.5 s alone, then the companion starts (a fresh Python that compiles
# its imports: up to ~10 s beside the other test worker). The simulator is stopped
# (SIGTERM: it still writes its report) DRIVE_S wall seconds after the companion engages,
# so the drive never depends on how long the start took; RUN_S only bounds the run.
DRIVE_S = 10.0
RUN_S = 120.0  # simulated = wall seconds


def attack(peer: UdpPeer, vx: float) -> None:
    """Send, without the key, everything hostile: arm or disarm, mode changes, a setpoint of
    ``vx`` m/s, a mission upload and clear, a parameter write."""
    mav = peer.mav
    peer.send(mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    command_long(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if vx > 0 else 0.0, 21196.0)
    command_long(
        peer, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 if vx < 0 else 15
    )
    peer.send(mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10))
    peer.send(
        mav.set_position_target_local_ned_encode(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 1511, 0, 0, 0, vx, 0, 0, 0, 0, 0, 0, 0.5
        )
    )
    peer.send(mav.mission_count_encode(1, 1, 2, 0))
    peer.send(mav.mission_item_int_encode(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 1, 1, 0, 0))
    peer.send(mav.mission_clear_all_encode(1, 1, 0))
    peer.send(mav.param_set_encode(1, 1, b"WP_SPEED", 0.5, M.MAV_PARAM_TYPE_REAL32))


def heard(peer: UdpPeer, kind: str) -> list:
    return [m for m in peer.received if m.get_type() == kind]


def test_signed_companion_drives_and_an_unsigned_attacker_on_its_port_is_ignored(
    processes, tmp_path, monkeypatch
):
    monkeypatch.setenv("TEST_ROVER_SIGNING_KEY", PASSPHRASE)  # inherited by both processes
    config = tmp_path / "companion.toml"
    config.write_text('[link]\nsigning_key_env = "TEST_ROVER_SIGNING_KEY"\n')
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
            "--preload-mission",
            "--duration-s",
            str(RUN_S),
            "--report",
            str(report_path),
            "--signing-key-env",
            "TEST_ROVER_SIGNING_KEY",
        ],
    )
    sitl.wait_ready()
    assert "signing on" in sitl.all_output() and PASSPHRASE not in sitl.all_output()

    # 1. the attacker alone on the companion port (it now receives the telemetry)
    attacker = UdpPeer(f"udpout:127.0.0.1:{sitl.port('companion')}")
    try:
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            attack(attacker, 3.0)
            attacker.poll()
            time.sleep(0.05)
        attacker.send(attacker.mav.mission_request_list_encode(1, 1, 0))  # read-only: answered
        time.sleep(0.5)
        attacker.poll()
    finally:
        attacker.close()
    beats = heard(attacker, "HEARTBEAT")
    assert beats, "no telemetry reached the attacker"
    assert all(b.custom_mode != 15 for b in beats)  # never GUIDED
    assert not any(b.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED for b in beats)
    fixes = heard(attacker, "GLOBAL_POSITION_INT")
    assert fixes and all(math.hypot(p.vx, p.vy) < 100 for p in fixes)  # < 1 m/s: speed noise
    assert not heard(attacker, "COMMAND_ACK") and not heard(attacker, "MISSION_REQUEST")
    (count,) = heard(attacker, "MISSION_COUNT")[-1:]
    mission_id = count.opaque_id
    assert count.count == 5  # home + the 4 stored waypoints

    # 2. the companion with the key drives; the attacker moves to the ground-station port
    companion = processes.start(
        "companion",
        [
            sys.executable,
            "-m",
            "companion",
            "run",
            "--connect",
            f"udpout:127.0.0.1:{sitl.port('companion')}",
            "--config",
            str(config),
            "--engage",
        ],
    )
    companion.wait_output(r"engaged: armed and GUIDED, driving", 30)
    gcs = UdpPeer(f"udpout:127.0.0.1:{sitl.port('gcs')}")
    try:
        deadline = time.monotonic() + DRIVE_S
        while time.monotonic() < deadline and sitl.proc.poll() is None:
            attack(gcs, -2.0)  # disarm, HOLD, reverse
            time.sleep(0.05)
    finally:
        gcs.close()
    assert sitl.stop() == 0  # SIGTERM: the report is written on the way out
    assert PASSPHRASE not in companion.all_output()

    report = json.loads(report_path.read_text())
    why = processes.output() + "\n" + json.dumps(report, indent=1)
    assert report["final_mode"] == "GUIDED" and report["armed"], why
    assert report["distance_driven_m"] > 10.0, why
    assert report["mission_id"] == mission_id, why
    assert report["collisions"] == 0 and report["guided_timeouts"] == 0, why
    assert report["setpoints_accepted"] > 100, why
    stats = report["signing"]
    assert stats["rejected_unsigned"] > 300 and stats["signed_ok"] > 100, why
    assert stats["rejected_bad_signature"] == 0 and report["handler_errors"] == 0, why
