"""Real time, real processes over UDP: the companion killed mid-route and started again.

The reported bug: ``python -m sitl``, a mission uploaded by MAVProxy as plain WPL
(no corridor items: 10 m corridors), ``companion run --engage`` driving; the companion
killed with SIGKILL at speed and started again without ``--engage`` never moved again
("no feasible path: start ... is outside the corridor shrunk for the vehicle's body"):
the rover had coasted on its last setpoint out of the shrunk corridor. Here
(:func:`_e2e_helpers.realtime_restart`):

* ``python -m sitl --speedup 1`` on paper-fig13 with a ground-station and a companion
  endpoint, ``--until-goal``, a report and a truth trace;
* ``companion run --engage`` waits; MAVProxy (headless) uploads the plain WPL;
* 8 s after the companion engaged (about 10 m/s on the first leg) it gets ``kill -9``;
* ``companion run`` without ``--engage`` starts on the same port: it finds the
  autopilot armed in GUIDED, downloads the mission, plans from where the rover is and
  drives to the goal without a person;
* the simulator's report: goal reached, no collision.

And the link failsafe in real time (:func:`_e2e_helpers.realtime_link_outage`): the
simulator silences the companion's link for 4 s at 10 m/s; the companion stops sending,
says so, and drives on once the link is back. About 50 + 35 s of wall time.
"""

import signal
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import (  # noqa: E402
    AT_SPEED_TOML,
    MAVPROXY,
    SCENARIOS,
    realtime_link_outage,
    realtime_restart,
)

SCENARIO = SCENARIOS / "paper-fig13.toml"


@pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy not installed in the venv")
def test_a_companion_killed_at_speed_and_restarted_without_engage_reaches_the_goal(
    processes, tmp_path
):
    # killed when its own log says 8.5 m/s past the first post (at x = 40 m; a fixed wall
    # time found it braking at 3.9 m/s there on a loaded machine; killed before it, the
    # autopilot holds the last setpoint into the post)
    fig, report = realtime_restart(
        processes,
        tmp_path,
        SCENARIO,
        kill_at_speed_m_s=8.5,
        kill_past_x_m=45.0,
        config_toml=AT_SPEED_TOML,
    )
    why = processes.output() + f"\n{fig}\n{report}"
    assert fig["killed_rc"] == -signal.SIGKILL and not fig["first_said_goodbye"]
    assert fig["speed_at_kill_m_s"] is not None and fig["speed_at_kill_m_s"] > 7.0, why
    assert report["reached_goal"], why
    assert report["collisions"] == 0, why
    assert report["mission_id"] == fig["mission_id"]  # the mission MAVProxy uploaded
    assert report["final_mode"] == "GUIDED" and report["armed"]
    assert report["handler_errors"] == 0 and report["bad_frames"] == 0
    print({k: v for k, v in fig.items()})


def test_a_link_outage_in_real_time_stops_the_setpoints_and_resumes(processes, tmp_path):
    fig, report = realtime_link_outage(processes, tmp_path, SCENARIO, start_s=12.0, duration_s=4.0)
    why = processes.output() + f"\n{report}"
    # noticed once the heartbeat was silent for the 2 s timeout (the last one came at
    # most 1 s before the outage); the loaded machine's scheduling adds a little
    assert 1.0 - 0.3 <= fig["lost_after_s"] <= 2.0 + 1.0, why
    assert fig["resumed_after_back_s"] <= 3.0, why
    assert report["reached_goal"] and report["collisions"] == 0, why
    assert report["guided_timeouts"] == 1, why  # the autopilot stopped by itself meanwhile
    assert report["packets_muted"] > 0
    print({k: v for k, v in fig.items() if k != "resume_log"})
