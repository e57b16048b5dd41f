"""``python -m sitl`` as a process: files, determinism, signals, real UDP, loss and latency."""

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from _sitl_helpers import (
    REPO,
    SCENARIOS,
    MissionClient,
    UdpPeer,
    scenario,
    velocity_yaw_rate,
)

from companion.link.codec import mavlink as M
from companion.mission.geodesy import LocalFrame
from companion.mission.items import geo_route_from_local, items_from_route
from sitl.trace import read_trace

FIG20 = str(SCENARIOS / "paper-fig20.toml")


def run_sitl(*args, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "sitl", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize(
    "body,field",
    [
        ('name = "x"\n[origin]\nlat_deg = 37\nlon_deg = -122\n', "mission: missing required field"),
        (
            'name = "x"\n[origin]\nlat_deg = 37\nlon_deg = -122\n[mission]\n'
            "waypoints_m = [[0, 0], [10, 0]]\nwidths_m = [5]\n"
            '[[obstacles]]\nkind = "static"\ncenter_m = [5, 0]\nradius_m = -1\n',
            "obstacles[0].radius_m: must be > 0",
        ),
        ('name = "x"\n[origin]\nlat_deg = "north"\n', "origin.lat_deg: must be a number"),
        ("this is = not toml [", "not valid TOML"),
    ],
)
def test_bad_scenario_refused_naming_the_field(tmp_path, body, field):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    r = run_sitl("--scenario", str(path), "--lockstep", "--duration-s", "1")
    assert r.returncode == 2
    assert field in r.stderr
    assert "Traceback" not in r.stderr and "sitl: ready" not in r.stdout


def test_missing_file_and_bad_option_exit_2(tmp_path):
    r = run_sitl("--scenario", str(tmp_path / "nope.toml"), "--lockstep")
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    r = run_sitl("--scenario", FIG20, "--lockstep", "--loss", "1.5")
    assert r.returncode == 2 and "loss" in r.stderr and "Traceback" not in r.stderr
    r = run_sitl("--scenario", FIG20, "--gcs", "udpin:127.0.0.1:notaport", "--lockstep")
    assert r.returncode == 2 and "notaport" in r.stderr and "Traceback" not in r.stderr


def test_lockstep_same_seed_same_report_bytes_and_trace_recomputes_it(tmp_path):
    args = ["--scenario", FIG20, "--lockstep", "--preload-mission", "--arm", "--mode", "AUTO"]
    args += ["--duration-s", "45"]
    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    trace = tmp_path / "trace.csv"
    procs = [
        subprocess.Popen([sys.executable, "-m", "sitl", *args, *extra], cwd=REPO, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for extra in (["--report", str(a), "--trace", str(trace)], ["--report", str(b)],
                      ["--report", str(c), "--seed", "8"])
    ]  # fmt: skip
    try:
        for p in procs:
            p.communicate(timeout=120)
            assert p.returncode == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert a.read_bytes() == b.read_bytes()
    ra, rc = json.loads(a.read_text()), json.loads(c.read_text())
    assert ra["seed"] == 7 and rc["seed"] == 8
    # another seed: other published noise, the same truth (AUTO drives on the truth)
    assert ra["published_position_error_rms_m"] != rc["published_position_error_rms_m"]
    assert ra["distance_driven_m"] == rc["distance_driven_m"]

    # the trace recomputes the ground truth (independently of sitl's code)
    tr = read_trace(trace)
    x, y, h = (np.array(tr[k]) for k in ("x_m", "y_m", "heading_rad"))
    assert len(x) == ra["steps"] + 1 and tr["t_s"][-1] == pytest.approx(ra["duration_s"])
    dist = np.hypot(np.diff(x), np.diff(y)).sum()
    assert dist == pytest.approx(ra["distance_driven_m"], abs=1e-3)  # 6-decimal rounding
    sc = scenario("paper-fig20")
    L, W = sc.vehicle.length_m, sc.vehicle.width_m
    clear = []
    for i, ob in enumerate(sc.obstacles):
        ox, oy = np.array(tr[f"obs{i}_x_m"]), np.array(tr[f"obs{i}_y_m"])
        along = np.abs((ox - x) * np.cos(h) + (oy - y) * np.sin(h)) - L / 2
        across = np.abs(-(ox - x) * np.sin(h) + (oy - y) * np.cos(h)) - W / 2
        d = np.hypot(np.maximum(along, 0), np.maximum(across, 0)) + np.minimum(
            np.maximum(along, across), 0
        )
        clear.append((d - ob.radius_m).min())
    assert min(clear) == pytest.approx(ra["min_clearance_m"], abs=1e-4)
    assert ra["collisions"] == len(ra["collision_events"]) >= 1
    speed = np.array(tr["speed_m_s"])
    assert np.abs(np.diff(speed) / sc_dt(ra)).max() == pytest.approx(
        ra["max_tangential_accel_m_s2"], abs=1e-3
    )


def sc_dt(report):
    return report["physics_dt_s"]


def test_sigterm_writes_the_report(start_sitl, tmp_path):
    out = tmp_path / "r.json"
    p = start_sitl("--scenario", FIG20, "--speedup", "2", "--report", str(out))
    p.wait_line(r"^sitl: ready")
    time.sleep(0.5)
    assert p.stop() == 0
    rep = json.loads(out.read_text())
    assert rep["scenario"] == "paper-fig20" and rep["duration_s"] > 0
    assert "report written" in p.stdout


def test_guided_over_udp_with_latency_obeys_and_stops(start_sitl):
    p = start_sitl(
        "--scenario", FIG20, "--companion", "udpin:127.0.0.1:0", "--arm", "--mode", "GUIDED",
        "--latency-ms", "150", "--speedup", "2", "--ready-after-s", "0.5",
    )  # fmt: skip
    comp = UdpPeer(f"udpout:127.0.0.1:{p.port('companion')}", sysid=1, compid=191)
    try:
        comp.connect()
        hb = comp.recv("HEARTBEAT", 10.0, lambda m: m.custom_mode == 15 and m.base_mode & 128)
        assert hb is not None  # GUIDED and armed
        frame = LocalFrame(37.0, -122.0)
        v, r = 2.0, -0.15  # forward, turning left (NED yaw rate < 0)
        t_end = time.monotonic() + 5.0  # 10 s simulated at x2
        while time.monotonic() < t_end:
            velocity_yaw_rate(comp, v, 0.0, r, mask=1479)
            comp.recv("NEVER", 0.05)
        comp.drain()
        gpi = comp.recv("GLOBAL_POSITION_INT", 2.0)
        att = comp.recv("ATTITUDE", 2.0)
        e, n = frame.to_enu(gpi.lat * 1e-7, gpi.lon * 1e-7)
        # it moved forward (east, then curving north: a left turn) at about v
        assert math.hypot(gpi.vx, gpi.vy) / 100 == pytest.approx(v, abs=0.3)
        assert float(e) > 5.0 and float(n) > 1.0
        assert att.yawspeed == pytest.approx(r, abs=0.01)
        # stop streaming: the timeout STATUSTEXT, then a stop
        st = comp.recv("STATUSTEXT", 8.0, lambda m: "target not received" in m.text)
        assert st is not None
        stopped = comp.recv(
            "GLOBAL_POSITION_INT", 8.0, lambda m: math.hypot(m.vx, m.vy) < 25
        )  # below 0.25 m/s: noise only (speed sigma 0.05 m/s)
        assert stopped is not None
    finally:
        comp.close()


def test_lossy_link_upload_and_download_over_udp(start_sitl):
    p = start_sitl(
        "--scenario", FIG20, "--gcs", "udpin:127.0.0.1:0", "--loss", "0.3", "--seed", "11",
        "--speedup", "4", "--ready-after-s", "0.2",
    )  # fmt: skip
    gcs = UdpPeer(f"udpout:127.0.0.1:{p.port('gcs')}")
    try:
        gcs.connect()
        sc = scenario("paper-fig20")
        frame = LocalFrame(sc.origin.lat_deg, sc.origin.lon_deg)
        items = items_from_route(
            geo_route_from_local(frame, sc.mission.waypoints_m, sc.mission.widths_m)
        )
        client = MissionClient(gcs, timeout_s=0.4, retries=40)
        ack = client.upload(items)
        assert ack.type == M.MAV_MISSION_ACCEPTED
        back, count = client.download()
        assert count.count == len(items)
        for sent, got in zip(items[1:], back[1:], strict=True):
            assert (got.command, got.x_lat_deg, got.param2) == pytest.approx(
                (sent.command, sent.x_lat_deg, sent.param2 if sent.command != 16 else 0), abs=1e-7
            )
        assert client.resends > 0  # the loss was real: retries were needed
    finally:
        gcs.close()
