"""Typed parameters of the velocity-obstacle manoeuvre (paper Sec. 4).

Every field is documented with its unit and range (:func:`companion.settings.param`),
so an ``[avoid]`` table of the companion's TOML config can be validated on load and
the README's parameter table generated from here.

Cost of a candidate velocity ``v`` (the paper's equations were lost in the text copy;
the forms below keep what the text says and are bounded so the terms can be weighed
against each other)::

    J(v) = sum_o J_o(v)                        moving tracks (cones)
         + weight_static   * sum_s J_s(v)      static circles (the same cone cost)
         + weight_corridor * sum_e J_e(v)      corridor side edges (time to reach them)
         + weight_attraction * J_b(v)          attraction of the leaving barricade / goal
         + weight_deviation  * J_d(v)          deviation from the static plan's velocity
         + side_switch_cost  * [passes a remembered track on the other side]

    J_o = c_in * H / max(tc, dt)                          inside the cone (tc: time to collision)
    J_o = c_out * exp(-theta_m / margin_scale) * min(1, H / tpc)   outside it

``H = horizon_s``. A collision predicted within ``H`` is *counted*: such a velocity is
never chosen while a velocity without one exists (the brake rule covers the case
where none does). Inside a cone beyond ``H`` the cost ``c_in H / tc < c_in`` still
rewards a later collision, which starts the escape early (the paper's "rewards tc").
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
        1.0, doc="c_in: weight of the inside-cone cost H / tc", ge=0, le=1000.0
    )
    weight_outside: float = param(
        1.0,
        doc="c_out: weight of the outside-cone cost exp(-theta_m / margin_scale) min(1, H / tpc)",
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
        doc="weight of the reward -v.u / v_max for progress toward the attractor",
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
        doc="no clear velocity: each candidate is judged as its turn continued up to this much",
        unit="rad",
        ge=0,
        le=3.1416,
    )

    def __post_init__(self) -> None:
        check_ranges(self)
