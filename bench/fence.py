"""Fence backup: how far the rover runs after the companion dies at speed, with and without the fence.

Lockstep (``sitl.Simulator`` + ``companion.app.Companion`` on a pipe, one clock),
``paper-fig13`` (first leg east along y = 0, 16 m wide). The companion drives
with ``fence_enable`` (the fence runs) or without (the same corridor fence is
uploaded, ``FENCE_ENABLE`` stays 0). When the rover passes ``kill_x_m`` on the
first leg the companion dies: it is no longer stepped, and its last words,
sent on its link as a runaway companion would send them, turn the rover at the
given speed until it heads ``out_heading_deg`` off the leg (to the right, away
from the rest of the route) and then ask for a
straight line at that speed: a setpoint that leads straight out of the
corridor. Then nothing more. ArduPilot Rover (and the simulator) keeps obeying
that setpoint for 3 s, then stops; with the fence on, the breach puts it in
HOLD first.

Measured from the simulator's truth, from the last setpoint on: the distance
driven until at rest, how far outside the corridor and outside the fence the
rover came to rest, the time from the last setpoint to the breach, the final
mode.

``python bench/fence.py [--speeds 4,7,10]`` prints the table and writes it to
bench/RESULTS.md (section "Fence backup (issue 9)" under "Reliability (issue 9)").
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # before bench/ (its sitl.py is not the simulator)

from companion.app import Companion  # noqa: E402
from companion.config import Config  # noqa: E402
from companion.link.transport import pipe  # noqa: E402
from companion.mission.scenario import load_scenario  # noqa: E402
from sitl import SimOptions, Simulator  # noqa: E402
from sitl.world import Corridor  # noqa: E402

SCENARIO = ROOT / "configs" / "scenarios" / "paper-fig13.toml"


def death_run(
    speed_m_s: float,
    *,
    fence: bool,
    kill_x_m: float = 30.0,
    out_heading_deg: float = 45.0,
    turn_rate_rad_s: float = -0.6,
    physics_dt_s: float = 0.01,
    config: Config | None = None,
) -> dict:
    """One run: drive, kill the companion at ``kill_x_m``, a last setpoint out; measure.

    Returns a dict (see the module docstring): ``speed_at_death_m_s``, ``run_m``,
    ``outside_corridor_m``, ``outside_fence_m``, ``breach_after_s`` (None: no
    breach), ``final_mode``, ``fence_status``, ``params_set``, ``param_sets_sent``,
    ``stop_bound_m`` (the fence's allowance: braking distance plus the reaction of
    a 10 Hz check and the speed lag), ``guided_timeouts``.
    """
    scenario = load_scenario(SCENARIO)
    config = (config or Config()).with_vehicle(scenario.vehicle)
    sim = Simulator(
        scenario=scenario, options=SimOptions(physics_dt_s=physics_dt_s, preload_mission=True)
    )
    mine, theirs = pipe("companion")
    sim.add_endpoint("companion", theirs)
    app = Companion(mine, config=config, engage=True, start_s=0.0, fence_enable=fence)
    per = max(1, round(1.0 / (config.loop.rate_hz * physics_dt_s)))
    while sim.truth.x_m < kill_x_m:  # the companion drives
        if sim.t_s > 60.0:
            raise RuntimeError("the rover never reached the kill point")
        sim.step()
        if sim.steps % per == 0:
            app.step(sim.t_s)
    link = app.link  # the dead companion's link: its last words only
    heading0 = sim.truth.heading_rad
    out = math.radians(out_heading_deg)
    while abs(math.remainder(sim.truth.heading_rad - heading0, 2 * math.pi)) < out:
        if sim.t_s > 120.0:
            raise RuntimeError("the runaway turn never ended")
        link.send_velocity_yaw_rate(sim.t_s, speed_m_s, turn_rate_rad_s)
        for _ in range(per):
            sim.step()
    link.send_velocity_yaw_rate(sim.t_s, speed_m_s, 0.0)  # straight out; then silence
    t_dead = sim.t_s
    v_dead = sim.truth.speed_m_s
    d0 = sim.monitor.distance_m
    breaches0 = sim.fence_breaches
    sim.step()
    while sim.t_s < t_dead + 20.0 and not (
        sim.t_s > t_dead + 0.5 and abs(sim.truth.speed_m_s) < 1e-3
    ):
        sim.step()
    truth = sim.truth
    p = np.array([[truth.x_m, truth.y_m]])
    corridor = Corridor(scenario.mission.waypoints_m, scenario.mission.widths_m)
    fence_poly = shapely.Polygon(app.fence_vertices_m)
    v = scenario.vehicle
    return {
        "fence": fence,
        "speed_m_s": speed_m_s,
        "speed_at_death_m_s": v_dead,
        "run_m": sim.monitor.distance_m - d0,
        "outside_corridor_m": float(corridor.distances_outside(p)[0]),
        "outside_fence_m": float(fence_poly.exterior.distance(shapely.Point(p[0])))
        if not fence_poly.covers(shapely.Point(p[0]))
        else 0.0,
        "breach_after_s": (
            sim.fence_breach_t_s - t_dead
            if sim.fence_breaches > breaches0 and sim.fence_breach_t_s is not None
            else None
        ),
        "final_mode": sim.mode.name,
        "fence_status": app.fence_status,
        "params_set": dict(app.params_set),
        "param_sets_sent": int(app.link.counters["sent_PARAM_SET"]),
        "stop_bound_m": v_dead**2 / (2 * v.max_tangential_accel_m_s2)
        + v_dead * (0.1 + v.speed_time_constant_s + 2 * physics_dt_s),
        "guided_timeouts": sim.guided_timeouts,
        "fence_vertices": len(app.fence_vertices_m),
    }


def _write_results(body: str) -> None:
    from _results import RELIABILITY, write_section

    write_section("fence", "Fence backup (issue 9)", body, level=3, parent=RELIABILITY)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", default="4,7,10", help="speeds of the last setpoint, m/s")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).parent))
    from _results import markdown_table

    rows = []
    for s in (float(x) for x in args.speeds.split(",")):
        for fence in (False, True):
            r = death_run(s, fence=fence)
            rows.append(
                [
                    f"{s:g}",
                    "on" if fence else "off",
                    r["speed_at_death_m_s"],
                    r["run_m"],
                    r["outside_corridor_m"],
                    r["outside_fence_m"],
                    "-" if r["breach_after_s"] is None else f"{r['breach_after_s']:.2f}",
                    r["stop_bound_m"],
                    r["final_mode"],
                ]
            )
    table = markdown_table(
        [
            "last setpoint m/s",
            "fence",
            "speed at death m/s",
            "run after death m",
            "at rest outside corridor m",
            "at rest outside fence m",
            "breach after s",
            "braking allowance m",
            "final mode",
        ],
        rows,
    )
    body = (
        "The companion dies on `paper-fig13`'s first leg (x = 30 m, 16 m wide corridor; "
        "the fence is the corridor + 3 m, "
        f"{death_run(4, fence=True)['fence_vertices']} vertices); its last setpoint turns the "
        "rover 45 deg off the leg and then holds the given speed straight out. Rover obeys "
        "it for 3 s and then stops; with `--fence-enable` (FENCE_ENABLE=1, FENCE_TYPE=4, "
        "FENCE_ACTION=2) the breach puts it in HOLD. Braking allowance: v^2 / (2 a_max) + "
        "v (0.1 s fence check + 0.3 s speed lag + 2 steps). Lockstep, deterministic.\n\n"
        f"{table}\n\n`python bench/fence.py --speeds {args.speeds}`"
    )
    print(body)
    _write_results(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
