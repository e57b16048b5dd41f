"""Failsafe figures (issue 9): link loss, a restarted companion, a mission changed while driving.

Lockstep on paper-fig13 (10 m/s top speed), the companion and the simulator on one
clock, so every figure is simulated time and the same on any machine:

* link loss: the simulator's companion endpoint silent from 8 s (``link_outages_s``)
  for 1 to 10 s; when the companion noticed and stopped sending (after the outage's
  start), when it resumed after the first heartbeat came back, the autopilot's own
  stops (its 3 s guided timeout), goal time, collisions;
* restart: the mission uploaded as plain waypoints (10 m corridors); the companion
  gone at 10 s (as after SIGKILL), a new one (no ``--engage``) started 0.5 to 5 s later;
  time from its start to hearing the autopilot and to its first moving setpoint, goal,
  collisions, how far the coast took the rover out of the corridor;
* mission change: the ground station uploads the route with 12 m corridors at 5 to
  22 s (and, once, a route whose first leg runs 20 m off the rover); time from the
  upload's MISSION_ACK to the first decision on a plan of the new route.

``--realtime`` adds the real-process runs over UDP (``python -m sitl --speedup 1``,
``companion run``, MAVProxy; about 90 s): ``kill -9`` at speed and a restart without
``--engage``, and a 4 s link outage. These wall-clock figures include Python's start.

    python bench/failsafe.py [--realtime]

prints the tables and writes them to bench/RESULTS.md (section ``failsafe``, under
"Reliability (issue 9)").
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# bench/ itself must not be on the path: bench/sitl.py would shadow the sitl package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != REPO / "bench"]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests" / "e2e"))

from _e2e_helpers import (  # noqa: E402
    SCENARIOS,
    LockstepRig,
    Processes,
    lockstep_restart,
    mission_change_latency,
    realtime_link_outage,
    realtime_restart,
    scenario_mission,
)

from bench._results import markdown_table, write_section  # noqa: E402
from companion.config import Config  # noqa: E402
from companion.mission.scenario import load_scenario  # noqa: E402

FIG13_PATH = SCENARIOS / "paper-fig13.toml"
FIG13 = load_scenario(FIG13_PATH)
SENT = "sent_SET_POSITION_TARGET_LOCAL_NED"


def link_loss(start_s: float, duration_s: float) -> list:
    rig = LockstepRig(FIG13, sim_options={"link_outages_s": ((start_s, duration_s),)})
    app, sim = rig.app, rig.sim
    sends: list[float] = []
    last = [0]

    def watch() -> bool:
        c = app.link.counters[SENT]
        if c != last[0]:
            sends.append(sim.t_s)
            last[0] = c
        return sim.reached_goal

    rig.run(FIG13.time_limit_s, until=watch)
    rep = sim.report()
    end = start_s + duration_s
    if app.link_losses:
        fs = app.link_losses[0]
        stopped = max(t for t in sends if t < fs.lost_s) - start_s
        cells = [f"{fs.lost_s - start_s:.2f}", f"{fs.silent_s:.2f}", f"{stopped:.2f}"]
        cells += [f"{fs.back_s - end:.2f}", f"{fs.resumed_s - fs.back_s:.2f}"]
    else:
        cells = ["not lost", "-", "-", "-", "-"]
    return [
        f"{duration_s:g}",
        *cells,
        rep["guided_timeouts"],
        rep["goal_time_s"],
        rep["collisions"],
    ]


def restart(dead_s: float) -> list:
    sc = dataclasses.replace(
        FIG13, mission=dataclasses.replace(FIG13.mission, widths_m=(10.0, 10.0, 10.0))
    )
    r = lockstep_restart(sc, scenario_mission(FIG13, plain=True), kill_s=10.0, dead_s=dead_s)
    rep = r.rig.sim.report()
    speed = next(row[4] for row in r.rig.sim.trace.rows if row[0] >= r.restarted_s - 1e-9)
    return [
        f"{dead_s:g}",
        f"{speed:.1f}",
        f"{r.found_s - r.restarted_s:.2f}" if r.found_s is not None else "never",
        f"{r.moving_s - r.restarted_s:.2f}" if r.moving_s is not None else "never",
        rep["goal_time_s"],
        rep["collisions"],
        rep["max_corridor_excursion_m"],
    ]


def mission_change(at_s: float, diverging: bool = False) -> list:
    rig = LockstepRig(FIG13)
    if diverging:  # the new first leg 20 m off the rover's position
        wps = ((0.0, 0.0), (60.0, 40.0), (80.0, 80.0), (160.0, 80.0))
        sc = dataclasses.replace(FIG13, mission=dataclasses.replace(FIG13.mission, waypoints_m=wps))
        items, what = scenario_mission(sc), "first leg to (60, 40)"
    else:
        items, what = scenario_mission(FIG13, widths_m=(12.0, 12.0, 12.0)), "12 m corridors"
    t_ack, t_new, _ = mission_change_latency(rig, at_s, items)
    rig.run(FIG13.time_limit_s - rig.sim.t_s, until=lambda: rig.sim.reached_goal)
    rep = rig.sim.report()
    return [f"{at_s:g}", what, f"{t_new - t_ack:.2f}", rep["goal_time_s"], rep["collisions"]]


def realtime() -> str:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        procs = Processes()
        try:
            fig, rep = realtime_restart(procs, Path(tmp), FIG13_PATH)
        finally:
            procs.stop_all()
        rows.append(
            [
                "kill -9 at speed, `companion run` (no --engage)",
                f"killed at {fig['kill_sim_s']:.1f} s, {fig['speed_at_kill_m_s']:.1f} m/s; "
                f"autopilot heard {fig['start_to_found_s']:.2f} s, first plan "
                f"{fig['start_to_planned_s']:.2f} s after the new process started",
                rep["reached_goal"],
                rep["collisions"],
            ]
        )
    with tempfile.TemporaryDirectory() as tmp:
        procs = Processes()
        try:
            fig, rep = realtime_link_outage(procs, Path(tmp), FIG13_PATH)
        finally:
            procs.stop_all()
        rows.append(
            [
                "`--link-outage 12:4` with `companion run --engage`",
                f"stopped sending {fig['lost_after_s']:.2f} s after the outage began; "
                f"heartbeat back {fig['back_after_end_s']:.2f} s after its end; driving again "
                f"{fig['resumed_after_back_s']:.2f} s later",
                rep["reached_goal"],
                rep["collisions"],
            ]
        )
    return markdown_table(["real time, over UDP", "measured", "goal", "collisions"], rows)


def measure(with_realtime: bool) -> str:
    timeout = Config().link.autopilot_timeout_s
    loss = markdown_table(
        [
            "outage s",
            "lost noticed s",
            "heartbeat silent s",
            "last setpoint s",
            "heartbeat back s",
            "resume after back s",
            "autopilot stops",
            "goal s",
            "collisions",
        ],
        [link_loss(8.0, d) for d in (1.0, 2.5, 5.0, 10.0)],
    )
    rest = markdown_table(
        [
            "dead s",
            "speed at restart m/s",
            "restart to autopilot heard s",
            "restart to moving s",
            "goal s",
            "collisions",
            "max corridor excursion m",
        ],
        [restart(d) for d in (0.5, 1.0, 3.0, 5.0)],
    )
    change = markdown_table(
        ["upload at s", "new route", "ACK to first plan on it s", "goal s", "collisions"],
        [mission_change(t) for t in (5.0, 8.0, 12.0, 17.0, 22.0)] + [mission_change(8.0, True)],
    )
    body = f"""Lockstep on paper-fig13 (simulated time; the same on any machine).

**Link loss** (`SimOptions.link_outages_s`, from 8 s, the rover at 10 m/s; times from the
outage's start, heartbeat back from its end, resume from the heartbeat's return).
`link.autopilot_timeout_s` = {timeout:g} s (the last heartbeat before the outage came at
7.0 s: heartbeats are 1 Hz). The autopilot holds the last setpoint it heard 3 s, then
stops (its guided timeout):

{loss}

**Restart** (the plain-WPL mission, 10 m corridors; the companion gone at 10 s at 10 m/s,
a new one without engage started `dead` s later; the excursion is the coast's, made
while no companion drove):

{rest}

**Mission change** (a new mission uploaded while driving: the route with 12 m corridors,
or one whose first leg runs 20 m off the rover: there the first plan, at 10 m/s, finds no
way out and brakes steering the clearest arc; the retry 1 s later leads back in):

{change}
"""
    if with_realtime:
        body += "\n" + realtime() + "\n"
    body += (
        "\nCommands: `python bench/failsafe.py --realtime`; tests: "
        "`pytest tests/e2e/test_link_loss.py tests/e2e/test_restart.py "
        "tests/e2e/test_mission_change.py tests/e2e/test_realtime_restart.py`."
    )
    return body


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument(
        "--realtime", action="store_true", help="also the real-process runs (about 90 s)"
    )
    args = ap.parse_args()
    write_section(
        "failsafe",
        "Failsafes (issue 9)",
        measure(args.realtime),
        level=3,
        parent="Reliability (issue 9)",
    )


if __name__ == "__main__":
    main()
