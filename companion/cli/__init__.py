"""The ``companion`` command line: ``companion plan ...`` (and the subcommands others add).

Every subcommand is a :class:`Command`: a name, a one-line help, a function adding its
arguments to an ``argparse`` parser and a function running it and returning the exit
code. :data:`COMMANDS` lists them; a subcommand living in another module plugs in by
adding a ``"module:attribute"`` entry to :data:`PLUGINS` (imported only when the
command line is parsed, so a broken plugin does not break ``companion plan``).

Exit codes: 0 success; 2 a task that cannot be done (invalid input, unreadable file,
infeasible plan), with a message a person understands on stderr and no traceback.

``companion plan SCENARIO_OR_MISSION``
    Input: a scenario TOML (``configs/scenarios/*.toml``) or a mission file a ground
    station wrote (QGC WPL 110, QGC ``.plan``, DARPA RDDF; see
    :mod:`companion.mission.files`). For a scenario, ``plan`` plans around *all* of the
    scenario's obstacles as if known, at their positions at t = 0 (moving ones frozen
    there). In simulation the same obstacles are unknown to the vehicle until its
    sensor sees them; ``plan`` answers the question "what path would you take if you
    knew them". ``--obstacles FILE`` (a TOML file of ``[[obstacles]]`` tables, as in a
    scenario) replaces them; a mission file has none unless given so. The vehicle is
    the scenario's ``[vehicle]`` table for a scenario and the config's ``[vehicle]``
    for a mission file; planner parameters come from the config's ``[planner]``,
    then ``--weights`` overrides the three cost weights.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from companion.mission.scenario import ObstacleSpec
from companion.settings import build, load_toml

__all__ = ["Command", "COMMANDS", "PLUGINS", "CliError", "main", "build_parser"]


class CliError(Exception):
    """A task the command cannot do; the message is shown as is, the exit code is 2."""


@dataclasses.dataclass(frozen=True)
class Command:
    """One subcommand of ``companion``."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


# ---------------------------------------------------------------------------
# companion plan
# ---------------------------------------------------------------------------


def _add_plan_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "input",
        metavar="SCENARIO_OR_MISSION",
        help="scenario TOML, or a mission file (QGC WPL 110, QGC .plan, DARPA RDDF)",
    )
    p.add_argument(
        "--obstacles",
        metavar="FILE",
        help="TOML with [[obstacles]] tables; replaces the scenario's obstacles",
    )
    p.add_argument(
        "--config", metavar="FILE", help="companion config TOML ([vehicle], [planner], [mission])"
    )
    p.add_argument(
        "--weights",
        metavar="CL,CC,CK",
        help="cost weights of length, clearance and curvature, e.g. 1,0,0",
    )
    p.add_argument("--out", metavar="plan.json", help="write the plan as JSON here")
    p.add_argument("--plot", metavar="plan.png", help="draw the plan here (PNG)")


def _parse_weights(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise CliError(f"--weights: expected three numbers CL,CC,CK, got {text!r}")
    try:
        w = tuple(float(x) for x in parts)
    except ValueError:
        raise CliError(f"--weights: expected three numbers CL,CC,CK, got {text!r}") from None
    if not all(math.isfinite(x) and x >= 0 for x in w):
        raise CliError(f"--weights: each weight must be a finite number >= 0, got {text!r}")
    if sum(w) <= 0:
        raise CliError("--weights: at least one weight must be > 0")
    return w  # type: ignore[return-value]


@dataclasses.dataclass(frozen=True)
class ObstacleFile:
    """An ``--obstacles`` file: ``[[obstacles]]`` tables as in a scenario."""

    obstacles: tuple[ObstacleSpec, ...] = ()


def _load_obstacles(path: str):
    data = load_toml(path)
    for i, ob in enumerate(data.get("obstacles", []) if isinstance(data, dict) else []):
        if not isinstance(ob, dict):
            raise CliError(f"{path}: obstacles[{i}]: must be a table")
    return build(ObstacleFile, data, source=str(path)).obstacles


def _is_scenario(path: Path) -> bool:
    if path.suffix.lower() == ".toml":
        return True
    try:
        head = path.read_text(errors="replace")[:4096]
    except OSError:
        return False
    return "[mission]" in head and "waypoints_m" in head


def load_plan_request(args: argparse.Namespace):
    """The :class:`~companion.plan.planner.PlanRequest` a ``plan`` command line asks for.

    Returns ``(request, name)``. Raises ``SettingsError``, ``MissionError`` or
    :class:`CliError` (all turned into exit code 2 by :func:`main`).
    """
    from companion.config import load_config
    from companion.plan.planner import PlanRequest
    from companion.plan.types import Circle, Limits, Pose

    config = load_config(args.config)
    path = Path(args.input)
    if not path.exists():
        raise CliError(f"{path}: no such file")
    if path.is_dir():
        raise CliError(f"{path}: is a directory, expected a scenario or mission file")
    start = None
    goal_speed = 0.0
    if _is_scenario(path):
        from companion.mission.scenario import load_scenario

        scenario = load_scenario(path)
        name = scenario.name
        vehicle = scenario.vehicle
        waypoints = [list(w) for w in scenario.mission.waypoints_m]
        widths = list(scenario.mission.widths_m)
        obstacles = scenario.obstacles
        goal_speed = scenario.mission.goal_speed_m_s
        if len(waypoints) >= 2:
            start = Pose(
                *scenario.mission.start_xy_m,
                scenario.mission.start_heading_enu_rad,
                0.0,
            )
    else:
        from companion.mission.files import load_mission, mission_to_local

        mission = load_mission(path, default_width_m=config.mission.default_width_m)
        local = mission_to_local(mission)
        name = path.stem
        vehicle = config.vehicle
        waypoints = np.asarray(local.waypoints_m, float).tolist()
        widths = np.asarray(local.widths_m, float).tolist()
        obstacles = ()
    if args.obstacles:
        obstacles = _load_obstacles(args.obstacles)
    params = config.planner
    if args.weights:
        params = params.with_weights(*_parse_weights(args.weights))
    circles = tuple(
        Circle(tuple(map(float, o.position_at(0.0))), float(o.radius_m)) for o in obstacles
    )
    request = PlanRequest(
        waypoints_m=np.asarray(waypoints, float).reshape(-1, 2),
        widths_m=np.asarray(widths, float).reshape(-1),
        start=start,
        obstacles=circles,
        goal_speed_m_s=goal_speed,
        vehicle_width_m=vehicle.width_m,
        limits=Limits(
            max_speed_m_s=vehicle.max_speed_m_s,
            max_tangential_accel_m_s2=vehicle.max_tangential_accel_m_s2,
            max_radial_accel_m_s2=vehicle.max_radial_accel_m_s2,
            max_yaw_rate_rad_s=vehicle.max_yaw_rate_rad_s,
            speed_lag_s=vehicle.speed_time_constant_s,
        ),
        params=params,
    )
    return request, name


def _finite_or_none(x: float):
    return float(x) if math.isfinite(x) else None


def plan_to_json(result, compute_ms: float) -> dict:
    """The JSON document ``companion plan --out`` writes.

    Fields (frame ``local_enu_m``: x east, y north, metres from the scenario's origin or
    the mission's home):

    * ``status``: ``"ok"`` or ``"infeasible"``; ``reason``: null or why not.
    * ``primitive_path_m``: the DP's nodes [[x, y], ...] (s, one gate per stage, t).
    * ``samples``: arrays of equal length along the smoothed path, at most
      ``planner.sample_spacing_m`` (0.5 m) apart: ``s_m`` arc length, ``x_m``, ``y_m``,
      ``heading_rad`` (ENU), ``curvature_1_m`` (signed, left positive), ``speed_m_s``
      (highest allowable profile), ``t_s`` (time of arrival).
    * ``length_m``, ``duration_s``, ``max_curvature_1_m``: of the smoothed path (0 when
      infeasible); ``compute_ms``: wall time of ``plan_path``, measured here.
    * ``turning_points_m``, ``cost`` (DP optimum J), ``cost_terms`` (its length,
      clearance and curvature parts), ``weights`` [cl, cc, ck], ``stages`` (count),
      ``obstacles`` (as planned around, not grown), ``notes`` (e.g. a start moved
      onto the shrunk corridor).
    """
    traj = result.trajectory
    ok = result.ok

    def lst(a):
        return np.asarray(a, float).tolist()

    doc = {
        "status": result.status.value,
        "reason": result.reason,
        "frame": "local_enu_m",
        "primitive_path_m": lst(result.primitive_path_m),
        "samples": {
            "s_m": lst(traj.s_m),
            "x_m": lst(traj.x_m),
            "y_m": lst(traj.y_m),
            "heading_rad": lst(traj.heading_rad),
            "curvature_1_m": lst(traj.curvature_1_m),
            "speed_m_s": lst(traj.speed_m_s),
            "t_s": lst(traj.t_s),
        },
        "length_m": traj.length_m if ok else 0.0,
        "duration_s": traj.duration_s if ok else 0.0,
        "max_curvature_1_m": traj.max_curvature_1_m if ok else 0.0,
        "compute_ms": round(float(compute_ms), 3),
        "turning_points_m": lst(result.turning_points_m),
        "cost": _finite_or_none(result.cost),
        "cost_terms": {
            "length": _finite_or_none(result.cost_terms[0]),
            "clearance": _finite_or_none(result.cost_terms[1]),
            "curvature": _finite_or_none(result.cost_terms[2]),
        },
        "weights": list(result.request.params.weights),
        "stages": len(result.stages),
        "notes": list(result.notes),
        "obstacles": [
            {"center_m": list(o.center_m), "radius_m": o.radius_m} for o in result.request.obstacles
        ],
    }
    return doc


def run_plan(args: argparse.Namespace) -> int:
    from companion.plan.planner import plan_path

    request, name = load_plan_request(args)
    t0 = time.perf_counter()
    result = plan_path(request)
    compute_ms = (time.perf_counter() - t0) * 1e3
    if args.out:
        doc = plan_to_json(result, compute_ms)
        try:
            Path(args.out).write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        except OSError as exc:
            raise CliError(f"--out {args.out}: cannot write: {exc.strerror or exc}") from None
    if args.plot:
        from companion.cli.plot import plot_plan

        try:
            plot_plan(result, args.plot, title=name)
        except OSError as exc:
            raise CliError(f"--plot {args.plot}: cannot write: {exc.strerror or exc}") from None
    if not result.ok:
        print(f"companion plan: infeasible: {result.reason}", file=sys.stderr)
        return 2
    print(
        f"{name}: ok, {result.length_m:.1f} m, {result.duration_s:.1f} s, "
        f"max curvature {result.max_curvature_1_m:.3f} 1/m, {len(result.stages)} stages, "
        f"{compute_ms:.1f} ms"
    )
    return 0


COMMANDS: list[Command] = [
    Command(
        name="plan",
        help="plan a path for a scenario or mission file; write JSON and a plot",
        add_arguments=_add_plan_arguments,
        run=run_plan,
    ),
]

# "module:attribute" of further Command objects (e.g. "companion.app:RUN_COMMAND").
PLUGINS: list[str] = ["companion.cli.commands:COMMANDS"]


def _all_commands() -> list[Command]:
    out = list(COMMANDS)
    for spec in PLUGINS:
        module, _, attr = spec.partition(":")
        obj = getattr(importlib.import_module(module), attr)
        out.extend(obj if isinstance(obj, list | tuple) else [obj])
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="companion",
        description="MAVLink companion computer for ground rovers: corridor path planning.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for cmd in _all_commands():
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``companion`` console script; returns the exit code."""
    from companion.mission.items import MissionError
    from companion.settings import SettingsError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args))
    except (CliError, SettingsError, MissionError) as exc:
        print(f"companion {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"companion {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
