"""Seeded moving-obstacle scenarios, kept only when solvable and fair.

Command::

    python -m companion.worlds.generate --out configs/scenarios/moving --count 64 --seed 0

writes one TOML per kept scenario (``moving-<class>-<NNN>.toml``) and prints,
per class, how many candidates were generated, rejected as unfair, rejected as
unsolvable, and kept (:mod:`companion.worlds.check`; the cheap fairness check
runs first, so a candidate that is both is counted as unfair). The same seed
gives the same files, byte for byte.

Every scenario: a route of 100-250 m (one straight leg at a random compass
heading, or two legs with a bend of 10-30 deg for ``among-static``), the
default vehicle (2 x 3 m, 10 m/s, at_max 3, ar_max 5 m/s^2), the sensor
(120 deg x 40 m), 0.2 m position noise, and ``time_limit_s`` = route / 5 m/s +
30 s. Movers "timed to meet" are placed so that they are at their meeting
point when the nominal centre-line drive (:func:`check.nominal_time_at_s`: from
rest at at_max to 8 m/s, which the lockstep companion matches within 0.3 s
50-200 m along) is there, plus a uniform offset of +-1 s. Positions are written
with 3 decimals, and the checks judge the scenario read back from that text.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from companion.mission.scenario import Scenario, compass_deg_to_enu_rad, parse_scenario
from companion.worlds.check import CheckParams, fair, nominal_time_at_s, solvable

__all__ = ["CLASSES", "Candidate", "generate", "dumps_toml", "main"]

NOMINAL_SPEED_M_S = 8.0  # the checks' nominal centre-line drive (CheckParams default)
AT_MAX_M_S2 = 3.0
MEET_JITTER_S = 1.0


# ---------------------------------------------------------------- TOML writing


def _fmt_float(x: float) -> str:
    if not math.isfinite(x):
        raise ValueError(f"cannot write {x!r} to TOML")
    s = f"{x:.3f}".rstrip("0")
    s = s + "0" if s.endswith(".") else s
    return "0.0" if s == "-0.0" else s


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return _fmt_float(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(doc: dict, header: str = "") -> str:
    """TOML text of ``doc``: scalars and arrays, tables of those, and arrays of tables.

    Enough for scenario files (``tomllib`` only reads); comments from ``header``.
    """
    out = [f"# {line}" if line else "#" for line in header.splitlines()]
    scalars = {
        k: v
        for k, v in doc.items()
        if not isinstance(v, dict) and (not isinstance(v, list) or _plain(v))
    }
    tables = {k: v for k, v in doc.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in doc.items() if isinstance(v, list) and not _plain(v)}
    out += [f"{k} = {_fmt(v)}" for k, v in scalars.items()]
    for k, tab in tables.items():
        out += ["", f"[{k}]"] + [f"{kk} = {_fmt(vv)}" for kk, vv in tab.items()]
    for k, rows in arrays.items():
        for row in rows:
            out += ["", f"[[{k}]]"] + [f"{kk} = {_fmt(vv)}" for kk, vv in row.items()]
    return "\n".join(out) + "\n"


def _plain(v: list) -> bool:
    return not any(isinstance(x, dict) for x in v)


# ---------------------------------------------------------------- route frame


@dataclasses.dataclass(frozen=True)
class Route:
    """A route from (0, 0): legs of given lengths, turning by ``bends_deg`` (CCW positive).

    Route frame: ``u`` along the centre line (m), ``v`` to its left (m); a
    velocity ``(du, dv)`` is taken in the frame of the leg holding ``u``.
    """

    lengths_m: tuple[float, ...]
    width_m: float
    compass_deg: float
    bends_deg: tuple[float, ...] = ()

    @property
    def length_m(self) -> float:
        return float(sum(self.lengths_m))

    def _leg(self, u_m: float) -> tuple[np.ndarray, float, float]:
        """Start point, ENU heading and start arc length of the leg holding ``u_m``."""
        yaw = compass_deg_to_enu_rad(self.compass_deg)
        p, u0 = np.zeros(2), 0.0
        for i, ln in enumerate(self.lengths_m):
            if u_m <= u0 + ln or i == len(self.lengths_m) - 1:
                return p, yaw, u0
            p = p + ln * np.array([math.cos(yaw), math.sin(yaw)])
            u0 += ln
            yaw += math.radians(self.bends_deg[i])
        raise AssertionError("unreachable")

    def xy(self, u_m: float, v_m: float = 0.0) -> tuple[float, float]:
        p, yaw, u0 = self._leg(u_m)
        e, n = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
        q = p + (u_m - u0) * e + v_m * n
        return float(q[0]), float(q[1])

    def vec(self, u_m: float, du: float, dv: float) -> tuple[float, float]:
        _, yaw, _ = self._leg(u_m)
        c, s = math.cos(yaw), math.sin(yaw)
        return c * du - s * dv, s * du + c * dv

    def yaw(self, u_m: float) -> float:
        return self._leg(u_m)[1]

    def waypoints(self) -> list[list[float]]:
        pts = [[0.0, 0.0]]
        u = 0.0
        for ln in self.lengths_m:
            u += ln
            x, y = self.xy(u - 1e-9) if u < self.length_m else self.xy(u)
            pts.append([x, y])
        return pts

    def t_meet(self, u_m: float) -> float:
        """When the nominal centre-line drive reaches ``u_m``, s."""
        return nominal_time_at_s(u_m, self.length_m, AT_MAX_M_S2, NOMINAL_SPEED_M_S)


def _r3(x: float) -> float:
    return round(float(x), 3)


def _xy3(p) -> list[float]:
    return [_r3(p[0]), _r3(p[1])]


# ---------------------------------------------------------------- obstacles


def _crosser(rng, route: Route, u_c: float, speed: float, angle_deg: float, radius: float):
    """A linear mover crossing the centre line at ``u_c``, timed to meet (+- jitter).

    ``angle_deg`` between its path and the route (90 perpendicular); it comes from
    a random side and, when diagonal, moves with or against the route at random.
    """
    side = rng.choice([-1.0, 1.0])
    along = rng.choice([-1.0, 1.0]) if angle_deg < 89.9 else 0.0
    jitter = rng.uniform(-MEET_JITTER_S, MEET_JITTER_S)
    t_c = route.t_meet(u_c) + jitter
    a = math.radians(angle_deg)
    du, dv = speed * along * math.cos(a), -side * speed * math.sin(a)
    vel = route.vec(u_c, du, dv)
    x0, y0 = route.xy(u_c)
    ob = {
        "kind": "linear",
        "center_m": _xy3((x0 - vel[0] * t_c, y0 - vel[1] * t_c)),
        "velocity_m_s": _xy3(vel),
        "radius_m": _r3(radius),
    }
    way = (
        "perpendicular"
        if along == 0.0
        else (f"{angle_deg:.0f} deg to the route, {'with' if along > 0 else 'against'} it")
    )
    text = (
        f"crosser {speed:.1f} m/s {way} from the {'left' if side > 0 else 'right'}, radius "
        f"{radius:.1f} m, on the centre line {u_c:.0f} m along at t = {t_c:.1f} s "
        f"(nominal {t_c - jitter:.1f} s {jitter:+.1f} s)"
    )
    return ob, text


def _head_on(rng, route: Route, u_m: float, speed: float, lateral: float, radius: float):
    """A linear mover coming down the route, meeting the nominal drive near ``u_m``."""
    t_m = route.t_meet(u_m) + rng.uniform(-MEET_JITTER_S, MEET_JITTER_S)
    u0 = u_m + speed * t_m
    vel = route.vec(u_m, -speed, 0.0)
    x, y = route.xy(u_m, lateral)
    ob = {
        "kind": "linear",
        "center_m": _xy3((x - vel[0] * t_m, y - vel[1] * t_m)),
        "velocity_m_s": _xy3(vel),
        "radius_m": _r3(radius),
    }
    text = (
        f"head-on mover {speed:.1f} m/s, {lateral:+.1f} m off the centre line, radius "
        f"{radius:.1f} m, starting {u0:.0f} m along, meeting near {u_m:.0f} m at "
        f"t = {t_m:.1f} s"
    )
    return ob, text


def _slow_mover(route: Route, u0: float, speed: float, lateral: float, radius: float):
    vel = route.vec(u0, speed, 0.0)
    ob = {
        "kind": "linear",
        "center_m": _xy3(route.xy(u0, lateral)),
        "velocity_m_s": _xy3(vel),
        "radius_m": _r3(radius),
    }
    text = (
        f"slow mover {speed:.1f} m/s along the route, starting {u0:.0f} m ahead, "
        f"{lateral:+.1f} m off the centre line, radius {radius:.1f} m"
    )
    return ob, text


def _orbiter(
    rng, route: Route, u_c: float, centre_v: float, orbit_r: float, speed: float, radius: float
):
    """A circular mover whose orbit crosses the centre line, at its first crossing when the
    nominal drive is (+- jitter)."""
    omega = rng.choice([-1.0, 1.0]) * speed / orbit_r
    half = math.sqrt(orbit_r**2 - centre_v**2)
    u_x = u_c - half  # the crossing the vehicle reaches first
    jitter = rng.uniform(-MEET_JITTER_S, MEET_JITTER_S)
    t_x = route.t_meet(u_x) + jitter
    yaw = route.yaw(u_c)
    a_x = math.atan2(-centre_v, -half) + yaw  # world angle of the crossing on the orbit
    phase = (a_x - omega * t_x) % (2.0 * math.pi)
    ob = {
        "kind": "circular",
        "orbit_center_m": _xy3(route.xy(u_c, centre_v)),
        "orbit_radius_m": _r3(orbit_r),
        "angular_speed_rad_s": round(omega, 4),
        "phase_rad": round(phase, 4),
        "radius_m": _r3(radius),
    }
    text = (
        f"orbiter {speed:.1f} m/s {'CCW' if omega > 0 else 'CW'} on a {orbit_r:.1f} m circle "
        f"centred {u_c:.0f} m along, {centre_v:+.1f} m off the centre line, radius "
        f"{radius:.1f} m, crossing the centre line {u_x:.0f} m along at t = {t_x:.1f} s"
    )
    return ob, text


def _static(route: Route, u: float, v: float, radius: float):
    return {"kind": "static", "center_m": _xy3(route.xy(u, v)), "radius_m": _r3(radius)}


def _random_mover(rng, route: Route, u: float, kinds=("perp", "diag", "head-on", "orbiter")):
    kind = kinds[int(rng.integers(len(kinds)))]
    r = rng.uniform(0.6, 1.5)
    if kind == "perp":
        return _crosser(rng, route, u, rng.uniform(1, 5), 90.0, r)
    if kind == "diag":
        return _crosser(rng, route, u, rng.uniform(1, 5), rng.uniform(30, 60), r)
    if kind == "head-on":
        return _head_on(rng, route, u, rng.uniform(1, 5), rng.uniform(-1.5, 1.5), r)
    if kind == "overtake":
        return _slow_mover(route, u, rng.uniform(0.5, 1.5), rng.uniform(-1, 1), r)
    orbit_r = rng.uniform(4, 8)
    return _orbiter(rng, route, u, rng.uniform(-0.6, 0.6) * orbit_r, orbit_r, rng.uniform(1, 4), r)


def _spread(rng, lo: float, hi: float, n: int, gap: float, tries: int = 200) -> list[float]:
    """``n`` sorted uniform draws in [lo, hi] at least ``gap`` apart (fewer if impossible)."""
    for _ in range(tries):
        xs = np.sort(rng.uniform(lo, hi, n))
        if n < 2 or np.diff(xs).min() >= gap:
            return [float(x) for x in xs]
    return [float(x) for x in np.linspace(lo, hi, n)] if (hi - lo) >= gap * (n - 1) else [lo]


def _route(rng, lo_m, hi_m, w_lo, w_hi) -> Route:
    return Route(
        (round(rng.uniform(lo_m, hi_m), 1),),
        round(rng.uniform(w_lo, w_hi) * 2) / 2,
        float(rng.integers(0, 360)),
    )


# ---------------------------------------------------------------- classes


@dataclasses.dataclass(frozen=True)
class Candidate:
    """A generated world before the checks: the route, its obstacles and their story."""

    route: Route
    obstacles: tuple[dict, ...]
    text: str


def _g_crosser_perp(rng) -> Candidate:
    route = _route(rng, 100, 200, 10, 20)
    ob, text = _crosser(
        rng,
        route,
        rng.uniform(0.35, 0.75) * route.length_m,
        rng.uniform(1, 5),
        90.0,
        rng.uniform(0.6, 1.5),
    )
    return Candidate(route, (ob,), text)


def _g_crosser_diag(rng) -> Candidate:
    route = _route(rng, 100, 200, 10, 20)
    ob, text = _crosser(
        rng,
        route,
        rng.uniform(0.35, 0.75) * route.length_m,
        rng.uniform(1, 5),
        rng.uniform(30, 60),
        rng.uniform(0.6, 1.5),
    )
    return Candidate(route, (ob,), text)


def _g_head_on(rng) -> Candidate:
    route = _route(rng, 120, 220, 12, 20)
    ob, text = _head_on(
        rng,
        route,
        rng.uniform(0.4, 0.7) * route.length_m,
        rng.uniform(1, 5),
        rng.uniform(-1.5, 1.5),
        rng.uniform(0.6, 1.5),
    )
    return Candidate(route, (ob,), text)


def _g_overtake(rng) -> Candidate:
    route = _route(rng, 150, 250, 12, 20)
    ob, text = _slow_mover(
        route, rng.uniform(20, 50), rng.uniform(0.5, 1.5), rng.uniform(-1, 1), rng.uniform(0.6, 1.5)
    )
    return Candidate(route, (ob,), text)


def _g_convoy(rng) -> Candidate:
    route = _route(rng, 120, 220, 10, 20)
    n = int(rng.integers(3, 5))
    gap = rng.uniform(9, 13)
    speed = rng.uniform(1, 5)
    angle = 90.0 if rng.random() < 0.6 else rng.uniform(30, 60)
    radius = rng.uniform(0.6, 1.2)
    u_c = rng.uniform(0.35, 0.7) * route.length_m
    lead, text = _crosser(rng, route, u_c, speed, angle, radius)
    timed = int(rng.integers(n))  # the member timed to meet the vehicle
    (x, y), (vx, vy) = lead["center_m"], lead["velocity_m_s"]
    ux, uy = vx / speed, vy / speed
    obs = []
    for i in range(n):
        back = (i - timed) * gap  # members behind the timed one start further back
        obs.append({**lead, "center_m": _xy3((x - ux * back, y - uy * back))})
    text = f"convoy of {n} crossers {gap:.1f} m apart, member {timed} timed: " + text
    return Candidate(route, tuple(obs), text)


def _g_orbiter(rng) -> Candidate:
    route = _route(rng, 100, 200, 12, 22)
    orbit_r = rng.uniform(4, 10)
    ob, text = _orbiter(
        rng,
        route,
        rng.uniform(0.4, 0.7) * route.length_m,
        rng.uniform(-0.6, 0.6) * orbit_r,
        orbit_r,
        rng.uniform(1, 4),
        rng.uniform(0.6, 1.5),
    )
    return Candidate(route, (ob,), text)


def _g_several(rng) -> Candidate:
    route = _route(rng, 180, 250, 12, 20)
    n = int(rng.integers(2, 4))
    us = _spread(rng, 0.25 * route.length_m, 0.8 * route.length_m, n, 30.0)
    parts = [
        _random_mover(rng, route, u, ("perp", "diag", "head-on", "orbiter", "overtake")) for u in us
    ]
    return Candidate(
        route, tuple(o for o, _ in parts), f"{len(parts)} movers: " + "; ".join(t for _, t in parts)
    )


def _g_among_static(rng) -> Candidate:
    length = rng.uniform(120, 220)
    width = round(rng.uniform(14, 22) * 2) / 2
    heading = float(rng.integers(0, 360))
    if rng.random() < 0.5:
        first = round(rng.uniform(0.4, 0.6) * length, 1)
        bend = float(rng.choice([-1, 1]) * rng.uniform(10, 30))
        route = Route((first, round(length - first, 1)), width, heading, (round(bend, 1),))
    else:
        route = Route((round(length, 1),), width, heading)
    big_l = route.length_m
    n_static = int(rng.integers(2, 5))
    us = _spread(rng, 20.0, big_l - 20.0, n_static, 15.0)
    obs, bits = [], []
    for u in us:
        r = rng.uniform(1.0, 2.5)
        v = rng.uniform(-0.5, 0.5) * (0.5 * width - r)
        obs.append(_static(route, u, v, r))
        bits.append(f"{u:.0f} m along {v:+.1f} m r {r:.1f} m")
    n_mov = int(rng.integers(1, 3))
    movers = []
    for u in _spread(rng, 0.3 * big_l, 0.75 * big_l, n_mov, 25.0):
        ob, text = _random_mover(rng, route, u)
        obs.append(ob)
        movers.append(text)
    shape = (
        f"bend {route.bends_deg[0]:+.0f} deg at {route.lengths_m[0]:.0f} m"
        if route.bends_deg
        else "straight"
    )
    text = (
        f"{shape}; {n_static} static obstacles ({'; '.join(bits)}); "
        f"{n_mov} mover(s): {'; '.join(movers)}"
    )
    return Candidate(route, tuple(obs), text)


def _g_pinch(rng) -> Candidate:
    route = _route(rng, 120, 200, 12, 20)
    half_w = 0.5 * route.width_m
    u_p = rng.uniform(0.4, 0.65) * route.length_m
    gap = rng.uniform(4.5, 7.0)  # surface to surface, for a 2 m wide body
    v_g = rng.uniform(-1.0, 1.0)
    r_w = rng.uniform(1.5, 2.5)
    obs = []
    for side in (1.0, -1.0):  # a wall of overlapping discs from the gap's edge to the wall
        v = v_g + side * (0.5 * gap + r_w)
        while abs(v) - r_w < half_w:
            obs.append(_static(route, u_p, v, r_w))
            v += side * r_w
    roll = rng.random()
    if roll < 0.5:
        mover, mtext = _head_on(
            rng,
            route,
            u_p + rng.uniform(-10, 10),
            rng.uniform(1, 3),
            v_g + rng.uniform(-0.5, 0.5),
            rng.uniform(0.6, 1.2),
        )
    elif roll < 0.7:
        mover, mtext = _slow_mover(
            route,
            u_p - rng.uniform(5, 25),
            rng.uniform(0.5, 1.5),
            v_g + rng.uniform(-0.5, 0.5),
            rng.uniform(0.6, 1.2),
        )
    else:
        u_c = u_p + rng.choice([-1.0, 1.0]) * rng.uniform(8, 15)
        mover, mtext = _crosser(rng, route, u_c, rng.uniform(1, 5), 90.0, rng.uniform(0.6, 1.2))
    obs.append(mover)
    text = (
        f"pinch {u_p:.0f} m along: gap {gap:.1f} m centred {v_g:+.1f} m between walls of "
        f"r {r_w:.1f} m discs; {mtext}"
    )
    return Candidate(route, tuple(obs), text)


def _g_fig19(rng) -> Candidate:
    route = Route((round(rng.uniform(140, 200), 1),), round(rng.uniform(18, 24) * 2) / 2, 0.0)
    big_l = route.length_m
    kinds = ["perp", "diag", "head-on", "orbiter", "orbiter"]
    kinds += [str(rng.choice(["perp", "diag", "orbiter"])) for _ in range(int(rng.integers(0, 3)))]
    us = _spread(rng, 0.2 * big_l, 0.85 * big_l, len(kinds), 12.0)
    obs, bits = [], []
    for kind, u in zip(rng.permutation(kinds), us, strict=False):
        ob, text = _random_mover(rng, route, u, (str(kind),))
        ob["radius_m"] = _r3(rng.uniform(0.8, 3.0))  # "different sizes"
        obs.append(ob)
        bits.append(text.split(", radius")[0] + f", radius {ob['radius_m']:.1f} m")
    text = (
        "approximation of the paper's Fig. 19 (no coordinates are given there: a corridor "
        "between two vertical lines filled with moving obstacles of different sizes, linear "
        f"and circular; sizes, speeds and positions drawn here): {len(obs)} movers: "
        + "; ".join(bits)
    )
    return Candidate(route, tuple(obs), text)


@dataclasses.dataclass(frozen=True)
class ClassSpec:
    name: str
    doc: str
    make: Callable[[np.random.Generator], Candidate]


CLASSES: tuple[ClassSpec, ...] = (
    ClassSpec(
        "crosser-perp",
        "one crosser perpendicular to the route, 1-5 m/s, timed to meet",
        _g_crosser_perp,
    ),
    ClassSpec(
        "crosser-diag",
        "one crosser at 30-60 deg to the route (with or against it), 1-5 m/s, timed to meet",
        _g_crosser_diag,
    ),
    ClassSpec(
        "head-on",
        "one mover coming down the route at 1-5 m/s, within 1.5 m of the centre line",
        _g_head_on,
    ),
    ClassSpec(
        "overtake", "a slow mover (0.5-1.5 m/s) ahead, same direction, to overtake", _g_overtake
    ),
    ClassSpec(
        "convoy", "3-4 crossers 9-13 m apart (perpendicular or diagonal), one timed", _g_convoy
    ),
    ClassSpec(
        "orbiter",
        "a mover on a 4-10 m circle crossing the centre line, 1-4 m/s, at "
        "its first crossing when the vehicle is",
        _g_orbiter,
    ),
    ClassSpec(
        "several", "2-3 movers of mixed classes meeting at points 30 m apart or more", _g_several
    ),
    ClassSpec(
        "among-static",
        "2-4 static obstacles and 1-2 movers, half of them on a route with one 10-30 deg bend",
        _g_among_static,
    ),
    ClassSpec(
        "pinch",
        "walls of static discs narrowing the corridor to a 4.5-7 m gap, plus a "
        "mover through or near it",
        _g_pinch,
    ),
    ClassSpec(
        "fig19",
        "the paper's Fig. 19 corridor, approximated: a straight northbound "
        "corridor with 5-7 linear and circular movers of 0.8-3 m radius",
        _g_fig19,
    ),
)


# ---------------------------------------------------------------- generation


def _document(cand: Candidate, name: str, seed: int, description: str) -> dict:
    route = cand.route
    return {
        "name": name,
        "description": description,
        "seed": seed,
        "time_limit_s": float(round(route.length_m / 5.0 + 30.0)),
        "origin": {"lat_deg": 37.0, "lon_deg": -122.0},
        "mission": {
            "waypoints_m": [_xy3(p) for p in route.waypoints()],
            "widths_m": [float(route.width_m)] * len(route.lengths_m),
        },
        "vehicle": {
            "width_m": 2.0,
            "length_m": 3.0,
            "max_speed_m_s": 10.0,
            "max_tangential_accel_m_s2": 3.0,
            "max_radial_accel_m_s2": 5.0,
        },
        "sensor": {"range_m": 40.0, "fov_deg": 120.0},
        "noise": {"position_sigma_m": 0.2},
        "obstacles": [dict(o) for o in cand.obstacles],
    }


@dataclasses.dataclass
class Tally:
    generated: int = 0
    unfair: int = 0
    unsolvable: int = 0
    kept: int = 0


def generate(
    out: Path | None,
    count: int,
    seed: int,
    classes: tuple[str, ...] | None = None,
    max_tries_per_kept: int = 12,
    params: CheckParams | None = None,
    log: Callable[[str], None] | None = None,
) -> tuple[dict[str, Tally], list[tuple[str, str]]]:
    """Generate ``count`` kept scenarios spread evenly over ``classes`` (all by default).

    Returns the per-class tallies and ``(file name, TOML text)`` of every kept
    scenario; writes them into ``out`` when given; ``log`` receives a line per
    rejected candidate (its class, attempt and the check's reason). Class ``i`` draws from
    ``numpy.random.default_rng([seed, i])``, so classes do not disturb each other.
    """
    specs = [c for c in CLASSES if classes is None or c.name in classes]
    unknown = set(classes or ()) - {c.name for c in CLASSES}
    if unknown:
        raise ValueError(f"unknown classes: {', '.join(sorted(unknown))}")
    targets = [
        count // len(specs) + (1 if i < count % len(specs) else 0) for i in range(len(specs))
    ]
    tallies: dict[str, Tally] = {}
    files: list[tuple[str, str]] = []
    for spec, target in zip(specs, targets, strict=True):
        ci = [c.name for c in CLASSES].index(spec.name)
        rng = np.random.default_rng([seed, ci])
        tally = tallies.setdefault(spec.name, Tally())
        attempt = 0
        while tally.kept < target and attempt < max_tries_per_kept * target:
            attempt += 1
            cand = spec.make(rng)
            tally.generated += 1
            name = f"moving-{spec.name}-{tally.kept:03d}"
            sim_seed = (seed * 100 + ci) * 1000 + attempt
            doc = _document(cand, name, sim_seed, "")
            scenario = _read_back(doc, name)
            f_res = fair(scenario, params)
            if not f_res.ok:
                tally.unfair += 1
                if log:
                    log(f"{spec.name} attempt {attempt}: unfair: {f_res.reason} [{cand.text}]")
                continue
            s_res = solvable(scenario, params)
            if not s_res.ok:
                tally.unsolvable += 1
                if log:
                    log(f"{spec.name} attempt {attempt}: unsolvable: {s_res.reason} [{cand.text}]")
                continue
            lead = (
                "no mover meets the centre-line drive"
                if math.isinf(f_res.value)
                else (f"least sensor lead {f_res.value:.1f} s")
            )
            doc["description"] = (
                f"{spec.name}: {cand.text}. Route {route_text(cand.route)}. Checked: solvable "
                f"(full-knowledge plan at the goal at t = {s_res.value:.1f} s), fair ({lead})."
            )
            header = (
                f"Generated by: python -m companion.worlds.generate --seed {seed} "
                f"(class {spec.name}, attempt {attempt}); regenerate, do not edit."
            )
            text = dumps_toml(doc, header)
            _check_same(text, scenario)
            files.append((f"{name}.toml", text))
            tally.kept += 1
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        for fname, text in files:
            (out / fname).write_text(text)
    return tallies, files


def route_text(route: Route) -> str:
    legs = " + ".join(f"{ln:.0f}" for ln in route.lengths_m)
    return f"{legs} m at compass {route.compass_deg:.0f} deg, {route.width_m:g} m wide"


def _read_back(doc: dict, name: str) -> Scenario:
    return parse_scenario(tomllib.loads(dumps_toml(doc)), source=name)


def _check_same(text: str, scenario: Scenario) -> None:
    again = parse_scenario(tomllib.loads(text))
    if again.obstacles != scenario.obstacles or again.mission != scenario.mission:
        raise RuntimeError(f"{scenario.name}: the written file differs from the checked world")


def format_table(tallies: dict[str, Tally]) -> str:
    rows = [("class", "generated", "unfair", "unsolvable", "kept")]
    tot = Tally()
    for name, t in tallies.items():
        rows.append((name, str(t.generated), str(t.unfair), str(t.unsolvable), str(t.kept)))
        for f in ("generated", "unfair", "unsolvable", "kept"):
            setattr(tot, f, getattr(tot, f) + getattr(t, f))
    rows.append(("total", str(tot.generated), str(tot.unfair), str(tot.unsolvable), str(tot.kept)))
    w = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = [
        " | ".join(c.ljust(w[0]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r))
        for r in rows
    ]
    lines.insert(1, "-+-".join("-" * x for x in w))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    epilog = (
        "classes:\n"
        + "\n".join(f"  {c.name:<13} {c.doc}" for c in CLASSES)
        + (
            "\n\nchecks (companion.worlds.check): fair = every mover that meets the nominal "
            "centre-line\ndrive (0 -> 8 m/s at at_max) is in the 120 deg x 40 m sector, in line of "
            "sight, at\nleast 3 s before; solvable = a full-knowledge plan exists (path-velocity "
            "decomposition\non offset paths around the static obstacles, waiting allowed). Fair runs "
            "first."
        )
    )
    ap = argparse.ArgumentParser(
        prog="python -m companion.worlds.generate",
        description="Generate seeded moving-obstacle scenarios; keep the solvable and fair ones.",
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--out", type=Path, required=True, help="directory for the TOML files")
    ap.add_argument(
        "--count",
        type=int,
        default=64,
        help="scenarios to keep, spread evenly over the classes (default 64)",
    )
    ap.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    ap.add_argument(
        "--classes", default="", help="comma-separated subset of the classes (default all)"
    )
    ap.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="print every rejected candidate and why (to stderr)",
    )
    ap.add_argument("--clean", action="store_true", help="delete moving-*.toml in --out first")
    args = ap.parse_args(argv)
    if args.count < 1 or args.seed < 0:
        ap.error("--count must be >= 1 and --seed >= 0")
    classes = tuple(c for c in args.classes.split(",") if c) or None
    if args.clean and args.out.is_dir():
        for f in args.out.glob("moving-*.toml"):
            f.unlink()
    try:
        log = (lambda line: print(line, file=sys.stderr)) if args.verbose else None
        tallies, files = generate(args.out, args.count, args.seed, classes, log=log)
    except ValueError as exc:
        ap.error(str(exc))
    print(format_table(tallies))
    print(f"wrote {len(files)} files to {args.out}")
    short = [n for n, t in tallies.items() if t.kept < args.count // len(tallies)]
    if short:
        print(f"classes short of their share: {', '.join(short)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
