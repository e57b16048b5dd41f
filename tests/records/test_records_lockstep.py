"""Flight records in lockstep, and the record formats.

* ``companion simulate --tlog --decisions`` then ``companion replay``: 0 differences,
  with the decision log and from the tlog alone; the lockstep clock maps to the
  epoch from 2000-01-01T00:00:00Z; ``mavlogdump.py`` reads it.
* A replay with another config (the decision log's header edited) differs, and
  says where first.
* The formats: a datagram holding several frames is several records; garbage is
  not recorded; a torn last record or line is dropped; the replay transport yields
  frames at their time, one per chunk.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from companion.link.codec import Codec
from companion.link.record import (
    LOCKSTEP_EPOCH_US,
    RecordingTransport,
    ReplayTransport,
    TimeBase,
    TlogRecord,
    TlogWriter,
    read_tlog,
)
from companion.link.transport import pipe
from companion.records.decisions import DecisionLogError, read_decisions
from companion.records.replay import infer_instants_us

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "configs" / "scenarios" / "paper-fig13.toml"
MAVLOGDUMP = Path(sys.executable).with_name("mavlogdump.py")


def _companion(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "companion", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=REPO,
    )


@pytest.fixture(scope="module")
def lockstep_record(tmp_path_factory):
    d = tmp_path_factory.mktemp("lockstep")
    tlog, decisions = d / "sim.tlog", d / "sim.jsonl"
    r = _companion(
        "simulate", str(SCENARIO), "--time-limit-s", "12",
        "--tlog", str(tlog), "--decisions", str(decisions),
    )  # fmt: skip
    assert r.returncode in (0, 1), r.stderr  # 12 s: the goal is not reached (exit 1)
    assert f"tlog: {tlog}" in r.stdout
    return tlog, decisions


def test_lockstep_replay_reports_no_difference(lockstep_record, tmp_path):
    tlog, decisions = lockstep_record
    report, plot = tmp_path / "r.json", tmp_path / "r.png"
    r = _companion(
        "replay", str(tlog), "--decisions", str(decisions),
        "--report", str(report), "--plot", str(plot),
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(report.read_text())
    steps = read_decisions(decisions).steps
    assert rep["steps"] == len(steps) == 240  # 12 s at 20 Hz
    assert rep["steps_compared"] > 100
    assert rep["steps_differing"] == 0 and rep["decision_steps_differing"] == 0
    assert rep["replans"] >= 1  # the obstacles were found again
    assert "0 differing" in r.stdout and "decisions: 0 steps differing" in r.stdout
    assert plot.stat().st_size > 10_000

    # the tlog alone: the lockstep clock is recognised, the config is the default one
    # but paper-fig13's vehicle is the default's: the same setpoints
    r = _companion("replay", str(tlog), "--report", str(report))
    rep2 = json.loads(report.read_text())
    assert rep2["step_instants"] == "inferred from the tlog"
    assert rep2["steps_differing"] == 0, rep2["first_difference"]
    assert rep2["steps_compared"] == rep["steps_compared"]


def test_lockstep_tlog_is_on_the_simulated_clock_and_mavlogdump_reads_it(lockstep_record):
    tlog, decisions = lockstep_record
    recs = read_tlog(tlog)
    steps = read_decisions(decisions).steps
    step_us = {s["t_us"] for s in steps}
    assert {r.t_us for r in recs} <= step_us  # every frame at a control step's instant
    assert steps[0]["t_us"] == LOCKSTEP_EPOCH_US + 50_000  # the first step, t = 0.05 s
    ours = [r for r in recs if r.source[1] == 191]
    assert ours and len(ours) < len(recs)
    if MAVLOGDUMP.exists():
        out = subprocess.run(
            [sys.executable, str(MAVLOGDUMP), "--types", "SET_POSITION_TARGET_LOCAL_NED", str(tlog)],
            capture_output=True, text=True, timeout=120, check=True,
        ).stdout  # fmt: skip
        lines = [ln for ln in out.splitlines() if "SET_POSITION_TARGET_LOCAL_NED" in ln]
        assert lines and all(ln.startswith("2000-01-01 00:00:") for ln in lines)
        assert len(lines) == sum(1 for r in ours if r.frame[7] == 84)  # msgid 84, v2 header


def test_replay_with_another_config_differs(lockstep_record, tmp_path):
    tlog, decisions = lockstep_record
    lines = decisions.read_text().splitlines()
    head = json.loads(lines[0])
    head["config"]["vehicle"]["max_speed_m_s"] = 6.0  # the record drove at up to 10 m/s
    edited = tmp_path / "edited.jsonl"
    edited.write_text("\n".join([json.dumps(head), *lines[1:]]) + "\n")
    report = tmp_path / "r.json"
    r = _companion("replay", str(tlog), "--decisions", str(edited), "--report", str(report))
    assert r.returncode == 1, r.stdout + r.stderr
    rep = json.loads(report.read_text())
    assert rep["steps_differing"] > 10
    first = rep["first_difference"]
    assert first["replayed"][0][0] <= 6.0 + 1e-6 < first["recorded"][0][0]
    assert "first difference at t=" in r.stdout


def test_decision_log_schema_and_errors(lockstep_record, tmp_path):
    _, decisions = lockstep_record
    lines = decisions.read_text().splitlines()
    step = json.loads(lines[-1])
    assert step["kind"] == "step" and step["schema_version"] == 1
    assert set(step) >= {"t_s", "estimate", "obstacles", "backend", "speed_m_s", "stop_reason"}
    assert step["estimate"]["initialized"] and step["obstacles"]
    # each track as the map reports it, its turn rate included (0 for these posts)
    assert set(step["obstacles"][0]) == {
        "id", "x_m", "y_m", "radius_m", "vx_m_s", "vy_m_s", "moving", "center_sigma_m",
        "turn_rate_rad_s",
    }  # fmt: skip
    assert all(o["turn_rate_rad_s"] == 0.0 for o in step["obstacles"])
    torn = tmp_path / "torn.jsonl"
    torn.write_text("\n".join(lines[:5]) + "\n" + lines[5][:20])
    assert len(read_decisions(torn).steps) == 4  # the torn last line is ignored
    bad = tmp_path / "bad.jsonl"
    bad.write_text(lines[0].replace('"schema_version":1', '"schema_version":9') + "\n")
    with pytest.raises(DecisionLogError, match="schema_version 9"):
        read_decisions(bad)
    r = _companion("replay", str(decisions), "--decisions", str(decisions))
    assert r.returncode == 2 and "no MAVLink records" in r.stderr


def _frames(n: int) -> list[bytes]:
    c = Codec(1, 1)
    return [c.encode(c.mav.heartbeat_encode(10, 3, 0, 0, 4)) for _ in range(n)]


def test_recording_transport_splits_datagrams_and_drops_garbage(tmp_path):
    a, b = pipe()
    path = tmp_path / "x.tlog"
    writer = TlogWriter(path)
    rec = RecordingTransport(a, writer, TimeBase(1_700_000_000_000_000, 10.0))
    f1, f2, f3 = _frames(3)
    b.write(f1 + f2)  # two frames in one datagram
    b.write(b"\x00\x01junk" + f3[:5])  # garbage and a truncated frame
    rec.now_s = 10.25
    assert len(rec.read()) == 2  # what the link gets is unchanged
    out = Codec(1, 191)
    msg = out.encode(out.mav.heartbeat_encode(18, 8, 0, 0, 4))
    rec.now_s = 10.5
    rec.write(msg)
    assert b.read() == [msg]
    writer.close()
    recs = read_tlog(path)
    assert [r.frame for r in recs] == [f1, f2, msg]
    assert [r.t_us for r in recs] == [1_700_000_000_250_000] * 2 + [1_700_000_000_500_000]
    assert [r.source for r in recs] == [(1, 1), (1, 1), (1, 191)]
    # a log cut inside a record (a killed process): the whole records before it
    path.write_bytes(path.read_bytes()[:-3])
    assert [r.frame for r in read_tlog(path)] == [f1, f2]


def test_replay_transport_yields_frames_at_their_time():
    f = _frames(3)
    t = ReplayTransport([TlogRecord(200, f[1]), TlogRecord(100, f[0]), TlogRecord(200, f[2])])
    t.now_us = 99
    assert t.read() == []
    t.now_us = 100
    assert t.read() == [f[0]]
    t.now_us = 250
    assert t.read() == [f[1], f[2]]  # file order kept at equal times
    assert t.read() == [] and t.remaining == 0
    t.write(b"x")
    assert t.written == [(250, b"x")]


def test_inferred_instants_fill_silent_steps():
    recs = [TlogRecord(u, b"") for u in (1000, 1000, 51000, 251000)]
    assert infer_instants_us(recs, 50000, ours=True) == [
        1000,
        51000,
        101000,
        151000,
        201000,
        251000,
    ]
    assert infer_instants_us(recs[:2], 50000, ours=False) == [1000]
    assert infer_instants_us(recs[:3], 50000, ours=False) == [1000, 51000]


def test_a_failing_record_hook_changes_no_decision():
    from companion.config import Config
    from companion.mission.scenario import load_scenario
    from companion.simulate import run_simulation

    class Broken:
        def before_step(self, now_s):
            raise OSError("disk full")

        def after_step(self, app, now_s, decision):
            raise OSError("disk full")

    sc = load_scenario(SCENARIO)
    plain = run_simulation(sc, Config(), time_limit_s=6.0).report
    broken = run_simulation(
        sc, Config(), time_limit_s=6.0, inject=lambda app: app.hooks.append(Broken())
    ).report
    assert broken["faults"] == {"record": 2 * 120}  # both hooks of every step, counted apart
    assert plain["faults"] == {}
    for key in ("path_length_m", "replans", "min_clearance_m", "truth"):
        assert broken[key] == plain[key], key
