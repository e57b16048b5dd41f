"""GPS dropouts (``SimOptions.gps_dropouts_s``, ``--gps-dropout START:DURATION``)."""

import pytest
from _sitl_helpers import LockstepPeer, scenario

from companion.settings import SettingsError
from sitl import SimOptions, Simulator
from sitl.__main__ import _dropouts, build_parser

POSITION = ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "LOCAL_POSITION_NED")


def _times(dropouts):
    sim = Simulator(scenario=scenario(), options=SimOptions(gps_dropouts_s=dropouts))
    peer = LockstepPeer(sim)
    seen = {}
    while sim.t_s < 6.0 - 1e-9:
        sim.step()
        peer.poll()
        for m in peer.inbox:
            seen.setdefault(m.get_type(), []).append(sim.t_s)
        peer.inbox.clear()
    return sim, seen


def test_no_position_message_and_no_new_fix_inside_a_dropout():
    sim, seen = _times(((2.0, 1.5),))
    for kind in POSITION:
        t = seen[kind]
        assert not [x for x in t if 2.0 + 0.011 <= x < 3.5], kind  # (one physics step slack)
        assert [x for x in t if 1.0 < x < 2.0] and [x for x in t if 3.5 <= x < 6.0], kind
    # the rest of the telemetry goes on: ATTITUDE at 20 Hz through the dropout
    assert len([x for x in seen["ATTITUDE"] if 2.0 <= x < 3.5]) >= 29  # 1.5 s x 20 Hz - 1
    # fixes: 10 Hz from ready (1 s) to 6 s, less the 1.5 s without: about 35
    assert 33 <= sim.fixes_published <= 37


def test_without_dropouts_positions_flow_throughout():
    _, seen = _times(())
    t = seen["GLOBAL_POSITION_INT"]
    assert len([x for x in t if 2.0 <= x < 3.5]) >= 14  # 10 Hz x 1.5 s - 1


def test_the_cli_flag_parses_repeated_pairs_and_refuses_bad_ones():
    args = build_parser().parse_args(
        ["--scenario", "x.toml", "--gps-dropout", "12:2", "--gps-dropout", "30:0.5"]
    )
    assert _dropouts(args.gps_dropout) == ((12.0, 2.0), (30.0, 0.5))
    with pytest.raises(SettingsError, match="gps_dropout"):
        _dropouts(["12"])
    with pytest.raises(SettingsError, match="gps_dropouts_s"):
        SimOptions(gps_dropouts_s=((1.0, -2.0),))
    assert "--gps-dropout" in build_parser().format_help()
