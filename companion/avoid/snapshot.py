"""A velocity-obstacle picture of one instant of a run: what was believed, what was true,
what the manoeuvre decided (for ``companion simulate --vo-at``, paper Fig. 19).

:func:`take_snapshot` builds a :class:`VOSnapshot` from plain inputs: the vehicle's true
and estimated pose, the tracks as the companion believes them, the true obstacles, and
either the decision a supervisor backend made at that step or, when there is none, one
computed here with :func:`companion.avoid.choose_velocity` on the same inputs.
:func:`cone_geometry` gives each track's velocity obstacle as a wedge (apex at the
track's velocity, two edges) for drawing. Pure: arrays and frozen dataclasses, no
clocks, no plotting.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Iterable

import numpy as np

from companion.avoid.cones import grown_radius
from companion.avoid.manoeuvre import VODecision, choose_velocity
from companion.avoid.params import VOParams
from companion.avoid.types import MovingTracks, StaticScene, VehicleModel
from companion.plan.types import Pose, frozen_array

__all__ = ["VOSource", "VOSnapshot", "ConeGeometry", "take_snapshot", "cone_geometry"]


class VOSource(enum.StrEnum):
    """Where a snapshot's decision comes from."""

    BACKEND = "backend"  # the decision the supervisor's active backend made at that step
    RECOMPUTED = "recomputed"  # choose_velocity on the snapshot's inputs (no VO backend drove)


@dataclasses.dataclass(frozen=True, eq=False)
class ConeGeometry:
    """The velocity obstacles of O tracks as wedges in the velocity plane.

    Attributes
    ----------
    apex_m_s : (O, 2) apex of each cone, the track's velocity vB, m/s
    axis_rad : (O,) direction of the line of sight from the vehicle to the track, ENU rad
    half_angle_rad : (O,) asin(R / |d|); pi / 2 when the vehicle is within R (a half plane)
    grown_radius_m : (O,) R, the track's radius grown by the body, margin and sigmas, m
    horizon_center_m_s, horizon_radius_m_s : (O, 2), (O,) the disc (b - a) / H of radius
        R / H: relative velocities beyond its near side meet the track within the horizon H
        (the counted part of the cone), m/s
    """

    apex_m_s: np.ndarray
    axis_rad: np.ndarray
    half_angle_rad: np.ndarray
    grown_radius_m: np.ndarray
    horizon_center_m_s: np.ndarray
    horizon_radius_m_s: np.ndarray

    @property
    def edges_rad(self) -> np.ndarray:
        """(O, 2) directions of the right and left edges, ENU rad."""
        return np.stack(
            [self.axis_rad - self.half_angle_rad, self.axis_rad + self.half_angle_rad], axis=1
        )


@dataclasses.dataclass(frozen=True, eq=False)
class VOSnapshot:
    """One instant of a run, in the terms of the velocity-obstacle manoeuvre.

    Attributes
    ----------
    t_s : time of the control step, s (the first at or after ``requested_t_s``)
    requested_t_s : the requested instant, s
    truth : the vehicle's true pose and speed (m, ENU rad, m/s)
    estimate : the companion's estimate (the decision's input; the truth when it has none)
    tracks : the moving tracks as the companion believed them (centres, radii, velocities,
        position sigmas, ids)
    static_circles_m : (S, 3) the static tracks (x, y, radius), m
    obstacles_xy_m, obstacles_velocity_m_s : (N, 2) every true obstacle's centre (m) and
        velocity (m/s) at ``t_s``, scenario order
    obstacles_radius_m : (N,) their radii, m
    obstacles_moving : (N,) bool, the scenario's movers
    attractor_m : (2,) the attractor given to the decision (the goal), m
    desired_velocity_m_s : (2,) the desired velocity given to it, m/s
    decision : the manoeuvre's decision (grid, costs, blocked, choice)
    source : whether ``decision`` is the backend's own or recomputed here
    backend : name of the supervisor backend that drove at that step ("" if none)
    vehicle, params : the limits and VO parameters of the decision
    """

    t_s: float
    requested_t_s: float
    truth: Pose
    estimate: Pose
    tracks: MovingTracks
    static_circles_m: np.ndarray
    obstacles_xy_m: np.ndarray
    obstacles_velocity_m_s: np.ndarray
    obstacles_radius_m: np.ndarray
    obstacles_moving: np.ndarray
    attractor_m: np.ndarray
    desired_velocity_m_s: np.ndarray
    decision: VODecision
    source: VOSource
    backend: str
    vehicle: VehicleModel
    params: VOParams

    @property
    def velocity_m_s(self) -> np.ndarray:
        """(2,) the estimated velocity now (east, north), m/s."""
        e = self.estimate
        return max(e.speed_m_s, 0.0) * np.array([math.cos(e.heading_rad), math.sin(e.heading_rad)])

    def cones(self) -> ConeGeometry:
        """The tracks' velocity obstacles as seen from the estimated position."""
        return cone_geometry(
            self.estimate.position_m,
            self.tracks.centers_m,
            grown_radius(
                self.tracks.radii_m,
                self.vehicle.body_radius_m,
                self.params.safety_margin_m,
                self.tracks.sigmas_m,
                self.params.sigma_factor,
            ),
            self.tracks.velocities_m_s,
            self.params.horizon_s,
        )

    def as_dict(self, ndigits: int = 4) -> dict:
        """A JSON-ready summary (no arrays of the grid)."""

        def r(x):
            x = float(x)
            return round(x, ndigits) if math.isfinite(x) else None

        d = self.decision
        return {
            "t_s": r(self.t_s),
            "requested_t_s": r(self.requested_t_s),
            "source": str(self.source),
            "backend": self.backend,
            "status": str(d.status),
            "reason": d.reason,
            "speed_m_s": r(d.speed_m_s),
            "heading_rad": r(d.heading_rad),
            "min_ttc_s": r(d.min_ttc_s),
            "blocked_share": r(float(np.mean(d.blocked))) if d.blocked.size else None,
            "tracks": [
                {
                    "id": int(self.tracks.ids[k]),
                    "center_m": [r(c) for c in self.tracks.centers_m[k]],
                    "radius_m": r(self.tracks.radii_m[k]),
                    "velocity_m_s": [r(c) for c in self.tracks.velocities_m_s[k]],
                    "sigma_m": r(self.tracks.sigmas_m[k]),
                }
                for k in range(self.tracks.n)
            ],
        }


def cone_geometry(position_m, centers_m, radii_m, velocities_m_s, horizon_s: float) -> ConeGeometry:
    """Velocity obstacles of O discs as wedges (apex, axis, half angle) for drawing.

    vA is in the velocity obstacle of B when vA - vB lies within ``alpha = asin(R / |d|)``
    of the line of sight ``b - a``: the wedge with apex vB and edges at
    ``atan2(b - a) +- alpha`` (the same set as
    :func:`companion.avoid.cones.velocity_obstacles` calls ``inside``, away from the apex).

    Parameters
    ----------
    position_m : (2,) array_like
        The vehicle a, m.
    centers_m : (O, 2) array_like
        Track centres b, m.
    radii_m : (O,) array_like
        Grown radii R, m.
    velocities_m_s : (O, 2) array_like
        Track velocities vB, m/s.
    horizon_s : float
        The horizon H within which a collision is counted, s (> 0).

    Returns
    -------
    ConeGeometry
    """
    a = np.asarray(position_m, float).reshape(2)
    b = np.asarray(centers_m, float).reshape(-1, 2)
    rad = np.asarray(radii_m, float).reshape(-1)
    vb = np.asarray(velocities_m_s, float).reshape(-1, 2)
    los = b - a[None, :]
    dist = np.hypot(los[:, 0], los[:, 1])
    axis = np.arctan2(los[:, 1], los[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        half = np.where(
            dist > rad, np.arcsin(np.clip(rad / np.maximum(dist, 1e-12), 0.0, 1.0)), 0.5 * np.pi
        )
    if not (math.isfinite(horizon_s) and horizon_s > 0):
        raise ValueError(f"horizon_s: must be a finite number > 0, got {horizon_s!r}")
    return ConeGeometry(
        apex_m_s=frozen_array(vb),
        axis_rad=frozen_array(axis),
        half_angle_rad=frozen_array(half),
        grown_radius_m=frozen_array(rad),
        horizon_center_m_s=frozen_array(vb + los / horizon_s),
        horizon_radius_m_s=frozen_array(rad / horizon_s),
    )


def take_snapshot(
    *,
    t_s: float,
    requested_t_s: float,
    truth: Pose,
    estimate: Pose | None,
    tracked: Iterable,
    obstacles_xy_m,
    obstacles_velocity_m_s,
    obstacles_radius_m,
    obstacles_moving,
    vehicle: VehicleModel,
    attractor_m,
    desired_speed_m_s: float,
    params: VOParams | None = None,
    decision: VODecision | None = None,
    backend: str = "",
    inputs: tuple[MovingTracks, np.ndarray] | None = None,
) -> VOSnapshot:
    """Build a :class:`VOSnapshot`; decide with :func:`choose_velocity` unless given a decision.

    Parameters
    ----------
    t_s, requested_t_s : float
        The control step's time and the instant asked for, s.
    truth : Pose
        The vehicle's true pose and speed.
    estimate : Pose or None
        The companion's estimate (None: it has none yet; the truth stands in).
    tracked : iterable of TrackedObstacle
        The companion's map at ``t_s`` (:meth:`ObstacleMap.obstacles`): the moving ones
        become :class:`MovingTracks`, the others the static circles.
    obstacles_xy_m, obstacles_velocity_m_s, obstacles_radius_m, obstacles_moving
        The true obstacles at ``t_s``: (N, 2) m, (N, 2) m/s, (N,) m, (N,) bool.
    vehicle : VehicleModel
        Limits and body.
    attractor_m : (2,) array_like
        The attractor (the goal), m.
    desired_speed_m_s : float
        The static plan's speed here (or the top speed), m/s; the desired velocity is
        this along the estimated heading.
    params : VOParams, optional
        Defaults if omitted.
    decision : VODecision, optional
        The decision a backend made at this step (kept as it is: ``source`` BACKEND).
    backend : str
        The backend that drove at this step.
    inputs : (MovingTracks, (S, 3) array), optional
        The moving tracks and static circles the backend decided ``decision`` with
        (its speed threshold, orbiters' chord velocities, circles grown by the lag);
        default: built from ``tracked``.
    """
    p = params if params is not None else VOParams()
    est = estimate if estimate is not None else truth
    if decision is not None and inputs is not None:
        moving, circles = inputs[0], np.asarray(inputs[1], float).reshape(-1, 3)
    else:
        tracks = list(tracked)
        moving = MovingTracks.from_tracked([tr for tr in tracks if tr.is_moving])
        circles = np.array(
            [(*tr.center_m, tr.radius_m) for tr in tracks if not tr.is_moving], float
        ).reshape(-1, 3)
    heading = est.heading_rad
    v_des = float(desired_speed_m_s) * np.array([math.cos(heading), math.sin(heading)])
    goal = np.asarray(attractor_m, float).reshape(2)
    if decision is None:
        decision = choose_velocity(
            est,
            vehicle,
            moving,
            attractor_m=goal,
            desired_velocity_m_s=v_des,
            scene=StaticScene(circles_m=circles),
            params=p,
        )
        source = VOSource.RECOMPUTED
    else:
        source = VOSource.BACKEND
    return VOSnapshot(
        t_s=float(t_s),
        requested_t_s=float(requested_t_s),
        truth=truth,
        estimate=est,
        tracks=moving,
        static_circles_m=frozen_array(circles),
        obstacles_xy_m=frozen_array(np.reshape(obstacles_xy_m, (-1, 2))),
        obstacles_velocity_m_s=frozen_array(np.reshape(obstacles_velocity_m_s, (-1, 2))),
        obstacles_radius_m=frozen_array(np.reshape(obstacles_radius_m, (-1,))),
        obstacles_moving=frozen_array(np.reshape(obstacles_moving, (-1,)), dtype=bool),
        attractor_m=frozen_array(goal),
        desired_velocity_m_s=frozen_array(v_des),
        decision=decision,
        source=source,
        backend=backend,
        vehicle=vehicle,
        params=p,
    )
