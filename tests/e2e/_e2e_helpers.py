"""End-to-end helpers: processes whose output a failing test shows, and a lockstep rig.

``Proc`` extends the simulator tests' :class:`_sitl_helpers.Process` (own process
group, output collected by threads) with waiting on stderr too (the companion
logs there) and a tail of both streams for failure messages.

``LockstepRig`` is the harness of :func:`companion.simulate.run_simulation`
opened up: an in-process :class:`sitl.Simulator` and a
:class:`companion.app.Companion` on a pipe, stepped on one simulated clock,
plus a ground-station peer on another endpoint. The simulator's end of the
companion's pipe is wrapped in :class:`TapTransport`, which decodes a copy of
every datagram the simulator reads, so a test can count what the autopilot
received from component 191 and when (a passive observer: the bytes go on
unchanged).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import re
import signal
import sys
import time
import tomllib
from pathlib import Path

from companion.app import Companion
from companion.config import Config, parse_config
from companion.link.codec import Codec, mavlink
from companion.link.transport import pipe
from companion.mission.files import scenario_to_items
from companion.mission.scenario import Scenario
from sitl import SimOptions, Simulator

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "sitl"))
from _sitl_helpers import MissionClient, Peer, Process  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "configs" / "scenarios"

# The failsafe tests on paper-fig13 act at about 10 m/s on the straight before its first
# post, where the narrow-passage limit (planner.narrow_room_m: that post leaves 3.5 m of
# lateral room) slows the rover to 4 m/s: they run with it off, so that they act at speed.
AT_SPEED_TOML = "[planner]\nnarrow_room_m = 0.0\n"
AT_SPEED = parse_config(tomllib.loads(AT_SPEED_TOML))  # the same, for in-process runs
M = mavlink


def scenario_mission(scenario: Scenario, *, widths_m=None, plain: bool = False) -> list:
    """A scenario's mission items, with other corridor widths, or plain (no width items).

    ``plain``: home and the waypoints only, as a ground station that knows nothing of
    corridor items uploads them (the companion then takes ``mission.default_width_m``).
    """
    if widths_m is not None:
        mission = dataclasses.replace(scenario.mission, widths_m=tuple(widths_m))
        scenario = dataclasses.replace(scenario, mission=mission)
    items = scenario_to_items(scenario)
    if plain:
        items = [it for it in items if it.command != M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE]
    return [dataclasses.replace(it, seq=i) for i, it in enumerate(items)]


class Proc(Process):
    """A process in its own group; waits on stdout or stderr lines; shows its output."""

    def __init__(self, name: str, cmd: list[str], cwd: Path = REPO):
        super().__init__(cmd, cwd=cwd)
        self.name = name

    def wait_output(self, pattern: str, timeout_s: float = 30.0) -> str:
        """First line on stdout or stderr matching ``pattern`` (regex), else AssertionError."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for line in self.lines + self.err_lines:
                    if rx.search(line):
                        return line
                left = deadline - time.monotonic()
                exited = self.proc.poll() is not None and not self._alive_threads()
                if left <= 0 or exited:
                    why = f"exited with {self.proc.returncode}" if exited else "timed out"
                    raise AssertionError(
                        f"{self.name}: no line matching {pattern!r} ({why})\n{self.tail()}"
                    )
                self._cv.wait(min(left, 0.2))

    def all_output(self) -> str:
        with self._cv:
            return "\n".join(self.lines + self.err_lines)

    def tail(self, n: int = 40) -> str:
        with self._cv:
            out, err = self.lines[-n:], self.err_lines[-n:]
        return (
            f"--- {self.name} {' '.join(self.cmd)}\n"
            f"--- stdout (last {n}):\n"
            + "\n".join(out)
            + f"\n--- stderr (last {n}):\n"
            + "\n".join(err)
        )


class Processes:
    """Starts :class:`Proc` objects; :meth:`stop_all` ends every one (newest first)."""

    def __init__(self):
        self.procs: list[Proc] = []

    def start(self, name: str, cmd: list[str], cwd: Path = REPO) -> Proc:
        p = Proc(name, cmd, cwd=cwd)
        self.procs.append(p)
        return p

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            p.stop()

    def output(self) -> str:
        return "\n".join(p.tail() for p in self.procs)


@dataclasses.dataclass(frozen=True)
class Received:
    """One message the simulator read on the tapped endpoint."""

    t_s: float
    kind: str
    src: tuple[int, int]
    msg: object


class TapTransport:
    """Passes a transport through unchanged, decoding a copy of what is read from it."""

    def __init__(self, inner, clock):
        self.inner = inner
        self.datagram = inner.datagram
        self._clock = clock
        self._codec = Codec(250, 250)
        self.received: list[Received] = []

    def read(self):
        chunks = self.inner.read()
        t = self._clock()
        for chunk in chunks:
            for m in self._codec.decode(chunk, end_of_datagram=self.datagram):
                src = (m.get_srcSystem(), m.get_srcComponent())
                self.received.append(Received(t, m.get_type(), src, m))
        return chunks

    def __getattr__(self, name):  # write, close, fileno ... as the wrapped transport
        return getattr(self.inner, name)

    def of(self, kind: str, *, src_component: int | None = None, after_s: float = -1.0):
        return [
            r
            for r in self.received
            if r.kind == kind
            and r.t_s > after_s
            and (src_component is None or r.src[1] == src_component)
        ]


class RigPeer(Peer):
    """The rig's ground station: waiting for a reply steps the whole rig (companion too)."""

    def __init__(self, transport, rig: LockstepRig):
        super().__init__(transport)
        self.rig = rig

    def now(self) -> float:
        return self.rig.sim.t_s

    def wait(self) -> None:
        self.rig.step()


class LockstepRig:
    """Simulator + companion (+ ground station) on pipes, on the simulator's clock.

    The companion steps every ``1 / config.loop.rate_hz`` of simulated time,
    after the simulator step that reached that time, as in
    :func:`companion.simulate.run_simulation`.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        config: Config | None = None,
        plant: Scenario | None = None,
        engage: bool = True,
        physics_dt_s: float = 0.01,
        sim_options: dict | None = None,
        companion_options: dict | None = None,
    ):
        self.scenario = scenario
        self.config = (config or Config()).with_vehicle(scenario.vehicle)
        self.sim = Simulator(
            scenario=plant or scenario,
            options=SimOptions(
                physics_dt_s=physics_dt_s, preload_mission=True, **(sim_options or {})
            ),
        )
        mine, theirs = pipe("companion")
        self.tap = TapTransport(theirs, clock=lambda: self.sim.t_s)
        self.sim.add_endpoint("companion", self.tap)
        self.app = Companion(
            mine, config=self.config, engage=engage, start_s=0.0, **(companion_options or {})
        )
        gcs_mine, gcs_theirs = pipe("gcs")
        self.sim.add_endpoint("gcs", gcs_theirs)
        self.gcs = RigPeer(gcs_mine, self)  # system 255, component 190; polled each step
        self.control_steps = max(1, round(1.0 / (self.config.loop.rate_hz * physics_dt_s)))
        self.control_period_s = self.control_steps * physics_dt_s
        self.decisions = []  # (t_s, Decision, engaged)

    def restart_companion(self, *, engage: bool = False) -> Companion:
        """A new companion process on the same autopilot link (the old one is gone).

        The simulator's companion endpoint gets a new pipe (as a UDP endpoint would
        learn the new process's port from its first datagram); nothing the old
        companion sent is delivered any more, and it is not stepped again.
        """
        mine, theirs = pipe("companion")
        self.tap = TapTransport(theirs, clock=lambda: self.sim.t_s)
        self.sim.endpoints["companion"].transport = self.tap
        self.app = Companion(mine, config=self.config, engage=engage, start_s=self.sim.t_s)
        return self.app

    def upload_mission(self, items) -> object:
        """The ground station uploads ``items`` (stepping the rig meanwhile); the MISSION_ACK."""
        return MissionClient(self.gcs).upload(list(items))

    def step(self) -> None:
        """One physics step, the companion's step when due, the ground station's inbox."""
        sim = self.sim
        sim.step()
        if self.app is not None and sim.steps % self.control_steps == 0:
            d = self.app.step(sim.t_s)
            self.decisions.append((sim.t_s, d, self.app.engaged))
            if sim.steps % (100 * self.control_steps) == 0:
                self.gcs.heartbeat()  # 1 Hz at 20 Hz control: a ground station is there
        self.gcs.poll()

    def run(self, duration_s: float, until=None) -> bool:
        """Step for ``duration_s`` simulated seconds, or until ``until()`` is true."""
        end = self.sim.t_s + duration_s
        while self.sim.t_s < end - 1e-9:
            self.step()
            if until is not None and until():
                return True
        return until is None

    def gcs_set_mode(self, mode: int, *, via: str) -> None:
        """A person switches the mode: ``SET_MODE`` or ``MAV_CMD_DO_SET_MODE``."""
        g = self.gcs
        if via == "SET_MODE":
            g.send(g.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode))
        elif via == "DO_SET_MODE":
            g.send(
                g.mav.command_long_encode(
                    1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode,
                    0, 0, 0, 0, 0,
                )
            )  # fmt: skip
        else:
            raise ValueError(f"unknown way to set the mode: {via!r}")


# ---------------------------------------------------------------------------- failsafes


def mission_change_latency(rig: LockstepRig, at_s: float, items) -> tuple[float, float, int]:
    """The ground station uploads ``items`` at ``at_s`` while the companion drives.

    Returns (the ``MISSION_ACK``'s arrival at the ground station, the companion's first
    decision on a plan of the new route, the new ``mission_id``), simulated s.
    """
    app, sim = rig.app, rig.sim
    rig.run(at_s, until=lambda: sim.t_s >= at_s)
    old_id = app.route.mission_id
    ack = rig.upload_mission(items)
    if ack.type != M.MAV_MISSION_ACCEPTED:
        raise AssertionError(f"upload refused: {ack}")
    t_ack = sim.t_s
    new_id = sim.report()["mission_id"]
    if new_id == old_id:
        raise AssertionError("the upload did not change the mission id")
    n = len(rig.decisions)

    def on_new_plan() -> bool:
        if len(rig.decisions) == n:
            return False
        route = app.route
        return route is not None and route.mission_id == new_id and rig.decisions[-1][1].replanned

    if not rig.run(5.0, until=on_new_plan):
        raise AssertionError(f"no plan on the new mission within 5 s: {app.last_decision}")
    return t_ack, rig.decisions[-1][0], new_id


@dataclasses.dataclass
class Restart:
    """A lockstep restart (:func:`lockstep_restart`): times in simulated s."""

    rig: LockstepRig
    first: Companion
    killed_s: float
    restarted_s: float
    at_kill_xy_m: tuple[float, float]
    found_s: float | None = None  # the new companion heard the autopilot
    moving_s: float | None = None  # its first setpoint above 0.5 m/s


def lockstep_restart(
    scenario: Scenario, items, *, kill_s: float, dead_s: float, config: Config | None = None
) -> Restart:
    """A companion (``engage=True``) drives the mission ``items`` (uploaded by the ground
    station first); at ``kill_s`` it is gone; ``dead_s`` later a new one (``engage=False``)
    starts on the same link and is run to the goal (or the time limit). Both companions
    use ``config`` (default ``Config()``)."""
    rig = LockstepRig(scenario, config=config)
    ack = rig.upload_mission(items)
    if ack.type != M.MAV_MISSION_ACCEPTED:
        raise AssertionError(f"upload refused: {ack}")
    sim = rig.sim
    rig.run(kill_s, until=lambda: sim.t_s >= kill_s and rig.app.engaged)
    first, at_kill = rig.app, (sim.truth.x_m, sim.truth.y_m)
    rig.app = None  # SIGKILL: nothing more from it
    killed = sim.t_s
    rig.run(dead_s)
    r = Restart(rig, first, killed, sim.t_s, at_kill)
    app = rig.restart_companion(engage=False)

    def watch() -> bool:
        if r.found_s is None and app.link.connected:
            r.found_s = sim.t_s
        d = app.last_decision
        if r.moving_s is None and d is not None and app.engaged and d.speed_m_s > 0.5:
            r.moving_s = sim.t_s
        return sim.reached_goal

    rig.run(scenario.time_limit_s - sim.t_s, until=watch)
    return r


# ---------------------------------------------------------------------------- real time

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


def log_time(line: str) -> float:
    """The ``t=`` of a companion log line: its monotonic clock (``time.monotonic()`` here)."""
    return float(re.search(r"t=(-?\d+\.\d+)", line).group(1))


def _start_sitl(procs: Processes, scenario_path: Path, tmp_path: Path, *extra: str):
    report, trace = tmp_path / "report.json", tmp_path / "trace.csv"
    sitl = procs.start(
        "sitl",
        [
            sys.executable, "-m", "sitl", "--scenario", str(scenario_path),
            "--gcs", "udpin:127.0.0.1:0", "--companion", "udpin:127.0.0.1:0",
            "--speedup", "1", "--until-goal", "--duration-s", "150",
            "--report", str(report), "--trace", str(trace), *extra,
        ],
    )  # fmt: skip
    sitl.wait_ready()
    return sitl, time.monotonic(), report, trace  # simulated time 0, near enough


def _finish_sitl(procs: Processes, sitl, report: Path, trace: Path) -> tuple[dict, list]:
    rc = sitl.wait_exit(180)  # --until-goal: it stops at the goal
    if rc != 0:
        raise AssertionError(f"sitl exited with {rc}\n{procs.output()}")
    with trace.open() as fh:
        rows = [(float(r["t_s"]), float(r["speed_m_s"])) for r in csv.DictReader(fh)]
    return json.loads(report.read_text()), rows


def _wait_for_speed(
    decisions: Path, speed_m_s: float, past_x_m: float, timeout_s: float
) -> float | None:
    """Follow a running companion's decision log until its estimate reaches ``speed_m_s``
    east of ``past_x_m``; the speed seen (None at the timeout). The log is flushed every 20
    steps (1 s)."""
    deadline = time.monotonic() + timeout_s
    offset, tail = 0, ""  # read on from where the last look stopped
    while time.monotonic() < deadline:
        if decisions.exists():
            with decisions.open() as f:
                f.seek(offset)
                chunk = f.read()
                offset = f.tell()
            *lines, tail = (tail + chunk).split("\n")  # the last piece may be half written
            for line in lines:
                row = json.loads(line)
                est = row.get("estimate") or {}
                v, x = est.get("speed_m_s"), est.get("x_m")
                known = row.get("kind") == "step" and v is not None and x is not None
                if known and v >= speed_m_s and x >= past_x_m:
                    return float(v)
        time.sleep(0.05)
    return None


def realtime_restart(
    procs: Processes,
    tmp_path: Path,
    scenario_path: Path,
    *,
    kill_at_speed_m_s: float,
    kill_past_x_m: float = -math.inf,
    config_toml="",
):
    """``python -m sitl --speedup 1``, MAVProxy uploads the plain WPL, ``companion run
    --engage``; ``kill -9`` it as soon as its decision log shows ``kill_at_speed_m_s``
    east of ``kill_past_x_m`` (on a loaded machine the wall time since it engaged says
    little about where the rover is; not within 60 s fails); ``companion run`` (no
    ``--engage``) again, both with ``--config`` holding ``config_toml`` if given.
    Returns the figures, the simulator's report and truth trace rows."""
    from companion.mission.files import save_wpl
    from companion.mission.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    wpl = save_wpl(scenario_mission(scenario, plain=True), tmp_path / "plain.waypoints")
    sitl, t0, report, trace = _start_sitl(procs, scenario_path, tmp_path)
    connect = f"udpout:127.0.0.1:{sitl.port('companion')}"
    run = [sys.executable, "-m", "companion", "run", "--connect", connect]
    if config_toml:
        cfg = tmp_path / "companion.toml"
        cfg.write_text(config_toml)
        run += ["--config", str(cfg)]
    decisions = tmp_path / "first-decisions.jsonl"
    first = procs.start("companion-1", [*run, "--engage", "--decisions", str(decisions)])
    first.wait_output(r"mission has no waypoint after home", 30)
    mavproxy = procs.start(
        "mavproxy",
        [
            sys.executable, str(MAVPROXY), f"--master=udpout:127.0.0.1:{sitl.port('gcs')}",
            "--target-system=1", "--target-component=1", "--non-interactive", "--no-state",
            f"--state-basedir={tmp_path}", "--cmd", f"wp load {wpl.name}",
        ],
        cwd=tmp_path,
    )  # fmt: skip
    mavproxy.wait_output(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 40)
    line = first.wait_output(r"mission \d+: \d+ waypoints, widths 10(, 10)* m", 20)
    mission_id = int(re.search(r"mission (\d+):", line).group(1))
    first.wait_output(r"engaged: armed and GUIDED, driving", 20)
    if _wait_for_speed(decisions, kill_at_speed_m_s, kill_past_x_m, 60.0) is None:
        raise AssertionError(
            f"the first companion never logged {kill_at_speed_m_s} m/s east of "
            f"x = {kill_past_x_m} m within 60 s\n" + procs.output()
        )
    os.kill(first.proc.pid, signal.SIGKILL)
    killed_rc = first.proc.wait(10)
    t_kill = time.monotonic()
    second = procs.start("companion-2", run)  # no --engage
    found = second.wait_output(r"autopilot 1/1 found", 30)
    engaged = second.wait_output(r"engaged: armed and GUIDED, driving", 30)
    planned = second.wait_output(rf"planned on mission {mission_id} from", 30)
    rep, rows = _finish_sitl(procs, sitl, report, trace)
    second.wait_output(r"companion: goal reached", 10)
    t_sim_kill = t_kill - t0
    near = [v for t, v in rows if abs(t - t_sim_kill) <= 0.5]
    return {
        "mission_id": mission_id,
        "killed_rc": killed_rc,
        "first_said_goodbye": "companion: stopped" in first.all_output(),
        "kill_sim_s": t_sim_kill,
        "speed_at_kill_m_s": min(near) if near else None,
        "start_to_found_s": log_time(found) - t_kill,
        "start_to_engaged_s": log_time(engaged) - t_kill,
        "start_to_planned_s": log_time(planned) - t_kill,
    }, rep


def realtime_link_outage(
    procs: Processes, tmp_path: Path, scenario_path: Path, *, start_s=12.0, duration_s=4.0
):
    """``python -m sitl --speedup 1 --preload-mission --link-outage START:DURATION`` and
    ``companion run --engage``. Returns the figures (times from the outage's start, s)
    and the simulator's report."""
    sitl, t0, report, trace = _start_sitl(
        procs, scenario_path, tmp_path, "--preload-mission", "--link-outage",
        f"{start_s:g}:{duration_s:g}",
    )  # fmt: skip
    connect = f"udpout:127.0.0.1:{sitl.port('companion')}"
    comp = procs.start(
        "companion", [sys.executable, "-m", "companion", "run", "--connect", connect, "--engage"]
    )
    comp.wait_output(r"engaged: armed and GUIDED, driving", 30)
    lost = comp.wait_output(r"autopilot link lost \(no heartbeat for", start_s + 20)
    back = comp.wait_output(r"autopilot link back after", duration_s + 20)
    again = comp.wait_output(r"link back, driving again", 20)
    rep, _ = _finish_sitl(procs, sitl, report, trace)
    t_out = t0 + start_s
    return {
        "lost_after_s": log_time(lost) - t_out,
        "back_after_end_s": log_time(back) - (t_out + duration_s),
        "resumed_after_back_s": log_time(again) - log_time(back),
        "resume_log": comp.all_output(),
    }, rep
