"""Link outages (``SimOptions.link_outages_s``, ``--link-outage START:DURATION``).

During an outage the silenced endpoints (default: the one named ``companion``) hear
nothing (a command sent is neither acted on nor acknowledged) and are sent nothing
(no HEARTBEAT either); the other endpoints go on as before.
"""

import pytest
from _sitl_helpers import LockstepPeer, M, arm, scenario

from companion.settings import SettingsError
from sitl import SimOptions, Simulator
from sitl.__main__ import _dropouts, build_parser


def _rig(**options):
    sim = Simulator(scenario=scenario(), options=SimOptions(**options))
    return sim, LockstepPeer(sim, name="companion"), LockstepPeer(sim, name="gcs")


def _seen(sim, peers, until_s: float) -> list[dict]:
    seen = [{} for _ in peers]
    while sim.t_s < until_s - 1e-9:
        sim.step()
        for peer, got in zip(peers, seen, strict=True):
            peer.poll()
            for m in peer.inbox:
                got.setdefault(m.get_type(), []).append(sim.t_s)
            peer.inbox.clear()
    return seen


def test_the_companion_link_is_silent_inside_an_outage_and_the_gcs_link_is_not():
    sim, comp, gcs = _rig(link_outages_s=((2.0, 3.0),))
    seen_comp, seen_gcs = _seen(sim, (comp, gcs), 7.0)
    hb = seen_comp["HEARTBEAT"]
    assert not [t for t in hb if 2.0 <= t < 5.0]  # no heartbeat for 3 s
    assert [t for t in hb if t < 2.0] and [t for t in hb if 5.0 <= t < 7.0]
    assert not [t for k in seen_comp.values() for t in k if 2.0 <= t < 5.0]  # nothing at all
    assert len([t for t in seen_gcs["HEARTBEAT"] if 2.0 <= t < 5.0]) == 3  # 1 Hz goes on
    assert sim.report()["packets_muted"] > 0


def test_nothing_sent_during_an_outage_is_heard():
    sim, comp, gcs = _rig(link_outages_s=((2.0, 3.0),))
    _seen(sim, (comp, gcs), 2.5)
    assert arm(comp, True) is None  # no COMMAND_ACK: lost (the peer waits 5 s, to 7.5 s)
    assert not sim.armed and sim.t_s > 5.0  # and not acted on after the outage either
    ack = arm(gcs, True)  # the same command from the ground station is
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED and sim.armed


def test_every_endpoint_when_the_list_is_empty():
    sim, comp, gcs = _rig(link_outages_s=((2.0, 1.0),), link_outage_endpoints=())
    seen_comp, seen_gcs = _seen(sim, (comp, gcs), 4.0)
    for seen in (seen_comp, seen_gcs):
        assert not [t for k in seen.values() for t in k if 2.0 <= t < 3.0]
        assert [t for t in seen["HEARTBEAT"] if 3.0 <= t < 4.0]


def test_the_cli_flags_parse_and_refuse_bad_values():
    args = build_parser().parse_args(
        ["--scenario", "x.toml", "--link-outage", "12:4", "--link-outage-endpoint", "gcs"]
    )
    assert _dropouts(args.link_outage, "link_outage") == ((12.0, 4.0),)
    assert args.link_outage_endpoint == ["gcs"]
    with pytest.raises(SettingsError, match="link_outage"):
        _dropouts(["12"], "link_outage")
    with pytest.raises(SettingsError, match="link_outages_s"):
        SimOptions(link_outages_s=((1.0, -2.0),))
    assert "--link-outage" in build_parser().format_help()


def test_an_outage_on_a_stream_link_counts_the_frames_not_the_reads():
    """TCP delivers several frames in one read: each one lost is counted, and a frame
    split across reads once."""
    import time

    from companion.link.codec import Codec, frame_length
    from companion.link.transport import TcpServerTransport, TcpTransport
    from sitl.link import Endpoint

    server = TcpServerTransport("127.0.0.1", 0)
    client = None
    try:
        port = server.server.getsockname()[1]
        client = TcpTransport("127.0.0.1", port)
        ep = Endpoint("companion", server, {})
        assert ep.datagram is False
        ep.muted = True
        gcs = Codec(255, 190)
        frames = b"".join(
            gcs.encode(gcs.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            for _ in range(5)
        )

        def _read_until(done) -> list:
            got, deadline = [], time.monotonic() + 10.0
            while not done(got) and time.monotonic() < deadline:
                got.extend(ep.receive())
                time.sleep(0.01)
            return got

        cut = len(frames) // 2  # the third frame split across two writes
        client.write(frames[:cut])
        _read_until(lambda _got: ep.packets_muted >= 2)
        client.write(frames[cut:])
        assert _read_until(lambda _got: ep.packets_muted >= 5) == []  # none heard
        assert ep.packets_muted == 5
        ep.muted = False
        client.write(frames[: frame_length(frames, 0)])  # one frame after the outage: heard
        assert [m.get_type() for m in _read_until(lambda got: got)] == ["HEARTBEAT"]
        assert ep.packets_muted == 5 and ep.packets_in == 1
    finally:
        if client is not None:
            client.close()
        server.close()
