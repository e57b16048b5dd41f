"""The figure of a simulated run, like the paper's Figs. 20 and 21 (used by the CLI only).

Left: the corridor, the obstacles where they started (filled) and where they
went (their tracks), sensor sector snapshots along the drive, every reference
path the companion adopted (older ones lighter), and the driven (true) track.
Right: speed, tangential and radial acceleration against time, each with its
limit, computed from the simulator's truth trace.

On the map, from the simulator's truth: each collision (a red X at the vehicle, its
body and the obstacle's circle at that moment, "collision t=.. s, obstacle i"), and
each mover's closest approach (a line from the vehicle to the obstacle's centre at
that time, the obstacle's circle then, labelled with the clearance). Obstacles are
numbered as in the scenario and the report.

For each ``--vo-at`` snapshot (:class:`companion.avoid.snapshot.VOSnapshot`) a row
like the paper's Fig. 19: the velocity plane (vx, vy in m/s, the vehicle at the
origin) with every moving track's velocity obstacle (apex at its velocity, edges of
its grown radius as seen from the vehicle; the dashed disc bounds the part counted
within the horizon), the admissible candidates (coloured by cost, blocked ones grey),
the current velocity and the chosen one; the same zoomed on the admissible set; and
the map around the vehicle at that instant (tracks as believed with their grown
circles and velocities, the true obstacles, the sensor sector).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402
from matplotlib.patches import FancyArrowPatch, Rectangle, Wedge  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402

from companion.cli.plot import _corridor, _fill, _outline  # noqa: E402
from sitl.world import body_outline  # noqa: E402

__all__ = ["plot_run", "accelerations"]


def _sensor_wedge(ax, sensor, x_m: float, y_m: float, heading_rad: float, *, alpha: float):
    """The sensor's sector (range, field of view bisected by the heading) at a pose."""
    h = math.degrees(heading_rad)
    fov = sensor.fov_deg
    ax.add_patch(
        Wedge(
            (x_m, y_m),
            sensor.range_m,
            h - fov / 2,
            h + fov / 2,
            color="gold",
            alpha=alpha,
            lw=0,
            zorder=1,
        )
    )


def accelerations(trace: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s, tangential, radial) accelerations from a truth trace.

    tangential = dv/dt (central differences), radial = v x yaw rate.
    Columns of ``trace``: t_s, x_m, y_m, heading_rad, speed_m_s, yaw_rate_rad_s, ...
    """
    t, v, w = trace[:, 0], trace[:, 4], trace[:, 5]
    at = np.gradient(v, t) if t.size > 1 else np.zeros_like(t)
    return t, at, v * w


def plot_run(result, path: str | Path, *, title: str = "") -> Path:
    """Draw a :class:`companion.simulate.SimulationResult` into a PNG file."""
    sc = result.scenario
    trace = np.asarray(result.trace, float)
    snaps = tuple(getattr(result, "vo_snapshots", ()))
    fig = plt.figure(figsize=(15, _TOP_IN + _ROW_IN * len(snaps)))
    rows_gs = fig.add_gridspec(1 + len(snaps), 1, height_ratios=[_TOP_IN] + [_ROW_IN] * len(snaps))
    grid = rows_gs[0].subgridspec(3, 2, width_ratios=[2.2, 1.0])
    ax = fig.add_subplot(grid[:, 0])
    ax_v = fig.add_subplot(grid[0, 1])
    ax_t = fig.add_subplot(grid[1, 1], sharex=ax_v)
    ax_r = fig.add_subplot(grid[2, 1], sharex=ax_v)

    wp = np.asarray(sc.mission.waypoints_m, float)
    outer = _corridor(wp, np.asarray(sc.mission.widths_m, float))
    if outer is not None:
        _fill(ax, outer, color="0.92", zorder=0)
        _outline(ax, outer, color="0.45", lw=1.0, zorder=1)
    ax.plot(wp[:, 0], wp[:, 1], ":", color="0.6", lw=0.8, zorder=1)
    ax.plot(wp[:, 0], wp[:, 1], "s", color="0.35", ms=4, zorder=2)

    # sensor sector snapshots
    for snap in result.sensor_snapshots:
        _sensor_wedge(ax, sc.sensor, snap.x_m, snap.y_m, snap.heading_rad, alpha=0.12)

    # obstacles: start (filled) and track
    n_obs = len(sc.obstacles)
    for i, ob in enumerate(sc.obstacles):
        if trace.size and trace.shape[1] >= 6 + 2 * n_obs:
            ox, oy = trace[:, 6 + 2 * i], trace[:, 7 + 2 * i]
        else:
            x, y = ob.position_at(0.0)
            ox, oy = np.array([x]), np.array([y])
        ax.add_patch(CirclePatch((ox[0], oy[0]), ob.radius_m, color="k", zorder=4))
        ax.annotate(
            str(i),
            (ox[0], oy[0]),
            xytext=(0, ob.radius_m + 3),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize=7,
            color="0.2",
            zorder=9,
        )
        if ob.is_moving:
            ax.plot(ox, oy, "-", color="0.3", lw=0.8, zorder=3)
            ax.add_patch(
                CirclePatch((ox[-1], oy[-1]), ob.radius_m, fill=False, ec="k", ls="--", zorder=4)
            )

    # reference paths, older ones lighter
    n = len(result.plans)
    for k, plan in enumerate(result.plans):
        shade = 0.35 + 0.65 * (k + 1) / max(n, 1)
        ax.plot(
            plan.xy_m[:, 0],
            plan.xy_m[:, 1],
            "--",
            color=(0.1, 0.3, 0.9, shade),
            lw=1.0,
            zorder=5,
            label="reference paths" if k == n - 1 else None,
        )
    if trace.size:
        ax.plot(trace[:, 1], trace[:, 2], "-", color="crimson", lw=1.6, zorder=6, label="driven")
    truth_rep = result.report.get("truth", {})
    _mark_closest(ax, sc, truth_rep.get("closest_approach", ()))
    _mark_collisions(ax, sc, truth_rep.get("collision_events", ()))
    for k, snap in enumerate(snaps):
        ax.plot(snap.truth.x_m, snap.truth.y_m, "o", ms=9, mfc="none", mec="tab:blue", zorder=8)
        ax.annotate(
            f"VO {k + 1}",
            (snap.truth.x_m, snap.truth.y_m),
            xytext=(6, -12),
            textcoords="offset points",
            fontsize=7,
            color="tab:blue",
            zorder=9,
        )
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    rep = result.report
    ax.set_title(
        title
        or (
            f"{sc.name}: {'goal reached' if rep['reached_goal'] else 'goal NOT reached'}, "
            f"{rep['collisions']} collisions, {rep['replans']} replans, "
            f"min clearance {_fmt(rep['min_clearance_m'])} m"
        )
    )
    ax.legend(loc="best", fontsize=8)

    if trace.size:
        t, at, ar = accelerations(trace)
        veh = sc.vehicle
        ax_v.plot(t, trace[:, 4], color="crimson", lw=1.2)
        ax_v.axhline(veh.max_speed_m_s, color="0.4", ls="--", lw=0.8)
        ax_v.set_ylabel("speed (m/s)")
        ax_t.plot(t, at, color="tab:green", lw=1.0)
        for s in (1, -1):
            ax_t.axhline(s * veh.max_tangential_accel_m_s2, color="0.4", ls="--", lw=0.8)
        ax_t.set_ylabel("a_t (m/s^2)")
        ax_r.plot(t, ar, color="tab:purple", lw=1.0)
        for s in (1, -1):
            ax_r.axhline(s * veh.max_radial_accel_m_s2, color="0.4", ls="--", lw=0.8)
        ax_r.set_ylabel("a_r (m/s^2)")
        ax_r.set_xlabel("time (s)")
        for a in (ax_v, ax_t, ax_r):
            a.grid(True, alpha=0.3)
            for snap in snaps:
                a.axvline(snap.t_s, color="tab:blue", ls=":", lw=0.8)
        for k, snap in enumerate(snaps):
            ax_v.annotate(
                f"VO {k + 1}",
                (snap.t_s, 0.0),
                xycoords=("data", "axes fraction"),
                xytext=(2, 3),
                textcoords="offset points",
                fontsize=7,
                color="tab:blue",
            )

    for k, snap in enumerate(snaps):
        # velocity plane, zoom, its colour bar, (a gap for the bar's label), map
        row = rows_gs[1 + k].subgridspec(1, 5, width_ratios=[1.15, 1.0, 0.035, 0.12, 1.15])
        axes = [fig.add_subplot(row[0, j]) for j in (0, 1, 2, 4)]
        _plot_vo_row(fig, axes, snap, k + 1, sc, trace)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.2f}"


_TOP_IN = 7.0  # figure height of the map and time series, inches
_ROW_IN = 5.0  # figure height of one velocity-obstacle row, inches
_BOX = dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8)


def _mark_collisions(ax, sc, events) -> None:
    """A red X at the vehicle, its body and the obstacle's circle, and a label, per event."""
    veh = sc.vehicle
    for n, ev in enumerate(events):
        i = int(ev["obstacle"])
        r = sc.obstacles[i].radius_m if 0 <= i < len(sc.obstacles) else 0.0
        ox, oy = ev["obstacle_x_m"], ev["obstacle_y_m"]
        ax.add_patch(CirclePatch((ox, oy), r, fc=(1, 0, 0, 0.25), ec="red", lw=1.2, zorder=10))
        h = ev.get("heading_rad")
        if h is not None:
            corners = body_outline(ev["x_m"], ev["y_m"], h, veh.length_m, veh.width_m)
            ax.add_patch(
                PolygonPatch(corners, closed=True, fill=False, ec="red", lw=1.0, zorder=10)
            )
        ax.plot(
            ev["x_m"],
            ev["y_m"],
            "x",
            color="red",
            ms=12,
            mew=2.5,
            zorder=11,
            label="collision" if n == 0 else None,
        )
        ax.annotate(
            f"collision t={ev['t_s']:.1f} s, obstacle {i}",
            (ev["x_m"], ev["y_m"]),
            xytext=(10, 14 + 12 * (n % 3)),
            textcoords="offset points",
            fontsize=8,
            color="red",
            fontweight="bold",
            bbox=_BOX,
            arrowprops=dict(arrowstyle="-", color="red", lw=0.6),
            zorder=12,
        )


def _mark_closest(ax, sc, approaches) -> None:
    """Each mover's closest approach: vehicle-to-centre line, the circle then, the clearance."""
    n = 0
    for ca in approaches:
        if not ca.get("moving"):
            continue
        i = int(ca["obstacle"])
        (vx, vy), (ox, oy) = ca["vehicle_xy_m"], ca["obstacle_xy_m"]
        r = sc.obstacles[i].radius_m if 0 <= i < len(sc.obstacles) else 0.0
        ax.plot(
            [vx, ox],
            [vy, oy],
            "-",
            color="darkorange",
            lw=1.4,
            zorder=9,
            label="closest approach" if n == 0 else None,
        )
        ax.plot([vx], [vy], "o", color="darkorange", ms=3, zorder=9)
        ax.add_patch(
            CirclePatch((ox, oy), r, fill=False, ec="darkorange", ls="--", lw=1.0, zorder=9)
        )
        ax.annotate(
            f"obstacle {i}: {ca['clearance_m']:.2f} m at t={ca['t_s']:.1f} s",
            (0.5 * (vx + ox), 0.5 * (vy + oy)),
            xytext=(8, -16 - 11 * (n % 3)),
            textcoords="offset points",
            fontsize=7,
            color="darkorange",
            bbox=_BOX,
            zorder=12,
        )
        n += 1


def _arrow(ax, start, end, colour, lw: float, zorder: float = 8) -> None:
    """An arrow from ``start`` to ``end`` in data coordinates, clipped to the axes."""
    ax.add_patch(
        FancyArrowPatch(
            tuple(start),
            tuple(end),
            arrowstyle="-|>",
            mutation_scale=8 + 3 * lw,
            color=colour,
            lw=lw,
            shrinkA=0,
            shrinkB=0,
            zorder=zorder,
        )
    )


def _track_colour(k: int):
    return plt.get_cmap("tab10")((k + 1) % 10)  # tab10[0] (blue) is kept for the plan


def _wedge(apex, axis, half, far) -> np.ndarray:
    """(K, 2) polygon of the wedge from ``apex`` within ``half`` of ``axis``, to ``far``."""
    a = np.linspace(axis - half, axis + half, 41)
    arc = apex[None, :] + far * np.column_stack([np.cos(a), np.sin(a)])
    return np.vstack([apex[None, :], arc])


def _draw_velocity_plane(ax, snap, far: float, *, labels: bool) -> None:
    """Cones, horizon discs, candidates and the velocity arrows of one snapshot."""
    d = snap.decision
    geo = snap.cones()
    for k in range(snap.tracks.n):
        col = _track_colour(k)
        poly = _wedge(geo.apex_m_s[k], geo.axis_rad[k], geo.half_angle_rad[k], far)
        tid = int(snap.tracks.ids[k])
        ax.add_patch(
            PolygonPatch(
                poly,
                closed=True,
                fc=(*col[:3], 0.22),
                ec=col,
                lw=1.2,
                zorder=2,
                label=f"VO of track {tid} (R {geo.grown_radius_m[k]:.1f} m)" if labels else None,
            )
        )
        ax.add_patch(
            CirclePatch(
                tuple(geo.horizon_center_m_s[k]),
                geo.horizon_radius_m_s[k],
                fill=False,
                ec=col,
                ls="--",
                lw=0.9,
                zorder=2,
            )
        )
        ax.plot(*geo.apex_m_s[k], "o", color=col, ms=4, zorder=3)
        ax.annotate(
            f"v_B {tid}",
            tuple(geo.apex_m_s[k]),
            xytext=(4, 4),
            textcoords="offset points",
            fontsize=7,
            color=col,
            annotation_clip=True,
        )
    v = d.grid.velocities_m_s.reshape(-1, 2)
    blocked = d.blocked.reshape(-1)
    cost = d.cost.reshape(-1)
    free = ~blocked
    sc_ = None
    if free.any():
        sc_ = ax.scatter(
            v[free, 0],
            v[free, 1],
            c=cost[free],
            cmap="viridis",
            s=10,
            zorder=4,
            label="admissible, free (colour: cost)" if labels else None,
        )
    if blocked.any():
        ax.scatter(
            v[blocked, 0],
            v[blocked, 1],
            c="0.6",
            s=7,
            marker="s",
            zorder=4,
            label="admissible, blocked" if labels else None,
        )
    vn = snap.velocity_m_s
    vc = d.velocity_m_s
    _arrow(ax, (0, 0), vn, "k", 1.0, zorder=6)
    _arrow(ax, (0, 0), vc, "red", 2.4, zorder=7)
    ax.plot(*snap.desired_velocity_m_s, "+", color="tab:blue", ms=9, mew=1.5, zorder=5)
    if labels:
        # proxies for the arrows and the plan marker
        ax.plot([], [], "-", color="k", lw=1.0, label=f"current {np.hypot(*vn):.1f} m/s")
        ax.plot([], [], "-", color="red", lw=2.4, label=f"chosen {d.speed_m_s:.1f} m/s")
        ax.plot([], [], "+", color="tab:blue", ms=9, mew=1.5, label="plan's velocity")
        ax.plot(
            [],
            [],
            "--",
            color="0.3",
            lw=0.9,
            label=f"counted beyond (H {snap.params.horizon_s:g} s)",
        )
    return sc_


def _plot_vo_row(fig, axes, snap, number: int, sc, trace) -> None:
    ax_vo, ax_zoom, ax_bar, ax_map = axes
    d = snap.decision
    v_max = snap.vehicle.max_speed_m_s
    lim = 1.2 * v_max
    far = 4.0 * lim

    # -- the velocity plane
    _draw_velocity_plane(ax_vo, snap, far, labels=True)
    ax_vo.add_patch(CirclePatch((0, 0), v_max, fill=False, ec="0.5", ls=":", lw=0.8))
    ax_vo.axhline(0, color="0.7", lw=0.6)
    ax_vo.axvline(0, color="0.7", lw=0.6)
    ax_vo.plot(0, 0, "k^", ms=5)
    ax_vo.set_xlim(-lim, lim)
    ax_vo.set_ylim(-lim, lim)
    ax_vo.set_aspect("equal")
    ax_vo.set_xlabel("v east (m/s)")
    ax_vo.set_ylabel("v north (m/s)")
    src = "" if str(snap.source) == "backend" else ", recomputed"
    n = snap.tracks.n
    ax_vo.set_title(
        f"VO {number}: t = {snap.t_s:.2f} s, {d.status}{src} "
        f"({n} moving track{'' if n == 1 else 's'})",
        fontsize=10,
    )
    ax_vo.legend(loc="lower left", fontsize=6.5, framealpha=0.85)
    ax_vo.grid(True, alpha=0.2)

    # -- zoom on the admissible set
    sc_ = _draw_velocity_plane(ax_zoom, snap, far, labels=False)
    v = d.grid.velocities_m_s.reshape(-1, 2)
    pts = np.vstack([v, snap.velocity_m_s[None, :], d.velocity_m_s[None, :]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = 0.5 * (lo + hi)
    half = max(0.6 * float(np.max(hi - lo)), 0.25)
    ax_zoom.set_xlim(c[0] - half, c[0] + half)
    ax_zoom.set_ylim(c[1] - half, c[1] + half)
    ax_zoom.set_aspect("equal")
    ax_zoom.set_xlabel("v east (m/s)")
    n_blocked = int(d.blocked.sum())
    ax_zoom.set_title(
        f"admissible set {d.grid.shape[0]} x {d.grid.shape[1]}: {n_blocked} blocked; "
        f"chosen {d.speed_m_s:.2f} m/s at {math.degrees(d.heading_rad):.0f} deg",
        fontsize=9,
    )
    ax_zoom.text(
        0.02,
        0.02,
        d.reason,
        transform=ax_zoom.transAxes,
        fontsize=7,
        va="bottom",
        bbox=_BOX,
    )
    if sc_ is not None:
        fig.colorbar(sc_, cax=ax_bar, label="cost (free candidates)")
    else:
        ax_bar.set_axis_off()
    ax_vo.add_patch(
        Rectangle(
            (c[0] - half, c[1] - half), 2 * half, 2 * half, fill=False, ec="0.3", ls="--", lw=0.7
        )
    )
    ax_zoom.grid(True, alpha=0.2)

    # -- the map around the vehicle at that instant
    _plot_vo_map(ax_map, snap, sc, trace)


def _plot_vo_map(ax, snap, sc, trace) -> None:
    tr, est = snap.truth, snap.estimate
    lead_s = 2.0  # velocity arrows show this much motion
    wp = np.asarray(sc.mission.waypoints_m, float)
    outer = _corridor(wp, np.asarray(sc.mission.widths_m, float))
    if outer is not None:
        _fill(ax, outer, color="0.92", zorder=0)
        _outline(ax, outer, color="0.45", lw=1.0, zorder=1)
    _sensor_wedge(ax, sc.sensor, tr.x_m, tr.y_m, tr.heading_rad, alpha=0.15)
    if trace.size:
        past = trace[:, 0] <= snap.t_s + 1e-9
        ax.plot(trace[past, 1], trace[past, 2], "-", color="crimson", lw=1.2, zorder=3)
    # the true obstacles
    for i in range(snap.obstacles_xy_m.shape[0]):
        x, y = snap.obstacles_xy_m[i]
        ax.add_patch(CirclePatch((x, y), snap.obstacles_radius_m[i], color="0.25", zorder=4))
        if snap.obstacles_moving[i]:
            vx, vy = snap.obstacles_velocity_m_s[i]
            _arrow(ax, (x, y), (x + lead_s * vx, y + lead_s * vy), "0.25", 1.0, zorder=4)
        ax.annotate(
            str(i),
            (x, y),
            xytext=(0, 6),
            textcoords="offset points",
            ha="center",
            fontsize=7,
            color="0.2",
            zorder=9,
            annotation_clip=True,
        )
    # the tracks as believed
    geo = snap.cones()
    for k in range(snap.tracks.n):
        col = _track_colour(k)
        (x, y), r = snap.tracks.centers_m[k], snap.tracks.radii_m[k]
        ax.add_patch(CirclePatch((x, y), r, fill=False, ec=col, lw=1.6, zorder=5))
        ax.add_patch(
            CirclePatch(
                (x, y), geo.grown_radius_m[k], fill=False, ec=col, ls="--", lw=0.9, zorder=5
            )
        )
        vx, vy = snap.tracks.velocities_m_s[k]
        _arrow(ax, (x, y), (x + lead_s * vx, y + lead_s * vy), col, 1.4, zorder=6)
        ax.annotate(
            f"track {int(snap.tracks.ids[k])}",
            (x, y),
            xytext=(6, -10),
            textcoords="offset points",
            fontsize=7,
            color=col,
            annotation_clip=True,
        )
    for x, y, r in snap.static_circles_m:
        ax.add_patch(CirclePatch((x, y), r, fill=False, ec="tab:brown", lw=1.2, zorder=5))
    # the vehicle: true body, estimate, current and chosen velocity
    veh = sc.vehicle
    ax.add_patch(
        PolygonPatch(
            body_outline(tr.x_m, tr.y_m, tr.heading_rad, veh.length_m, veh.width_m),
            closed=True,
            fc="crimson",
            ec="k",
            lw=0.6,
            zorder=7,
        )
    )
    ax.plot(est.x_m, est.y_m, ".", color="k", ms=4, zorder=8)
    vn, vc = snap.velocity_m_s, snap.decision.velocity_m_s
    for vel, col, lw in ((vn, "k", 1.0), (vc, "red", 2.2)):
        _arrow(
            ax, (est.x_m, est.y_m), (est.x_m + lead_s * vel[0], est.y_m + lead_s * vel[1]), col, lw
        )
    # window: the vehicle and every track (and true mover) within the sensor's range
    pts = [np.array([[tr.x_m, tr.y_m]]), snap.tracks.centers_m]
    near = np.hypot(*(snap.obstacles_xy_m - [tr.x_m, tr.y_m]).T) <= sc.sensor.range_m
    pts.append(snap.obstacles_xy_m[near])
    pts = np.vstack(pts)
    c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    half = max(0.55 * float(np.max(pts.max(axis=0) - pts.min(axis=0))) + 4.0, 15.0)
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(
        f"t = {snap.t_s:.2f} s: tracks (dashed: grown), truth grey, arrows {lead_s:g} s",
        fontsize=9,
    )
    ax.grid(True, alpha=0.2)
