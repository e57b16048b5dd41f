"""Lossy and slow links (issue 9), in lockstep over the simulator's impaired endpoint.

* The mission downloads at 30 % packet loss each way (three seeds), and with
  30 % loss at 150 ms one-way latency: the link retries, and starts a download
  that ran out of retries again.
* At 150 ms one-way latency the companion measures the delay (TIMESYNC) and
  steers by the pose predicted to when its setpoint reaches the autopilot: on
  ``hairpin`` it reaches the goal with no collision and a cross-track RMS (from
  the path it follows, the simulator's truth) below 1.5 x the zero-latency
  run's + 0.1 m; with ``loop.latency_compensation = false`` the same run's
  cross-track RMS is more than twice the compensated one's (measured: 0.83 m
  against 0.17 m), so this fails when the compensation stops working.
"""

import dataclasses
from pathlib import Path

import pytest

from companion.config import Config
from companion.link.client import AutopilotLink, LinkParams, MissionDownloaded
from companion.link.transport import pipe
from companion.mission.scenario import load_scenario
from companion.simulate import run_simulation
from sitl import SimOptions, Simulator

REPO = Path(__file__).parents[2]
SCENARIOS = REPO / "configs" / "scenarios"
CONTROL_DT_S = 0.05


def _download(seed: int, loss: float, latency_s: float, limit_s: float = 60.0):
    """Simulator + the companion's link; returns (mission, its download time s, the rig)."""
    scenario = load_scenario(SCENARIOS / "paper-fig20.toml")
    sim = Simulator(scenario=scenario, options=SimOptions(preload_mission=True, seed=seed))
    mine, theirs = pipe("companion")
    sim.add_endpoint("companion", theirs, loss=loss, latency_s=latency_s)
    link = AutopilotLink(mine, params=LinkParams())
    next_tick = 0.0
    while sim.t_s < limit_s:
        sim.step()
        if sim.t_s >= next_tick - 1e-9:
            next_tick += CONTROL_DT_S
            for event in link.update(sim.t_s):
                if isinstance(event, MissionDownloaded):
                    m = event.mission
                    return m, m.downloaded_s - m.started_s, sim, link
    return None, None, sim, link


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mission_downloads_at_30_percent_loss(seed):
    mission, took_s, sim, link = _download(seed, loss=0.3, latency_s=0.0)
    assert mission is not None, f"no mission after 60 s: {dict(link.counters)}"
    stored = sim.mission_items()
    assert [(it.seq, it.command, it.x_lat_deg, it.y_lon_deg) for it in mission.items] == [
        (it.seq, it.command, it.x_lat_deg, it.y_lon_deg) for it in stored
    ]
    assert sim.report()["packets_dropped"] > 0  # the loss was real
    assert took_s < 30.0


def test_mission_downloads_at_30_percent_loss_and_150_ms_latency():
    mission, _took_s, sim, link = _download(0, loss=0.3, latency_s=0.15)
    assert mission is not None, f"no mission after 60 s: {dict(link.counters)}"
    assert len(mission.items) == len(sim.mission_items())
    # the round trip was measured: 300 ms, short by at most one update period
    assert 0.3 - CONTROL_DT_S - 1e-6 <= link.round_trip_s <= 0.3 + 1e-6


def _drive(latency_s: float, compensate: bool) -> dict:
    config = Config()
    config = dataclasses.replace(
        config, loop=dataclasses.replace(config.loop, latency_compensation=compensate)
    )
    scenario = load_scenario(SCENARIOS / "hairpin.toml")
    return run_simulation(scenario, config, seed=0, latency_s=latency_s).report


def test_150_ms_latency_is_compensated():
    base = _drive(0.0, True)
    slow = _drive(0.15, True)
    uncompensated = _drive(0.15, False)
    assert base["reached_goal"] and base["collisions"] == 0
    assert slow["reached_goal"], slow["last_stop_reason"]
    assert slow["collisions"] == 0
    assert slow["max_corridor_excursion_m"] <= 0.3
    bound = 1.5 * base["cross_track_rms_m"] + 0.1
    assert slow["cross_track_rms_m"] < bound, (slow["cross_track_rms_m"], bound)
    assert 0.3 - CONTROL_DT_S - 1e-6 <= slow["link_round_trip_s"] <= 0.3 + 1e-6
    # without the compensation the same run tracks measurably worse
    assert uncompensated["cross_track_rms_m"] > 2.0 * slow["cross_track_rms_m"], (
        uncompensated["cross_track_rms_m"],
        slow["cross_track_rms_m"],
    )
