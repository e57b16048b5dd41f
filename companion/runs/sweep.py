"""``companion sweep``: many lockstep simulations at once, one row per run.

Every scenario x seed x parameter combination x avoidance mode goes through
:func:`companion.simulate.run_simulation`, exactly as ``companion simulate`` would run
it (the scenario's vehicle, ``physics_dt_s`` 0.01 s, the scenario's time limit), and
gives one row: the report flattened (nested tables as dotted keys: ``truth.seed``,
``limits.max_speed_m_s``; lists as JSON in one cell: ``moving_obstacles``) plus
``scenario``, ``scenario_file``, ``seed``, ``mode``, ``overrides`` (and one ``set.KEY``
column per overridden field), ``wall_time_s`` and ``error`` (empty when the run
finished). The simulation is deterministic per seed, so two sweeps of the same tasks
give the same rows apart from :data:`WALL_CLOCK_FIELDS`.

Execution: each run in its own process (``multiprocessing``, ``forkserver`` start
method with the simulation preloaded, so a run starts in milliseconds), at most
``workers`` at a time; a run that raises is a row with its error, a run that exceeds
``timeout_s`` is killed (SIGKILL) and is a row with ``error = "timeout: ..."``, a
worker that dies is a row naming its exit code. Or, with ``ray_address``, the same
tasks as Ray tasks on a cluster (``pip install .[cluster]``), one CPU each,
cancelled with ``force=True`` on timeout. Ctrl-C (or SIGTERM) stops the sweep: the
runs in flight are killed and the finished rows are kept
(:class:`SweepInterrupted`).

Statistics (:func:`summarize`): per avoidance mode and parameter combination, the
share of finished runs with a collision and of runs that reached the goal, each with
its Wilson score interval (:func:`wilson_interval`), the median and 95th percentile of
the goal time (over runs that reached it) and the median of the least clearance (over
runs that met an obstacle). Runs with an error count in ``errors``, not in the rates.

Test hook: the environment variable ``COMPANION_SWEEP_FAULT`` (comma-separated
``KIND:SCENARIO_NAME:SEED``, KIND ``raise``, ``hang`` or ``exit``) makes the matching
runs fail on purpose: ``raise`` makes the companion's control step raise after 1 s
of simulated time, ``hang`` never returns, ``exit`` kills the worker process.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import copy
import csv
import dataclasses
import itertools
import json
import logging
import math
import multiprocessing
import multiprocessing.connection
import multiprocessing.forkserver
import os
import signal
import statistics
import sys
import threading
import time
import tomllib
import traceback
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from companion.settings import SettingsError

__all__ = [
    "MODES",
    "WALL_CLOCK_FIELDS",
    "Override",
    "RunTask",
    "SweepError",
    "SweepInterrupted",
    "parse_seeds",
    "parse_modes",
    "parse_sets",
    "override_configs",
    "scenario_files",
    "make_tasks",
    "execute_task",
    "run_tasks",
    "flatten_report",
    "csv_cell",
    "write_csv",
    "wilson_interval",
    "summarize",
    "format_table",
    "add_arguments",
    "run_command",
]

#: Avoidance modes, as ``companion simulate --avoidance`` takes them.
MODES = ("hybrid", "static", "none")
#: Row fields that depend on the machine (wall-clock times); all others are
#: reproducible for the same task.
WALL_CLOCK_FIELDS = ("wall_time_s", "loop_ms_p50", "loop_ms_p99")
FAULT_ENV = "COMPANION_SWEEP_FAULT"
FAULT_KINDS = ("raise", "hang", "exit")
#: Two-sided 95% normal quantile, Phi^-1(0.975).
Z_95 = 1.959963984540054

#: One parameter combination: ``(("planner.gate_spacing_m", 0.8), ...)``.
Override = tuple[tuple[str, Any], ...]


class SweepError(ValueError):
    """A sweep that cannot be started; the message names the option or field."""


class SweepInterrupted(Exception):
    """Ctrl-C or SIGTERM during a sweep; ``rows`` holds the runs that had finished."""

    def __init__(self, rows: list[dict]):
        super().__init__(f"interrupted after {len(rows)} finished runs")
        self.rows = rows


# ---------------------------------------------------------------------------- parsing


def parse_seeds(text: str) -> tuple[int, ...]:
    """Seeds from ``0-9`` (inclusive), ``1,3,5`` or a mix (``0-4,10``).

    Raises
    ------
    SweepError
        Naming ``--seeds``: not an integer, negative, a reversed range or a seed given
        twice.
    """
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo_text, dash, hi_text = part.partition("-")
        try:
            lo = int(lo_text)
            hi = int(hi_text) if dash else lo
        except ValueError:
            raise SweepError(
                f"--seeds: expected integers >= 0 or ranges A-B (0-9, 1,3,5), got {part!r}"
            ) from None
        if hi < lo:
            raise SweepError(f"--seeds: range {part!r} is reversed (write {hi}-{lo})")
        for s in range(lo, hi + 1):
            if s in out:
                raise SweepError(f"--seeds: seed {s} is given twice")
            out.append(s)
    return tuple(out)


def parse_modes(text: str) -> tuple[str, ...]:
    """Avoidance modes from ``hybrid,static,none`` (any subset, in the order given)."""
    out: list[str] = []
    for m in (x.strip() for x in text.split(",")):
        if m not in MODES:
            raise SweepError(f"--avoidance: {m!r} is not one of {', '.join(MODES)}")
        if m in out:
            raise SweepError(f"--avoidance: {m!r} is given twice")
        out.append(m)
    return tuple(out)


def _split_top_level(text: str) -> list[str]:
    """Split on commas outside brackets, braces and quotes (``[1,2],[3,4]`` is two)."""
    parts: list[str] = []
    cur: list[str] = []
    depth = 0
    quote: str | None = None
    for ch in text:
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def _parse_value(text: str) -> Any:
    """A TOML value (``1.2``, ``3``, ``true``, ``"x"``, ``[1, 2]``); else the bare text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_sets(items: Sequence[str]) -> list[tuple[str, list[Any]]]:
    """``--set section.field=value[,value...]`` options as ``(key, values)``.

    Values are TOML values (a bare word is a string); commas outside brackets and
    quotes separate the values to sweep. Types and ranges are checked by
    :func:`override_configs`.
    """
    out: list[tuple[str, list[Any]]] = []
    for item in items:
        key, eq, rhs = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise SweepError(f"--set {item!r}: expected section.field=value")
        parts = key.split(".")
        if len(parts) < 2 or not all(p.strip() for p in parts):
            raise SweepError(f"--set {key}: expected section.field=value (e.g. planner.x=1.2)")
        if parts[0] == "vehicle":
            raise SettingsError(
                key,
                "a simulation drives the scenario's [vehicle]; change it in the scenario file",
                source="--set",
            )
        if any(k == key for k, _ in out):
            raise SweepError(f"--set {key}: given twice; sweep values with {key}=A,B")
        raw = _split_top_level(rhs)
        if any(not r for r in raw):
            raise SweepError(f"--set {key}: empty value in {rhs!r}")
        values = [_parse_value(r) for r in raw]
        out.append((key, values))
    return out


def _with_override(data: dict, key: str, value: Any) -> None:
    node = data
    *head, last = key.split(".")
    for i, part in enumerate(head):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        elif not isinstance(nxt, dict):
            raise SettingsError(".".join(head[: i + 1]), "is a value, not a table", "--set")
        node = nxt
    node[last] = value


def override_configs(
    sets: Sequence[tuple[str, list[Any]]], config_path: str | None = None
) -> list[tuple[Override, Any]]:
    """Every combination of the ``--set`` values (cartesian product), each with its Config.

    The overrides are applied on top of ``config_path`` (the ``--config`` file, or the
    defaults) and the result is built with :func:`companion.settings.build`, so a
    wrong type, a value out of range or an unknown field is refused with a
    :class:`~companion.settings.SettingsError` naming it
    (``--set: planner.gate_spacing_m: must be > 0 m, got 0``).

    Returns
    -------
    list of (overrides, config)
        One entry with ``()`` and the base config when there is no ``--set``.
    """
    from companion.config import parse_config
    from companion.settings import load_toml

    base = load_toml(config_path) if config_path else {}
    parse_config(base, source=str(config_path) if config_path else None)
    keys = [k for k, _ in sets]
    out: list[tuple[Override, Any]] = []
    for combo in itertools.product(*(values for _, values in sets)):
        data = copy.deepcopy(base)
        for key, value in zip(keys, combo, strict=True):
            _with_override(data, key, value)
        config = parse_config(data, source="--set")
        out.append((tuple(zip(keys, combo, strict=True)), config))
    return out


def scenario_files(items: Sequence[str]) -> list[Path]:
    """Scenario files from files and directories (``DIR/*.toml``, sorted, not recursive)."""
    out: list[Path] = []
    seen: set[Path] = set()
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(p.glob("*.toml"))
            if not found:
                raise SweepError(f"{p}: no *.toml scenario in this directory")
        elif p.exists():
            found = [p]
        else:
            raise SweepError(f"{p}: no such file or directory")
        for f in found:
            if f.resolve() not in seen:
                seen.add(f.resolve())
                out.append(f)
    return out


def _faults_from_env(text: str | None) -> dict[tuple[str, int], str]:
    out: dict[tuple[str, int], str] = {}
    for entry in filter(None, (text or "").split(",")):
        kind, _, rest = entry.partition(":")
        name, _, seed = rest.rpartition(":")
        if kind not in FAULT_KINDS or not name or not seed.isdigit():
            raise SweepError(f"{FAULT_ENV}: expected KIND:SCENARIO:SEED, got {entry!r}")
        out[(name, int(seed))] = kind
    return out


# ---------------------------------------------------------------------------- tasks


@dataclasses.dataclass(frozen=True, kw_only=True)
class RunTask:
    """One run of a sweep: a scenario, a seed, a mode and a parameter combination."""

    index: int
    scenario: Any  # companion.mission.scenario.Scenario
    scenario_file: str
    seed: int
    mode: str
    overrides: Override
    config: Any  # companion.config.Config, the overrides applied
    physics_dt_s: float = 0.01
    time_limit_s: float | None = None
    fault: str | None = None  # test hook: "raise", "hang" or "exit"


def make_tasks(
    scenarios: Sequence[tuple[str, Any]],
    *,
    seeds: Sequence[int] | None,
    modes: Sequence[str],
    combos: Sequence[tuple[Override, Any]],
    physics_dt_s: float = 0.01,
    time_limit_s: float | None = None,
    faults: dict[tuple[str, int], str] | None = None,
) -> list[RunTask]:
    """The task list, in row order: scenario, seed, parameter combination, mode.

    ``scenarios`` are ``(file, Scenario)`` pairs; ``seeds`` ``None`` runs each scenario
    with its own seed, otherwise each seed replaces the scenario's.
    """
    tasks: list[RunTask] = []
    faults = faults or {}
    for path, scenario in scenarios:
        for seed in seeds if seeds is not None else (scenario.seed,):
            for overrides, config in combos:
                for mode in modes:
                    tasks.append(
                        RunTask(
                            index=len(tasks),
                            scenario=scenario,
                            scenario_file=str(path),
                            seed=int(seed),
                            mode=mode,
                            overrides=tuple(overrides),
                            config=config,
                            physics_dt_s=physics_dt_s,
                            time_limit_s=time_limit_s,
                            fault=faults.get((scenario.name, int(seed))),
                        )
                    )
    return tasks


def format_value(value: Any) -> str:
    """A value as ``--set`` would take it (TOML-like: ``0.8``, ``true``, ``"x"``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str | list | tuple | dict):
        return json.dumps(value)
    return repr(value)


def format_overrides(overrides: Override) -> str:
    """``planner.gate_spacing_m=0.8 planner.weight_length=2`` (empty for none)."""
    return " ".join(f"{k}={format_value(v)}" for k, v in overrides)


def _meta(task: RunTask) -> dict:
    row = {
        "scenario": task.scenario.name,
        "scenario_file": task.scenario_file,
        "seed": task.seed,
        "mode": task.mode,
        "overrides": format_overrides(task.overrides),
    }
    for key, value in task.overrides:
        row[f"set.{key}"] = value
    return row


def error_row(task: RunTask, error: str, wall_time_s: float | None, tb: str = "") -> dict:
    """The row of a run that did not finish."""
    row = _meta(task)
    row["wall_time_s"] = None if wall_time_s is None else round(wall_time_s, 3)
    row["error"] = error
    row["_index"] = task.index
    if tb:
        row["_traceback"] = tb
    return row


def flatten_report(report: dict, prefix: str = "") -> dict:
    """A report as one flat row: nested tables as dotted keys, lists as JSON text."""
    out: dict[str, Any] = {}
    for key, value in report.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten_report(value, name + "."))
        elif isinstance(value, list | tuple):
            out[name] = json.dumps(value, sort_keys=True, default=_plain)
        else:
            out[name] = _plain(value)
    return out


def _plain(value: Any) -> Any:
    """numpy scalars as Python numbers; everything else unchanged."""
    item = getattr(value, "item", None)
    if item is not None and type(value).__module__ == "numpy":
        return item()
    return value


def _inject(kind: str | None) -> Callable | None:
    if kind != "raise":
        return None

    def inject(app) -> None:
        step = app.step

        def failing_step(t_s: float):
            if t_s >= 1.0:
                raise RuntimeError(f"injected fault: the control step raised ({FAULT_ENV})")
            return step(t_s)

        app.step = failing_step

    return inject


def execute_task(task: RunTask) -> dict:
    """Run one task in this process and return its row (never raises for a failed run)."""
    from companion.simulate import run_simulation

    if task.fault == "exit":
        os._exit(3)
    t0 = time.perf_counter()
    try:
        if task.fault == "hang":
            while True:
                time.sleep(3600)
        result = run_simulation(
            task.scenario,
            task.config,
            avoidance=task.mode,
            physics_dt_s=task.physics_dt_s,
            time_limit_s=task.time_limit_s,
            seed=task.seed,
            inject=_inject(task.fault),
        )
    except Exception as exc:
        wall = time.perf_counter() - t0
        frames = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
        return error_row(
            task,
            f"{type(exc).__name__}: {exc}{where}",
            wall,
            "".join(traceback.format_exception(exc)[-12:]),
        )
    wall = time.perf_counter() - t0
    row = _meta(task)
    for key, value in flatten_report(result.report).items():
        row.setdefault(key, value)
    row["wall_time_s"] = round(wall, 3)
    row["error"] = None
    row["_index"] = task.index
    return row


# ---------------------------------------------------------------------------- execution


def _quiet() -> None:
    """In a worker: no companion log lines on the terminal (they would break the bar)."""
    logging.disable(logging.WARNING)


def _child(task: RunTask, conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what Ctrl-C does
    _quiet()
    try:
        row = execute_task(task)
    except BaseException as exc:  # execute_task catches Exception; this is the rest
        row = error_row(task, f"{type(exc).__name__}: {exc}", None)
    try:
        conn.send(row)
        conn.close()
    except OSError:  # the sweep is gone (interrupted): nobody wants the row
        pass


class _LocalBackend:
    """Each run in a process of its own, forked from a server with the simulation loaded."""

    def __init__(self) -> None:
        self.ctx = multiprocessing.get_context("forkserver")
        self.ctx.set_forkserver_preload(["companion.runs.sweep", "companion.simulate"])
        multiprocessing.forkserver.ensure_running()  # it imports the simulation once, now
        self.procs: dict[Any, Any] = {}

    def submit(self, task: RunTask):
        recv, send = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=_child, args=(task, send), daemon=True)
        proc.start()
        send.close()
        self.procs[recv] = proc
        return recv

    def wait(self, handles: list, timeout_s: float) -> list:
        return multiprocessing.connection.wait(handles, timeout=timeout_s)

    def result(self, handle, task: RunTask, started: float) -> dict:
        proc = self.procs[handle]
        try:
            row = handle.recv()
        except (EOFError, OSError):
            proc.join(5.0)
            row = error_row(
                task,
                f"worker died (exit code {proc.exitcode})",
                time.monotonic() - started,
            )
        del self.procs[handle]
        handle.close()
        proc.join(5.0)
        if proc.is_alive():
            proc.kill()
            proc.join()
        return row

    def kill(self, handle) -> None:
        proc = self.procs.pop(handle, None)
        if proc is not None:
            proc.kill()
            proc.join()
        handle.close()

    def close(self) -> None:
        for handle in list(self.procs):
            self.kill(handle)


def ray_runtime_env() -> dict:
    """Ray runtime environment that ships this checkout's ``companion`` and ``sitl``."""
    import companion
    import sitl

    return {
        "py_modules": [str(Path(companion.__file__).parent), str(Path(sitl.__file__).parent)],
        "excludes": ["__pycache__", "*.pyc"],
    }


def connect_ray(address: str, workers: int | None = None) -> tuple[Any, bool]:
    """The ``ray`` module connected to ``address``, and whether this call connected it.

    A Ray session already open in this process is used as it is. ``local`` starts a
    local instance with ``workers`` CPUs (default all). The workers get this
    checkout's ``companion`` and ``sitl`` (:func:`ray_runtime_env`).
    """
    try:
        import ray
    except ImportError:
        raise SweepError(
            "--ray: ray is not installed (pip install 'rover-companion[cluster]')"
        ) from None
    if ray.is_initialized():
        return ray, False
    kwargs: dict[str, Any] = {"runtime_env": ray_runtime_env(), "logging_level": "WARNING"}
    if address == "local":
        kwargs["num_cpus"] = workers
    else:
        kwargs["address"] = address
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise SweepError(f"--ray {address}: cannot connect: {exc}") from None
    return ray, True


def _ray_execute(task: RunTask) -> dict:
    _quiet()
    return execute_task(task)


class _RayBackend:
    """The same tasks as Ray tasks (one CPU each, no retries)."""

    def __init__(self, address: str, workers: int | None) -> None:
        self.ray, self.owned = connect_ray(address, workers)  # owned: shut down at the end
        self.remote = self.ray.remote(num_cpus=1, max_retries=0)(_ray_execute)

    def capacity(self) -> int:
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    def submit(self, task: RunTask):
        return self.remote.remote(task)

    def wait(self, handles: list, timeout_s: float) -> list:
        ready, _ = self.ray.wait(handles, num_returns=1, timeout=timeout_s)
        return ready

    def result(self, handle, task: RunTask, started: float) -> dict:
        try:
            return self.ray.get(handle)
        except self.ray.exceptions.RayError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            return error_row(task, f"{type(exc).__name__}: {first}", time.monotonic() - started)

    def kill(self, handle) -> None:
        self.ray.cancel(handle, force=True)

    def close(self) -> None:
        if self.owned:
            self.ray.shutdown()


@contextlib.contextmanager
def _signals_deferred():
    """Defer SIGINT and SIGTERM while a run is being started, then act on them.

    A signal mask would not do: a process-directed signal may be delivered to
    another thread (numpy's BLAS pool) and Python still runs its handler in the main
    thread, so the handlers themselves are swapped for ones that only take note.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []

    def note(signum, _frame) -> None:
        got.append(signum)

    old = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(signum)
        if handler is not signal.SIG_IGN and handler is not None:
            old[signum] = handler
            signal.signal(signum, note)
    try:
        yield
    finally:
        for signum, handler in old.items():
            signal.signal(signum, handler)
        for signum in dict.fromkeys(got):
            handler = old[signum]
            if callable(handler):
                handler(signum, None)  # e.g. raises KeyboardInterrupt
            else:  # SIG_DFL: deliver it again, now with the default action
                os.kill(os.getpid(), signum)


def run_tasks(
    tasks: Sequence[RunTask],
    *,
    workers: int | None = None,
    timeout_s: float = 300.0,
    ray_address: str | None = None,
    on_row: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run every task; return their rows in task order.

    Parameters
    ----------
    tasks
        From :func:`make_tasks`.
    workers
        Runs at the same time; default ``os.cpu_count()`` locally, the cluster's CPUs
        with Ray.
    timeout_s
        Wall-clock limit of one run, s (from its start; with Ray, from its
        submission, at most ``workers`` being submitted at a time).
    ray_address
        ``None``: local processes. Otherwise a Ray address (``auto``,
        ``ray://HOST:10001``, ``HOST:6379``), or ``local`` to start a local instance;
        an already initialised Ray session is used as it is.
    on_row
        Called with each row as its run finishes (progress).

    Raises
    ------
    SweepInterrupted
        On Ctrl-C (``KeyboardInterrupt``), with the rows finished so far; the runs in
        flight are killed.

    Notes
    -----
    Local runs are started by a ``multiprocessing`` forkserver, which imports the
    main script as spawn does: a script calling this needs the usual
    ``if __name__ == "__main__":`` guard. A forkserver started earlier in the same
    process by other code lacks the simulation preload; each run then imports it
    itself (about 1 s more per run, same rows).
    """
    if not timeout_s > 0:
        raise SweepError(f"--timeout-s: must be > 0 s, got {timeout_s:g}")
    if workers is not None and workers < 1:
        raise SweepError(f"--workers: must be >= 1, got {workers}")
    backend: _LocalBackend | _RayBackend
    if ray_address is None:
        backend = _LocalBackend()
        limit = workers or os.cpu_count() or 1
    else:
        backend = _RayBackend(ray_address, workers)
        limit = workers or backend.capacity()
    rows: list[dict] = []

    def finish(row: dict) -> None:
        rows.append(row)
        if on_row is not None:
            on_row(row)

    pending = collections.deque(tasks)
    running: dict[Any, tuple[RunTask, float]] = {}
    try:
        while pending or running:
            while pending and len(running) < limit:
                # Ctrl-C waits until the new run is registered (and so can be killed).
                with _signals_deferred():
                    task = pending.popleft()
                    running[backend.submit(task)] = (task, time.monotonic())
            first_deadline = min(start + timeout_s for _, start in running.values())
            wait_s = max(0.0, first_deadline - time.monotonic())
            for handle in backend.wait(list(running), wait_s):
                task, start = running[handle]
                row = backend.result(handle, task, start)
                del running[handle]
                finish(row)
            now = time.monotonic()
            for handle, (task, start) in list(running.items()):
                if now - start >= timeout_s:
                    backend.kill(handle)
                    del running[handle]
                    finish(error_row(task, f"timeout: killed after {timeout_s:g} s", now - start))
    except KeyboardInterrupt:
        raise SweepInterrupted(sorted(rows, key=lambda r: r["_index"])) from None
    finally:
        for handle in list(running):
            backend.kill(handle)
        backend.close()
    return sorted(rows, key=lambda r: r["_index"])


# ---------------------------------------------------------------------------- output


def csv_cell(value: Any) -> str:
    """A row value as CSV text: empty for None, ``true``/``false``, floats round-trip."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    return str(value)


def columns(rows: Iterable[dict]) -> list[str]:
    """CSV columns: every key of every row, first seen first, wall time and error last."""
    seen: dict[str, None] = {}
    for row in rows:
        for key in row:
            if not key.startswith("_"):
                seen.setdefault(key, None)
    tail = [k for k in ("wall_time_s", "error") if k in seen]
    return [k for k in seen if k not in tail] + tail


def write_csv(rows: Sequence[dict], path: str | Path) -> None:
    """Write the rows (one per run) as CSV, atomically (a temporary file, then a rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    cols = columns(rows)
    with tmp.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(cols)
        for row in rows:
            writer.writerow([csv_cell(row.get(c)) for c in cols])
    os.replace(tmp, path)


def wilson_interval(k: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k / n`` (closed form).

    ``centre = (p + z^2 / 2n) / (1 + z^2 / n)`` and
    ``half = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2)``, clipped to [0, 1];
    ``(0, 1)`` when ``n = 0`` (nothing known).
    """
    if n <= 0:
        return (0.0, 1.0)
    if not 0 <= k <= n:
        raise ValueError(f"wilson_interval: need 0 <= k <= n, got k={k}, n={n}")
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    import numpy as np

    return round(float(np.percentile(values, q)), 6)


def _median(values: list[float]) -> float | None:
    return round(float(statistics.median(values)), 6) if values else None


def summarize(rows: Sequence[dict]) -> list[dict]:
    """Per (parameter combination, mode), in order of first appearance: rates and spreads.

    ``runs`` counts finished runs (no error); ``errors`` the others.
    ``collision_rate`` is the share of finished runs with at least one collision,
    ``goal_rate`` of those that reached the goal, each with ``*_ci95`` (Wilson 95%).
    ``goal_time_s_p50`` / ``_p95`` over runs that reached the goal (linear
    interpolation between order statistics); ``min_clearance_m_p50`` over runs whose
    least clearance is known (the scenario has an obstacle).
    """
    groups: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault((row["overrides"], row["mode"]), []).append(row)
    out = []
    for (overrides, mode), rs in groups.items():
        ok = [r for r in rs if not r.get("error")]
        n = len(ok)
        collided = sum(1 for r in ok if (r.get("collisions") or 0) > 0)
        goals = sum(1 for r in ok if r.get("reached_goal"))
        times = [r["goal_time_s"] for r in ok if r.get("reached_goal") and r.get("goal_time_s")]
        clear = [r["min_clearance_m"] for r in ok if r.get("min_clearance_m") is not None]
        out.append(
            {
                "mode": mode,
                "overrides": overrides,
                "runs": n,
                "errors": len(rs) - n,
                "collision_runs": collided,
                "collision_rate": round(collided / n, 6) if n else None,
                "collision_rate_ci95": [round(x, 6) for x in wilson_interval(collided, n)],
                "goal_runs": goals,
                "goal_rate": round(goals / n, 6) if n else None,
                "goal_rate_ci95": [round(x, 6) for x in wilson_interval(goals, n)],
                "goal_time_s_p50": _median(times),
                "goal_time_s_p95": _percentile(times, 95),
                "min_clearance_m_p50": _median(clear),
            }
        )
    return out


def format_table(groups: Sequence[dict]) -> str:
    """The per-mode table ``companion sweep`` prints."""

    def rate(k: int, n: int, ci: list[float]) -> str:
        if not n:
            return f"{k}/{n}"
        return f"{k}/{n} {k / n:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"

    def num(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    show_overrides = any(g["overrides"] for g in groups)
    head = ["mode", *(["overrides"] if show_overrides else []), "runs", "errors"]
    head += ["collision rate [95% CI]", "goal rate [95% CI]", "goal s p50", "goal s p95"]
    head += ["min clearance m p50"]
    body = []
    for g in groups:
        body.append(
            [
                g["mode"],
                *([g["overrides"] or "-"] if show_overrides else []),
                str(g["runs"]),
                str(g["errors"]),
                rate(g["collision_runs"], g["runs"], g["collision_rate_ci95"]),
                rate(g["goal_runs"], g["runs"], g["goal_rate_ci95"]),
                num(g["goal_time_s_p50"]),
                num(g["goal_time_s_p95"]),
                num(g["min_clearance_m_p50"]),
            ]
        )
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
        for r in [head, *body]
    )


def summary_document(rows: Sequence[dict], **meta: Any) -> dict:
    """The JSON summary: the sweep's inputs, counts, groups, failed and colliding runs."""

    def ident(r: dict) -> dict:
        return {k: r[k] for k in ("scenario", "scenario_file", "seed", "mode", "overrides")}

    failed = [
        {**ident(r), "error": r["error"], "traceback": r.get("_traceback", "")}
        for r in rows
        if r.get("error")
    ]
    collided = [
        {**ident(r), "collisions": r["collisions"]}
        for r in rows
        if not r.get("error") and (r.get("collisions") or 0) > 0
    ]
    return {
        **meta,
        "runs_finished": sum(1 for r in rows if not r.get("error")),
        "runs_failed": len(failed),
        "runs_timed_out": sum(1 for r in failed if r["error"].startswith("timeout")),
        "groups": summarize(rows),
        "failed_runs": failed,
        "collided_runs": collided,
    }


# ---------------------------------------------------------------------------- command line


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``companion sweep``."""
    p.add_argument(
        "inputs",
        nargs="+",
        metavar="SCENARIO_OR_DIR",
        help="scenario TOML files, or directories of them (DIR/*.toml)",
    )
    p.add_argument(
        "--seeds",
        metavar="SEEDS",
        help="seeds replacing each scenario's: 0-9, 1,3,5 or 0-4,10 (default: the scenario's)",
    )
    p.add_argument(
        "--avoidance",
        default="hybrid",
        metavar="MODES",
        help="comma-separated avoidance modes: hybrid,static,none (default hybrid)",
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="SECTION.FIELD=V[,V...]",
        help="override a companion config field (repeatable); several values separated "
        "by commas are swept, several --set give their cartesian product",
    )
    p.add_argument("--config", metavar="FILE", help="base companion config TOML")
    p.add_argument("--out", required=True, metavar="results.csv", help="write one row per run")
    p.add_argument(
        "--summary", metavar="FILE", help="JSON summary (default: OUT with .summary.json)"
    )
    p.add_argument(
        "--workers", type=int, metavar="N", help="runs at a time (default: the CPU count)"
    )
    p.add_argument(
        "--timeout-s",
        type=float,
        default=300.0,
        metavar="T",
        help="kill a run after T wall-clock seconds; it becomes an error row (300)",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        help="run on a Ray cluster: auto, HOST:PORT, ray://HOST:10001, or local",
    )
    p.add_argument(
        "--physics-dt-s", type=float, default=0.01, metavar="DT", help="simulator step (0.01 s)"
    )
    p.add_argument("--time-limit-s", type=float, metavar="T", help="give up after T simulated s")
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar; one line per finished run on stderr instead",
    )


def _summary_path(args: argparse.Namespace) -> Path:
    if args.summary:
        return Path(args.summary)
    out = Path(args.out)
    return out.with_name(out.stem + ".summary.json")


def _raise_interrupt(signum, _frame):
    raise KeyboardInterrupt


def run_command(args: argparse.Namespace) -> int:
    """``companion sweep``: exit 0 when every run finished, 1 when some failed or timed
    out, 2 for invalid input (raised), 130 when interrupted."""
    from companion.cli import CliError
    from companion.mission.scenario import load_scenario

    try:
        if not 0 < args.physics_dt_s <= 0.05:
            raise SweepError(f"--physics-dt-s: must be in (0, 0.05] s, got {args.physics_dt_s:g}")
        if args.time_limit_s is not None and not args.time_limit_s > 0:
            raise SweepError(f"--time-limit-s: must be > 0 s, got {args.time_limit_s:g}")
        if not args.timeout_s > 0:
            raise SweepError(f"--timeout-s: must be > 0 s, got {args.timeout_s:g}")
        if args.workers is not None and args.workers < 1:
            raise SweepError(f"--workers: must be >= 1, got {args.workers}")
        seeds = parse_seeds(args.seeds) if args.seeds is not None else None
        modes = parse_modes(args.avoidance)
        combos = override_configs(parse_sets(args.sets), args.config)
        files = scenario_files(args.inputs)
        faults = _faults_from_env(os.environ.get(FAULT_ENV))
    except SweepError as exc:
        raise CliError(str(exc)) from None
    scenarios = [(str(f), load_scenario(f)) for f in files]
    tasks = make_tasks(
        scenarios,
        seeds=seeds,
        modes=modes,
        combos=combos,
        physics_dt_s=args.physics_dt_s,
        time_limit_s=args.time_limit_s,
        faults=faults,
    )
    if args.ray:
        try:  # before the progress bar: connecting may fail, or take a while
            connect_ray(args.ray, args.workers)
        except SweepError as exc:
            raise CliError(str(exc)) from None
    out, summary_path = Path(args.out), _summary_path(args)
    where = f"Ray ({args.ray})" if args.ray else f"{args.workers or os.cpu_count()} processes"
    n_seeds = len(seeds) if seeds is not None else 1
    counts = [(len(files), "scenario"), (n_seeds, "seed"), (len(combos), "parameter set")]
    counts.append((len(modes), "mode"))
    print(
        f"companion sweep: {len(tasks)} run{'' if len(tasks) == 1 else 's'} ("
        + " x ".join(f"{n} {w}{'' if n == 1 else 's'}" for n, w in counts)
        + f") on {where}",
        file=sys.stderr,
    )

    from tqdm import tqdm

    bar = tqdm(
        total=len(tasks),
        desc="sweep",
        unit="run",
        file=sys.stderr,
        disable=args.no_progress,
        dynamic_ncols=True,
    )
    failed = done = 0

    def on_row(row: dict) -> None:
        nonlocal failed, done
        done += 1
        if row.get("error"):
            failed += 1
            bar.set_postfix_str(f"failed {failed}", refresh=False)
        bar.update(1)
        if args.no_progress:  # one line per run instead of the bar (logs, CI)
            what = f"{row['scenario']} seed {row['seed']} {row['mode']} {row['overrides']}"
            print(
                f"sweep: {done}/{len(tasks)} {what.rstrip()}: {row.get('error') or 'ok'}",
                file=sys.stderr,
                flush=True,
            )

    old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    # Ctrl-C too, whatever the disposition inherited (a shell starts background jobs with
    # SIGINT ignored, and Python then installs no KeyboardInterrupt for it)
    old_int = signal.signal(signal.SIGINT, _raise_interrupt)
    interrupted = False
    wall0 = time.perf_counter()
    try:
        try:
            rows = run_tasks(
                tasks,
                workers=args.workers,
                timeout_s=args.timeout_s,
                ray_address=args.ray,
                on_row=on_row,
            )
        except SweepInterrupted as exc:
            rows, interrupted = exc.rows, True
        except SweepError as exc:
            raise CliError(str(exc)) from None
    finally:
        bar.close()
        signal.signal(signal.SIGTERM, old_term)
    # Writing what finished is not interrupted by a second Ctrl-C.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        write_csv(rows, out)
        doc = summary_document(
            rows,
            inputs=[str(f) for f in files],
            seeds=list(seeds) if seeds is not None else None,
            modes=list(modes),
            parameter_sets=[format_overrides(o) for o, _ in combos],
            runs_planned=len(tasks),
            interrupted=interrupted,
            backend=f"ray:{args.ray}" if args.ray else "local",
            workers=args.workers or (None if args.ray else os.cpu_count()),
            timeout_s=args.timeout_s,
            wall_time_s=round(time.perf_counter() - wall0, 3),
            csv=str(out),
        )
        summary_path.parent.mkdir(parents=True, exist_ok=True)
        summary_path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    finally:
        signal.signal(signal.SIGINT, old_int)
    print(format_table(doc["groups"]))
    for kind, listed in (("collision", doc["collided_runs"]), ("failed", doc["failed_runs"])):
        for r in listed[:10]:
            what = f"{r['scenario']} seed {r['seed']} {r['mode']} {r['overrides']}".rstrip()
            print(f"{kind}: {what}" + (f": {r['error']}" if kind == "failed" else ""))
        if len(listed) > 10:
            print(f"{kind}: ... and {len(listed) - 10} more (see the summary)")
    print(f"rows: {out} ({len(rows)} of {len(tasks)} runs); summary: {summary_path}")
    if interrupted:
        print(f"companion sweep: interrupted; {len(rows)} finished runs written", file=sys.stderr)
        return 130
    return 1 if failed else 0
