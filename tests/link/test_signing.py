"""MAVLink 2 signing in the codec, the key's sources, and the companion's choice of autopilot.

Codec to codec over bytes (no transport): signed frames are accepted with the
key, unsigned, forged, replayed and stale ones are refused, a forged frame
cannot poison a stream's timestamp. The client is driven against the real
simulator (sysid 1) in lockstep while a second "autopilot" (sysid 7) writes
into the same link.
"""

import hashlib
import math
from pathlib import Path

import pytest

from companion.config import parse_config
from companion.link.client import AutopilotFound, AutopilotLink, LinkParams, MissionDownloaded
from companion.link.codec import Codec, mavlink
from companion.link.signing import (
    READ_ONLY_MESSAGES,
    TICKS_PER_S,
    Signing,
    SigningKey,
    load_key,
    timestamp_from_unix,
)
from companion.link.transport import pipe
from companion.mission.scenario import load_scenario
from companion.settings import SettingsError
from sitl import SimOptions, Simulator

M = mavlink
REPO = Path(__file__).parents[2]
FIG20 = REPO / "configs" / "scenarios" / "paper-fig20.toml"
KEY = SigningKey.from_passphrase("rover field key")
T0 = timestamp_from_unix(1.8e9)


def _setpoint(mav, vx=2.0):
    return mav.set_position_target_local_ned_encode(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, 1511, 0, 0, 0, vx, 0, 0, 0, 0, 0, 0, 0
    )


def _pair(rx_allow=None, tx_key=KEY, rx_key=KEY, tx_ts=T0, rx_ts=T0):
    tx = Codec(255, 190)
    if tx_key is not None:
        tx.enable_signing(Signing(tx_key, timestamp=tx_ts), link_id=3)
    rx = Codec(1, 1)
    if rx_key is not None:
        rx.enable_signing(Signing(rx_key, timestamp=rx_ts, allow_unsigned=rx_allow))
    return tx, rx


# ---------------------------------------------------------------------------- the key


def test_passphrase_is_hashed_like_mavproxy_and_hex_is_the_raw_key():
    assert KEY.secret == hashlib.sha256(b"rover field key").digest()
    raw = bytes(range(32))
    assert SigningKey.from_text(raw.hex() + "\n").secret == raw
    assert SigningKey.from_text("  rover field key\n") == KEY
    with pytest.raises(ValueError):
        SigningKey(b"short")


def test_the_key_never_prints_itself():
    text = repr(KEY) + str(KEY) + repr(Signing(KEY)) + repr(SimOptions(signing_key=KEY))
    assert KEY.secret.hex() not in text and "rover field key" not in text
    assert KEY.fingerprint in repr(KEY)


def test_key_from_env_or_file_and_errors_name_the_field(tmp_path):
    assert load_key(env="K", environ={"K": "rover field key"}) == KEY
    f = tmp_path / "key"
    f.write_text(KEY.secret.hex() + "\n")
    assert load_key(file=str(f)) == KEY
    assert load_key() is None
    with pytest.raises(SettingsError, match=r"link\.signing_key_env: environment variable K "):
        load_key(env="K", environ={})
    with pytest.raises(SettingsError, match=r"link\.signing_key_file: .*missing"):
        load_key(file=str(tmp_path / "missing"))
    with pytest.raises(SettingsError, match="signing_key_env"):
        parse_config({"link": {"signing_key_env": "A", "signing_key_file": "b"}})
    cfg = parse_config({"link": {"signing_key_env": "A", "autopilot_system_id": 1}})
    assert cfg.link.signing_key_env == "A" and cfg.link.autopilot_system_id == 1
    with pytest.raises(SettingsError, match="link.autopilot_system_id"):
        parse_config({"link": {"autopilot_system_id": 256}})


def test_the_link_reads_its_key_from_the_config_and_refuses_a_missing_one(monkeypatch):
    monkeypatch.setenv("TEST_SIGNING_KEY", "rover field key")
    a, _ = pipe()
    link = AutopilotLink(a, params=LinkParams(signing_key_env="TEST_SIGNING_KEY"))
    assert link.signing is not None and link.signing.key == KEY
    monkeypatch.delenv("TEST_SIGNING_KEY")
    with pytest.raises(SettingsError, match="TEST_SIGNING_KEY is not set"):
        AutopilotLink(a, params=LinkParams(signing_key_env="TEST_SIGNING_KEY"))


def test_the_link_counts_the_frames_its_key_refused(monkeypatch):
    # a companion with a key hears an unsigned sender: nothing handled, every frame counted
    monkeypatch.setenv("TEST_SIGNING_KEY", "rover field key")
    a, b = pipe()
    link = AutopilotLink(a, params=LinkParams(signing_key_env="TEST_SIGNING_KEY"))
    plain = Codec(1, 1)
    for _ in range(3):
        b.write(plain.encode(plain.mav.heartbeat_encode(10, 3, 1 | 128, 15, 4)))
    link.update(0.0)
    assert link.counters["rejected_signing"] == 3
    assert link.target_system is None  # the unsigned "autopilot" was not taken


# ---------------------------------------------------------------------------- the codec


def test_signed_frames_round_trip_and_carry_the_signature_block():
    tx, rx = _pair()
    plain = Codec(255, 190).encode(_setpoint(Codec(255, 190).mav))
    frames = [tx.encode(_setpoint(tx.mav, vx=float(i))) for i in range(5)]
    assert all(f[2] & M.MAVLINK_IFLAG_SIGNED for f in frames)
    assert len(frames[0]) == len(plain) + 13
    got = rx.decode(b"".join(frames))
    assert [m.vx for m in got] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert all(m.get_signed() for m in got)
    assert rx.signing.stats["signed_ok"] == 5 and rx.rejected_frames == 0
    # a peer without a key reads signed frames (signing authenticates, it does not hide)
    assert len(Codec(1, 1).decode(tx.encode(_setpoint(tx.mav)))) == 1


def test_unsigned_frames_are_refused_unless_allowed_read_only():
    tx, rx = _pair(tx_key=None, rx_allow=READ_ONLY_MESSAGES.__contains__)
    hb = tx.encode(tx.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    req = tx.encode(tx.mav.param_request_read_encode(1, 1, b"WP_SPEED", -1))
    arm = tx.encode(
        tx.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    )
    sp = tx.encode(_setpoint(tx.mav))
    up = tx.encode(tx.mav.mission_count_encode(1, 1, 3, 0))
    got = rx.decode(hb + arm + sp + up + req)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "PARAM_REQUEST_READ"]
    assert not any(m.get_signed() for m in got)
    assert rx.signing.stats["rejected_unsigned"] == 3 and rx.rejected_frames == 3
    _, strict = _pair()
    assert strict.decode(hb + req) == []


def test_a_wrong_key_is_refused_and_does_not_poison_the_stream():
    rx_sig = Signing(KEY, timestamp=T0)
    rx = Codec(1, 1, signing=rx_sig)
    # a forger on the genuine sender's stream (link 3, 255/190) with a far-future timestamp
    forger = Codec(255, 190, signing=Signing(SigningKey.from_passphrase("guess"), timestamp=T0 * 2))
    forger.mav.signing.link_id = 3
    assert rx.decode(forger.encode(_setpoint(forger.mav))) == []
    assert rx_sig.stats["rejected_bad_signature"] == 1
    # the genuine sender, later, with a normal timestamp, is still accepted
    tx, _ = _pair()
    assert len(rx.decode(tx.encode(_setpoint(tx.mav)))) == 1
    # a frame whose signature bytes were altered: refused, and the next frame is still found
    good = bytearray(tx.encode(_setpoint(tx.mav)))
    bad = bytearray(tx.encode(_setpoint(tx.mav)))
    bad[-1] ^= 0xFF
    after = tx.encode(_setpoint(tx.mav, vx=7.0))
    got = rx.decode(bytes(good + bad + after))
    assert [m.vx for m in got] == [2.0, 7.0]
    assert rx_sig.stats["rejected_bad_signature"] == 2


def test_a_replayed_frame_is_refused_by_its_timestamp():
    tx, rx = _pair()
    first = tx.encode(_setpoint(tx.mav))
    second = tx.encode(_setpoint(tx.mav, vx=3.0))
    assert len(rx.decode(first + second)) == 2
    assert rx.decode(first) == [] and rx.decode(second) == []
    assert rx.signing.stats["rejected_replay"] == 2
    # a receiver that never heard the stream refuses it if it is over a minute old
    _, fresh = _pair(rx_ts=T0 + 61 * TICKS_PER_S)
    assert fresh.decode(first) == []
    assert fresh.signing.stats["rejected_stale"] == 1
    _, recent = _pair(rx_ts=T0 + 30 * TICKS_PER_S)
    assert len(recent.decode(first)) == 1  # within the minute: a new stream is believed


def test_outgoing_timestamps_rise_by_frame_and_with_time():
    sig = Signing(KEY, timestamp=T0)
    c = Codec(1, 191, signing=sig)

    def ts(frame):
        return int.from_bytes(frame[-12:-6], "little")

    a = ts(c.encode(_setpoint(c.mav)))
    b = ts(c.encode(_setpoint(c.mav)))
    sig.advance(T0 + 5 * TICKS_PER_S)
    sig.advance(T0)  # never goes back
    d = ts(c.encode(_setpoint(c.mav)))
    assert (a, b, d) == (T0, T0 + 1, T0 + 5 * TICKS_PER_S)


# ---------------------------------------------------------------------------- one autopilot


class _FakeAutopilot:
    """A second "autopilot" (sysid 7) writing into the companion's link: heartbeats in
    GUIDED and armed, a position 1 km away, a mission of its own."""

    def __init__(self, tr):
        self.tr = tr
        self.codec = Codec(7, 1)
        self.mav = self.codec.mav

    def talk(self, t_s: float) -> None:
        mav, send = self.mav, lambda m: self.tr.write(self.codec.encode(m))
        send(
            mav.heartbeat_encode(
                M.MAV_TYPE_GROUND_ROVER,
                M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED,
                15,
                M.MAV_STATE_ACTIVE,
            )
        )
        send(mav.global_position_int_encode(int(t_s * 1000), 0, 0, 0, 0, 500, 0, 0, 9000))
        send(mav.attitude_encode(int(t_s * 1000), 0, 0, 3.0, 0, 0, 1.0))
        send(M.MAVLink_mission_current_message(0, 5, 0, 0, 0, 0, 0, mission_id=999))
        send(M.MAVLink_mission_count_message(1, 191, 2, 0, opaque_id=999))
        send(mav.home_position_encode(0, 0, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))


def _run_with_intruder(params: LinkParams, intruder_first_s: float):
    """The simulator and a fake second autopilot on one link; the fake talks alone first."""
    sim = Simulator(scenario=load_scenario(FIG20), options=SimOptions(preload_mission=True))
    mine, theirs = pipe("companion")
    link = AutopilotLink(mine, params=params)
    fake = _FakeAutopilot(theirs)  # what it writes, the link reads
    events = []
    t = 0.0
    while t < intruder_first_s:  # the simulator is not attached yet
        fake.talk(t)
        events += link.update(t)
        t += 0.05
    sim.add_endpoint("companion", theirs)
    next_tick = sim.t_s
    while sim.t_s < 6.0:
        sim.step()
        if sim.t_s >= next_tick:
            fake.talk(t + sim.t_s)
            events += link.update(t + sim.t_s)
            next_tick += 0.05
    return sim, link, events


def test_a_configured_autopilot_id_ignores_another_autopilot_heard_first_and_throughout():
    sim, link, events = _run_with_intruder(LinkParams(autopilot_system_id=1), 2.0)
    assert [(e.system_id, e.component_id) for e in events if isinstance(e, AutopilotFound)] == [
        (1, 1)
    ]
    assert link.target_system == 1 and link.codec.system_id == 1
    assert link.counters["ignored_other_autopilot"] > 0
    # the intruder's mode, position, attitude, home and mission were not taken
    assert link.mode != 15 and not link.armed
    home_lat = sim.home[0]
    assert link.position is not None and math.isclose(link.position.lat_deg, home_lat, abs_tol=0.01)
    assert link.attitude is not None and link.attitude.yaw_ned_rad != 3.0
    assert link.home is not None and math.isclose(link.home[0], home_lat, abs_tol=0.01)
    (dl,) = [e for e in events if isinstance(e, MissionDownloaded)]
    assert dl.mission.mission_id == sim.stores[0].plan_id != 999
    assert len(dl.mission.items) == len(sim.mission_items())


def test_without_an_id_the_first_autopilot_heard_is_taken():
    # the default (0) is "first heard": the intruder wins, which is why the id is configurable
    _, link, _ = _run_with_intruder(LinkParams(), 1.0)
    assert link.target_system == 7 and link.mode == 15
