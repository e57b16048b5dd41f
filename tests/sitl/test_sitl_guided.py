"""GUIDED setpoints over MAVLink (in-process simulator, lockstep, real codec on a pipe).

Expected motion is closed form: in steady state a speed v and a yaw rate r give a
circle of radius v / r; tolerances come from the published noise (position 0.2 m,
heading 0.01 rad) and the first-order lags (0.3 s speed, 0.15 s steering).
"""

import math

import numpy as np
import pytest
from _sitl_helpers import LockstepPeer, scenario, velocity_yaw_rate, wrap

from companion.link.codec import mavlink as M
from companion.mission.geodesy import LocalFrame
from sitl import Mode, SimOptions, Simulator


def make(mode=Mode.GUIDED, arm=True, **kw):
    sc = scenario("paper-fig20")
    sim = Simulator(scenario=sc, options=SimOptions(mode=mode, arm=arm, **kw))
    peer = LockstepPeer(sim, "companion", sysid=1, compid=191)
    peer.run(1.2)  # boot: ready at 1 s
    assert sim.ready and sim.mode is mode and sim.armed is arm
    return sim, peer


def stream(peer, seconds, send, rate_hz=10.0):
    """Call send() at rate_hz for `seconds` of simulated time, collecting telemetry."""
    n = int(round(seconds * rate_hz))
    for _ in range(n):
        send()
        peer.run(1.0 / rate_hz)


def positions_enu(sim, msgs):
    frame = LocalFrame(sim.scenario.origin.lat_deg, sim.scenario.origin.lon_deg)
    lat = np.array([m.lat for m in msgs]) * 1e-7
    lon = np.array([m.lon for m in msgs]) * 1e-7
    e, n = frame.to_enu(lat, lon)
    return np.column_stack([e, n]), np.array([m.time_boot_ms for m in msgs]) * 1e-3


def test_velocity_and_yaw_rate_drive_the_commanded_circle():
    sim, peer = make()
    v, r_ned = 2.0, 0.2  # forward 2 m/s, turning clockwise (to the right) at 0.2 rad/s
    peer.received.clear()
    stream(peer, 25.0, lambda: velocity_yaw_rate(peer, v, 0.0, r_ned, mask=1511))
    gpi = [m for m in peer.received if m.get_type() == "GLOBAL_POSITION_INT"]
    att = [m for m in peer.received if m.get_type() == "ATTITUDE"]
    pts, t = positions_enu(sim, gpi)
    steady = t > 5.0  # lags settle within a few time constants (0.3 s, 0.15 s, 2/3 s ramp)
    p = pts[steady]
    # Least-squares circle fit (x^2 + y^2 + D x + E y + F = 0).
    A = np.column_stack([p[:, 0], p[:, 1], np.ones(len(p))])
    b = -(p[:, 0] ** 2 + p[:, 1] ** 2)
    D, E, F = np.linalg.lstsq(A, b, rcond=None)[0]
    cx, cy = -D / 2, -E / 2
    radius = math.sqrt(cx * cx + cy * cy - F)
    assert radius == pytest.approx(v / r_ned, abs=0.3)  # 10 m; noise 0.2 m averages down
    # clockwise seen from above: the centre is to the right of the initial heading (east),
    # i.e. south of the start
    assert cy < -5.0
    # heading rate from ATTITUDE (NED yaw grows at +0.2 rad/s when turning right)
    ta = np.array([m.time_boot_ms for m in att]) * 1e-3
    ya = np.unwrap(np.array([m.yaw for m in att]))
    sel = ta > 5.0
    rate = np.polyfit(ta[sel], ya[sel], 1)[0]
    assert rate == pytest.approx(r_ned, abs=0.005)
    assert all(
        m.yawspeed == pytest.approx(r_ned, abs=1e-6) for m, s in zip(att, sel, strict=True) if s
    )
    # published ground speed (GLOBAL_POSITION_INT vx/vy, cm/s) matches v within noise
    speeds = [math.hypot(m.vx, m.vy) / 100 for m, s in zip(gpi, steady, strict=True) if s]
    assert np.mean(speeds) == pytest.approx(v, abs=0.03)
    assert sim.truth.speed_m_s == pytest.approx(v, abs=1e-3)


def test_no_setpoint_for_3_s_stops_the_vehicle_with_a_statustext():
    sim, peer = make()
    stream(peer, 5.0, lambda: velocity_yaw_rate(peer, 3.0, 0.0, 0.0, mask=1511))
    assert sim.truth.speed_m_s == pytest.approx(3.0, abs=0.01)
    t_last = sim.t_s - 0.1  # the last setpoint was sent one period ago
    peer.received.clear()
    text = peer.recv("STATUSTEXT", 10.0, lambda m: "target not received" in m.text)
    assert text is not None
    assert text.text == "target not received last 3secs, stopping"
    assert 3.0 <= sim.t_s - t_last <= 3.0 + 0.05
    assert sim.mode is Mode.GUIDED  # stays in GUIDED
    # braking: 3 m/s at <= 3 m/s^2 through a 0.3 s lag: stopped well within 1 s + 5 tau
    peer.run(1.0 + 5 * 0.3)
    assert abs(sim.truth.speed_m_s) < 0.01
    gpi = [m for m in peer.received if m.get_type() == "GLOBAL_POSITION_INT"][-3:]
    assert all(math.hypot(m.vx, m.vy) < 25 for m in gpi)  # cm/s; speed noise 0.05 m/s
    assert sim.guided_timeouts == 1


@pytest.mark.parametrize("mode,arm", [(Mode.MANUAL, True), (Mode.HOLD, True), (Mode.GUIDED, False)])
def test_setpoints_ignored_unless_guided_and_armed(mode, arm):
    sim, peer = make(mode=mode, arm=arm)
    x0 = sim.truth.x_m
    stream(peer, 3.0, lambda: velocity_yaw_rate(peer, 2.0, 0.0, 0.1, mask=1511))
    assert sim.truth.x_m == x0 and sim.truth.speed_m_s == 0.0
    assert sim.setpoints_accepted == 0 and sim.setpoints_ignored == 30


@pytest.mark.parametrize(
    "mask,frame",
    [
        (1511 & ~((1 << 6) | (1 << 7)), M.MAV_FRAME_LOCAL_NED),  # acceleration not ignored
        (1511 & ~(1 << 6), M.MAV_FRAME_LOCAL_NED),  # one acceleration bit clear is still "ignored"
        (1511, M.MAV_FRAME_GLOBAL),  # not a local frame
        (0b1100_0000_0111, M.MAV_FRAME_LOCAL_NED),  # velocity + yaw + yaw rate: no such branch
    ],
)
def test_unsupported_mask_or_frame_is_refused(mask, frame):
    sim, peer = make()
    stream(peer, 2.0, lambda: velocity_yaw_rate(peer, 2.0, 0.0, 0.0, mask=mask, frame=frame))
    acc_bit_set = bool(mask & (1 << 7)) and frame == M.MAV_FRAME_LOCAL_NED
    if acc_bit_set:  # Rover reads the group as ignored if any of its bits is set: accepted
        assert sim.setpoints_accepted == 20 and sim.truth.speed_m_s > 1.0
    else:
        assert sim.setpoints_accepted == 0 and sim.truth.speed_m_s == 0.0


def test_velocity_only_turns_to_the_velocity_heading():
    sim, peer = make()
    # NED velocity north 0 / east -2: due west; compass 270, ENU heading pi
    stream(peer, 12.0, lambda: velocity_yaw_rate(peer, 0.0, -2.0, 0.0, mask=3559))
    assert abs(wrap(sim.truth.heading_rad - math.pi)) < 0.02
    assert sim.truth.speed_m_s == pytest.approx(2.0, abs=0.01)


def test_velocity_with_heading_and_reverse():
    sim, peer = make()
    # velocity + heading (2535): yaw = pi/2 NED = east = the start heading; vx < 0: reverse
    stream(
        peer,
        5.0,
        lambda: peer.send(
            peer.mav.set_position_target_local_ned_encode(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, 2535, 0, 0, 0, -1.5, 0, 0, 0, 0, 0, math.pi / 2, 0
            )
        ),
    )
    assert sim.truth.speed_m_s == pytest.approx(-1.5, abs=0.01)
    assert sim.truth.x_m < -5.0  # backing west, still facing east
    assert abs(wrap(sim.truth.heading_rad)) < 0.02


def test_speed_capped_at_wp_speed_set_by_param_set():
    sim, peer = make()
    peer.send(peer.mav.param_set_encode(1, 1, b"WP_SPEED", 2.5, M.MAV_PARAM_TYPE_REAL32))
    pv = peer.recv("PARAM_VALUE", 1.0, lambda m: m.param_id == "WP_SPEED")
    assert pv is not None and pv.param_value == pytest.approx(2.5)
    stream(peer, 5.0, lambda: velocity_yaw_rate(peer, 50.0, 0.0, 0.0, mask=1511))
    assert sim.truth.speed_m_s == pytest.approx(2.5, abs=1e-3)


def test_body_frame_velocity_is_rotated_by_heading():
    sim, peer = make()
    # BODY_NED velocity-only: forward 1, right 1 -> heading 45 deg right of the current
    stream(
        peer,
        0.1,
        lambda: velocity_yaw_rate(peer, 1.0, 1.0, 0.0, mask=3559, frame=M.MAV_FRAME_BODY_NED),
    )
    target = sim._guided.heading_ned_rad  # the target heading it decoded
    assert target == pytest.approx(math.pi / 2 + math.pi / 4, abs=0.01)  # east + 45 deg = SE


def test_attitude_target_thrust_and_yaw_rate():
    sim, peer = make()
    wp_speed = sim.params["WP_SPEED"]
    stream(
        peer,
        20.0,
        lambda: peer.send(
            peer.mav.set_attitude_target_encode(0, 1, 1, 163, [1, 0, 0, 0], 0, 0, -0.25, 0.2)
        ),
    )
    assert sim.truth.speed_m_s == pytest.approx(0.2 * wp_speed, abs=1e-3)  # thrust x WP_SPEED
    assert sim.truth.yaw_rate_rad_s == pytest.approx(0.25, abs=1e-6)  # NED -0.25 = CCW (ENU +)
    # throttle-ignore bit set: ignored
    n = sim.setpoints_ignored
    peer.send(peer.mav.set_attitude_target_encode(0, 1, 1, 163 | 0x40, [1, 0, 0, 0], 0, 0, 0, 0.2))
    peer.run(0.05)
    assert sim.setpoints_ignored == n + 1


def test_position_target_drives_there_and_stays_without_timeout():
    sim, peer = make()
    north, east = 25.0, 40.0  # from the EKF origin = home = the first waypoint
    peer.send(
        peer.mav.set_position_target_local_ned_encode(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3580, north, east, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    peer.run(40.0)  # no further setpoint: a position target has no timeout
    hx, hy = sim.home_enu_m
    dist = math.hypot(sim.truth.x_m - (hx + east), sim.truth.y_m - (hy + north))
    assert dist <= sim.params["WP_RADIUS"] + 1.0
    assert abs(sim.truth.speed_m_s) < 0.05
    assert sim.guided_timeouts == 0


def test_published_velocity_is_ned_and_setpoints_before_ready_are_dropped():
    sc = scenario("paper-fig20")
    sim = Simulator(scenario=sc, options=SimOptions(ready_after_s=2.0))
    peer = LockstepPeer(sim, "companion", sysid=1, compid=191)
    peer.run(0.5)
    velocity_yaw_rate(peer, 2.0, 0.0, 0.0, mask=1511)  # no EKF origin yet: dropped
    peer.run(0.1)
    assert sim.setpoints_ignored == 1 and sim.setpoints_accepted == 0
    peer.run(1.5)
    assert sim.set_mode(Mode.GUIDED) and sim.arm()
    # velocity only, NED north 0 / east 3: drive east, the start heading
    stream(peer, 6.0, lambda: velocity_yaw_rate(peer, 0.0, 3.0, 0.0, mask=3559))
    peer.drain()
    gpi = peer.recv("GLOBAL_POSITION_INT", 1.0)
    lpn = peer.recv("LOCAL_POSITION_NED", 1.0)
    # NED: vx north ~ 0, vy east ~ 3 m/s (noise 0.05 m/s)
    assert gpi.vx == pytest.approx(0, abs=20) and gpi.vy == pytest.approx(300, abs=20)
    assert lpn.vx == pytest.approx(0, abs=0.2) and lpn.vy == pytest.approx(3.0, abs=0.2)
    assert lpn.y > 10.0 and abs(lpn.x) < 1.0  # east of the origin, not north


def test_global_position_target():
    sim, peer = make()
    lat, lon, _ = LocalFrame(37.0, -122.0).to_geodetic(30.0, -20.0)  # 30 m east, 20 m south
    peer.send(
        peer.mav.set_position_target_global_int_encode(
            0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 3580,
            int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), 0,
            0, 0, 0, 0, 0, 0, 0, 0,
        )
    )  # fmt: skip
    peer.run(30.0)
    assert math.hypot(sim.truth.x_m - 30.0, sim.truth.y_m + 20.0) <= sim.params["WP_RADIUS"] + 1.0
