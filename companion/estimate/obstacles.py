"""Obstacle map: scan returns -> circles -> tracks with velocities.

Three steps per scan (:meth:`ObstacleMap.update`):

1. **Cluster** (:func:`cluster_scan`): consecutive rays with returns whose
   points lie closer than ``cluster_gap_m + range * sin(step) / sin(lambda -
   step)`` form one cluster (the adaptive breakpoint rule: a surface seen at an
   incidence shallower than ``lambda = breakpoint_incidence_deg`` is split); a
   ray without a return, or a larger jump, ends it.
2. **Fit a circle** to each cluster (:func:`fit_clusters`). A ray-cast sensor
   sees only an arc of the near side, often a few rays wide, so the fit is a
   small regularised least-squares problem in (centre, radius), solved for all
   clusters at once by damped Gauss-Newton:

   * every return lies on the circle (residual ``|p - c| - r`` over the range
     noise ``range_sigma_m``);
   * where the ray beside the cluster passed the obstacle (no return, or a
     return farther away), the obstacle's edge lies between that ray and the
     last ray that hit it: the circle is taken tangent to the bisecting ray,
     with the quantisation spread ``range x step / sqrt(12)`` as the
     uncertainty. This, with the returns, fixes the radius. A side cut by the
     sector edge, by a nearer return (occlusion) or by the range limit (a ray
     without a return next to a cluster within ``range_limit_margin_m`` of the
     maximum range may have hit beyond it) gives no edge: the cluster is
     *partial*;
   * a weak prior on the radius (spread ``max_radius_m``): the angular width
     ``r ~ d sin(a) / (1 - sin(a))`` with ``a = n |step| / 2`` for ``n`` rays
     and ``d`` the nearest range, or at least ``prior_radius_m`` when partial;
   * a very weak prior on the centre (its start value, ``prior_center_sigma_m``)
     keeps single-ray clusters well posed.

   The start value is the arc's mid point pushed back along the line of sight
   by the prior radius, so the solution is the circle behind the arc. A
   cluster of two objects joined is split at its largest range jump and
   refitted. It shows in one of two ways: its returns stray from its circle by
   more than ``split_residual_m`` RMS; or a return lies on the far side of its
   circle, more than ``occlusion_margin_m`` (and more than the spacing of the
   rays there, ``range x step``) behind the point where its ray first meets
   the circle -- that circle would have hidden the return. The second catches
   the joins that the residual cannot: two or three rays across two obstacles,
   one behind the other, to which a larger circle fits exactly (without it, a
   pair of 1 m posts 3.5 m apart seen at 20 m is one 3 m circle that may well
   reach the path).
3. **Track** (:class:`ObstacleMap`): each track is a constant-velocity Kalman
   filter on the centre (white acceleration noise ``track_accel_noise_m_s2``)
   plus a slowly adapting radius estimate. A moving track also carries a turn
   rate, the smoothed rate of change of its velocity's heading (time constant
   ``turn_rate_time_constant_s``, at most ``max_turn_rate_rad_s``): it is
   predicted along the arc of that rate (a coordinated turn, velocity rotating
   with it), so an orbiter that leaves the sensor's view is carried on round its
   circle, not straight off it, and is found again where it comes back into view.
   Clusters are associated to the predicted tracks one-to-one by least total distance
   (``scipy.optimize.linear_sum_assignment`` on the squared Mahalanobis
   distance of the centre innovation), gated at ``association_gate_m`` and
   ``association_gate_chi2``. A partly seen cluster (sector edge, occlusion)
   of at most ``refit_max_points`` returns associated to a track is refitted
   with the track's radius as the prior, and the centre covariance of any
   partial cluster is spread by its radius uncertainty. A cluster
   left over starts a tentative track, reported once it has ``confirm_hits``
   hits, unless its centre lies inside a known obstacle (then it is a piece
   of it). Only tracks that are seen are moved on: an unseen one keeps its
   last state, so a static obstacle does not drift out of view.

Moving or static: a track turns ``is_moving`` after ``moving_confirm_updates``
updates in a row with estimated speed above ``moving_speed_m_s`` and above
``moving_sigma_factor`` standard deviations of its own estimate; it turns back
after as many updates below ``stationary_speed_m_s`` (hysteresis), and never
sooner than ``moving_min_dwell_s`` after its last switch (a minimum dwell).
Two more conditions keep the pieces of a wall static. A wall of posts is one
cluster cut into pieces (see the splitting above) whose fits slide along its face
as the view changes, so a piece has a speed: a track whose cluster is such a
piece (``ClusterFit.piece``) does not turn moving. And a static track turns
moving only once it has left free the point where it was static (its *anchor*:
where it was first seen, or last turned static): no ray towards that point may
return in front of it from anything but the track itself.

Expiry: a track is *expected in view* at a scan when its centre is within the
range window and the sector of the rays, and the ray nearest its bearing did
not return something clearly in front of it (occlusion). A track not seen for
``ttl_s`` of such in-view scans is dropped (it is gone, or it was a spurious
return). A track merely out of view (behind the vehicle, outside the sector,
beyond range or occluded) is kept for ``out_of_view_ttl_s`` since it was last
seen when static (the vehicle may look back at it, e.g. on a hairpin), and
``moving_out_of_view_ttl_s`` when moving (its extrapolated position soon means
little).

Cost: a scan costs what the clusters and the tracks near the sensor cost, not what
all the tracks held cost (on a long drive the map holds many static tracks out of
view): the tracks' states are kept in arrays too, so that one vectorised pass over
them picks the association candidates, the tracks in view and the time-outs, and
the rest are not touched. The reported tuple is built once per scan and reused
until the next one (a moving track is extrapolated to the time asked).

The pose uncertainty of the vehicle (``position_sigma_m``, ``heading_sigma_rad``
passed to :meth:`ObstacleMap.update`) is added to each centre measurement's
covariance, so that a static obstacle seen from a noisy pose is not taken for a
moving one.

Everything is pure and deterministic: time comes in with each scan.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from companion.estimate.scan import ScanPoints, ScanStatus
from companion.plan.types import Circle
from companion.settings import SettingsError, param

__all__ = [
    "ObstacleMapParams",
    "ClusterFit",
    "TrackedObstacle",
    "MapUpdate",
    "ObstacleMap",
    "cluster_scan",
    "fit_clusters",
]


@dataclasses.dataclass(frozen=True, kw_only=True)
class ObstacleMapParams:
    """Parameters of the clustering, the circle fit and the tracker."""

    cluster_gap_m: float = param(
        0.3, doc="base distance allowed between consecutive returns of one cluster", unit="m", gt=0
    )
    breakpoint_incidence_deg: float = param(
        10.0,
        doc="shallowest incidence (surface to ray) still joined into one cluster: the gap "
        "allowed grows as range x sin(step) / sin(incidence - step)",
        unit="deg",
        gt=0,
        lt=90,
    )
    range_sigma_m: float = param(
        0.02, doc="range noise of the sensor (weights the circle fit)", unit="m", gt=0
    )
    min_radius_m: float = param(0.2, doc="smallest radius reported", unit="m", gt=0)
    max_radius_m: float = param(
        5.0, doc="largest radius reported (also the spread of a weak prior)", unit="m", gt=0
    )
    prior_radius_m: float = param(
        1.5,
        doc="radius assumed for a cluster whose width is unknown (cut by the sector or occluded)",
        unit="m",
        gt=0,
    )
    prior_center_sigma_m: float = param(
        5.0, doc="spread of the very weak prior on a fitted centre", unit="m", gt=0
    )
    fit_iterations: int = param(6, doc="Gauss-Newton iterations of the circle fit", ge=1, le=50)
    split_residual_m: float = param(
        0.1,
        doc="a cluster straying from its circle by more than this RMS is split in two",
        unit="m",
        gt=0,
    )
    max_split_rounds: int = param(6, doc="rounds of splitting per scan", ge=0, le=10)
    refit_max_points: int = param(
        4,
        doc="a partial cluster of at most this many returns is refitted with its track's radius",
        ge=0,
    )
    measurement_floor_m: float = param(
        0.05, doc="smallest 1-sigma uncertainty given to a fitted centre", unit="m", gt=0
    )
    association_gate_m: float = param(
        2.0,
        doc="largest distance between a track's predicted centre and a cluster's centre",
        unit="m",
        gt=0,
    )
    association_gate_chi2: float = param(
        25.0,
        doc="largest squared Mahalanobis distance of an association (centre innovation)",
        gt=0,
    )
    track_accel_noise_m_s2: float = param(
        0.5,
        doc="white acceleration noise of the track model (constant velocity, or a "
        "coordinated turn at a moving track's turn rate)",
        unit="m/s^2",
        ge=0,
    )
    max_turn_rate_rad_s: float = param(
        1.0,
        doc="largest turn rate a moving track is predicted with (0: every track is "
        "predicted straight, at constant velocity)",
        unit="rad/s",
        ge=0,
    )
    min_turn_rate_rad_s: float = param(
        0.15,
        doc="a moving track whose turn rate is smaller than this is predicted straight: "
        "a straight mover's heading wanders a little, and over seconds out of view a "
        "small false turn rate carries it off its line",
        unit="rad/s",
        ge=0,
    )
    turn_rate_time_constant_s: float = param(
        1.0,
        doc="time constant of the smoothing of a moving track's turn rate (the rate of "
        "change of its velocity's heading between updates)",
        unit="s",
        gt=0,
    )
    turn_rate_heading_sigma_rad: float = param(
        0.15,
        doc="a moving track's turn rate is learned only while the heading of its velocity "
        "is known to within this 1-sigma (velocity sigma / speed): not while a new "
        "track's velocity still swings towards its value",
        unit="rad",
        gt=0,
    )
    initial_speed_sigma_m_s: float = param(
        2.0, doc="velocity uncertainty of a new track (each axis)", unit="m/s", gt=0
    )
    radius_process_noise_m: float = param(
        0.05,
        doc="radius random walk per second (lets early, coarse radii be corrected)",
        unit="m/sqrt(s)",
        ge=0,
    )
    moving_speed_m_s: float = param(
        0.5, doc="speed above which a track turns moving", unit="m/s", gt=0
    )
    stationary_speed_m_s: float = param(
        0.3, doc="speed below which a moving track turns static again", unit="m/s", gt=0
    )
    moving_sigma_factor: float = param(
        3.0, doc="a moving track's speed must also exceed this many of its sigmas", ge=0
    )
    moving_confirm_updates: int = param(
        3, doc="updates in a row needed to switch between static and moving", ge=1
    )
    moving_min_dwell_s: float = param(
        1.0,
        doc="after a switch between static and moving, no switch back for this long "
        "(a noisy post never flips the planners back and forth)",
        unit="s",
        ge=0,
    )
    confirm_hits: int = param(2, doc="hits before a track is reported", ge=1)
    ttl_s: float = param(
        1.0, doc="a track expected in view but unseen this long is dropped", unit="s", gt=0
    )
    out_of_view_ttl_s: float = param(
        60.0, doc="a static track out of view is kept this long after last seen", unit="s", gt=0
    )
    moving_out_of_view_ttl_s: float = param(
        3.0, doc="a moving track out of view is kept this long after last seen", unit="s", gt=0
    )
    range_limit_margin_m: float = param(
        3.0,
        doc="a ray without a return next to a cluster this close to the maximum range "
        "may have hit beyond it: that side counts as unknown",
        unit="m",
        ge=0,
    )
    body_overlap_m: float = param(
        0.5,
        doc="a static track, not in the latest scan, that the vehicle's body (a disc of half "
        "its width) overlaps by more than this is dropped: nothing static can be there, the "
        "vehicle is (a mover that stood there and left, or a misfit)",
        unit="m",
        gt=0,
    )
    occlusion_margin_m: float = param(
        0.5,
        doc="a return this much nearer than a track's front means the track is hidden; also "
        "the least depth behind a fitted circle at which a return splits its cluster",
        unit="m",
        ge=0,
    )

    def __post_init__(self) -> None:
        if self.min_radius_m >= self.max_radius_m:
            raise SettingsError(
                "max_radius_m",
                f"must be > min_radius_m ({self.min_radius_m:g} m), got {self.max_radius_m:g}",
            )
        if 0.0 < self.max_turn_rate_rad_s < self.min_turn_rate_rad_s:
            raise SettingsError(
                "min_turn_rate_rad_s",
                f"must be <= max_turn_rate_rad_s ({self.max_turn_rate_rad_s:g} rad/s) "
                "(max_turn_rate_rad_s = 0 turns the turn rate off), "
                f"got {self.min_turn_rate_rad_s:g}",
            )
        if self.stationary_speed_m_s > self.moving_speed_m_s:
            raise SettingsError(
                "stationary_speed_m_s",
                f"must be <= moving_speed_m_s ({self.moving_speed_m_s:g} m/s), "
                f"got {self.stationary_speed_m_s:g}",
            )


@dataclasses.dataclass(frozen=True, kw_only=True, eq=False)
class ClusterFit:
    """A circle fitted to one cluster of one scan.

    Attributes
    ----------
    center_m : (2,) centre, ENU m
    radius_m : radius, m
    center_cov_m2 : (2, 2) covariance of the centre from the fit (no pose error), m^2
    radius_sigma_m : 1-sigma of the radius, m
    first_ray, last_ray : ray indices of the cluster (inclusive)
    n_points : returns in the cluster
    partial : a side was cut by the sector edge or by a nearer return
    rms_residual_m : RMS distance of the returns from the circle, m
    hidden_return_m : the most any return lies behind the point where its ray
        first meets the circle, m (about 0 when every return is on the near
        side; a large value means the circle would hide that return)
    piece : cut from a larger cluster that strayed from its circle (a piece of a
        wall, or of two objects joined)
    """

    center_m: np.ndarray
    radius_m: float
    center_cov_m2: np.ndarray
    radius_sigma_m: float
    first_ray: int
    last_ray: int
    n_points: int
    partial: bool
    rms_residual_m: float
    hidden_return_m: float = 0.0
    piece: bool = False

    @property
    def circle(self) -> Circle:
        return Circle((float(self.center_m[0]), float(self.center_m[1])), float(self.radius_m))


@dataclasses.dataclass(frozen=True, kw_only=True)
class TrackedObstacle:
    """One obstacle of the map, as believed at the requested time.

    Attributes
    ----------
    track_id : stable identifier of the track
    center_m : (east, north) centre at the requested time, m (extrapolated
        with the velocity, along the turn rate's arc, when moving)
    radius_m : radius, m
    velocity_m_s : (east, north) estimated velocity, m/s
    is_moving : the tracker judges it moving (hysteresis, see module notes)
    first_seen_s, last_seen_s : times of its first and latest hit, s
    n_hits : scans it was seen in
    center_sigma_m : worst-direction 1-sigma of the centre, m
    radius_sigma_m : 1-sigma of the radius, m
    moving_since_s : first time the track turned moving, s (None: never)
    turn_rate_rad_s : rate of turn of the velocity (counter-clockwise positive) that
        the track is predicted with, rad/s (0: straight; always 0 when static)
    """

    track_id: int
    center_m: tuple[float, float]
    radius_m: float
    velocity_m_s: tuple[float, float]
    is_moving: bool
    first_seen_s: float
    last_seen_s: float
    n_hits: int
    center_sigma_m: float
    radius_sigma_m: float
    moving_since_s: float | None = None
    turn_rate_rad_s: float = 0.0

    @property
    def speed_m_s(self) -> float:
        return math.hypot(*self.velocity_m_s)

    @property
    def circle(self) -> Circle:
        return Circle(self.center_m, self.radius_m)


@dataclasses.dataclass(frozen=True, kw_only=True)
class MapUpdate:
    """What one scan did to the map."""

    t_s: float
    n_clusters: int
    n_associated: int
    n_new: int
    n_dropped: int
    status: ScanStatus = ScanStatus.OK
    reason: str = ""


# --------------------------------------------------------------------------- clustering


def cluster_scan(points: ScanPoints, params: ObstacleMapParams) -> list[tuple[int, int]]:
    """Runs of consecutive returns that belong together, as (first, last) ray indices.

    Two neighbouring returns belong together when their points are closer than
    ``cluster_gap_m + min(range) * sin(|step|) / sin(lambda - |step|)`` with
    ``lambda = breakpoint_incidence_deg``. A scan that
    covers the full circle is treated as circular (a run may wrap past ray 0;
    then ``first > last``).
    """
    n = points.n_rays
    if n == 0 or points.status != ScanStatus.OK:
        return []
    v = np.asarray(points.valid)
    if not v.any():
        return []
    full = n * abs(points.step_rad) >= 2.0 * math.pi - 1e-6
    P = np.asarray(points.points_m)
    r = np.asarray(points.range_m)
    nxt = np.roll(np.arange(n), -1)
    with np.errstate(invalid="ignore"):
        gap = np.hypot(*(P[nxt] - P).T)
        allowed = params.cluster_gap_m + np.fmin(r, r[nxt]) * _breakpoint_ratio(
            abs(points.step_rad), params.breakpoint_incidence_deg
        )
        link = v & v[nxt] & (gap <= allowed)
    if not full:
        link[-1] = False
    # A run starts at a valid ray not linked from its predecessor.
    prev_link = np.roll(link, 1)
    starts = np.flatnonzero(v & ~prev_link)
    if starts.size == 0:  # full circle, everything linked: one ring
        return [(0, n - 1)]
    ends_mask = v & ~link
    ends = np.flatnonzero(ends_mask)
    out: list[tuple[int, int]] = []
    for s in starts:
        # the first end at or after s (circularly)
        k = np.searchsorted(ends, s)
        e = int(ends[k]) if k < ends.size else int(ends[0])
        out.append((int(s), e))
    return out


def _breakpoint_ratio(step_rad: float, incidence_deg: float) -> float:
    """Adaptive breakpoint (Borges and Aldon 2004): gap / range allowed for a surface
    seen at ``incidence_deg`` from the ray."""
    lam = math.radians(incidence_deg)
    if lam <= step_rad:
        return math.inf
    return math.sin(step_rad) / math.sin(lam - step_rad)


def _cluster_indices(first: int, last: int, n: int) -> np.ndarray:
    if first <= last:
        return np.arange(first, last + 1)
    return np.concatenate([np.arange(first, n), np.arange(0, last + 1)])


# --------------------------------------------------------------------------- circle fit


def fit_clusters(
    points: ScanPoints,
    params: ObstacleMapParams,
    clusters: list[tuple[int, int]] | None = None,
) -> list[ClusterFit]:
    """Fit one circle per cluster of ``points`` (all clusters solved together).

    Parameters
    ----------
    points : ScanPoints
        The scan in ENU.
    params : ObstacleMapParams
        Fit parameters (range noise, radius bounds and priors).
    clusters : list of (first, last), optional
        Clusters to fit as they are. When omitted they come from
        :func:`cluster_scan`, and a cluster whose returns stray from their circle
        by more than ``split_residual_m`` RMS (two objects joined, e.g. one
        partly hiding another) is split at its largest range jump and refitted,
        up to ``max_split_rounds`` times.

    Returns
    -------
    list of ClusterFit
        In ray order.
    """
    if clusters is not None:
        return _fit(points, params, list(clusters))
    return _fit_scan(points, params)[0]


def _fit_scan(points: ScanPoints, params: ObstacleMapParams, guess=None):
    """:func:`fit_clusters` of the whole scan; ``guess(points, clusters)`` gives the
    ``guesses`` of :func:`_fit_rows` for the clusters of each batch (their second
    fits are returned too, by ``(first, last, key)``)."""
    clusters = cluster_scan(points, params)
    guesses = guess(points, clusters) if guess is not None and clusters else None
    fits, seconds = _fit_rows(points, params, clusters, guesses=guesses)
    rng = np.asarray(points.range_m)
    n_rays = points.n_rays
    step = abs(points.step_rad)
    whole = set(clusters)
    for _ in range(params.max_split_rounds):
        bad = [k for k, f in enumerate(fits) if _joined(f, rng, n_rays, step, params)]
        if not bad:
            break
        new_clusters: list[tuple[int, int]] = []
        for k in bad:
            idx = _cluster_indices(*clusters[k], n_rays)
            j = _split_index(points, fits[k], idx, params)
            new_clusters += [(int(idx[0]), int(idx[j])), (int(idx[j + 1]), int(idx[-1]))]
        guesses = guess(points, new_clusters) if guess is not None else None
        new_fits, more = _fit_rows(points, params, new_clusters, guesses=guesses)
        seconds.update(more)
        keep = [k for k in range(len(clusters)) if k not in set(bad)]
        pairs = [(clusters[k], fits[k]) for k in keep] + list(
            zip(new_clusters, new_fits, strict=True)
        )
        pairs.sort(key=lambda cf: cf[0][0])
        clusters = [c for c, _ in pairs]
        fits = [f for _, f in pairs]
    if len(clusters) > len(whole):  # some were split: their pieces are marked
        fits = [
            f if c in whole else dataclasses.replace(f, piece=True)
            for c, f in zip(clusters, fits, strict=True)
        ]
    return fits, seconds


def _hidden_tolerance_m(f: ClusterFit, rng: np.ndarray, n_rays: int, step_rad: float, params):
    """How far behind its circle's near side a return may lie before the circle hides it, m:
    ``occlusion_margin_m``, or the spacing of the rays at the cluster's range if larger (a
    few rays fix a circle no better than that)."""
    front = float(np.min(rng[_cluster_indices(f.first_ray, f.last_ray, n_rays)]))
    return max(params.occlusion_margin_m, front * step_rad)


def _joined(
    f: ClusterFit, rng: np.ndarray, n_rays: int, step_rad: float, params: ObstacleMapParams
) -> bool:
    """Does the fit look like two objects joined (see the module notes)?"""
    if f.n_points >= 3 and f.rms_residual_m > params.split_residual_m:
        return True
    if f.n_points < 2 or f.hidden_return_m <= params.occlusion_margin_m:
        return False
    return f.hidden_return_m > _hidden_tolerance_m(f, rng, n_rays, step_rad, params)


def _split_index(
    points: ScanPoints, f: ClusterFit, idx: np.ndarray, params: ObstacleMapParams
) -> int:
    """Cut a joined cluster (ray indices ``idx``) between returns ``j`` and ``j + 1``.

    Where returns lie hidden behind the fitted circle, at the largest range jump
    between a hidden return and a visible one (the far object's edge); otherwise at
    the largest range jump.
    """
    rng = np.asarray(points.range_m)[idx]
    jump = np.abs(np.diff(rng))
    tol = _hidden_tolerance_m(
        f, np.asarray(points.range_m), points.n_rays, abs(points.step_rad), params
    )
    if f.hidden_return_m > tol:
        ang = np.asarray(points.ray_angle_rad)[idx]
        o = np.asarray(points.origin_m)
        cx, cy = float(f.center_m[0]) - o[0], float(f.center_m[1]) - o[1]
        along = np.cos(ang) * cx + np.sin(ang) * cy
        disc = f.radius_m**2 - (cx * cx + cy * cy) + along * along
        far = rng - (along - np.sqrt(np.maximum(disc, 0.0))) > tol
        edge = far[:-1] != far[1:]
        if edge.any():
            return int(np.argmax(np.where(edge, jump, -1.0)))
    return int(np.argmax(jump))


def _fit(
    points: ScanPoints,
    params: ObstacleMapParams,
    clusters: list[tuple[int, int]],
    radius_prior: tuple[np.ndarray, np.ndarray] | None = None,
) -> list[ClusterFit]:
    """Batch fit; ``radius_prior = (mean, sigma)`` per cluster replaces the width prior."""
    return _fit_rows(points, params, clusters, radius_prior)[0]


def _fit_rows(
    points: ScanPoints,
    params: ObstacleMapParams,
    clusters: list[tuple[int, int]],
    radius_prior: tuple[np.ndarray, np.ndarray] | None = None,
    guesses: list | None = None,
) -> tuple[list[ClusterFit], dict]:
    """:func:`_fit`, and in the same batch the fits a tracker would redo.

    ``guesses[k]``, when not None, is ``(key, mean, sigma)``: the radius prior of
    the track that cluster ``k`` probably belongs to. A partial cluster of at
    most ``refit_max_points`` returns is then fitted a second time with that
    prior, as an extra row of the batch (the same problem as a separate refit,
    without its set-up); those fits are returned by ``(first, last, key)``.
    """
    K = len(clusters)
    if K == 0:
        return [], {}
    n_rays = points.n_rays
    full = n_rays * abs(points.step_rad) >= 2.0 * math.pi - 1e-6
    P = np.asarray(points.points_m)
    rng = np.asarray(points.range_m)
    valid = np.asarray(points.valid)
    ang = np.asarray(points.ray_angle_rad)
    o = np.asarray(points.origin_m)
    step = abs(points.step_rad)
    first = np.array([a for a, _ in clusters])
    last = np.array([b for _, b in clusters])
    sizes = (last - first) % n_rays + 1 if full else last - first + 1
    M = int(sizes.max())
    m = np.arange(M)
    idx = first[:, None] + np.minimum(m[None, :], sizes[:, None] - 1)
    if full:
        idx %= n_rays
    pts = P[idx]  # (K, M, 2); padding repeats the last return with zero weight
    w = (m[None, :] < sizes[:, None]).astype(float)
    r_front = np.min(np.where(w > 0.0, rng[idx], np.inf), axis=1)

    # Neighbouring rays: did they pass the obstacle (miss), or is the side unknown?
    # Where one passed, the obstacle's edge lies between it and the last ray that
    # hit: the circle is taken tangent to the bisecting ray, with the spread of
    # that interval (range x step / sqrt(12)) as its uncertainty.
    ends = np.column_stack([first, last])  # (K, 2)
    nb = ends + np.array([-1, 1])
    in_scan = np.ones_like(nb, bool) if full else (nb >= 0) & (nb < n_rays)
    nbc = nb % n_rays
    v_nb = valid[nbc] & in_scan
    r_end = rng[ends]
    beyond = ~v_nb & (r_end > points.max_range_m - params.range_limit_margin_m)
    with np.errstate(invalid="ignore"):
        passed = ~v_nb | (rng[nbc] >= r_end - params.occlusion_margin_m)
    miss = in_scan & ~beyond & passed
    partial = ~np.all(miss, axis=1)
    half = 0.5 * ((ang[nbc] - ang[ends] + math.pi) % (2.0 * math.pi) - math.pi)
    bis = ang[ends] + half
    edge_u = np.stack([np.cos(bis), np.sin(bis)], axis=-1)  # (K, 2, 2)
    rel = P[ends] - o
    cross = edge_u[..., 0] * rel[..., 1] - edge_u[..., 1] * rel[..., 0]
    edge_side = np.where(miss, np.where(cross > 0.0, 1.0, -1.0), 0.0)
    edge_sigma = np.where(
        miss, np.maximum(r_end * step / math.sqrt(12.0), params.range_sigma_m), 1.0
    )
    extra = []  # (row, key, mean, sigma) of the second fits
    if guesses is not None:
        small = partial & (sizes <= params.refit_max_points)
        extra = [(k, *g) for k, g in enumerate(guesses) if g is not None and small[k]]
    if extra:
        rows = np.array([k for k in range(K)] + [e[0] for e in extra])
        sizes, idx, pts, w, r_front, partial = (
            a[rows] for a in (sizes, idx, pts, w, r_front, partial)
        )
        edge_u, edge_side, edge_sigma = edge_u[rows], edge_side[rows], edge_sigma[rows]

    # A weak radius prior from the angular width (the edges carry that
    # information with its proper weight; the prior only regularises).
    s_half = np.sin(np.clip(0.5 * sizes * step, 0.0, 1.4))
    r_width = r_front * s_half / (1.0 - s_half)
    r_prior = np.where(partial, np.maximum(r_width, params.prior_radius_m), r_width)
    s_prior = np.full(r_prior.shape[0], params.max_radius_m)
    if radius_prior is not None:
        r_prior[:K] = np.asarray(radius_prior[0], float)
        s_prior[:K] = np.asarray(radius_prior[1], float)
    if extra:
        r_prior[K:] = [e[2] for e in extra]
        s_prior[K:] = [e[3] for e in extra]
    r_prior = np.clip(r_prior, params.min_radius_m, params.max_radius_m)

    # Start: the arc's mid point pushed back along the line of sight.
    mid = P[idx[np.arange(sizes.shape[0]), sizes // 2]]
    los = mid - o
    los /= np.maximum(np.linalg.norm(los, axis=1, keepdims=True), 1e-9)
    c0 = mid + r_prior[:, None] * los
    theta = np.column_stack([c0, r_prior])

    theta, jtj, d = _solve_circles(
        pts, w, o, (edge_u, edge_side, edge_sigma), r_prior, s_prior, c0, params
    )
    cov = np.linalg.inv(jtj)
    off = d - theta[:, 2:3]
    rms = np.sqrt(np.sum(w * off * off, axis=1) / np.maximum(sizes, 1))
    # How far each return lies behind where its ray first meets the circle.
    ux, uy = np.cos(ang[idx]), np.sin(ang[idx])
    cx, cy = theta[:, 0:1] - o[0], theta[:, 1:2] - o[1]
    along = ux * cx + uy * cy
    disc = theta[:, 2:3] ** 2 - (cx * cx + cy * cy) + along * along
    entry = along - np.sqrt(np.maximum(disc, 0.0))
    hidden = np.max(np.where(w > 0.0, rng[idx] - entry, -np.inf), axis=1)
    hidden = np.where(np.isfinite(hidden), hidden, 0.0)

    ccov = cov[:, :2, :2]
    ccov = 0.5 * (ccov + np.swapaxes(ccov, 1, 2))
    r_sigma = np.sqrt(np.maximum(cov[:, 2, 2], 0.0))
    bad = ~np.all(np.isfinite(theta), axis=1)
    if bad.any():  # no solution: the start, with the widest spread
        theta[bad] = np.column_stack([c0, r_prior])[bad]
        ccov[bad] = np.eye(2) * params.max_radius_m**2
        r_sigma[bad] = params.max_radius_m
    centers = theta[:, :2].copy()
    centers.setflags(write=False)  # each fit's centre and covariance are read-only views
    ccov.setflags(write=False)
    out = [
        ClusterFit(
            center_m=centers[k],
            radius_m=rad,
            center_cov_m2=ccov[k],
            radius_sigma_m=rs,
            first_ray=int(a),
            last_ray=int(b),
            n_points=n,
            partial=part,
            rms_residual_m=e,
            hidden_return_m=h,
        )
        for k, ((a, b), rad, rs, n, part, e, h) in enumerate(
            zip(
                clusters + [clusters[e[0]] for e in extra],
                theta[:, 2].tolist(),
                r_sigma.tolist(),
                sizes.tolist(),
                partial.tolist(),
                rms.tolist(),
                hidden.tolist(),
                strict=True,
            )
        )
    ]
    seconds = {(*clusters[e[0]], e[1]): f for e, f in zip(extra, out[K:], strict=True)}
    return out[:K], seconds


def _solve_circles(pts, w, o, edges, r_prior, s_prior, c0, params: ObstacleMapParams):
    """Least-squares circles for K clusters at once, from the start ``(c0, r_prior)``.

    Residuals per cluster: the returns ``a (|p - c| - r)`` with ``a = w /
    range_sigma_m``; two edges ``(side cross(u, c - o) - r) / sig``; the radius
    prior ``(r - r_prior) / s_prior``; the centre prior ``(c - c0) /
    prior_center_sigma_m``. Gauss-Newton on (c, r), Levenberg-Marquardt damped,
    steps of at most 1 m, the radius kept within its bounds, at most
    ``fit_iterations``, until no parameter moves by 0.1 mm.

    The normal equations are summed directly rather than through the Jacobian:
    every residual is linear in the radius, ``res = F(c) + g r``; the returns
    enter through ``sum a^2 (c - p)``, ``sum a^2 |c - p|``, ``sum a^2 n`` and
    ``sum a^2 n n^T`` with ``n = (c - p) / |c - p|``; the edges and the priors are
    affine in the centre, so their part is computed once. ``J^T J = [[sum a^2 n
    n^T + HL, J_c^T g], [g^T J_c, g^T g]]``, ``J^T res = [J_c^T F + (J_c^T g) r,
    g^T F + (g^T g) r]``.

    Returns
    -------
    theta : (K, 3) centre and radius
    jtj : (K, 3, 3) ``J^T J`` at ``theta``
    d : (K, M) distances of the returns from the centre
    """
    sr, sc = params.range_sigma_m, params.prior_center_sigma_m
    lo, hi = params.min_radius_m, params.max_radius_m
    K, M = w.shape
    u, side, sig = edges
    on = side != 0.0
    eside, esig = np.where(on, side / sig, 0.0), np.where(on, 1.0 / sig, 0.0)
    a2 = (w / sr) ** 2
    # The affine rows (2 edges, the radius prior, 2 centre priors): F_L = JL c + f0,
    # radius coefficients gL.
    JL = np.zeros((K, 5, 2))
    JL[:, :2, 0] = -eside * u[..., 1]  # d cross / dc = (-u_y, u_x)
    JL[:, :2, 1] = eside * u[..., 0]
    JL[:, 3, 0] = JL[:, 4, 1] = 1.0 / sc
    f0 = np.empty((K, 5))
    f0[:, :2] = eside * (u[..., 1] * o[0] - u[..., 0] * o[1])
    f0[:, 2] = -r_prior / s_prior
    f0[:, 3:] = -c0 / sc
    gL = np.zeros((K, 5))
    gL[:, :2] = -esig
    gL[:, 2] = 1.0 / s_prior
    JLT = np.swapaxes(JL, 1, 2)
    HL = JLT @ JL  # (K, 2, 2)
    q0 = (JLT @ f0[..., None])[..., 0]  # (K, 2)
    uL = (JLT @ gL[..., None])[..., 0]  # (K, 2), also gL^T JL
    s0 = np.einsum("kl,kl->k", gL, f0)
    gg = a2.sum(axis=1) + np.einsum("kl,kl->k", gL, gL)
    X = np.empty((K, M, 3))  # c - p, |c - p|
    Wt = np.empty((K, 2, M))  # a^2, a^2 / |c - p|
    Wt[:, 0, :] = a2
    dxy, d, a2_d = X[..., :2], X[..., 2], Wt[:, 1, :]
    A = np.empty((K, 3, 3))
    b = np.empty((K, 3, 1))

    def normal_equations(theta: np.ndarray) -> None:
        """``A = J^T J`` and ``b = J^T res`` at ``theta``."""
        c, r = theta[:, :2], theta[:, 2]
        np.subtract(c[:, None, :], pts, out=dxy)
        np.hypot(dxy[..., 0], dxy[..., 1], out=d)
        np.maximum(d, 1e-9, out=d)
        np.divide(a2, d, out=a2_d)
        S = Wt @ X  # [sum a^2 (c - p), sum a^2 d], [sum a^2 n, .]
        A[:, :2, :2] = np.swapaxes(dxy * (a2_d / d)[..., None], 1, 2) @ dxy + HL
        jtg = uL - S[:, 1, :2]
        A[:, :2, 2] = A[:, 2, :2] = jtg
        A[:, 2, 2] = gg
        gf = s0 + np.einsum("kj,kj->k", uL, c) - S[:, 0, 2]
        b[:, :2, 0] = S[:, 0, :2] + (HL @ c[..., None])[..., 0] + q0 + jtg * r[:, None]
        b[:, 2, 0] = gf + gg * r

    theta = np.column_stack([c0, r_prior])
    damping = np.diag([1e-3, 1e-3, 1e-3])
    for _ in range(params.fit_iterations):
        normal_equations(theta)
        # Levenberg-Marquardt damping
        delta = -np.linalg.solve(A + A * damping, b)[..., 0]
        # Limit the step (the problem is mildly non-convex for short arcs).
        norm = np.sqrt(np.einsum("kj,kj->k", delta, delta))
        delta *= np.minimum(1.0, 1.0 / np.maximum(norm, 1e-12))[:, None]
        new = theta + delta
        np.minimum(np.maximum(new[:, 2], lo, out=new[:, 2]), hi, out=new[:, 2])
        moved = float(np.abs(new - theta).max())
        theta = new
        if moved < 1e-4:  # 0.1 mm (a radius held at its bound counts as settled)
            break
    normal_equations(theta)
    return theta, A.copy(), d.copy()


# --------------------------------------------------------------------------- tracking


# ObstacleMap attributes that :meth:`ObstacleMap.checkpoint` saves (the rest are
# parameters and caches)
_MAP_STATE = frozenset(
    {
        "_tracks", "_next_id", "_t_s", "last_fits", "_x", "_P", "_ids", "_t", "_rad", "_seen",
        "_moving", "_alive", "_slot_track", "_free", "_w", "_wf",
    }
)  # fmt: skip
_TRACK_VARS = "tracks' attributes"  # checkpoint key of the saved attributes of each track


@dataclasses.dataclass(eq=False)
class _Track:
    track_id: int
    t_s: float
    x: np.ndarray  # (cx, cy, vx, vy)
    P: np.ndarray  # (4, 4)
    radius_m: float
    radius_var: float
    first_seen_s: float
    last_seen_s: float
    n_hits: int = 1
    is_moving: bool = False
    switch_count: int = 0
    switched_s: float = -math.inf  # time of the last static/moving switch
    moving_since_s: float | None = None  # first time it turned moving
    # (x, y) where it was static (first seen, or last turned static), m: it
    # turns moving only once the scan sees through that point (see _vacated)
    anchor_m: tuple[float, float] | None = None
    unseen_in_view_s: float = 0.0
    last_in_view_s: float | None = None
    # of its velocity, counter-clockwise positive: smoothed, and predicted with (0
    # below min_turn_rate_rad_s), rad/s
    turn_rate_mean_rad_s: float = 0.0
    turn_rate_rad_s: float = 0.0
    slot: int = -1  # row in the map's arrays
    report: TrackedObstacle | None = None  # as reported at its own time t_s

    def predicted(self, t_s: float, q: float) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance at ``t_s`` (coordinated turn at the track's turn rate,
        constant velocity when 0; white acceleration ``q``)."""
        dt = t_s - self.t_s
        if dt <= 0.0:
            return self.x, self.P
        # one track (every control step, per moving track): scalars, not _propagate
        w = self.turn_rate_rad_s
        F = np.eye(4)
        if w == 0.0:
            F[0, 2] = F[1, 3] = dt
        else:
            s, c = math.sin(w * dt), math.cos(w * dt)
            F[:2, 2:] = ((s / w, -(1.0 - c) / w), ((1.0 - c) / w, s / w))
            F[2:, 2:] = ((c, -s), (s, c))
        x = F @ self.x
        P = F @ self.P @ F.T
        _add_accel_noise(P, dt, q)
        return x, P


def _add_accel_noise(P: np.ndarray, dt, q: float) -> None:
    """Adds, in place, the white acceleration noise ``q`` m/s^2 over ``dt`` s to the
    covariance ``P`` of (cx, cy, vx, vy): one (4, 4) with a scalar ``dt``, or (n, 4, 4)
    with (n,) ``dt``."""
    q2 = q * q
    a, b, c = q2 * dt**3 / 3.0, q2 * dt**2 / 2.0, q2 * dt
    P[..., 0, 0] += a
    P[..., 1, 1] += a
    P[..., 0, 2] += b
    P[..., 2, 0] += b
    P[..., 1, 3] += b
    P[..., 3, 1] += b
    P[..., 2, 2] += c
    P[..., 3, 3] += c


def _turn_matrices(dt: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each (``dt`` s, turn rate ``w`` rad/s): ``A`` (n, 2, 2), the displacement per
    unit of initial velocity, and ``Rot`` (n, 2, 2), the velocity's rotation, of a
    coordinated turn: ``p + A v`` and ``Rot v`` (``A = dt I``, ``Rot = I`` at ``w = 0``)."""
    a = w * dt
    s, c = np.sin(a), np.cos(a)
    small = np.abs(a) < 1e-6
    w_safe = np.where(small, 1.0, w)
    sw = np.where(small, dt, s / w_safe)  # sin(w dt) / w -> dt
    cw = np.where(small, 0.5 * w * dt * dt, (1.0 - c) / w_safe)  # (1 - cos) / w -> w dt^2 / 2
    A = np.empty(dt.shape + (2, 2))
    A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1] = sw, -cw, cw, sw
    Rot = np.empty(dt.shape + (2, 2))
    Rot[..., 0, 0], Rot[..., 0, 1], Rot[..., 1, 0], Rot[..., 1, 1] = c, -s, s, c
    return A, Rot


def _positions(x: np.ndarray, dt: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The centres (n, 2) of states ``x`` (n, 4) moved on by ``dt`` (n,) s at turn rates
    ``w`` (n,) rad/s (as :func:`_propagate`, without the velocities and covariances)."""
    c = x[:, :2] + dt[:, None] * x[:, 2:]
    turning = np.flatnonzero(w)
    if turning.size:
        A, _ = _turn_matrices(dt[turning], w[turning])
        c[turning] = x[turning, :2] + np.einsum("nij,nj->ni", A, x[turning, 2:])
    return c


def _propagate(
    x: np.ndarray, P: np.ndarray, dt: np.ndarray, w: np.ndarray, q: float
) -> tuple[np.ndarray, np.ndarray]:
    """States ``x`` (n, 4) and covariances ``P`` (n, 4, 4) moved on by ``dt`` (n,) s at
    turn rates ``w`` (n,) rad/s: a coordinated turn (its rate taken as known),
    constant velocity where ``w`` is 0, plus white acceleration noise ``q`` m/s^2 on
    the covariance. New arrays; the inputs are kept."""
    out = x.copy()
    out[:, :2] += dt[:, None] * x[:, 2:]
    # F P F^T with F = [[I, dt I], [0, I]]: rows, then columns
    P0, P = P, P.copy()
    P[:, :2] += dt[:, None, None] * P[:, 2:]
    P[:, :, :2] += dt[:, None, None] * P[:, :, 2:]
    turning = np.flatnonzero(w)
    if turning.size:  # the few moving tracks that turn: F = [[I, A], [0, Rot]]
        A, Rot = _turn_matrices(dt[turning], w[turning])
        v = x[turning, 2:]
        out[turning, :2] = x[turning, :2] + np.einsum("nij,nj->ni", A, v)
        out[turning, 2:] = np.einsum("nij,nj->ni", Rot, v)
        F = np.zeros((turning.size, 4, 4))
        F[:, 0, 0] = F[:, 1, 1] = 1.0
        F[:, :2, 2:] = A
        F[:, 2:, 2:] = Rot
        P[turning] = F @ P0[turning] @ np.swapaxes(F, 1, 2)
    _add_accel_noise(P, dt, q)
    return out, P


def _inside(center_m, centers_m: np.ndarray, radii_m: np.ndarray) -> bool:
    """Is ``center_m`` strictly inside any of the discs (``centers_m`` (n, 2), ``radii_m``)?"""
    gap = np.hypot(center_m[0] - centers_m[:, 0], center_m[1] - centers_m[:, 1])
    return bool(np.any(gap < radii_m))


def _max_sigma(cov2: np.ndarray) -> float:
    a, b, d = float(cov2[0, 0]), float(cov2[0, 1]), float(cov2[1, 1])
    lam = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
    return math.sqrt(max(lam, 0.0))


def _report(tr: _Track, x: np.ndarray, P: np.ndarray) -> TrackedObstacle:
    cx, cy, vx, vy = x.tolist()
    return TrackedObstacle(
        track_id=tr.track_id,
        center_m=(cx, cy),
        radius_m=float(tr.radius_m),
        velocity_m_s=(vx, vy),
        is_moving=tr.is_moving,
        first_seen_s=tr.first_seen_s,
        last_seen_s=tr.last_seen_s,
        n_hits=tr.n_hits,
        center_sigma_m=_max_sigma(P),
        radius_sigma_m=math.sqrt(max(tr.radius_var, 0.0)),
        moving_since_s=tr.moving_since_s,
        turn_rate_rad_s=tr.turn_rate_rad_s,
    )


class ObstacleMap:
    """A short-lived map of circular obstacles tracked over scans.

    The cost of a scan grows with the tracks near the sensor, not with all the
    tracks held: the map keeps the tracks' centres, radii and times in arrays
    as well, so one vectorised pass picks the few that a scan can touch (the
    association candidates near a cluster, the tracks inside the scan's range
    and sector); the others are kept as they are and only their time-outs are
    checked, in the same pass. The reported tuple is built once per scan and
    returned as is until the next one (moving tracks are extrapolated to the
    requested time).

    Parameters
    ----------
    params : ObstacleMapParams
        Clustering, fit and tracker parameters.

    Examples
    --------
    >>> m = ObstacleMap(ObstacleMapParams())
    >>> # each scan: pts = scan_to_points(scan, est.x_m, est.y_m, est.heading_rad)
    >>> # m.update(pts, position_sigma_m=est.position_sigma_m,
    >>> #          heading_sigma_rad=est.heading_sigma_rad)
    >>> m.obstacles(0.0)
    ()
    """

    def __init__(self, params: ObstacleMapParams | None = None):
        self.params = params if params is not None else ObstacleMapParams()
        self._tracks: dict[int, _Track] = {}  # by id: insertion order is id order
        self._next_id = 1
        self._t_s = -math.inf
        self.last_fits: tuple[ClusterFit, ...] = ()
        # One row per slot: (cx, cy, vx, vy) and its covariance at t_s, track id, t_s,
        # radius, last seen, moving, alive.
        self._x = np.zeros((0, 4))
        self._P = np.zeros((0, 4, 4))
        self._ids = np.zeros(0, np.int64)
        self._t = np.zeros(0)
        self._rad = np.zeros(0)
        self._seen = np.zeros(0)
        self._moving = np.zeros(0, bool)
        self._alive = np.zeros(0, bool)
        self._w = np.zeros(0)  # turn rate predicted with, rad/s
        self._wf = np.zeros(0)  # turn rate smoothed, rad/s
        self._slot_track: list[_Track | None] = []
        self._free: list[int] = []
        # Reported tuples by include_tentative: (static entries, moving (index, track)),
        # and the last tuple built with the time it was built for.
        self._out: dict[bool, tuple[list, list]] = {}
        self._out_at: dict[bool, tuple[float, tuple[TrackedObstacle, ...]]] = {}

    @property
    def t_s(self) -> float:
        """Time of the latest scan used, s."""
        return self._t_s

    def checkpoint(self) -> dict:
        """The map's state, to :meth:`restore` after an :meth:`update` that raised.

        The map's arrays and lists are copied; each track keeps its identity (the slot
        list and the reports point at the same objects) and its attributes are saved as
        they are: an update reassigns a track's arrays and numbers, it never writes into
        them, so a shallow copy of each track's attributes is its whole state (about
        0.3 us a track, against 2-3 us for a copy of the track; ~80 are held on a long
        drive, and this runs every scan).
        """
        state = {}
        for k, v in vars(self).items():
            if k not in _MAP_STATE:
                continue
            if k == "_tracks":
                state[k] = dict(v)
            elif isinstance(v, np.ndarray):
                state[k] = v.copy()
            elif isinstance(v, list):
                state[k] = list(v)
            else:
                state[k] = v  # numbers and tuples of frozen fits
        state[_TRACK_VARS] = [(tr, vars(tr).copy()) for tr in self._tracks.values()]
        return state

    def restore(self, checkpoint: dict) -> None:
        """Go back to the state of a :meth:`checkpoint` (of this map)."""
        state = dict(checkpoint)
        for tr, saved in state.pop(_TRACK_VARS):
            vars(tr).clear()
            vars(tr).update(saved)
        vars(self).update(state)
        self._out, self._out_at = {}, {}  # caches of reported tuples: rebuilt

    def update(
        self,
        points: ScanPoints,
        *,
        position_sigma_m: float = 0.0,
        heading_sigma_rad: float = 0.0,
    ) -> MapUpdate:
        """Fold one scan into the map.

        Parameters
        ----------
        points : ScanPoints
            The scan in ENU (:func:`companion.estimate.scan.scan_to_points`).
        position_sigma_m : float
            1-sigma of the vehicle position used for the scan, m.
        heading_sigma_rad : float
            1-sigma of the vehicle heading used for the scan, rad.

        Returns
        -------
        MapUpdate
            Counts. A scan that is invalid, older than the latest one, or taken
            with a non-finite pose uncertainty (an uninitialised pose filter) is
            ignored: ``status`` INVALID with the reason.
        """
        p = self.params
        t = float(points.t_s)

        def refused(status: ScanStatus, reason: str) -> MapUpdate:
            return MapUpdate(
                t_s=t,
                n_clusters=0,
                n_associated=0,
                n_new=0,
                n_dropped=0,
                status=status,
                reason=reason,
            )

        if points.status != ScanStatus.OK:
            return refused(points.status, points.reason)
        if t <= self._t_s:
            return refused(
                ScanStatus.INVALID, f"stale scan: {t:.3f} s is not after {self._t_s:.3f} s"
            )
        sigmas = (float(position_sigma_m), float(heading_sigma_rad))
        if not all(math.isfinite(v) and v >= 0.0 for v in sigmas):
            return refused(
                ScanStatus.INVALID,
                f"pose uncertainty not usable: position {sigmas[0]} m, heading {sigmas[1]} rad",
            )
        pos_sigma, heading_sigma = sigmas
        dt_scan = t - self._t_s if math.isfinite(self._t_s) else 0.0
        self._t_s = t
        self._out.clear()
        self._out_at.clear()
        o = np.asarray(points.origin_m, dtype=float)
        alive = np.flatnonzero(self._alive)
        # the tracks' centres predicted to the scan time
        dt = np.maximum(t - self._t[alive], 0.0)
        pc = _positions(self._x[alive], dt, self._w[alive])
        fits, seconds = _fit_scan(
            points, p, lambda pts, clusters: self._guesses(pts, clusters, alive, pc)
        )
        self.last_fits = tuple(fits)

        # Associate (one-to-one, least total distance, gated), among the tracks whose
        # predicted centre is within the gate of some cluster: the others could not
        # be assigned anyway.
        assigned: dict[int, int] = {}  # slot -> cluster
        R = self._measurement_covs(fits, o, pos_sigma, heading_sigma)
        rows: list[int] = []  # the assigned tracks' rows in (cand, xp, Pp)
        if fits and alive.size:
            centers = np.array([f.center_m for f in fits])
            gap = np.hypot(
                pc[:, None, 0] - centers[None, :, 0], pc[:, None, 1] - centers[None, :, 1]
            )
            cand = alive[gap.min(axis=1) <= p.association_gate_m]
            cand = cand[np.argsort(self._ids[cand], kind="stable")]  # oldest first
            if cand.size:
                xp, Pp = self._predicted(cand, t)
                diff = centers[None, :, :] - xp[:, None, :2]  # (T, C, 2)
                dist = np.linalg.norm(diff, axis=2)
                # Cost: squared Mahalanobis distance of the centre innovation.
                S = Pp[:, None, :2, :2] + R[None, :]
                # d^T S^-1 d for 2x2 S in closed form (many tiny inverses are slow in numpy).
                a, b, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
                dx, dy = diff[..., 0], diff[..., 1]
                d2 = (d * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / (a * d - b * b)
                big = 1e12
                masked = np.where(
                    (dist <= p.association_gate_m) & (d2 <= p.association_gate_chi2), d2, big
                )
                r_idx, c_idx = linear_sum_assignment(masked)
                for r_i, c_i in zip(r_idx.tolist(), c_idx.tolist(), strict=True):
                    if masked[r_i, c_i] < big:
                        assigned[int(cand[r_i])] = c_i
                        rows.append(r_i)

        # A partly seen obstacle (sector edge, occlusion) seen by a few rays says
        # little about its radius: refit those clusters with the track's radius
        # as the prior (a longer arc fixes its radius by itself).
        redo = []
        for s, j in assigned.items():
            f = fits[j]
            if f.partial and f.n_points <= p.refit_max_points:
                # fitted so already, in the scan's batch, when the track was guessed right
                second = seconds.get((f.first_ray, f.last_ray, self._slot_track[s].track_id))
                if second is not None:
                    fits[j] = dataclasses.replace(second, piece=f.piece) if f.piece else second
                else:
                    redo.append((s, j))
        if seconds or redo:
            self.last_fits = tuple(fits)
        if redo:
            trs = [self._slot_track[s] for s, _ in redo]
            refits = _fit(
                points,
                p,
                [(fits[j].first_ray, fits[j].last_ray) for _, j in redo],
                radius_prior=(
                    np.array([tr.radius_m for tr in trs]),
                    np.sqrt(np.array([tr.radius_var for tr in trs]) + p.measurement_floor_m**2),
                ),
            )
            for (_, j), f in zip(redo, refits, strict=True):
                fits[j] = dataclasses.replace(f, partial=True, piece=fits[j].piece)
            self.last_fits = tuple(fits)
        if seconds or redo:
            R = self._measurement_covs(fits, o, pos_sigma, heading_sigma)

        # The tracks seen move on; an unseen one keeps its last state (a static
        # obstacle must not drift with a noisy velocity). An unseen one that the
        # scan should have seen counts towards its in-view time-out.
        touched: list[_Track] = []
        if assigned:
            touched = self._correct(cand[rows], xp[rows], Pp[rows], fits, assigned, R, t, points)
        if assigned:
            unseen_mask = self._alive.copy()
            unseen_mask[list(assigned)] = False
            unseen = np.flatnonzero(unseen_mask)
        else:
            unseen = alive
        for s in unseen[self._expected_in_view(unseen, points)].tolist():
            tr = self._slot_track[s]
            tr.unseen_in_view_s += dt_scan
            tr.last_in_view_s = t
            touched.append(tr)

        used = set(assigned.values())
        n_new = 0
        known = None  # the live tracks' discs, worked out only if a cluster is left over
        for j, f in enumerate(fits):
            if j in used:
                continue
            if known is None:
                known = self._known_discs(t)
            known_c, known_r = known
            if _inside(f.center_m, known_c, known_r):
                continue
            tr = self._new_track(f, R[j], t)
            self._add(tr)
            n_new += 1
            # a later leftover inside this new track is a piece of it too
            known = (np.vstack([known_c, tr.x[None, :2]]), np.append(known_r, tr.radius_m))

        # Time-outs: in view (only the tracks just touched can have reached it) and
        # since last seen (every track, one vectorised test).
        drop = {tr.slot for tr in touched if tr.unseen_in_view_s >= p.ttl_s}
        ttl = np.where(self._moving, p.moving_out_of_view_ttl_s, p.out_of_view_ttl_s)
        drop.update(np.flatnonzero(self._alive & (t - self._seen > ttl)).tolist())
        for s in drop:
            self._remove(self._slot_track[s])
        return MapUpdate(
            t_s=t,
            n_clusters=len(fits),
            n_associated=len(assigned),
            n_new=n_new,
            n_dropped=len(drop),
        )

    def _guesses(
        self, points: ScanPoints, clusters: list, alive: np.ndarray, pc: np.ndarray
    ) -> list | None:
        """For each cluster of at most ``refit_max_points`` returns, the track it probably
        belongs to, as ``(track id, radius prior mean, sigma)``: the one whose predicted
        centre is nearest the cluster's middle return pushed back along the line of
        sight by the track's radius (where the refit would put the centre), if within
        ``association_gate_m``."""
        p = self.params
        if not alive.size:
            return None
        n = points.n_rays
        first = np.array([a for a, _ in clusters])
        size = (np.array([b for _, b in clusters]) - first) % n + 1
        mid = np.asarray(points.points_m)[(first + size // 2) % n]
        los = mid - np.asarray(points.origin_m)
        los /= np.maximum(np.hypot(los[:, 0], los[:, 1]), 1e-9)[:, None]
        rad = self._rad[alive]
        ex = mid[:, None, 0] + rad[None, :] * los[:, None, 0] - pc[None, :, 0]
        ey = mid[:, None, 1] + rad[None, :] * los[:, None, 1] - pc[None, :, 1]
        gap = np.hypot(ex, ey)
        best = np.argmin(gap, axis=1)
        ok = (size <= p.refit_max_points) & (
            gap[np.arange(len(clusters)), best] <= p.association_gate_m
        )
        out: list = [None] * len(clusters)
        for k in np.flatnonzero(ok).tolist():
            tr = self._slot_track[int(alive[best[k]])]
            out[k] = (tr.track_id, tr.radius_m, math.sqrt(tr.radius_var + p.measurement_floor_m**2))
        return out

    # -- track storage

    def _add(self, tr: _Track) -> None:
        if not self._free:
            n = len(self._slot_track)
            m = max(16, 2 * n)
            self._x = np.concatenate([self._x, np.zeros((m - n, 4))])
            self._P = np.concatenate([self._P, np.zeros((m - n, 4, 4))])
            self._ids = np.concatenate([self._ids, np.zeros(m - n, np.int64)])
            self._t = np.concatenate([self._t, np.zeros(m - n)])
            self._rad = np.concatenate([self._rad, np.zeros(m - n)])
            self._seen = np.concatenate([self._seen, np.zeros(m - n)])
            self._moving = np.concatenate([self._moving, np.zeros(m - n, bool)])
            self._alive = np.concatenate([self._alive, np.zeros(m - n, bool)])
            self._w = np.concatenate([self._w, np.zeros(m - n)])
            self._wf = np.concatenate([self._wf, np.zeros(m - n)])
            self._slot_track.extend([None] * (m - n))
            self._free = list(range(m - 1, n - 1, -1))
        tr.slot = self._free.pop()
        self._slot_track[tr.slot] = tr
        self._alive[tr.slot] = True
        self._ids[tr.slot] = tr.track_id
        self._tracks[tr.track_id] = tr
        self._sync(tr)

    def forget_under(self, center_m, half_width_m: float) -> int:
        """Drop the static tracks that the vehicle's body overlaps by more than
        ``body_overlap_m`` and that the latest scan did not see; returns how many.

        The body is a disc of ``half_width_m`` around ``center_m`` (the pose estimate).
        A static obstacle there would have been driven into: what stood there has left
        (a mover tracked as static while it passed) or was never there (a misfit). Such
        a track is usually beside or behind the vehicle, out of the sensor's view, so
        nothing else would drop it for ``out_of_view_ttl_s``; and it would hold the
        vehicle still ("its body overlaps an obstacle") where a mover may come.
        """
        alive = np.flatnonzero(self._alive & ~self._moving & (self._seen < self._t_s))
        if alive.size == 0:
            return 0
        c = np.asarray(center_m, float)
        d = np.hypot(self._x[alive, 0] - c[0], self._x[alive, 1] - c[1])
        gone = alive[d < self._rad[alive] + half_width_m - self.params.body_overlap_m]
        for s in gone.tolist():
            self._remove(self._slot_track[s])
        if gone.size:
            self._out.clear()
            self._out_at.clear()
        return int(gone.size)

    def _remove(self, tr: _Track) -> None:
        del self._tracks[tr.track_id]
        self._alive[tr.slot] = self._moving[tr.slot] = False
        self._slot_track[tr.slot] = None
        self._free.append(tr.slot)

    def _sync(self, tr: _Track) -> None:
        """Copy a track's state into the arrays and refresh its report."""
        s = tr.slot
        self._x[s] = tr.x
        self._P[s] = tr.P
        self._t[s] = tr.t_s
        self._rad[s] = tr.radius_m
        self._seen[s] = tr.last_seen_s
        self._moving[s] = tr.is_moving
        self._w[s] = tr.turn_rate_rad_s
        self._wf[s] = tr.turn_rate_mean_rad_s
        tr.report = _report(tr, tr.x, tr.P)

    # -- tracker internals

    def _measurement_covs(
        self, fits: list[ClusterFit], o: np.ndarray, pos_sigma: float, heading_sigma: float
    ) -> np.ndarray:
        """(C, 2, 2) covariance of each fitted centre as a measurement, m^2.

        The fit's own covariance; spread by the radius' variance when partial (the
        linearised fit covariance of a partial arc is over-confident across the
        family of circles that fit it); the heading error across the line of sight
        (``heading_sigma x distance``); the position error and the floor.
        """
        p = self.params
        if not fits:
            return np.zeros((0, 2, 2))
        R = np.array([f.center_cov_m2 for f in fits], dtype=float)
        rel = np.array([f.center_m for f in fits], dtype=float) - o
        iso = np.array([f.radius_sigma_m**2 if f.partial else 0.0 for f in fits])
        iso += pos_sigma**2 + p.measurement_floor_m**2
        h2 = heading_sigma**2
        # (heading_sigma x dist)^2 perp perp^T with perp = (-ry, rx) / dist
        R[:, 0, 0] += h2 * rel[:, 1] ** 2 + iso
        R[:, 1, 1] += h2 * rel[:, 0] ** 2 + iso
        cross = h2 * rel[:, 0] * rel[:, 1]
        R[:, 0, 1] -= cross
        R[:, 1, 0] -= cross
        return R

    def _new_track(self, f: ClusterFit, R: np.ndarray, t: float) -> _Track:
        p = self.params
        P = np.zeros((4, 4))
        P[:2, :2] = R
        P[2, 2] = P[3, 3] = p.initial_speed_sigma_m_s**2
        tr = _Track(
            track_id=self._next_id,
            t_s=t,
            x=np.array([f.center_m[0], f.center_m[1], 0.0, 0.0]),
            P=P,
            radius_m=f.radius_m,
            radius_var=f.radius_sigma_m**2 + p.measurement_floor_m**2,
            first_seen_s=t,
            last_seen_s=t,
            last_in_view_s=t,
            anchor_m=(float(f.center_m[0]), float(f.center_m[1])),
        )
        self._next_id += 1
        return tr

    def _predicted(self, slots: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance of the tracks in ``slots`` at ``t`` (white acceleration
        ``track_accel_noise_m_s2``); as :meth:`_Track.predicted`."""
        dt = np.maximum(t - self._t[slots], 0.0)
        return _propagate(
            self._x[slots], self._P[slots], dt, self._w[slots], self.params.track_accel_noise_m_s2
        )

    def _correct(
        self,
        slots: np.ndarray,
        x: np.ndarray,
        P: np.ndarray,
        fits: list[ClusterFit],
        assigned: dict[int, int],
        R: np.ndarray,
        t: float,
        points: ScanPoints,
    ) -> list[_Track]:
        """Kalman update of the tracks in ``slots`` (predicted to ``t``: ``x``, ``P``) with
        their clusters' centres, their radius filters and their moving flags; all at once."""
        p = self.params
        trs = [self._slot_track[s] for s in slots.tolist()]
        js = [assigned[tr.slot] for tr in trs]
        z = np.array([fits[j].center_m for j in js])
        S = P[:, :2, :2] + R[js]
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        S_inv = np.empty_like(S)
        S_inv[:, 0, 0], S_inv[:, 1, 1] = S[:, 1, 1], S[:, 0, 0]
        S_inv[:, 0, 1], S_inv[:, 1, 0] = -S[:, 0, 1], -S[:, 1, 0]
        S_inv /= det[:, None, None]
        K = P[:, :, :2] @ S_inv  # (A, 4, 2)
        x = x + (K @ (z - x[:, :2])[..., None])[..., 0]
        P = P - K @ P[:, :2]  # (I - K H) P with H = [I 0]
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        # Radius: a scalar filter on a slowly wandering constant.
        dt = np.maximum(t - self._seen[slots], 0.0)
        var = np.array([tr.radius_var for tr in trs]) + p.radius_process_noise_m**2 * dt
        r_var = np.array([fits[j].radius_sigma_m for j in js]) ** 2 + p.measurement_floor_m**2
        gain = var / (var + r_var)
        rad = self._rad[slots]
        rad = rad + gain * (np.array([fits[j].radius_m for j in js]) - rad)
        rvar = (1.0 - gain) * var
        # Moving or static, with hysteresis.
        v = x[:, 2:]
        speed = np.hypot(v[:, 0], v[:, 1])
        Pv = P[:, 2:, 2:]
        u = v / np.maximum(speed, 1e-300)[:, None]
        var_along = np.einsum("ai,aij,aj->a", u, Pv, u)
        sigma_along = np.where(
            speed > 1e-9,
            np.sqrt(np.maximum(var_along, 0.0)),
            np.sqrt(np.maximum(Pv[:, 0, 0] + Pv[:, 1, 1], 0.0) / 2.0),
        )
        moving = self._moving[slots]
        wants = np.where(
            moving,
            speed < p.stationary_speed_m_s,
            (speed > p.moving_speed_m_s) & (speed > p.moving_sigma_factor * sigma_along),
        )
        count = np.where(wants, np.array([tr.switch_count for tr in trs]) + 1, 0)
        dwelt = np.array([t - tr.switched_s >= p.moving_min_dwell_s for tr in trs], bool)
        flip = (count >= p.moving_confirm_updates) & dwelt
        if (flip & ~moving).any():
            # a wall of posts is one cluster cut into pieces whose fits slide along its
            # face as the view changes: such a piece has a speed, but it is a piece, and
            # the rest of the wall still fills where it was; a mover is neither
            k = np.flatnonzero(flip & ~moving)
            flip[k] = False
            k = k[[not fits[js[i]].piece for i in k.tolist()]]
            if k.size:
                flip[k] = self._vacated([trs[i] for i in k.tolist()], x[k, :2], rad[k], points)
        moving = moving ^ flip
        count[flip] = 0
        # The turn rate: the change of the velocity's heading since the last update,
        # smoothed; only while moving, and while the heading is settled (known well,
        # and known well at the last update: a heading still swinging towards its value
        # is no turn).
        v0 = self._x[slots, 2:]
        dt_upd = np.maximum(t - self._t[slots], 1e-9)
        turn = np.arctan2(v0[:, 0] * v[:, 1] - v0[:, 1] * v[:, 0], np.einsum("ai,ai->a", v0, v))
        sig_v = np.sqrt(np.maximum(Pv[:, 0, 0] + Pv[:, 1, 1], 0.0) / 2.0)
        Pv0 = self._P[slots, 2:, 2:]
        sig_v0 = np.sqrt(np.maximum(Pv0[:, 0, 0] + Pv0[:, 1, 1], 0.0) / 2.0)
        h_max = p.turn_rate_heading_sigma_rad
        settled = (sig_v < h_max * speed) & (sig_v0 < h_max * np.hypot(v0[:, 0], v0[:, 1]))
        w0 = self._wf[slots]
        gain_w = np.minimum(dt_upd / p.turn_rate_time_constant_s, 1.0)
        w = np.where(settled, w0 + gain_w * (turn / dt_upd - w0), w0)
        w = np.where(moving, np.clip(w, -p.max_turn_rate_rad_s, p.max_turn_rate_rad_s), 0.0)
        # Back into the tracks and the arrays.
        self._x[slots], self._P[slots], self._t[slots] = x, P, t
        w_used = np.where(np.abs(w) >= p.min_turn_rate_rad_s, w, 0.0)
        self._w[slots], self._wf[slots] = w_used, w
        self._rad[slots], self._seen[slots], self._moving[slots] = rad, t, moving
        for i, (tr, r_i, rv_i, m_i, c_i, w_i, wf_i) in enumerate(
            zip(
                trs,
                rad.tolist(),
                rvar.tolist(),
                moving.tolist(),
                count.tolist(),
                w_used.tolist(),
                w.tolist(),
                strict=True,
            )
        ):
            tr.x, tr.P, tr.t_s = x[i], P[i], t
            tr.turn_rate_rad_s, tr.turn_rate_mean_rad_s = w_i, wf_i
            if m_i != tr.is_moving:
                tr.switched_s = t
                if m_i and tr.moving_since_s is None:
                    tr.moving_since_s = t
                if not m_i:
                    tr.anchor_m = (float(x[i, 0]), float(x[i, 1]))
            tr.radius_m, tr.radius_var, tr.is_moving, tr.switch_count = r_i, rv_i, m_i, c_i
            tr.last_seen_s = tr.last_in_view_s = t
            tr.n_hits += 1
            tr.unseen_in_view_s = 0.0
            tr.report = _report(tr, tr.x, tr.P)
        return trs

    def _known_discs(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Centres (n, 2) and radii (n,) of the live tracks at ``t``: static tracks where
        they were last seen, moving ones extrapolated. A leftover cluster centred inside
        one of them is a piece of it (e.g. the far side of an obstacle cut in two by a
        nearer one): :func:`_inside`."""
        alive = np.flatnonzero(self._alive)
        dt = np.where(self._moving[alive], np.maximum(t - self._t[alive], 0.0), 0.0)
        return _positions(self._x[alive], dt, self._w[alive]), self._rad[alive]

    def _vacated(
        self, trs: list[_Track], centers: np.ndarray, radii: np.ndarray, points: ScanPoints
    ) -> np.ndarray:
        """Has each track left the point where it was static (its anchor) free?

        False when a ray towards the anchor returns in front of it from something other
        than the track itself where it is now (within its radius plus
        ``occlusion_margin_m``): something else still fills or hides that point, as the
        rest of a wall does where a sliding piece of it was fitted. True otherwise: the
        rays reach beyond the anchor, meet only the track, or say nothing of it (out of
        the sector, or blind); then the speed test alone decides.
        """
        out = np.ones(len(trs), bool)
        if points.n_rays == 0:
            return out
        o = np.asarray(points.origin_m, float)
        ang = np.asarray(points.ray_angle_rad)
        rng = np.where(np.asarray(points.valid), np.asarray(points.range_m), np.inf)
        usable = np.ones(ang.shape[0], bool) if points.blind is None else ~np.asarray(points.blind)
        step = abs(points.step_rad)
        pts = np.asarray(points.points_m)
        for i, tr in enumerate(trs):
            if tr.anchor_m is None:
                continue
            ax, ay = tr.anchor_m[0] - o[0], tr.anchor_m[1] - o[1]
            d = math.hypot(ax, ay)
            diff = np.abs((ang - math.atan2(ay, ax) + math.pi) % (2.0 * math.pi) - math.pi)
            near = usable & (diff <= max(step, math.atan2(0.25, d))) & (rng <= d)
            if near.any():
                # a return in front of it that is not the track itself, where it is now
                own = np.hypot(pts[near, 0] - centers[i, 0], pts[near, 1] - centers[i, 1])
                out[i] = not bool(np.any(own > radii[i] + self.params.occlusion_margin_m))
        return out

    def _expected_in_view(self, slots: np.ndarray, points: ScanPoints) -> np.ndarray:
        """Which of the tracks in ``slots`` the scan should have seen (see the module
        notes): in the range window and the sector, and not hidden by a nearer return."""
        p = self.params
        out = np.zeros(slots.shape[0], bool)
        if points.n_rays == 0 or slots.size == 0:
            return out
        rel = self._x[slots, :2] - np.asarray(points.origin_m)
        dist = np.hypot(rel[:, 0], rel[:, 1])
        front = dist - self._rad[slots]
        k = np.flatnonzero(
            (front > 0.0) & (front <= points.max_range_m) & (front >= points.min_range_m)
        )
        if k.size == 0:
            return out
        bearing = np.arctan2(rel[k, 1], rel[k, 0])
        ang = np.asarray(points.ray_angle_rad)
        diff = np.abs((ang[None, :] - bearing[:, None] + math.pi) % (2.0 * math.pi) - math.pi)
        i = np.argmin(diff, axis=1)
        in_sector = diff[np.arange(k.size), i] <= abs(points.step_rad)
        # Something clearly in front along that ray hides it.
        rng = np.where(np.asarray(points.valid), np.asarray(points.range_m), np.inf)
        hidden = rng[i] < front[k] - p.occlusion_margin_m
        out[k] = in_sector & ~hidden
        return out

    # -- output

    def obstacles(
        self, t_s: float, *, include_tentative: bool = False
    ) -> tuple[TrackedObstacle, ...]:
        """The map at ``t_s``: confirmed tracks, moving ones extrapolated to ``t_s``.

        Between scans the same tuple is returned while no track moves (cheap to
        call every control step, and cheap to compare: ``is``).

        Parameters
        ----------
        t_s : float
            Time to report at, s (normally the control step's time).
        include_tentative : bool
            Also report tracks with fewer than ``confirm_hits`` hits.

        Returns
        -------
        tuple of TrackedObstacle
            Ordered by track id (oldest first).
        """
        p = self.params
        t_s = float(t_s)
        key = bool(include_tentative)
        base = self._out.get(key)
        if base is None:
            if include_tentative:
                chosen = list(self._tracks.values())
            else:
                chosen = [tr for tr in self._tracks.values() if tr.n_hits >= p.confirm_hits]
            entries = [tr.report for tr in chosen]
            moving = []
            if self._moving.any():  # (a free slot is never moving)
                moving = [(k, tr) for k, tr in enumerate(chosen) if tr.is_moving]
            base = self._out[key] = (entries, moving)
            self._out_at.pop(key, None)
        entries, moving = base
        last = self._out_at.get(key)
        if last is not None and (not moving or last[0] == t_s):
            return last[1]
        if moving:
            entries = list(entries)
            for k, tr in moving:
                x, P = tr.predicted(t_s, p.track_accel_noise_m_s2)
                entries[k] = _report(tr, x, P)
        out = tuple(entries)
        self._out_at[key] = (t_s, out)
        return out

    def __len__(self) -> int:
        return len(self._tracks)
