"""The velocity-obstacle backend in the supervisor: when it takes control, when it hands back."""

import dataclasses
import math

import numpy as np

from companion.avoid.backend import VOBackend, VOBackendParams, threats
from companion.avoid.params import VOParams
from companion.avoid.types import MovingTracks
from companion.mission.scenario import VehicleSpec
from companion.supervisor import Supervisor, SupervisorParams, WorldView

from ..companion.test_supervisor import ROUTE, estimate, make, obstacle


def mover(x, y, vx, vy, r=1.0, track_id=9):
    o = obstacle(x, y, r, track_id=track_id, moving=True)
    return dataclasses.replace(o, velocity_m_s=(vx, vy))


def rig():
    sup, static = make()
    vo = VOBackend(
        vehicle=VehicleSpec(), static=static, params=VOParams(), switching=VOBackendParams()
    )
    sup = Supervisor([vo, static], SupervisorParams())
    static.ignore_track = vo._is_mine
    sup.set_route(ROUTE)
    sup.step(WorldView(t_s=1.0, estimate=estimate()))  # the static plan
    return sup, vo, static


def test_threats_closed_form():
    # vehicle at the origin doing 5 m/s east; a crosser 20 m ahead, 10 m to the side,
    # 2.5 m/s towards the line: it reaches it when the vehicle does (t = 4 s)
    tr = MovingTracks(
        centers_m=[[20.0, 10.0], [20.0, 40.0]],
        radii_m=[1.0, 1.0],
        velocities_m_s=[[0.0, -2.5], [0.0, -2.5]],
        sigmas_m=[0.1, 0.1],
        ids=[1, 2],
    )
    hit = threats(0.0, 0.0, np.array([5.0, 0.0]), tr, horizon_s=5.0, body_radius_m=1.8, miss_m=1.0)
    assert hit.tolist() == [True, False]  # the second meets the line 16 s later
    hit = threats(0.0, 0.0, np.array([5.0, 0.0]), tr, horizon_s=3.0, body_radius_m=1.8, miss_m=1.0)
    assert hit.tolist() == [False, False]  # closest approach at 3.9 s: beyond 3 s


def test_takes_control_for_a_threat_and_hands_back_with_a_replan():
    sup, vo, static = rig()
    v = 5.0
    # a crosser that will meet the vehicle: the backend takes over, says why
    crosser = mover(20.0, 10.0, 0.0, -2.5)  # closest approach in 3.2 s, 2.2 m apart
    d = sup.step(WorldView(t_s=1.1, estimate=estimate(x=5.0, speed=v, t=1.1), obstacles=(crosser,)))
    assert d.backend == "vo" and vo.active
    assert vo.switches[-1].to == "vo" and "moving obstacle" in vo.switches[-1].reason
    # the static planner does not plan around the backend's track
    assert static._seen_circles == ()
    # a stationary-looking slow track is the static planner's
    slow = mover(60.0, 0.0, 0.3, 0.0, track_id=3)
    assert not vo._is_mine(slow)
    # the mover gone: still in control for release_s (hysteresis), then hands back
    t = 1.2
    while t < 1.2 + VOBackendParams().release_s - 0.1:
        d = sup.step(WorldView(t_s=t, estimate=estimate(x=6.0, speed=v, t=t)))
        assert d.backend == "vo"
        t += 0.05
    versions = static.plan_version
    for _ in range(10):
        t += 0.05
        d = sup.step(WorldView(t_s=t, estimate=estimate(x=7.0, y=1.0, speed=v, t=t)))
    assert d.backend == "static" and not vo.active
    assert vo.switches[-1].to == "static"
    assert static.plan_version > versions  # replanned from where the vehicle is
    start = static.result.trajectory
    assert math.hypot(start.x_m[0] - 7.0, start.y_m[0] - 1.0) < 0.5


def test_the_speed_command_leads_the_vehicles_lag():
    sup, vo, static = rig()
    # a head-on mover close ahead: the manoeuvre brakes; the command leads the lag
    head_on = mover(15.0, 0.0, -3.0, 0.0)
    v = 8.0
    d = sup.step(WorldView(t_s=1.1, estimate=estimate(x=0.0, speed=v, t=1.1), obstacles=(head_on,)))
    assert d.backend == "vo"
    vd = vo.last_vo_decision
    dt, tau = VOParams().dt_s, VehicleSpec().speed_time_constant_s
    # cmd = v + (v' - v) max(tau, dt) / dt, clipped to [0, v_max]
    want = min(max(v + (vd.speed_m_s - v) * max(tau, dt) / dt, 0.0), 10.0)
    assert math.isclose(d.speed_m_s, want, abs_tol=1e-9)


def test_the_switch_names_the_track_that_threatens_not_the_nearest():
    sup, vo, _ = rig()
    # nearest, 8 m to the side, moving away: no threat; the crosser 18 m off meets the vehicle
    away = mover(5.0, -8.0, 0.0, -2.0, track_id=4)
    crosser = mover(20.0, 10.0, 0.0, -2.5, track_id=9)  # closest approach in 3.2 s
    view = WorldView(t_s=1.1, estimate=estimate(x=5.0, speed=5.0, t=1.1), obstacles=(away, crosser))
    d = sup.step(view)
    assert d.backend == "vo"
    reason = vo.switches[-1].reason
    assert "track 9" in reason and "track 4" not in reason, reason
    assert "18 m away" in reason and "closest approach in 3.2 s" in reason, reason


def test_does_not_hand_back_while_backing_away_from_a_mover_the_plan_drives_into():
    # a head-on mover; the manoeuvre has stopped and backs away along the centre line at
    # the mover's own speed: at the velocity it holds nothing closes in (relative velocity
    # 0), but the static plan heads east into the mover, and standing still would be hit
    # (15 m at 3 m/s: 5 s, within release_factor x engage_tca_s = 1.5 * 4 = 6 s)
    sup, vo, static = rig()
    head_on = mover(25.0, 0.0, -3.0, 0.0)
    d = sup.step(
        WorldView(t_s=1.1, estimate=estimate(x=10.0, speed=3.0, t=1.1), obstacles=(head_on,))
    )
    assert d.backend == "vo"
    t, x = 1.1, 10.0
    for _ in range(int(3 * VOBackendParams().release_s / 0.05)):  # twice the hysteresis
        t, x = t + 0.05, x - 3.0 * 0.05
        gap = 15.0  # the mover keeps its distance: both at 3 m/s west
        m = mover(x + gap, 0.0, -3.0, 0.0)
        est = estimate(x=x, heading=math.pi, speed=3.0, t=t)
        d = sup.step(WorldView(t_s=t, estimate=est, obstacles=(m,)))
        assert not vo._threat(
            WorldView(t_s=t, estimate=est),
            vo._moving(WorldView(t_s=t, estimate=est, obstacles=(m,))),
            1.5,
        )
        assert d.backend == "vo", (t, vo.switches[-1])
    # the mover gone, it hands back after the hysteresis
    for _ in range(int(2 * VOBackendParams().release_s / 0.05)):
        t, x = t + 0.05, x - 3.0 * 0.05
        d = sup.step(WorldView(t_s=t, estimate=estimate(x=x, heading=math.pi, speed=3.0, t=t)))
    assert d.backend == "static" and vo.switches[-1].to == "static"
