"""Lockstep speed of the built-in SITL rover (simulated seconds per wall second).

Each case runs the simulator in lockstep with one in-memory pipe endpoint:
every telemetry message is encoded and written to the pipe, and the peer end
is emptied each step (as a companion would read it). Cases: AUTO along the
mission (the vehicle moves, so corridor, clearance and sensor checks do real
work), and GUIDED with a 20 Hz velocity + yaw-rate setpoint stream coming in
through the pipe (what the companion's lockstep harness does). Median of
several runs; target >= 50x real time for the 10-obstacle scenario.

Run from the repository root: ``.venv/bin/python bench/sitl.py``.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._results import markdown_table, write_section  # noqa: E402
from companion.link.codec import Codec  # noqa: E402
from companion.link.codec import mavlink as M  # noqa: E402
from companion.link.transport import pipe  # noqa: E402
from companion.mission.scenario import load_scenario  # noqa: E402
from sitl import Mode, SimOptions, Simulator  # noqa: E402

SIM_SECONDS = 60.0
RUNS = 5


def one_run(scenario_name: str, mode: Mode, dt_s: float) -> tuple[float, float, int]:
    """(wall seconds, simulated seconds, bytes of telemetry) for one run."""
    sc = load_scenario(ROOT / "configs" / "scenarios" / f"{scenario_name}.toml")
    sim = Simulator(
        scenario=sc,
        options=SimOptions(physics_dt_s=dt_s, preload_mission=True, arm=True, mode=mode),
    )
    mine, theirs = pipe("companion")
    sim.add_endpoint("companion", theirs)
    codec = Codec(1, 191)
    setpoint_every = max(1, round(0.05 / dt_s))  # 20 Hz
    n = int(round(SIM_SECONDS / dt_s))
    nbytes = 0
    t0 = time.perf_counter()
    for k in range(n):
        if mode is Mode.GUIDED and k % setpoint_every == 0:
            msg = codec.mav.set_position_target_local_ned_encode(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, 1511, 0, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0.05
            )
            mine.write(codec.encode(msg))
        sim.step()
        for chunk in mine.read():
            nbytes += len(chunk)
    wall = time.perf_counter() - t0
    return wall, sim.t_s, nbytes


def main() -> None:
    cases = [
        ("long-route-50", Mode.AUTO, 0.01),
        ("paper-fig20", Mode.AUTO, 0.01),
        ("paper-fig20", Mode.GUIDED, 0.01),
        ("long-route-50", Mode.AUTO, 0.02),
    ]
    rows = []
    for name, mode, dt in cases:
        n_obs = len(load_scenario(ROOT / "configs" / "scenarios" / f"{name}.toml").obstacles)
        speeds, walls, kb = [], [], 0.0
        for _ in range(RUNS):
            wall, sim_s, nbytes = one_run(name, mode, dt)
            speeds.append(sim_s / wall)
            walls.append(wall)
            kb = nbytes / 1024 / sim_s
        rows.append(
            [
                name,
                n_obs,
                mode.name,
                dt,
                SIM_SECONDS,
                statistics.median(walls),
                statistics.median(speeds),
                min(speeds),
                max(speeds),
                kb,
            ]
        )
    table = markdown_table(
        [
            "scenario",
            "obstacles",
            "mode",
            "physics dt (s)",
            "simulated (s)",
            "median wall (s)",
            "median x real time",
            "min x",
            "max x",
            "telemetry KiB / sim s",
        ],
        rows,
    )
    body = (
        f"{table}\n\nLockstep, one pipe endpoint, all telemetry encoded (default rates), "
        f"median of {RUNS} runs of {SIM_SECONDS:g} simulated seconds each. GUIDED: a "
        "velocity + yaw-rate setpoint at 20 Hz through the pipe. Target: >= 50x real time "
        "for a 10-obstacle scenario (long-route-50)."
    )
    write_section("sitl", "SITL lockstep speed", body)


if __name__ == "__main__":
    main()
