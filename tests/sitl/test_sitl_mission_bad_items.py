"""The simulator's mission upload against duplicated and out-of-order items.

As the mission protocol says: an item other than the one requested is answered
``MAV_MISSION_INVALID_SEQUENCE`` (the upload goes on, waiting for the requested
one); the repeat of the item just stored is ignored and the next re-requested
(a tolerance ArduPilot lacks, harmless to a client that follows the spec).
"""

from _sitl_helpers import LockstepPeer, scenario

from companion.link.codec import mavlink as M
from companion.mission.items import MissionItem
from sitl import SimOptions, Simulator

SC = scenario("paper-fig20")


def _wp(seq):
    return MissionItem(
        seq=seq,
        command=M.MAV_CMD_NAV_WAYPOINT,
        frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        x_lat_deg=37.0003 + 1e-4 * seq,
        y_lon_deg=-121.9995,
    )


def _send(peer, item):
    peer.send(peer.mav.mission_item_int_encode(1, 1, **item.to_int_fields()))


def test_duplicates_and_items_out_of_order_during_an_upload():
    sim = Simulator(scenario=SC, options=SimOptions())
    peer = LockstepPeer(sim, "gcs")
    peer.run(1.1)
    items = [_wp(i) for i in range(4)]
    peer.send(peer.mav.mission_count_encode(1, 1, 4, 0))
    assert peer.recv("MISSION_REQUEST", 1.0).seq == 0
    _send(peer, items[0])
    assert peer.recv("MISSION_REQUEST", 1.0).seq == 1
    _send(peer, items[0])  # the repeat of the item just stored: re-requested at once
    assert peer.recv("MISSION_REQUEST", 1.0).seq == 1
    _send(peer, items[1])
    assert peer.recv("MISSION_REQUEST", 1.0).seq == 2
    for wrong in (items[0], items[3]):  # an older duplicate, an item ahead
        _send(peer, wrong)
        ack = peer.recv("MISSION_ACK", 1.0)
        assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE
        assert sim.protocols[0].receiving  # the upload goes on
    for i in (2, 3):
        _send(peer, items[i])
        if i < 3:
            assert peer.recv("MISSION_REQUEST", 1.0).seq == i + 1
    assert peer.recv("MISSION_ACK", 1.0).type == M.MAV_MISSION_ACCEPTED
    stored = sim.mission_items()
    assert [round(it.x_lat_deg, 4) for it in stored[1:]] == [
        round(it.x_lat_deg, 4) for it in items[1:]
    ]
