"""Uploading fence items and setting parameters with the companion's link, against the simulator."""

import sys
from pathlib import Path

import pytest

from companion.link.client import (
    AutopilotLink,
    LinkParams,
    MissionUploaded,
    ParamRequest,
    ParamSetDone,
)
from companion.link.codec import Codec
from companion.link.codec import mavlink as M
from companion.link.transport import pipe
from companion.mission.items import MissionItem

sys.path.insert(0, str(Path(__file__).parent))
from test_client import Rig  # noqa: E402


def _square(sim, half_m=20.0, command=M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION):
    x0, y0 = sim.vehicle.x_m, sim.vehicle.y_m
    out = []
    for i, (dx, dy) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
        lat, lon, _ = sim.frame.to_geodetic(x0 + dx * half_m, y0 + dy * half_m)
        out.append(
            MissionItem(
                seq=i,
                command=command,
                frame=M.MAV_FRAME_GLOBAL,
                param1=4.0,
                x_lat_deg=float(lat),
                y_lon_deg=float(lon),
            )  # fmt: skip
        )
    return out


@pytest.mark.parametrize("loss", [0.0, 0.3])
def test_fence_upload_stores_every_item(loss):
    rig = Rig(loss=loss, seed=5)
    items = _square(rig.sim)
    rig.link.upload_mission(items, M.MAV_MISSION_TYPE_FENCE)
    assert rig.run(60.0, until=lambda e: isinstance(e, MissionUploaded))
    (done,) = rig.of(MissionUploaded)
    assert done.accepted and done.count == 4 and done.mission_type == M.MAV_MISSION_TYPE_FENCE
    stored = rig.sim.mission_items(M.MAV_MISSION_TYPE_FENCE)
    got = [v for s in stored for v in (s.x_lat_deg, s.y_lon_deg)]
    assert got == pytest.approx([v for i in items for v in (i.x_lat_deg, i.y_lon_deg)], abs=1.5e-7)
    assert rig.sim.report()["packets_dropped"] > 0 if loss else done.resends == 0


def test_refused_upload_and_no_answer_are_reported():
    rig = Rig()
    bad = _square(rig.sim, command=M.MAV_CMD_NAV_WAYPOINT)  # not a fence item
    rig.link.upload_mission(bad, M.MAV_MISSION_TYPE_FENCE)
    assert rig.run(10.0, until=lambda e: isinstance(e, MissionUploaded))
    (done,) = rig.of(MissionUploaded)
    assert not done.accepted and done.reason == "refused: MAV_MISSION_UNSUPPORTED"
    assert rig.sim.stores[M.MAV_MISSION_TYPE_FENCE].count == 0  # atomic: nothing kept


def test_an_autopilot_that_never_answers_the_upload_is_reported():
    """A vehicle that heartbeats but has no fence protocol (a real peer, not the sim)."""
    mine, theirs = pipe("companion")
    vehicle = Codec(1, 1)
    link = AutopilotLink(mine, params=LinkParams(mission_timeout_s=0.5, mission_retries=3))
    link.upload_mission([MissionItem(seq=0, command=M.MAV_CMD_NAV_FENCE_RETURN_POINT)], 1)
    events, counts = [], 0
    for k in range(200):  # 10 s at 20 Hz
        t = k * 0.05
        if k % 20 == 0:
            hb = vehicle.mav.heartbeat_encode(
                M.MAV_TYPE_GROUND_ROVER, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3
            )
            theirs.write(vehicle.encode(hb))
        events += link.update(t)
        for chunk in theirs.read():
            counts += sum(m.get_type() == "MISSION_COUNT" for m in vehicle.decode(chunk))
    (done,) = [e for e in events if isinstance(e, MissionUploaded)]
    assert not done.accepted and done.reason == "no answer to MISSION_COUNT after 3 retries"
    assert counts == 4 and done.resends == 3


def test_param_set_echo_refusal_and_read_modify_write():
    rig = Rig()
    rig.link.set_params(
        [
            ParamRequest("FENCE_ACTION", 2.0),
            ParamRequest("FENCE_ACTION", 99.0),  # out of range: the autopilot keeps 2
            ParamRequest("AVOID_ENABLE", lambda v: float(int(v) | 4)),
        ]
    )
    assert rig.run(10.0, until=lambda e: isinstance(e, ParamSetDone) and e.name == "AVOID_ENABLE")
    a, b, c = rig.of(ParamSetDone)
    assert (a.name, a.value, a.accepted, a.previous) == ("FENCE_ACTION", 2.0, True, None)
    assert not b.accepted and b.reason == "the autopilot kept 2"
    assert (c.value, c.accepted, c.previous) == (7.0, True, 3.0)
    assert rig.sim.params["FENCE_ACTION"] == 2 and rig.sim.params["AVOID_ENABLE"] == 7
