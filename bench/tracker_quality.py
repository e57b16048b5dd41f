"""How well the obstacle map tracks the held-out worlds' movers, against the simulator's truth.

The held-out collision counts are noisy: a change to the tracker moves 20-30 runs each
way of 1020, so a gain of a few runs cannot be seen (bench/heldout.py). These figures
are the tracker's own, averaged over every mover of every world, and move much less
from run to run: a low-noise proxy to steer tracker changes by, before the collision
counts judge them.

Per class, over hybrid runs of the 510 held-out worlds (``companion.simulate``'s
``moving_obstacles`` report: a track is a mover's when its centre is within the
mover's radius + 2 m of the mover's true centre):

* movers, and the share of them ever seen, and ever judged moving;
* the delay from first sight to "moving", p50 and p90, s;
* the RMS error of the tracks' velocity while judged moving, p50 and p90 over movers, m/s;
* phantom movers: track-seconds per run of tracks judged moving with no true mover
  within its radius + 2 m (pieces of walls of posts, mostly), s.

    python bench/tracker_quality.py [--jobs 2] [--seed S] [--set SEC.FIELD=VALUE]
                                    [--no-write]

Writes the section "Tracker quality" of bench/RESULTS.md unless ``--no-write``.
"""

from __future__ import annotations

import argparse
import sys
import time
from multiprocessing import Pool
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != REPO / "bench"]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from bench._results import markdown_table, write_section  # noqa: E402

_GATE_M = 2.0  # as companion.simulate's mover statistics


class PhantomClock:
    """Track-seconds of moving tracks with no true mover near them.

    Called with each step's time and tracks; the time since the previous call counts
    for each phantom of the previous call (so one call per distinct time).
    """

    def __init__(self, positions_at, radii_m, moving):
        self.positions_at = positions_at
        self.radii_m = np.asarray(radii_m, float)
        self.moving = np.asarray(moving, bool)
        self.track_s = 0.0
        self._last: tuple[float, int] | None = None

    def phantoms(self, t_s: float, tracks) -> int:
        """How many of ``tracks`` are judged moving with no true mover within its radius
        plus 2 m of their centre at ``t_s``."""
        mine = [o for o in tracks if o.is_moving]
        if not mine:
            return 0
        if not self.moving.any():
            return len(mine)
        pos = self.positions_at(t_s)[self.moving]
        reach = self.radii_m[self.moving] + _GATE_M
        c = np.array([o.center_m for o in mine], float)
        d = np.hypot(c[:, None, 0] - pos[None, :, 0], c[:, None, 1] - pos[None, :, 1])
        return int((~(d <= reach[None, :]).any(axis=1)).sum())

    def observe(self, t_s: float, tracks) -> None:
        if self._last is not None:
            t0, n0 = self._last
            if t_s <= t0:
                return
            self.track_s += n0 * (t_s - t0)
        self._last = (t_s, self.phantoms(t_s, tracks))


def run_one(job: tuple[str, str, int | None, list]) -> dict:
    """One hybrid run of a world: the map's mover statistics and its phantom movers."""
    set_name, path, seed, sets = job
    import logging

    logging.getLogger("companion").setLevel(logging.ERROR)
    from companion.mission.scenario import load_scenario
    from companion.runs.sweep import override_configs
    from companion.simulate import run_simulation
    from sitl.world import ObstacleField

    scenario = load_scenario(path)
    config = override_configs(sets)[0][1]
    world = ObstacleField(scenario.obstacles)
    clock = PhantomClock(
        world.positions_at, world.radii_m, [s.is_moving for s in scenario.obstacles]
    )

    def inject(app):
        own = app.obstacle_map.obstacles

        def obstacles(now_s: float, **kw):
            out = own(now_s, **kw)
            if not kw:
                clock.observe(now_s, out)
            return out

        app.obstacle_map.obstacles = obstacles

    rep = run_simulation(scenario, config, seed=seed, inject=inject).report
    return {
        "set": set_name,
        "name": scenario.name,
        "movers": rep["moving_obstacles"],
        "phantom_s": clock.track_s,
        "collisions": int(rep["collisions"]),
    }


def table(rows: list[dict]) -> str:
    """Per class and in all: the figures listed in the module notes."""
    from bench.moving import class_of

    def pct(xs, q):
        return round(float(np.percentile(xs, q)), 2) if xs else "-"

    headers = [
        "class",
        "worlds",
        "movers",
        "seen",
        "judged moving",
        "delay to moving p50 s",
        "p90 s",
        "velocity error RMS p50 m/s",
        "p90 m/s",
        "phantom movers s per run",
    ]
    body = []
    classes = sorted({class_of(r["name"]) for r in rows})
    for c in [*classes, None]:
        rs = [r for r in rows if c is None or class_of(r["name"]) == c]
        ms = [m for r in rs for m in r["movers"]]
        seen = [m for m in ms if m["first_seen_s"] is not None]
        delay = [m["delay_to_moving_s"] for m in ms if m["delay_to_moving_s"] is not None]
        err = [m["velocity_error_rms_m_s"] for m in ms if m["velocity_error_rms_m_s"] is not None]
        body.append(
            [
                c or "**all**",
                len(rs),
                len(ms),
                f"{len(seen) / max(len(ms), 1):.0%}",
                f"{len(delay) / max(len(seen), 1):.0%}",
                pct(delay, 50),
                pct(delay, 90),
                pct(err, 50),
                pct(err, 90),
                round(float(np.mean([r["phantom_s"] for r in rs])), 2) if rs else "-",
            ]
        )
    return markdown_table(headers, body)


def main(argv=None) -> int:
    from bench.heldout import AVOID_SECTION, GEN_SEEDS, _parse_sets, world_sets

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=None, help="simulator seed (default: each world's)")
    ap.add_argument("--cache", type=Path, default=REPO / "out" / "heldout")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    sets = _parse_sets(args.set)
    worlds = world_sets(args.cache, GEN_SEEDS, 40, 30)
    jobs = [(s, str(p), args.seed, sets) for s, p in worlds]
    t0 = time.perf_counter()
    with Pool(args.jobs) as pool:
        rows = pool.map(run_one, jobs, chunksize=1)
    wall = time.perf_counter() - t0
    body = table(rows) + (
        f"\n\n{len(worlds)} held-out worlds of bench/heldout.py, hybrid, simulator seed "
        + ("each world's own" if args.seed is None else str(args.seed))
        + (f", with `--set {' --set '.join(args.set)}`" if args.set else "")
        + f"; {len(rows)} runs in {wall:.0f} s wall on {args.jobs} processes "
        f"({sum(r['collisions'] > 0 for r in rows)} of them collided)."
    )
    if args.no_write:
        print(body)
    else:
        write_section(
            "tracker_quality",
            "Tracker quality on the held-out worlds (bench/tracker_quality.py)",
            body,
            level=3,
            parent=AVOID_SECTION,
        )
        print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
