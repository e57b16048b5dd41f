"""``companion simulate --plot --vo-at``: the velocity-obstacle snapshots, collisions and
closest approaches in the report and on the plot (issue 8, "Scenarios", the plot bullet).

A short moving scenario is run in lockstep with ``vo_at_s``: each snapshot holds the
tracks the companion believed in, the truth, and a decision whose choice lies in the
admissible window. Through the CLI, a scenario driven blind (``--avoidance none``) into
a head-on mover collides: the report has each collision's time, obstacle and positions,
and the closest approach to each mover; the PNG has one extra row per instant.
"""

import dataclasses
import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.avoid import VODecision, choose_velocity
from companion.avoid.admissible import speed_window
from companion.avoid.snapshot import VOSource
from companion.avoid.types import MovingTracks, VehicleModel
from companion.cli import main
from companion.config import Config
from companion.mission.scenario import load_scenario
from companion.simulate import run_simulation

sys.path.insert(0, str(Path(__file__).parent))
from _e2e_helpers import REPO, SCENARIOS  # noqa: E402

CROSSER = SCENARIOS / "moving" / "moving-crosser-perp-000.toml"  # 4.3 m/s crosser, t ~ 8.8 s
HEAD_ON = SCENARIOS / "moving" / "moving-head-on-000.toml"  # collides at ~10 s driven blind
CONTROL_DT_S = 1.0 / 20.0  # the default loop rate, 20 Hz
DPI, WIDTH_IN, TOP_IN, ROW_IN = 110, 15.0, 7.0, 5.0  # companion.cli.plot_run's figure


def _png_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels from a PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def _expected_px(n_rows: int) -> tuple[int, int]:
    # 15 in x 110 dpi wide; 7 in for the map and time series plus 5 in per VO row
    return round(WIDTH_IN * DPI), round((TOP_IN + ROW_IN * n_rows) * DPI)


@pytest.fixture(scope="module")
def crosser_run():
    sc = load_scenario(CROSSER)
    return sc, run_simulation(sc, Config(), time_limit_s=12.0, vo_at_s=(8.0, 6.97))


def test_snapshots_hold_the_tracks_and_an_admissible_choice(crosser_run, tmp_path):
    sc, res = crosser_run
    snaps = res.vo_snapshots
    assert [s.requested_t_s for s in snaps] == [6.97, 8.0]  # in time order
    mover = sc.obstacles[0]
    veh = VehicleModel.from_spec(sc.vehicle)
    for snap in snaps:
        # the first control step at or after the instant
        assert snap.requested_t_s - 1e-9 <= snap.t_s < snap.requested_t_s + CONTROL_DT_S
        # the velocity-obstacle backend drives near the crosser: its own decision is shown
        want = VOSource.BACKEND if snap.backend == "vo" else VOSource.RECOMPUTED
        assert snap.source is want, (snap.backend, snap.source)
        # the truth at that step
        np.testing.assert_allclose(snap.obstacles_xy_m[0], mover.position_at(snap.t_s))
        np.testing.assert_allclose(snap.obstacles_velocity_m_s[0], mover.velocity_at(snap.t_s))
        assert bool(snap.obstacles_moving[0])
        # the crosser is tracked (seen 4 s before it meets the line): one moving track
        # within 1.5 m of its true centre, velocity within 0.8 m/s of its 4.25 m/s (seen
        # from a vehicle that swerves under the velocity-obstacle backend)
        assert snap.tracks.n == 1
        err = snap.tracks.centers_m[0] - snap.obstacles_xy_m[0]
        assert math.hypot(*err) < 1.5
        verr = snap.tracks.velocities_m_s[0] - snap.obstacles_velocity_m_s[0]
        assert math.hypot(*verr) < 0.8
        # the decision's choice lies in the admissible window of the estimate's speed and
        # heading, and is a free candidate (one crosser leaves part of the window clear)
        d = snap.decision
        i, j = d.chosen
        lo, hi = speed_window(snap.estimate.speed_m_s, veh, snap.params.dt_s)
        assert lo - 1e-9 <= d.speed_m_s <= hi + 1e-9
        turn = math.remainder(d.heading_rad - snap.estimate.heading_rad, 2 * math.pi)
        assert abs(turn) <= d.grid.omega_max_rad_s[i] * snap.params.dt_s + 1e-9
        assert d.status in ("clear", "avoiding") and not d.blocked[i, j]
        np.testing.assert_allclose(d.velocity_m_s, d.grid.velocities_m_s[i, j], atol=1e-12)
    # the report's summary
    rep = res.report
    assert [v["t_s"] for v in rep["vo_snapshots"]] == [round(s.t_s, 4) for s in snaps]
    assert [v["status"] for v in rep["vo_snapshots"]] == [str(s.decision.status) for s in snaps]
    assert rep["vo_at_missed_s"] == []

    # the plot: one row per snapshot, and none without
    from companion.cli.plot_run import plot_run

    png = plot_run(res, tmp_path / "run.png")
    assert _png_size(png) == _expected_px(2)
    bare = plot_run(dataclasses.replace(res, vo_snapshots=()), tmp_path / "bare.png")
    assert _png_size(bare) == _expected_px(0)


def test_a_vo_backend_decision_is_kept_not_recomputed():
    # a backend that drives (the static planner underneath) and keeps a VO decision, as
    # the supervisor's VO backend will: the snapshot takes that decision as it is
    made: dict[float, VODecision] = {}  # by the step's time

    class KeepsDecision:
        name = "fake-vo"

        def __init__(self, inner):
            self.inner = inner
            self.last_vo_decision = None

        def set_route(self, route):
            pass

        def wants_control(self, view):
            return self.inner.wants_control(view)

        def step(self, view):
            e = view.estimate
            self.last_vo_decision = choose_velocity(
                e, VEH, MovingTracks.empty(), attractor_m=(1e3, 0.0), desired_velocity_m_s=(1, 0)
            )
            made[view.t_s] = self.last_vo_decision
            return self.inner.step(view)

    sc = load_scenario(CROSSER)
    VEH = VehicleModel.from_spec(sc.vehicle)

    def inject(app):
        app.supervisor.backends.insert(0, KeepsDecision(app.static_backend))

    res = run_simulation(sc, Config(), time_limit_s=4.5, vo_at_s=(4.0,), inject=inject)
    (snap,) = res.vo_snapshots
    assert snap.source is VOSource.BACKEND and snap.backend == "fake-vo"
    assert snap.decision is made[snap.t_s]  # the one made at that very step


def _simulate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "companion", "simulate", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_plot_marks_collisions_and_closest_approaches(tmp_path):
    sc = load_scenario(HEAD_ON)
    png, report = tmp_path / "run.png", tmp_path / "run.json"
    done = _simulate(
        str(HEAD_ON),
        "--avoidance",
        "none",
        "--plot",
        str(png),
        "--report",
        str(report),
        "--vo-at",
        "8",
    )
    out = f"stdout:\n{done.stdout}\nstderr:\n{done.stderr}"
    assert done.returncode == 1, out  # a collision is a failed run
    assert png.stat().st_size > 10_000, out
    assert _png_size(png) == _expected_px(1)
    rep = json.loads(report.read_text())
    truth = rep["truth"]
    events = truth["collision_events"]
    assert rep["collisions"] == len(events) >= 1
    half_diag = 0.5 * math.hypot(sc.vehicle.length_m, sc.vehicle.width_m)
    for ev in events:
        i = ev["obstacle"]
        assert 0 <= i < len(sc.obstacles) and 0 < ev["t_s"] <= rep["simulated_s"]
        # where it was: the scenario's position of that obstacle at that time (6 decimals)
        assert (ev["obstacle_x_m"], ev["obstacle_y_m"]) == pytest.approx(
            sc.obstacles[i].position_at(ev["t_s"]), abs=1e-5
        )
        # touching: the body (within its half diagonal of its centre) reaches the circle
        gap = math.hypot(ev["x_m"] - ev["obstacle_x_m"], ev["y_m"] - ev["obstacle_y_m"])
        assert gap <= sc.obstacles[i].radius_m + half_diag
        assert ev["max_penetration_m"] > 0
        assert f"collision t={ev['t_s']:.2f} s with obstacle {i}" in done.stdout, out
    # the closest approach to each mover, from the same truth as the minimum clearance
    movers = [i for i, o in enumerate(sc.obstacles) if o.is_moving]
    approaches = {c["obstacle"]: c for c in truth["closest_approach"]}
    assert sorted(i for i, c in approaches.items() if c["moving"]) == movers
    for i in movers:
        ca = approaches[i]
        assert ca["clearance_m"] == truth["min_clearance_per_obstacle_m"][i]
        assert ca["obstacle_xy_m"] == pytest.approx(
            sc.obstacles[i].position_at(ca["t_s"]), abs=1e-5
        )
        assert set(ca) >= {"t_s", "vehicle_xy_m", "obstacle_xy_m", "vehicle_heading_rad"}
    hit = events[0]["obstacle"]
    assert approaches[hit]["clearance_m"] < 0  # the collided mover: overlap at the closest
    assert events[0]["t_s"] <= approaches[hit]["t_s"]  # the deepest comes after first contact
    # the VO instant, in the report and the summary
    (vo,) = rep["vo_snapshots"]
    assert 8.0 <= vo["t_s"] < 8.0 + CONTROL_DT_S
    assert "VO at t=8.00 s" in done.stdout, out


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("5,abc", "argument --vo-at: expected comma-separated times"),
        ("5,nan", "argument --vo-at: each time must be finite and >= 0 s"),
        ("1,-2", "argument --vo-at: each time must be finite and >= 0 s"),
    ],
)
def test_cli_vo_at_rejects_bad_times(capsys, value, message):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", str(HEAD_ON), f"--vo-at={value}"])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_vo_at_beyond_the_time_limit(capsys):
    # the head-on scenario's limit is its time_limit_s; --time-limit-s overrides it
    assert main(["simulate", str(HEAD_ON), "--vo-at", "3,9", "--time-limit-s", "5"]) == 2
    assert "--vo-at: 9 s beyond the time limit 5 s" in capsys.readouterr().err
    limit = load_scenario(HEAD_ON).time_limit_s
    assert main(["simulate", str(HEAD_ON), "--vo-at", f"{limit + 1:g}"]) == 2
    assert f"beyond the time limit {limit:g} s" in capsys.readouterr().err
