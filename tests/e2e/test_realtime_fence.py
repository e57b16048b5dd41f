"""Real time over UDP: ``companion run --fence-enable`` puts the corridor fence on the autopilot.

``python -m sitl --speedup 1`` with the scenario's mission stored, ``companion run
--fence-enable`` (no ``--engage``: it need not drive), then a ground station on the
simulator's other endpoint downloads the fence (mission protocol, fence type) and
reads the parameters back. About 10 s of wall time.
"""

import sys
from pathlib import Path

import numpy as np
import shapely

from companion.link.codec import mavlink as M
from companion.mission.geodesy import LocalFrame
from companion.mission.scenario import load_scenario
from sitl.fence import GeoFence

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1] / "sitl"))
from _e2e_helpers import SCENARIOS  # noqa: E402
from _sitl_helpers import MissionClient, UdpPeer  # noqa: E402

SCENARIO = SCENARIOS / "paper-fig13.toml"


def test_companion_run_fence_enable_uploads_the_fence_and_sets_the_params(processes):
    sitl = processes.start(
        "sitl",
        [
            sys.executable, "-m", "sitl", "--scenario", str(SCENARIO), "--preload-mission",
            "--gcs", "udpin:127.0.0.1:0", "--companion", "udpin:127.0.0.1:0",
            "--speedup", "1", "--duration-s", "120",
        ],
    )  # fmt: skip
    sitl.wait_ready()
    companion = processes.start(
        "companion",
        [
            sys.executable, "-m", "companion", "run", "--fence-enable",
            "--connect", f"udpout:127.0.0.1:{sitl.port('companion')}",
        ],
    )  # fmt: skip
    line = companion.wait_output(r"companion: fence uploaded, \d+ vertices", 60)
    n = int(line.split("fence uploaded, ")[1].split()[0])
    for name in ("FENCE_ENABLE=1", "FENCE_TYPE=4", "FENCE_ACTION=2", "AVOID_ENABLE=3"):
        companion.wait_output(rf"companion: set {name}", 30)

    gcs = UdpPeer(f"udpout:127.0.0.1:{sitl.port('gcs')}")
    try:
        gcs.connect()
        client = MissionClient(gcs)
        items, _ = client.download(M.MAV_MISSION_TYPE_FENCE)
        assert len(items) == n
        assert {it.command for it in items} == {M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION}
        sc = load_scenario(SCENARIO)
        frame = LocalFrame(sc.origin.lat_deg, sc.origin.lon_deg)
        (poly_xy,) = GeoFence(items, frame).inclusion
        poly = shapely.Polygon(poly_xy)
        wp, widths = np.asarray(sc.mission.waypoints_m), sc.mission.widths_m
        corridor = shapely.union_all(
            [
                shapely.LineString([a, b]).buffer(w / 2)
                for a, b, w in zip(wp[:-1], wp[1:], widths, strict=True)
            ]
        )
        assert poly.covers(corridor.buffer(3.0 - 0.1))  # the corridor + the 3 m margin
        assert corridor.buffer(3.0 + 1.0).covers(poly)
        got = {}
        for name in ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "AVOID_ENABLE"):
            for _ in range(10):
                gcs.send(gcs.mav.param_request_read_encode(1, 1, name.encode(), -1))
                m = gcs.recv("PARAM_VALUE", 1.0, lambda m, name=name: m.param_id == name)
                if m is not None:
                    got[name] = m.param_value
                    break
        assert got == {
            "FENCE_ENABLE": 1.0,
            "FENCE_TYPE": 4.0,
            "FENCE_ACTION": 2.0,
            "AVOID_ENABLE": 3.0,
        }
    finally:
        gcs.close()
    assert companion.stop() == 0
