"""The mission protocol against an in-process simulator (lockstep, real codec on pipes)."""

import math

import pytest
from _sitl_helpers import LockstepPeer, MissionClient, scenario

from companion.link.codec import mavlink as M
from companion.mission.geodesy import LocalFrame
from companion.mission.items import (
    CORRIDOR_SCRIPT_ID,
    MissionItem,
    geo_route_from_local,
    items_from_route,
    route_from_items,
)
from sitl import SimOptions, Simulator
from sitl.missions import WireItem, store_item

SC = scenario("paper-fig20")
FRAME = LocalFrame(SC.origin.lat_deg, SC.origin.lon_deg)


def make(**opts):
    sim = Simulator(scenario=SC, options=SimOptions(**opts))
    peer = LockstepPeer(sim, "gcs")
    peer.run(1.1)
    return sim, peer


def mission_items():
    route = geo_route_from_local(FRAME, [(0, 0), (50, 0), (80, 40)], [12, 8])
    return items_from_route(route)


def wp(seq, lat=37.0003, lon=-121.9995, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT, **kw):
    return MissionItem(
        seq=seq, command=M.MAV_CMD_NAV_WAYPOINT, frame=frame, x_lat_deg=lat, y_lon_deg=lon, **kw
    )


def test_upload_then_download_gives_the_items_back_as_ardupilot_stores_them():
    sim, peer = make()
    items = mission_items()
    # extras ArduPilot partly drops: NAV_WAYPOINT param2..4; DO_CHANGE_SPEED with NaN param4
    items.append(wp(len(items), param1=3.0, param2=5.0, param3=1.0, param4=float("nan")))
    items.append(
        MissionItem(
            seq=len(items),
            command=M.MAV_CMD_DO_CHANGE_SPEED,
            frame=M.MAV_FRAME_MISSION,
            param1=1,
            param2=4.5,
            param3=-1,
            param4=float("nan"),
        )
    )
    client = MissionClient(peer)
    ack = client.upload(items)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    assert ack.opaque_id != 0
    back, count = client.download()
    assert count.count == len(items) and count.opaque_id == ack.opaque_id
    assert len(back) == len(items)
    lat0, lon0, _ = sim.home
    assert back[0].x_lat_deg == pytest.approx(lat0, abs=1e-7)  # seq 0 is home
    assert back[0].frame == M.MAV_FRAME_GLOBAL
    for sent, got in zip(items[1:], back[1:], strict=True):
        assert got.command == sent.command and got.seq == sent.seq
        if sent.command == M.MAV_CMD_NAV_WAYPOINT:
            assert (got.x_lat_deg, got.y_lon_deg) == pytest.approx(
                (sent.x_lat_deg, sent.y_lon_deg), abs=0.5e-7
            )  # the wire carries degrees x 1e7 as integers
            assert got.frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT
            assert (got.param1, got.param2, got.param3, got.param4) == (sent.param1, 0, 0, 0)
        elif sent.command == M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE:
            assert got.param1 == CORRIDOR_SCRIPT_ID
            assert (got.param2, got.param3, got.param4) == (sent.param2, sent.param3, sent.param4)
        else:  # DO_CHANGE_SPEED keeps param1..3
            assert (got.param1, got.param2, got.param3, got.param4) == (1, 4.5, -1, 0)
    # the companion's reading of the stored mission: widths survive the round trip
    route = route_from_items(back, default_width_m=5.0)
    assert route.widths_m[:2] == (12.0, 8.0)
    # MISSION_CURRENT carries the same id
    mc = peer.recv("MISSION_CURRENT", 2.0)
    assert mc.mission_id == ack.opaque_id


def test_mission_id_changes_with_each_new_upload():
    sim, peer = make()
    client = MissionClient(peer)
    a = client.upload(mission_items())
    items = mission_items()
    items[-1] = wp(items[-1].seq, lat=37.0004)
    b = client.upload(items)
    assert a.type == b.type == M.MAV_MISSION_ACCEPTED
    assert a.opaque_id != b.opaque_id
    assert sim.stores[0].plan_id == b.opaque_id


@pytest.mark.parametrize(
    "bad,result",
    [
        (MissionItem(seq=1, command=31000), M.MAV_MISSION_UNSUPPORTED),  # unknown command
        (wp(1, lat=91.0), M.MAV_MISSION_INVALID_PARAM5_X),
        (wp(1, lon=-181.0), M.MAV_MISSION_INVALID_PARAM6_Y),
        (wp(1, frame=M.MAV_FRAME_LOCAL_NED), M.MAV_MISSION_UNSUPPORTED_FRAME),
        (wp(1, param1=float("nan")), M.MAV_MISSION_INVALID_PARAM1),
        (wp(1, param2=float("inf")), M.MAV_MISSION_INVALID_PARAM2),
        (MissionItem(seq=1, command=M.MAV_CMD_DO_JUMP, param1=0), M.MAV_MISSION_ERROR),
        (MissionItem(seq=1, command=M.MAV_CMD_DO_JUMP, param1=7), M.MAV_MISSION_ERROR),
    ],
)
def test_bad_items_are_nacked_with_the_right_result(bad, result):
    sim, peer = make()
    ack = MissionClient(peer).upload([wp(0), bad, wp(2)])
    assert ack.type == result
    assert not sim.protocols[0].receiving  # the upload ended there


def test_item_out_of_sequence_is_nacked_and_upload_continues():
    sim, peer = make()
    items = [wp(0), wp(1), wp(2)]
    peer.send(peer.mav.mission_count_encode(1, 1, 3, 0))
    req = peer.recv("MISSION_REQUEST", 1.0)
    assert req.seq == 0
    f = items[2].to_int_fields()
    peer.send(peer.mav.mission_item_int_encode(1, 1, **f))  # seq 2 instead of 0
    ack = peer.recv("MISSION_ACK", 1.0)
    assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE
    assert sim.protocols[0].receiving
    ack = MissionClient(peer).upload(items)  # a fresh MISSION_COUNT restarts it
    assert ack.type == M.MAV_MISSION_ACCEPTED


def test_too_many_items_no_space():
    sim, peer = make(mission_capacity=10)
    peer.send(peer.mav.mission_count_encode(1, 1, 11, 0))
    ack = peer.recv("MISSION_ACK", 1.0)
    assert ack.type == M.MAV_MISSION_NO_SPACE
    assert any("Only 10 items" in s.text for s in sim.status_log)


def test_second_uploader_denied():
    sim, peer = make()
    other = LockstepPeer(sim, "gcs2", sysid=254)
    peer.send(peer.mav.mission_count_encode(1, 1, 2, 0))
    assert peer.recv("MISSION_REQUEST", 1.0) is not None
    other.send(other.mav.mission_count_encode(1, 1, 2, 0))
    ack = other.recv("MISSION_ACK", 1.0)
    assert ack.type == M.MAV_MISSION_DENIED


def test_upload_re_requests_then_times_out():
    sim, peer = make()
    peer.send(peer.mav.mission_count_encode(1, 1, 3, 0))
    t0 = sim.t_s
    ack = peer.recv("MISSION_ACK", 20.0)
    assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    # cancelled after mission_timeout_s (8 s) without an item, simulated time
    assert sim.t_s - t0 == pytest.approx(8.0, abs=0.05)
    requests = [m for m in peer.received if m.get_type() == "MISSION_REQUEST"]
    # first request at once, then one per mission_resend_s (1 s) until the timeout
    assert 7 <= len(requests) <= 9
    assert all(r.seq == 0 for r in requests)


def test_upload_answered_with_float_mission_item_and_download_as_mission_item():
    sim, peer = make()
    items = [wp(0), wp(1, lat=37.00021, lon=-121.99931)]
    peer.send(peer.mav.mission_count_encode(1, 1, 2, 0))
    for _ in range(2):
        req = peer.recv("MISSION_REQUEST", 1.0)
        it = items[req.seq]
        peer.send(
            peer.mav.mission_item_encode(
                1, 1, it.seq, it.frame, it.command, 0, 1, 0, 0, 0, 0, it.x_lat_deg, it.y_lon_deg, 0
            )
        )
    assert peer.recv("MISSION_ACK", 1.0).type == M.MAV_MISSION_ACCEPTED
    peer.send(peer.mav.mission_request_encode(1, 1, 1, 0))
    got = peer.recv("MISSION_ITEM", 1.0)
    # float32 degrees carry about 7 digits: within 1e-5 deg (~1 m) of what was sent
    assert got.x == pytest.approx(37.00021, abs=1e-5) and got.y == pytest.approx(
        -121.99931, abs=1e-5
    )


def test_request_beyond_count_and_request_list_during_upload():
    sim, peer = make()
    peer.send(peer.mav.mission_request_int_encode(1, 1, 5, 0))
    ack = peer.recv("MISSION_ACK", 1.0)
    assert ack.type == M.MAV_MISSION_ERROR
    assert peer.recv("MISSION_COUNT", 0.1) is not None  # ArduPilot tells the real size first
    peer.send(peer.mav.mission_count_encode(1, 1, 2, 0))
    peer.recv("MISSION_REQUEST", 1.0)
    peer.send(peer.mav.mission_request_list_encode(1, 1, 0))
    assert peer.recv("MISSION_ACK", 1.0).type == M.MAV_MISSION_DENIED


def test_fence_and_rally_stored_apart_and_clear_all():
    sim, peer = make(preload_mission=True)
    client = MissionClient(peer)
    fence = [
        MissionItem(
            seq=i,
            command=M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            frame=M.MAV_FRAME_GLOBAL,
            param1=4,
            x_lat_deg=37.0 + 0.001 * (i in (1, 2)),
            y_lon_deg=-122.0 + 0.001 * (i in (2, 3)),
            mission_type=M.MAV_MISSION_TYPE_FENCE,
        )
        for i in range(4)
    ]
    ack = client.upload(fence, mission_type=M.MAV_MISSION_TYPE_FENCE)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == M.MAV_MISSION_TYPE_FENCE
    back, _ = client.download(M.MAV_MISSION_TYPE_FENCE)
    for b, f in zip(back, fence, strict=True):
        assert (b.x_lat_deg, b.y_lon_deg, b.param1) == pytest.approx((f.x_lat_deg, f.y_lon_deg, 4))
    bad = [
        MissionItem(seq=0, command=M.MAV_CMD_NAV_WAYPOINT, mission_type=M.MAV_MISSION_TYPE_FENCE)
    ]
    assert client.upload(bad, M.MAV_MISSION_TYPE_FENCE).type == M.MAV_MISSION_UNSUPPORTED
    assert len(client.download(M.MAV_MISSION_TYPE_FENCE)[0]) == 4  # fence upload is atomic
    mission_count = sim.stores[0].count
    assert mission_count > 1  # the fence did not touch the mission
    mc = peer.recv("MISSION_CURRENT", 2.0)
    assert mc.fence_id == sim.stores[M.MAV_MISSION_TYPE_FENCE].plan_id != 0
    peer.send(peer.mav.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert peer.recv("MISSION_ACK", 1.0).type == M.MAV_MISSION_ACCEPTED
    assert sim.stores[0].count == 0 and sim.stores[M.MAV_MISSION_TYPE_FENCE].count == 0


def test_preloaded_mission_downloads_without_a_ground_station():
    sim, peer = make(preload_mission=True)
    items, count = MissionClient(peer).download()
    route = route_from_items(items, default_width_m=1.0)
    e, n = FRAME.to_enu(list(route.lat_deg), list(route.lon_deg))
    wps = SC.mission.waypoints_m
    assert len(e) == len(wps)
    for (we, wn), x, y in zip(wps, e, n, strict=True):
        assert math.hypot(x - we, y - wn) < 0.02  # 1e-7 deg ~ 1 cm
    assert route.widths_m == SC.mission.widths_m
    assert count.opaque_id == sim.stores[0].plan_id != 0


def test_lossy_link_upload_and_download_succeed_through_retries():
    sim = Simulator(scenario=SC, options=SimOptions(loss=0.3, seed=3))
    peer = LockstepPeer(sim, "gcs")
    peer.run(1.1)
    client = MissionClient(peer)
    items = mission_items()
    ack = client.upload(items)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    back, _ = client.download()
    assert [(b.command, round(b.x_lat_deg, 7)) for b in back[1:]] == [
        (i.command, round(i.x_lat_deg, 7)) for i in items[1:]
    ]
    assert client.resends > 0 and sim.report()["packets_dropped"] > 0


def test_store_item_rules_in_isolation():
    def wire(command, params=(0, 0, 0, 0), x=370000000, y=-1220000000, z=10.0, frame=3):
        return WireItem(0, command, frame, tuple(map(float, params)), x, y, z, 0)

    s, r = store_item(wire(M.MAV_CMD_NAV_WAYPOINT, (2.7, 9, 9, 9), z=10.129))
    assert r == M.MAV_MISSION_ACCEPTED
    assert (s.param1, s.param2, s.z_alt_m) == (2.0, 0.0, 10.12)  # whole seconds, whole cm
    s, r = store_item(wire(M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (9110.0, 7.5, 2.0, 1.0), frame=2))
    assert (s.param1, s.param2, s.param3, s.param4, s.frame, s.x_lat_deg) == (
        9110.0, 7.5, 2.0, 1.0, 0, 0.0)  # fmt: skip
    _, r = store_item(wire(M.MAV_CMD_NAV_WAYPOINT, z=float("nan")))
    assert r == M.MAV_MISSION_INVALID_PARAM7
    s, r = store_item(wire(M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_GLOBAL_INT))
    assert s.frame == M.MAV_FRAME_GLOBAL
