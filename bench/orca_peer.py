"""ORCA (RVO2, the ``pyrvo`` package) driving the scenario's vehicle: the peer of ``hybrid``.

The peer a roboticist would try first against the companion's moving-obstacle planner:
the vehicle is the only reciprocating ORCA agent; every mover is an agent whose
position and velocity are set from what is known each step (so it never reacts and the
vehicle's agent re-solves every step, taking all of the avoidance in the end); static
obstacles are RVO2 polygon obstacles (a regular polygon circumscribing each circle); the
corridor is a clockwise bounding polygon (RVO2 keeps an agent inside a clockwise
polygon), its holes solid counter-clockwise ones.

Each control step (``OrcaParams.dt_s``, 0.05 s):

1. what is known (:class:`Sensing`): ``exact`` every obstacle with its true position
   and velocity; ``sensor`` an obstacle whose centre is inside the sensor sector
   (``scenario.sensor``: range, field of view bisected by the heading) with its true
   state, one that left the sector at its last seen state extrapolated at its last
   seen velocity for at most ``memory_s``, then forgotten (:class:`SensorMemory`);
2. the preferred velocity: toward a carrot ``lookahead_m`` ahead along the route's
   centre line (pure pursuit on the mission's waypoints), at the top speed, capped by
   the pure-pursuit curvature (``v^2 k <= ar_max``, ``v k <= yaw-rate limit``), by the
   braking distance to each corner ahead and by ``sqrt(2 at_max d_goal)`` to stop at
   the goal;
3. ORCA's new velocity for the vehicle's disc (radius: half the body diagonal plus
   ``margin_m``);
4. the unicycle follows it within the vehicle's limits: speed demand = the new
   velocity's component along the heading (not negative: forward only), changed by at
   most ``at_max dt``; yaw rate toward the new velocity's direction, at most
   ``min(max_yaw_rate, ar_max / v)``. ``OrcaParams(plant="simulator")`` drives the
   companion simulator's own :class:`sitl.vehicle.VehicleModel` (speed and steering
   lags) with the same demands instead.

What the peer gets that the companion does not: obstacle states without noise or
tracking lag (the true velocity, even in ``sensor`` mode), a sector test on the centre
without occlusion or rays, its own pose without noise, no link and no lag between
decision and actuation (with the default plant).

The truth is integrated in ``judge_dt_s`` substeps (0.01 s, the companion simulator's
physics step) at constant tangential acceleration and yaw rate, and judged every
substep by the simulator's own :class:`sitl.world.TruthMonitor` (body rectangle against
each circle: collision episodes, least clearance, goal time, corridor excursion,
accelerations). As in :func:`companion.simulate.run_simulation`, the run goes on
``settle_s`` after the goal is reached, and stops at the scenario's ``time_limit_s``.

Deterministic: no random draw, RVO2 is single-threaded here. Needs ``pyrvo`` (the
``bench`` extra: ``pip install -e '.[bench]'`` or ``pip install pyrvo==0.4.3``);
:func:`run_orca` raises an ImportError saying so when it is missing.

    python bench/orca_peer.py [--jobs 2] [--sensing exact,sensor] [--plant kinematic] [FILES...]

prints collision rate, goal rate, mean time to goal and median least clearance per
sensing mode over the moving-obstacle set plus ``paper-fig20`` (it writes no file;
``bench/avoid.py`` tabulates it beside the companion's modes).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import sys
from pathlib import Path

if __name__ == "__main__":
    # run as a script: bench/ itself must not be on the path (bench/sitl.py would shadow
    # the sitl package), the repository must
    _REPO = Path(__file__).resolve().parents[1]
    sys.path[:] = [q for q in sys.path if Path(q or ".").resolve() != _REPO / "bench"]
    sys.path.insert(0, str(_REPO))

import numpy as np  # noqa: E402
import shapely  # noqa: E402
from shapely.geometry import LineString, MultiPolygon, Point, Polygon  # noqa: E402
from shapely.geometry.polygon import orient  # noqa: E402

from companion.mission.scenario import ObstacleKind, Scenario  # noqa: E402
from companion.settings import check_ranges, param  # noqa: E402
from sitl.vehicle import VehicleModel  # noqa: E402
from sitl.world import ObstacleField, TruthMonitor  # noqa: E402

__all__ = [
    "INSTALL_HINT",
    "summarize",
    "OrcaParams",
    "Sensing",
    "SensorMemory",
    "corridor_polygon",
    "pyrvo_available",
    "run_orca",
]

INSTALL_HINT = "the ORCA peer needs pyrvo: pip install -e '.[bench]' (or pip install pyrvo==0.4.3)"

_REPORT_DIGITS = 6
_PARK_M = 1.0e6  # where an unknown mover's agent waits, far beyond any neighbour distance


def _load_pyrvo():
    try:
        import pyrvo
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(INSTALL_HINT) from exc
    return pyrvo


def pyrvo_available() -> bool:
    """True when ``pyrvo`` can be imported."""
    try:
        _load_pyrvo()
    except ImportError:
        return False
    return True


class Sensing(enum.StrEnum):
    """What the ORCA peer knows of the obstacles."""

    EXACT = "exact"  # every obstacle, true position and velocity, all the time
    SENSOR = "sensor"  # seen in the sensor sector; remembered a while after it leaves


@dataclasses.dataclass(frozen=True, kw_only=True)
class OrcaParams:
    """ORCA's settings and the driver around it (defaults: the companion's own choices)."""

    dt_s: float = param(0.05, doc="control step: one ORCA solve per step", unit="s", gt=0, le=0.5)
    judge_dt_s: float = param(
        0.01,
        doc="truth integration and collision check step (divides dt_s)",
        unit="s",
        gt=0,
        le=0.5,
    )
    margin_m: float = param(
        0.3,
        doc="the agent's disc is half the body diagonal plus this (the companion's margin)",
        unit="m",
        ge=0,
        le=5.0,
    )
    time_horizon_s: float = param(
        5.0,
        doc="ORCA time horizon for agents (the companion's collision horizon)",
        unit="s",
        gt=0,
        le=30.0,
    )
    time_horizon_obst_s: float = param(
        2.0,
        doc="ORCA time horizon for polygon obstacles and walls (above v_max / at_max)",
        unit="s",
        gt=0,
        le=30.0,
    )
    neighbor_dist_m: float = param(
        80.0,
        doc="agents farther than this are ignored (above horizon x closing speed)",
        unit="m",
        gt=0,
    )
    max_neighbors: int = param(16, doc="agents ORCA considers at most", ge=1, le=1000)
    lookahead_m: float = param(
        8.0, doc="pure-pursuit carrot distance along the centre line", unit="m", gt=0
    )
    memory_s: float = param(
        3.0,
        doc="sensor mode: an obstacle out of the sector is extrapolated this long, then dropped",
        unit="s",
        ge=0,
    )
    polygon_sides: int = param(
        16, doc="sides of the polygon circumscribing a static obstacle", ge=3, le=256
    )
    settle_s: float = param(
        1.0, doc="simulated time kept after the goal (as run_simulation)", unit="s", ge=0
    )
    plant: str = param(
        "kinematic",
        doc="the vehicle model: 'kinematic' (the unicycle held within the limits each "
        "step) or 'simulator' (sitl's VehicleModel, with its speed and steering lags)",
    )

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.plant not in ("kinematic", "simulator"):
            raise ValueError(f"plant must be 'kinematic' or 'simulator', got {self.plant!r}")
        ratio = self.dt_s / self.judge_dt_s
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"judge_dt_s must divide dt_s, got {self.judge_dt_s} and {self.dt_s}")


def _wrap(a: np.ndarray | float):
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


class SensorMemory:
    """What the ``sensor`` mode knows: the sector now, and a short memory of the rest.

    Parameters
    ----------
    range_m, fov_deg
        The sensor's sector, bisected by the heading (``scenario.sensor``).
    memory_s
        How long an obstacle that left the sector is kept, s, extrapolated from its last
        seen position at its last seen velocity: one value for all, or (N,) per obstacle
        (``inf``: kept for ever).
    radii_m
        (N,) obstacle radii: an obstacle is in the sector when any of its disc is (default:
        when its centre is).

    Attributes
    ----------
    ever_seen : set of int
        Every obstacle seen so far.
    last_seen_s : dict
        Obstacle index -> the last time it was in the sector, s (while it is known).
    """

    def __init__(self, range_m: float, fov_deg: float, memory_s, radii_m=None):
        self.range_m = float(range_m)
        self.half_fov_rad = 0.5 * math.radians(fov_deg)
        self.memory_s = np.asarray(memory_s, float)
        self.radii_m = None if radii_m is None else np.asarray(radii_m, float).reshape(-1)
        self._last: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
        self.ever_seen: set[int] = set()

    @property
    def last_seen_s(self) -> dict[int, float]:
        return {i: t for i, (t, _p, _v) in self._last.items()}

    def in_sector(self, x_m: float, y_m: float, heading_rad: float, centres_m) -> np.ndarray:
        """(N,) bool: the centre (with ``radii_m``, any of the disc) is within range and
        inside the field of view."""
        c = np.asarray(centres_m, float).reshape(-1, 2)
        dx, dy = c[:, 0] - x_m, c[:, 1] - y_m
        dist = np.hypot(dx, dy)
        bearing = np.abs(_wrap(np.arctan2(dy, dx) - heading_rad))
        if self.radii_m is None:
            return (dist <= self.range_m) & ((bearing <= self.half_fov_rad) | (dist < 1e-9))
        r = self.radii_m
        reach = np.arcsin(np.minimum(r / np.maximum(dist, 1e-12), 1.0))  # the disc's half angle
        return (dist <= r) | ((dist - r <= self.range_m) & (bearing <= self.half_fov_rad + reach))

    def update(
        self,
        t_s: float,
        x_m: float,
        y_m: float,
        heading_rad: float,
        centres_m,
        velocities_m_s,
        visible=None,
    ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Known obstacles at ``t_s``: index -> (position m, velocity m/s) as believed.

        ``visible``, optional (N,) bool: only these can be seen now (the rest are hidden,
        behind another obstacle), whatever the sector says.
        """
        centres = np.asarray(centres_m, float).reshape(-1, 2)
        vels = np.asarray(velocities_m_s, float).reshape(-1, 2)
        seen = self.in_sector(x_m, y_m, heading_rad, centres)
        if visible is not None:
            seen &= np.asarray(visible, bool).reshape(-1)
        for i in np.nonzero(seen)[0].tolist():
            self._last[i] = (t_s, centres[i].copy(), vels[i].copy())
            self.ever_seen.add(i)
        known: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for i in sorted(self._last):
            t_seen, p, v = self._last[i]
            age = t_s - t_seen
            keep = self.memory_s if self.memory_s.ndim == 0 else self.memory_s[i]
            if age > keep + 1e-9:
                del self._last[i]
                continue
            known[i] = (p + v * age, v)
        return known


def corridor_polygon(waypoints_m, widths_m, quad_segs: int = 8) -> Polygon:
    """The corridor S (union of each leg's centre line buffered by half its width),
    oriented for RVO2: exterior clockwise (a bounding polygon), holes counter-clockwise."""
    pts = [tuple(map(float, p)) for p in waypoints_m]
    parts = []
    for a, b, w in zip(pts[:-1], pts[1:], widths_m, strict=True):
        geom = Point(a) if math.dist(a, b) < 1e-9 else LineString([a, b])
        parts.append(geom.buffer(0.5 * float(w), quad_segs=quad_segs))
    poly = shapely.union_all(parts)
    if isinstance(poly, MultiPolygon):  # legs share their waypoints, so this cannot happen
        raise ValueError("the corridor's legs do not form one connected area")
    return orient(poly, sign=-1.0)


def _rings(poly: Polygon) -> list[list[tuple[float, float]]]:
    rings = [poly.exterior, *poly.interiors]
    return [[(float(x), float(y)) for x, y in r.coords[:-1]] for r in rings]


def _circle_polygon(cx: float, cy: float, r: float, sides: int) -> list[tuple[float, float]]:
    """Counter-clockwise regular polygon circumscribing the circle (a solid RVO2 obstacle)."""
    big = r / math.cos(math.pi / sides)
    a = 2.0 * math.pi * np.arange(sides) / sides
    return [(cx + big * math.cos(t), cy + big * math.sin(t)) for t in a.tolist()]


class _Route:
    """The mission's centre line: projection with a progress window, carrot, corners."""

    def __init__(self, waypoints_m):
        p = np.asarray(waypoints_m, float)
        keep = [p[0]]
        for q in p[1:]:
            if math.dist(q, keep[-1]) > 1e-9:
                keep.append(q)
        if len(keep) == 1:
            keep.append(keep[0] + np.array([1e-6, 0.0]))
        self.pts = np.array(keep)
        self.a = self.pts[:-1]
        self.d = self.pts[1:] - self.pts[:-1]
        self.len = np.hypot(self.d[:, 0], self.d[:, 1])
        self.cum = np.concatenate([[0.0], np.cumsum(self.len)])
        self.total_m = float(self.cum[-1])
        head = np.arctan2(self.d[:, 1], self.d[:, 0])
        self.corner_s = self.cum[1:-1]  # arc length of each interior waypoint
        self.corner_turn = np.abs(_wrap(head[1:] - head[:-1]))  # turn angle there, rad

    def project(self, xy: np.ndarray, s_lo: float, s_hi: float) -> float:
        """Arc length of the centre line's point nearest ``xy`` among s in [s_lo, s_hi]."""
        t_lo = np.clip((s_lo - self.cum[:-1]) / self.len, 0.0, 1.0)
        t_hi = np.clip((s_hi - self.cum[:-1]) / self.len, 0.0, 1.0)
        ok = t_hi > t_lo
        if not ok.any():
            ok = np.ones_like(ok)
            t_lo, t_hi = np.zeros_like(t_lo), np.ones_like(t_hi)
        t = ((xy - self.a) * self.d).sum(axis=1) / (self.len**2)
        t = np.clip(t, t_lo, t_hi)
        q = self.a + t[:, None] * self.d
        dist = np.where(ok, np.hypot(q[:, 0] - xy[0], q[:, 1] - xy[1]), np.inf)
        k = int(np.argmin(dist))
        return float(self.cum[k] + t[k] * self.len[k])

    def point_at(self, s_m: float) -> np.ndarray:
        s = min(max(s_m, 0.0), self.total_m)
        k = min(int(np.searchsorted(self.cum, s, side="right")) - 1, len(self.len) - 1)
        return self.a[k] + (s - self.cum[k]) / self.len[k] * self.d[k]


def _pursuit_speed_cap(curvature_1_m: float, ar_max: float, yaw_max: float) -> float:
    if curvature_1_m <= 1e-9:
        return math.inf
    return min(math.sqrt(ar_max / curvature_1_m), yaw_max / curvature_1_m)


def _round(x):
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), _REPORT_DIGITS)


def run_orca(
    scenario: Scenario,
    *,
    sensing: str | Sensing,
    params: OrcaParams | None = None,
    trace: bool = False,
) -> dict:
    """Drive ``scenario``'s vehicle with ORCA to the goal (or the time limit) and judge it.

    Parameters
    ----------
    scenario
        The world: mission (route, corridor widths, goal radius), vehicle limits and body,
        sensor sector, obstacles (their truth), ``time_limit_s``.
    sensing
        ``"exact"`` or ``"sensor"`` (:class:`Sensing`).
    params
        ORCA and driver settings (:class:`OrcaParams`).
    trace
        Also return ``"trace"``: per control step arrays ``t_s``, ``x_m``, ``y_m``,
        ``heading_rad``, ``speed_m_s`` (at the step's start), ``accel_m_s2`` (the mean
        over the step) and ``yaw_rate_rad_s`` (held over it; the simulator plant: at its
        end), plus ``known`` (the indices of the obstacles known at that step).

    Returns
    -------
    dict
        ``scenario``, ``sensing``, ``reached_goal``, ``goal_time_s`` (s, None when not
        reached), ``collisions`` (contact episodes of the body with an obstacle),
        ``min_clearance_m`` (least body-to-circle distance, negative when overlapping;
        None without obstacles), ``collision_events``, ``max_corridor_excursion_m``,
        ``max_tangential_accel_m_s2``, ``max_radial_accel_m_s2``, ``max_speed_m_s``,
        ``duration_s``, ``path_length_m``, ``obstacles_known`` (indices ever known),
        ``steps``; floats rounded to 6 digits.

    Raises
    ------
    ImportError
        ``pyrvo`` is not installed (the message says how to install it).
    ValueError
        Unknown ``sensing``.
    """
    pyrvo = _load_pyrvo()
    try:
        mode = Sensing(sensing)
    except ValueError:
        raise ValueError(
            f"sensing must be one of {[m.value for m in Sensing]}, got {sensing!r}"
        ) from None
    p = params if params is not None else OrcaParams()
    veh = scenario.vehicle
    mis = scenario.mission
    v_max, at_max, ar_max = (
        veh.max_speed_m_s,
        veh.max_tangential_accel_m_s2,
        veh.max_radial_accel_m_s2,
    )
    yaw_max = veh.max_yaw_rate_rad_s
    radius = 0.5 * math.hypot(veh.length_m, veh.width_m) + p.margin_m

    route = _Route(mis.waypoints_m)
    goal = np.asarray(mis.waypoints_m[-1], float)
    walls = _rings(corridor_polygon(mis.waypoints_m, mis.widths_m))
    field = ObstacleField(scenario.obstacles)
    specs = scenario.obstacles
    statics = [i for i, s in enumerate(specs) if s.kind is ObstacleKind.STATIC]
    movers = [i for i, s in enumerate(specs) if s.kind is not ObstacleKind.STATIC]
    mover_agent = {i: k + 1 for k, i in enumerate(movers)}  # agent 0 is the vehicle
    polygons = {
        i: _circle_polygon(*specs[i].center_m, specs[i].radius_m, p.polygon_sides) for i in statics
    }
    memory = SensorMemory(scenario.sensor.range_m, scenario.sensor.fov_deg, p.memory_s)
    sims: dict[tuple[int, ...], object] = {}

    def sim_for(static_known: tuple[int, ...]):
        sim = sims.get(static_known)
        if sim is not None:
            return sim
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(p.dt_s)
        for ring in walls:
            sim.add_obstacle(ring)
        for i in static_known:
            sim.add_obstacle(polygons[i])
        sim.process_obstacles()
        sim.add_agent(
            (0.0, 0.0),
            p.neighbor_dist_m,
            p.max_neighbors,
            p.time_horizon_s,
            p.time_horizon_obst_s,
            radius,
            v_max,
            (0.0, 0.0),
        )
        for k, i in enumerate(movers):
            # never the one that avoids: no neighbours, its state is overwritten every step
            sim.add_agent(
                (_PARK_M + 100.0 * k, _PARK_M), 0.0, 0, 1.0, 0.1, specs[i].radius_m, 0.1, (0.0, 0.0)
            )
        sims[static_known] = sim
        return sim

    monitor = TruthMonitor(scenario, mis.goal_radius_m)
    x, y = mis.start_xy_m
    heading = mis.start_heading_enu_rad
    v = 0.0
    plant = VehicleModel(veh, x_m=x, y_m=y, heading_rad=heading) if p.plant == "simulator" else None
    n_sub = round(p.dt_s / p.judge_dt_s)
    h = p.dt_s / n_sub
    limit = scenario.time_limit_s
    s_prog = route.project(np.array([x, y]), 0.0, route.total_m)
    ever_known: set[int] = set()
    rows: list[tuple] = []
    known_rows: list[tuple[int, ...]] = []
    n = 0
    t = 0.0
    while t < limit - 1e-9:
        # 1. what is known now
        centres = field.positions_at(t)
        vels = field.velocities_at(t)
        if mode is Sensing.EXACT:
            known = {i: (centres[i], vels[i]) for i in range(len(specs))}
        else:
            known = memory.update(t, x, y, heading, centres, vels)
        ever_known.update(known)

        # 2. preferred velocity: pure pursuit on the centre line
        pos = np.array([x, y])
        s_prog = route.project(pos, s_prog - 2.0, s_prog + max(4.0 * p.lookahead_m, 4.0 * v))
        carrot = route.point_at(s_prog + p.lookahead_m)
        to = carrot - pos
        dist_c = math.hypot(to[0], to[1])
        d_goal = max(route.total_m - s_prog, math.hypot(goal[0] - x, goal[1] - y))
        if dist_c < 1e-6:
            to, dist_c = goal - pos, max(math.hypot(*(goal - pos)), 1e-6)
        alpha = abs(float(_wrap(math.atan2(to[1], to[0]) - heading)))
        speed_pref = min(v_max, math.sqrt(2.0 * at_max * d_goal))
        speed_pref = min(
            speed_pref,
            _pursuit_speed_cap(
                2.0 * math.sin(min(alpha, 0.5 * math.pi)) / max(dist_c, 1e-6), ar_max, yaw_max
            ),
        )
        for s_c, turn in zip(route.corner_s.tolist(), route.corner_turn.tolist(), strict=True):
            if s_c <= s_prog:
                continue
            v_c = _pursuit_speed_cap(2.0 * math.sin(0.5 * turn) / p.lookahead_m, ar_max, yaw_max)
            speed_pref = min(speed_pref, math.sqrt(v_c * v_c + 2.0 * at_max * (s_c - s_prog)))
        pref = to / dist_c * speed_pref

        # 3. ORCA
        sim = sim_for(tuple(i for i in statics if i in known))
        sim.set_agent_position(0, (x, y))
        sim.set_agent_velocity(0, (v * math.cos(heading), v * math.sin(heading)))
        sim.set_agent_pref_velocity(0, (float(pref[0]), float(pref[1])))
        for i in movers:
            a = mover_agent[i]
            if i in known:
                kp, kv = known[i]
                sim.set_agent_position(a, (float(kp[0]), float(kp[1])))
                sim.set_agent_velocity(a, (float(kv[0]), float(kv[1])))
                sim.set_agent_pref_velocity(a, (float(kv[0]), float(kv[1])))
            else:
                sim.set_agent_position(a, (_PARK_M + 100.0 * (a - 1), _PARK_M))
                sim.set_agent_velocity(a, (0.0, 0.0))
                sim.set_agent_pref_velocity(a, (0.0, 0.0))
        sim.do_step()
        vn = sim.get_agent_velocity(0)
        vnx, vny = float(vn.x), float(vn.y)

        # 4. the unicycle within the vehicle's limits
        mag = math.hypot(vnx, vny)
        if mag > 1e-3:
            err = float(_wrap(math.atan2(vny, vnx) - heading))
            speed_dem = max(0.0, mag * math.cos(err))
        else:
            err, speed_dem = 0.0, 0.0
        row = (t, x, y, heading, v)
        if plant is None:
            v_new = min(max(speed_dem, v - at_max * p.dt_s, 0.0), v + at_max * p.dt_s, v_max)
            v_turn = max(v, v_new)
            w_lim = min(yaw_max, ar_max / v_turn) if v_turn > 1e-9 else yaw_max
            omega = min(max(err / p.dt_s, -w_lim), w_lim)
            acc = (v_new - v) / p.dt_s
            for k in range(n_sub):
                v0 = v
                v = v_new if k == n_sub - 1 else v + acc * h
                hm = heading + 0.5 * omega * h
                x += 0.5 * (v0 + v) * math.cos(hm) * h
                y += 0.5 * (v0 + v) * math.sin(hm) * h
                heading = float(_wrap(heading + omega * h))
                t_k = (n * n_sub + k + 1) * h
                monitor.update(t_k, h, x, y, heading, v, acc, v * omega, field.positions_at(t_k))
        else:  # the companion simulator's physics (lags included), the same demands
            yaw_dem = min(max(err / p.dt_s, -yaw_max), yaw_max)
            for k in range(n_sub):
                a_t, a_r = plant.step(h, speed_dem, yaw_dem)
                x, y, heading, v = plant.x_m, plant.y_m, plant.heading_rad, plant.speed_m_s
                t_k = (n * n_sub + k + 1) * h
                monitor.update(t_k, h, x, y, heading, v, a_t, a_r, field.positions_at(t_k))
            acc, omega = (v - row[4]) / p.dt_s, plant.yaw_rate_rad_s
        if trace:
            rows.append((*row, acc, omega))
            known_rows.append(tuple(sorted(known)))
        n += 1
        t = n * p.dt_s
        if monitor.goal_time_s is not None and t - monitor.goal_time_s >= p.settle_s - 1e-9:
            break

    report = {
        "scenario": scenario.name,
        "sensing": mode.value,
        "reached_goal": monitor.goal_time_s is not None,
        "goal_time_s": _round(monitor.goal_time_s),
        "collisions": len(monitor.events),
        "min_clearance_m": _round(monitor.min_clearance_m),
        "collision_events": [e.as_dict(_REPORT_DIGITS) for e in monitor.events],
        "max_corridor_excursion_m": _round(monitor.max_excursion_m),
        "max_tangential_accel_m_s2": _round(monitor.max_tangential_accel_m_s2),
        "max_radial_accel_m_s2": _round(monitor.max_radial_accel_m_s2),
        "max_speed_m_s": _round(monitor.max_speed_m_s),
        "duration_s": _round(monitor.goal_time_s if monitor.goal_time_s is not None else t),
        "path_length_m": _round(monitor.distance_m),
        "obstacles_known": sorted(ever_known),
        "steps": n,
    }
    if trace:
        arr = np.array(rows, float).reshape(-1, 7)
        report["trace"] = {
            name: arr[:, j].copy()
            for j, name in enumerate(
                ("t_s", "x_m", "y_m", "heading_rad", "speed_m_s", "accel_m_s2", "yaw_rate_rad_s")
            )
        }
        report["trace"]["known"] = known_rows
    return report


# --------------------------------------------------------------------------- command line
def _scenario_paths(repo: Path) -> list[Path]:
    return [
        *sorted((repo / "configs/scenarios/moving").glob("*.toml")),
        repo / "configs/scenarios/paper-fig20.toml",
    ]


def _run_job(job: tuple[str, str, str]) -> dict:
    from companion.mission.scenario import load_scenario

    path, mode, plant = job
    rep = run_orca(load_scenario(path), sensing=mode, params=OrcaParams(plant=plant))
    rep.pop("collision_events")
    return rep


def summarize(reports: list[dict], excursion_limit_m: float = 0.3) -> dict:
    """Per set of runs: collision rate (runs with a contact), goal rate, mean time to goal
    (runs that reached it), median least clearance, and the share of runs whose body left
    the corridor by more than ``excursion_limit_m`` (the lockstep suite's bound)."""
    n = len(reports)
    times = [r["goal_time_s"] for r in reports if r["reached_goal"]]
    clear = [r["min_clearance_m"] for r in reports if r["min_clearance_m"] is not None]
    exc = [r["max_corridor_excursion_m"] or 0.0 for r in reports]
    return {
        "runs": n,
        "collision_rate": sum(r["collisions"] > 0 for r in reports) / n if n else math.nan,
        "collisions": sum(r["collisions"] for r in reports),
        "goal_rate": sum(r["reached_goal"] for r in reports) / n if n else math.nan,
        "mean_goal_time_s": float(np.mean(times)) if times else math.nan,
        "median_min_clearance_m": float(np.median(clear)) if clear else math.nan,
        "excursion_rate": sum(e > excursion_limit_m for e in exc) / n if n else math.nan,
        "max_corridor_excursion_m": max(exc, default=math.nan),
    }


def main() -> None:  # pragma: no cover - a measurement, not a test
    import argparse
    import time
    from concurrent.futures import ProcessPoolExecutor

    repo = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description="ORCA peer over the moving-obstacle set")
    ap.add_argument(
        "files", nargs="*", type=Path, help="scenarios (default: moving/* + paper-fig20)"
    )
    ap.add_argument("--sensing", default="exact,sensor")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--plant", default="kinematic", help="kinematic or simulator")
    args = ap.parse_args()
    if not pyrvo_available():
        raise SystemExit(INSTALL_HINT)
    paths = args.files or _scenario_paths(repo)
    modes = [m for m in args.sensing.split(",") if m]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        reps = list(pool.map(_run_job, [(str(pa), m, args.plant) for m in modes for pa in paths]))
    from bench._results import markdown_table

    print(f"{len(paths)} scenarios, {time.perf_counter() - t0:.0f} s wall, {args.jobs} processes")
    rows = []
    for m in modes:
        s = summarize([r for r in reps if r["sensing"] == m])
        rows.append(
            [
                f"ORCA {m}",
                s["runs"],
                f"{100 * s['collision_rate']:.1f}%",
                s["collisions"],
                f"{100 * s['goal_rate']:.1f}%",
                f"{s['mean_goal_time_s']:.2f}",
                f"{s['median_min_clearance_m']:.2f}",
                f"{100 * s['excursion_rate']:.1f}%",
                f"{s['max_corridor_excursion_m']:.2f}",
            ]
        )
    headers = [
        "peer",
        "runs",
        "collision rate",
        "collisions",
        "goal rate",
        "mean time to goal s",
        "median min clearance m",
        "excursion > 0.3 m",
        "max excursion m",
    ]
    print(markdown_table(headers, rows))
    for r in reps:
        if r["collisions"] or not r["reached_goal"] or (r["max_corridor_excursion_m"] or 0) > 0.3:
            print(
                f"  {r['sensing']:6s} {r['scenario']}: collisions {r['collisions']}, goal "
                f"{r['reached_goal']}, min clearance {r['min_clearance_m']}, excursion "
                f"{r['max_corridor_excursion_m']}"
            )


if __name__ == "__main__":
    main()
