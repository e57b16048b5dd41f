"""Safe stop, before and after: refits that block the path, failed replans, stops at speed.

Runs the static suite (every static scenario shipped) and the corner reproduction
set (:mod:`companion.worlds.corner`, an obstacle on the centre line past a corner)
through the lockstep simulation, on this checkout and, with ``--baseline DIR``, on
another checkout side by side (one process per checkout and scenario list,
interleaved). The same instrumentation measures both: it wraps the static
backend's methods from the outside (so a checkout without the counters is
counted the same way):

* refit blocks: times the current path was found blocked by a track that the
  path had been planned around (its circle grew or moved onto the path);
* failed replans: plan attempts that returned no path;
* stops while moving: stop episodes begun at more than 0.3 m/s;
* collisions, minimum clearance (the simulator's truth), goal time.

``python bench/safe_stop.py [--baseline DIR] [--seeds 32]`` prints the table and
writes it to bench/RESULTS.md (section ``safe_stop``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORNER = ROOT / "companion" / "worlds" / "corner.py"
sys.path.insert(0, str(Path(__file__).parent))

WORKER = r"""
import json, sys
from pathlib import Path
root = Path(sys.argv[1]); which = sys.argv[2]; seeds = int(sys.argv[3])
sys.path.insert(0, str(root))
from companion.config import Config
from companion.mission.scenario import ObstacleKind, load_scenario
from companion.simulate import run_simulation
from companion.supervisor import StaticPlannerBackend
from companion.plan.planner import blocking_obstacles
# the corner worlds of this checkout, loaded by path, so that a baseline without
# companion.worlds runs the very same geometries (the module needs only the scenario format)
import importlib.util
spec = importlib.util.spec_from_file_location("corner_worlds", sys.argv[4])
mod = importlib.util.module_from_spec(spec); spec.loader.exec_module(mod)
corner_scenario = mod.corner_scenario

def instrument(app):
    b = app.static_backend
    n = {"refit_blocks": 0, "failed_replans": 0, "stops_while_moving": 0}
    state = {"planned": frozenset(), "view": None, "stopping": False, "version": 0, "counted": set()}
    step, adopt, blocked = b.step, b._adopt, b._blocked_reason
    def step_(view):
        state["view"] = view
        d = step(view)
        moving = view.estimate.speed_m_s > 0.3
        if d.stop_reason is not None and not d.done and moving and not state["stopping"]:
            n["stops_while_moving"] += 1
        state["stopping"] = d.stop_reason is not None and not d.done
        return d
    def adopt_(t, result, circles):
        ok = adopt(t, result, circles)
        if result.ok:
            state["planned"] = frozenset(o.track_id for o in state["view"].obstacles)
            state["version"] += 1
        else:
            n["failed_replans"] += 1
        return ok
    def blocked_(circles):
        why = blocked(circles)
        if why == "an obstacle blocks the path" and b.result is not None:
            prog = b.tracker.last_progress
            s = prog.s_m if prog is not None else 0.0
            obs = state["view"].obstacles
            hit = blocking_obstacles(b.result, circles, from_s_m=s)
            refit = {obs[i].track_id for i in hit if i < len(obs) and obs[i].track_id in state["planned"]}
            new = {(state["version"], i) for i in refit} - state["counted"]
            if new:  # once per adopted path and track
                n["refit_blocks"] += 1
                state["counted"] |= new
        return why
    b.step, b._adopt, b._blocked_reason = step_, adopt_, blocked_
    app._bench = n

def run(scenario):
    apps = []
    rep = run_simulation(scenario, Config(), avoidance="hybrid", inject=lambda a: (instrument(a), apps.append(a))).report
    return dict(scenario=scenario.name, collisions=rep["collisions"], reached=rep["reached_goal"],
                goal_s=rep["goal_time_s"], clearance=rep["min_clearance_m"], **apps[0]._bench)

if which == "horizon":
    import dataclasses
    from companion.supervisor import SupervisorParams
    scen = [load_scenario(p) for p in sorted((root / "configs" / "scenarios").glob("*.toml"))]
    scen = [s for s in scen if all(o.kind is ObstacleKind.STATIC for o in s.obstacles)]
    for s in scen:
        row = {"scenario": s.name}
        for on in (True, False):
            cfg = dataclasses.replace(Config(), supervisor=SupervisorParams(sensing_horizon=on))
            rep = run_simulation(s, cfg, avoidance="hybrid").report
            row["on" if on else "off"] = rep["goal_time_s"]
        print(json.dumps(row), flush=True)
    raise SystemExit(0)
if which == "static":
    scen = [load_scenario(p) for p in sorted((root / "configs" / "scenarios").glob("*.toml"))]
    scen = [s for s in scen if all(o.kind is ObstacleKind.STATIC for o in s.obstacles)]
else:
    scen = [corner_scenario(k) for k in range(seeds)]
for s in scen:
    print(json.dumps(run(s)), flush=True)
"""


def _inject_supported(root: Path) -> bool:
    return "inject" in (root / "companion" / "simulate.py").read_text()


def _run(root: Path, which: str, seeds: int) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=str(root))
    out = subprocess.run(
        [sys.executable, "-c", WORKER, str(root), which, str(seeds), str(CORNER)],
        env=env,
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
    )
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]


def _summary(rows: list[dict]) -> list[object]:
    goal = [r["goal_s"] for r in rows if r["goal_s"] is not None]
    clear = [r["clearance"] for r in rows if r["clearance"] is not None]
    return [
        len(rows),
        sum(r["collisions"] > 0 for r in rows),
        sum(bool(r["reached"]) for r in rows),
        sum(r["refit_blocks"] for r in rows),
        sum(r["failed_replans"] for r in rows),
        sum(r["stops_while_moving"] for r in rows),
        min(clear) if clear else float("nan"),
        statistics.median(clear) if clear else float("nan"),
        sum(goal),
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", type=Path, help="another checkout to measure side by side")
    ap.add_argument("--baseline-label", default=None)
    ap.add_argument("--seeds", type=int, default=32, help="corner worlds (seeds 0..N-1)")
    args = ap.parse_args(argv)
    sides = [("after", ROOT)]
    if args.baseline is not None:
        base = args.baseline.resolve()
        if not _inject_supported(base):
            sys.exit(f"{base}: companion/simulate.py has no inject hook; cannot instrument it")
        sides.insert(0, (args.baseline_label or "before", base))
    headers = [
        "code",
        "set",
        "runs",
        "runs with collision",
        "goal reached",
        "refit blocks",
        "failed replans",
        "stops while moving",
        "min clearance m",
        "median min clearance m",
        "sum of goal times s",
    ]
    rows, per = [], {}
    for which in ("static", "corner"):
        for label, root in sides:  # interleaved: before, after per set
            got = _run(root, which, args.seeds)
            per[(label, which)] = got
            rows.append([label, which, *_summary(got)])
    from _results import markdown_table, write_section

    body = markdown_table(headers, rows)
    horizon = _run(ROOT, "horizon", args.seeds)
    body += (
        "\n\nThe sensing-horizon rule's cost (this checkout, static suite, goal time s):\n\n"
        + markdown_table(
            ["scenario", "horizon off", "horizon on", "change"],
            [
                [h["scenario"], h["off"], h["on"], f"{(h['on'] - h['off']) / h['off']:+.2%}"]
                for h in horizon
            ],
        )
    )
    if len(sides) == 2:
        lines = ["", "Goal time per static scenario (before -> after, s):", ""]
        for a, b in zip(per[(sides[0][0], "static")], per[("after", "static")], strict=True):
            lines.append(f"- {a['scenario']}: {a['goal_s']} -> {b['goal_s']}")
        body += "\n" + "\n".join(lines)
    body += (
        f"\n\n`python bench/safe_stop.py --seeds {args.seeds}"
        + (" --baseline DIR" if len(sides) == 2 else "")
        + "`: lockstep, `--avoidance hybrid`, default config; the corner set is "
        f"seeds 0-{args.seeds - 1} of `companion.worlds.corner`."
    )
    write_section("safe_stop", "Safe stop: before and after (static suite, corner worlds)", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
