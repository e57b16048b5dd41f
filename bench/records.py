"""Flight records: tlog and decision-log size, recording overhead, replay speed.

Per scenario, ``RUNS`` lockstep runs (:func:`companion.simulate.run_simulation`,
as ``companion simulate`` runs them) without records and with ``--tlog`` and
``--decisions``, alternated. The simulation is deterministic per seed, so the two
runs do the same work apart from the recording: the overhead per control step is
the difference of their wall times divided by the control steps (median over the
pairs), and beside it the median control-step time with and without. Sizes are
per minute of simulated time, which is real time in the field (the simulator
publishes at the same rates). Then ``companion replay`` of the record with its
decision log: wall time, speed against the recorded duration, and the
differences (0 expected).

Run from the repository root: ``.venv/bin/python bench/records.py``.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._results import markdown_table, write_section  # noqa: E402
from companion.config import Config  # noqa: E402
from companion.link.record import RecordingTransport  # noqa: E402
from companion.mission.scenario import load_scenario  # noqa: E402
from companion.records.decisions import DecisionLog  # noqa: E402
from companion.records.replay import replay  # noqa: E402
from companion.simulate import run_simulation  # noqa: E402

SCENARIOS = ("paper-fig13", "paper-fig20")
RUNS = 3


_SPENT = [0.0]  # seconds spent recording (the timed methods below)


def _timed(fn):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            _SPENT[0] += time.perf_counter() - t0

    return wrapper


# what recording adds to a control step: framing and writing what is read and written,
# stamping the step, the decision-log line
RecordingTransport._log_read = _timed(RecordingTransport._log_read)
RecordingTransport._log_write = _timed(RecordingTransport._log_write)
DecisionLog.after_step = _timed(DecisionLog.after_step)


def _run(scenario, tlog=None, decisions=None):
    _SPENT[0] = 0.0
    t0 = time.perf_counter()
    res = run_simulation(scenario, Config(), tlog=tlog, decisions=decisions)
    return time.perf_counter() - t0, res.report, _SPENT[0]


def main() -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in SCENARIOS:
            sc = load_scenario(ROOT / "configs" / "scenarios" / f"{name}.toml")
            tlog, dec = Path(tmp) / f"{name}.tlog", Path(tmp) / f"{name}.jsonl"
            _run(sc)  # warm-up (imports, caches)
            per_step, by_wall, p50_off, p50_on = [], [], [], []
            for _ in range(RUNS):
                w_off, rep_off, _ = _run(sc)
                w_on, rep_on, spent = _run(sc, tlog, dec)
                steps = round(rep_on["simulated_s"] * Config().loop.rate_hz)
                per_step.append(spent / steps * 1e3)
                by_wall.append((w_on - w_off) / steps * 1e3)
                p50_off.append(rep_off["loop_ms_p50"])
                p50_on.append(rep_on["loop_ms_p50"])
            minutes = rep_on["simulated_s"] / 60.0
            t0 = time.perf_counter()
            rr = replay(tlog, decisions=dec).report
            replay_wall = time.perf_counter() - t0
            rows.append(
                [
                    name,
                    round(rep_on["simulated_s"], 1),
                    steps,
                    tlog.stat().st_size / 1024 / minutes,
                    dec.stat().st_size / 1024 / minutes,
                    statistics.median(p50_off),
                    statistics.median(p50_on),
                    statistics.median(per_step),
                    statistics.median(by_wall),
                    replay_wall,
                    rr["recorded_duration_s"] / replay_wall,
                    f"{rr['steps_differing']} of {rr['steps_compared']}",
                ]
            )
    table = markdown_table(
        [
            "scenario",
            "simulated s",
            "control steps",
            "tlog KiB / min",
            "decisions KiB / min",
            "step p50 ms, no records",
            "step p50 ms, records",
            "recording ms / step (timed)",
            "by wall difference",
            "replay wall s",
            "replay x real time",
            "setpoints differing",
        ],
        rows,
    )
    body = (
        f"{table}\n\nReproduce: `.venv/bin/python bench/records.py`. Lockstep runs "
        f"(hybrid, default config, scenario seed), {RUNS} pairs without and with `--tlog` and "
        "`--decisions`, alternated. Recording ms / step (timed): the time spent in the recording "
        "code (framing every datagram read and written and writing its records, the decision "
        "line) over the control steps, median of the runs; by wall difference: (wall with "
        "records - wall without) / control steps, median of the pairs (the runs are otherwise "
        "identical, deterministic per seed, so this is the same cost measured coarsely, "
        "with the machine's noise). Sizes per minute of simulated time (= real time "
        "in the field: the same telemetry rates). Replay: `companion replay FILE.tlog "
        "--decisions FILE.jsonl` in-process (reading both files, the companion stepped at "
        "every recorded instant, the comparison), against the recorded duration."
    )
    write_section("records", "Flight records (issue 10)", body)


if __name__ == "__main__":
    main()
