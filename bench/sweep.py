"""Throughput of ``companion sweep``: runs per wall second with 1 and 2 local workers.

The same tasks (``--runs`` seeds of one scenario, default 8 of paper-fig8, avoidance
hybrid) are run through :func:`companion.runs.sweep.run_tasks` with 1 and 2 worker
processes, in-process one after the other (no process per run: the cost the pool
adds), and, when ray is installed, on a local Ray instance with 2 CPUs. Every way
gives the same rows apart from wall-clock fields, which is checked. The pool's
one-off start (its forkserver importing the simulation) and the Ray instance's
start are measured apart.

    python bench/sweep.py [--runs 8] [--scenario configs/scenarios/paper-fig8.toml]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# bench/ itself must not be on the path: bench/sitl.py would shadow the sitl package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != REPO / "bench"]
sys.path.insert(0, str(REPO))

from bench._results import markdown_table, write_section  # noqa: E402
from companion.mission.scenario import load_scenario  # noqa: E402
from companion.runs import sweep  # noqa: E402


def _burn(_: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(10_000_000):
        x += i
    return time.perf_counter() - t0


def parallel_capacity() -> float:
    """Throughput of 2 pure-Python CPU burners in parallel over 1 alone (2.0 on 2 free
    cores; less on a machine shared with other work)."""
    import multiprocessing

    # fork, not forkserver: a forkserver started here would lack the sweep's preload
    with multiprocessing.get_context("fork").Pool(2) as pool:
        pool.map(_burn, [0, 1])  # warm-up
        alone = min(_burn(0) for _ in range(2))
        both = []
        for _ in range(2):
            t0 = time.perf_counter()
            pool.map(_burn, [0, 1])
            both.append(time.perf_counter() - t0)
    return 2 * alone / min(both)


def _strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in sweep.WALL_CLOCK_FIELDS} for r in rows]


def measure(scenario_path: Path, runs: int) -> str:
    scenario = load_scenario(scenario_path)
    tasks = sweep.make_tasks(
        [(str(scenario_path), scenario)],
        seeds=range(runs),
        modes=["hybrid"],
        combos=sweep.override_configs([]),
    )
    results: list[tuple[str, float, list[dict]]] = []
    capacity = parallel_capacity()

    t0 = time.perf_counter()
    rows = [sweep.execute_task(t) for t in tasks]
    results.append(("in-process, one after the other", time.perf_counter() - t0, rows))
    # The forkserver (one per process, importing the simulation) starts with the first
    # sweep; start it here so that 1 and 2 workers are compared on equal terms.
    t0 = time.perf_counter()
    (first,) = sweep.run_tasks(tasks[:1], workers=1)
    start_s = time.perf_counter() - t0 - first["wall_time_s"]
    for workers in (1, 2):
        t0 = time.perf_counter()
        rows = sweep.run_tasks(tasks, workers=workers)
        results.append((f"local pool, {workers} worker(s)", time.perf_counter() - t0, rows))
    try:
        import ray
    except ImportError:
        ray = None
    if ray is not None:
        ray.init(
            num_cpus=2,
            runtime_env=sweep.ray_runtime_env(),
            include_dashboard=False,
            logging_level="WARNING",
        )
        try:
            t0 = time.perf_counter()
            rows = sweep.run_tasks(tasks, ray_address="auto")
            results.append(("Ray, local instance, 2 CPUs", time.perf_counter() - t0, rows))
        finally:
            ray.shutdown()

    # 1 worker: what the pool adds to each run beyond the run itself (fork, pickles)
    _, wall_1, rows_1 = results[1]
    overhead_ms = (wall_1 - sum(r["wall_time_s"] for r in rows_1)) / runs * 1e3
    reference = _strip(results[0][2])
    same = all(_strip(rows) == reference for _, _, rows in results)
    errors = sum(1 for _, _, rows in results for r in rows if r.get("error"))
    sim_s = sum(r["simulated_s"] for r in results[0][2])
    table = markdown_table(
        ["how", "runs", "wall s", "runs/s", "simulated s per wall s"],
        [[how, runs, wall, runs / wall, sim_s / wall] for how, wall, _ in results],
    )
    return (
        f"{table}\n\n{runs} runs of `{scenario_path.relative_to(REPO)}` (seeds 0-{runs - 1}, "
        f"avoidance hybrid, {sim_s / runs:.1f} simulated s each); rows identical across the "
        f"ways apart from wall-clock fields: {'yes' if same else 'NO'}; errors: {errors}. "
        f"Starting the pool's forkserver (once per sweep: it imports the simulation) took "
        f"{start_s:.2f} s, not counted above; nor is starting the Ray instance. A run in "
        "the pool is a process forked from the forkserver: with 1 worker it adds "
        f"{overhead_ms:.0f} ms per run to the run's own time. Parallel capacity of the machine "
        f"during the measurement: 2 CPU burners in parallel do {capacity:.2f}x the work of "
        "one (2.00 on two free cores)."
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--runs", type=int, default=8, help="seeds to run (default 8)")
    ap.add_argument(
        "--scenario",
        type=Path,
        default=REPO / "configs" / "scenarios" / "paper-fig8.toml",
        help="scenario file",
    )
    args = ap.parse_args()
    body = measure(args.scenario.resolve(), args.runs)
    write_section("sweep", "Sweep throughput (bench/sweep.py)", body)


if __name__ == "__main__":
    main()
