"""The simulator's geofence, as ArduPilot Rover checks it (lockstep, real codec on pipes).

A ground station uploads an inclusion polygon (the mission protocol, fence type) and
sets FENCE_ENABLE with PARAM_SET; a companion peer drives straight out of it.
"""

import math

import numpy as np
import pytest
from _sitl_helpers import LockstepPeer, MissionClient, scenario, velocity_yaw_rate

from companion.link.codec import mavlink as M
from companion.mission.items import MissionItem
from sitl import Mode, SimOptions, Simulator

HALF_M = 15.0  # the square fence: the start +- 15 m


def square_fence(sim, half_m=HALF_M):
    x0, y0 = sim.vehicle.x_m, sim.vehicle.y_m
    corners = [(-half_m, -half_m), (half_m, -half_m), (half_m, half_m), (-half_m, half_m)]
    items = []
    for i, (dx, dy) in enumerate(corners):
        lat, lon, _ = sim.frame.to_geodetic(x0 + dx, y0 + dy)
        items.append(
            MissionItem(
                seq=i,
                command=M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                frame=M.MAV_FRAME_GLOBAL,
                param1=4.0,
                x_lat_deg=float(lat),
                y_lon_deg=float(lon),
                mission_type=M.MAV_MISSION_TYPE_FENCE,
            )
        )
    return items


def param_set(peer, name, value, ptype=M.MAV_PARAM_TYPE_INT8):
    peer.send(peer.mav.param_set_encode(1, 1, name.encode(), float(value), ptype))
    echo = peer.recv("PARAM_VALUE", 1.0, lambda m: m.param_id == name)
    assert echo is not None and echo.param_value == pytest.approx(value)


def setup(enable=True, action=None, fence=True):
    sim = Simulator(scenario=scenario("paper-fig20"), options=SimOptions(mode=Mode.GUIDED))
    gcs = LockstepPeer(sim, "gcs")
    car = LockstepPeer(sim, "companion", sysid=1, compid=191)
    gcs.run(1.2)  # ready at 1 s
    if fence:
        ack = MissionClient(gcs).upload(square_fence(sim), M.MAV_MISSION_TYPE_FENCE)
        assert ack.type == M.MAV_MISSION_ACCEPTED
    if enable:
        param_set(gcs, "FENCE_ENABLE", 1)
    if action is not None:
        param_set(gcs, "FENCE_ACTION", action)
    return sim, gcs, car


def drive_out(sim, car, speed_m_s=6.0, seconds=8.0):
    """Stream a straight setpoint (the vehicle's heading) for ``seconds``."""
    for _ in range(int(seconds * 10)):
        velocity_yaw_rate(car, speed_m_s, 0.0, 0.0)
        car.run(0.1)


def outside_m(sim, x0, y0):
    return max(abs(sim.vehicle.x_m - x0), abs(sim.vehicle.y_m - y0)) - HALF_M


def test_breach_holds_and_stops_within_the_braking_distance():
    sim, gcs, car = setup(action=2)
    x0, y0 = sim.vehicle.x_m, sim.vehicle.y_m
    assert sim.arm()
    drive_out(sim, car)
    rep = sim.report()
    assert sim.mode is Mode.HOLD and sim.armed
    assert rep["fence_breaches"] == 1 and rep["fence_breach_t_s"] is not None
    assert abs(sim.vehicle.speed_m_s) < 0.01  # at rest, the setpoints ignored in HOLD
    v, spec = 6.0, sim.scenario.vehicle
    bound = v * v / (2 * spec.max_tangential_accel_m_s2) + v * (0.1 + spec.speed_time_constant_s)
    assert 0.0 < outside_m(sim, x0, y0) <= bound + 0.5
    texts = [s.text for s in sim.status_log]
    assert "Polygon fence breached" in texts
    gcs.poll()
    st = [m for m in gcs.received if m.get_type() == "FENCE_STATUS"]
    assert st and st[-1].breach_status == 1 and st[-1].breach_type == M.FENCE_BREACH_BOUNDARY
    sys_status = [m for m in gcs.received if m.get_type() == "SYS_STATUS"][-1]
    assert sys_status.onboard_control_sensors_present & M.MAV_SYS_STATUS_GEOFENCE
    assert not sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE


@pytest.mark.parametrize(
    ("action", "mode", "armed"),
    [(0, Mode.GUIDED, True), (1, Mode.RTL, True), (5, Mode.GUIDED, False)],
)
def test_fence_action_report_rtl_terminate(action, mode, armed):
    sim, _gcs, car = setup(action=action)
    assert sim.arm()
    drive_out(sim, car, seconds=5.0)
    assert sim.report()["fence_breaches"] == 1
    assert sim.mode is mode and sim.armed is armed


def test_no_breach_while_the_fence_is_disabled():
    sim, _gcs, car = setup(enable=False)
    x0, y0 = sim.vehicle.x_m, sim.vehicle.y_m
    assert sim.params["FENCE_ENABLE"] == 0
    assert sim.arm()
    drive_out(sim, car)
    assert sim.mode is Mode.GUIDED and sim.report()["fence_breaches"] == 0
    assert outside_m(sim, x0, y0) > 10.0  # it drove on, well out


def test_prearm_refuses_outside_the_fence_and_with_no_fence():
    sim, _gcs, car = setup(enable=True, action=2)
    drive_out(sim, car, seconds=0.1)  # disarmed: setpoints ignored
    sim.vehicle.x_m += 3 * HALF_M  # put it outside
    assert not sim.arm()
    assert sim.status_log[-1].text == "PreArm: Vehicle breaching Polygon fence"
    sim.vehicle.x_m -= 3 * HALF_M
    assert sim.arm()

    sim2, gcs2, _ = setup(enable=False, fence=False)
    param_set(gcs2, "FENCE_TYPE", 4)
    param_set(gcs2, "FENCE_ENABLE", 1)
    assert not sim2.arm()
    assert sim2.status_log[-1].text == "PreArm: Fences enabled, but none selected"


def test_circle_fence_around_home_with_rovers_default_type():
    sim, gcs, car = setup(enable=True, action=2, fence=False)
    assert sim.params["FENCE_TYPE"] == 6  # Rover's default: circle + polygons
    param_set(gcs, "FENCE_RADIUS", 30.0, M.MAV_PARAM_TYPE_REAL32)
    assert sim.arm()
    drive_out(sim, car, seconds=12.0)
    hx, hy = sim.home_enu_m
    d = math.hypot(sim.vehicle.x_m - hx, sim.vehicle.y_m - hy)
    assert sim.mode is Mode.HOLD and 30.0 <= d <= 30.0 + 8.0
    assert "Circle fence breached" in [s.text for s in sim.status_log]
    assert np.isfinite(sim.report()["fence_breach_t_s"])
