"""A small closed-loop kinematic simulation for the velocity-obstacle tests.

Unicycle vehicle (the commanded speed and yaw rate are applied for one period; the
manoeuvre keeps them within at_max and ar_max), circles moving at constant velocity,
seeded white noise on the observed centres (paper Sec. 5: 0.2 m). The body is a 3 x 2 m
rectangle; a collision is a real overlap of that rectangle with a circle.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import shapely

from companion.avoid import MovingTracks, StaticScene, VehicleModel, VOParams, choose_velocity
from companion.plan.types import Pose

LENGTH_M, WIDTH_M = 3.0, 2.0
VEHICLE = VehicleModel(
    max_speed_m_s=6.0,
    max_tangential_accel_m_s2=3.0,
    max_radial_accel_m_s2=5.0,
    max_yaw_rate_rad_s=1.5,
    length_m=LENGTH_M,
    width_m=WIDTH_M,  # body radius: half the diagonal, 1.80 m
)


def body_polygon(x, y, heading) -> shapely.Polygon:
    c, s = math.cos(heading), math.sin(heading)
    hl, hw = 0.5 * LENGTH_M, 0.5 * WIDTH_M
    pts = [
        (x + c * a - s * b, y + s * a + c * b)
        for a, b in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))
    ]
    return shapely.Polygon(pts)


def rect_circle_gap(x, y, heading, cx, cy, r) -> float:
    """Distance from the body rectangle to a circle (< 0: overlap), m."""
    dx, dy = cx - x, cy - y
    c, s = math.cos(heading), math.sin(heading)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    qx = max(abs(lx) - 0.5 * LENGTH_M, 0.0)
    qy = max(abs(ly) - 0.5 * WIDTH_M, 0.0)
    inside = abs(lx) <= 0.5 * LENGTH_M and abs(ly) <= 0.5 * WIDTH_M
    return -r if inside else math.hypot(qx, qy) - r


@dataclasses.dataclass
class Run:
    xy: np.ndarray  # (K, 2)
    heading: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    decisions: list
    min_gap_m: float  # least rectangle-circle gap over the run (< 0: collision)
    min_wall_gap_m: float  # least distance of the body inside the corridor (< 0: out of it)
    obstacle_xy: np.ndarray  # (K, O, 2) true centres


def simulate(
    start: Pose,
    goal_xy,
    centers0,
    velocities,
    radii,
    *,
    cruise_m_s: float = 5.0,
    duration_s: float = 30.0,
    edges=None,
    edge_offset_m: float = 0.0,
    corridor=None,
    noise_m: float = 0.2,
    sigma_m: float = 0.2,
    seed: int = 0,
    params: VOParams | None = None,
    stop_at_goal_m: float = 2.0,
) -> Run:
    p = params or VOParams()
    dt = p.dt_s
    rng = np.random.default_rng(seed)
    c0 = np.asarray(centers0, float).reshape(-1, 2)
    vel = np.asarray(velocities, float).reshape(-1, 2)
    rad = np.asarray(radii, float).reshape(-1)
    n = c0.shape[0]
    ids = np.arange(n) + 100
    scene = StaticScene(
        edges_m=np.zeros((0, 2, 2)) if edges is None else edges, edge_offset_m=edge_offset_m
    )
    goal = np.asarray(goal_xy, float)
    x, y, h, v = start.x_m, start.y_m, start.heading_rad, start.speed_m_s
    prev = None
    xs, hs, vs, ws, decs, obs = [], [], [], [], [], []
    min_gap = math.inf
    min_wall = math.inf
    for k in range(int(round(duration_s / dt))):
        t = k * dt
        true_c = c0 + vel * t
        seen = true_c + rng.normal(0.0, noise_m, true_c.shape) if noise_m > 0 else true_c
        tracks = MovingTracks(seen, rad, vel, np.full(n, sigma_m), ids)
        to_goal = goal - np.array([x, y])
        dist = float(np.hypot(*to_goal))
        if dist < stop_at_goal_m:
            break
        desired = min(cruise_m_s, dist) * to_goal / dist
        d = choose_velocity(
            Pose(x, y, h, v),
            VEHICLE,
            tracks,
            attractor_m=goal,
            desired_velocity_m_s=desired,
            scene=scene,
            previous=prev,
            params=p,
        )
        prev = d
        xs.append((x, y))
        hs.append(h)
        vs.append(v)
        ws.append(d.yaw_rate_rad_s)
        decs.append(d)
        obs.append(true_c)
        for (cx, cy), r in zip(true_c, rad, strict=True):
            min_gap = min(min_gap, rect_circle_gap(x, y, h, cx, cy, r))
        if corridor is not None:
            body = body_polygon(x, y, h)
            inside = corridor.contains(body)
            min_wall = min(min_wall, body.distance(corridor.exterior) if inside else -1.0)
        # unicycle step: the speed moves to the command, the heading turns at the yaw rate
        v_new = d.speed_m_s
        h_new = h + d.yaw_rate_rad_s * dt
        h_mid = 0.5 * (h + h_new)
        x += 0.5 * (v + v_new) * dt * math.cos(h_mid)
        y += 0.5 * (v + v_new) * dt * math.sin(h_mid)
        h, v = h_new, v_new
    return Run(
        xy=np.array(xs),
        heading=np.array(hs),
        speed=np.array(vs),
        yaw_rate=np.array(ws),
        decisions=decs,
        min_gap_m=min_gap,
        min_wall_gap_m=min_wall,
        obstacle_xy=np.array(obs),
    )
