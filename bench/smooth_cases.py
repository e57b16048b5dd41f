"""Seeded random cases for the smoothing repair: obstacles near corners and cutting edges.

Each case is a route of 2-4 legs (turns of 10-150 deg, widths 8-20 m) with 1-3 circular
obstacles (radius 0.5-3 m) placed near the turning points of the route's obstacle-free
plan and near the cells' cutting edges (within 2 m of them). A case *fails* when the DP's
primitive path is clear of the grown obstacles and inside the shrunk corridor S, yet the
plan is refused in smoothing or in the final verification. A plan that is OK but whose
trajectory is not clear (judged independently with shapely) is counted as *unsafe*.

Run from the repository root::

    PYTHONPATH=$PWD .venv/bin/python bench/smooth_cases.py [--cases 500] [--seed 0]

prints the counts and writes them to ``bench/RESULTS.md`` (section "smooth_cases");
``--baseline DIR`` counts the same cases with the planner of another checkout too.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if __name__ == "__main__" and str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # (imported, the importer's path decides: see --baseline)

import numpy as np  # noqa: E402
import shapely  # noqa: E402

from companion.plan.planner import PlanRequest, PlanResult, plan_path  # noqa: E402
from companion.plan.types import Circle, Limits, PlanStatus  # noqa: E402

LIMITS = Limits(max_speed_m_s=10.0, max_tangential_accel_m_s2=3.0, max_radial_accel_m_s2=5.0)
VEHICLE_WIDTH_M = 2.0
CASES_PER_ROUTE = 5
# Reasons of a refusal after the DP found a path (smoothing or final verification).
SMOOTH_REASONS = ("the primitive path cannot be smoothed", "the smoothed path")


@dataclasses.dataclass(frozen=True)
class Case:
    """One generated case: its seed pair and the request."""

    route_seed: int
    index: int
    request: PlanRequest


@dataclasses.dataclass(frozen=True)
class Outcome:
    """What a case gave.

    ``kind``: "ok" (planned, trajectory clear), "unsafe" (planned, trajectory not clear),
    "refused" (primitive path clear, refused in smoothing / verification: the defect),
    "blocked" (refused for another reason, or the primitive path itself not clear).
    """

    kind: str
    reason: str | None
    result: PlanResult


def _route(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A route of 2-4 legs that the decomposition accepts and that does not fold."""
    from companion.plan.cells import decompose_route
    from companion.plan.route import prepare_route

    while True:
        n_legs = int(rng.integers(2, 5))
        heading = float(rng.uniform(-math.pi, math.pi))
        wp = [np.zeros(2)]
        widths = []
        for j in range(n_legs):
            if j:
                heading += float(rng.choice([-1.0, 1.0]) * math.radians(rng.uniform(10.0, 150.0)))
            length = float(rng.uniform(30.0, 60.0))
            wp.append(wp[-1] + length * np.array([math.cos(heading), math.sin(heading)]))
            widths.append(float(rng.uniform(8.0, 20.0)))
        wp = np.round(np.array(wp), 3)
        widths = np.round(np.array(widths), 3)
        legs = [shapely.LineString(wp[i : i + 2]).buffer(0.5 * widths[i]) for i in range(n_legs)]
        if any(legs[i].intersects(legs[j]) for i in range(n_legs) for j in range(i + 2, n_legs)):
            continue
        prepared = prepare_route(wp, widths, vehicle_width_m=VEHICLE_WIDTH_M, margin_m=0.25)
        if prepared.ok and decompose_route(prepared.route).ok:
            return wp, widths


def _cutting_edge_point(rng: np.random.Generator, cells) -> np.ndarray:
    """A point on a random cutting edge (a corner cell's, or a barricade)."""
    corner = [c for c in cells.cells if c.waypoint is not None]
    cell = corner[int(rng.integers(len(corner)))] if rng.random() < 0.75 or not corner else None
    if cell is None:
        cell = cells.cells[int(rng.integers(len(cells.cells)))]
        tau = float(rng.choice([0.0, 1.0]))  # a barricade
    else:
        tau = float(rng.choice([0.0, 0.25, 0.5, 0.75, 1.0, rng.uniform()]))
    el, er = cell.edge(np.array(tau))
    zeta = float(rng.uniform(-0.05, 1.05))
    return np.asarray(el + zeta * (er - el), float)


def generate(n_cases: int, seed: int = 0) -> list[Case]:
    """``n_cases`` seeded cases, ``CASES_PER_ROUTE`` obstacle sets per route."""
    out: list[Case] = []
    r = 0
    while len(out) < n_cases:
        rng = np.random.default_rng([seed, r])
        wp, widths = _route(rng)
        base = PlanRequest(
            waypoints_m=wp, widths_m=widths, limits=LIMITS, vehicle_width_m=VEHICLE_WIDTH_M
        )
        free = plan_path(base)
        if not free.ok:
            r += 1
            continue
        turning = np.asarray(free.turning_points_m, float).reshape(-1, 2)
        for j in range(CASES_PER_ROUTE):
            if len(out) >= n_cases:
                break
            obs = []
            want = int(rng.integers(1, 4))
            while len(obs) < want:
                radius = float(rng.uniform(0.5, 3.0))
                if turning.shape[0] and rng.random() < 0.5:
                    near = turning[int(rng.integers(turning.shape[0]))]
                    reach = radius + base.grow_m + 2.0
                else:
                    near = _cutting_edge_point(rng, free.cells)
                    reach = 2.0
                ang = float(rng.uniform(0.0, 2.0 * math.pi))
                d = float(rng.uniform(0.0, reach))
                c = near + d * np.array([math.cos(ang), math.sin(ang)])
                # not on the start or the goal (a refusal there says nothing of smoothing)
                clear_of = radius + base.grow_m + 0.5
                if min(np.linalg.norm(c - wp[0]), np.linalg.norm(c - wp[-1])) < clear_of:
                    continue
                obs.append(Circle((float(c[0]), float(c[1])), radius))
            out.append(Case(r, j, dataclasses.replace(base, obstacles=tuple(obs))))
        r += 1
    return out


def primitive_clear(result: PlanResult, tol_m: float = 1e-3) -> bool:
    """Is the DP's primitive path inside S and clear of the grown obstacles (shapely)?"""
    dp = result.dp
    if dp is None or dp.status is not PlanStatus.OK or result.cells is None:
        return False
    nodes = np.asarray(dp.nodes_m, float)
    line = shapely.LineString(nodes)
    if not result.cells.region.buffer(tol_m).covers(line):
        return False
    return all(
        line.distance(shapely.Point(o.center_m)) >= o.radius_m - tol_m
        for o in result.inflated_obstacles
    )


def trajectory_clear(result: PlanResult, tol_m: float = 1e-3) -> str | None:
    """Why the OK plan's trajectory is not clear (shapely, independent of ``_verify``)."""
    xy = result.trajectory.xy_m
    if xy.shape[0] < 2:
        return "fewer than two samples"
    if not np.all(np.isfinite(xy)) or not np.all(np.isfinite(result.trajectory.speed_m_s)):
        return "non-finite samples"
    region = result.cells.region
    inside = shapely.intersects_xy(region, xy[:, 0], xy[:, 1])
    if not inside.all():
        k = int(np.flatnonzero(~inside)[0])
        return f"sample {k} at {xy[k].round(3).tolist()} outside S"
    line = shapely.LineString(xy)
    for o in result.inflated_obstacles:
        gap = line.distance(shapely.Point(o.center_m)) - o.radius_m
        if gap < -tol_m:
            return f"{gap:.4f} m into the grown obstacle at {o.center_m}"
    return None


def run_case(case: Case) -> Outcome:
    res = plan_path(case.request)
    if res.ok:
        why = trajectory_clear(res)
        return Outcome("unsafe" if why else "ok", why, res)
    if res.reason and res.reason.startswith(SMOOTH_REASONS) and primitive_clear(res):
        return Outcome("refused", res.reason, res)
    return Outcome("blocked", res.reason, res)


def count(n_cases: int, seed: int, show: int = 0) -> dict:
    """Outcome counts of ``generate(n_cases, seed)`` with the planner on ``sys.path``."""
    counts = {"ok": 0, "unsafe": 0, "refused": 0, "blocked": 0, "repaired": 0}
    shown = 0
    for case in generate(n_cases, seed):
        out = run_case(case)
        counts[out.kind] += 1
        counts["repaired"] += any("shrunk" in n for n in out.result.notes)
        if out.kind in ("refused", "unsafe") and shown < show:
            shown += 1
            r = case.request
            print(f"[{out.kind}] route seed ({seed}, {case.route_seed}) case {case.index}")
            print(f"  waypoints {r.waypoints_m.tolist()}")
            print(f"  widths {r.widths_m.tolist()}")
            print(f"  obstacles {[(o.center_m, o.radius_m) for o in r.obstacles]}")
            print(f"  {out.reason}")
    return counts


_SIDE = """
import json, sys, importlib.util
sys.path.insert(0, sys.argv[1])
spec = importlib.util.spec_from_file_location("smooth_cases", sys.argv[2])
mod = sys.modules["smooth_cases"] = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)
assert mod.plan_path.__module__ == "companion.plan.planner"
print("planner from", sys.modules["companion.plan.planner"].__file__, file=sys.stderr)
print(json.dumps(mod.count(int(sys.argv[3]), int(sys.argv[4]))))
"""


def _count_in(root: str, n_cases: int, seed: int) -> dict:
    """:func:`count` with the planner of another checkout (these cases, its planner)."""
    import json
    import subprocess

    r = subprocess.run(
        [sys.executable, "-c", _SIDE, root, __file__, str(n_cases), str(seed)],
        capture_output=True,
        text=True,
        check=True,
    )
    print(r.stderr.strip().splitlines()[-1])
    return json.loads(r.stdout.strip().splitlines()[-1])


ROWS = (
    ("planned OK, trajectory clear", "ok"),
    ("  of which with a repaired corner", "repaired"),
    ("planned OK, trajectory NOT clear", "unsafe"),
    ("refused although the primitive path is clear", "refused"),
    ("refused for another reason (blocked)", "blocked"),
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--show", type=int, default=5, help="print this many refused cases")
    ap.add_argument(
        "--baseline",
        metavar="DIR",
        help="also count with the planner of another checkout (e.g. `git archive REV | tar -x -C DIR`)",
    )
    ap.add_argument("--no-write", action="store_true", help="do not update bench/RESULTS.md")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    counts = count(args.cases, args.seed, show=args.show)
    t1 = time.perf_counter()
    sides = {"this tree": counts}
    if args.baseline:
        sides = {
            f"before ({Path(args.baseline).name})": _count_in(args.baseline, args.cases, args.seed)
        } | sides
    headers = [f"of {args.cases} cases (seed {args.seed})", *sides]
    rows = [[name, *(str(c[key]) for c in sides.values())] for name, key in ROWS]
    for row in [headers, *rows]:
        print(f"{row[0]:48s}" + "".join(f"{v:>22s}" for v in row[1:]))
    print(f"this tree: {t1 - t0:.1f} s")
    if not args.no_write:
        from bench._results import markdown_table, write_section

        table = markdown_table(headers, rows)
        cmd = f"bench/smooth_cases.py --cases {args.cases} --seed {args.seed}"
        if args.baseline:
            cmd += f" --baseline {Path(args.baseline).name}"
        write_section(
            "smooth_cases",
            "Smoothing repair: random obstacles near corners and cutting edges (bench/smooth_cases.py)",
            f"`{cmd}`: routes of 2-4 legs (turns 10-150 deg, widths 8-20 m), 1-3 obstacles "
            "(radius 0.5-3 m) near the obstacle-free plan's turning points and within 2 m of "
            "the cells' cutting edges. *Refused although the primitive path is clear*: the "
            "DP's path is inside S and clear of the grown obstacles (shapely), yet the plan "
            "was refused in smoothing or verification.\n\n" + table,
        )
    return 1 if counts["refused"] or counts["unsafe"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
