"""Plots of a plan, like the paper's figures (matplotlib, Agg backend; used by the CLI only).

Left: the corridor (as given, and shrunk for the vehicle's body) and its cells, the
gates of every stage, the primitive path dashed, the smoothed path solid, obstacles
(filled) with their grown outlines (dotted), turning points. Right: curvature and
the velocity profile against arc length.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402

__all__ = ["plot_plan"]


def _fill(ax, geom, **kw):
    polys = list(geom.geoms) if hasattr(geom, "geoms") else [geom]
    for poly in polys:
        if poly.is_empty or not hasattr(poly, "exterior"):
            continue
        x, y = poly.exterior.xy
        ax.fill(x, y, **kw)


def _outline(ax, geom, **kw):
    polys = list(geom.geoms) if hasattr(geom, "geoms") else [geom]
    for poly in polys:
        if poly.is_empty:
            continue
        rings = [poly.exterior, *poly.interiors] if hasattr(poly, "exterior") else [poly]
        for ring in rings:
            x, y = ring.xy
            ax.plot(x, y, **kw)


def _corridor(waypoints, widths):
    legs = []
    for a, b, w in zip(waypoints[:-1], waypoints[1:], widths, strict=False):
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.isfinite(w) and w > 0):
            continue
        geom = shapely.LineString([a, b]) if np.linalg.norm(b - a) > 0 else shapely.Point(a)
        legs.append(geom.buffer(0.5 * float(w), quad_segs=16))
    return shapely.union_all(legs) if legs else None


def _cell_polygons(cells):
    for name in ("polygons", "cell_polygons"):
        polys = getattr(cells, name, None)
        if polys is not None:
            return list(polys)
    inner = getattr(cells, "cells", None)
    if inner is not None:
        return [getattr(c, "polygon", c) for c in inner]
    return []


def plot_plan(result, path: str | Path, *, title: str = "") -> Path:
    """Draw ``result`` (a :class:`~companion.plan.planner.PlanResult`) into a PNG file."""
    req = result.request
    wp = np.asarray(req.waypoints_m, float).reshape(-1, 2)
    widths = np.asarray(req.widths_m, float).reshape(-1)
    fig = plt.figure(figsize=(14, 6.5))
    grid = fig.add_gridspec(2, 2, width_ratios=[2.2, 1.0])
    ax = fig.add_subplot(grid[:, 0])
    ax_k = fig.add_subplot(grid[0, 1])
    ax_v = fig.add_subplot(grid[1, 1], sharex=ax_k)

    outer = _corridor(wp, widths)
    if outer is not None:
        _fill(ax, outer, color="0.92", zorder=0)
        _outline(ax, outer, color="0.45", lw=1.0, zorder=1)
    if result.route is not None:
        shrunk = _corridor(result.route.waypoints_m, result.route.widths_m)
        if shrunk is not None:
            _outline(ax, shrunk, color="0.6", lw=0.7, ls="--", zorder=1)
    for poly in _cell_polygons(result.cells) if result.cells is not None else []:
        try:
            _outline(ax, poly, color="tab:gray", lw=0.5, alpha=0.7, zorder=1)
        except (AttributeError, TypeError, ValueError):
            continue
    ax.plot(wp[:, 0], wp[:, 1], ":", color="0.5", lw=0.8, zorder=1)
    ax.plot(wp[:, 0], wp[:, 1], "s", color="0.3", ms=4, zorder=2, label="waypoints")

    for k, stage in enumerate(result.stages):
        pts = np.asarray(stage.points_m, float).reshape(-1, 2)
        ax.plot(
            pts[:, 0],
            pts[:, 1],
            ".",
            color="tab:blue",
            ms=2.5,
            zorder=2,
            label="gates" if k == 0 else None,
        )
    for i, ob in enumerate(req.obstacles):
        ax.add_patch(CirclePatch(ob.center_m, ob.radius_m, color="k", zorder=3))
        ax.add_patch(
            CirclePatch(
                ob.center_m, ob.radius_m + req.grow_m, fill=False, ls=":", color="k", zorder=3
            )
        )
        ax.annotate(str(i + 1), ob.center_m, color="w", ha="center", va="center", fontsize=6)
    pp = np.asarray(result.primitive_path_m, float).reshape(-1, 2)
    if pp.shape[0]:
        ax.plot(
            pp[:, 0], pp[:, 1], "--", color="tab:orange", lw=1.2, zorder=4, label="primitive path"
        )
        ax.plot(pp[:, 0], pp[:, 1], "o", color="tab:orange", ms=3.5, zorder=4)
    traj = result.trajectory
    if traj.s_m.size:
        ax.plot(traj.x_m, traj.y_m, "-", color="tab:red", lw=1.8, zorder=5, label="smoothed path")
    tp = np.asarray(result.turning_points_m, float).reshape(-1, 2)
    if tp.shape[0]:
        ax.plot(tp[:, 0], tp[:, 1], "x", color="tab:purple", ms=6, zorder=6, label="turning points")
    pose = req.start_pose
    ax.plot([pose.x_m], [pose.y_m], "^", color="tab:green", ms=8, zorder=6, label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    status = "ok" if result.ok else f"infeasible: {result.reason}"
    cl, cc, ck = req.params.weights
    ax.set_title(f"{title} (cl, cc, ck) = ({cl:g}, {cc:g}, {ck:g}) - {status}", fontsize=9)
    ax.legend(loc="best", fontsize=7)
    ax.grid(alpha=0.3)

    if traj.s_m.size:
        ax_k.plot(traj.s_m, traj.curvature_1_m, color="tab:red", lw=1.0)
        ax_v.plot(traj.s_m, traj.speed_m_s, color="tab:blue", lw=1.2, label="speed")
        ax_v.axhline(req.limits.max_speed_m_s, color="0.5", ls=":", lw=0.8, label="max speed")
        ax_v.legend(loc="best", fontsize=7)
    ax_k.set_ylabel("curvature (1/m)")
    ax_k.grid(alpha=0.3)
    ax_v.set_ylabel("speed (m/s)")
    ax_v.set_xlabel("arc length s (m)")
    ax_v.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
