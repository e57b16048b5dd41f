"""``companion replay FILE.tlog``: re-derive a drive's decisions offline and compare.

A fresh :class:`companion.app.Companion` is fed the recorded inbound frames by a
:class:`~companion.link.record.ReplayTransport` and stepped on the recorded clock;
the setpoints it sends are compared with the recorded ones.

When are the steps? The recorder stamps every frame a control step read or wrote
with that step's instant, so a replay stepping at the recorded instants hands the
companion exactly the frames it had at each step, in the same order:

* with the decision log (``--decisions``), the instants are its steps' ``t_s``
  (exact: the floats the companion was given), and the config, avoidance mode,
  ``engage`` and ``start_s`` come from its header: the replay is the recorded run
  again, and a record made by the same version differs nowhere;
* from the tlog alone, the instants are the distinct stamps of the records, with
  the gaps longer than 1.5 loop periods filled at the loop period (steps in which
  nothing was read or written leave no stamp). A lockstep record (stamps near
  :data:`~companion.link.record.LOCKSTEP_EPOCH_US`) gets back its exact simulated
  clock. The config is ``--config`` (default: the defaults), so a ``simulate``
  record, whose vehicle came from the scenario, may differ without its decision log;
* a log with no frame from the companion's component id (a ground station's, e.g.
  MAVProxy's ``--logfile``) is stepped on a regular grid at the loop period from its
  first record; there is nothing to compare, and the replay says so.

Setpoints are compared per step instant: a step where only one side sent one, or
where speed or yaw rate differ by more than the tolerance, is a difference.
Recorded setpoints at instants that are not steps (the zero setpoint ``companion
run`` sends as it exits) are counted apart, not compared.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from companion.app import Companion
from companion.config import Config
from companion.link.record import (
    LOCKSTEP_EPOCH_US,
    ReplayTransport,
    TimeBase,
    TlogRecord,
    iter_frames,
    read_tlog,
)
from companion.supervisor import AvoidanceMode

__all__ = ["ReplayResult", "replay", "infer_instants_us", "ReplayError"]

_DAY_US = 86_400 * 1_000_000


class ReplayError(ValueError):
    """A record that cannot be replayed (empty, unreadable)."""


@dataclasses.dataclass(frozen=True)
class _Obstacle:
    """A track as the plot draws an obstacle (its last believed circle)."""

    xy_m: tuple[float, float]
    radius_m: float
    is_moving: bool = False

    def position_at(self, t_s: float) -> tuple[float, float]:
        return self.xy_m


@dataclasses.dataclass(frozen=True)
class _Mission:
    waypoints_m: np.ndarray
    widths_m: np.ndarray


@dataclasses.dataclass(frozen=True)
class ReplayScene:
    """What :func:`companion.cli.plot_run.plot_run` reads of a scenario, from a replay."""

    name: str
    mission: _Mission
    obstacles: tuple[_Obstacle, ...]
    vehicle: object
    sensor: object = None


@dataclasses.dataclass(frozen=True, eq=False)
class ReplayResult:
    """A finished replay: the report, and what the plot needs (as a simulation result)."""

    report: dict
    scenario: ReplayScene
    trace: np.ndarray  # t_s, x_m, y_m, heading_rad, speed_m_s, yaw_rate_rad_s (recorded fixes)
    plans: tuple
    sensor_snapshots: tuple = ()
    vo_snapshots: tuple = ()


def infer_instants_us(records: list[TlogRecord], period_us: int, *, ours: bool) -> list[int]:
    """Step instants (epoch us) for a tlog without its decision log (see the module notes)."""
    stamps = sorted({r.t_us for r in records})
    if not stamps:
        return []
    if not ours:
        n = -(-(stamps[-1] - stamps[0]) // period_us)  # the last step at or after the last record
        return [stamps[0] + k * period_us for k in range(n + 1)]
    out = [stamps[0]]
    for b in stamps[1:]:
        a = out[-1]
        while b - a > 1.5 * period_us:
            a += period_us
            out.append(a)
        out.append(b)
    return out


def _setpoints(frames: list[tuple[int, bytes]], component_id: int) -> dict[int, list]:
    """(speed m/s, ENU yaw rate rad/s) of the SET_POSITION_TARGET_LOCAL_NED frames, by time."""
    out: dict[int, list] = {}
    for t_us, msg in iter_frames(TlogRecord(t, f) for t, f in frames):
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and (
            msg.get_srcComponent() == component_id
        ):
            out.setdefault(t_us, []).append((float(msg.vx), -float(msg.yaw_rate)))
    return out


def replay(
    tlog: str | Path,
    *,
    decisions: str | Path | None = None,
    config: Config | None = None,
    avoidance: AvoidanceMode | str | None = None,
    tolerance: float = 1e-4,
    max_listed: int = 50,
) -> ReplayResult:
    """Replay ``tlog`` through a fresh companion (see the module notes).

    Parameters
    ----------
    tlog
        The telemetry log.
    decisions
        Its decision log: the step instants, the config and the mode of the run.
    config, avoidance
        Without a decision log: the companion's config (default: the defaults) and
        avoidance mode (default ``hybrid``). With one they must be None (the header's).
    tolerance
        Largest difference of speed (m/s) or yaw rate (rad/s) that is no difference.
    max_listed
        Differences listed in the report (all are counted).
    """
    records = read_tlog(tlog)
    if not records:
        raise ReplayError(f"{tlog}: no MAVLink records")
    first_us = min(r.t_us for r in records)
    last_us = max(r.t_us for r in records)
    rec = None
    if decisions is not None:
        from companion.records.decisions import read_decisions

        if config is not None or avoidance is not None:
            raise ReplayError("--config and --avoidance come from the decision log's header")
        rec = read_decisions(decisions)
        config = rec.config
        avoidance = AvoidanceMode(rec.header["avoidance"])
        engage = bool(rec.header["engage"])
        start_s = float(rec.header["start_s"])
        tb = rec.time_base
        instants_s = [float(s["t_s"]) for s in rec.steps]
        if not instants_s:
            raise ReplayError(f"{decisions}: no steps")
    config = config or Config()
    avoidance = AvoidanceMode(avoidance or AvoidanceMode.HYBRID)
    comp_id = config.link.component_id
    ours = [r for r in records if r.source[1] == comp_id]
    inbound = [r for r in records if r.source[1] != comp_id]
    if rec is None:
        engage = True
        period_us = round(1e6 / config.loop.rate_hz)
        tb = (
            TimeBase.lockstep()
            if 0 <= first_us - LOCKSTEP_EPOCH_US < _DAY_US
            else TimeBase(first_us, 0.0)
        )
        instants_s = [tb.seconds(u) for u in infer_instants_us(records, period_us, ours=bool(ours))]
        start_s = 0.0  # simulated t = 0, or the first record

    transport = ReplayTransport(inbound)
    app = Companion(transport, config=config, avoidance=avoidance, engage=engage, start_s=start_s)
    decided: list[tuple[int, object, bool]] = []
    tracks: dict[int, _Obstacle] = {}
    wall0 = time.perf_counter()
    for t_s in instants_s:
        t_us = tb.us(t_s)
        transport.now_us = t_us
        d = app.step(t_s)
        decided.append((t_us, d, app.engaged))
        for o in app.last_view.obstacles:
            tracks[o.track_id] = _Obstacle(
                (float(o.center_m[0]), float(o.center_m[1])), float(o.radius_m)
            )
    wall_s = time.perf_counter() - wall0

    recorded = _setpoints([(r.t_us, r.frame) for r in ours], comp_id)
    replayed = _setpoints(transport.written, comp_id)
    step_us = [u for u, _, _ in decided]
    step_set = set(step_us)
    outside = sum(len(v) for u, v in recorded.items() if u not in step_set)
    diffs = []
    compared = 0
    if recorded:
        for u in step_us:
            a, b = recorded.get(u, []), replayed.get(u, [])
            if not a and not b:
                continue
            compared += 1
            why = None
            if len(a) != len(b):
                why = "recorded only" if not b else "replayed only" if not a else "count differs"
            else:
                worst = max(
                    max(abs(x[0] - y[0]), abs(x[1] - y[1])) for x, y in zip(a, b, strict=True)
                )
                if worst > tolerance:
                    why = f"differs by {worst:.3g}"
            if why is not None:
                diffs.append(
                    {
                        "t_s": round(tb.seconds(u) - tb.seconds(step_us[0]), 6),
                        "t_us": u,
                        "what": why,
                        "recorded": [list(x) for x in a],
                        "replayed": [list(x) for x in b],
                    }
                )

    decision_diffs = 0
    first_decision_diff = None
    if rec is not None:
        for s, (_, d, _) in zip(rec.steps, decided, strict=False):
            same = (
                s["backend"] == d.backend
                and s["stop_reason"] == d.stop_reason
                and _close(s["speed_m_s"], d.speed_m_s, tolerance)
                and _close(s["yaw_rate_rad_s"], d.yaw_rate_rad_s, tolerance)
            )
            if not same:
                decision_diffs += 1
                if first_decision_diff is None:
                    first_decision_diff = {
                        "t_s": s["t_s"],
                        "recorded": [s["backend"], s["speed_m_s"], s["yaw_rate_rad_s"],
                                     s["stop_reason"]],
                        "replayed": [d.backend, d.speed_m_s, d.yaw_rate_rad_s, d.stop_reason],
                    }  # fmt: skip

    duration_s = (last_us - first_us) / 1e6
    drove: dict[str, int] = {}
    for _, d, engaged in decided:
        if engaged:
            drove[d.backend] = drove.get(d.backend, 0) + 1
    backend = app.static_backend
    report = {
        "tlog": str(tlog),
        "decisions": str(decisions) if decisions is not None else None,
        "source": "companion" if ours else f"foreign: no frame from component {comp_id}",
        "step_instants": "decision log" if rec is not None else "inferred from the tlog",
        "records": len(records),
        "inbound_frames": len(inbound),
        "recorded_outbound_frames": len(ours),
        "recorded_setpoints": sum(len(v) for v in recorded.values()),
        "recorded_setpoints_outside_steps": outside,
        "replayed_setpoints": sum(len(v) for v in replayed.values()),
        "steps": len(decided),
        "steps_compared": compared,
        "steps_differing": len(diffs),
        "first_difference": diffs[0] if diffs else None,
        "differences": diffs[:max_listed],
        "tolerance": tolerance,
        "decision_steps_differing": decision_diffs if rec is not None else None,
        "first_decision_difference": first_decision_diff,
        "recorded_duration_s": round(duration_s, 6),
        "replay_wall_s": round(wall_s, 4),
        "speedup_x_real_time": round(duration_s / wall_s, 2) if wall_s > 0 else None,
        "replans": backend.replans,
        "planner_share": {k: round(v / max(sum(drove.values()), 1), 4) for k, v in drove.items()},
        "last_stop_reason": app.last_decision.stop_reason if app.last_decision else None,
        "faults": dict(app.faults),
        "mission_loaded": app.route is not None,
    }
    t0_s = tb.seconds(first_us)
    trace = _driven_track(inbound, app, tb, t0_s)
    route = app.route
    scene = ReplayScene(
        name=Path(tlog).stem,
        mission=_Mission(
            route.waypoints_m if route is not None else np.zeros((0, 2)),
            route.widths_m if route is not None else np.zeros(0),
        ),
        obstacles=tuple(tracks.values()),
        vehicle=config.vehicle,
    )
    from companion.simulate import PlanSnapshot

    plans = tuple(PlanSnapshot(t_s=t, xy_m=r.trajectory.xy_m) for t, r in backend.plans)
    return ReplayResult(report=report, scenario=scene, trace=trace, plans=plans)


def _close(a, b, tol: float) -> bool:
    if a is None or b is None or not (math.isfinite(b)):
        return (a is None) == (b is None or not math.isfinite(b))
    return abs(a - b) <= tol


def _driven_track(inbound: list[TlogRecord], app: Companion, tb: TimeBase, t0_s: float):
    """The recorded GLOBAL_POSITION_INT fixes in the replay's local frame, as a trace.

    Columns: t_s (from the first record), x_m, y_m (ENU around the mission's home,
    else HOME_POSITION, else the first fix), heading_rad (ENU), speed_m_s, and the
    ENU yaw rate from ATTITUDE (interpolated to the fixes' times).
    """
    from companion.mission.geodesy import LocalFrame

    fixes, yaw_rates = [], []
    home = None
    for t_us, msg in iter_frames(inbound):
        kind = msg.get_type()
        t = tb.seconds(t_us) - t0_s
        if kind == "GLOBAL_POSITION_INT":
            hdg = math.nan if msg.hdg == 65535 else math.radians(msg.hdg / 100.0)
            fixes.append((t, msg.lat * 1e-7, msg.lon * 1e-7, hdg, msg.vx / 100.0, msg.vy / 100.0))
        elif kind == "ATTITUDE":
            yaw_rates.append((t, -float(msg.yawspeed)))
        elif kind == "HOME_POSITION" and home is None:
            home = (msg.latitude * 1e-7, msg.longitude * 1e-7)
    if not fixes:
        return np.zeros((0, 6))
    frame = app.frame
    if frame is None:
        lat, lon = home if home is not None else fixes[0][1:3]
        frame = LocalFrame(lat, lon, 0.0)
    f = np.array(fixes, float)
    e, n = frame.to_enu(f[:, 1], f[:, 2])
    heading = np.where(np.isfinite(f[:, 3]), np.pi / 2 - f[:, 3], np.nan)
    heading = np.arctan2(np.sin(heading), np.cos(heading))
    speed = np.hypot(f[:, 4], f[:, 5])
    if yaw_rates:
        w = np.array(yaw_rates, float)
        rate = np.interp(f[:, 0], w[:, 0], w[:, 1])
    else:
        rate = np.zeros(len(f))
    return np.column_stack(
        [f[:, 0], np.asarray(e, float), np.asarray(n, float), heading, speed, rate]
    )


def summary(rep: dict) -> str:
    """The lines ``companion replay`` prints."""
    lines = [
        f"replay {rep['tlog']}: {rep['records']} records ({rep['inbound_frames']} inbound, "
        f"{rep['recorded_outbound_frames']} from the companion), {rep['steps']} steps "
        f"({rep['step_instants']}), {rep['recorded_duration_s']:.1f} s recorded, "
        f"{rep['speedup_x_real_time']}x real time",
    ]
    if rep["recorded_setpoints"] == 0:
        lines.append(
            "  no recorded commands to compare "
            f"({rep['source']}); re-derived {rep['replayed_setpoints']} setpoints"
        )
    else:
        lines.append(
            f"  setpoints: {rep['steps_compared']} steps compared, {rep['steps_differing']} "
            f"differing (tolerance {rep['tolerance']:g})"
            + (
                f", {rep['recorded_setpoints_outside_steps']} recorded outside a step"
                if rep["recorded_setpoints_outside_steps"]
                else ""
            )
        )
        d = rep["first_difference"]
        if d is not None:
            lines.append(
                f"  first difference at t={d['t_s']:.3f} s: {d['what']}; recorded "
                f"{_fmt_sp(d['recorded'])}, replayed {_fmt_sp(d['replayed'])}"
            )
    if rep["decision_steps_differing"] is not None:
        lines.append(f"  decisions: {rep['decision_steps_differing']} steps differing")
    lines.append(
        f"  mission {'loaded' if rep['mission_loaded'] else 'not loaded'}, replans "
        f"{rep['replans']}, last stop reason: {rep['last_stop_reason'] or 'none'}"
    )
    return "\n".join(lines)


def _fmt_sp(sps: list) -> str:
    if not sps:
        return "none"
    return ", ".join(f"{v:.3f} m/s {w:+.3f} rad/s" for v, w in sps)
