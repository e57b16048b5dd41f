"""Synthetic data for the estimation tests and the micro-benchmark (not a test module).

* :func:`simulate_drive`: a curvy drive of a rover at 2-10 m/s following speed and
  yaw-rate commands with first-order lags and an acceleration limit (the truth);
* :func:`measure_drive`: GLOBAL_POSITION_INT / ATTITUDE-like measurements of it,
  with seeded white noise, through real geodesy (lat/lon, NED yaw, NED cm/s);
* :func:`run_filter`: the loop a supervisor runs (predict at the control rate,
  updates as measurements arrive) and the resulting errors;
* :func:`raycast_scan`: an OBSTACLE_DISTANCE scan of circles from a pose, ray-cast
  here independently of ``sitl``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from companion.estimate.pose import PoseFilter, PoseFilterParams, velocity_enu_from_ned_cm_s
from companion.estimate.scan import MAV_FRAME_BODY_FRD, NO_RETURN_CM, ObstacleDistanceScan
from companion.mission.geodesy import LocalFrame, wrap_angle, yaw_enu_to_ned, yaw_ned_to_enu

FRAME = LocalFrame(47.3977, 8.5456, 488.0)


@dataclasses.dataclass(frozen=True)
class Drive:
    t_s: np.ndarray  # (n,) truth time, s
    state: np.ndarray  # (n, 5) x, y, heading, speed, yaw rate
    commands: list  # [(t_s, speed_cmd, yaw_rate_cmd)] at the control rate

    def at(self, t_s: float) -> np.ndarray:
        i = int(round((t_s - self.t_s[0]) / (self.t_s[1] - self.t_s[0])))
        return self.state[min(max(i, 0), len(self.t_s) - 1)]


def simulate_drive(
    seed: int,
    duration_s: float = 60.0,
    dt_s: float = 0.01,
    control_dt_s: float = 0.05,
    tau_v_s: float = 0.3,
    tau_w_s: float = 0.15,
    at_max: float = 3.0,
    ar_max: float = 5.0,
    yaw_rate_max: float = 1.0,
    heading0_rad: float | None = None,
) -> Drive:
    """A seeded curvy drive: speed command 2-10 m/s, yaw-rate command two sines."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s / dt_s)) + 1
    t = np.arange(n) * dt_s
    T1, T2, T3 = rng.uniform(15, 30), rng.uniform(6, 12), rng.uniform(2.5, 5)
    ph = rng.uniform(0, 2 * np.pi, 3)
    x = y = 0.0
    psi = rng.uniform(-np.pi, np.pi) if heading0_rad is None else float(heading0_rad)
    v, w = 2.0, 0.0
    vc = wc = 0.0
    out = np.zeros((n, 5))
    cmds = []
    every = int(round(control_dt_s / dt_s))
    for i, ti in enumerate(t):
        if i % every == 0:
            vc = 6.0 + 4.0 * math.sin(2 * np.pi * ti / T1 + ph[0])
            a = 0.6 * math.sin(2 * np.pi * ti / T2 + ph[1]) + 0.4 * math.sin(
                2 * np.pi * ti / T3 + ph[2]
            )
            wc = float(np.clip(a, -1, 1)) * min(yaw_rate_max, ar_max / max(v, 0.1))
            cmds.append((float(ti), vc, wc))
        out[i] = (x, y, psi, v, w)
        v_new = v + float(np.clip((vc - v) / tau_v_s, -at_max, at_max)) * dt_s
        w_new = wc + (w - wc) * math.exp(-dt_s / tau_w_s)
        vm, wm = 0.5 * (v + v_new), 0.5 * (w + w_new)
        pm = psi + 0.5 * wm * dt_s
        x += vm * math.cos(pm) * dt_s
        y += vm * math.sin(pm) * dt_s
        psi = float(wrap_angle(psi + wm * dt_s))
        v, w = v_new, w_new
    return Drive(t, out, cmds)


@dataclasses.dataclass(frozen=True)
class Measurements:
    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    yaw_ned_rad: np.ndarray  # ATTITUDE.yaw
    vx_cm_s: np.ndarray  # GLOBAL_POSITION_INT.vx (north)
    vy_cm_s: np.ndarray  # GLOBAL_POSITION_INT.vy (east)
    truth: np.ndarray  # (m, 5) truth at the measurement times


def measure_drive(
    drive: Drive,
    seed: int,
    rate_hz: float = 10.0,
    position_sigma_m: float = 0.2,
    heading_sigma_rad: float = 0.01,
    speed_sigma_m_s: float = 0.05,
) -> Measurements:
    rng = np.random.default_rng(seed + 1000)
    step = int(round(1.0 / rate_hz / (drive.t_s[1] - drive.t_s[0])))
    idx = np.arange(0, len(drive.t_s), step)
    tr = drive.state[idx]
    m = len(idx)
    noise = rng.normal(0.0, position_sigma_m, (m, 2))
    lat, lon, _ = FRAME.to_geodetic(tr[:, 0] + noise[:, 0], tr[:, 1] + noise[:, 1])
    yaw_ned = yaw_enu_to_ned(tr[:, 2] + rng.normal(0.0, heading_sigma_rad, m))
    ve = tr[:, 3] * np.cos(tr[:, 2]) + rng.normal(0.0, speed_sigma_m_s, m)
    vn = tr[:, 3] * np.sin(tr[:, 2]) + rng.normal(0.0, speed_sigma_m_s, m)
    return Measurements(
        t_s=drive.t_s[idx],
        lat_deg=np.asarray(lat),
        lon_deg=np.asarray(lon),
        yaw_ned_rad=np.asarray(yaw_ned),
        vx_cm_s=np.round(100.0 * vn),
        vy_cm_s=np.round(100.0 * ve),
        truth=tr,
    )


@dataclasses.dataclass(frozen=True)
class FilterRun:
    rms_m: float  # RMS 2-D error of the estimate at the control steps
    raw_rms_m: float  # RMS 2-D error of the raw positions
    errors_m: np.ndarray
    estimates: list  # PoseEstimate at each control step
    times_s: np.ndarray


def run_filter(
    drive: Drive,
    meas: Measurements,
    params: PoseFilterParams | None = None,
    *,
    latency_s: float = 0.02,
    warmup_s: float = 2.0,
    use_commands: bool = True,
    use_velocity: bool = True,
    position_override=None,
    skip=None,
    position_sigma_m: float = 0.2,
) -> FilterRun:
    """The supervisor's loop: at each control step predict, then fuse what arrived.

    Measurements arrive ``latency_s`` after they were taken (their time stamps
    are the sampling times). ``position_override(i, e, n) -> (e, n)`` can corrupt
    fixes; ``skip(t_s) -> bool`` drops every measurement taken at ``t_s``.
    """
    f = PoseFilter(params or PoseFilterParams())
    e_all, n_all = FRAME.to_enu(meas.lat_deg, meas.lon_deg)
    mi = 0
    prev = (None, None)
    errs, raws, ests, times = [], [], [], []
    for tc, vc, wc in drive.commands:
        f.predict(tc, *prev)
        while mi < len(meas.t_s) and meas.t_s[mi] + latency_s <= tc + 1e-9:
            ts = float(meas.t_s[mi])
            if skip is None or not skip(ts):
                e, n = float(e_all[mi]), float(n_all[mi])
                if position_override is not None:
                    e, n = position_override(mi, e, n)
                f.update_position(ts, e, n, position_sigma_m)
                f.update_heading(ts, float(yaw_ned_to_enu(meas.yaw_ned_rad[mi])))
                if use_velocity:
                    f.update_velocity(
                        ts, *velocity_enu_from_ned_cm_s(meas.vx_cm_s[mi], meas.vy_cm_s[mi])
                    )
                if ts >= warmup_s:
                    raws.append(math.hypot(e - meas.truth[mi, 0], n - meas.truth[mi, 1]))
            mi += 1
        est = f.estimate
        truth = drive.at(tc)
        errs.append(math.hypot(est.x_m - truth[0], est.y_m - truth[1]))
        ests.append(est)
        times.append(tc)
        if use_commands:
            prev = (vc, wc)
    times = np.array(times)
    errs = np.array(errs)
    sel = times >= warmup_s
    return FilterRun(
        rms_m=float(np.sqrt(np.mean(errs[sel] ** 2))),
        raw_rms_m=float(np.sqrt(np.mean(np.square(raws)))) if raws else math.nan,
        errors_m=errs,
        estimates=ests,
        times_s=times,
    )


# --------------------------------------------------------------------------- scans


def raycast_ranges(origin, angles_rad, circles, max_range_m):
    """Exact range along each ray to the nearest circle (inf when none)."""
    o = np.asarray(origin, float)
    u = np.column_stack([np.cos(angles_rad), np.sin(angles_rad)])
    best = np.full(len(angles_rad), np.inf)
    for (cx, cy), r in circles:
        rel = np.array([cx, cy]) - o
        b = u @ rel
        disc = b * b - (rel @ rel - r * r)
        with np.errstate(invalid="ignore"):
            t = b - np.sqrt(disc)
        hit = (disc >= 0) & (t > 0)
        best = np.where(hit & (t < best), t, best)
    best[best > max_range_m] = np.inf
    return best


def raycast_scan(
    t_s,
    origin,
    heading_rad,
    circles,
    *,
    rng=None,
    range_sigma_m=0.02,
    n_rays=72,
    fov_deg=120.0,
    max_range_m=40.0,
    min_range_m=0.2,
) -> ObstacleDistanceScan:
    """OBSTACLE_DISTANCE (body FRD) of ``circles`` [((cx, cy), r), ...] seen from a pose.

    Ray i at ``-fov/2 + (i + 0.5) * fov / n`` degrees clockwise from the heading.
    """
    inc = fov_deg / n_rays
    offset = -fov_deg / 2.0 + inc / 2.0
    frd = offset + inc * np.arange(n_rays)
    ang = heading_rad - np.radians(frd)
    r = raycast_ranges(origin, ang, circles, max_range_m)
    if rng is not None and range_sigma_m > 0:
        r = r + rng.normal(0.0, range_sigma_m, r.shape)
    cm = np.where(np.isfinite(r), np.round(100.0 * r), NO_RETURN_CM).astype(int)
    dist = np.full(72, NO_RETURN_CM, dtype=int)
    dist[:n_rays] = cm
    return ObstacleDistanceScan(
        t_s=float(t_s),
        distances_cm=dist,
        min_distance_cm=int(round(100 * min_range_m)),
        max_distance_cm=int(round(100 * max_range_m)),
        increment_deg=0,
        increment_f_deg=inc,
        angle_offset_deg=offset,
        frame=MAV_FRAME_BODY_FRD,
    )
