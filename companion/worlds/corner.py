"""The corner class of static worlds: an obstacle on the centre line just past a corner.

The situation of a collision found on a held-out scenario: the rover comes
through a 20-40 degree corner of a corridor at full speed, and an obstacle
stands on the centre line 15-25 m past the corner, leaving a gap of 2-3 m on
each side once it is grown by the body and the safety margin (and the corridor
shrunk by the same). The obstacle is hidden by the corner until late, and a
refit of its circle as more of it is seen may block the path the rover is on.

:func:`corner_scenario` makes one such world from a seed (the geometry is drawn
from the seed, so a set of seeds is a set of geometries). ``python -m
companion.worlds.corner --out DIR --count N`` writes them as scenario TOML.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from companion.mission.scenario import Scenario, VehicleSpec, parse_scenario

__all__ = ["corner_scenario", "corner_table", "main"]

# the planner's default safety margin beyond half the body width, m
_SAFETY_MARGIN_M = 0.25


def corner_table(seed: int, vehicle: VehicleSpec | None = None) -> dict:
    """The scenario of seed ``seed`` as a TOML-shaped table.

    Drawn from ``numpy.random.default_rng(1000 + seed)``: the corner's turn
    (20-40 deg, left or right), the obstacle's distance past the corner along
    the second leg (15-25 m), its radius (2-3 m) and the grown gap each side
    (2-3 m); the corridor's width follows from them:
    ``width = 2 (grow + gap + radius + grow)`` with ``grow`` half the body width
    plus the safety margin. The first leg is 120 m long, so the rover arrives
    at its top speed; the second 80 m.
    """
    v = vehicle if vehicle is not None else VehicleSpec()
    rng = np.random.default_rng(1000 + int(seed))
    turn = math.radians(rng.uniform(20.0, 40.0)) * float(rng.choice([-1.0, 1.0]))
    past_m = float(rng.uniform(15.0, 25.0))
    gap_m = float(rng.uniform(2.0, 3.0))
    radius_m = float(rng.uniform(2.0, 3.0))
    grow = 0.5 * v.width_m + _SAFETY_MARGIN_M
    width = 2.0 * (grow + gap_m + radius_m + grow)
    # six decimals, as the TOML files keep them (a written world is the same world)
    width = round(width, 6)
    radius_m = round(radius_m, 6)
    w1 = np.array([120.0, 0.0])
    d = np.array([math.cos(turn), math.sin(turn)])
    w2 = np.round(w1 + 80.0 * d, 6)
    c = np.round(w1 + past_m * d, 6)
    return {
        "name": f"corner-{seed:03d}",
        "description": (
            f"obstacle r={radius_m:.2f} m on the centre line {past_m:.1f} m past a "
            f"{math.degrees(turn):+.0f} deg corner of a {width:.1f} m corridor "
            f"(grown gap {gap_m:.2f} m each side)"
        ),
        "seed": int(seed),
        "origin": {"lat_deg": 37.0, "lon_deg": -122.0},
        "mission": {
            "waypoints_m": [[0.0, 0.0], [float(w1[0]), float(w1[1])], [float(w2[0]), float(w2[1])]],
            "widths_m": [width, width],
        },
        "vehicle": {
            "width_m": v.width_m,
            "length_m": v.length_m,
            "max_speed_m_s": v.max_speed_m_s,
            "max_tangential_accel_m_s2": v.max_tangential_accel_m_s2,
            "max_radial_accel_m_s2": v.max_radial_accel_m_s2,
        },
        "obstacles": [
            {"kind": "static", "center_m": [float(c[0]), float(c[1])], "radius_m": radius_m}
        ],
        "time_limit_s": 60.0,
    }


def corner_scenario(seed: int, vehicle: VehicleSpec | None = None) -> Scenario:
    """One corner world (see :func:`corner_table`)."""
    return parse_scenario(corner_table(seed, vehicle), source=f"corner seed {seed}")


def _toml(table: dict) -> str:
    def val(x):
        if isinstance(x, str):
            return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(x, bool):
            return "true" if x else "false"
        if isinstance(x, list | tuple):
            return "[" + ", ".join(val(y) for y in x) + "]"
        if isinstance(x, float):
            return repr(round(x, 6))
        return str(x)

    lines, tables = [], []
    for k, v in table.items():
        if isinstance(v, dict) or isinstance(v, list) and v and isinstance(v[0], dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {val(v)}")
    for k, v in tables:
        rows = v if isinstance(v, list) else [v]
        for row in rows:
            lines.append("")
            lines.append(f"[[{k}]]" if isinstance(v, list) else f"[{k}]")
            lines.extend(f"{kk} = {val(vv)}" for kk, vv in row.items())
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m companion.worlds.corner",
        description="Write corner worlds (an obstacle on the centre line past a corner) as TOML.",
    )
    ap.add_argument("--out", type=Path, required=True, help="directory to write into")
    ap.add_argument("--count", type=int, default=30, help="how many (seeds 0..count-1)")
    ap.add_argument("--first-seed", type=int, default=0)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for seed in range(args.first_seed, args.first_seed + args.count):
        table = corner_table(seed)
        corner_scenario(seed)  # validated like a file
        (args.out / f"{table['name']}.toml").write_text(_toml(table))
    print(f"wrote {args.count} corner worlds to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
