"""Lockstep simulation: the simulator and the companion in one process, one clock.

``companion simulate`` runs :class:`sitl.Simulator` (the judge: world, vehicle,
noisy telemetry, range sensor, ArduPilot-like MAVLink) and
:class:`companion.app.Companion` (the product) joined by an in-memory pipe.
The same MAVLink bytes go through the same code as in the field; only the
clock differs: the simulator's simulated time drives both, so a run is much
faster than real time and the same for the same seed.

Every figure of the report comes from the simulator's ground truth, not from
the companion's belief: collisions, clearance, corridor excursion,
accelerations reached, distance driven, the estimate's error against the true
position, the cross-track error of the true position against the path the
companion was following (``cross_track_rms_m``) and against the route's centre
line (``route_cross_track_rms_m``). Only ``loop_ms_*`` (the wall-clock cost of the
companion's control step) depends on the machine.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from companion.app import Companion
from companion.config import Config
from companion.link.record import TimeBase
from companion.link.signing import load_key
from companion.link.transport import pipe
from companion.mission.scenario import Scenario
from companion.plan.types import Pose, Trajectory
from companion.records import Records
from companion.supervisor import AvoidanceMode
from sitl import SimOptions, Simulator

__all__ = ["SimulationResult", "run_simulation", "exit_code"]


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class PlanSnapshot:
    t_s: float
    xy_m: np.ndarray


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class SensorSnapshot:
    t_s: float
    x_m: float
    y_m: float
    heading_rad: float


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class SimulationResult:
    """A finished run: the report, and what the plot needs."""

    scenario: Scenario
    report: dict
    trace: list  # truth rows: t_s, x_m, y_m, heading_rad, speed_m_s, yaw_rate_rad_s, obstacles
    plans: tuple[PlanSnapshot, ...]
    sensor_snapshots: tuple[SensorSnapshot, ...]
    estimates_m: np.ndarray  # (n, 3): t_s, x_m, y_m of the companion's estimate
    route_m: np.ndarray
    widths_m: np.ndarray
    vo_snapshots: tuple = ()  # VOSnapshot at each --vo-at instant reached (companion.avoid)

    def report_json(self) -> str:
        return json.dumps(self.report, indent=2, sort_keys=True)


def _cross_track(xy: np.ndarray, traj: Trajectory) -> float:
    """Distance of a point to the sampled path (polyline), m."""
    p = traj.xy_m
    if p.shape[0] < 2:
        return math.nan
    a, d = p[:-1], np.diff(p, axis=0)
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-18)
    w = xy - a
    t = np.clip(np.einsum("ij,ij->i", w, d) / dd, 0.0, 1.0)
    return float(np.min(np.hypot(w[:, 0] - t * d[:, 0], w[:, 1] - t * d[:, 1])))


def run_simulation(
    scenario: Scenario,
    config: Config,
    *,
    avoidance: AvoidanceMode = AvoidanceMode.HYBRID,
    physics_dt_s: float = 0.01,
    time_limit_s: float | None = None,
    settle_s: float = 1.0,
    seed: int | None = None,
    loss: float = 0.0,
    latency_s: float = 0.0,
    inject=None,
    vo_at_s: tuple[float, ...] = (),
    tlog: str | None = None,
    decisions: str | None = None,
) -> SimulationResult:
    """Run ``scenario`` to the goal (or the time limit) with the companion driving.

    The simulator stores the scenario's mission (home plus the waypoints and
    their corridor-width items) as a ground station would have uploaded it,
    and starts disarmed in MANUAL; the companion downloads the mission, arms,
    switches to GUIDED and drives, exactly as ``companion run --engage`` does
    on a real link.

    Parameters
    ----------
    scenario, config
        The world and the companion's configuration (its vehicle is replaced by
        the scenario's, which the simulator uses too).
    avoidance
        ``hybrid``, ``static`` or ``none``.
    physics_dt_s
        Simulator step, s; the companion steps every ``1 / config.loop.rate_hz``.
    time_limit_s
        Give up after this much simulated time (default the scenario's).
    settle_s
        Keep running this long after the goal is reached (the stop).
    seed, loss, latency_s
        Passed to the simulator: ``loss`` (share of packets dropped) and
        ``latency_s`` (delay of every packet, s) on the companion's link, each
        direction.
    inject : callable, optional
        Called with the :class:`~companion.app.Companion` before the run starts:
        fault injection for tests (replace a stage with one that fails).
    vo_at_s
        Instants (s) at which to record a :class:`companion.avoid.snapshot.VOSnapshot`
        (at the first control step at or after each): the tracks, the truth, and the
        velocity-obstacle decision (the driving backend's ``last_vo_decision`` if it has
        one, else :func:`companion.avoid.choose_velocity` on the same inputs).
    tlog, decisions
        Write the flight records here (:mod:`companion.records`): the telemetry log
        stamped with the simulated clock from
        :data:`~companion.link.record.LOCKSTEP_EPOCH_US`, and the decision log.
    """
    config = config.with_vehicle(scenario.vehicle)
    # a config that signs ([link] signing_key_env / _file): the simulator gets the same key
    key = load_key(env=config.link.signing_key_env, file=config.link.signing_key_file)
    sim = Simulator(
        scenario=scenario,
        options=SimOptions(
            physics_dt_s=physics_dt_s, preload_mission=True, seed=seed, signing_key=key
        ),
    )
    mine, theirs = pipe("companion")
    sim.add_endpoint("companion", theirs, loss=loss, latency_s=latency_s)
    records = Records(tlog=tlog, decisions=decisions, time_base=TimeBase.lockstep())
    try:  # from here every record opened (the tlog now, the decision log in attach) is closed
        app = Companion(
            records.wrap(mine), config=config, avoidance=avoidance, engage=True, start_s=0.0
        )
        records.attach(
            app,
            start_s=0.0,
            header={
                "source": "simulate",
                "scenario": scenario.name,
                "seed": scenario.seed if seed is None else seed,
            },
        )
        if inject is not None:
            inject(app)
        return _run(sim, app, scenario, config, avoidance, physics_dt_s, time_limit_s, settle_s,
                    vo_at_s)  # fmt: skip
    finally:
        records.close()


def _run(sim, app, scenario, config, avoidance, physics_dt_s, time_limit_s, settle_s, vo_at_s):
    """The lockstep loop of :func:`run_simulation` and its report."""
    control_dt = 1.0 / config.loop.rate_hz
    steps_per_control = max(1, round(control_dt / physics_dt_s))
    limit = time_limit_s if time_limit_s is not None else scenario.time_limit_s

    loop_ms: list[float] = []
    est_err2: list[float] = []
    xtrack2: list[float] = []
    estimates: list[tuple[float, float, float]] = []
    snapshots: list[SensorSnapshot] = []
    next_snapshot = 0.0
    goal_t: float | None = None
    steps = 0
    drove: dict[str, int] = {}
    movers = _MoverStats(scenario)
    vo_pending = sorted(float(x) for x in vo_at_s)
    vo_snaps: list = []
    while sim.t_s < limit:
        sim.step()
        steps += 1
        if steps % steps_per_control:
            continue
        t = sim.t_s
        t0 = time.perf_counter()
        decision = app.step(t)
        loop_ms.append((time.perf_counter() - t0) * 1e3)
        if app.engaged:
            drove[decision.backend] = drove.get(decision.backend, 0) + 1
        movers.observe(t, app.obstacle_map.obstacles(t))
        while vo_pending and t >= vo_pending[0] - 1e-9:
            vo_snaps.append(_vo_snapshot(app, sim, scenario, config, t, vo_pending.pop(0)))
        truth = sim.truth
        est = app.filter.predicted(t)  # the belief of now (the filter lags on a slow link)
        if est.initialized:
            est_err2.append((est.x_m - truth.x_m) ** 2 + (est.y_m - truth.y_m) ** 2)
            estimates.append((t, est.x_m, est.y_m))
        tracker = app.static_backend.tracker
        if (
            app.engaged
            and tracker is not None
            and decision.stop_reason is None
            and decision.backend == "static"  # the path is followed only while it drives
        ):
            xtrack2.append(_cross_track(np.array([truth.x_m, truth.y_m]), tracker.trajectory) ** 2)
        if app.engaged and t >= next_snapshot:
            snapshots.append(
                SensorSnapshot(t_s=t, x_m=truth.x_m, y_m=truth.y_m, heading_rad=truth.heading_rad)
            )
            next_snapshot = t + 5.0
        if sim.reached_goal and goal_t is None:
            goal_t = t
        if goal_t is not None and t - goal_t >= settle_s:
            break

    truth_report = sim.report()
    backend = app.static_backend
    report = {
        "scenario": scenario.name,
        "avoidance": str(AvoidanceMode(avoidance)),
        "reached_goal": bool(truth_report["reached_goal"]),
        "goal_time_s": truth_report.get("goal_time_s"),
        "collisions": int(truth_report["collisions"]),
        "min_clearance_m": truth_report["min_clearance_m"],
        "max_corridor_excursion_m": truth_report["max_corridor_excursion_m"],
        "max_tangential_accel_m_s2": truth_report["max_tangential_accel_m_s2"],
        "max_radial_accel_m_s2": truth_report["max_radial_accel_m_s2"],
        "duration_s": truth_report.get("goal_time_s") or round(sim.t_s, 6),
        "path_length_m": truth_report["distance_driven_m"],
        "replans": backend.replans,
        "plans": len(backend.plans),
        **{k: int(v) for k, v in backend.counters.items()},
        "cross_track_rms_m": _rms(xtrack2),
        "route_cross_track_rms_m": truth_report["route_cross_track_rms_m"],
        "position_error_rms_m": _rms(est_err2),
        "raw_position_error_rms_m": truth_report["published_position_error_rms_m"],
        "link_round_trip_s": _round(app.link.round_trip_s),
        "mission_download_s": _download_s(app),
        "loop_ms_p50": _pct(loop_ms, 50),
        "loop_ms_p99": _pct(loop_ms, 99),
        "simulated_s": round(sim.t_s, 6),
        "limits": {
            "max_speed_m_s": scenario.vehicle.max_speed_m_s,
            "max_tangential_accel_m_s2": scenario.vehicle.max_tangential_accel_m_s2,
            "max_radial_accel_m_s2": scenario.vehicle.max_radial_accel_m_s2,
        },
        "planner_share": {k: round(v / max(sum(drove.values()), 1), 4) for k, v in drove.items()},
        "moving_obstacles": movers.report(),
        "phantom_moving_track_s": round(movers.phantom_s, 6),
        "truth": truth_report,
        "last_stop_reason": app.last_decision.stop_reason if app.last_decision else None,
        "faults": dict(app.faults),
    }
    if vo_at_s:
        report["vo_snapshots"] = [v.as_dict() for v in vo_snaps]
        report["vo_at_missed_s"] = vo_pending  # the run ended before these
    route = app.route
    return SimulationResult(
        scenario=scenario,
        report=report,
        trace=sim.trace.rows if sim.trace is not None else [],
        plans=tuple(PlanSnapshot(t_s=t, xy_m=r.trajectory.xy_m) for t, r in backend.plans),
        sensor_snapshots=tuple(snapshots),
        estimates_m=np.array(estimates) if estimates else np.zeros((0, 3)),
        route_m=route.waypoints_m if route is not None else np.zeros((0, 2)),
        widths_m=route.widths_m if route is not None else np.zeros(0),
        vo_snapshots=tuple(vo_snaps),
    )


def _vo_snapshot(app: Companion, sim: Simulator, scenario: Scenario, config, t: float, req: float):
    """The velocity-obstacle picture at this control step (``--vo-at``)."""
    from companion.avoid import VODecision
    from companion.avoid.snapshot import take_snapshot
    from companion.avoid.types import VehicleModel

    truth, est = sim.truth, app.last_view.estimate  # the pose the step decided on
    active = app.supervisor.active or ""
    backend = next((b for b in app.supervisor.backends if b.name == active), None)
    decision = getattr(backend, "last_vo_decision", None)
    tracker = app.static_backend.tracker
    prog = tracker.last_progress if tracker is not None else None
    route = app.route
    goal = route.waypoints_m[-1] if route is not None else scenario.mission.waypoints_m[-1]
    obs = scenario.obstacles
    return take_snapshot(
        t_s=t,
        requested_t_s=req,
        truth=Pose(truth.x_m, truth.y_m, truth.heading_rad, truth.speed_m_s),
        estimate=Pose(est.x_m, est.y_m, est.heading_rad, est.speed_m_s)
        if est.initialized
        else None,
        tracked=app.last_view.obstacles,
        obstacles_xy_m=[o.position_at(t) for o in obs],
        obstacles_velocity_m_s=[o.velocity_at(t) for o in obs],
        obstacles_radius_m=[o.radius_m for o in obs],
        obstacles_moving=[o.is_moving for o in obs],
        vehicle=VehicleModel.from_spec(scenario.vehicle),
        attractor_m=goal,
        desired_speed_m_s=prog.speed_m_s if prog is not None else scenario.vehicle.max_speed_m_s,
        params=config.avoid,
        decision=decision if isinstance(decision, VODecision) else None,
        backend=active,
        inputs=getattr(backend, "last_inputs", None),
    )


class _MoverStats:
    """How well the map tracked each moving obstacle, against the simulator's truth.

    Tracks are matched to movers one to one at each observation, as multi-object
    tracking scores are (CLEAR MOT): a track may be a mover's when its centre lies
    within the mover's radius plus ``gate_m`` of the mover's true centre; a track
    keeps the mover it was matched to while it stays within that gate and no other
    track has taken it, and the rest are matched by least total distance. So where
    movers pass near each other, one mover's track is not counted for its neighbour,
    and a mover seen as two tracks counts one of them. Per mover:
    when it was first seen (the first such track's ``first_seen_s``), the first time
    a track of it was judged moving, the delay between them, and the RMS error of
    the tracks' velocity while judged moving. Per run, ``phantom_s``: the
    track-seconds of tracks judged moving that are no mover's (each observation's
    phantoms count until the next observation).
    """

    def __init__(self, scenario: Scenario, gate_m: float = 2.0):
        self.specs = [(i, o) for i, o in enumerate(scenario.obstacles) if o.is_moving]
        self.gate_m = gate_m
        self.first_seen: dict[int, float] = {}
        self.moving_at: dict[int, float] = {}
        self.err2: dict[int, list[float]] = {}
        self.phantom_s = 0.0
        self._phantoms: tuple[float, int] | None = None  # (time, count) last observed
        self._last = None
        self._owner: dict[int, int] = {}  # track id -> the mover row it was matched to

    def observe(self, t_s: float, tracks) -> None:
        if self._phantoms is not None:
            t0, n0 = self._phantoms
            self.phantom_s += n0 * max(t_s - t0, 0.0)
        self._phantoms = (t_s, 0)
        if not tracks:
            return
        if not self.specs:
            self._phantoms = (t_s, sum(tr.is_moving for tr in tracks))
            return
        if tracks is self._last and not any(tr.is_moving for tr in tracks):
            return
        self._last = tracks
        pos = np.array([o.position_at(t_s) for _, o in self.specs], float)
        rad = np.array([o.radius_m for _, o in self.specs], float)
        xy = np.array([tr.center_m for tr in tracks], float)
        d = np.hypot(xy[:, None, 0] - pos[None, :, 0], xy[:, None, 1] - pos[None, :, 1])
        near = d <= rad[None, :] + self.gate_m  # (tracks, movers)
        alone = ~near.any(axis=1)  # near no mover
        phantoms = sum(tr.is_moving for tr, a in zip(tracks, alone.tolist(), strict=True) if a)
        match: dict[int, int] = {}  # track row -> mover row
        taken: set[int] = set()  # the mover rows in match
        for j, tr in enumerate(tracks):  # kept: a track stays its mover's while near it
            k = self._owner.get(tr.track_id)
            if k is not None and near[j, k] and k not in taken:
                match[j] = k
                taken.add(k)
        rows = [j for j in range(len(tracks)) if j not in match and near[j].any()]
        cols = [k for k in range(len(self.specs)) if k not in taken]
        if rows and cols:
            sub = np.where(near[np.ix_(rows, cols)], d[np.ix_(rows, cols)], 1e9)
            for r, c in zip(*linear_sum_assignment(sub), strict=True):
                if sub[r, c] < 1e9:
                    match[rows[r]] = cols[c]
        for j, k in match.items():
            tr = tracks[j]
            self._owner[tr.track_id] = k
            i, spec = self.specs[k]
            self.first_seen[i] = min(self.first_seen.get(i, math.inf), tr.first_seen_s)
            if tr.is_moving:
                self.moving_at.setdefault(i, t_s)
                vx, vy = spec.velocity_at(t_s)
                e2 = (tr.velocity_m_s[0] - vx) ** 2 + (tr.velocity_m_s[1] - vy) ** 2
                self.err2.setdefault(i, []).append(e2)
        self._phantoms = (t_s, phantoms)

    def report(self) -> list[dict]:
        out = []
        for i, _ in self.specs:
            seen = self.first_seen.get(i)
            moving = self.moving_at.get(i)
            out.append(
                {
                    "obstacle": i,
                    "first_seen_s": seen,
                    "moving_at_s": moving,
                    "delay_to_moving_s": (
                        round(moving - seen, 4) if seen is not None and moving is not None else None
                    ),
                    "velocity_error_rms_m_s": _rms(self.err2.get(i, [])),
                }
            )
        return out


def _download_s(app: Companion) -> float | None:
    """How long the first mission download took, s (None: no mission)."""
    m = app.link.mission
    if m is None or not math.isfinite(m.started_s):
        return None
    return round(m.downloaded_s - m.started_s, 6)


def exit_code(report: dict) -> int:
    """0 only when the goal was reached with no collision."""
    return 0 if report["reached_goal"] and report["collisions"] == 0 else 1


def _round(value: float | None) -> float | None:
    return None if value is None else round(float(value), 6)


def _rms(values: list[float]) -> float | None:
    return round(math.sqrt(sum(values) / len(values)), 6) if values else None


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 4) if values else None
