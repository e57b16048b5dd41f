"""`companion sweep`: option parsing, Wilson intervals, statistics, and real sweeps.

The sweeps run the shipped paper-fig8 (no obstacle) and hairpin (one static obstacle)
scenarios through the command line in a subprocess and compare every row with
``run_simulation`` run here in-process on the same inputs: the simulation is
deterministic per seed, so only the wall-clock fields may differ.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from companion.config import Config
from companion.mission.scenario import load_scenario
from companion.plan.params import PlannerParams
from companion.runs import sweep
from companion.settings import SettingsError
from companion.simulate import run_simulation

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "configs" / "scenarios"
FIG8 = SCENARIOS / "paper-fig8.toml"
HAIRPIN = SCENARIOS / "hairpin.toml"


def _cli(*argv, env_extra: dict | None = None, timeout_s: float = 120.0):
    env = dict(os.environ, PYTHONPATH=str(ROOT), **(env_extra or {}))
    return subprocess.run(
        [sys.executable, "-m", "companion", "sweep", *map(str, argv)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=timeout_s,
    )


def _read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


# ---------------------------------------------------------------------------- parsing


def test_seeds_take_ranges_and_lists():
    assert sweep.parse_seeds("0-9") == tuple(range(10))
    assert sweep.parse_seeds("1,3,5") == (1, 3, 5)
    assert sweep.parse_seeds("0-2,10") == (0, 1, 2, 10)
    assert sweep.parse_seeds("7") == (7,)


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("a", "expected integers"),
        ("-1", "expected integers"),  # no negative seeds (the simulator's seed is >= 0)
        ("5-2", "reversed"),
        ("1,2,1", "seed 1 is given twice"),
        ("0-3,2", "seed 2 is given twice"),
        ("", "expected integers"),
    ],
)
def test_bad_seeds_are_refused_naming_the_option(text, reason):
    with pytest.raises(sweep.SweepError) as err:
        sweep.parse_seeds(text)
    assert str(err.value).startswith("--seeds:") and reason in str(err.value)


def test_modes_are_checked():
    assert sweep.parse_modes("hybrid,static,none") == ("hybrid", "static", "none")
    with pytest.raises(sweep.SweepError, match="--avoidance: 'fast' is not one of"):
        sweep.parse_modes("hybrid,fast")
    with pytest.raises(sweep.SweepError, match="given twice"):
        sweep.parse_modes("none,none")


def test_set_values_are_typed_and_swept_as_a_cartesian_product():
    sets = sweep.parse_sets(
        ["planner.gate_spacing_m=0.8,1.2", "planner.weight_length=2", "loop.rate_hz=10,20"]
    )
    assert sets == [
        ("planner.gate_spacing_m", [0.8, 1.2]),
        ("planner.weight_length", [2]),
        ("loop.rate_hz", [10, 20]),
    ]
    combos = sweep.override_configs(sets)
    assert len(combos) == 4  # 2 x 1 x 2
    overrides = [o for o, _ in combos]
    assert overrides[0] == (
        ("planner.gate_spacing_m", 0.8),
        ("planner.weight_length", 2),
        ("loop.rate_hz", 10),
    )
    assert overrides[3][0] == ("planner.gate_spacing_m", 1.2) and overrides[3][2][1] == 20
    config = combos[1][1]  # 0.8, 2, 20
    assert config.planner.gate_spacing_m == 0.8
    assert config.planner.weight_length == 2.0 and isinstance(config.planner.weight_length, float)
    assert config.loop.rate_hz == 20.0
    # everything not set keeps its default
    assert config.planner.weight_clearance == PlannerParams().weight_clearance
    assert sweep.format_overrides(overrides[0]) == (
        "planner.gate_spacing_m=0.8 planner.weight_length=2 loop.rate_hz=10"
    )


def test_set_splits_values_only_outside_brackets_and_quotes():
    assert sweep.parse_sets(["a.b=[1, 2],[3, 4]", 'a.c="x,y",z']) == [
        ("a.b", [[1, 2], [3, 4]]),
        ("a.c", ["x,y", "z"]),
    ]


def test_no_set_gives_the_base_config(tmp_path):
    assert sweep.override_configs([]) == [((), Config())]
    base = tmp_path / "c.toml"
    base.write_text("[planner]\ngate_spacing_m = 2.0\nweight_length = 3\n")
    ((_, config),) = sweep.override_configs(sweep.parse_sets(["planner.weight_length=5"]), base)
    assert config.planner.gate_spacing_m == 2.0  # from the file
    assert config.planner.weight_length == 5.0  # the override on top


@pytest.mark.parametrize(
    ("items", "field", "reason"),
    [
        (["planner.gate_spacing_m=0"], "planner.gate_spacing_m", "must be > 0"),
        (["planner.gate_spacing_m=1.0,-2"], "planner.gate_spacing_m", "must be > 0"),
        (["planner.gate_spacing_m=fast"], "planner.gate_spacing_m", "must be a number"),
        (["planner.no_such_field=1"], "planner.no_such_field", "unknown field"),
        (["nosection.x=1"], "nosection", "unknown field"),
        (["loop.rate_hz=1000"], "loop.rate_hz", "must be <= 100"),
        (["vehicle.width_m=3"], "vehicle.width_m", "scenario's [vehicle]"),
    ],
)
def test_bad_set_is_refused_naming_the_field(items, field, reason):
    with pytest.raises(SettingsError) as err:
        sweep.override_configs(sweep.parse_sets(items))
    assert err.value.field == field
    assert reason in str(err.value) and field in str(err.value)


@pytest.mark.parametrize(
    ("items", "reason"),
    [
        (["planner.gate_spacing_m"], "expected section.field=value"),
        (["gate_spacing_m=1"], "expected section.field=value"),
        (["planner.gate_spacing_m=1,"], "empty value"),
        (["planner.gate_spacing_m=1", "planner.gate_spacing_m=2"], "given twice"),
    ],
)
def test_malformed_set_is_refused(items, reason):
    with pytest.raises(sweep.SweepError, match=reason):
        sweep.parse_sets(items)


def test_tasks_use_the_scenario_seed_unless_seeds_are_given():
    hairpin = load_scenario(HAIRPIN)
    combos = sweep.override_configs(sweep.parse_sets(["planner.gate_spacing_m=0.8,1.2"]))
    own = sweep.make_tasks([("h.toml", hairpin)], seeds=None, modes=["none"], combos=combos)
    assert [t.seed for t in own] == [hairpin.seed, hairpin.seed] == [3, 3]
    tasks = sweep.make_tasks(
        [("h.toml", hairpin)], seeds=[0, 1], modes=["hybrid", "none"], combos=combos
    )
    # order: scenario, seed, parameter set, mode -> 2 seeds x 2 sets x 2 modes
    assert [(t.seed, t.config.planner.gate_spacing_m, t.mode) for t in tasks] == [
        (0, 0.8, "hybrid"),
        (0, 0.8, "none"),
        (0, 1.2, "hybrid"),
        (0, 1.2, "none"),
        (1, 0.8, "hybrid"),
        (1, 0.8, "none"),
        (1, 1.2, "hybrid"),
        (1, 1.2, "none"),
    ]
    assert [t.index for t in tasks] == list(range(8))


# ---------------------------------------------------------------------------- statistics


def test_wilson_interval_closed_form():
    # k = 0, n = 10, z = 1.96: centre = half = (z^2 / 2n) / (1 + z^2 / n), so the upper
    # bound is z^2 / (n + z^2) = 3.8416 / 13.8416 = 0.277540
    lo, hi = sweep.wilson_interval(0, 10, z=1.96)
    assert lo == 0.0
    assert hi == pytest.approx(3.8416 / 13.8416, abs=1e-12)
    assert hi == pytest.approx(0.277540, abs=1e-6)
    # k = 5, n = 10: centre (0.5 + 0.19208) / 1.38416 = 0.5; half
    # 1.96 / 1.38416 * sqrt(0.25 / 10 + 3.8416 / 400) = 1.416021 * 0.186022 = 0.263410
    lo, hi = sweep.wilson_interval(5, 10, z=1.96)
    assert (lo, hi) == pytest.approx((0.236590, 0.763410), abs=1e-6)
    # k = n mirrors k = 0: lower bound n / (n + z^2) = 10 / 13.8416
    assert sweep.wilson_interval(10, 10, z=1.96) == pytest.approx((10 / 13.8416, 1.0), abs=1e-12)
    # the default z is the exact 97.5% normal quantile 1.959964 (1.96 rounded)
    assert sweep.wilson_interval(0, 10)[1] == pytest.approx(
        1.959963984540054**2 / (10 + 1.959963984540054**2), abs=1e-12
    )
    assert sweep.wilson_interval(0, 0) == (0.0, 1.0)  # no runs, nothing known
    with pytest.raises(ValueError):
        sweep.wilson_interval(3, 2)


def _row(mode, *, goal=True, t=None, collisions=0, clearance=None, error=None, overrides=""):
    return {
        "scenario": "s",
        "scenario_file": "s.toml",
        "seed": 0,
        "mode": mode,
        "overrides": overrides,
        "reached_goal": goal,
        "goal_time_s": t,
        "collisions": collisions,
        "min_clearance_m": clearance,
        "error": error,
    }


def test_summary_rates_and_spreads_per_mode():
    rows = [
        _row("hybrid", t=10.0, clearance=1.0),
        _row("hybrid", t=20.0, clearance=2.0),
        _row("hybrid", t=30.0, clearance=4.0),
        _row("hybrid", goal=False, collisions=2, clearance=-0.1),
        _row("hybrid", error="timeout: killed after 1 s"),
        _row("none", t=12.0),
    ]
    hybrid, none = sweep.summarize(rows)
    assert (hybrid["mode"], hybrid["runs"], hybrid["errors"]) == ("hybrid", 4, 1)
    assert hybrid["collision_runs"] == 1 and hybrid["collision_rate"] == 0.25  # 1 of 4
    assert hybrid["goal_runs"] == 3 and hybrid["goal_rate"] == 0.75  # 3 of 4
    assert hybrid["goal_rate_ci95"] == pytest.approx(sweep.wilson_interval(3, 4), abs=1e-6)
    assert hybrid["goal_time_s_p50"] == 20.0  # median of 10, 20, 30
    assert hybrid["goal_time_s_p95"] == pytest.approx(29.0)  # 20 + 0.9 * (30 - 20)
    assert hybrid["min_clearance_m_p50"] == 1.5  # median of -0.1, 1, 2, 4
    assert none["runs"] == 1 and none["min_clearance_m_p50"] is None  # no obstacle
    table = sweep.format_table([hybrid, none])
    assert "1/4 0.25 [" in table and "3/4 0.75 [" in table
    assert table.splitlines()[0].split()[:4] == ["mode", "runs", "errors", "collision"]


def test_flatten_and_csv_cells():
    flat = sweep.flatten_report(
        {"a": 1, "t": {"x": 2.5, "s": {"y": None}}, "l": [{"k": 1}], "e": {}, "b": True}
    )
    assert flat == {"a": 1, "t.x": 2.5, "t.s.y": None, "l": '[{"k": 1}]', "b": True}
    assert [sweep.csv_cell(v) for v in (None, True, 0.1, 3, "x")] == ["", "true", "0.1", "3", "x"]
    assert float(sweep.csv_cell(1 / 3)) == 1 / 3  # floats round-trip


# ---------------------------------------------------------------------------- real sweeps


def _expected_row(path: Path, seed: int, mode: str, config: Config) -> dict:
    report = run_simulation(load_scenario(path), config, avoidance=mode, seed=seed).report
    return sweep.flatten_report(report)


def test_cli_sweep_rows_equal_in_process_runs(tmp_path):
    out = tmp_path / "res" / "results.csv"
    proc = _cli(
        FIG8,
        HAIRPIN,
        "--seeds",
        "0-1",
        "--avoidance",
        "hybrid,none",
        "--set",
        "planner.weight_length=3",
        "--workers",
        "2",
        "--out",
        out,
    )
    assert proc.returncode == 0, proc.stderr
    assert "8/8" in proc.stderr  # the progress bar reached the end
    rows = _read_csv(out)
    # 2 scenarios x 2 seeds x 1 parameter set x 2 modes, in that order
    assert [(r["scenario"], r["seed"], r["mode"]) for r in rows] == [
        (name, str(seed), mode)
        for name in ("paper-fig8", "hairpin")
        for seed in (0, 1)
        for mode in ("hybrid", "none")
    ]
    config = Config(planner=PlannerParams(weight_length=3.0))
    reports = {}
    for row in rows:
        path = FIG8 if row["scenario"] == "paper-fig8" else HAIRPIN
        seed, mode = int(row["seed"]), row["mode"]
        expected = _expected_row(path, seed, mode, config)
        reports[(row["scenario"], seed, mode)] = expected
        assert row["error"] == "" and float(row["wall_time_s"]) > 0
        assert row["overrides"] == "planner.weight_length=3"
        assert row["set.planner.weight_length"] == "3"
        assert row["truth.seed"] == str(seed)  # the seed replaced the scenario's
        assert row["avoidance"] == mode
        for key, value in expected.items():
            if key not in sweep.WALL_CLOCK_FIELDS:
                assert row[key] == sweep.csv_cell(value), key
        assert float(row["path_length_m"]) == expected["path_length_m"]
        assert (row["reached_goal"] == "true") is expected["reached_goal"]
    # the override reached the runs: with the default weights hairpin is driven differently
    default = _expected_row(HAIRPIN, 0, "hybrid", Config())
    assert default["path_length_m"] != reports[("hairpin", 0, "hybrid")]["path_length_m"]

    doc = json.loads((tmp_path / "res" / "results.summary.json").read_text())
    assert doc["runs_planned"] == 8 and doc["runs_finished"] == 8 and not doc["interrupted"]
    assert doc["seeds"] == [0, 1] and doc["modes"] == ["hybrid", "none"]
    groups = {g["mode"]: g for g in doc["groups"]}
    for mode in ("hybrid", "none"):
        mine = [r for k, r in reports.items() if k[2] == mode]
        g = groups[mode]
        assert g["runs"] == 4 and g["errors"] == 0
        assert g["goal_runs"] == sum(r["reached_goal"] for r in mine)
        assert g["collision_runs"] == sum(r["collisions"] > 0 for r in mine)
        # hairpin's obstacle is the only one: the median of its two clearances
        clear = sorted(r["min_clearance_m"] for r in mine if r["min_clearance_m"] is not None)
        assert len(clear) == 2
        assert g["min_clearance_m_p50"] == pytest.approx((clear[0] + clear[1]) / 2, abs=1e-6)
        assert g["goal_rate_ci95"] == pytest.approx(
            list(sweep.wilson_interval(g["goal_runs"], 4)), abs=1e-6
        )
    table = proc.stdout.splitlines()
    assert table[0].startswith("mode") and "collision rate [95% CI]" in table[0]
    assert table[1].split()[:4] == ["hybrid", "planner.weight_length=3", "4", "0"]
    assert table[2].split()[:4] == ["none", "planner.weight_length=3", "4", "0"]


def _workers_with_env(token: str, sweep_pid: int) -> dict[int, float]:
    """Age in s of each live sweep worker: a process whose environment holds ``token``
    and whose parent is not the sweep itself (the forkserver's children). Linux /proc."""
    ages = {}
    uptime_s = float(Path("/proc/uptime").read_text().split()[0])
    for environ in Path("/proc").glob("[0-9]*/environ"):
        pid = int(environ.parent.name)
        try:
            if pid == sweep_pid or token.encode() not in environ.read_bytes():
                continue
            stat = (environ.parent / "stat").read_text()
        except OSError:  # gone, or not ours
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, ...
        if int(fields[1]) == sweep_pid:
            continue  # the forkserver or the resource tracker
        ages[pid] = uptime_s - int(fields[19]) / os.sysconf("SC_CLK_TCK")  # starttime
    return ages


def test_crash_timeout_and_dead_worker_are_rows(tmp_path):
    out = tmp_path / "f.csv"
    token = f"sweep-test-{uuid.uuid4().hex}"
    env = dict(
        os.environ,
        PYTHONPATH=str(ROOT),
        SWEEP_TEST_TOKEN=token,
        **{sweep.FAULT_ENV: "raise:hairpin:0,hang:hairpin:1,exit:hairpin:2"},
    )
    argv = [sys.executable, "-m", "companion", "sweep", HAIRPIN, "--seeds", "0-3"]
    argv += ["--workers", "2", "--timeout-s", "8", "--no-progress", "--out", out]
    proc = subprocess.Popen(
        [str(a) for a in argv], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    ages_after_timeout = None
    try:
        for line in proc.stderr:
            if b"timeout: killed" in line:
                ages_after_timeout = _workers_with_env(token, proc.pid)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 1, stderr  # some runs failed, the sweep did not
    # The hung worker is gone once its timeout row is out: any worker still alive then
    # started after it (younger than the 8 s limit), and none is left at the end.
    assert ages_after_timeout is not None
    assert all(age < 8.0 for age in ages_after_timeout.values()), ages_after_timeout
    assert _workers_with_env(token, proc.pid) == {}
    stdout = stdout.decode()
    rows = {int(r["seed"]): r for r in _read_csv(out)}
    assert sorted(rows) == [0, 1, 2, 3]
    assert rows[0]["error"].startswith("RuntimeError: injected fault: the control step raised")
    assert rows[0]["reached_goal"] == ""  # no report for a crashed run
    assert rows[1]["error"] == "timeout: killed after 8 s"
    assert float(rows[1]["wall_time_s"]) >= 8.0
    assert rows[2]["error"] == "worker died (exit code 3)"
    assert rows[3]["error"] == "" and rows[3]["reached_goal"] == "true"
    doc = json.loads((tmp_path / "f.summary.json").read_text())
    assert (doc["runs_finished"], doc["runs_failed"], doc["runs_timed_out"]) == (1, 3, 1)
    (group,) = doc["groups"]
    assert (group["runs"], group["errors"]) == (1, 3)
    crashed = next(f for f in doc["failed_runs"] if f["seed"] == 0)
    assert "failing_step" in crashed["traceback"]
    assert "failed: hairpin seed 1 hybrid: timeout" in stdout


@pytest.mark.parametrize("inherited", [signal.SIG_DFL, signal.SIG_IGN], ids=["default", "ignored"])
def test_ctrl_c_writes_the_finished_rows_and_exits_non_zero(tmp_path, inherited):
    # "ignored": how a shell without job control starts a background job (make test &);
    # Python then installs no KeyboardInterrupt, so the sweep must set its own handler
    out = tmp_path / "i.csv"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    argv = [sys.executable, "-m", "companion", "sweep", FIG8, HAIRPIN, "--seeds", "0-3"]
    argv += ["--avoidance", "hybrid,none", "--workers", "1", "--no-progress", "--out", out]
    proc = subprocess.Popen(
        [str(a) for a in argv],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, inherited),
    )
    try:
        for line in proc.stderr:
            if line.startswith(b"sweep: 1/16 "):  # the first run finished
                proc.send_signal(signal.SIGINT)
                break
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    rows = _read_csv(out)
    assert 1 <= len(rows) < 16
    assert all(r["error"] == "" and r["reached_goal"] == "true" for r in rows)
    assert rows[0]["scenario"] == "paper-fig8" and rows[0]["seed"] == "0"
    doc = json.loads((tmp_path / "i.summary.json").read_text())
    assert doc["interrupted"] is True and doc["runs_planned"] == 16
    assert doc["runs_finished"] == len(rows)
    assert b"interrupted" in stderr
    assert b"Traceback" not in stderr, stderr.decode()


def test_cli_refuses_bad_input_with_exit_code_2(tmp_path):
    proc = _cli(HAIRPIN, "--set", "planner.gate_spacing_m=0", "--out", tmp_path / "x.csv")
    assert proc.returncode == 2
    assert "planner.gate_spacing_m: must be > 0" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "x.csv").exists()
    proc = _cli(tmp_path / "missing.toml", "--out", tmp_path / "x.csv")
    assert proc.returncode == 2 and "no such file" in proc.stderr


# ---------------------------------------------------------------------------- ray


def test_ray_gives_the_same_rows_as_the_local_pool():
    ray = pytest.importorskip(
        "ray", reason="ray is not installed (pip install '.[cluster]'); --ray is untested here"
    )
    hairpin, fig8 = load_scenario(HAIRPIN), load_scenario(FIG8)
    combos = sweep.override_configs([])
    tasks = sweep.make_tasks(
        [(str(HAIRPIN), hairpin), (str(FIG8), fig8)],
        seeds=[0, 1],
        modes=["hybrid"],
        combos=combos,
    )
    ray.init(
        num_cpus=2,
        runtime_env=sweep.ray_runtime_env(),  # ships this checkout, as `--ray` does
        include_dashboard=False,
        logging_level="WARNING",
    )
    try:
        on_ray = sweep.run_tasks(tasks, ray_address="auto")  # the session above is used
    finally:
        ray.shutdown()
    local = sweep.run_tasks(tasks, workers=2)

    def strip(row):
        return {k: v for k, v in row.items() if k not in sweep.WALL_CLOCK_FIELDS}

    assert [r["error"] for r in on_ray] == [None] * 4
    assert [strip(r) for r in on_ray] == [strip(r) for r in local]
    assert [(r["scenario"], r["seed"]) for r in on_ray] == [
        ("hairpin", 0),
        ("hairpin", 1),
        ("paper-fig8", 0),
        ("paper-fig8", 1),
    ]
