"""Is a scenario solvable with full knowledge, and fair to a sensor-limited vehicle?

Two pure functions of a :class:`companion.mission.scenario.Scenario` (no clock, no
planner): the generator keeps a scenario only when both say ``ok``.

:func:`solvable`: path-velocity decomposition with full knowledge of every
obstacle's true motion (:meth:`ObstacleSpec.position_at`).

*Paths* (:func:`_paths`): the route's centre line, its corners rounded by a
moving average, moved sideways towards a preferred offset (``offset_fractions``
of the corridor's half width less the body's half width) by a Viterbi search
over stations and lanes that keeps the body, heading along the lane, clear of
every static obstacle and inside the corridor, with a bounded lateral slope,
from offset 0 at the start to offset 0 at the goal; its lateral profile is then
smoothed. So a path dodges each static obstacle on whichever side is free, and
holds its preferred offset elsewhere (to pass a mover on that side). Then, per
path, a search in its space-time (s, t) grid:

* cell ``(s, t)`` is occupied when the body (the vehicle's rectangle at the
  path's point at arc length ``s``, heading along the path) is closer than
  ``margin_m + |v_obs| dt / 2 + ds`` to an obstacle's circle at time ``t``
  (the last two terms cover the obstacle's motion within a step and the
  sampling of ``s``). Static obstacles occupy their cells for every ``t``;
* the vehicle moves by ``k`` cells per step, ``k = 0 .. v_max dt / ds``
  (waiting allowed), changing ``k`` by at most ``at_max dt^2 / ds`` per step,
  at most ``sqrt(ar_max / |kappa(s)|)`` and ``yaw_rate_max / |kappa(s)|`` on
  the path's curvature at the cell it reaches; a step is allowed when the whole
  swept interval ``[s, s + k ds]`` is free at both ends of the step;
* the vehicle stays at the start for the first ``start_hold_s`` (the lockstep
  companion downloads the mission, arms and switches to GUIDED before it
  drives: about 2.3 s, measured), and must reach the goal at rest before the
  scenario's ``time_limit_s`` and stay there unharmed ``goal_dwell_s``.

The scenario is solvable when any path has such a trajectory
(:func:`find_plan` returns it, to be checked independently). It is refused
outright when the start is occupied while the vehicle cannot yet move. The test
is sufficient, not necessary (a few fixed paths, a speed grid): a refused
scenario may still be solvable; a kept one has a plan that keeps ``margin_m``
from every obstacle at the grid times, for a vehicle that tracks the path.

:func:`fair`: drive the centre line with the nominal profile (from rest at
``at_max`` to ``nominal_speed_m_s``, cruise, brake to stop at the goal; it
ignores every obstacle). A mover *meets* that drive when their centres come
closer than ``half_diag + r``; for every mover that meets it, its centre must
have been inside the sensor's sector (``fov_deg`` bisected by the heading,
``range_m``; the paper's detection rule) with a clear line of sight (no other
obstacle's circle across the segment from the vehicle to it) at some instant
``t <= t_meet - lead_s``. The nominal profile from t = 0 at 8 m/s reaches a
point 50-200 m along the route within 0.3 s of the lockstep companion (which
starts about 2.3 s later but cruises at 10 m/s).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.mission.scenario import ObstacleSpec, Scenario
from companion.settings import check_ranges, param

__all__ = [
    "CheckParams",
    "CheckResult",
    "Plan",
    "solvable",
    "find_plan",
    "fair",
    "nominal_distance_m",
    "nominal_time_at_s",
    "centre_line_drive",
    "route_length_m",
]


@dataclasses.dataclass(frozen=True, kw_only=True)
class CheckParams:
    """Parameters of :func:`solvable` and :func:`fair`."""

    nominal_speed_m_s: float = param(
        8.0, doc="cruise speed of the nominal centre-line drive (capped at v_max)", unit="m/s", gt=0
    )
    lead_s: float = param(
        3.0,
        doc="a meeting mover must be in the sector this long before the meeting",
        unit="s",
        ge=0,
    )
    fair_dt_s: float = param(0.05, doc="time step of the fairness drive", unit="s", gt=0)
    margin_m: float = param(
        0.2, doc="least gap kept between the body and an obstacle in a plan", unit="m", ge=0
    )
    ds_m: float = param(0.1, doc="arc-length cell of the space-time grid", unit="m", gt=0)
    dt_s: float = param(0.2, doc="time step of the space-time grid", unit="s", gt=0)
    offset_fractions: tuple[float, ...] = param(
        (0.0, -0.2, 0.2, -0.4, 0.4, -0.6, 0.6, -0.8, 0.8),
        doc="path offsets tried, as fractions of (corridor half width - body half width)",
        ge=-1,
        le=1,
        min_len=1,
    )
    corner_smoothing_m: float = param(
        10.0,
        doc="half window of the moving average that rounds the route's corners",
        unit="m",
        gt=0,
    )
    station_m: float = param(
        1.0, doc="station spacing of the lateral search around static obstacles", unit="m", gt=0
    )
    max_lateral_slope: float = param(
        0.25, doc="largest lateral change per metre along the route of a path", gt=0, le=1
    )
    lateral_smoothing_m: float = param(
        5.0,
        doc="half window of the moving average that smooths a path's lateral profile",
        unit="m",
        gt=0,
    )
    lateral_search_margin_m: float = param(
        0.3,
        doc="extra growth of static obstacles in the lateral search (room for the "
        "smoothing of the profile, which is narrowed where it would cut a grown disc)",
        unit="m",
        ge=0,
    )
    lane_change_cost_m: float = param(
        0.5,
        doc="cost of a lateral step in the lateral search, in metres of offset error",
        unit="m",
        ge=0,
    )
    start_hold_s: float = param(
        2.5, doc="the vehicle cannot move before this time (companion start-up)", unit="s", ge=0
    )
    goal_dwell_s: float = param(
        2.0, doc="the goal must stay free this long after the arrival", unit="s", ge=0
    )
    goal_tolerance_m: float = param(
        1.0, doc="stopping this close before the path's end counts as arrived", unit="m", ge=0
    )

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclasses.dataclass(frozen=True)
class CheckResult:
    """Outcome of a check.

    ``value``: for :func:`solvable` the arrival time of the plan found (s; nan
    when none); for :func:`fair` the smallest lead ``t_meet - t_first_seen``
    over the movers that meet the centre-line drive (s; inf when none meets,
    -inf when one is never seen before it meets).
    """

    ok: bool
    reason: str
    value: float = math.nan


# ---------------------------------------------------------------- route geometry


def _legs(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Waypoints with repeats merged, their leg vectors, leg lengths and leg widths."""
    wp = np.asarray(scenario.mission.waypoints_m, float)
    widths = np.asarray(scenario.mission.widths_m, float)
    seg = np.diff(wp, axis=0)
    lens = np.hypot(seg[:, 0], seg[:, 1])
    keep = lens > 1e-9
    if not keep.any():
        raise ValueError(f"{scenario.name}: the route has no leg of positive length")
    pts = np.vstack([wp[:1], wp[1:][keep]])
    return pts, seg[keep], lens[keep], widths[keep]


def route_length_m(scenario: Scenario) -> float:
    """Length of the route's centre line, m."""
    return float(_legs(scenario)[2].sum())


def _centre_at(scenario: Scenario, u_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 2) and headings (n,) (ENU rad, along the leg) at centre-line arc lengths."""
    pts, seg, lens, _ = _legs(scenario)
    cum = np.concatenate([[0.0], np.cumsum(lens)])
    u = np.clip(np.asarray(u_m, float), 0.0, cum[-1])
    i = np.clip(np.searchsorted(cum, u, side="right") - 1, 0, len(lens) - 1)
    unit = seg / lens[:, None]
    xy = pts[i] + (u - cum[i])[:, None] * unit[i]
    return xy, np.arctan2(unit[i, 1], unit[i, 0])


def nominal_distance_m(t_s, length_m: float, accel_m_s2: float, speed_m_s: float) -> np.ndarray:
    """Arc length of the nominal drive at times ``t_s``: from rest at ``accel_m_s2`` to
    ``speed_m_s``, cruise, brake at ``accel_m_s2`` to stop at ``length_m``, m."""
    t = np.asarray(t_s, float)
    a, big_l = accel_m_s2, length_m
    v = min(speed_m_s, math.sqrt(a * big_l))  # a short route never reaches the cruise speed
    t_acc = v / a
    s_acc = 0.5 * v * v / a
    t_cruise = (big_l - 2.0 * s_acc) / v
    t_end = 2.0 * t_acc + t_cruise
    s = np.where(t < t_acc, 0.5 * a * t * t, s_acc + v * (t - t_acc))
    tb = t - t_acc - t_cruise  # time into the braking
    s = np.where(tb > 0.0, big_l - s_acc + v * tb - 0.5 * a * tb * tb, s)
    return np.where(t >= t_end, big_l, np.maximum(s, 0.0))


def nominal_time_at_s(u_m: float, length_m: float, accel_m_s2: float, speed_m_s: float) -> float:
    """When the nominal drive (:func:`nominal_distance_m`) reaches arc length ``u_m``, s."""
    a = accel_m_s2
    v = min(speed_m_s, math.sqrt(a * length_m))
    s_acc = 0.5 * v * v / a
    u = min(max(u_m, 0.0), length_m)
    if u <= s_acc:
        return math.sqrt(2.0 * u / a)
    if u <= length_m - s_acc:
        return v / a + (u - s_acc) / v
    rem = length_m - u  # distance still to go while braking: rem = v_b^2 / (2 a)
    return 2.0 * v / a + (length_m - 2.0 * s_acc) / v - math.sqrt(2.0 * rem / a)


def centre_line_drive(
    scenario: Scenario, t_s: np.ndarray, params: CheckParams | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 2) and headings (n,) of the nominal centre-line drive at times ``t_s``."""
    p = params or CheckParams()
    v = scenario.vehicle
    big_l = route_length_m(scenario)
    s = nominal_distance_m(
        t_s, big_l, v.max_tangential_accel_m_s2, min(p.nominal_speed_m_s, v.max_speed_m_s)
    )
    return _centre_at(scenario, s)


def _half_diag_m(scenario: Scenario) -> float:
    v = scenario.vehicle
    return 0.5 * math.hypot(v.length_m, v.width_m)


def _positions(ob: ObstacleSpec, t_s: np.ndarray) -> np.ndarray:
    """True centres (n, 2) of an obstacle at times ``t_s``."""
    if not ob.is_moving:
        return np.broadcast_to(np.asarray(ob.center_m, float), (len(t_s), 2))
    return np.array([ob.position_at(float(t)) for t in t_s], float)


def _speed_m_s(ob: ObstacleSpec) -> float:
    vx, vy = ob.velocity_at(0.0)  # linear and circular motions keep their speed
    return math.hypot(vx, vy)


# ---------------------------------------------------------------- fairness


def fair(scenario: Scenario, params: CheckParams | None = None) -> CheckResult:
    """Every mover that meets the nominal centre-line drive is seen ``lead_s`` before.

    See the module docstring for the definitions. ``value`` is the smallest
    lead over the meeting movers.
    """
    p = params or CheckParams()
    sensor = scenario.sensor
    h = _half_diag_m(scenario)
    t = np.arange(0.0, scenario.time_limit_s + 0.5 * p.fair_dt_s, p.fair_dt_s)
    xy, heading = centre_line_drive(scenario, t, p)
    centres = [_positions(ob, t) for ob in scenario.obstacles]
    radii = [ob.radius_m for ob in scenario.obstacles]
    half_fov = math.radians(0.5 * sensor.fov_deg)
    leads: list[float] = []
    problems: list[str] = []
    for i, ob in enumerate(scenario.obstacles):
        if not ob.is_moving:
            continue
        rel = centres[i] - xy
        dist = np.hypot(rel[:, 0], rel[:, 1])
        meets = np.nonzero(dist < h + ob.radius_m)[0]
        if meets.size == 0:
            continue
        n_meet = int(meets[0])
        t_meet = float(t[n_meet])
        seen = _visible(
            rel[: n_meet + 1],
            dist[: n_meet + 1],
            heading[: n_meet + 1],
            half_fov,
            sensor.range_m,
            xy[: n_meet + 1],
            centres,
            radii,
            i,
            n_meet + 1,
        )
        first = np.nonzero(seen)[0]
        if first.size == 0:
            leads.append(-math.inf)
            problems.append(
                f"obstacle {i} meets the centre-line drive at t = {t_meet:.2f} s "
                "and is never seen before"
            )
            continue
        lead = t_meet - float(t[first[0]])
        leads.append(lead)
        if lead < p.lead_s - 1e-9:
            problems.append(
                f"obstacle {i} meets the centre-line drive at t = {t_meet:.2f} s, first seen at "
                f"t = {t[first[0]]:.2f} s (lead {lead:.2f} s < {p.lead_s:g} s)"
            )
    value = min(leads, default=math.inf)
    if problems:
        return CheckResult(False, "; ".join(problems), value)
    if not leads:
        return CheckResult(True, "no mover meets the centre-line drive", value)
    return CheckResult(
        True, f"{len(leads)} mover(s) meet the centre-line drive, least lead {value:.2f} s", value
    )


def _visible(rel, dist, heading, half_fov, range_m, xy, centres, radii, me, n) -> np.ndarray:
    """(n,) whether obstacle ``me``'s centre is in the sector with a clear line of sight."""
    bearing = np.arctan2(rel[:, 1], rel[:, 0]) - heading
    off = np.abs((bearing + math.pi) % (2.0 * math.pi) - math.pi)
    ok = (dist <= range_m) & (off <= half_fov)
    for j, (cj, rj) in enumerate(zip(centres, radii, strict=True)):
        if j == me:
            continue
        w = cj[:n] - xy  # occluder relative to the vehicle
        dd = np.maximum(dist * dist, 1e-12)
        f = np.clip((w[:, 0] * rel[:, 0] + w[:, 1] * rel[:, 1]) / dd, 0.0, 1.0)
        gap = np.hypot(w[:, 0] - f * rel[:, 0], w[:, 1] - f * rel[:, 1])
        ok &= gap >= rj
    return ok


# ---------------------------------------------------------------- solvability


def _smooth(x: np.ndarray, w: int) -> np.ndarray:
    """Moving average of half window ``w`` samples along axis 0, padded by point reflection at
    the ends (which keeps the end values and straight lines exact)."""
    w = min(len(x) - 1, w)
    if w < 1:
        return x
    ker = np.ones(2 * w + 1) / (2 * w + 1)
    cols = x.reshape(len(x), -1).T
    out = [
        np.convolve(np.pad(c, w, mode="reflect", reflect_type="odd"), ker, "valid") for c in cols
    ]
    return np.column_stack(out).reshape(x.shape)


def _paths(scenario: Scenario, p: CheckParams):
    """Yield ``(offset_m, points (n, 2))``: one path per preferred offset, resampled every
    <= ds_m, from the start to the goal inside the corridor (distinct paths only).

    The centre line has its corners rounded (moving average over +-corner_smoothing_m).
    A path keeps to its preferred lateral offset except where a static obstacle's grown
    disc or the corridor forbids it: a Viterbi search over stations (every station_m) and
    lanes (every max_lateral_slope * station_m), one lane step per station at most,
    minimising sum |offset - preferred| + lane_change_cost_m per step, from and to offset 0;
    its lateral profile is then smoothed (+-lateral_smoothing_m, or the widest of a half,
    a quarter or none that keeps the path clear of the grown static discs).
    """
    pts, seg, lens, widths = _legs(scenario)
    big_l = float(lens.sum())
    veh = scenario.vehicle
    n = int(math.ceil(big_l / p.ds_m)) + 1
    u = np.linspace(0.0, big_l, n)
    centre, _ = _centre_at(scenario, u)
    if len(lens) > 1:
        centre = _smooth(centre, int(round(p.corner_smoothing_m / p.ds_m)))
    grad = np.gradient(centre, axis=0)
    hs = np.arctan2(grad[:, 1], grad[:, 0])
    normal = np.column_stack([-np.sin(hs), np.cos(hs)])

    m = max(2, int(math.ceil(big_l / p.station_m)) + 1)
    st = np.round(np.linspace(0, n - 1, m)).astype(int)
    du = big_l / (m - 1)
    step = p.max_lateral_slope * du
    room = 0.5 * float(widths.max()) - 0.5 * veh.width_m
    nl = int(math.floor(room / step))
    lanes = step * np.arange(-nl, nl + 1)
    grid = centre[st][:, None, :] + lanes[None, :, None] * normal[st][:, None, :]  # (m, J, 2)
    flat = grid.reshape(-1, 2)
    free = _inside_mask(flat, pts, seg, lens, widths, 0.5 * veh.width_m)
    statics = [ob for ob in scenario.obstacles if not ob.is_moving]
    head_st = np.broadcast_to(hs[st][:, None], (m, len(lanes))).reshape(-1)
    tilt = math.atan(p.max_lateral_slope)
    for ob in statics:
        (cx, cy), need = ob.center_m, p.margin_m + p.lateral_search_margin_m
        for dpsi in (-tilt, 0.0, tilt):  # the body's heading on a lane change
            free &= (
                _rect_clearance(
                    flat[:, 0],
                    flat[:, 1],
                    head_st + dpsi,
                    veh.length_m,
                    veh.width_m,
                    cx,
                    cy,
                    ob.radius_m,
                )
                >= need
            )
    free = free.reshape(m, len(lanes))
    if not (free[0, nl] and free[-1, nl]):
        return
    seen: set[bytes] = set()
    wl = int(round(p.lateral_smoothing_m / p.ds_m))
    for frac in p.offset_fractions:
        want = frac * (0.5 * float(widths.min()) - 0.5 * veh.width_m)
        lane_idx = _viterbi(free, lanes, want, p.lane_change_cost_m, nl)
        if lane_idx is None:
            continue
        key = lane_idx.astype(np.int16).tobytes()
        if key in seen:
            continue
        seen.add(key)
        raw = np.interp(u, u[st], lanes[lane_idx])
        for frac_w in (1.0, 0.5, 0.25, 0.0):  # the widest smoothing that keeps clear
            xy = centre + _smooth(raw, int(wl * frac_w))[:, None] * normal
            if (
                _clear_of_statics(xy, statics, veh, p.margin_m + p.ds_m)
                and _inside_mask(xy, pts, seg, lens, widths, 0.5 * veh.width_m).all()
            ):
                break
        else:
            continue
        d = np.hypot(*np.diff(xy, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(d)])
        k = int(math.ceil(s[-1] / p.ds_m)) + 1
        si = np.linspace(0.0, s[-1], k)
        yield want, np.column_stack([np.interp(si, s, xy[:, 0]), np.interp(si, s, xy[:, 1])])


def _clear_of_statics(xy: np.ndarray, statics, veh, need_m: float) -> bool:
    """The body along the polyline ``xy`` (heading along it) keeps ``need_m`` from every static."""
    d = np.gradient(xy, axis=0)
    head = np.arctan2(d[:, 1], d[:, 0])
    for ob in statics:
        (cx, cy) = ob.center_m
        gap = _rect_clearance(
            xy[:, 0], xy[:, 1], head, veh.length_m, veh.width_m, cx, cy, ob.radius_m
        )
        if gap.min() < need_m:
            return False
    return True


def _viterbi(free, lanes, want_m, change_cost_m, start_lane):
    """Lane index per station (m,) of the cheapest admissible profile; None if there is none."""
    m, nj = free.shape
    cost_lane = np.abs(lanes - want_m)
    cost = np.full(nj, np.inf)
    cost[start_lane] = 0.0
    back = np.zeros((m, nj), np.int16)
    for i in range(1, m):
        stay = cost
        up = np.concatenate([[np.inf], cost[:-1]]) + change_cost_m  # from lane j - 1
        down = np.concatenate([cost[1:], [np.inf]]) + change_cost_m  # from lane j + 1
        choice = np.argmin(np.vstack([stay, up, down]), axis=0)
        best = np.choose(choice, [stay, up, down])
        back[i] = np.arange(nj) - np.array([0, 1, -1])[choice]
        # the last stations are pulled to offset 0 by the end condition only
        cost = np.where(free[i], best + cost_lane, np.inf)
    if not math.isfinite(cost[start_lane]):
        return None
    idx = np.empty(m, int)
    idx[-1] = start_lane
    for i in range(m - 1, 0, -1):
        idx[i - 1] = back[i, idx[i]]
    return idx


def _inside_mask(xy, pts, seg, lens, widths, half_body_m) -> np.ndarray:
    """(n,) points within (leg half width - half_body_m) of some leg."""
    inside = np.zeros(len(xy), bool)
    for a, d, ln, wd in zip(pts[:-1], seg, lens, widths, strict=True):
        f = np.clip(((xy - a) @ d) / (ln * ln), 0.0, 1.0)
        e = xy - a - f[:, None] * d
        inside |= np.hypot(e[:, 0], e[:, 1]) <= 0.5 * wd - half_body_m + 1e-9
    return inside


def _speed_caps(path, ds_m: float, v_unit: float, k_max: int, ar_max: float, yaw_rate_max: float):
    """(n,) largest speed level per path cell: v^2 |kappa| <= ar_max and v |kappa| <=
    yaw_rate_max, with the curvature smoothed over 1 m."""
    d = np.diff(path, axis=0)
    th = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    kappa = np.abs(np.diff(th)) / ds_m
    w = max(1, int(round(0.5 / ds_m)))
    kappa = np.convolve(np.pad(kappa, w, mode="edge"), np.ones(2 * w + 1) / (2 * w + 1), "valid")
    kappa = np.concatenate([[kappa[0]], kappa, [kappa[-1]]])
    with np.errstate(divide="ignore"):
        kap = np.maximum(kappa, 1e-12)
        vcap = np.minimum(np.sqrt(ar_max / kap), yaw_rate_max / kap)
    return np.minimum(np.floor(vcap / v_unit + 1e-9), k_max).astype(int)


def _rect_clearance(px, py, heading, length_m, width_m, cx, cy, r):
    """Signed distance from the body (centre px, py; heading rad) to a circle (broadcasts), m.

    The same formula as the simulator's truth monitor: exact while the circle's
    centre is outside the rectangle, negative (overlap) otherwise.
    """
    c, s = np.cos(heading), np.sin(heading)
    dx, dy = cx - px, cy - py
    bx = np.abs(c * dx + s * dy) - 0.5 * length_m
    by = np.abs(-s * dx + c * dy) - 0.5 * width_m
    outside = np.hypot(np.maximum(bx, 0.0), np.maximum(by, 0.0))
    return outside + np.minimum(np.maximum(bx, by), 0.0) - r


def _occupancy(scenario, path, heading, t, p: CheckParams, ds: float):
    """(n_t, n_s) bool: the body at path cell s (heading along the path) is closer than
    ``margin_m + |v_obs| dt_s / 2 + ds`` to an obstacle at time t."""
    v = scenario.vehicle
    h = _half_diag_m(scenario)
    occ = np.zeros((len(t), len(path)), bool)
    for ob in scenario.obstacles:
        need = p.margin_m + 0.5 * _speed_m_s(ob) * p.dt_s + ds
        c = _positions(ob, t)
        reach = ob.radius_m + h + need  # beyond this from the centre the body cannot be near
        lo, hi = c.min(axis=0) - reach, c.max(axis=0) + reach
        cols = np.nonzero(np.all((path >= lo) & (path <= hi), axis=1))[0]
        if cols.size == 0:
            continue
        q, hq = path[cols], heading[cols]
        if not ob.is_moving:
            d = _rect_clearance(
                q[:, 0], q[:, 1], hq, v.length_m, v.width_m, c[0, 0], c[0, 1], ob.radius_m
            )
            occ[:, cols[d < need]] = True
            continue
        d = _rect_clearance(
            q[None, :, 0],
            q[None, :, 1],
            hq[None, :],
            v.length_m,
            v.width_m,
            c[:, None, 0],
            c[:, None, 1],
            ob.radius_m,
        )
        occ[:, cols] |= d < need
    return occ


def _search(occ, caps, ds, p: CheckParams, scenario: Scenario, keep: bool = False):
    """Earliest arrival at the path's end at rest: ``(t_s, cells)``.

    ``t_s`` is nan when there is none; ``cells`` (only with ``keep``) is the path
    cell index at every grid time from 0 to the arrival (one trajectory).
    """
    v = scenario.vehicle
    n_t, n_s = occ.shape
    v_unit = ds / p.dt_s
    k_max = int(math.floor(v.max_speed_m_s / v_unit + 1e-9))
    dk = int(math.floor(v.max_tangential_accel_m_s2 * p.dt_s / v_unit + 1e-9))
    if k_max < 1 or dk < 1:
        raise ValueError("grid too coarse: ds_m / dt_s must be <= v_max and <= at_max dt_s")
    ks = np.arange(k_max + 1)
    s_idx = np.arange(n_s)[:, None]
    dest = s_idx + ks[None, :]  # (n_s, K+1) cell reached moving k cells
    inside = dest < n_s
    dest_c = np.minimum(dest, n_s - 1)
    capmask = ks[None, :] <= caps[:, None]
    goal_from = max(0, n_s - 1 - int(math.floor(p.goal_tolerance_m / ds)))
    dwell = int(math.ceil(p.goal_dwell_s / p.dt_s))
    hold = int(math.ceil(p.start_hold_s / p.dt_s))
    reach = np.zeros((n_s, k_max + 1), bool)
    reach[0, 0] = True
    history: list[np.ndarray] = []
    for n in range(hold, n_t - 1):
        if keep:
            history.append(np.packbits(reach, axis=None))
        pre = reach.copy()
        for j in range(1, dk + 1):
            pre[:, j:] |= reach[:, :-j]
            pre[:, :-j] |= reach[:, j:]
        both = occ[n] | occ[n + 1]
        cum = np.concatenate([[0], np.cumsum(both)])
        free = (cum[dest_c + 1] - cum[s_idx]) == 0
        ok = pre & free & inside
        new = np.zeros_like(reach)
        new[dest_c[ok], np.broadcast_to(ks, ok.shape)[ok]] = True
        new &= capmask
        if not new.any():
            return math.nan, ()
        stopped = np.nonzero(new[goal_from:, 0])[0]
        for s in stopped + goal_from:
            if not occ[n + 1 : n + 2 + dwell, s].any():
                if not keep:
                    return (n + 1) * p.dt_s, ()
                return (n + 1) * p.dt_s, _backtrack(history, int(s), hold, dk, reach.shape)
        reach = new
    return math.nan, ()


def _backtrack(history, s_end: int, hold: int, dk: int, shape) -> tuple[int, ...]:
    """Cells at grid times 0 .. arrival of one trajectory ending at rest in ``s_end``.

    Any reachable predecessor works: a state was set only through transitions whose
    swept interval was free, and that test depends on the source cell, the speed and
    the time, not on the predecessor's speed.
    """
    n_s, nk = shape
    cells = [s_end]
    s, k = s_end, 0
    for packed in reversed(history):
        prev = np.unpackbits(packed, count=n_s * nk).reshape(n_s, nk).astype(bool)
        src = s - k
        lo, hi = max(0, k - dk), min(nk - 1, k + dk)
        ks = np.nonzero(prev[src, lo : hi + 1])[0]
        if ks.size == 0:
            raise RuntimeError("no predecessor: the search history is inconsistent")
        s, k = src, int(lo + ks[0])
        cells.append(s)
    cells.extend([0] * hold)
    return tuple(reversed(cells))


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """A full-knowledge plan found by :func:`find_plan`: the vehicle's centre at grid times.

    ``t_s`` (n,) from 0 every ``dt_s`` to the arrival, ``xy_m`` (n, 2) on the path
    and ``heading_rad`` (n,) the path's tangent there; empty when no plan exists.
    """

    result: CheckResult
    t_s: np.ndarray
    xy_m: np.ndarray
    heading_rad: np.ndarray


def solvable(scenario: Scenario, params: CheckParams | None = None) -> CheckResult:
    """Some path has a collision-free speed profile to the goal (full knowledge).

    See the module docstring. ``value`` is the arrival time of the first plan
    found (paths tried in the order of ``offset_fractions``).
    """
    return _solve(scenario, params or CheckParams(), keep=False).result


def find_plan(scenario: Scenario, params: CheckParams | None = None) -> Plan:
    """:func:`solvable` and the trajectory it found (to verify it independently)."""
    return _solve(scenario, params or CheckParams(), keep=True)


def _solve(scenario: Scenario, p: CheckParams, keep: bool) -> Plan:
    empty = np.zeros(0)
    v = scenario.vehicle
    t = np.arange(0.0, scenario.time_limit_s + 0.5 * p.dt_s, p.dt_s)
    hold = int(math.ceil(p.start_hold_s / p.dt_s))
    start = np.asarray(scenario.mission.waypoints_m[0], float)[None, :]
    head0 = np.array([scenario.mission.start_heading_enu_rad])
    occ0 = _occupancy(scenario, start, head0, t[: hold + 1], p, 0.0)[:, 0]
    if occ0.any():
        when = float(t[int(np.argmax(occ0))])
        if when == 0.0:
            why = "the vehicle's start is in collision at t = 0"
        else:
            why = (
                f"an obstacle reaches the start at t = {when:.1f} s, before the vehicle "
                f"can move (t = {p.start_hold_s:g} s)"
            )
        return Plan(CheckResult(False, why), empty, np.zeros((0, 2)), empty)
    tried = 0
    for offset, path in _paths(scenario, p):
        tried += 1
        ds = float(np.hypot(*(path[1] - path[0])))
        v_unit = ds / p.dt_s
        k_max = int(math.floor(v.max_speed_m_s / v_unit + 1e-9))
        caps = _speed_caps(path, ds, v_unit, k_max, v.max_radial_accel_m_s2, v.max_yaw_rate_rad_s)
        d = np.gradient(path, axis=0)
        head = np.arctan2(d[:, 1], d[:, 0])
        occ = _occupancy(scenario, path, head, t, p, ds)
        arrival, cells = _search(occ, caps, ds, p, scenario, keep)
        if math.isfinite(arrival):
            res = CheckResult(
                True, f"offset {offset:+.2f} m: at the goal at rest at t = {arrival:.1f} s", arrival
            )
            if not keep:
                return Plan(res, empty, np.zeros((0, 2)), empty)
            idx = np.asarray(cells, int)
            return Plan(res, t[: len(idx)], path[idx], head[idx])
    if tried == 0:
        why = "no path from the start to the goal passes the static obstacles in the corridor"
    else:
        why = (
            f"no plan reaches the goal by t = {scenario.time_limit_s:g} s on any of {tried} "
            "distinct paths around the static obstacles"
        )
    return Plan(CheckResult(False, why), empty, np.zeros((0, 2)), empty)
