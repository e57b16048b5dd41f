"""The truth-fed diagnostic of bench/truth_tracks.py: what the planners get in each mode."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.truth_tracks import truth_injector  # noqa: E402
from companion.mission.scenario import parse_scenario  # noqa: E402


def _pose(x=0.0, y=0.0, heading_deg=0.0):
    return SimpleNamespace(x_m=x, y_m=y, heading_rad=math.radians(heading_deg), initialized=True)


def _world():
    return parse_scenario(
        {
            "name": "truth-test",
            "origin": {"lat_deg": 37.0, "lon_deg": -122.0},
            "mission": {"waypoints_m": [[0.0, 0.0], [100.0, 0.0]], "widths_m": [20.0]},
            "obstacles": [
                {"kind": "static", "center_m": [-20.0, 0.0], "radius_m": 1.0},  # behind
                # coming west at 2 m/s, 30 m ahead at t = 0
                {
                    "kind": "linear",
                    "center_m": [30.0, 2.0],
                    "velocity_m_s": [-2.0, 0.0],
                    "radius_m": 1.0,
                },
            ],
        }
    )


def _app(pose):
    app = SimpleNamespace(filter=SimpleNamespace(predicted=lambda t: pose.value))
    app.obstacle_map = SimpleNamespace(obstacles=None, update=lambda points, **kw: "folded")
    return app


def test_exact_gives_every_obstacle_where_it_truly_is():
    pose = SimpleNamespace(value=_pose())
    app = _app(pose)
    truth_injector(_world(), "exact", 3.0)(app)
    got = {o.track_id: o for o in app.obstacle_map.obstacles(5.0)}
    assert set(got) == {1, 2}
    assert got[1].center_m == pytest.approx((-20.0, 0.0)) and not got[1].is_moving
    assert got[2].center_m == pytest.approx((20.0, 2.0))  # 30 - 2 x 5
    assert got[2].velocity_m_s == pytest.approx((-2.0, 0.0)) and got[2].is_moving
    assert got[2].speed_m_s == pytest.approx(2.0)


def test_sector_keeps_a_mover_out_of_view_for_the_ttl_at_its_last_velocity():
    pose = SimpleNamespace(value=_pose())
    app = _app(pose)
    truth_injector(_world(), "sector", 3.0)(app)
    first = {o.track_id for o in app.obstacle_map.obstacles(0.0)}
    assert first == {2}  # the post behind is not seen
    pose.value = _pose(heading_deg=180.0)  # turned round at t = 1: the mover out of view
    got = {o.track_id: o for o in app.obstacle_map.obstacles(1.0)}
    assert set(got) == {1, 2}  # now the post is seen; the mover carried on
    assert got[2].center_m == pytest.approx((28.0, 2.0))  # 30 - 2 x 1
    later = {o.track_id: o for o in app.obstacle_map.obstacles(2.9)}
    assert later[2].center_m == pytest.approx((24.2, 2.0))  # 2.9 s after last seen at 0
    pose.value = _pose(heading_deg=90.0)  # the post out of view: kept where it was
    gone = {o.track_id: o for o in app.obstacle_map.obstacles(3.1)}
    assert set(gone) == {1}  # the mover 3.1 s unseen, more than the 3 s: forgotten
    assert gone[1].center_m == pytest.approx((-20.0, 0.0))


def test_visible_sees_only_what_a_scan_has_a_return_from():
    pose = SimpleNamespace(value=_pose())
    app = _app(pose)
    truth_injector(_world(), "visible", 3.0)(app)
    assert list(app.obstacle_map.obstacles(0.0)) == []  # no scan yet: nothing seen

    def scan(t_s, *hits):
        points = SimpleNamespace(t_s=t_s, hits_m=np.array(hits, float).reshape(-1, 2))
        assert app.obstacle_map.update(points, position_sigma_m=0.1) == "folded"  # still folded

    # in the sector, but the scan's only return is from somewhere else: hidden
    scan(0.0, (10.0, -5.0))
    assert list(app.obstacle_map.obstacles(0.05)) == []
    # a return 0.1 m beyond the mover's near edge (at t = 0.1 its centre is at (29.8, 2))
    scan(0.1, (28.9, 2.0))
    got = {o.track_id: o for o in app.obstacle_map.obstacles(0.1)}
    assert set(got) == {2} and got[2].center_m == pytest.approx((29.8, 2.0))
    # hidden from then on: carried on at its velocity for the 3 s, then forgotten
    scan(2.0, (10.0, -5.0))
    assert app.obstacle_map.obstacles(2.0)[0].center_m == pytest.approx((26.0, 2.0))
    scan(3.2, (10.0, -5.0))
    assert list(app.obstacle_map.obstacles(3.2)) == []


def _own_tracks():
    from companion.estimate.obstacles import TrackedObstacle

    def track(tid, center, velocity, moving):
        return TrackedObstacle(
            track_id=tid,
            center_m=center,
            radius_m=1.0,
            velocity_m_s=velocity,
            is_moving=moving,
            first_seen_s=0.0,
            last_seen_s=1.0,
            n_hits=5,
            center_sigma_m=0.2,
            radius_sigma_m=0.1,
        )

    own = [
        track(4, (-19.5, 0.4), (0.8, 0.1), True),  # the post, believed moving
        track(5, (20.5, 2.5), (-1.2, 0.6), True),  # the mover (truly at (20, 2) at t = 5)
        track(6, (0.0, -8.0), (0.0, 0.0), False),  # nothing true there
        track(7, (21.0, 1.5), (-1.5, 0.2), False),  # the mover, believed static
    ]
    return own


def _injected(mode):
    own = _own_tracks()
    app = _app(SimpleNamespace(value=_pose()))
    app.obstacle_map.obstacles = lambda t: own
    truth_injector(_world(), mode, 3.0)(app)
    return own, {o.track_id: o for o in app.obstacle_map.obstacles(5.0)}


def test_velocity_keeps_the_maps_tracks_and_gives_them_the_true_motion():
    own, got = _injected("velocity")
    assert set(got) == {4, 5, 6, 7}
    assert got[4].center_m == (-19.5, 0.4)  # where the map has it
    assert got[4].velocity_m_s == (0.0, 0.0) and not got[4].is_moving
    assert got[5].center_m == (20.5, 2.5)
    assert got[5].velocity_m_s == pytest.approx((-2.0, 0.0)) and got[5].is_moving
    assert got[6] is own[2]
    assert got[7].velocity_m_s == pytest.approx((-2.0, 0.0)) and got[7].is_moving


def test_classify_gives_only_moving_or_static():
    own, got = _injected("classify")
    assert not got[4].is_moving and got[4].velocity_m_s == (0.8, 0.1)  # the map's
    assert got[5].is_moving and got[5].velocity_m_s == (-1.2, 0.6)
    assert got[7].is_moving and got[7].velocity_m_s == (-1.5, 0.2)  # moving from now
    assert got[6] is own[2]


def test_speed_gives_only_the_velocity_of_the_tracks_the_map_calls_moving():
    own, got = _injected("speed")
    assert got[4].is_moving and got[4].velocity_m_s == (0.0, 0.0)  # the post: at rest
    assert got[5].is_moving and got[5].velocity_m_s == pytest.approx((-2.0, 0.0))
    assert got[7] is own[3]  # static to the map: as it has it
    assert got[6] is own[2]
