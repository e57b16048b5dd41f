"""The autopilot's fence backs the companion up (lockstep, real MAVLink bytes on pipes).

* The companion uploads the corridor fence after the mission loads (mission
  protocol, fence type) and, only with ``fence_enable``, sets the fence
  parameters; its own driving never breaches the fence.
* The companion dies at speed with a setpoint that leads straight out of the
  corridor (``bench/fence.py``): with the fence on, the simulator's breach puts
  the rover in HOLD and it stops within the fence plus its braking distance;
  without it, Rover's 3 s guided timeout lets it run on.
"""

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.config import Config
from companion.link.codec import mavlink as M
from companion.mission.fence import FenceParams
from companion.mission.geodesy import LocalFrame
from companion.mission.scenario import load_scenario
from sitl.fence import GeoFence

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import AT_SPEED, REPO, SCENARIOS, LockstepRig  # noqa: E402

_spec = importlib.util.spec_from_file_location("bench_fence", REPO / "bench" / "fence.py")
bench_fence = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_fence)

FENCE_COUNTS = lambda tap: [  # noqa: E731
    r
    for r in tap.of("MISSION_COUNT", src_component=191)
    if r.msg.mission_type == M.MAV_MISSION_TYPE_FENCE
]


@pytest.mark.parametrize("fence_enable", [False, True])
def test_companion_uploads_the_corridor_fence_and_sets_params_only_when_asked(fence_enable):
    sc = load_scenario(SCENARIOS / "paper-fig13.toml")
    rig = LockstepRig(sc, companion_options={"fence_enable": fence_enable})
    assert rig.run(60.0, until=lambda: rig.sim.reached_goal)
    app, sim = rig.app, rig.sim
    assert app.fence_status == "accepted"
    assert len(FENCE_COUNTS(rig.tap)) == 1  # once per mission
    home = app.route.waypoints_m[0]
    frame = LocalFrame(*sim.home[:2], 0.0)
    (stored,) = GeoFence(sim.mission_items(M.MAV_MISSION_TYPE_FENCE), frame).inclusion
    assert np.max(np.abs(stored - app.fence_vertices_m)) < 0.05, home
    texts = [r.msg.text for r in rig.tap.of("STATUSTEXT", src_component=191)]
    assert any(t.startswith("companion: fence uploaded, ") for t in texts), texts
    rep = sim.report()
    assert rep["collisions"] == 0 and rep["fence_breaches"] == 0
    param_sets = rig.tap.of("PARAM_SET", src_component=191)
    if fence_enable:
        want = {"FENCE_ENABLE": 1.0, "FENCE_TYPE": 4.0, "FENCE_ACTION": 2.0, "AVOID_ENABLE": 3.0}
        assert app.params_set == want
        assert {k: sim.params[k] for k in want} == want
        assert sorted(r.msg.param_id for r in param_sets) == sorted(want)
        assert "companion: set FENCE_ACTION=2 (was 1)" not in texts  # no read for a plain set
        assert "companion: set AVOID_ENABLE=3 (was 3)" in texts
    else:
        assert param_sets == []  # never a PARAM_SET without --fence-enable
        assert sim.params["FENCE_ENABLE"] == 0


def test_the_upload_switch_turns_it_off_and_a_lossy_link_still_uploads():
    sc = load_scenario(SCENARIOS / "paper-fig13.toml")
    off = Config(fence=FenceParams(upload=False))
    rig = LockstepRig(sc, config=off)
    rig.run(5.0)
    assert rig.app.route is not None and FENCE_COUNTS(rig.tap) == []
    assert rig.sim.stores[M.MAV_MISSION_TYPE_FENCE].count == 0

    # 15 % of packets lost each way: requests and items go missing, both sides re-send
    lossy = LockstepRig(sc, sim_options={"loss": 0.15, "seed": 3})
    assert lossy.run(60.0, until=lambda: lossy.app.fence_status == "accepted")
    assert len(FENCE_COUNTS(lossy.tap)) >= 1
    n = lossy.sim.stores[M.MAV_MISSION_TYPE_FENCE].count
    assert n == len(lossy.app.fence_vertices_m)


def test_companion_dies_at_speed_the_fence_stops_the_rover():
    on = bench_fence.death_run(10.0, fence=True, config=AT_SPEED)
    off = bench_fence.death_run(10.0, fence=False, config=AT_SPEED)
    why = f"on={on}\noff={off}"
    assert on["fence_status"] == off["fence_status"] == "accepted", why
    assert on["speed_at_death_m_s"] > 9.0, why
    # with the fence: HOLD on the breach, at rest within the fence + the braking distance
    assert on["final_mode"] == "HOLD" and on["breach_after_s"] is not None, why
    assert 0.0 < on["outside_fence_m"] <= on["stop_bound_m"], why
    assert on["guided_timeouts"] == 0, why
    # without: the last setpoint is obeyed for 3 s, then Rover's guided timeout stops it
    assert off["final_mode"] == "GUIDED" and off["breach_after_s"] is None, why
    assert off["guided_timeouts"] == 1 and off["param_sets_sent"] == 0, why
    assert off["run_m"] > on["run_m"] + 20.0, why
    assert off["outside_fence_m"] > on["outside_fence_m"] + 20.0, why


def test_fence_margin_config_grows_the_fence():
    sc = load_scenario(SCENARIOS / "paper-fig13.toml")
    cfg = dataclasses.replace(Config(), fence=FenceParams(margin_m=6.0))
    rig = LockstepRig(sc, config=cfg)
    assert rig.run(10.0, until=lambda: rig.app.fence_status == "accepted")
    ys = rig.app.fence_vertices_m[:, 1]
    assert ys.min() == pytest.approx(-(8.0 + 6.0), abs=0.6)  # first leg along y = 0, 16 m wide
