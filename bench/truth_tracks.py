"""Is the held-out gap perception or decision? Hybrid driven on the simulator's truth.

A diagnostic, not a mode a user runs: the companion's obstacle map is bypassed in-process
(the scans are still folded, and then ignored) and the planners are handed the truth.

* ``map``: the companion as shipped (its obstacle map, from the 72 OBSTACLE_DISTANCE rays).
* ``velocity``: the map's own tracks (where, how big, which exist), each given the true
  velocity and moving / static of the true obstacle whose edge is within 1.5 m of its
  centre (the rest as the map has them): what the velocity estimate and the moving
  classification cost.
* ``classify``: as ``velocity``, but only moving / static is the truth's (each track keeps
  the map's velocity estimate, and the static planner sees a true mover's track as moving
  from its first scan): what the delay to "moving", and the wall pieces taken for movers,
  cost.
* ``speed``: as ``velocity``, but only the velocity of the tracks the map calls moving is
  the truth's (moving / static as the map has it): what the velocity error costs.
* ``sector``: the truth of each obstacle while any of it is inside the sensor's sector and
  range (seen from the companion's own pose estimate; the ORCA peer's
  :class:`bench.orca_peer.SensorMemory`), exact position, radius and velocity;
  out of it, a static obstacle is kept where it was last seen, a moving one carried on at its
  last velocity for ``obstacles.moving_out_of_view_ttl_s`` and then forgotten, as the map
  does. What is left is the field of view: no noise, no segmentation, no tracking lag.
* ``visible``: as ``sector``, but an obstacle counts as seen only in a scan that has a
  return from it (a return within 0.25 m of its edge): hidden behind a post or another
  mover, it is not seen, as the sensor would not see it. What is left is what the
  sensor can see at all.
* ``exact``: every obstacle, everywhere, at every step (the knowledge ORCA's ``orca-exact``
  peer has in bench/avoid.py). A moving obstacle is moving from the start.

Obstacles of the scenario's ``moving`` kinds are ``is_moving`` at their true speed; the
others are static. Collisions of ``exact`` are the decision layer's alone.

    python bench/truth_tracks.py [--jobs 2] [--seed S] [--moving-ttl-s T] [--no-write]
                                 [--modes map,velocity,classify,speed,sector,visible,exact]

Runs the held-out worlds of bench/heldout.py (generated into out/heldout if missing) at
each world's own simulator seed (``--seed`` for another); prints per class and writes the
section "Hybrid on the simulator's truth" of bench/RESULTS.md unless ``--no-write``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from multiprocessing import Pool
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != REPO / "bench"]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from bench._results import markdown_table, write_section  # noqa: E402

MODES = ("map", "velocity", "classify", "speed", "sector", "visible", "exact")
_HIT_M = 0.25  # visible: a return this near an obstacle's edge is a return from it
_MATCH_M = 1.5  # velocity: a track is the true obstacle whose edge is this near its centre


def truth_injector(scenario, mode: str, moving_ttl_s: float):
    """``inject`` for :func:`companion.simulate.run_simulation`: the map's answers replaced."""
    from bench.orca_peer import SensorMemory
    from companion.estimate.obstacles import TrackedObstacle
    from sitl.world import ObstacleField

    world = ObstacleField(scenario.obstacles)
    moving = np.array([s.is_moving for s in scenario.obstacles], bool)
    radii = world.radii_m

    def inject_velocity(app):
        own = app.obstacle_map.obstacles

        def obstacles(now_s: float):
            pos = world.positions_at(now_s)
            vel = world.velocities_at(now_s)
            out = []
            for o in own(now_s):
                d = np.hypot(pos[:, 0] - o.center_m[0], pos[:, 1] - o.center_m[1]) - radii
                i = int(np.argmin(d)) if d.size else -1
                if i < 0 or d[i] > _MATCH_M:
                    out.append(o)  # nothing true there: the map's own
                    continue
                v = (float(vel[i, 0]), float(vel[i, 1])) if moving[i] else (0.0, 0.0)
                if mode == "classify":
                    out.append(dataclasses.replace(o, is_moving=bool(moving[i])))
                elif mode == "speed":
                    out.append(dataclasses.replace(o, velocity_m_s=v) if o.is_moving else o)
                else:
                    out.append(dataclasses.replace(o, velocity_m_s=v, is_moving=bool(moving[i])))
            return out

        app.obstacle_map.obstacles = obstacles

    if mode in ("velocity", "classify", "speed"):
        return inject_velocity

    def inject(app):
        # what the ORCA peer's ``sensor`` mode knows, with the map's memory: a post kept
        # where it was seen, a mover carried on for ``moving_ttl_s``
        memory = SensorMemory(
            scenario.sensor.range_m,
            scenario.sensor.fov_deg,
            np.where(moving, moving_ttl_s, np.inf),
            radii_m=radii,
        )
        first_seen: dict[int, float] = {}
        seen_now = {"t_s": -math.inf, "mask": np.zeros(len(world), bool)}
        if mode == "visible":
            fold = app.obstacle_map.update

            def update(points, **kw):
                # which obstacles the scan has a return from (at the scan's own time)
                hits = points.hits_m
                mask = np.zeros(len(world), bool)
                if hits.shape[0] and len(world):
                    c = world.positions_at(points.t_s)
                    d = np.hypot(hits[:, None, 0] - c[None, :, 0], hits[:, None, 1] - c[None, :, 1])
                    mask = (np.abs(d - radii[None, :]) <= _HIT_M).any(axis=0)
                seen_now.update(t_s=float(points.t_s), mask=mask)
                return fold(points, **kw)

            app.obstacle_map.update = update

        def obstacles(now_s: float):
            pos = world.positions_at(now_s)
            vel = world.velocities_at(now_s)
            if mode == "exact":
                known = {i: (pos[i], vel[i]) for i in range(len(world))}
                last = dict.fromkeys(known, now_s)
            else:
                est = app.filter.predicted(now_s)
                if not est.initialized:
                    return []
                visible = None
                if mode == "visible":
                    # the latest scan's returns (none yet, or none for a while: nothing seen)
                    fresh = now_s - seen_now["t_s"] <= 0.25
                    visible = seen_now["mask"] if fresh else np.zeros(len(world), bool)
                known = memory.update(
                    now_s, est.x_m, est.y_m, est.heading_rad, pos, vel, visible=visible
                )
                last = memory.last_seen_s
            out = []
            for i, (c, v) in sorted(known.items()):
                first_seen.setdefault(i, now_s)
                out.append(
                    TrackedObstacle(
                        track_id=i + 1,
                        center_m=(float(c[0]), float(c[1])),
                        radius_m=float(radii[i]),
                        velocity_m_s=(float(v[0]), float(v[1])) if moving[i] else (0.0, 0.0),
                        is_moving=bool(moving[i]),
                        first_seen_s=first_seen[i],
                        last_seen_s=last[i],
                        n_hits=10,
                        center_sigma_m=0.0,
                        radius_sigma_m=0.0,
                        moving_since_s=first_seen[i] if moving[i] else None,
                    )
                )
            return out

        app.obstacle_map.obstacles = obstacles

    return inject


def run_one(job: tuple[str, str, str, int | None, float | None]) -> dict:
    """One hybrid run of world ``path`` with the obstacles of ``mode`` (a moving obstacle
    out of view kept ``moving_ttl_s``; None: as long as the map keeps it)."""
    set_name, path, mode, seed, moving_ttl_s = job
    import logging

    logging.getLogger("companion").setLevel(logging.ERROR)
    from companion.config import Config
    from companion.mission.scenario import load_scenario
    from companion.simulate import run_simulation

    scenario = load_scenario(path)
    config = Config()
    inject = (
        None
        if mode == "map"
        else truth_injector(
            scenario,
            mode,
            config.obstacles.moving_out_of_view_ttl_s if moving_ttl_s is None else moving_ttl_s,
        )
    )
    t0 = time.perf_counter()
    rep = run_simulation(scenario, config, seed=seed, inject=inject).report
    return {
        "set": set_name,
        "name": scenario.name,
        "mode": mode,
        "collisions": int(rep["collisions"]),
        "reached_goal": bool(rep["reached_goal"]),
        "goal_time_s": rep["goal_time_s"],
        "excursion_m": float(rep.get("max_corridor_excursion_m") or 0.0),
        "wall_s": time.perf_counter() - t0,
    }


def table(rows: list[dict], modes) -> str:
    from bench.moving import class_of

    classes = sorted({class_of(r["name"]) for r in rows})
    headers = ["class", "worlds"] + [f"collide, {m}" for m in modes]
    headers += [f"goal missed, {m}" for m in modes]
    body = []
    for c in [*classes, None]:
        rs = [r for r in rows if c is None or class_of(r["name"]) == c]
        by = {m: [r for r in rs if r["mode"] == m] for m in modes}
        body.append(
            [c or "**all**", len(by[modes[0]])]
            + [sum(r["collisions"] > 0 for r in by[m]) for m in modes]
            + [sum(not r["reached_goal"] for r in by[m]) for m in modes]
        )
    return markdown_table(headers, body)


def main(argv=None) -> int:
    from bench.heldout import AVOID_SECTION, GEN_SEEDS, world_sets

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--seed", type=int, default=None, help="simulator seed (default: each world's)")
    ap.add_argument("--cache", type=Path, default=REPO / "out" / "heldout")
    ap.add_argument(
        "--moving-ttl-s",
        type=float,
        default=None,
        help="sector: a moving obstacle out of view is kept this long (default: as the map)",
    )
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    for m in modes:
        if m not in MODES:
            raise SystemExit(f"--modes: unknown mode {m!r} (known: {', '.join(MODES)})")
    worlds = world_sets(args.cache, GEN_SEEDS, 40, 30)
    jobs = [(s, str(p), m, args.seed, args.moving_ttl_s) for m in modes for s, p in worlds]
    t0 = time.perf_counter()
    with Pool(args.jobs) as pool:
        rows = pool.map(run_one, jobs, chunksize=1)
    wall = time.perf_counter() - t0
    body = table(rows, modes) + (
        f"\n\n{len(worlds)} held-out worlds of bench/heldout.py, hybrid, simulator seed "
        f"{'each world' + chr(39) + 's own' if args.seed is None else args.seed}"
        + (
            f", moving obstacles out of view kept {args.moving_ttl_s:g} s"
            if args.moving_ttl_s
            else ""
        )
        + f"; {len(rows)} runs in {wall:.0f} s wall on {args.jobs} processes. Collided: "
        + "; ".join(
            f"{m}: "
            + (
                ", ".join(
                    f"{r['set']}/{r['name']}" for r in rows if r["mode"] == m and r["collisions"]
                )
                or "none"
            )
            for m in modes
        )
        + "."
    )
    if args.no_write:
        print(body)
    else:
        write_section(
            "truth",
            "Hybrid on the simulator's truth (bench/truth_tracks.py)",
            body,
            level=3,
            parent=AVOID_SECTION,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
