"""``python -m sitl``: run the simulated rover autopilot from the command line.

Example::

    python -m sitl --scenario configs/scenarios/paper-fig20.toml \\
        --gcs udpin:127.0.0.1:14550 --companion udpin:127.0.0.1:14551

It prints one line when the endpoints are open, e.g.
``sitl: ready gcs=udpin:127.0.0.1:14550 companion=udpin:127.0.0.1:14551``
(a port given as 0 is replaced by the port actually bound), runs until
``--duration-s`` of simulated time has passed (lockstep default: the
scenario's ``time_limit_s``; wall clock default: until stopped), until the
goal is reached with ``--until-goal``, or until SIGINT/SIGTERM, then writes
the ground-truth report (``--report FILE``, else to stdout) and the trace
(``--trace FILE``). A bad scenario file or option: a message naming the
field on stderr and exit code 2.

MAVLink 2 signing: ``--signing-key-env VAR`` (the key in environment variable
VAR) or ``--signing-key-file FILE``; the key is 64 hex digits or a passphrase
(SHA-256, as MAVProxy's ``signing setup``), and never appears in argv or the
output (only its fingerprint). The simulator then signs everything, accepts
commands, setpoints, mode changes, mission uploads and parameter writes only
when signed with that key, and still answers unsigned read-only traffic
unless ``--signing-reject-unsigned``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

from companion.link.signing import load_key, timestamp_from_unix
from companion.link.transport import TransportError, open_transport
from companion.mission.scenario import load_scenario
from companion.settings import SettingsError

from .options import Mode, SimOptions
from .runner import run_lockstep, run_realtime
from .simulator import Simulator

_MODES = ("MANUAL", "HOLD", "AUTO", "GUIDED", "RTL")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sitl",
        description="Simulated ArduPilot-Rover-like autopilot speaking MAVLink 2 (ardupilotmega).",
    )
    p.add_argument("--scenario", required=True, metavar="FILE", help="scenario TOML file")
    p.add_argument(
        "--gcs", metavar="URL", help="ground-station endpoint, e.g. udpin:127.0.0.1:14550"
    )
    p.add_argument(
        "--companion", metavar="URL", help="companion endpoint, e.g. udpin:127.0.0.1:14551"
    )
    p.add_argument(
        "--endpoint", metavar="URL", action="append", default=[], help="more endpoints (repeatable)"
    )
    clock = p.add_mutually_exclusive_group()
    clock.add_argument(
        "--lockstep", action="store_true", help="run as fast as the CPU allows (deterministic)"
    )
    clock.add_argument(
        "--speedup", type=float, default=1.0, metavar="X", help="wall clock x X (default 1)"
    )
    p.add_argument("--duration-s", type=float, metavar="T", help="simulated seconds to run")
    p.add_argument("--until-goal", action="store_true", help="stop once the goal is reached")
    p.add_argument(
        "--loss", type=float, default=0.0, metavar="P", help="packet loss share, each way"
    )
    p.add_argument(
        "--latency-ms",
        type=float,
        default=0.0,
        metavar="MS",
        help="delay added to each packet, each way (simulated time)",
    )
    p.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    p.add_argument("--physics-dt-s", type=float, default=0.01, metavar="DT", help="physics step")
    p.add_argument(
        "--ready-after-s", type=float, default=1.0, metavar="S", help="boot time to GPS/EKF ready"
    )
    p.add_argument("--report", metavar="FILE", help="write the JSON ground-truth report here")
    p.add_argument("--trace", metavar="FILE", help="write the truth trace (CSV) here")
    p.add_argument(
        "--preload-mission", action="store_true", help="store the scenario's mission at start"
    )
    p.add_argument("--arm", action="store_true", help="arm when ready")
    p.add_argument("--mode", choices=_MODES, help="mode to enter when ready")
    p.add_argument(
        "--gps-dropout",
        action="append",
        default=[],
        metavar="START:DURATION",
        help="a GPS dropout (repeatable): from START s of simulated time for DURATION s, no "
        "new position fix and no GLOBAL_POSITION_INT, GPS_RAW_INT or LOCAL_POSITION_NED",
    )
    sign = p.add_argument_group("MAVLink 2 signing")
    key = sign.add_mutually_exclusive_group()
    key.add_argument(
        "--signing-key-env",
        metavar="VAR",
        help="sign with the key in environment variable VAR (64 hex digits or a passphrase)",
    )
    key.add_argument(
        "--signing-key-file", metavar="FILE", help="sign with the key in FILE (hex or passphrase)"
    )
    sign.add_argument(
        "--signing-reject-unsigned",
        action="store_true",
        help="with a key, refuse even unsigned read-only traffic (heartbeats, downloads)",
    )
    p.add_argument(
        "--link-outage",
        action="append",
        default=[],
        metavar="START:DURATION",
        help="a link outage (repeatable): from START s of simulated time for DURATION s the "
        "outage endpoints (default: the companion's) hear nothing and send nothing",
    )
    p.add_argument(
        "--link-outage-endpoint",
        action="append",
        default=[],
        metavar="NAME",
        help="an endpoint a link outage silences (repeatable; gcs, companion, endpoint1, ...; "
        "default companion)",
    )
    return p


def _dropouts(values: list[str], field: str = "gps_dropout") -> tuple[tuple[float, float], ...]:
    """``["12:2", "30:0.5"]`` -> ``((12.0, 2.0), (30.0, 0.5))``; SettingsError when malformed."""
    out = []
    for v in values:
        start, sep, duration = v.partition(":")
        try:
            if not sep:
                raise ValueError
            pair = (float(start), float(duration))
        except ValueError:
            raise SettingsError(field, f"needs START:DURATION in s, got {v!r}") from None
        out.append(pair)
    return tuple(out)


def _bound_url(url: str, transport) -> str:
    sock = getattr(transport, "sock", None) or getattr(transport, "server", None)
    if sock is None:
        return url
    try:
        host, port = sock.getsockname()[:2]
    except OSError:
        return url
    scheme = url.partition(":")[0]
    if scheme in ("udpin", "tcpin"):
        return f"{scheme}:{host}:{port}"
    return url


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        key = load_key(env=args.signing_key_env or "", file=args.signing_key_file or "", field="")
        options = SimOptions(
            physics_dt_s=args.physics_dt_s,
            seed=args.seed,
            loss=args.loss,
            latency_s=args.latency_ms / 1000.0,
            preload_mission=args.preload_mission,
            arm=args.arm,
            mode=Mode[args.mode] if args.mode else None,
            ready_after_s=args.ready_after_s,
            record_trace=args.trace is not None,
            gps_dropouts_s=_dropouts(args.gps_dropout),
            signing_key=key,
            signing_allow_unsigned_reads=not args.signing_reject_unsigned,
            signing_timestamp=timestamp_from_unix(time.time()) if key is not None else 0,
            link_outages_s=_dropouts(args.link_outage, "link_outage"),
            link_outage_endpoints=tuple(args.link_outage_endpoint) or ("companion",),
        )
        if args.speedup <= 0:
            raise SettingsError("speedup", f"must be > 0, got {args.speedup:g}")
        if args.duration_s is not None and not args.duration_s > 0:
            raise SettingsError("duration_s", f"must be > 0 s, got {args.duration_s:g}")
    except SettingsError as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2

    sim = Simulator(scenario=scenario, options=options)
    urls = [("gcs", args.gcs), ("companion", args.companion)]
    urls += [(f"endpoint{i + 1}", u) for i, u in enumerate(args.endpoint)]
    ready = []
    try:
        for name, url in urls:
            if url:
                tr = open_transport(url)
                sim.add_endpoint(name, tr)
                ready.append(f"{name}={_bound_url(url, tr)}")
    except TransportError as exc:
        sim.close()
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2

    stopping = []

    def _stop(signum, frame):  # noqa: ARG001
        stopping.append(signum)

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    clock = "lockstep" if args.lockstep else f"speedup {args.speedup:g}"
    if options.signing_key is not None:
        unsigned = "refused" if args.signing_reject_unsigned else "answered if read-only"
        print(
            f"sitl: signing on (key fingerprint {options.signing_key.fingerprint}, "
            f"unsigned traffic {unsigned})",
            flush=True,
        )
    print(
        f"sitl: ready {' '.join(ready) or '(no endpoints)'} "
        f"scenario={scenario.name} seed={sim.seed} clock={clock}",
        flush=True,
    )
    try:
        if args.lockstep:
            duration = args.duration_s if args.duration_s is not None else scenario.time_limit_s
            run_lockstep(
                sim, duration_s=duration, until_goal=args.until_goal, stop=lambda: bool(stopping)
            )
        else:
            run_realtime(
                sim,
                speedup=args.speedup,
                duration_s=args.duration_s,
                until_goal=args.until_goal,
                stop=lambda: bool(stopping),
            )
    except KeyboardInterrupt:
        pass
    finally:
        sim.close()
    text = sim.report_json()
    if args.report:
        with open(args.report, "w") as fh:
            fh.write(text)
        print(f"sitl: report written to {args.report}", flush=True)
    else:
        sys.stdout.write(text)
        sys.stdout.flush()
    if args.trace:
        sim.write_trace(args.trace)
        print(f"sitl: trace written to {args.trace}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
