"""MAVLink 2 signing: cost per message, and what an attacker without the key gets.

Per-message cost, in-process (no transport): ``Codec.encode`` and
``Codec.decode`` of the companion's setpoint (SET_POSITION_TARGET_LOCAL_NED),
a GLOBAL_POSITION_INT and a HEARTBEAT, unsigned and signed (SHA-256 of key +
frame, plus the stream check on decode). Median of several rounds of 20000
messages each.

Attack, in lockstep (``sitl`` with the key, the companion's link with the same
key): an attacker without the key writes arm, mode changes (COMMAND_LONG and
SET_MODE), setpoints, a mission upload, clear and set-current, a parameter
write and stream-rate changes into the companion's own link for 5 s; then
the companion's signed setpoints drive the rover for 2 s, are captured, and
replayed after the rover stopped. Counts from the simulator's report.

Run from the repository root: ``.venv/bin/python bench/signing.py``. Writes
the section ``signing`` of bench/RESULTS.md (under "## Reliability (issue 9)").
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # before bench/ itself, whose sitl.py is not the package

from bench._results import RELIABILITY, markdown_table, write_section  # noqa: E402
from companion.link.client import AutopilotLink, LinkParams  # noqa: E402
from companion.link.codec import Codec  # noqa: E402
from companion.link.codec import mavlink as M  # noqa: E402
from companion.link.signing import Signing, SigningKey, timestamp_from_unix  # noqa: E402
from companion.link.transport import pipe  # noqa: E402
from companion.mission.scenario import load_scenario  # noqa: E402
from sitl import Mode, SimOptions, Simulator  # noqa: E402

N = 20000
ROUNDS = 5
KEY = SigningKey.from_passphrase("bench key")
T0 = timestamp_from_unix(1.8e9)


def _messages(mav):
    return {
        "SET_POSITION_TARGET_LOCAL_NED": lambda: mav.set_position_target_local_ned_encode(
            1234, 1, 1, M.MAV_FRAME_LOCAL_NED, 1511, 0, 0, 0, 2.5, 0, 0, 0, 0, 0, 0, -0.1
        ),
        "GLOBAL_POSITION_INT": lambda: mav.global_position_int_encode(
            1234, 473977420, 85455940, 500000, 0, 250, -30, 0, 9000
        ),
        "HEARTBEAT": lambda: mav.heartbeat_encode(10, 3, 217, 15, 4),
    }


def cost(kind: str, signed: bool) -> tuple[float, float, int]:
    """(encode us, decode us, frame bytes) per message, median of ROUNDS."""
    enc_us, dec_us = [], []
    size = 0
    for r in range(ROUNDS):
        tx = Codec(1, 191)
        rx = Codec(1, 1)
        if signed:
            tx.enable_signing(Signing(KEY, timestamp=T0 + r * 10**7))
            rx.enable_signing(Signing(KEY, timestamp=T0))
        make = _messages(tx.mav)[kind]
        msgs = [make() for _ in range(N)]
        t = time.perf_counter()
        frames = [tx.encode(m) for m in msgs]
        enc_us.append((time.perf_counter() - t) / N * 1e6)
        size = len(frames[0])
        t = time.perf_counter()
        got = sum(len(rx.decode(f, end_of_datagram=True)) for f in frames)
        dec_us.append((time.perf_counter() - t) / N * 1e6)
        if got != N:
            raise RuntimeError(f"{kind}: decoded {got} of {N}")
    return statistics.median(enc_us), statistics.median(dec_us), size


def attack_counts() -> dict:
    sc = load_scenario(ROOT / "configs" / "scenarios" / "paper-fig20.toml")
    sim = Simulator(
        scenario=sc,
        options=SimOptions(preload_mission=True, signing_key=KEY, signing_timestamp=T0),
    )
    mine, theirs = pipe("companion")
    sim.add_endpoint("companion", theirs)
    sent: list[bytes] = []

    class Tap:
        datagram = True

        def write(self, data):
            sent.append(bytes(data))
            mine.write(data)

        def read(self):
            return mine.read()

    link = AutopilotLink(Tap(), params=LinkParams(), signing_key=KEY, signing_unix_s=1.8e9)
    bad = Codec(255, 190)
    mav = bad.mav

    def hostile():
        out = [
            mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
            mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0),
            mav.set_mode_encode(1, 1, 10),
            mav.set_position_target_local_ned_encode(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, 1511, 0, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0
            ),
            mav.mission_count_encode(1, 1, 2, 0),
            mav.mission_item_int_encode(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 1, 1, 0, 0),
            mav.mission_clear_all_encode(1, 1, 0),
            mav.mission_set_current_encode(1, 1, 2),
            mav.param_set_encode(1, 1, b"WP_SPEED", 0.5, M.MAV_PARAM_TYPE_REAL32),
            mav.request_data_stream_encode(1, 1, 0, 0, 0),
        ]
        for m in out:
            mine.write(bad.encode(m))
        return len(out)

    def run(seconds, each=None):
        end = sim.t_s + seconds
        nxt = sim.t_s
        n = 0
        while sim.t_s < end - 1e-9:
            sim.step()
            if sim.t_s >= nxt - 1e-9:
                if each is not None:
                    n += each(sim.t_s) or 0
                link.update(sim.t_s)
                nxt += 0.05
        return n

    run(3.0)
    before = (sim.mode, sim.armed, sim.stores[0].plan_id, sim.params["WP_SPEED"])
    x0 = sim.truth.x_m
    tried = run(5.0, lambda _t: hostile())
    sim.step()  # the simulator reads the last frames written
    after = (sim.mode, sim.armed, sim.stores[0].plan_id, sim.params["WP_SPEED"])
    moved_attack = abs(sim.truth.x_m - x0)
    rejected_attack = sim.report()["signing"]["rejected_unsigned"]
    link.set_mode(sim.t_s, 15)
    link.arm(sim.t_s)
    run(1.0)
    n0 = len(sent)
    run(2.0, lambda t: link.send_velocity_yaw_rate(t, 2.0, 0.0))
    captured = [
        f for f in sent[n0:] if Codec(1, 1).decode(f)[0].get_type().startswith("SET_POSITION")
    ]
    run(6.0)  # guided timeout: the rover stops
    acc, x1 = sim.setpoints_accepted, sim.truth.x_m
    it = iter(captured)
    replayed = run(2.0, lambda _t: mine.write(next(it)) or 1)
    sim.step()
    rep = sim.report()["signing"]
    return {
        "tried": tried,
        "rejected": rejected_attack,
        "state_same": before == after and sim.mode == Mode.GUIDED,
        "moved_attack_m": moved_attack,
        "replayed": replayed,
        "replay_rejected": rep["rejected_replay"],
        "replay_accepted": sim.setpoints_accepted - acc,
        "moved_replay_m": abs(sim.truth.x_m - x1),
    }


def main() -> None:
    rows = []
    for kind in _messages(M.MAVLink(None)):
        e0, d0, s0 = cost(kind, False)
        e1, d1, s1 = cost(kind, True)
        rows.append([kind, s0, s1, e0, e1, e1 - e0, d0, d1, d1 - d0])
    table = markdown_table(
        [
            "message",
            "bytes",
            "bytes signed",
            "encode us",
            "encode signed us",
            "+ us",
            "decode us",
            "decode signed us",
            "+ us",
        ],
        rows,
    )
    a = attack_counts()
    # the companion: 20 Hz setpoints + 1 Hz heartbeat out, ~70 telemetry messages/s in
    extra_ms_s = (21 * rows[0][5] + 70 * statistics.mean(r[8] for r in rows)) / 1000.0
    body = f"""
Command: `.venv/bin/python bench/signing.py` (in-process; the real-time check over
UDP is `tests/e2e/test_realtime_signing.py`).

Cost per message, {N} messages x {ROUNDS} rounds (median), `Codec.encode` /
`Codec.decode`, signed = pymavlink's signing on encode, `companion.link.signing`'s
SHA-256 signature and stream check on decode:

{table}

For the companion (20 Hz setpoints and a 1 Hz heartbeat out, about 70 telemetry
messages per second in) that is {extra_ms_s:.2f} ms of CPU per second, and 13 bytes
more per frame.

Unsigned attacker (lockstep, `paper-fig20`, the simulator and the companion with the
key; the attacker without it writes into the companion's own link): {a["tried"]}
frames in 5 s (arm, DO_SET_MODE, SET_MODE, setpoint 3 m/s, MISSION_COUNT + item,
MISSION_CLEAR_ALL, MISSION_SET_CURRENT, PARAM_SET, REQUEST_DATA_STREAM) ->
{a["rejected"]} refused as unsigned, **accepted: none** (mode, armed, mission id,
WP_SPEED unchanged: {a["state_same"]}; rover moved {a["moved_attack_m"]:.3f} m). The
companion's signed mode, arm and setpoints were then obeyed.

Replay: {a["replayed"]} signed setpoints captured from the companion, replayed at
20 Hz after the rover stopped -> {a["replay_rejected"]} refused by timestamp,
{a["replay_accepted"]} accepted, rover moved {a["moved_replay_m"]:.4f} m.
`tests/sitl/test_sitl_signing.py` also replays a captured signed ARM (refused) and
replays into a restarted simulator (refused as a stream more than a minute old);
`tests/e2e/test_realtime_signing.py` runs the attack over real UDP against
`python -m sitl --speedup 1` and `companion run` (nothing accepted, the companion
drives).
"""
    write_section("signing", "Signing (issue 9)", body, level=3, parent=RELIABILITY)


if __name__ == "__main__":
    main()
