"""The ``--vo-at`` snapshot: cone wedges against the cone test, and what a snapshot holds."""

import math

import numpy as np
import pytest

from companion.avoid import VOParams, choose_velocity, grown_radius, velocity_obstacles
from companion.avoid.admissible import speed_window
from companion.avoid.snapshot import VOSource, cone_geometry, take_snapshot
from companion.avoid.types import MovingTracks, VehicleModel
from companion.estimate.obstacles import TrackedObstacle
from companion.plan.types import Pose

VEHICLE = VehicleModel(
    max_speed_m_s=10.0,
    max_tangential_accel_m_s2=3.0,
    max_radial_accel_m_s2=5.0,
    max_yaw_rate_rad_s=1.5,
    length_m=3.0,
    width_m=2.0,
)


def _track(tid, center, velocity, moving=True, radius=1.0, sigma=0.0):
    return TrackedObstacle(
        track_id=tid,
        center_m=center,
        radius_m=radius,
        velocity_m_s=velocity,
        is_moving=moving,
        first_seen_s=0.0,
        last_seen_s=1.0,
        n_hits=10,
        center_sigma_m=sigma,
        radius_sigma_m=0.0,
    )


def test_cone_wedge_closed_form():
    # vehicle at the origin, track at (10, 0) moving (0, 2), R = 5: the half angle is
    # asin(5 / 10) = 30 deg around the line of sight (east), apex at vB = (0, 2); the
    # counted part starts at the disc (10, 0) / H + vB of radius R / H (H = 5 s: (2, 2), 1)
    g = cone_geometry((0.0, 0.0), [[10.0, 0.0]], [5.0], [[0.0, 2.0]], 5.0)
    assert g.axis_rad[0] == pytest.approx(0.0)
    assert g.half_angle_rad[0] == pytest.approx(math.radians(30.0))
    np.testing.assert_allclose(g.apex_m_s[0], [0.0, 2.0])
    np.testing.assert_allclose(g.edges_rad[0], [-math.radians(30.0), math.radians(30.0)])
    np.testing.assert_allclose(g.horizon_center_m_s[0], [2.0, 2.0])
    assert g.horizon_radius_m_s[0] == pytest.approx(1.0)
    # within R of the centre: the half plane of velocities toward it
    inside = cone_geometry((0.0, 0.0), [[3.0, 4.0]], [6.0], [[0.0, 0.0]], 5.0)
    assert inside.half_angle_rad[0] == pytest.approx(math.pi / 2)
    assert inside.axis_rad[0] == pytest.approx(math.atan2(4.0, 3.0))
    with pytest.raises(ValueError, match="horizon_s"):
        cone_geometry((0.0, 0.0), [[10.0, 0.0]], [5.0], [[0.0, 0.0]], 0.0)


def test_cone_wedge_edges_agree_with_the_cone_test():
    # the drawn wedge is the set velocity_obstacles calls inside: just within an edge is
    # inside, just beyond it is outside (random tracks, vehicle off the origin)
    rng = np.random.default_rng(3)
    a = np.array([4.0, -2.0])
    centres = a + rng.uniform(-30, 30, (20, 2))
    vb = rng.uniform(-4, 4, (20, 2))
    radii = rng.uniform(1.0, 4.0, 20)
    keep = np.hypot(*(centres - a).T) > radii + 0.5
    centres, vb, radii = centres[keep], vb[keep], radii[keep]
    g = cone_geometry(a, centres, radii, vb, 5.0)
    for k in range(centres.shape[0]):
        for edge in g.edges_rad[k]:
            for eps, want in ((-1e-6, True), (1e-6, False)):
                side = 1.0 if edge > g.axis_rad[k] else -1.0
                ang = edge + side * eps  # eps < 0: toward the axis
                w = 3.0 * np.array([math.cos(ang), math.sin(ang)])  # relative velocity
                c = velocity_obstacles(
                    a, (vb[k] + w)[None, :], centres[k : k + 1], radii[k : k + 1], vb[k : k + 1]
                )
                assert bool(c.inside[0, 0]) is want


def test_take_snapshot_recomputes_from_its_own_inputs():
    truth = Pose(0.1, 0.0, 0.0, 8.0)
    est = Pose(0.0, 0.0, 0.0, 8.0)
    tracked = [
        _track(3, (30.0, 4.0), (-4.0, 0.0), sigma=0.2),  # oncoming, 4 m to the left
        _track(5, (20.0, -6.0), (0.0, 0.0), moving=False, radius=1.5),  # a static post
    ]
    snap = take_snapshot(
        t_s=4.05,
        requested_t_s=4.0,
        truth=truth,
        estimate=est,
        tracked=tracked,
        obstacles_xy_m=[[30.2, 4.1], [20.0, -6.0]],
        obstacles_velocity_m_s=[[-4.0, 0.0], [0.0, 0.0]],
        obstacles_radius_m=[1.0, 1.5],
        obstacles_moving=[True, False],
        vehicle=VEHICLE,
        attractor_m=(100.0, 0.0),
        desired_speed_m_s=9.0,
        backend="static",
    )
    assert snap.source is VOSource.RECOMPUTED and snap.backend == "static"
    # only the moving track becomes a cone; the static one a circle
    assert snap.tracks.n == 1 and int(snap.tracks.ids[0]) == 3
    np.testing.assert_allclose(snap.static_circles_m, [[20.0, -6.0, 1.5]])
    np.testing.assert_allclose(snap.desired_velocity_m_s, [9.0, 0.0])  # 9 m/s along heading 0
    # the same decision as choose_velocity on those inputs (estimate, not truth)
    from companion.avoid import StaticScene

    again = choose_velocity(
        est,
        VEHICLE,
        MovingTracks.from_tracked(tracked[:1]),
        attractor_m=(100.0, 0.0),
        desired_velocity_m_s=(9.0, 0.0),
        scene=StaticScene(circles_m=[[20.0, -6.0, 1.5]]),
    )
    assert snap.decision.chosen == again.chosen and snap.decision.status == again.status
    d = snap.decision
    i, j = d.chosen
    # the cone (half angle asin(3.5 / 30.3) = 6.6 deg about 7.6 deg) covers the left part of
    # the relative velocities (about 2/3 of the +-3.4 deg heading window): some blocked,
    # the choice not
    assert d.status == "avoiding" and d.blocked.any() and not d.blocked[i, j]
    np.testing.assert_allclose(d.velocity_m_s, d.grid.velocities_m_s[i, j], atol=1e-12)
    # the chosen velocity is inside the admissible window of the estimate's speed
    p = VOParams()
    lo, hi = speed_window(est.speed_m_s, VEHICLE, p.dt_s)
    assert lo - 1e-9 <= d.speed_m_s <= hi + 1e-9
    assert abs(d.heading_rad - est.heading_rad) <= d.grid.omega_max_rad_s[i] * p.dt_s + 1e-9
    # the cones are built from the grown radius: 1 + body 1.803 + margin 0.3 + 2 x 0.2 sigma
    r = grown_radius(1.0, VEHICLE.body_radius_m, p.safety_margin_m, 0.2, p.sigma_factor)
    assert snap.cones().grown_radius_m[0] == pytest.approx(float(r))
    assert float(r) == pytest.approx(1.0 + math.hypot(1.5, 1.0) + 0.3 + 0.4)
    # the summary for the report
    s = snap.as_dict()
    assert s["source"] == "recomputed" and s["tracks"][0]["id"] == 3
    assert s["t_s"] == 4.05 and s["requested_t_s"] == 4.0


def test_take_snapshot_keeps_a_backend_decision():
    est = Pose(0.0, 0.0, 0.0, 5.0)
    own = choose_velocity(
        est, VEHICLE, MovingTracks.empty(), attractor_m=(50.0, 0.0), desired_velocity_m_s=(5, 0)
    )
    snap = take_snapshot(
        t_s=1.0,
        requested_t_s=1.0,
        truth=est,
        estimate=None,  # no estimate yet: the truth stands in
        tracked=[_track(1, (30.0, 0.0), (-2.0, 0.0))],
        obstacles_xy_m=[[30.0, 0.0]],
        obstacles_velocity_m_s=[[-2.0, 0.0]],
        obstacles_radius_m=[1.0],
        obstacles_moving=[True],
        vehicle=VEHICLE,
        attractor_m=(50.0, 0.0),
        desired_speed_m_s=5.0,
        decision=own,
        backend="vo",
    )
    assert snap.source is VOSource.BACKEND and snap.decision is own
    assert snap.estimate is est
