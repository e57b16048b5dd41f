"""Telemetry, commands, modes, routing and AUTO (in-process simulator, lockstep, pipes)."""

import dataclasses
import math

import numpy as np
import pytest
from _sitl_helpers import LockstepPeer, command_long, scenario, set_mode, wait_ack, wrap

from companion.link.codec import mavlink as M
from companion.mission.geodesy import LocalFrame
from sitl import Mode, SimOptions, Simulator

SC = scenario("paper-fig20")


def make(**opts):
    sim = Simulator(scenario=SC, options=SimOptions(**opts))
    gcs = LockstepPeer(sim, "gcs")
    return sim, gcs


def count(peer, kind):
    return sum(1 for m in peer.received if m.get_type() == kind)


def test_default_rates_and_boot_sequence():
    sim, gcs = make()
    gcs.run(0.5)
    hb = [m for m in gcs.received if m.get_type() == "HEARTBEAT"][0]
    assert hb.custom_mode == 16 and hb.system_status == M.MAV_STATE_CALIBRATING  # INITIALISING
    raw = [m for m in gcs.received if m.get_type() == "GPS_RAW_INT"][0]
    assert raw.fix_type < 3  # no fix yet
    assert count(gcs, "GLOBAL_POSITION_INT") == 0  # no position before the first fix
    gcs.run(1.0)
    texts = [m.text for m in gcs.received if m.get_type() == "STATUSTEXT"]
    assert any("EKF3" in t for t in texts)  # ready at 1 s
    gcs.received.clear()
    gcs.run(10.0)
    hb = [m for m in gcs.received if m.get_type() == "HEARTBEAT"][-1]
    assert hb.type == M.MAV_TYPE_GROUND_ROVER and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 0 and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED  # MANUAL
    for kind, hz in [
        ("HEARTBEAT", 1),
        ("SYS_STATUS", 1),
        ("MISSION_CURRENT", 1),
        ("GPS_RAW_INT", 5),
        ("GLOBAL_POSITION_INT", 10),
        ("LOCAL_POSITION_NED", 10),
        ("ATTITUDE", 20),
        ("OBSTACLE_DISTANCE", 10),
    ]:
        assert count(gcs, kind) == pytest.approx(10 * hz, abs=1.5), kind
    assert [m for m in gcs.received if m.get_type() == "GPS_RAW_INT"][-1].fix_type == 3


def test_one_fix_shared_by_all_position_messages_and_ned_conversions():
    sim, gcs = make()
    gcs.run(2.0)
    gcs.drain()
    gcs.run(0.1)  # one position period
    f = sim.last_fix
    gpi = [m for m in gcs.received if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    lpn = [m for m in gcs.received if m.get_type() == "LOCAL_POSITION_NED"][-1]
    att = [m for m in gcs.received if m.get_type() == "ATTITUDE"][-1]
    assert (gpi.lat, gpi.lon) == (round(f.lat_deg * 1e7), round(f.lon_deg * 1e7))
    hx, hy = sim.home_enu_m
    # LOCAL_POSITION_NED: x north, y east, from the EKF origin (home)
    assert lpn.x == pytest.approx(f.y_m - hy, abs=1e-4)
    assert lpn.y == pytest.approx(f.x_m - hx, abs=1e-4)
    # the fix is noisy: not the truth
    assert (f.x_m, f.y_m) != (sim.truth.x_m, sim.truth.y_m)
    # facing east (ENU 0) = compass 90 deg: NED yaw pi/2, hdg 9000 cdeg (within the noise)
    assert att.yaw == pytest.approx(math.pi / 2, abs=0.05)
    assert gpi.hdg == pytest.approx(9000, abs=300)
    frame = LocalFrame(SC.origin.lat_deg, SC.origin.lon_deg)
    e, n = frame.to_enu(gpi.lat * 1e-7, gpi.lon * 1e-7)
    assert (float(e), float(n)) == pytest.approx((f.x_m, f.y_m), abs=0.02)


def test_published_position_noise_matches_the_scenario_sigma():
    sim, gcs = make()
    gcs.run(1.05)
    errs = []
    for _ in range(400):
        gcs.run(0.1)
        f = sim.last_fix
        errs.append((f.x_m - sim.truth.x_m, f.y_m - sim.truth.y_m))
    e = np.array(errs)
    # white noise, sigma 0.2 m per axis: the sample std over 400 fixes is within ~10 %
    assert e.std(axis=0) == pytest.approx([0.2, 0.2], rel=0.15)
    assert abs(e.mean(axis=0)).max() < 0.05
    rep = sim.report()
    assert rep["published_position_error_rms_m"] == pytest.approx(0.2 * math.sqrt(2), rel=0.15)


def test_set_message_interval_and_request_message():
    sim, gcs = make()
    gcs.run(1.5)
    command_long(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50000)
    assert wait_ack(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    command_long(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert wait_ack(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    gcs.received.clear()
    gcs.run(5.0)
    assert count(gcs, "GLOBAL_POSITION_INT") == pytest.approx(100, abs=2)  # 20 Hz
    assert count(gcs, "ATTITUDE") == 0
    command_long(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1000)
    assert wait_ack(gcs, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_FAILED
    command_long(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert wait_ack(gcs, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    av = gcs.recv("AUTOPILOT_VERSION", 1.0)
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    command_long(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert wait_ack(gcs, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    home = gcs.recv("HOME_POSITION", 1.0)
    assert home.latitude == round(sim.home[0] * 1e7)
    command_long(gcs, 31999)  # no such command
    assert wait_ack(gcs, 31999).result == M.MAV_RESULT_UNSUPPORTED


def test_request_data_stream_changes_only_that_link():
    sim, gcs = make()
    comp = LockstepPeer(sim, "companion", sysid=1, compid=191)
    gcs.run(1.5)
    gcs.send(gcs.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_POSITION, 2, 1))
    gcs.run(0.1)
    comp.poll()
    gcs.received.clear()
    comp.received.clear()
    gcs.run(5.0)
    comp.poll()
    assert count(gcs, "GLOBAL_POSITION_INT") == pytest.approx(10, abs=1.5)  # 2 Hz
    assert count(comp, "GLOBAL_POSITION_INT") == pytest.approx(50, abs=1.5)  # still 10 Hz


def test_modes_arming_and_acks():
    sim, gcs = make()
    gcs.run(0.2)
    command_long(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert wait_ack(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_FAILED  # not ready
    gcs.run(1.0)
    assert set_mode(gcs, 15).result == M.MAV_RESULT_ACCEPTED and sim.mode is Mode.GUIDED
    assert set_mode(gcs, 10).result == M.MAV_RESULT_FAILED  # AUTO without a mission
    assert set_mode(gcs, 7).result == M.MAV_RESULT_FAILED  # not a mode we have
    gcs.send(gcs.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))
    ack = gcs.recv("COMMAND_ACK", 1.0)
    assert ack.command == M.MAVLINK_MSG_ID_SET_MODE and ack.result == M.MAV_RESULT_ACCEPTED
    assert sim.mode is Mode.HOLD
    command_long(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert wait_ack(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
    gcs.drain()
    hb = gcs.recv("HEARTBEAT", 2.0)
    assert hb.custom_mode == 4 and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_routing_between_ground_station_and_companion():
    sim, gcs = make()
    comp = LockstepPeer(sim, "companion", sysid=1, compid=191)
    comp.heartbeat()
    gcs.heartbeat()
    gcs.run(0.1)
    comp.poll()
    # heartbeats travel both ways
    assert any(m.get_srcComponent() == 191 for m in gcs.received if m.get_type() == "HEARTBEAT")
    assert any(m.get_srcSystem() == 255 for m in comp.received if m.get_type() == "HEARTBEAT")
    # a command for the companion goes to the companion only, the autopilot does not answer
    command_long(gcs, M.MAV_CMD_REQUEST_MESSAGE, 0, target=(1, 191))
    gcs.run(0.1)
    comp.poll()
    got = [m for m in comp.received if m.get_type() == "COMMAND_LONG"]
    assert len(got) == 1 and got[0].target_component == 191
    assert not [m for m in gcs.received if m.get_type() == "COMMAND_ACK"]
    # a command for the autopilot is not forwarded
    command_long(gcs, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT, target=(1, 1))
    gcs.run(0.1)
    comp.poll()
    assert len([m for m in comp.received if m.get_type() == "COMMAND_LONG"]) == 1
    assert [m for m in gcs.received if m.get_type() == "COMMAND_ACK"]


def test_auto_drives_the_mission_and_reports_reached_items():
    sim, gcs = make(preload_mission=True, arm=True, mode=Mode.AUTO)
    gcs.run(55.0)  # 346 m of route at up to 10 m/s: done in about 45 s
    rep = sim.report()
    reached = [m.seq for m in gcs.received if m.get_type() == "MISSION_ITEM_REACHED"]
    nav = [it.seq for it in sim.mission_items()[1:] if it.command == M.MAV_CMD_NAV_WAYPOINT]
    assert reached == nav == rep["mission_items_reached"]
    assert rep["mission_complete"] and rep["reached_goal"]
    texts = [m.text for m in gcs.received if m.get_type() == "STATUSTEXT"]
    assert "Mission Complete" in texts
    assert abs(sim.truth.speed_m_s) < 0.05  # stopped at the end
    # straight legs, no avoidance: paper-fig20 has obstacles on the centre line
    assert rep["collisions"] >= 1 and rep["min_clearance_m"] < 0
    # within the limits the vehicle model enforces
    assert rep["max_tangential_accel_m_s2"] <= SC.vehicle.max_tangential_accel_m_s2 + 1e-9
    assert rep["max_radial_accel_m_s2"] <= SC.vehicle.max_radial_accel_m_s2 + 1e-9
    states = [m.mission_state for m in gcs.received if m.get_type() == "MISSION_CURRENT"]
    assert states[-1] == M.MISSION_STATE_COMPLETE


def test_statustext_longer_than_50_chars_is_chunked():
    sim, gcs = make()
    gcs.run(0.1)
    sim.statustext("x" * 70 + "END", M.MAV_SEVERITY_INFO)
    gcs.run(0.02)
    chunks = [m for m in gcs.received if m.get_type() == "STATUSTEXT" and m.id != 0]
    assert [c.chunk_seq for c in chunks] == [0, 1]
    assert "".join(c.text for c in chunks) == "x" * 70 + "END"


def test_params_list_and_timesync():
    sim, gcs = make()
    gcs.run(0.1)
    gcs.send(gcs.mav.param_request_list_encode(1, 1))
    gcs.run(0.05)
    values = [m for m in gcs.received if m.get_type() == "PARAM_VALUE"]
    assert len(values) == len(sim.params) == values[0].param_count
    assert {"WP_SPEED", "WP_RADIUS", "SYSID_THISMAV"} <= {v.param_id for v in values}
    gcs.drain()
    gcs.send(gcs.mav.param_set_encode(1, 1, b"WP_RADIUS", -3.0, M.MAV_PARAM_TYPE_REAL32))
    pv = gcs.recv("PARAM_VALUE", 1.0, lambda m: m.param_id == "WP_RADIUS")
    assert pv.param_value == 2.0  # out of range: unchanged, and said so
    assert any("out of range" in s.text for s in sim.status_log)
    gcs.send(gcs.mav.timesync_encode(0, 123456))
    ts = gcs.recv("TIMESYNC", 1.0)
    assert ts.ts1 == 123456 and ts.tc1 > 0


def test_guided_heading_wraps_shortest_way():
    # a heading target just across +-pi from the current heading turns the short way
    sim, gcs = make(arm=True, mode=Mode.GUIDED)
    gcs.run(1.2)
    for _ in range(30):
        gcs.send(
            gcs.mav.set_position_target_local_ned_encode(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, 2535, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, -math.pi / 2, 0
            )
        )
        gcs.run(0.1)
    # target compass 270 (west); from east it may turn either way, but ends facing west
    assert abs(wrap(sim.truth.heading_rad - math.pi)) < 0.1


def test_auto_follows_do_jump_and_do_change_speed():
    sim, gcs = make()
    gcs.run(1.1)
    frame = LocalFrame(SC.origin.lat_deg, SC.origin.lon_deg)

    def wp_item(seq, e, n):
        lat, lon, _ = frame.to_geodetic(e, n)
        return dict(seq=seq, command=M.MAV_CMD_NAV_WAYPOINT, frame=3, x_lat_deg=float(lat),
                    y_lon_deg=float(lon))  # fmt: skip

    from _sitl_helpers import MissionClient

    from companion.mission.items import MissionItem

    items = [
        MissionItem(**wp_item(0, 0, 0)),
        MissionItem(seq=1, command=M.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=3.0),
        MissionItem(**wp_item(2, 30, 0)),
        MissionItem(**wp_item(3, 30, 20)),
        MissionItem(seq=4, command=M.MAV_CMD_DO_JUMP, param1=2, param2=1),  # once more
        MissionItem(**wp_item(5, 0, 20)),
    ]
    assert MissionClient(gcs).upload(items).type == M.MAV_MISSION_ACCEPTED
    assert sim.arm() and sim.set_mode(Mode.AUTO)
    gcs.run(80.0)
    assert sim.items_reached == [2, 3, 2, 3, 5]
    assert sim.mission_complete
    assert sim.monitor.max_speed_m_s == pytest.approx(3.0, abs=0.01)  # DO_CHANGE_SPEED


def test_vehicle_starts_at_the_scenario_start_m_and_home_stays_at_the_first_waypoint():
    off = dataclasses.replace(SC, mission=dataclasses.replace(SC.mission, start_m=(12.0, 17.5)))
    sim = Simulator(scenario=off, options=SimOptions())
    truth = sim.truth
    assert (truth.x_m, truth.y_m) == (12.0, 17.5)
    assert truth.heading_rad == pytest.approx(off.mission.start_heading_enu_rad)
    assert sim.home_enu_m == tuple(float(c) for c in SC.mission.waypoints_m[0])
    plain = Simulator(scenario=SC, options=SimOptions())
    assert (plain.truth.x_m, plain.truth.y_m) == tuple(float(c) for c in SC.mission.waypoints_m[0])
