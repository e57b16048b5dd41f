"""``companion run``, ``companion simulate`` and ``companion demo`` (plugged into :mod:`companion.cli`).

``companion run --connect URL``
    The product in the field: talks to the autopilot over ``URL`` (pymavlink
    style: ``udpin:0.0.0.0:14551``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
    ``/dev/ttyUSB0,921600``), downloads the mission, and drives it while the
    autopilot is armed and in GUIDED. ``--engage`` arms and switches to GUIDED
    by itself once a mission and a trustworthy position are there. The mission's
    corridor goes to the autopilot as its fence; ``--fence-enable`` also turns
    the autopilot's fence on (and says which parameters it set). Ctrl-C or
    SIGTERM: a zero setpoint, a STATUSTEXT, and a clean exit.
``companion simulate SCENARIO``
    The same companion against the built-in simulator, in lockstep (much
    faster than real time, reproducible by seed); report, plot and trace.
``companion demo``
    ``simulate`` on the embedded default scenario; prints a summary and where
    the plot is.
``companion replay FILE.tlog``
    The recorded inbound frames of a ``--tlog`` back through a fresh companion on
    the recorded clock; where its setpoints differ from the recorded ones; the
    same figure as ``simulate`` (:mod:`companion.records.replay`).
``companion sweep SCENARIO_OR_DIR... --out results.csv``
    ``simulate`` over every scenario x seed x mode x ``--set`` combination, in
    parallel processes or on a Ray cluster: a CSV row per run, a JSON summary and
    rates with Wilson intervals per mode (:mod:`companion.runs.sweep`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import signal
import sys
import time
from pathlib import Path

from companion.cli import CliError, Command

__all__ = ["COMMANDS", "DEFAULT_SCENARIO"]

REPO = Path(__file__).resolve().parents[2]
#: The embedded default of ``companion demo`` (and ``make demo``): paper Fig. 13,
#: a known route and three unknown static obstacles found one by one.
DEFAULT_SCENARIO = REPO / "configs" / "scenarios" / "paper-fig13.toml"

log = logging.getLogger("companion")


def _setup_logging(verbose: bool, log_file: str | None = None) -> None:
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file:
        handlers.append(logging.FileHandler(log_file))
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(message)s",
        handlers=handlers,
        force=True,
    )


def _add_avoidance(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--avoidance",
        choices=("hybrid", "static", "none"),
        default="hybrid",
        help="obstacle handling (default hybrid)",
    )


# ---------------------------------------------------------------------------- run


def _fence_enable_help() -> str:
    """``--fence-enable``'s help, naming what :data:`~companion.mission.fence.ENABLE_PARAMS` sets."""
    from companion.mission.fence import ENABLE_PARAMS

    sets = "; ".join(
        f"{name}: {why}" if callable(value) else f"{name}={value:g}: {why}"
        for name, value, why in ENABLE_PARAMS
    )
    return (
        f"also set the autopilot's fence parameters once connected ({sets}); without it no "
        "parameter is ever changed (the corridor fence is uploaded either way unless "
        "[fence] upload = false)"
    )


def _add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect",
        required=True,
        metavar="URL",
        help="autopilot link: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, /dev/tty...,BAUD",
    )
    p.add_argument("--config", metavar="FILE", help="companion config TOML")
    _add_avoidance(p)
    p.add_argument(
        "--engage",
        action="store_true",
        help="arm and switch to GUIDED once a mission and a position are there",
    )
    p.add_argument(
        "--fence-enable",
        action="store_true",
        help=_fence_enable_help(),
    )
    p.add_argument("--duration-s", type=float, metavar="T", help="stop after T seconds")
    _add_record_arguments(p)
    p.add_argument("--log-file", metavar="FILE", help="also log to this file")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def _add_record_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--tlog",
        metavar="FILE",
        help="write every MAVLink frame in and out here, timestamped (.tlog, as MAVProxy's)",
    )
    p.add_argument(
        "--decisions",
        metavar="FILE",
        help="write the decision log here (JSON lines: per control step the estimate, "
        "tracks, backend, command and stop reason)",
    )


def run_run(args: argparse.Namespace) -> int:
    from companion.app import Companion
    from companion.config import load_config
    from companion.link.record import TimeBase
    from companion.link.transport import TransportError, open_transport
    from companion.records import Records

    _setup_logging(args.verbose, args.log_file)
    config = load_config(args.config)
    try:
        transport = open_transport(args.connect)
    except TransportError as exc:
        raise CliError(str(exc)) from None
    # from here every resource opened (the link, the tlog, the decision log) is closed on
    # any failure, also one while opening the next
    with contextlib.ExitStack() as opened:
        opened.callback(transport.close)
        wall0_us = time.time_ns() // 1000
        start = time.monotonic()
        # the tlog's stamps: the wall clock at start, then the monotonic clock the loop steps on
        records = Records(
            tlog=args.tlog, decisions=args.decisions, time_base=TimeBase(wall0_us, start)
        )
        opened.callback(records.close)  # closed first (last in, first out), then the link
        transport = records.wrap(transport)
        app = Companion(
            transport,
            config=config,
            avoidance=args.avoidance,
            engage=args.engage,
            start_s=start,
            fence_enable=args.fence_enable,
        )
        records.attach(app, start_s=start, header={"source": "run", "connect": args.connect})
        _drive(app, records, args, config, start)
    return 0


def _drive(app, records, args: argparse.Namespace, config, start: float) -> None:
    """The real-time loop of ``companion run`` until a signal or ``--duration-s``; then the
    zero setpoint and the stop message (the caller closes the link and the records)."""
    stop = {"why": None}

    def _on_signal(signum, _frame):
        stop["why"] = signal.Signals(signum).name

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    period = 1.0 / config.loop.rate_hz
    log.info("companion: link %s, control at %.0f Hz", args.connect, config.loop.rate_hz)
    next_t = start
    try:
        while stop["why"] is None:
            now = time.monotonic()
            if args.duration_s is not None and now - start >= args.duration_s:
                stop["why"] = "duration"
                break
            app.step(now)
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell behind (a long replan): do not try to catch up
                next_t = time.monotonic()
            elif delay > 0:
                time.sleep(delay)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        now = time.monotonic()
        records.set_time(now)
        if app.engaged:
            app.link.send_velocity_yaw_rate(now, 0.0, 0.0)
        app.link.send_statustext(f"companion: stopped ({stop['why']})")
        log.info("companion: stopped (%s)", stop["why"])


# ---------------------------------------------------------------------------- simulate


def _add_simulate_arguments(p: argparse.ArgumentParser, *, scenario_required: bool = True) -> None:
    if scenario_required:
        p.add_argument("scenario", metavar="SCENARIO", help="scenario TOML")
    p.add_argument("--config", metavar="FILE", help="companion config TOML")
    _add_avoidance(p)
    p.add_argument("--report", metavar="FILE", help="write the JSON report here")
    p.add_argument("--plot", metavar="FILE", help="draw the run here (PNG)")
    p.add_argument("--trace", metavar="FILE", help="write the truth at every step (CSV)")
    p.add_argument("--seed", type=int, help="simulator seed (default: the scenario's)")
    _add_record_arguments(p)
    p.add_argument(
        "--physics-dt-s", type=float, default=0.01, metavar="DT", help="simulator step (0.01 s)"
    )
    p.add_argument("--time-limit-s", type=float, metavar="T", help="give up after T simulated s")
    p.add_argument(
        "--loss",
        type=float,
        default=0.0,
        metavar="P",
        help="share of the companion link's packets dropped, each way, in [0, 1) (seeded)",
    )
    p.add_argument(
        "--latency-ms",
        type=float,
        default=0.0,
        metavar="MS",
        help="delay of every packet on the companion link, each way (one-way), simulated ms",
    )
    p.add_argument(
        "--vo-at",
        type=_instants,
        default=(),
        metavar="T1,T2,...",
        help="at these simulated times (s), record the velocity-obstacle picture (tracks, "
        "cones, admissible set, chosen velocity; like the paper's Fig. 19): one row each "
        "in --plot, a summary in --report",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log the companion's decisions")


def _instants(text: str) -> tuple[float, ...]:
    """``--vo-at``: comma-separated finite times >= 0, s (argparse names the option)."""
    out = []
    for part in text.split(","):
        part = part.strip()
        try:
            t = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated times in s (e.g. 12.5,20), got {part!r}"
            ) from None
        if not (math.isfinite(t) and t >= 0):
            raise argparse.ArgumentTypeError(f"each time must be finite and >= 0 s, got {part}")
        out.append(t)
    return tuple(out)


def _simulate(args: argparse.Namespace, scenario_path: Path) -> int:
    from companion.config import load_config
    from companion.mission.scenario import load_scenario
    from companion.simulate import exit_code, run_simulation

    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(message)s",
        force=True,
    )
    scenario = load_scenario(scenario_path)
    config = load_config(args.config)
    if not 0 < args.physics_dt_s <= 0.05:
        raise CliError(f"--physics-dt-s: must be in (0, 0.05] s, got {args.physics_dt_s:g}")
    limit = args.time_limit_s if args.time_limit_s is not None else scenario.time_limit_s
    late = [t for t in args.vo_at if t > limit]
    if late:
        raise CliError(
            f"--vo-at: {', '.join(f'{t:g}' for t in late)} s beyond the time limit {limit:g} s"
        )
    if not 0 <= args.loss < 1:
        raise CliError(f"--loss: must be in [0, 1), got {args.loss:g}")
    if not 0 <= args.latency_ms <= 10_000:
        raise CliError(f"--latency-ms: must be in [0, 10000] ms, got {args.latency_ms:g}")
    wall0 = time.perf_counter()
    result = run_simulation(
        scenario,
        config,
        avoidance=args.avoidance,
        physics_dt_s=args.physics_dt_s,
        time_limit_s=args.time_limit_s,
        seed=args.seed,
        loss=args.loss,
        latency_s=args.latency_ms / 1000.0,
        vo_at_s=args.vo_at,
        tlog=args.tlog,
        decisions=args.decisions,
    )
    wall = time.perf_counter() - wall0
    rep = result.report
    rep["wall_s"] = round(wall, 3)
    rep["speedup_x_real_time"] = round(rep["simulated_s"] / wall, 2) if wall > 0 else None
    if args.report:
        Path(args.report).parent.mkdir(parents=True, exist_ok=True)
        Path(args.report).write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n")
    if args.trace:
        Path(args.trace).parent.mkdir(parents=True, exist_ok=True)
        from sitl.trace import Trace

        t = Trace(len(scenario.obstacles))
        t.rows = list(result.trace)
        t.write_csv(args.trace)
    if args.plot:
        from companion.cli.plot_run import plot_run

        plot_run(result, args.plot)
    print(_summary(rep, args))
    return exit_code(rep)


def _summary(rep: dict, args: argparse.Namespace) -> str:
    def f(v, unit=""):
        return "-" if v is None else f"{v:.3g}{unit}"

    lines = [
        f"scenario {rep['scenario']} (avoidance {rep['avoidance']}): "
        + ("goal reached" if rep["reached_goal"] else "goal NOT reached")
        + f" in {f(rep['duration_s'], ' s')}, {rep['collisions']} collisions",
        f"  path {f(rep['path_length_m'], ' m')}, replans {rep['replans']}, "
        f"min clearance {f(rep['min_clearance_m'], ' m')}, "
        f"corridor excursion {f(rep['max_corridor_excursion_m'], ' m')}",
        f"  max accel tangential {f(rep['max_tangential_accel_m_s2'])} / "
        f"{rep['limits']['max_tangential_accel_m_s2']:g}, radial "
        f"{f(rep['max_radial_accel_m_s2'])} / {rep['limits']['max_radial_accel_m_s2']:g} m/s^2",
        f"  cross-track RMS {f(rep['cross_track_rms_m'], ' m')}, position error RMS "
        f"{f(rep['position_error_rms_m'], ' m')} (raw fixes {f(rep['raw_position_error_rms_m'], ' m')})",
        f"  control step p50 {f(rep['loop_ms_p50'], ' ms')}, p99 {f(rep['loop_ms_p99'], ' ms')}; "
        f"{f(rep['speedup_x_real_time'])}x real time",
    ]
    if getattr(args, "loss", 0.0) or getattr(args, "latency_ms", 0.0):
        rtt = rep.get("link_round_trip_s")
        lines.append(
            f"  link: loss {args.loss:g}, latency {args.latency_ms:g} ms each way; round trip "
            f"measured {f(None if rtt is None else rtt * 1e3, ' ms')}, mission downloaded in "
            f"{f(rep.get('mission_download_s'), ' s')}, route cross-track RMS "
            f"{f(rep.get('route_cross_track_rms_m'), ' m')}"
        )
    for ev in rep.get("truth", {}).get("collision_events", ()):
        lines.append(
            f"  collision t={ev['t_s']:.2f} s with obstacle {ev['obstacle']} at "
            f"({ev['x_m']:.1f}, {ev['y_m']:.1f}) m, obstacle at "
            f"({ev['obstacle_x_m']:.1f}, {ev['obstacle_y_m']:.1f}) m, "
            f"depth {ev['max_penetration_m']:.2f} m"
        )
    for vo in rep.get("vo_snapshots", ()):
        lines.append(
            f"  VO at t={vo['t_s']:.2f} s: {vo['status']} ({vo['source']}), "
            f"{len(vo['tracks'])} moving track(s), chosen {vo['speed_m_s']:.2f} m/s"
        )
    if rep.get("vo_at_missed_s"):
        lines.append(f"  VO not reached (the run ended first): {rep['vo_at_missed_s']} s")
    if rep.get("last_stop_reason") and not rep["reached_goal"]:
        lines.append(f"  last stop reason: {rep['last_stop_reason']}")
    for what in ("report", "plot", "trace", "tlog", "decisions"):
        if getattr(args, what, None):
            lines.append(f"  {what}: {getattr(args, what)}")
    return "\n".join(lines)


def run_simulate(args: argparse.Namespace) -> int:
    return _simulate(args, Path(args.scenario))


def _add_demo_arguments(p: argparse.ArgumentParser) -> None:
    _add_simulate_arguments(p, scenario_required=False)
    p.set_defaults(plot="out/demo.png", report="out/demo.json")


def run_demo(args: argparse.Namespace) -> int:
    if not DEFAULT_SCENARIO.exists():
        raise CliError(f"the default scenario is missing: {DEFAULT_SCENARIO}")
    return _simulate(args, DEFAULT_SCENARIO)


# ---------------------------------------------------------------------------- replay


def _add_replay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("tlog", metavar="FILE.tlog", help="telemetry log (companion's or MAVProxy's)")
    p.add_argument(
        "--decisions",
        metavar="FILE.jsonl",
        help="the run's decision log: step at its instants with its config and mode "
        "(without it: steps inferred from the tlog, --config and --avoidance)",
    )
    p.add_argument("--config", metavar="FILE", help="companion config TOML (without --decisions)")
    p.add_argument(
        "--avoidance",
        choices=("hybrid", "static", "none"),
        help="obstacle handling (without --decisions; default hybrid)",
    )
    p.add_argument("--plot", metavar="FILE", help="draw the replayed run here (PNG)")
    p.add_argument("--report", metavar="FILE", help="write the JSON report here")
    p.add_argument(
        "--tolerance",
        type=float,
        default=1e-4,
        metavar="TOL",
        help="speed (m/s) and yaw-rate (rad/s) difference that is no difference (1e-4)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log the companion's decisions")


def run_replay(args: argparse.Namespace) -> int:
    from companion.config import load_config
    from companion.records.decisions import DecisionLogError
    from companion.records.replay import ReplayError, replay, summary

    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(message)s", force=True
    )
    if not Path(args.tlog).is_file():
        raise CliError(f"{args.tlog}: no such file")
    if not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        raise CliError(f"--tolerance: must be finite and >= 0, got {args.tolerance:g}")
    if args.decisions and (args.config or args.avoidance):
        raise CliError("--config and --avoidance come from the decision log; give neither")
    config = None if args.decisions else load_config(args.config)
    try:
        result = replay(
            args.tlog,
            decisions=args.decisions,
            config=config,
            avoidance=args.avoidance,
            tolerance=args.tolerance,
        )
    except (ReplayError, DecisionLogError) as exc:
        raise CliError(str(exc)) from None
    rep = result.report
    if args.report:
        Path(args.report).parent.mkdir(parents=True, exist_ok=True)
        Path(args.report).write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n")
    if args.plot:
        from companion.cli.plot_run import plot_run

        d = rep["steps_differing"]
        plot_run(
            result,
            args.plot,
            title=f"replay of {Path(args.tlog).name}: {rep['steps']} steps, "
            + (f"{d} of {rep['steps_compared']} setpoints differing" if rep["recorded_setpoints"]
               else "no recorded commands")
            + f", {rep['replans']} replans",
        )  # fmt: skip
    out = summary(rep)
    for what in ("report", "plot"):
        if getattr(args, what, None):
            out += f"\n  {what}: {getattr(args, what)}"
    print(out)
    return 1 if rep["steps_differing"] else 0


# ---------------------------------------------------------------------------- sweep


def _add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    from companion.runs.sweep import add_arguments

    add_arguments(p)


def run_sweep(args: argparse.Namespace) -> int:
    from companion.runs.sweep import run_command

    return run_command(args)


COMMANDS = [
    Command(
        name="run",
        help="drive the autopilot's mission over a MAVLink link (the field)",
        add_arguments=_add_run_arguments,
        run=run_run,
    ),
    Command(
        name="simulate",
        help="run the companion against the built-in simulator in lockstep",
        add_arguments=_add_simulate_arguments,
        run=run_simulate,
    ),
    Command(
        name="demo",
        help="simulate the embedded default scenario (paper Fig. 13); plot in out/demo.png",
        add_arguments=_add_demo_arguments,
        run=run_demo,
    ),
    Command(
        name="replay",
        help="replay a telemetry log through the companion; compare its commands; plot",
        add_arguments=_add_replay_arguments,
        run=run_replay,
    ),
    Command(
        name="sweep",
        help="simulate many scenarios x seeds x modes x parameter sets; CSV, JSON, rates",
        add_arguments=_add_sweep_arguments,
        run=run_sweep,
    ),
]
