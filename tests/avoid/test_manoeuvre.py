"""choose_velocity: statuses, the brake rule, side hysteresis, statics (paper Sec. 4)."""

import dataclasses
import math

import numpy as np
import pytest

from companion.avoid import (
    MovingTracks,
    StaticScene,
    VehicleModel,
    VOParams,
    VOStatus,
    choose_velocity,
)
from companion.plan.types import Pose
from companion.settings import SettingsError, build

VEHICLE = VehicleModel(
    max_speed_m_s=6.0,
    max_tangential_accel_m_s2=3.0,
    max_radial_accel_m_s2=5.0,
    max_yaw_rate_rad_s=1.5,
    length_m=3.0,
    width_m=2.0,  # body radius 0.5 * hypot(3, 2) = 1.80 m
)
GOAL = (100.0, 0.0)
EAST5 = (5.0, 0.0)


def tracks(*rows, sigma=0.0):
    """rows of (x, y, r, vx, vy)."""
    a = np.array(rows, float).reshape(-1, 5)
    return MovingTracks(a[:, :2], a[:, 2], a[:, 3:], np.full(len(a), sigma), np.arange(len(a)) + 7)


NO_STATICS = StaticScene()


def decide(pose, trk, *, scene=NO_STATICS, previous=None, params=None, desired=EAST5):
    return choose_velocity(
        pose,
        VEHICLE,
        trk,
        attractor_m=GOAL,
        desired_velocity_m_s=desired,
        scene=scene,
        previous=previous,
        params=params,
    )


def test_nothing_around_follows_the_plan():
    d = decide(Pose(0, 0, 0, 5.0), MovingTracks.empty())
    assert d.status is VOStatus.CLEAR
    assert d.speed_m_s == pytest.approx(5.0) and d.heading_rad == 0.0 and d.yaw_rate_rad_s == 0.0
    assert d.side == 0 and d.min_ttc_s == math.inf
    assert d.cost.shape == d.blocked.shape == d.ttc_s.shape == (7, 21)


def test_yaw_rate_is_the_heading_change_over_the_period():
    d = decide(Pose(0, 0, 0, 5.0), MovingTracks.empty(), desired=(0.0, 5.0))  # plan turns left
    assert d.heading_rad > 0
    assert d.yaw_rate_rad_s == pytest.approx(d.heading_rad / VOParams().dt_s)
    assert d.yaw_rate_rad_s == pytest.approx(1.0)  # the whole window: ar_max / 5 = 1 rad/s


def test_avoids_a_track_whose_cone_covers_the_plan():
    # a track 30 m ahead, 2.5 m to the left, closing at 8 m/s. Its cone (R = 1 + 1.8 + 0.3 =
    # 3.1, half angle asin(3.1 / 30.1) = 5.9 deg about the line of sight at 4.8 deg) holds
    # every relative velocity from -1.1 deg to 10.7 deg: straight on collides in about
    # (30 - 3.1) / 8 = 3.4 s, within the horizon; the rightmost headings are clear
    d = decide(Pose(0, 0, 0, 5.0), tracks((30.0, 2.5, 1.0, -3.0, 0.0)))
    assert d.status is VOStatus.AVOIDING
    assert d.blocked[:, 10].all()  # straight on is blocked at every speed
    assert not d.blocked[d.chosen]
    assert d.heading_rad < 0.0 and d.side == -1  # passes it on its right
    assert d.track_ttc_s[0] == math.inf or d.track_ttc_s[0] > VOParams().horizon_s


def test_all_in_cones_brakes_at_the_bottom_of_the_window_steering_to_the_latest_collision():
    # a big track 12 m ahead, a little to the left, closing at 8 m/s: its cone (half angle
    # asin(5.1 / 12) = 25 deg) covers the whole window (+-5.7 deg)
    d = decide(Pose(0, 0, 0, 5.0), tracks((12.0, 1.0, 3.0, -3.0, 0.0)))
    assert d.blocked.all()
    assert d.status is VOStatus.BRAKING
    assert d.speed_m_s == pytest.approx(5.0 - 3.0 * 0.1)  # the bottom of the window
    row = d.manoeuvre_ttc_s[0]
    assert d.chosen[0] == 0 and row[d.chosen[1]] == row.max()
    assert d.yaw_rate_rad_s < 0  # away from the track, which is on the left
    assert d.manoeuvre_ttc_s.shape == (7, 21)


def test_stopping_is_never_the_move_that_causes_the_collision():
    # a fast track closing from behind: braking lets it hit sooner; speeding up escapes
    # (gap 8 - 3.1 = 4.9 m, closing 4 m/s falling by 3 m/s^2: closes 4^2 / 6 = 2.7 m < 4.9)
    d = decide(Pose(0, 0, 0, 2.0), tracks((-8.0, 0.0, 1.0, 6.0, 0.0)))
    assert d.blocked.all()
    assert d.status is VOStatus.ESCAPING
    assert d.speed_m_s > 2.0
    assert d.manoeuvre_ttc_s[d.chosen] > d.manoeuvre_ttc_s[0].max() + VOParams().escape_gain_s


HEAD_ON_60 = (60.0, 0.0, 1.0, -5.0, 0.0)  # tc = (60 - 3.1) / 10 = 5.7 s: costed, not counted


def test_side_hysteresis_holds_the_side_first_chosen():
    # an exactly symmetric head-on: either side is as good; the remembered side decides
    trk = tracks(HEAD_ON_60)
    first = decide(Pose(0, 0, 0, 5.0), trk)
    assert first.status is VOStatus.CLEAR and first.side != 0
    for remembered in (1, -1):
        prev = dataclasses.replace(first, track_sides=np.array([remembered], np.int8))
        d = decide(Pose(0, 0, 0, 5.0), trk, previous=prev)
        assert d.side == remembered
        assert np.sign(d.heading_rad) == remembered
        assert d.track_sides[0] == remembered  # and remembers it for the next decision
    # the side remembered for another track id does not apply
    other = dataclasses.replace(
        first, track_ids=np.array([99]), track_sides=np.array([-first.side], np.int8)
    )
    assert decide(Pose(0, 0, 0, 5.0), trk, previous=other).side == first.side


def test_a_blocked_side_is_never_forced_by_the_hysteresis():
    # remembered: pass the head-on track on the left; but a second track, 10 m ahead and
    # 2.5 m left (cone from -0.6 deg to 28.6 deg), now blocks the left half and the centre
    first = decide(Pose(0, 0, 0, 5.0), tracks(HEAD_ON_60))
    prev = dataclasses.replace(first, track_sides=np.array([1], np.int8))
    d = decide(Pose(0, 0, 0, 5.0), tracks(HEAD_ON_60, (10.0, 2.5, 0.5, -1.0, 0.0)), previous=prev)
    assert d.status is VOStatus.AVOIDING
    assert d.blocked[:, 10:].all()
    assert not d.blocked[d.chosen]
    assert d.heading_rad < 0 and d.track_sides[0] == -1  # the other side, and now remembered


def test_static_circle_within_stopping_distance_is_blocked():
    # a static circle at (4, 2), grown radius 0.1 + 1.8 + 0.3 = 2.2: the straight ray meets it
    # at x = 4 - sqrt(2.2^2 - 2^2) = 3.1 m, within the stopping distance at 5 m/s
    # (5 * 0.1 + 25 / 6 = 4.7 m); the rightmost heading (-5.7 deg) passes 2.39 m from its
    # centre and is clear
    scene = StaticScene(circles_m=[(4.0, 2.0, 0.1)])
    d = decide(Pose(0, 0, 0, 5.0), MovingTracks.empty(), scene=scene)
    assert d.blocked[:, 10].all() and not d.blocked[:, 0].any()
    assert d.status is VOStatus.CLEAR  # no moving track involved
    assert not d.blocked[d.chosen] and d.heading_rad < 0
    # a circle 20 m ahead is not within the stopping distance: only costed
    far = decide(
        Pose(0, 0, 0, 5.0), MovingTracks.empty(), scene=StaticScene(circles_m=[(20.0, 0.0, 1.0)])
    )
    assert not far.blocked.any()
    assert far.cost[3, 10] > far.cost[3, 0]  # straight at it costs more than turning away


def test_corridor_edge_blocks_heading_into_it_not_along_it():
    # wall 1.5 m to the left (y = 1.5). Along it the body needs half its width, 1.0 m, plus
    # the 0.3 m margin; at heading a it needs 1.5 |sin a| + 1.0 |cos a| + 0.3. Heading into
    # it at 5 m/s reaches that within the stopping distance: blocked; along it or away: not
    wall = np.array([[[-50.0, 1.5], [150.0, 1.5]]])
    scene = StaticScene(edges_m=wall)
    d = decide(Pose(0, 0, 0.1, 5.0), MovingTracks.empty(), scene=scene)
    left = d.grid.heading_offsets_rad > 0
    assert d.blocked[left].all() and not d.blocked[d.grid.headings_rad <= 0.0].any()
    assert d.heading_rad <= 0.0


def test_stopped_inside_a_margin_is_free_to_leave_but_not_to_swing_into_the_wall():
    # stopped parallel to a wall 1.1 m away: inside its margin (1.0 + 0.3), not touching.
    # Turning on the spot by d swings the body to 1.5 |sin d| + 1.0 |cos d| across the wall:
    # past 1.1 m (d > 0.067 rad) a corner would touch it, so those turns are blocked; smaller
    # ones, and driving off along the wall or away from it, are not
    wall = np.array([[[-50.0, 1.1], [150.0, 1.1]]])
    d = decide(
        Pose(0, 0, 0.0, 0.0),
        MovingTracks.empty(),
        scene=StaticScene(edges_m=wall),
        desired=(2.0, -1.0),
    )
    offsets = d.grid.heading_offsets_rad[0]  # the row that stays stopped (v' = 0)
    touches = 1.5 * np.abs(np.sin(offsets)) + np.abs(np.cos(offsets)) > 1.1
    assert touches.any() and not touches.all()
    np.testing.assert_array_equal(d.blocked[0], touches)
    away = d.grid.heading_offsets_rad[1:] < 0  # moving off, turning away from the wall
    assert not d.blocked[1:][away & (d.grid.heading_offsets_rad[1:] > -0.06)].any()
    assert d.speed_m_s > 0 and d.heading_rad <= 0.0


def test_a_circle_is_kept_off_by_half_the_diagonal():
    # the body may turn while passing: circles grow by 0.5 * hypot(3, 2) = 1.80 m
    assert VEHICLE.body_radius_m == pytest.approx(0.5 * math.hypot(3.0, 2.0))
    assert VEHICLE.half_extent_m(0.0) == pytest.approx(1.0)  # along a wall: half the width
    assert VEHICLE.half_extent_m(math.pi / 2) == pytest.approx(1.5)  # facing it: half the length


def test_decisions_are_deterministic():
    trk = tracks((30.0, 2.0, 1.0, -3.0, 0.5), (20.0, -8.0, 0.8, 0.0, 3.0), sigma=0.3)
    a = decide(Pose(1, 2, 0.3, 4.0), trk)
    b = decide(Pose(1, 2, 0.3, 4.0), trk)
    assert (a.speed_m_s, a.heading_rad, a.status, a.chosen) == (
        b.speed_m_s,
        b.heading_rad,
        b.status,
        b.chosen,
    )
    np.testing.assert_array_equal(a.cost, b.cost)


def test_more_uncertainty_keeps_more_clearance():
    # the same crossing track, with a settled and an uncertain position: the uncertain one
    # blocks more of the admissible set
    settled = decide(Pose(0, 0, 0, 5.0), tracks((25.0, 3.0, 1.0, -4.0, 0.0), sigma=0.05))
    unsure = decide(Pose(0, 0, 0, 5.0), tracks((25.0, 3.0, 1.0, -4.0, 0.0), sigma=0.6))
    assert unsure.blocked.sum() > settled.blocked.sum()


def test_parameters_are_validated_naming_the_field():
    with pytest.raises(SettingsError, match="n_speed"):
        VOParams(n_speed=1)
    with pytest.raises(SettingsError, match="horizon_s"):
        build(VOParams, {"horizon_s": -1.0})
    assert build(VOParams, {"n_heading": 31}).n_heading == 31


def test_tracks_from_the_obstacle_map():
    from companion.estimate.obstacles import TrackedObstacle

    t = TrackedObstacle(
        track_id=4,
        center_m=(3.0, 4.0),
        radius_m=0.7,
        velocity_m_s=(1.0, -1.0),
        is_moving=True,
        first_seen_s=0.0,
        last_seen_s=1.0,
        n_hits=5,
        center_sigma_m=0.3,
        radius_sigma_m=0.4,
    )
    m = MovingTracks.from_tracked([t])
    assert m.n == 1 and m.ids[0] == 4
    assert m.sigmas_m[0] == pytest.approx(0.5)  # hypot(0.3, 0.4)
    np.testing.assert_allclose(m.velocities_m_s, [[1.0, -1.0]])
    assert MovingTracks.from_tracked([]).n == 0


def test_vehicle_model_from_spec():
    from companion.mission.scenario import VehicleSpec

    v = VehicleModel.from_spec(VehicleSpec(width_m=2.0, length_m=3.0, max_yaw_rate_rad_s=1.2))
    assert (v.length_m, v.width_m, v.max_yaw_rate_rad_s) == (3.0, 2.0, 1.2)
    assert v.body_radius_m == pytest.approx(0.5 * math.hypot(2.0, 3.0))  # 1.80 m


def test_outside_the_corridor_it_turns_back_in_never_further_out():
    # The corridor lies north of y = 0 (on the left of the edge, which runs east). The
    # vehicle is 0.5 m outside it, at 3 m/s heading 0.3 rad further out. Told which side is
    # inside, it blocks every velocity that does not head back in, brakes, and turns back
    # in (left), even with the static plan's velocity pointing out; told nothing, the edge
    # is behind it and it would drive on out.
    edge = np.array([[[-50.0, 0.0], [150.0, 0.0]]])
    pose = Pose(0.0, -0.5, -0.3, 3.0)
    out = (2.0, -2.0)
    scene = StaticScene(edges_m=edge, edges_inside_left=True)
    d = decide(pose, MovingTracks.empty(), scene=scene, desired=out)
    inward = np.sin(d.grid.headings_rad) * d.grid.speeds_m_s[:, None] > 0.0
    np.testing.assert_array_equal(d.blocked, ~inward)
    assert d.yaw_rate_rad_s > 0.0  # turning back in
    blind = decide(pose, MovingTracks.empty(), scene=StaticScene(edges_m=edge), desired=out)
    assert not blind.blocked.all() and blind.velocity_m_s[1] < 0.0  # on out
