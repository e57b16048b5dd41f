"""MAVLink codec: round trips, robustness to garbage, and the extension fields."""

import random

from companion.link.codec import Codec, decode_param_id, frame_length, mavlink


def _heartbeat(codec: Codec) -> bytes:
    msg = codec.mav.heartbeat_encode(
        mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 15, 4
    )
    return codec.encode(msg)


def test_round_trip_is_mavlink2_with_ids_and_sequence():
    a, b = Codec(1, 1), Codec(1, 191)
    frames = [_heartbeat(a) for _ in range(3)]
    assert all(f[0] == 0xFD for f in frames)  # MAVLink 2 magic
    msgs = b.decode(b"".join(frames))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] * 3
    assert [m.get_seq() for m in msgs] == [0, 1, 2]
    assert msgs[0].get_srcSystem() == 1 and msgs[0].get_srcComponent() == 1
    assert msgs[0].custom_mode == 15


def test_split_frames_are_reassembled():
    a, b = Codec(1, 1), Codec(1, 191)
    f = _heartbeat(a)
    assert b.decode(f[:7]) == []
    assert [m.get_type() for m in b.decode(f[7:])] == ["HEARTBEAT"]


def test_bad_crc_and_garbage_are_dropped_and_counted():
    a, b = Codec(1, 1), Codec(1, 191)
    good = _heartbeat(a)
    bad = bytearray(_heartbeat(a))
    bad[-1] ^= 0xFF
    msgs = b.decode(bytes(bad) + b"\x00\x01garbage" + good)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert b.bad_frames >= 1


def test_random_datagrams_never_raise_and_hide_no_frame():
    rng = random.Random(1)
    b = Codec(1, 191)
    a = Codec(1, 1)
    found = 0
    for i in range(300):
        blob = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        # every third datagram carries a good frame behind the garbage
        tail = _heartbeat(a) if i % 3 == 0 else b""
        found += len(b.decode(blob + tail, end_of_datagram=True))
    assert found >= 100  # 300 / 3 good frames, none lost (random junk rarely decodes)
    assert b.bad_frames > 0


def test_stream_garbage_resyncs_once_enough_bytes_arrive():
    a, b = Codec(1, 1), Codec(1, 191)
    # a fake v2 header claiming a 255-byte payload swallows what follows, until the
    # claimed length has arrived; then the parser re-scans from the next byte.
    fake = bytes([0xFD, 255, 0, 0, 0, 1, 1, 0, 0, 0])
    good = [_heartbeat(a) for _ in range(20)]
    got = b.decode(fake + good[0])
    got += b.decode(b"".join(good[1:]))
    assert [m.get_seq() for m in got] == list(range(20))


def test_corrupt_frame_does_not_swallow_the_next():
    a, b = Codec(1, 1), Codec(1, 191)
    first = bytearray(_heartbeat(a))
    first[12] ^= 0x55  # payload byte: CRC fails
    second = _heartbeat(a)
    got = b.decode(bytes(first) + second)
    assert [m.get_seq() for m in got] == [1]


def test_unknown_message_ids_are_dropped_or_kept():
    a = Codec(1, 1)
    frame = bytearray(_heartbeat(a))
    # Forge an unknown message id (0xABCDE) with a consistent header; the CRC cannot
    # be checked for an unknown id, so the parser reports it as unknown.
    frame[7:10] = (0xABCDE).to_bytes(3, "little")
    drop, keep = Codec(1, 191), Codec(1, 191, keep_unknown=True)
    assert drop.decode(bytes(frame)) == []
    assert drop.unknown_frames == 1
    kept = keep.decode(bytes(frame))
    assert len(kept) == 1 and kept[0].get_type().startswith("UNKNOWN")
    assert bytes(kept[0].get_msgbuf()) == bytes(frame)


def test_mission_current_carries_mission_id():
    a, b = Codec(1, 1), Codec(255, 190)
    m = a.mav.mission_current_encode(3, 7, mavlink.MISSION_STATE_ACTIVE, 1)
    m.mission_id = 0xDEADBEEF
    (r,) = b.decode(a.encode(m))
    assert (r.seq, r.total, r.mission_id, r.fence_id) == (3, 7, 0xDEADBEEF, 0)


def test_mission_count_and_ack_carry_opaque_id():
    a, b = Codec(1, 1), Codec(255, 190)
    cnt = mavlink.MAVLink_mission_count_message(255, 190, 12, 0, opaque_id=77)
    ack = a.mav.mission_ack_encode(255, 190, mavlink.MAV_MISSION_ACCEPTED, 0)
    ack.opaque_id = 78
    r1, r2 = b.decode(a.encode(cnt) + a.encode(ack))
    assert (r1.count, r1.target_component, r1.opaque_id) == (12, 190, 77)
    assert (r2.type, r2.opaque_id) == (mavlink.MAV_MISSION_ACCEPTED, 78)


def test_frames_without_extension_decode_with_zeros():
    a, b = Codec(1, 1), Codec(255, 190)
    # MAVLink 2 trims trailing zero bytes: an id of 0 sends no extension bytes at all.
    frame = a.encode(a.mav.mission_current_encode(1, 2, 0, 0))
    assert frame[1] <= 6  # payload length: seq, total, state, mode at most
    (r,) = b.decode(frame)
    assert r.mission_id == 0


def test_frame_length_reads_v2_v1_and_signed_headers():
    f = _heartbeat(Codec(1, 1))
    assert frame_length(f, 0) == len(f)  # 10 header + 9 payload + 2 CRC
    assert frame_length(b"xx" + f, 2) == len(f)
    signed = bytearray(f)
    signed[2] |= mavlink.MAVLINK_IFLAG_SIGNED
    assert frame_length(signed, 0) == len(f) + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
    assert frame_length(bytes([0xFE, 9]), 0) == 6 + 9 + 2  # MAVLink 1
    assert frame_length(f[:2], 0) == 0  # v2 flags not there yet
    assert frame_length(b"\x00" + f, 0) == 0  # not a marker


def test_decode_param_id_strips_the_nul_padding():
    assert decode_param_id(b"FENCE_ENABLE\x00\x00\x00\x00") == "FENCE_ENABLE"
    assert decode_param_id("WP_SPEED\x00junk") == "WP_SPEED"
    assert decode_param_id(bytearray(b"A" * 16)) == "A" * 16
