"""MAVLink 2 signing between the companion and the simulator, in lockstep over pipes.

Both hold the same key. An attacker without it writes into the companion's
own link (the same port) and on the ground-station link: arm, disarm, mode
changes (COMMAND_LONG and SET_MODE), setpoints, a mission upload, clear and
set-current, a parameter write, stream-rate changes. None of it is obeyed;
the companion's signed commands and setpoints are. Signed frames captured
from the companion and replayed later are refused by their timestamps, by
the same simulator and by a restarted one.
"""

import sys
from pathlib import Path

from companion.link.client import AutopilotLink, CommandAcked, LinkParams, MissionDownloaded
from companion.link.codec import Codec, mavlink
from companion.link.signing import SigningKey, timestamp_from_unix
from companion.link.transport import pipe
from sitl import Mode, SimOptions, Simulator

sys.path.insert(0, str(Path(__file__).parent))
from _sitl_helpers import (  # noqa: E402
    LockstepPeer,
    MissionClient,
    Peer,
    command_long,
    scenario,
    velocity_yaw_rate,
)

M = mavlink
KEY = SigningKey.from_passphrase("correct horse battery staple")
UNIX0_S = 1.8e9  # the wall clock at t = 0 of these runs
CONTROL_DT_S = 0.05


class Recorder:
    """A transport that keeps a copy of every frame written (to replay them later)."""

    def __init__(self, inner):
        self.inner = inner
        self.datagram = True
        self.sent: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.sent.append(bytes(data))
        self.inner.write(data)

    def read(self):
        return self.inner.read()

    def close(self):
        self.inner.close()


def frames_of(frames: list[bytes], kind: str, cond=lambda m: True) -> list[bytes]:
    out = []
    for f in frames:
        msgs = Codec(1, 1).decode(f, end_of_datagram=True)
        if msgs and msgs[0].get_type() == kind and cond(msgs[0]):
            out.append(f)
    return out


class Rig:
    """A signing simulator; the signing companion link; an attacker on the companion's link."""

    def __init__(self, **options):
        opts = {"signing_key": KEY, "signing_timestamp": timestamp_from_unix(UNIX0_S)}
        opts.update(options)
        self.sim = Simulator(scenario=scenario(), options=SimOptions(preload_mission=True, **opts))
        mine, theirs = pipe("companion")
        self.sim.add_endpoint("companion", theirs)
        self.wire = Recorder(mine)
        self.link = AutopilotLink(
            self.wire, params=LinkParams(), signing_key=KEY, signing_unix_s=UNIX0_S
        )
        # same port as the companion: writes into the companion's end of the link
        self.intruder = Peer(mine, sysid=255, compid=190)
        self.spoofer = Peer(mine, sysid=1, compid=191)  # claims the companion's own ids
        self.events = []

    def run(self, duration_s: float, each=None):
        end = self.sim.t_s + duration_s
        next_tick = self.sim.t_s
        while self.sim.t_s < end - 1e-9:
            self.sim.step()
            if self.sim.t_s >= next_tick - 1e-9:
                if each is not None:
                    each(self.sim.t_s)
                self.events += self.link.update(self.sim.t_s)
                next_tick += CONTROL_DT_S

    def acked(self, command: int) -> bool:
        return any(
            isinstance(e, CommandAcked) and e.command == command and e.accepted for e in self.events
        )


def attack(peer: Peer, sim: Simulator, vx: float = 3.0) -> None:
    """Everything that would move the rover, change its mode or replace its mission."""
    mav = peer.mav
    command_long(peer, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    command_long(peer, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.GUIDED)
    peer.send(mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(Mode.AUTO)))
    velocity_yaw_rate(peer, vx, 0.0, 0.5)
    peer.send(mav.mission_count_encode(1, 1, 2, 0))
    for seq, it in enumerate(sim.mission_items()[:2]):
        f = it.to_int_fields()
        f.update(seq=seq, x=f["x"] + 100000, mission_type=0)
        peer.send(mav.mission_item_int_encode(1, 1, **f))
    peer.send(mav.mission_clear_all_encode(1, 1, 0))
    peer.send(mav.mission_set_current_encode(1, 1, 2))
    peer.send(mav.param_set_encode(1, 1, b"WP_SPEED", 0.5, M.MAV_PARAM_TYPE_REAL32))
    peer.send(mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 0, 0))
    command_long(peer, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1)


def state(sim: Simulator):
    return (
        sim.mode,
        sim.armed,
        sim.stores[0].plan_id,
        [it.to_int_fields() for it in sim.mission_items()],
        sim.params["WP_SPEED"],
        dict(sim.endpoints["companion"].intervals_s),
        sim.mission_current,
    )


def test_only_the_signed_companion_moves_the_rover():
    rig = Rig()
    sim = rig.sim
    gcs = LockstepPeer(sim, "gcs")  # an attacker on the ground-station link, reading too
    rig.run(3.0)
    assert any(isinstance(e, MissionDownloaded) for e in rig.events)
    assert sim.ready and sim.mode == Mode.MANUAL
    before, start = state(sim), sim.truth

    # 1. disarmed, MANUAL: arm, mode, setpoints, mission upload/clear, param, streams
    rig.run(2.0, each=lambda t: (attack(rig.intruder, sim), attack(rig.spoofer, sim)))
    for _ in range(20):
        attack(gcs, sim)
        gcs.run(0.1)
    assert state(sim) == before
    assert (sim.truth.x_m, sim.truth.y_m) == (start.x_m, start.y_m)
    assert sim.setpoints_accepted == 0 and sim.setpoints_ignored == 0
    # the attacker heard no answer: no COMMAND_ACK, no MISSION_REQUEST, no PARAM_VALUE
    answers = {"COMMAND_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT", "PARAM_VALUE"}
    assert not [m for m in gcs.received if m.get_type() in answers]
    assert (255, 190) not in sim.routes  # unsigned traffic is not routed either
    stats = sim.report()["signing"]
    assert stats["rejected_unsigned"] > 100 and stats["signed_ok"] > 10
    assert sim.handler_errors == 0

    # 2. the companion (signed) arms and takes GUIDED; the attacker streams setpoints,
    #    disarms and asks for HOLD: the rover stays still, armed, in GUIDED
    t = sim.t_s
    rig.link.set_mode(t, 15)
    rig.link.arm(t)
    rig.run(1.0)
    assert rig.acked(M.MAV_CMD_DO_SET_MODE) and rig.acked(M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert sim.mode == Mode.GUIDED and sim.armed

    def hostile(_t):
        velocity_yaw_rate(rig.intruder, 3.0, 0.0, 0.0)
        velocity_yaw_rate(rig.spoofer, 3.0, 0.0, 0.0)
        command_long(rig.intruder, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)  # forced
        command_long(rig.spoofer, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)

    still = sim.truth
    rig.run(2.0, each=hostile)
    assert sim.mode == Mode.GUIDED and sim.armed
    assert abs(sim.truth.x_m - still.x_m) < 1e-9 and abs(sim.truth.y_m - still.y_m) < 1e-9
    assert sim.setpoints_accepted == 0

    # 3. the companion's signed setpoints drive it
    rig.run(2.0, each=lambda t: rig.link.send_velocity_yaw_rate(t, 2.0, 0.0))
    assert sim.setpoints_accepted >= 35
    moved = ((sim.truth.x_m - still.x_m) ** 2 + (sim.truth.y_m - still.y_m) ** 2) ** 0.5
    assert moved > 2.0
    assert state(sim)[2:] == before[2:]  # mission, params, streams: untouched throughout
    assert sim.report()["signing"]["rejected_bad_signature"] == 0


def test_replayed_signed_setpoints_and_commands_are_refused():
    rig = Rig()
    sim = rig.sim
    rig.run(3.0)
    rig.link.set_mode(sim.t_s, 15)
    rig.link.arm(sim.t_s)
    rig.run(1.0)
    rig.run(2.0, each=lambda t: rig.link.send_velocity_yaw_rate(t, 2.0, 0.0))
    assert sim.armed and sim.setpoints_accepted >= 35
    captured = frames_of(rig.wire.sent, "SET_POSITION_TARGET_LOCAL_NED")
    arm_frames = frames_of(
        rig.wire.sent,
        "COMMAND_LONG",
        lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 1.0,
    )
    assert len(captured) >= 35 and arm_frames
    # the companion falls silent; the guided timeout (3 s) stops the rover
    rig.run(6.0)
    assert sim.truth.speed_m_s < 1e-3
    accepted, still = sim.setpoints_accepted, sim.truth

    # replay the captured setpoints at 20 Hz for 2 s
    replays = iter(captured)
    rig.run(2.0, each=lambda _t: rig.intruder.send_raw(next(replays)))
    assert sim.setpoints_accepted == accepted
    assert abs(sim.truth.x_m - still.x_m) < 0.01 and sim.truth.speed_m_s < 1e-3
    assert sim.report()["signing"]["rejected_replay"] >= 39

    # the companion disarms (signed); a replay of its signed ARM command is refused
    rig.link.arm(sim.t_s, False)
    rig.run(1.0)
    assert not sim.armed
    for f in arm_frames * 3:
        rig.intruder.send_raw(f)
        rig.run(0.1)
    assert not sim.armed

    # a restarted autopilot (its clock 2 minutes on) has no record of the stream:
    # the frames are refused as more than a minute old
    sim2 = Simulator(
        scenario=scenario(),
        options=SimOptions(
            preload_mission=True,
            mode=Mode.GUIDED,
            signing_key=KEY,
            signing_timestamp=timestamp_from_unix(UNIX0_S + 120.0),
        ),
    )
    mine2, theirs2 = pipe("companion")
    sim2.add_endpoint("companion", theirs2)
    sim2.run(1.5)
    for f in arm_frames + captured:
        mine2.write(f)
        sim2.step()
    assert not sim2.armed and sim2.setpoints_accepted == 0
    assert sim2.report()["signing"]["rejected_stale"] == len(arm_frames) + len(captured)


def test_read_only_traffic_without_the_key_is_answered_unless_refused():
    sim = Simulator(
        scenario=scenario(),
        options=SimOptions(preload_mission=True, signing_key=KEY, signing_timestamp=1),
    )
    gcs = LockstepPeer(sim, "gcs")
    gcs.run(0.5)
    items, _ = MissionClient(gcs, timeout_s=0.5, retries=3).download()
    assert len(items) == len(sim.mission_items())
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"WP_SPEED", -1))
    assert gcs.recv("PARAM_VALUE", 1.0) is not None
    assert all(m.get_signed() is False for m in gcs.received)  # no key: not checked here
    assert any(len(m.get_msgbuf()) > 13 and m.get_msgbuf()[2] & 1 for m in gcs.received)

    strict = Simulator(
        scenario=scenario(),
        options=SimOptions(
            preload_mission=True, signing_key=KEY, signing_allow_unsigned_reads=False
        ),
    )
    peer = LockstepPeer(strict, "gcs")
    peer.send(peer.mav.mission_request_list_encode(1, 1, 0))
    peer.send(peer.mav.param_request_read_encode(1, 1, b"WP_SPEED", -1))
    assert peer.recv(("MISSION_COUNT", "PARAM_VALUE"), 1.0) is None
    assert strict.report()["signing"]["rejected_unsigned"] == 2


def test_a_ground_station_with_the_key_keeps_full_control_and_a_wrong_key_none():
    sim = Simulator(
        scenario=scenario(),
        options=SimOptions(preload_mission=True, signing_key=KEY, signing_timestamp=1),
    )
    from companion.link.signing import Signing

    wrong = LockstepPeer(sim, "wrong")
    wrong.codec.enable_signing(Signing(SigningKey.from_passphrase("guess"), timestamp=10**12))
    good = LockstepPeer(sim, "gcs")
    good.codec.enable_signing(Signing(KEY, timestamp=10**12))
    good.run(1.5)
    command_long(wrong, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    wrong.run(0.5)
    assert not sim.armed and sim.report()["signing"]["rejected_bad_signature"] == 1
    items = sim.mission_items()[:3]
    ack = MissionClient(good, timeout_s=0.5).upload(items)
    assert ack.type == M.MAV_MISSION_ACCEPTED and len(sim.mission_items()) == 3
    command_long(good, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert good.recv("COMMAND_ACK", 1.0).result == M.MAV_RESULT_ACCEPTED and sim.armed
