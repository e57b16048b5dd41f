"""The companion's MAVLink client against the real simulator, in lockstep over a pipe.

The simulator (``sitl``) is the autopilot: it has its own mission protocol,
routing and guided-mode handling, so these tests check the client against an
independent implementation of ArduPilot Rover's behaviour, byte for byte.
"""

import math
import sys
from pathlib import Path

import pytest

from companion.link.client import (
    AutopilotFound,
    AutopilotLink,
    CommandAcked,
    LinkParams,
    MissionChanged,
    MissionDownloaded,
    ModeChanged,
    RoverMode,
    ScanReceived,
    StatusTextReceived,
)
from companion.link.codec import mavlink
from companion.link.transport import pipe
from companion.mission.geodesy import LocalFrame
from companion.mission.items import geo_route_from_local, items_from_route, route_from_items
from companion.mission.scenario import load_scenario
from sitl import Mode, SimOptions, Simulator

sys.path.insert(0, str(Path(__file__).parents[1] / "sitl"))
from _sitl_helpers import LockstepPeer, MissionClient  # noqa: E402

REPO = Path(__file__).parents[2]
FIG20 = REPO / "configs" / "scenarios" / "paper-fig20.toml"
CONTROL_DT_S = 0.05


class Rig:
    """A simulator and the companion's link on a pipe, stepped together."""

    def __init__(self, *, loss: float = 0.0, **options):
        self.scenario = load_scenario(FIG20)
        self.sim = Simulator(
            scenario=self.scenario, options=SimOptions(**{"preload_mission": True, **options})
        )
        mine, theirs = pipe("companion")
        self.sim.add_endpoint("companion", theirs, loss=loss)
        self.link = AutopilotLink(mine, params=LinkParams())
        self.events = []

    def run(self, duration_s: float, until=None):
        end = self.sim.t_s + duration_s
        next_tick = self.sim.t_s
        while self.sim.t_s < end:
            self.sim.step()
            if self.sim.t_s >= next_tick:
                new = self.link.update(self.sim.t_s)
                self.events += new
                next_tick += CONTROL_DT_S
                if until is not None and any(until(e) for e in new):
                    return True
        return False

    def of(self, kind):
        return [e for e in self.events if isinstance(e, kind)]


def test_connects_downloads_the_mission_and_reads_the_widths():
    rig = Rig()
    assert rig.run(10.0, until=lambda e: isinstance(e, MissionDownloaded))
    (found,) = rig.of(AutopilotFound)
    assert (found.system_id, found.component_id) == (1, 1)
    mission = rig.of(MissionDownloaded)[0].mission
    assert [it.command for it in mission.items] == [it.command for it in rig.sim.mission_items()]
    route = route_from_items(list(mission.items), default_width_m=5.0)
    assert route.widths_m == rig.scenario.mission.widths_m  # (20, 16, 24) from the file
    assert mission.mission_id != 0
    # the client took the autopilot's system id and speaks as the onboard computer
    assert rig.link.codec.system_id == 1 and rig.link.codec.component_id == 191


def test_download_survives_30_percent_loss_both_ways():
    rig = Rig(loss=0.3)
    assert rig.run(60.0, until=lambda e: isinstance(e, MissionDownloaded))
    mission = rig.of(MissionDownloaded)[0].mission
    assert len(mission.items) == len(rig.sim.mission_items())
    assert rig.link.counters["mission_retries"] > 0  # the loss was real


def test_a_new_upload_is_seen_and_downloaded_again():
    rig = Rig()
    assert rig.run(10.0, until=lambda e: isinstance(e, MissionDownloaded))
    first = rig.link.mission
    gcs = LockstepPeer(rig.sim, name="gcs")
    gcs.heartbeat()
    o = rig.scenario.origin
    local = LocalFrame(o.lat_deg, o.lon_deg)
    new = items_from_route(geo_route_from_local(local, [(0, 0), (50, 0), (50, 60)], [9.0, 7.0]))
    ack = MissionClient(gcs).upload(new)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert rig.run(10.0, until=lambda e: isinstance(e, MissionDownloaded))
    assert rig.of(MissionChanged)
    second = rig.link.mission
    assert second.mission_id != first.mission_id
    assert route_from_items(list(second.items), 5.0).widths_m == (9.0, 7.0)


def test_mode_arm_and_setpoints_drive_the_vehicle_with_the_right_signs():
    rig = Rig()
    assert rig.run(3.0, until=lambda e: isinstance(e, AutopilotFound))
    rig.run(1.5)  # the estimate becomes ready after 1 s
    t = rig.sim.t_s
    rig.link.set_mode(t, RoverMode.GUIDED)
    rig.link.arm(t)
    rig.run(2.0)
    acks = {e.command: e.accepted for e in rig.of(CommandAcked)}
    assert acks[mavlink.MAV_CMD_DO_SET_MODE] and acks[mavlink.MAV_CMD_COMPONENT_ARM_DISARM]
    assert rig.link.in_guided and rig.link.armed
    assert any(e.mode == RoverMode.GUIDED for e in rig.of(ModeChanged))
    assert rig.sim.mode == Mode.GUIDED

    start = rig.sim.truth
    # 3 m/s straight for 4 s, streamed at the control rate
    end = rig.sim.t_s + 4.0
    while rig.sim.t_s < end:
        rig.link.send_velocity_yaw_rate(rig.sim.t_s, 3.0, 0.0)
        rig.run(CONTROL_DT_S)
    mid = rig.sim.truth
    heading = start.heading_rad
    moved = (mid.x_m - start.x_m) * math.cos(heading) + (mid.y_m - start.y_m) * math.sin(heading)
    # 4 s at 3 m/s less the speed lag (tau 0.3 s: about 3 * 0.3 m) and the 3 m/s^2 ramp
    assert moved == pytest.approx(3.0 * 4.0 - 3.0 * 0.3 - 1.5, abs=1.5)
    assert mid.speed_m_s == pytest.approx(3.0, abs=0.2)

    # positive ENU yaw rate = counter-clockwise = turning left
    end = rig.sim.t_s + 2.0
    while rig.sim.t_s < end:
        rig.link.send_velocity_yaw_rate(rig.sim.t_s, 3.0, 0.3)
        rig.run(CONTROL_DT_S)
    turned = math.remainder(rig.sim.truth.heading_rad - mid.heading_rad, 2 * math.pi)
    assert turned == pytest.approx(0.3 * 2.0, abs=0.15)  # 0.6 rad less the steering lag

    # stop streaming: the autopilot's 3 s guided timeout stops the vehicle
    rig.run(6.0)
    assert rig.sim.truth.speed_m_s == pytest.approx(0.0, abs=0.05)
    assert any("stopping" in e.text for e in rig.of(StatusTextReceived))


def test_scans_arrive_as_numbers():
    rig = Rig()
    rig.run(3.0)
    scans = rig.of(ScanReceived)
    assert len(scans) >= 15  # 10 Hz for 2 s after connecting, at least
    s = scans[-1].scan
    assert s.frame == mavlink.MAV_FRAME_BODY_FRD
    assert s.angle_offset_deg == pytest.approx(-60.0)  # fov 120, bisected by the heading
    assert len(s.distances_cm) == 72


def test_long_statustext_is_chunked_and_routed_to_the_ground_station():
    rig = Rig()
    gcs = LockstepPeer(rig.sim, name="gcs")
    gcs.heartbeat()
    rig.run(2.0, until=lambda e: isinstance(e, AutopilotFound))
    text = "companion: no feasible path, " + "obstacle blocks leg 2 " * 4
    rig.link.send_statustext(text.strip())
    rig.run(0.5)
    gcs.poll()
    got = []
    for m in gcs.inbox:
        if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 191:
            got.append((m.id, m.chunk_seq, m.text))
    assert len(got) >= 2 and all(i == got[0][0] != 0 for i, _, _ in got)
    joined = "".join(t for _, _, t in sorted(got, key=lambda g: g[1]))
    assert joined == text.strip()


def test_a_mission_uploaded_during_a_download_is_downloaded_after_it():
    """A download of the old mission under way when a new one is reported starts again."""
    rig = Rig()
    gcs = LockstepPeer(rig.sim, name="gcs")
    gcs.heartbeat()
    # run until the link has the old mission's MISSION_COUNT and is fetching its items
    assert rig.run(
        10.0, until=lambda e: rig.link._download is not None and (rig.link._download.count or 0) > 0
    )
    assert rig.link.downloading and rig.link.mission is None
    o = rig.scenario.origin
    local = LocalFrame(o.lat_deg, o.lon_deg)
    new = items_from_route(geo_route_from_local(local, [(0, 0), (50, 0), (50, 60)], [9.0, 7.0]))
    assert MissionClient(gcs).upload(new).type == mavlink.MAV_MISSION_ACCEPTED  # steps the sim
    new_id = rig.sim.report()["mission_id"]
    assert rig.run(
        10.0, until=lambda e: isinstance(e, MissionDownloaded) and e.mission.mission_id == new_id
    )
    assert rig.link.counters["mission_download_restarts"] == 1
    assert len(rig.of(MissionDownloaded)) == 1  # the old one was not finished
    held = rig.link.mission
    assert [it.command for it in held.items] == [it.command for it in rig.sim.mission_items()]
    assert route_from_items(list(held.items), 5.0).widths_m == (9.0, 7.0)
    assert rig.link.mission_up_to_date


def test_a_vehicle_with_home_only_is_not_downloaded_again_and_again():
    rig = Rig(preload_mission=False)  # a fresh vehicle lists home only
    rig.run(8.0)
    downloads = rig.of(MissionDownloaded)
    assert downloads and all(len(e.mission.items) == 1 for e in downloads)
    assert len(downloads) == 1  # MISSION_CURRENT.total 0xFFFF is no mission, not a change
    assert rig.link.mission_up_to_date


def test_an_autopilot_without_mission_ids_is_compared_by_item_count():
    """MISSION_CURRENT.mission_id 0 (no id reported): the held mission is the one
    reported while ``total`` matches its item count, and a new count is a change."""
    from companion.link.codec import Codec

    rig = Rig()
    assert rig.run(10.0, until=lambda e: isinstance(e, MissionDownloaded))
    n = len(rig.link.mission.items) - 1  # MISSION_CURRENT.total leaves home out
    autopilot = Codec(1, 1)
    t_s = rig.sim.t_s

    def report(total: int) -> list:
        nonlocal t_s
        msg = autopilot.mav.mission_current_encode(0, total, mavlink.MISSION_STATE_ACTIVE, 1)
        rig.link.transport.peer.write(autopilot.encode(msg))  # mission_id left 0
        t_s += CONTROL_DT_S
        return rig.link.update(t_s)

    assert not [e for e in report(n) if isinstance(e, MissionChanged)]
    assert rig.link.mission_up_to_date
    assert [e for e in report(n + 1) if isinstance(e, MissionChanged)]
    assert not rig.link.mission_up_to_date
