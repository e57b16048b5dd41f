"""Regenerate the sample mission files in ``configs/missions/`` from the shipped scenarios.

Run from the repository root: ``.venv/bin/python tests/mission/make_samples.py``.
``test_missions_samples.py`` checks that the committed files equal what this writes.

* ``paper-fig20.waypoints`` / ``hairpin.waypoints`` / ``paper-fig13.waypoints``: QGC WPL 110
  (MAVProxy ``wp load``; the last is the route of ``make demo``).
* ``paper-fig20.plan``: QGroundControl plan, with an inclusion geofence around the route.
* ``paper-fig20.rddf``: DARPA RDDF as DARPA wrote them: 7-decimal degrees, the lateral
  boundary offset in feet (4 decimals), speed limits in mph (999 = none), 0 mph on the
  finish line.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from companion.mission.files import (  # noqa: E402
    FEET_TO_M,
    save_plan,
    save_wpl,
    scenario_to_items,
)
from companion.mission.geodesy import LocalFrame  # noqa: E402
from companion.mission.scenario import load_scenario  # noqa: E402

SCENARIOS = ROOT / "configs" / "scenarios"
MISSIONS = ROOT / "configs" / "missions"

# Speed limit of each leg of the paper-fig20 RDDF, mph (999: none), and the finish line's 0.
FIG20_RDDF_SPEED_MPH = (20.0, 10.0, 999.0, 0.0)


def fig20_geofence(scenario) -> dict:
    """An inclusion polygon 30 m outside the bounding box of the route (QGC geoFence v2)."""
    o = scenario.origin
    frame = LocalFrame(o.lat_deg, o.lon_deg, o.alt_m)
    xs = [p[0] for p in scenario.mission.waypoints_m]
    ys = [p[1] for p in scenario.mission.waypoints_m]
    box = [
        (min(xs) - 30, min(ys) - 30),
        (max(xs) + 30, min(ys) - 30),
        (max(xs) + 30, max(ys) + 30),
        (min(xs) - 30, max(ys) + 30),
    ]
    lat, lon, _ = frame.to_geodetic([p[0] for p in box], [p[1] for p in box])
    polygon = [[round(float(a), 7), round(float(b), 7)] for a, b in zip(lat, lon, strict=True)]
    return {
        "circles": [],
        "polygons": [{"inclusion": True, "polygon": polygon, "version": 1}],
        "version": 2,
    }


def fig20_rddf_text(scenario) -> str:
    """The paper-fig20 route as a DARPA RDDF (2005 layout, 5 fields)."""
    o = scenario.origin
    frame = LocalFrame(o.lat_deg, o.lon_deg, o.alt_m)
    wps = scenario.mission.waypoints_m
    lat, lon, _ = frame.to_geodetic([p[0] for p in wps], [p[1] for p in wps])
    widths = list(scenario.mission.widths_m) + [scenario.mission.widths_m[-1]]
    lines = []
    for k, (la, lo, w, mph) in enumerate(
        zip(lat, lon, widths, FIG20_RDDF_SPEED_MPH, strict=True), start=1
    ):
        lbo_ft = w / 2.0 / FEET_TO_M
        lines.append(f"{k},{float(la):.7f},{float(lo):.7f},{lbo_ft:.4f},{mph:g}")
    return "\n".join(lines) + "\n"


def write_samples(out_dir: Path = MISSIONS) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    fig20 = load_scenario(SCENARIOS / "paper-fig20.toml")
    hairpin = load_scenario(SCENARIOS / "hairpin.toml")
    items = scenario_to_items(fig20)
    paths = [
        save_wpl(items, out_dir / "paper-fig20.waypoints"),
        save_plan(items, out_dir / "paper-fig20.plan", geofence=fig20_geofence(fig20)),
        save_wpl(scenario_to_items(hairpin), out_dir / "hairpin.waypoints"),
        save_wpl(
            scenario_to_items(load_scenario(SCENARIOS / "paper-fig13.toml")),
            out_dir / "paper-fig13.waypoints",
        ),
    ]
    rddf = out_dir / "paper-fig20.rddf"
    rddf.write_text(fig20_rddf_text(fig20), encoding="utf-8")
    paths.append(rddf)
    return paths


if __name__ == "__main__":
    for p in write_samples():
        print(p.relative_to(ROOT))
