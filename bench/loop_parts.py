"""Per-step cost and accuracy of the estimation and tracking parts of the control loop.

Run from the repository root: ``.venv/bin/python bench/loop_parts.py``.

* pose filter: one control step (predict; at 10 Hz a position, heading and
  velocity update), and the RMS position error against the raw fixes (0.2 m
  white noise, 10 Hz, curvy drives at 2-10 m/s);
* obstacle map: one scan (``scan_to_points`` + ``ObstacleMap.update``) with 0,
  10 and 50 obstacles placed in the sensor sector, and the single-scan circle
  fit accuracy;
* tracking: one ``PathTracker.step`` (projection + pure pursuit) on a 1 km path.

Synthetic data come from ``tests/estimate/synthetic.py`` (the tests' generator).
Times are medians / 99th percentiles over many steps on a shared machine.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._results import markdown_table, write_section  # noqa: E402
from companion.control.pure_pursuit import PathTracker  # noqa: E402
from companion.estimate.obstacles import ObstacleMap, ObstacleMapParams, fit_clusters  # noqa: E402
from companion.estimate.pose import PoseFilter, velocity_enu_from_ned_cm_s  # noqa: E402
from companion.estimate.scan import scan_to_points  # noqa: E402
from companion.mission.geodesy import yaw_ned_to_enu  # noqa: E402
from companion.plan.types import Trajectory  # noqa: E402


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


S = _load("h6_estimate_synthetic", ROOT / "tests" / "estimate" / "synthetic.py")


def _us(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def bench_pose(seeds=range(5)):
    rows_acc = []
    times: list[float] = []
    for seed in seeds:
        drive = S.simulate_drive(seed)
        meas = S.measure_drive(drive, seed)
        run = S.run_filter(drive, meas)
        rows_acc.append((seed, run.raw_rms_m, run.rms_m, run.rms_m / run.raw_rms_m))
        # Timing: the same loop, measured step by step.
        f = PoseFilter()
        e_all, n_all = S.FRAME.to_enu(meas.lat_deg, meas.lon_deg)
        mi, prev = 0, (None, None)
        for tc, vc, wc in drive.commands:
            t0 = time.perf_counter()
            f.predict(tc, *prev)
            while mi < len(meas.t_s) and meas.t_s[mi] + 0.02 <= tc + 1e-9:
                ts = float(meas.t_s[mi])
                f.update_position(ts, float(e_all[mi]), float(n_all[mi]), 0.2)
                f.update_heading(ts, float(yaw_ned_to_enu(meas.yaw_ned_rad[mi])))
                f.update_velocity(
                    ts, *velocity_enu_from_ned_cm_s(meas.vx_cm_s[mi], meas.vy_cm_s[mi])
                )
                mi += 1
            _ = f.estimate
            times.append(time.perf_counter() - t0)
            prev = (vc, wc)
    return rows_acc, _us(times)


def _field_in_sector(rng, n):
    circles = []
    tries = 0
    while len(circles) < n and tries < 100000:
        tries += 1
        b, d, r = rng.uniform(-1.0, 1.0), rng.uniform(6.0, 38.0), rng.uniform(0.3, 1.5)
        c = (d * math.cos(b), d * math.sin(b))
        if all(math.dist(c, q) > r + s + 0.5 for q, s in circles):
            circles.append((c, r))
    return circles


def bench_map(n_obstacles, n_scans=150, seed=0):
    rng = np.random.default_rng(seed)
    circles = _field_in_sector(rng, n_obstacles)
    scans = [
        S.raycast_scan(0.1 * k, (0.05 * k, 0.0), 0.0, circles, rng=rng) for k in range(1, n_scans)
    ]
    m = ObstacleMap()
    times, queries, clusters = [], [], []
    for k, scan in enumerate(scans, start=1):
        t0 = time.perf_counter()
        pts = scan_to_points(scan, 0.05 * k, 0.0, 0.0)
        u = m.update(pts, position_sigma_m=0.08, heading_sigma_rad=0.005)
        times.append(time.perf_counter() - t0)
        clusters.append(u.n_clusters)
        for dt in (0.0, 0.05):  # the two control steps (20 Hz) until the next scan
            t0 = time.perf_counter()
            m.obstacles(scan.t_s + dt)
            queries.append(time.perf_counter() - t0)
    p50, p99 = _us(times)
    return p50, p99, float(np.median(clusters)), len(m.obstacles(scans[-1].t_s)), _us(queries)


def bench_fit_accuracy(trials=200, seed=1):
    rng = np.random.default_rng(seed)
    p = ObstacleMapParams()
    rows = []
    for radius in (1.0, 2.0, 3.0):
        for surface in (5.0, 10.0, 20.0, 35.0):
            ce, re, n = [], [], []
            for _ in range(trials):
                b, h = rng.uniform(-0.8, 0.8), rng.uniform(-math.pi, math.pi)
                c = np.array([math.cos(h + b), math.sin(h + b)]) * (surface + radius)
                scan = S.raycast_scan(0.0, (0, 0), h, [(tuple(c), radius)], rng=rng)
                f = fit_clusters(scan_to_points(scan, 0, 0, h), p)[0]
                ce.append(float(np.hypot(*(f.center_m - c))))
                re.append(abs(f.radius_m - radius))
                n.append(f.n_points)
            rows.append(
                [
                    radius,
                    surface,
                    float(np.median(n)),
                    float(np.median(ce)),
                    float(np.percentile(ce, 80)),
                    float(np.max(ce)),
                    float(np.median(re)),
                    float(np.percentile(re, 80)),
                    float(np.max(re)),
                ]
            )
    return rows


def bench_tracker(steps=4000):
    # A 1 km sine-wiggled path sampled every 0.25 m; the vehicle 0.5 m off it.
    s = np.arange(0.0, 1000.0, 0.25)
    x, y = s, 5.0 * np.sin(s / 30.0)
    dx, dy = np.gradient(x, s), np.gradient(y, s)
    ddx, ddy = np.gradient(dx, s), np.gradient(dy, s)
    ss = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    traj = Trajectory(
        s_m=ss,
        x_m=x,
        y_m=y,
        heading_rad=np.arctan2(dy, dx),
        curvature_1_m=(dx * ddy - dy * ddx) / (dx * dx + dy * dy) ** 1.5,
        speed_m_s=np.full_like(s, 8.0),
        t_s=ss / 8.0,
    )
    tracker = PathTracker(traj)
    times = []
    for k in range(steps):
        sk = 0.2 * k
        px, py = sk, 5.0 * math.sin(sk / 30.0) + 0.5
        t0 = time.perf_counter()
        tracker.step(px, py, math.atan2(math.cos(sk / 30.0) / 6.0, 1.0), 8.0)
        times.append(time.perf_counter() - t0)
    return _us(times)


def main() -> None:
    acc, (pose_p50, pose_p99) = bench_pose()
    maps = {n: bench_map(n) for n in (0, 10, 50)}
    trk_p50, trk_p99 = bench_tracker()
    fit_rows = bench_fit_accuracy()

    body = []
    body.append("### Pose filter accuracy (0.2 m white noise per axis, 10 Hz fixes)\n")
    body.append(
        markdown_table(
            ["seed", "raw RMS m", "filtered RMS m", "ratio (target <= 0.6)"],
            [list(r) for r in acc],
        )
    )
    body.append("\n### Per-step cost (median / p99, microseconds)\n")
    rows = [
        ["pose filter step (predict + updates)", pose_p50, pose_p99, ""],
        ["path tracker step (projection + pure pursuit)", trk_p50, trk_p99, ""],
    ]
    for n, (p50, p99, nc, nt, _) in maps.items():
        rows.append(
            [
                f"scan -> obstacle map, {n} obstacles in the sector",
                p50,
                p99,
                f"{nc:.0f} clusters/scan, {nt} tracks",
            ]
        )
    for n, (*_, (q50, q99)) in maps.items():
        rows.append(
            [
                f"map query (`obstacles(t)`), {n} obstacles in the sector",
                q50,
                q99,
                "twice per scan (20 Hz control, 10 Hz scans)",
            ]
        )
    body.append(markdown_table(["part", "p50 us", "p99 us", "notes"], rows))
    body.append(
        "\n### Single-scan circle fit (72 rays over 120 deg, 2 cm range noise, 200 trials)\n"
    )
    body.append(
        markdown_table(
            [
                "radius m",
                "near side at m",
                "rays hit",
                "centre err p50",
                "p80",
                "max",
                "radius err p50",
                "p80",
                "max",
            ],
            fit_rows,
        )
    )
    write_section(
        "loop_parts", "Estimation and tracking parts (bench/loop_parts.py)", "\n".join(body)
    )


if __name__ == "__main__":
    main()
