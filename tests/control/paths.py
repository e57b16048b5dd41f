"""Paths and a vehicle for the control tests (not a test module).

* :func:`trajectory_from_xy`: a :class:`Trajectory` through sampled points, with
  arc length, tangent and curvature computed from the samples, and a speed profile
  (constant, or ramping down to ``v_end`` over the last metres at ``decel``);
* :func:`straight`, :func:`circle`, :func:`hairpin`, :func:`sine`, :func:`kink`;
* :func:`drive`: a unicycle with first-order speed and yaw-rate lags following a
  :class:`PathTracker` at the control rate.
"""

from __future__ import annotations

import math

import numpy as np

from companion.control.pure_pursuit import PathTracker, PurePursuitParams
from companion.plan.types import Trajectory


def trajectory_from_xy(xy, speed_m_s=5.0, v_end=None, decel=3.0) -> Trajectory:
    xy = np.asarray(xy, float)
    d = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(d)])
    dx, dy = np.gradient(xy[:, 0], s), np.gradient(xy[:, 1], s)
    heading = np.arctan2(dy, dx)
    ddx, ddy = np.gradient(dx, s), np.gradient(dy, s)
    kappa = (dx * ddy - dy * ddx) / np.maximum((dx * dx + dy * dy) ** 1.5, 1e-12)
    v = np.full(s.shape, float(speed_m_s))
    if v_end is not None:
        v = np.minimum(v, np.sqrt(v_end**2 + 2.0 * decel * (s[-1] - s)))
    ds = np.diff(s)
    vm = 0.5 * (v[1:] + v[:-1])
    t = np.concatenate([[0.0], np.cumsum(ds / np.maximum(vm, 1e-3))])
    return Trajectory(
        s_m=s,
        x_m=xy[:, 0],
        y_m=xy[:, 1],
        heading_rad=heading,
        curvature_1_m=kappa,
        speed_m_s=v,
        t_s=t,
    )


def straight(length_m=100.0, spacing=0.25, **kw) -> Trajectory:
    x = np.arange(0.0, length_m + 1e-9, spacing)
    return trajectory_from_xy(np.column_stack([x, np.zeros_like(x)]), **kw)


def circle(radius_m=20.0, turns=1.5, spacing=0.25, **kw) -> Trajectory:
    """Counter-clockwise circle centred at (0, R), starting at the origin heading east."""
    n = int(turns * 2 * math.pi * radius_m / spacing) + 1
    a = np.linspace(0.0, turns * 2 * math.pi, n)
    xy = np.column_stack([radius_m * np.sin(a), radius_m * (1.0 - np.cos(a))])
    return trajectory_from_xy(xy, **kw)


def hairpin(leg_m=40.0, gap_m=4.0, spacing=0.25, **kw) -> Trajectory:
    """East along y = 0, a half circle of diameter gap_m, west along y = gap_m."""
    x1 = np.arange(0.0, leg_m, spacing)
    r = gap_m / 2.0
    a = np.arange(0.0, math.pi, spacing / r)
    arc = np.column_stack([leg_m + r * np.sin(a), r - r * np.cos(a)])
    x2 = np.arange(leg_m, -1e-9, -spacing)
    xy = np.vstack([np.column_stack([x1, 0 * x1]), arc, np.column_stack([x2, gap_m + 0 * x2])])
    return trajectory_from_xy(xy, **kw)


def sine(length_m=200.0, amplitude_m=3.0, wavelength_m=40.0, spacing=0.25, **kw) -> Trajectory:
    x = np.arange(0.0, length_m + 1e-9, spacing)
    return trajectory_from_xy(
        np.column_stack([x, amplitude_m * np.sin(2 * np.pi * x / wavelength_m)]), **kw
    )


def kink(turn_deg=30.0, radius_m=0.04, leg_m=8.0, spacing=0.25, **kw) -> Trajectory:
    """East along y = 0 for ``leg_m``, a left turn of ``turn_deg`` on a ``radius_m`` arc
    (a corner such as two close gates give a plan), then ``leg_m`` straight on."""
    a = math.radians(turn_deg)
    x1 = np.arange(0.0, leg_m, spacing)
    th = np.linspace(0.0, a, 8)
    arc = np.column_stack([leg_m + radius_m * np.sin(th), radius_m * (1.0 - np.cos(th))])
    d = np.arange(spacing, leg_m, spacing)
    leg2 = arc[-1] + np.column_stack([d * math.cos(a), d * math.sin(a)])
    leg1 = np.column_stack([x1, np.zeros_like(x1)])
    return trajectory_from_xy(np.vstack([leg1, arc, leg2]), **kw)


def drive(
    traj: Trajectory,
    start,
    *,
    params: PurePursuitParams | None = None,
    duration_s=30.0,
    dt_s=0.01,
    control_dt_s=0.05,
    tau_v_s=0.3,
    tau_w_s=0.15,
    speed0=None,
):
    """Unicycle with lags following the tracker. Returns dict of arrays per control step."""
    x, y, psi = (float(v) for v in start)
    v = float(traj.speed_m_s[0]) if speed0 is None else float(speed0)
    w = 0.0
    tracker = PathTracker(traj, params)
    every = int(round(control_dt_s / dt_s))
    log = {
        k: []
        for k in ("t", "x", "y", "psi", "v", "w", "cte", "s", "k", "L", "wcmd", "vcmd", "arrived")
    }
    cmd = None
    for i in range(int(round(duration_s / dt_s))):
        if i % every == 0:
            cmd = tracker.step(x, y, psi, v)
            for key, val in (
                ("t", i * dt_s),
                ("x", x),
                ("y", y),
                ("psi", psi),
                ("v", v),
                ("w", w),
                ("cte", cmd.cross_track_m),
                ("s", cmd.s_m),
                ("k", cmd.curvature_1_m),
                ("L", cmd.lookahead_m),
                ("wcmd", cmd.yaw_rate_rad_s),
                ("vcmd", cmd.speed_m_s),
                ("arrived", cmd.arrived),
            ):
                log[key].append(val)
        v_new = cmd.speed_m_s + (v - cmd.speed_m_s) * math.exp(-dt_s / tau_v_s)
        w_new = cmd.yaw_rate_rad_s + (w - cmd.yaw_rate_rad_s) * math.exp(-dt_s / tau_w_s)
        vm, wm = 0.5 * (v + v_new), 0.5 * (w + w_new)
        pm = psi + 0.5 * wm * dt_s
        x += vm * math.cos(pm) * dt_s
        y += vm * math.sin(pm) * dt_s
        psi = math.atan2(math.sin(psi + wm * dt_s), math.cos(psi + wm * dt_s))
        v, w = v_new, w_new
    return {k: np.array(val) for k, val in log.items()}


def drive_with_filter(
    traj: Trajectory,
    start,
    seed: int,
    *,
    params: PurePursuitParams | None = None,
    duration_s=60.0,
    sigma_m=0.2,
    dt_s=0.01,
    control_every=5,
    measure_every=10,
    tau_v_s=0.3,
    tau_w_s=0.15,
    at_max=3.0,
):
    """Closed loop as in the field: noisy 10 Hz fixes -> PoseFilter -> PathTracker at 20 Hz
    -> a lagged, acceleration-limited unicycle. Returns the truth cross-track errors
    (after 2 s), the final truth state and the last command."""
    from companion.control.progress import project
    from companion.estimate.pose import PoseFilter

    rng = np.random.default_rng(seed)
    x, y, psi = (float(v) for v in start)
    v = w = 0.0
    f = PoseFilter()
    tracker = PathTracker(traj, params)
    cmd, prev, last_s = None, (None, None), None
    ctes = []
    for i in range(int(round(duration_s / dt_s))):
        t = i * dt_s
        if i % measure_every == 0:
            f.update_position(t, x + rng.normal(0, sigma_m), y + rng.normal(0, sigma_m), sigma_m)
            f.update_heading(t, psi + rng.normal(0, 0.01))
            f.update_velocity(
                t, v * math.cos(psi) + rng.normal(0, 0.05), v * math.sin(psi) + rng.normal(0, 0.05)
            )
        if i % control_every == 0:
            f.predict(t, *prev)
            e = f.estimate
            cmd = tracker.step(e.x_m, e.y_m, e.heading_rad, e.speed_m_s)
            prev = (cmd.speed_m_s, cmd.yaw_rate_rad_s)
            truth = project(traj, x, y, last_s)
            last_s = truth.s_m
            if t > 2.0:
                ctes.append(truth.cross_track_m)
            if cmd.arrived and v < 0.05:
                break
        v_new = cmd.speed_m_s + (v - cmd.speed_m_s) * math.exp(-dt_s / tau_v_s)
        v_new = v + float(np.clip(v_new - v, -at_max * dt_s, at_max * dt_s))
        w_new = cmd.yaw_rate_rad_s + (w - cmd.yaw_rate_rad_s) * math.exp(-dt_s / tau_w_s)
        vm, wm = 0.5 * (v + v_new), 0.5 * (w + w_new)
        pm = psi + 0.5 * wm * dt_s
        x += vm * math.cos(pm) * dt_s
        y += vm * math.sin(pm) * dt_s
        psi = math.atan2(math.sin(psi + wm * dt_s), math.cos(psi + wm * dt_s))
        v, w = v_new, w_new
    return np.array(ctes), (x, y, psi, v), cmd
