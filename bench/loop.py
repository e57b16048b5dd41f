"""The companion's control loop: step time, lockstep speed, and the cost of replanning.

Run from the repository root: ``.venv/bin/python bench/loop.py`` (``--quick``
for fewer repeats). Three parts, each measured side by side in one run:

1. **Control step** (:meth:`companion.app.Companion.step`: link update,
   pose filter, obstacle map, supervisor, tracking, setpoint) p50 / p99 with
   0, 10 and 50 obstacles in the sensor's view. The scenarios are built in
   code: a straight 60 m wide corridor and static obstacles scattered in two
   bands 6-26 m either side of the centre line, dense enough that on average
   about N of them are inside the 120 deg x 40 m sector; the path stays
   clear of them, so the planner is not replanning every step. Steps that
   adopted a new plan are reported apart from the others, and so are the
   steps that folded a scan into the obstacle map (10 Hz, every other step).
   A per-part breakdown (time inside each stage of the step) says what
   dominates. Target: p99 under 5 ms at 10 obstacles.
2. **Lockstep speed**: simulated seconds per wall second of
   :func:`companion.simulate.run_simulation` (simulator + companion in one
   process) for every static scenario shipped, with the companion's share.
3. **Replan cost as obstacles are discovered one by one**: along a
   scenario's route, each obstacle in turn becomes known at the point of the
   current path where it first enters the sensor's range; ``replan_path``
   (reusing the DP tables of the previous plan) and ``plan_path`` (fresh) are
   timed on the same request, interleaved, and their gates compared.
"""

from __future__ import annotations

import argparse
import collections
import cProfile
import dataclasses
import math
import pstats
import random
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._results import markdown_table, write_section  # noqa: E402
from companion.app import Companion  # noqa: E402
from companion.config import Config  # noqa: E402
from companion.link.transport import pipe  # noqa: E402
from companion.mission.scenario import ObstacleKind, Scenario, load_scenario, parse_scenario  # noqa: E402
from companion.plan.planner import PlanRequest, path_blocked, plan_path, replan_path  # noqa: E402
from companion.plan.types import Circle, Limits, Pose  # noqa: E402
from companion.simulate import run_simulation  # noqa: E402
from sitl import SimOptions, Simulator  # noqa: E402

SCENARIOS = ROOT / "configs" / "scenarios"

# ---------------------------------------------------------------------------- 1. control step

CORRIDOR_LENGTH_M = 400.0
CORRIDOR_WIDTH_M = 60.0
BAND_M = (6.0, 26.0)  # |north| of the obstacle centres: off the path, inside the corridor
OBSTACLE_RADIUS_M = 1.0
MIN_SPACING_M = 3.5
SENSOR_RANGE_M = 40.0
SENSOR_FOV_DEG = 120.0
SPEED_M_S = 8.0


def _in_sector_area_m2() -> float:
    """Area of the sensor sector (vehicle heading east) covered by the two bands, m^2."""
    step = 0.25
    xs = np.arange(step / 2, SENSOR_RANGE_M, step)
    ys = np.arange(-SENSOR_RANGE_M + step / 2, SENSOR_RANGE_M, step)
    gx, gy = np.meshgrid(xs, ys)
    r = np.hypot(gx, gy)
    ang = np.degrees(np.abs(np.arctan2(gy, gx)))
    inside = (r <= SENSOR_RANGE_M) & (ang <= SENSOR_FOV_DEG / 2)
    band = (np.abs(gy) >= BAND_M[0]) & (np.abs(gy) <= BAND_M[1])
    return float(np.count_nonzero(inside & band)) * step * step


def view_scenario(n_in_view: int, seed: int = 0) -> Scenario:
    """A straight corridor with static obstacles off the path, about ``n_in_view`` in the sector."""
    return parse_scenario(view_scenario_data(n_in_view, seed), source=f"<bench view-{n_in_view}>")


def view_scenario_data(n_in_view: int, seed: int = 0) -> dict:
    """The scenario table of :func:`view_scenario` (as a scenario TOML file would hold it)."""
    rng = random.Random(seed)
    band_area = 2.0 * (BAND_M[1] - BAND_M[0]) * (CORRIDOR_LENGTH_M + SENSOR_RANGE_M)
    n_total = round(n_in_view * band_area / _in_sector_area_m2()) if n_in_view else 0
    centres: list[tuple[float, float]] = []
    tries = 0
    while len(centres) < n_total and tries < 200 * max(n_total, 1):
        tries += 1
        x = rng.uniform(10.0, CORRIDOR_LENGTH_M + SENSOR_RANGE_M)
        y = rng.choice((-1.0, 1.0)) * rng.uniform(*BAND_M)
        if all(math.hypot(x - a, y - b) >= MIN_SPACING_M for a, b in centres):
            centres.append((round(x, 2), round(y, 2)))
    data = {
        "name": f"view-{n_in_view:02d}",
        "description": f"about {n_in_view} static obstacles in the sensor's view, off the path",
        "seed": seed + 1,
        "origin": {"lat_deg": 37.0, "lon_deg": -122.0},
        "mission": {
            "waypoints_m": [[0.0, 0.0], [CORRIDOR_LENGTH_M, 0.0]],
            "widths_m": [CORRIDOR_WIDTH_M],
        },
        "vehicle": {
            "width_m": 2.0,
            "max_speed_m_s": SPEED_M_S,
            "max_tangential_accel_m_s2": 3.0,
            "max_radial_accel_m_s2": 5.0,
        },
        "sensor": {"range_m": SENSOR_RANGE_M, "fov_deg": SENSOR_FOV_DEG},
        "noise": {"position_sigma_m": 0.2},
        "obstacles": [
            {"kind": "static", "center_m": list(c), "radius_m": OBSTACLE_RADIUS_M} for c in centres
        ],
        "time_limit_s": 200.0,
    }
    return data


def _in_sector(sim: Simulator) -> int:
    tr = sim.truth
    c = sim.obstacle_positions()
    if c.size == 0:
        return 0
    d = c - np.array([tr.x_m, tr.y_m])
    r = np.hypot(d[:, 0], d[:, 1])
    ang = np.abs(
        np.remainder(np.arctan2(d[:, 1], d[:, 0]) - tr.heading_rad + np.pi, 2 * np.pi) - np.pi
    )
    return int(np.count_nonzero((r <= SENSOR_RANGE_M) & (ang <= math.radians(SENSOR_FOV_DEG / 2))))


class _Timed:
    """Wraps a bound method; adds the time spent in it to the current step's parts."""

    def __init__(self, parts: dict, name: str, fn):
        self.parts, self.name, self.fn = parts, name, fn

    def __call__(self, *a, **kw):
        t0 = time.perf_counter()
        try:
            return self.fn(*a, **kw)
        finally:
            self.parts[self.name] += time.perf_counter() - t0


PARTS = ("link", "scan -> map", "map query", "pose filter", "supervisor", "rest")


@dataclasses.dataclass
class StepSample:
    ms: float
    cpu_ms: float
    replanned: bool
    scan: bool
    in_view: int
    tracks: int
    parts_ms: dict


def measure_steps(
    scenario: Scenario, config: Config, *, profile: cProfile.Profile | None = None
) -> tuple:
    """Run the companion on ``scenario`` in lockstep; every engaged step's cost."""
    config = config.with_vehicle(scenario.vehicle)
    sim = Simulator(scenario=scenario, options=SimOptions(preload_mission=True))
    mine, theirs = pipe("companion")
    sim.add_endpoint("companion", theirs)
    app = Companion(mine, config=config, engage=True, start_s=0.0)
    parts: dict = collections.defaultdict(float)
    app.link.update = _Timed(parts, "link", app.link.update)
    app._on_scan = _Timed(parts, "scan -> map", app._on_scan)
    app._obstacles = _Timed(parts, "map query", app._obstacles)
    app._fuse = _Timed(parts, "pose filter", app._fuse)
    app.supervisor.step = _Timed(parts, "supervisor", app.supervisor.step)
    per = max(1, round(1.0 / (config.loop.rate_hz * sim.dt_s)))
    samples: list[StepSample] = []
    goal_t = None
    while sim.t_s < scenario.time_limit_s:
        sim.step()
        if sim.steps % per:
            continue
        parts.clear()
        if profile is not None:
            profile.enable()
        t0, c0 = time.perf_counter(), time.thread_time()
        d = app.step(sim.t_s)
        ms = (time.perf_counter() - t0) * 1e3
        cpu_ms = (time.thread_time() - c0) * 1e3
        if profile is not None:
            profile.disable()
        if app.engaged and goal_t is None:
            p = {k: v * 1e3 for k, v in parts.items()}
            p["rest"] = ms - sum(p.values())
            samples.append(
                StepSample(
                    ms=ms,
                    cpu_ms=cpu_ms,
                    replanned=d.replanned,
                    scan="scan -> map" in parts,
                    in_view=_in_sector(sim),
                    tracks=len(app.obstacle_map.obstacles(sim.t_s)),
                    parts_ms=p,
                )
            )
        if sim.reached_goal and goal_t is None:
            goal_t = sim.t_s
            break
    rep = sim.report()
    return samples, rep


def _p(values, q):
    return float(np.percentile(values, q)) if len(values) else math.nan


#: (label, out-of-view lifetime of a static track s or None for the default): the map
#: keeps static obstacles it no longer sees for ``out_of_view_ttl_s`` (default 60 s),
#: so on a long drive it holds far more tracks than are in view; 2 s keeps about
#: the ones in view.
MAP_VARIANTS = (("default (60 s)", None), ("2 s", 2.0))


def _config(ttl_s: float | None) -> Config:
    c = Config()
    if ttl_s is None:
        return c
    return dataclasses.replace(
        c, obstacles=dataclasses.replace(c.obstacles, out_of_view_ttl_s=ttl_s)
    )


def bench_steps(counts=(0, 10, 50), seeds=(0, 1, 2)) -> tuple[str, str]:
    rows, part_rows = [], []
    prof_text = ""
    for n in counts:
        for label, ttl in MAP_VARIANTS if n else MAP_VARIANTS[:1]:
            config = _config(ttl)
            all_s: list[StepSample] = []
            ok = True
            for seed in seeds:
                sc = view_scenario(n, seed)
                if n == 10 and ttl is None and seed == seeds[0]:
                    prof = cProfile.Profile()
                    measure_steps(sc, config, profile=prof)
                    prof_text = _profile_table(prof)
                s, rep = measure_steps(sc, config)
                ok = ok and rep["reached_goal"] and rep["collisions"] == 0
                all_s += s
            plain = [x.ms for x in all_s if not x.replanned]
            plain_cpu = [x.cpu_ms for x in all_s if not x.replanned]
            scans = [x.ms for x in all_s if not x.replanned and x.scan]
            quiet = [x.ms for x in all_s if not x.replanned and not x.scan]
            repl = [x.ms for x in all_s if x.replanned]
            rows.append(
                [
                    n,
                    label if n else "-",
                    f"{statistics.mean(x.in_view for x in all_s):.1f}",
                    f"{statistics.mean(x.tracks for x in all_s):.1f}",
                    len(plain),
                    _p(plain, 50),
                    _p(plain, 99),
                    _p(plain_cpu, 99),
                    _p(scans, 50),
                    _p(scans, 99),
                    _p(quiet, 50),
                    _p(quiet, 99),
                    f"{len(repl)}: {_p(repl, 50):.1f} / {max(repl):.1f}" if repl else "0",
                    "yes" if ok else "NO",
                    ("yes" if _p(plain, 99) < 5.0 else "**no**") if n == 10 else "",
                ]
            )
            for k in PARTS:
                vals = [x.parts_ms.get(k, 0.0) for x in all_s if not x.replanned]
                part_rows.append(
                    [n, label if n else "-", k, _p(vals, 50), _p(vals, 99), statistics.mean(vals)]
                )
    headers = [
        "obstacles in view (target)",
        "static track memory",
        "mean in sector",
        "mean tracks in map",
        "steps",
        "p50 ms",
        "p99 ms",
        "p99 ms (thread CPU)",
        "scan steps p50",
        "scan steps p99",
        "no-scan steps p50",
        "no-scan steps p99",
        "replan steps: n, p50 / max ms",
        "goal, no collision",
        "p99 < 5 ms",
    ]
    table = markdown_table(headers, rows)
    parts = markdown_table(
        ["obstacles", "track memory", "part", "p50 ms", "p99 ms", "mean ms"], part_rows
    )
    return table, parts + "\n\n" + prof_text


def _profile_table(prof: cProfile.Profile, top: int = 10) -> str:
    st = pstats.Stats(prof)
    total = st.total_tt
    rows = []
    items = sorted(st.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    for (file, line, fn), (_cc, nc, tt, ct, _callers) in items:
        where = f"{Path(file).parent.name}/{Path(file).name}:{line} {fn}"
        rows.append([where, nc, tt * 1e3, 100.0 * tt / total, ct * 1e3])
    return (
        f"cProfile of the 10-obstacle run (seed 0), top {top} by own time "
        f"(total {total:.2f} s under the profiler):\n\n"
        + markdown_table(["function", "calls", "own ms", "own %", "cumulative ms"], rows)
    )


# ---------------------------------------------------------------------------- 2. lockstep speed


def static_scenarios() -> list[str]:
    return sorted(
        p.stem
        for p in SCENARIOS.glob("*.toml")
        if all(o.kind is ObstacleKind.STATIC for o in load_scenario(p).obstacles)
    )


def bench_lockstep(repeat: int = 3) -> str:
    rows = []
    for name in static_scenarios():
        sc = load_scenario(SCENARIOS / f"{name}.toml")
        walls, cpus, rep = [], [], None
        reps = 1 if name == "long-route-50" else repeat
        for _ in range(reps):
            t0, c0 = time.perf_counter(), time.process_time()
            rep = run_simulation(sc, Config(), avoidance="static").report
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        wall = statistics.median(walls)
        cpu = statistics.median(cpus)
        sim_s = rep["simulated_s"]
        rows.append(
            [
                name,
                reps,
                sim_s,
                wall,
                sim_s / wall,
                sim_s / cpu,
                rep["loop_ms_p50"],
                rep["loop_ms_p99"],
                rep["replans"],
                "yes" if rep["reached_goal"] and rep["collisions"] == 0 else "NO",
                "yes" if sim_s / wall >= 20 else "**no**",
            ]
        )
    return markdown_table(
        [
            "scenario",
            "runs",
            "simulated s",
            "wall s (median)",
            "sim s / wall s",
            "sim s / CPU s",
            "step p50 ms",
            "step p99 ms",
            "replans",
            "goal, no collision",
            ">= 20x",
        ],
        rows,
    )


# ---------------------------------------------------------------------------- 3. replan cost


def _pose_at(traj, k: int) -> Pose:
    return Pose(
        float(traj.x_m[k]), float(traj.y_m[k]), float(traj.heading_rad[k]), float(traj.speed_m_s[k])
    )


def _discovery_index(traj, centre, radius_m: float) -> int | None:
    """First sample of ``traj`` from which ``centre`` is inside the sensor sector."""
    d = np.column_stack([centre[0] - traj.x_m, centre[1] - traj.y_m])
    r = np.hypot(d[:, 0], d[:, 1]) - radius_m
    ang = np.abs(
        np.remainder(np.arctan2(d[:, 1], d[:, 0]) - traj.heading_rad + np.pi, 2 * np.pi) - np.pi
    )
    seen = np.nonzero((r <= SENSOR_RANGE_M) & (ang <= math.radians(SENSOR_FOV_DEG / 2)))[0]
    return int(seen[0]) if seen.size else None


def _median_ms(fn, repeat: int):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        times.append((time.process_time() - t0) * 1e3)
    return statistics.median(times), out


def bench_replans(names=("paper-fig13", "paper-fig20-static", "long-route-50"), repeat=7) -> str:
    rows = []
    for name in names:
        sc = load_scenario(SCENARIOS / f"{name}.toml")
        v = sc.vehicle
        base = PlanRequest(
            waypoints_m=np.asarray(sc.mission.waypoints_m, float),
            widths_m=np.asarray(sc.mission.widths_m, float),
            limits=Limits(
                max_speed_m_s=v.max_speed_m_s,
                max_tangential_accel_m_s2=v.max_tangential_accel_m_s2,
                max_radial_accel_m_s2=v.max_radial_accel_m_s2,
            ),
            vehicle_width_m=v.width_m,
            params=Config().planner,
        )
        t_first, prev = _median_ms(lambda b=base: plan_path(b), repeat)
        rows.append([name, 0, "-", "-", t_first, "-", "-", "-", "-", "first plan"])
        known: list[Circle] = []
        pending = list(sc.obstacles)
        k = 0
        while pending and prev.ok:
            traj = prev.trajectory
            # the next obstacle the vehicle meets on the current path
            found = [(_discovery_index(traj, o.center_m, o.radius_m), o) for o in pending]
            found = [(i, o) for i, o in found if i is not None]
            if not found:
                break
            i, o = min(found, key=lambda f: f[0])
            pending.remove(o)
            known.append(Circle((float(o.center_m[0]), float(o.center_m[1])), float(o.radius_m)))
            k += 1
            req = dataclasses.replace(base, start=_pose_at(traj, i), obstacles=tuple(known))
            blocked = path_blocked(prev, known[-1:], from_s_m=float(traj.s_m[i]))
            # interleave the two so that machine load hits both alike
            t_reuse, t_fresh = [], []
            for _ in range(repeat):
                a, res_reuse = _median_ms(lambda p=prev, r=req: replan_path(p, r), 1)
                b, res_fresh = _median_ms(lambda r=req: plan_path(r), 1)
                t_reuse.append(a)
                t_fresh.append(b)
            r_ms, f_ms = statistics.median(t_reuse), statistics.median(t_fresh)
            same = (
                res_reuse.ok
                and res_fresh.ok
                and res_reuse.gate_indices == res_fresh.gate_indices
                and bool(np.allclose(res_reuse.primitive_path_m, res_fresh.primitive_path_m))
            )
            rows.append(
                [
                    name,
                    k,
                    f"({o.center_m[0]:g}, {o.center_m[1]:g}) r {o.radius_m:g}",
                    "yes" if blocked else "no",
                    f_ms,
                    r_ms,
                    f_ms / r_ms if r_ms > 0 else math.nan,
                    f"{res_reuse.stages_recomputed}/{max(0, len(res_reuse.stages) - 1)}",
                    "yes" if same else "**NO**",
                    "ok" if res_reuse.ok else f"INFEASIBLE: {res_reuse.reason}",
                ]
            )
            prev = res_reuse if res_reuse.ok else prev
    return markdown_table(
        [
            "scenario",
            "obstacles known",
            "new obstacle",
            "blocks the path",
            "plan_path CPU ms (fresh)",
            "replan_path CPU ms (reuse)",
            "fresh / reuse",
            "DP tables recomputed",
            "same path",
            "status",
        ],
        rows,
    )


# ---------------------------------------------------------------------------- before / after

#: One lockstep run in a child process on the checkout given as argv[1], self-contained
#: (the checkout's own companion, sitl and scenario parser; this tree's scenario data):
#: the engaged steps as [wall ms, thread CPU ms, replanned, scan folded] and the outcome.
_SIDE = r"""
import dataclasses, json, sys, time
sys.path.insert(0, sys.argv[1])
from companion.app import Companion
from companion.config import Config
from companion.link.transport import pipe
from companion.mission.scenario import parse_scenario
from sitl import SimOptions, Simulator

data, ttl = json.loads(sys.argv[2]), json.loads(sys.argv[3])
sc = parse_scenario(data, source="<bench before/after>")
config = Config()
if ttl is not None:
    config = dataclasses.replace(
        config, obstacles=dataclasses.replace(config.obstacles, out_of_view_ttl_s=ttl)
    )
config = config.with_vehicle(sc.vehicle)
sim = Simulator(scenario=sc, options=SimOptions(preload_mission=True))
mine, theirs = pipe("companion")
sim.add_endpoint("companion", theirs)
app = Companion(mine, config=config, engage=True, start_s=0.0)
seen = []
on_scan = app._on_scan
def counted(*a, **kw):
    seen.append(1)
    return on_scan(*a, **kw)
app._on_scan = counted
per = max(1, round(1.0 / (config.loop.rate_hz * sim.dt_s)))
out = []
while sim.t_s < sc.time_limit_s:
    sim.step()
    if sim.steps % per:
        continue
    seen.clear()
    t0, c0 = time.perf_counter(), time.thread_time()
    d = app.step(sim.t_s)
    ms, cpu = (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3
    if app.engaged:
        out.append([ms, cpu, bool(d.replanned), bool(seen)])
    if sim.reached_goal:
        break
rep = sim.report()
ok = bool(rep["reached_goal"] and rep["collisions"] == 0)
print(json.dumps({"steps": out, "ok": ok, "min_clearance_m": rep["min_clearance_m"]}))
"""


def before_after(baseline: str, label: str, counts=(10, 50), seeds=(0, 1, 2)) -> str:
    """Control-step p50 / p99 of ``baseline`` (a checkout) and of this tree, interleaved."""
    import json
    import subprocess

    sides = {"before": str(Path(baseline).resolve()), "after": str(ROOT)}
    rows = []
    for n in counts:
        for label_ttl, ttl in MAP_VARIANTS:
            got = {k: {"steps": [], "ok": True, "clear": math.inf} for k in sides}
            for seed in seeds:  # ABAB...: both see the same load on the shared machine
                data = json.dumps(view_scenario_data(n, seed))
                for name, root in sides.items():
                    r = subprocess.run(
                        [sys.executable, "-c", _SIDE, root, data, json.dumps(ttl)],
                        capture_output=True,
                        text=True,
                        check=True,
                        cwd=ROOT,
                    )
                    res = json.loads(r.stdout.strip().splitlines()[-1])
                    got[name]["steps"] += res["steps"]
                    got[name]["ok"] &= res["ok"]
                    got[name]["clear"] = min(got[name]["clear"], res["min_clearance_m"])
            row = [n, label_ttl]
            for name in sides:
                steps = got[name]["steps"]
                plain = [x for x in steps if not x[2]]
                row += [
                    f"{_p([x[0] for x in plain], 50):.2f} / {_p([x[0] for x in plain], 99):.2f}",
                    f"{_p([x[1] for x in plain if x[3]], 99):.2f}",
                    sum(x[2] for x in steps),
                    ("yes" if got[name]["ok"] else "**NO**") + f" ({got[name]['clear']:.2f} m)",
                ]
            rows.append(row)
    headers = ["obstacles in view", "static track memory"]
    for name in sides:
        who = f"before ({label})" if name == "before" else "after"
        headers += [
            f"{who} p50 / p99 ms",
            f"{who} scan steps p99 ms (CPU)",
            f"{who} replans",
            f"{who} goal, no collision (min clearance)",
        ]
    return (
        f"Before / after, side by side: `{label}` against this tree, the same scenarios "
        f"({len(seeds)} seed{'s' if len(seeds) > 1 else ''} pooled), each run in its own "
        "process, alternating before and after seed by seed. `replans`: steps that adopted a "
        "new plan while driving (left out of p50 / p99); `min clearance`: the simulator's "
        "smallest body-to-obstacle distance, negative in a collision (a run that stops "
        "after one also has many cheap steps standing still, which lowers its p50).\n\n"
        + markdown_table(headers, rows)
    )


# ---------------------------------------------------------------------------- main


def run(quick: bool = False, baseline: str | None = None, label: str | None = None) -> str:
    seeds = (0,) if quick else (0, 1, 2)
    steps, parts = bench_steps(seeds=seeds)
    side = []
    if baseline:
        side = [before_after(baseline, label or Path(baseline).name, seeds=seeds)]
    lock = bench_lockstep(repeat=1 if quick else 3)
    replans = bench_replans(repeat=3 if quick else 7)
    return "\n\n".join(
        [
            "### Control step (`Companion.step`) with obstacles in the sensor's view",
            steps,
            f"Lockstep runs (simulator + companion, 20 Hz control, 100 Hz physics) on a "
            f"straight {CORRIDOR_LENGTH_M:g} m x {CORRIDOR_WIDTH_M:g} m corridor at up to "
            f"{SPEED_M_S:g} m/s, static obstacles of radius {OBSTACLE_RADIUS_M:g} m "
            f"scattered {BAND_M[0]:g}-{BAND_M[1]:g} m either side of the centre line (off the "
            f"path) so that about N are in the 120 deg x 40 m sector; {len(seeds)} seeds pooled. "
            "Only the steps while the companion drives (armed, GUIDED, before the goal). "
            "Wall time per step (perf_counter); `thread CPU`: the CPU time of the step "
            "(time.thread_time; less sensitive to other load on the machine). "
            "`scan steps`: a 10 Hz OBSTACLE_DISTANCE scan "
            "was folded into the obstacle map in that step; `replan steps` (a new plan adopted "
            "while driving) are left out of the p50/p99 and listed apart. `mean tracks`: "
            "confirmed tracks in the map (occlusion hides some of those in the sector).",
            *side,
            "Where a step's time goes (steps without a replan; `link` = reading and decoding "
            "MAVLink, heartbeats, setpoint out; `scan -> map` = scan geometry + clustering + "
            "circle fits + track association):",
            parts,
            "### Lockstep speed of the suite (`run_simulation`, avoidance static)",
            lock,
            "`sim s / CPU s` uses the process CPU time (less sensitive to other load).",
            "### Replan cost as obstacles are discovered one by one",
            replans,
            "Each obstacle in turn becomes known at the first sample of the current path from "
            "which it is inside the 120 deg x 40 m sector; the start is that sample's pose and "
            "speed. Both planners get the same request; timings are medians of interleaved "
            "runs in process CPU time. `same path`: the same gates and DP path. The next "
            "discovery uses the new path.",
        ]
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--quick", action="store_true", help="one seed, fewer repeats")
    ap.add_argument(
        "--baseline",
        metavar="DIR",
        help="also run the control-step scenarios on another checkout (e.g. `git archive REV "
        "| tar -x -C DIR`), side by side with this one",
    )
    ap.add_argument("--baseline-label", default=None, help="name of the baseline in the table")
    args = ap.parse_args()
    body = run(quick=args.quick, baseline=args.baseline, label=args.baseline_label)
    write_section("loop", "Companion control loop (bench/loop.py)", body)


if __name__ == "__main__":
    main()
