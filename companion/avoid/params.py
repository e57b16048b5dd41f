"""Typed parameters of the velocity-obstacle manoeuvre (paper Sec. 4).

Every field is documented with its unit and range (:func:`companion.settings.param`),
so an ``[avoid]`` table of the companion's TOML config can be validated on load and
the README's parameter table generated from here.

Cost of a candidate velocity ``v`` (the paper's equations were lost in the text copy;
the forms below keep what the text says and are bounded so the terms can be weighed
against each other)::

    J(v) = sum_o u_o * g(theta_o(v))            moving tracks (cones)
         + weight_static * sum_s u_s * g(theta_s(v))   static circles (the same form)
         + weight_corridor * sum_e [te <= H] (H / max(te, dt) - 1)   corridor side edges
         - weight_attraction * min(v . u_b, |v_d|) / v_max   progress to the attractor
         + weight_deviation * |v - v_d| / v_max            deviation from the plan's velocity
         + side_switch_cost * (tracks passed on the other side, switching through the cone)

    g(theta) = c_out * exp(-theta / margin_scale)        outside the cone (theta >= 0)
    g(theta) = c_out + c_in * (-theta) / margin_scale    inside it (theta < 0: depth)
    u_o = min(1, H / tpc_o)  with tpc_o = (|A - b| - R) / |v_now - v_B|

``theta`` is the signed angular margin of ``v - v_B`` to the cone edge, ``H = horizon_s``,
``te`` the time the straight motion at ``v`` takes to come within the body's clearance of
an edge, ``u_b`` the unit vector to the attractor (the leaving barricade's midpoint, or
the goal), ``v_d`` the static plan's velocity.

Differences from the paper's text, on purpose:

* the 1 / tpc weighting uses the velocity held *now* (one weight per obstacle): with the
  candidate's own tpc, merely slowing down lowers every cost, and the vehicle dawdles
  or backs away from crowds instead of steering;
* inside a cone the cost grows with the depth rather than falling with tc: for a head-on
  track slowing down delays tc without leaving the cone, so "reward tc" rewarded
  slowing; depth is what steering out of the cone reduces;
* a collision predicted within ``H`` is *counted*: such a velocity is never chosen while
  one without exists, whatever the weights (the brake rule covers the case where none
  does); the cost only ranks the rest;
* the corridor edges cost only the time to reach them (the cone margin of a long wall
  beside the vehicle would push it to the corridor's centre all the time).
"""

from __future__ import annotations

import dataclasses

from companion.settings import check_ranges, param

__all__ = ["VOParams"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class VOParams:
    """Grid, horizon, cone growth and cost weights of :func:`companion.avoid.choose_velocity`."""

    n_speed: int = param(
        7,
        doc="nt: candidate speeds across the admissible speed window (ends included)",
        ge=2,
        le=51,
    )
    n_heading: int = param(
        21,
        doc="nr: candidate headings across the admissible heading window (ends included)",
        ge=3,
        le=201,
    )
    dt_s: float = param(
        0.1,
        doc="decision period: the windows are at_max * dt and omega_max * dt wide",
        unit="s",
        gt=0,
        le=1.0,
    )
    horizon_s: float = param(
        5.0,
        doc="a collision predicted later than this is not counted (only costed)",
        unit="s",
        gt=0,
        le=60.0,
    )
    v_min_m_s: float = param(
        0.0, doc="lowest speed the manoeuvre commands (0: it may stop)", unit="m/s", ge=0
    )
    safety_margin_m: float = param(
        0.3,
        doc="extra clearance: every cone and static circle grows by the body radius plus this",
        unit="m",
        ge=0,
        le=10.0,
    )
    sigma_factor: float = param(
        2.0,
        doc="a track's cone also grows by this many position 1-sigmas (shrinks as it settles)",
        ge=0,
        le=10.0,
    )
    weight_inside: float = param(
        1.0,
        doc="c_in: growth of a cone's cost with the depth inside it, per margin_scale",
        ge=0,
        le=1000.0,
    )
    weight_outside: float = param(
        1.0,
        doc="c_out: cost of a cone's edge, falling as exp(-theta_m / margin_scale) outside it",
        ge=0,
        le=1000.0,
    )
    margin_scale_rad: float = param(
        0.3,
        doc="angular margin to a cone edge at which the outside cost falls to 1/e",
        unit="rad",
        gt=0,
        le=3.2,
    )
    weight_static: float = param(
        1.0, doc="weight of the cone cost of static circles", ge=0, le=1000.0
    )
    weight_corridor: float = param(
        1.0,
        doc="weight of the corridor edge cost H / tc - 1 (edges reached within H)",
        ge=0,
        le=1000.0,
    )
    weight_attraction: float = param(
        1.0,
        doc="weight of the reward min(v.u, |v_plan|) / v_max for progress toward the attractor",
        ge=0,
        le=1000.0,
    )
    weight_deviation: float = param(
        0.5,
        doc="weight of |v - v_desired| / v_max, the deviation from the static plan's velocity",
        ge=0,
        le=1000.0,
    )
    side_switch_cost: float = param(
        0.5,
        doc="side hysteresis: cost of passing a track on the other side than last decided",
        ge=0,
        le=1000.0,
    )
    side_memory_s: float = param(
        8.0,
        doc="a track's side is held while its time to possible collision (now) is below this",
        unit="s",
        gt=0,
        le=120.0,
    )
    escape_gain_s: float = param(
        0.5,
        doc="no clear velocity: brake unless a faster one delays the collision by more than this",
        unit="s",
        ge=0,
        le=60.0,
    )
    escape_turn_rad: float = param(
        1.5708,
        doc="no clear velocity: a candidate is judged as its turn continued up to this much",
        unit="rad",
        ge=0,
        le=3.1416,
    )

    def __post_init__(self) -> None:
        check_ranges(self)
