"""Typed parameters of the static path planner (paper Sec. 2).

Every field is documented with its unit and range (:func:`companion.settings.param`),
so a ``[planner]`` table of the companion's TOML config is validated on load and
the README's parameter table is generated from here (:func:`companion.settings.describe`).

Cost (paper eq. 9, normalisation in ``/work/shared/DESIGN.md``)::

    J_i = cl * L_i / L_ref + cc * C~_i + ck * K_i / kappa_max

* ``L_ref`` is the straight distance from the route's first to its last waypoint
  (the paper's ||s - t|| for the first plan). It is a property of the route, not of
  the pose, so that a replan from the current pose keeps the same scale and can
  reuse the cost-to-go tables; for a closed route (start = goal) the centre-line
  length is used instead.
* ``C~_i = max(0, 1 - C_i / h)``: bounded proximity penalty in [0, 1], with ``C_i`` the
  segment's least distance to the boundary of the shrunk corridor and to the inflated
  obstacles and ``h`` = max(l) / 2, the largest half-width of the shrunk corridor. A
  segment farther than ``h`` from everything costs 0; one that touches costs 1.
* ``kappa_max = 1 / min_turn_radius_m``: the tightest curvature the vehicle can drive.
"""

from __future__ import annotations

import dataclasses
import enum

from companion.settings import SettingsError, param

__all__ = ["PlannerParams", "SmoothingAllocation"]


class SmoothingAllocation(enum.StrEnum):
    """How consecutive Bezier corners share a leg (``companion.plan.smooth.Allocation``).

    ``half``: each inner leg split in half, the first and last wholly to their corner:
    the bounds the DP's curvature term assumes, so the smoothed corners are the ones
    the DP optimised. ``reuse``: then let each corner take what its neighbour left
    unused (a little less curvature, about 40% more smoothing time).
    """

    HALF = "half"
    REUSE = "reuse"


@dataclasses.dataclass(frozen=True, kw_only=True)
class PlannerParams:
    """Parameters of the gates, the DP cost and the sampling of the planned path."""

    weight_length: float = param(
        1.0, doc="cl: weight of the segment length L_i / L_ref in the DP cost", ge=0
    )
    weight_clearance: float = param(
        1.0, doc="cc: weight of the proximity penalty max(0, 1 - C_i / (max l / 2))", ge=0
    )
    weight_curvature: float = param(
        1.0, doc="ck: weight of the corner's least maximum curvature K_i / kappa_max", ge=0
    )
    edges_per_cell: int = param(
        3, doc="ne: cutting edges per corner cell carrying gates", ge=1, le=20
    )
    gate_spacing_m: float = param(
        1.0,
        doc="distance between gates on a cutting edge (paper: half the vehicle width)",
        unit="m",
        gt=0,
    )
    max_gates_per_edge: int = param(
        8,
        doc="np cap: most gates on one cutting edge (paper Fig. 7: 3 edges x 8; DP cost ~ M^3)",
        ge=1,
        le=100,
    )
    heading_segment_m: float = param(
        8.0,
        doc="dv: length of the start heading segment carrying gates (paper Fig. 11)",
        unit="m",
        gt=0,
    )
    heading_gates: int = param(4, doc="gates on the start heading segment", ge=1, le=50)
    safety_margin_m: float = param(
        0.25,
        doc="extra clearance beyond half the vehicle width (corridor shrunk, obstacles grown)",
        unit="m",
        ge=0,
    )
    sample_spacing_m: float = param(
        0.5, doc="largest distance between samples along the smoothed path", unit="m", gt=0, le=0.5
    )
    start_snap_m: float = param(
        0.5,
        doc="a start this close outside the shrunk corridor (estimate noise) is moved onto it",
        unit="m",
        ge=0,
    )
    escape_max_m: float = param(
        30.0,
        doc="longest lead-in from a start in an obstacle's margin or outside the shrunk corridor "
        "back to free space (0: such a start is refused)",
        unit="m",
        ge=0,
    )
    escape_speed_m_s: float = param(
        2.0, doc="speed limit on that lead-in, until the vehicle is in free space", unit="m/s", gt=0
    )
    narrow_room_m: float = param(
        4.0,
        doc="a passage is narrow where the vehicle's centre could move across the path by "
        "less than this, left plus right (grown obstacles, shrunk corridor): a mover met "
        "there could not be let by (0: no passage is narrow)",
        unit="m",
        ge=0,
    )
    narrow_speed_m_s: float = param(
        4.0,
        doc="speed limit in a narrow passage (the profile slows down before it), so that "
        "the vehicle can still stop short of one when a mover comes into view beyond it",
        unit="m/s",
        gt=0,
    )
    narrow_reaction_s: float = param(
        1.5,
        doc="before a narrow passage the speed is one from which the vehicle, braking at "
        "its tangential limit after this long (seeing a mover for what it is, the speed's "
        "lag), stops short of it, or the narrow speed if that is higher",
        unit="s",
        ge=0,
    )
    smoothing_allocation: SmoothingAllocation = param(
        SmoothingAllocation.HALF,
        doc="how corners share a leg: half (as the DP assumes) or reuse (what is left unused)",
    )
    min_turn_radius_m: float = param(
        2.0,
        doc="tightest turn the vehicle can drive; kappa_max = 1 / this scales the curvature cost",
        unit="m",
        gt=0,
    )

    def __post_init__(self) -> None:
        import math

        for name in ("weight_length", "weight_clearance", "weight_curvature"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise SettingsError(name, f"must be a finite number >= 0, got {v!r}")
        if self.weight_length + self.weight_clearance + self.weight_curvature <= 0.0:
            raise SettingsError(
                "weight_length",
                "at least one of weight_length, weight_clearance, weight_curvature must be > 0",
            )

    @property
    def weights(self) -> tuple[float, float, float]:
        """(cl, cc, ck)."""
        return (self.weight_length, self.weight_clearance, self.weight_curvature)

    @property
    def kappa_max_1_m(self) -> float:
        """The vehicle's maximum admissible curvature, 1/m (normalises K_i)."""
        return 1.0 / self.min_turn_radius_m

    def with_weights(self, cl: float, cc: float, ck: float) -> PlannerParams:
        """The same parameters with other weights (validated)."""
        return dataclasses.replace(self, weight_length=cl, weight_clearance=cc, weight_curvature=ck)
