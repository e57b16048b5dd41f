"""First collision along a manoeuvre held beyond one step (the brake rule's judge).

A cone assumes the candidate velocity is held for ever. When every candidate is
blocked, that is the wrong question: a vehicle that brakes keeps braking to a stop, one
that accelerates away keeps accelerating, one that turns keeps turning. Here each
candidate is continued as the manoeuvre it starts: its speed changes at the candidate's
own rate ``(v' - v) / dt`` (at most at_max) until ``v_lo`` or ``v_hi``, then holds; its
heading turns at the candidate's yaw rate ``dpsi / dt``, cut to ``ar_max / v(t)`` as the
speed grows, until it has turned ``turn_cap_rad``, then goes straight. So a stopped
vehicle facing a wall can judge "turn away while pulling off" against "stay put".
The path is integrated every ``dt_s`` up to the horizon (midpoint rule) and its first
collision with the moving tracks (moving at their velocities), the static circles and
the corridor edges is found at those samples: a collision shorter than one sample can
be missed, so the radii must exceed the distance covered in one sample.
"""

from __future__ import annotations

import numpy as np

__all__ = ["profile_positions", "first_collision_s"]

# the moving tracks' distances are computed this many (sample, track, path) at a time:
# 32 KiB of float32 an array, so that a block's few arrays stay well under the C
# allocator's 128 KiB mmap / trim thresholds (bigger temporaries were handed back to the
# system and faulted in afresh, page by page, at every decision: most of the judge's time)
_BLOCK_ELEMENTS = 8192


def profile_positions(
    position_m,
    speed_m_s: float,
    heading_rad: float,
    target_speeds_m_s,
    steer_fractions,
    *,
    dt_s: float,
    n_steps: int,
    v_lo: float,
    v_hi: float,
    max_tangential_accel_m_s2: float,
    max_radial_accel_m_s2: float,
    max_yaw_rate_rad_s: float,
    turn_cap_rad: float,
    go_after_turn=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (C, K, 2) and headings (C, K) of C manoeuvres at the times ``dt_s * (1..K)``.

    Candidate ``c`` starts at ``speed_m_s`` and ``heading_rad``. Its speed changes at
    ``(target_speeds_m_s[c] - speed_m_s) / dt_s`` until ``v_lo`` or ``v_hi``; it steers
    at ``steer_fractions[c]`` (in [-1, 1]) of the yaw rate allowed at its speed,
    ``min(yaw_rate_max, ar_max / v)`` (so braking tightens the turn), until it has turned
    ``turn_cap_rad``, then goes straight. Where ``go_after_turn[c]`` is set (a braking
    candidate that steers), it accelerates at at_max once that turn is done: "turn away,
    then pull off", the way out for a vehicle stopped facing a wall.
    """
    t = np.arange(0, n_steps + 1) * dt_s  # (K+1,) with t = 0
    vt = np.asarray(target_speeds_m_s, float).reshape(-1, 1)
    frac = np.minimum(np.maximum(np.asarray(steer_fractions, float).reshape(-1, 1), -1.0), 1.0)
    v0 = float(speed_m_s)
    acc = (vt - v0) / dt_s
    speed = v0 + acc * t[None, :]  # (C, K+1), held within the window
    np.minimum(np.maximum(speed, min(v_lo, v0), out=speed), max(v_hi, v0), out=speed)
    allowed = np.minimum(max_yaw_rate_rad_s, max_radial_accel_m_s2 / np.maximum(speed, 1e-6))
    rate = frac * allowed
    turned = np.empty_like(rate)
    turned[:, 0] = 0.0
    step = rate[:, 1:] + rate[:, :-1]
    step *= 0.5
    step *= dt_s
    np.cumsum(step, axis=1, out=turned[:, 1:])
    done = np.abs(turned) >= turn_cap_rad
    np.minimum(np.maximum(turned, -turn_cap_rad, out=turned), turn_cap_rad, out=turned)
    if go_after_turn is not None:
        go = np.asarray(go_after_turn, bool).reshape(-1, 1) & done
        first = np.where(go.any(axis=1), np.argmax(go, axis=1), t.size)  # (C,)
        at = np.minimum(first, t.size - 1)
        t_go = np.where(first < t.size, t[at], np.inf)[:, None]
        v_go = speed[np.arange(speed.shape[0]), at][:, None]
        pull = np.minimum(v_hi, v_go + max_tangential_accel_m_s2 * (t[None, :] - t_go))
        speed = np.where(t[None, :] > t_go, np.maximum(speed, pull), speed)
    psi = heading_rad + turned
    ds = speed[:, 1:] + speed[:, :-1]
    ds *= 0.5
    ds *= dt_s
    pm = psi[:, 1:] + psi[:, :-1]
    pm *= 0.5
    a = np.asarray(position_m, float)
    out = np.empty(ds.shape + (2,))
    for axis, trig in ((0, np.cos), (1, np.sin)):
        step = trig(pm)
        step *= ds
        np.cumsum(step, axis=1, out=step)
        np.add(a[axis], step, out=out[..., axis])
    return out, psi[:, 1:]


def first_collision_s(
    points_m,
    times_s,
    centers_m,
    radii_m,
    velocities_m_s,
    circles_m=None,
    circle_radii_m=None,
    edges_m=None,
    edge_clearance_m=0.0,
) -> np.ndarray:
    """First sampled time each path (C, K, 2) comes within a grown obstacle; inf if never.

    Several sets of radii (levels, e.g. the body alone and the body with its margins) are
    judged in one pass over the distances.

    Parameters
    ----------
    points_m : (C, K, 2) positions at ``times_s`` (K,), m
    centers_m, velocities_m_s : moving tracks (O, 2) and their velocities (O, 2)
    radii_m : (L, O) radii of the tracks at each of L levels, m
    circles_m : (S, 2) static centres, optional; ``circle_radii_m`` (L, S) their radii
    edges_m : (E, 2, 2) corridor edges, optional; ``edge_clearance_m`` their clearance at
        each level, m: a sequence of L floats or arrays broadcast to (C, E, K) (it may
        depend on the heading)

    Returns
    -------
    (L, C) ndarray
        First time, s, per level and path.
    """
    # float32 halves the memory traffic of the distances; centimetres are plenty. Time
    # major, (K, N, C): the candidates, along which every operand runs, are numpy's inner
    # loop, and a block of samples is a contiguous slice
    t = np.asarray(times_s, float)
    pts = np.asarray(points_m, np.float32)
    n_paths = pts.shape[0]
    px = np.ascontiguousarray(pts[..., 0].T)  # (K, C)
    py = np.ascontiguousarray(pts[..., 1].T)
    radii = np.atleast_2d(np.asarray(radii_m, np.float32))
    n_levels = radii.shape[0]
    hit = np.zeros((n_levels, t.size, n_paths), bool)  # (L, K, C)
    if circles_m is not None and len(circles_m):
        s = np.asarray(circles_m, np.float32).reshape(-1, 2)
        rs = np.atleast_2d(np.asarray(circle_radii_m, np.float32))
        _hit_discs(hit, px, py, s[None, :, 0], s[None, :, 1], rs * rs)
    if edges_m is not None and len(edges_m):
        # path major (C, E, K), the layout of the clearances
        ex, ey = pts[..., 0], pts[..., 1]  # (C, K)
        e = np.asarray(edges_m, np.float32).reshape(-1, 2, 2)
        p0 = e[:, 0, :]
        seg = e[:, 1, :] - p0
        ll = np.maximum((seg * seg).sum(axis=1), 1e-12)
        rx = ex[:, None, :] - p0[None, :, 0:1]  # (C, E, K)
        ry = ey[:, None, :] - p0[None, :, 1:2]
        q = (rx * seg[None, :, 0:1] + ry * seg[None, :, 1:2]) / ll[None, :, None]
        q = np.minimum(np.maximum(q, 0, out=q), 1, out=q)
        dx = rx - q * seg[None, :, 0:1]
        dy = ry - q * seg[None, :, 1:2]
        d2 = dx * dx + dy * dy
        for lvl in range(n_levels):
            clear = np.asarray(edge_clearance_m[lvl], np.float32)
            hit[lvl] |= (d2 < clear * clear).any(axis=1).T
    c = np.asarray(centers_m, float).reshape(-1, 2)
    if c.shape[0]:
        v = np.asarray(velocities_m_s, float).reshape(-1, 2)
        bx = (c[None, :, 0] + v[None, :, 0] * t[:, None]).astype(np.float32)  # (K, O)
        by = (c[None, :, 1] + v[None, :, 1] * t[:, None]).astype(np.float32)
        # the (K, O, C) distances a block of samples at a time, in order (see
        # _BLOCK_ELEMENTS); once every path has met something at every level, the later
        # samples cannot change a first collision
        block = max(1, _BLOCK_ELEMENTS // (n_paths * c.shape[0]))
        r2 = radii * radii
        for k0 in range(0, t.size, block):
            if k0 and hit[:, :k0].any(axis=1).all():
                break
            k1 = k0 + block
            _hit_discs(hit[:, k0:k1], px[k0:k1], py[k0:k1], bx[k0:k1], by[k0:k1], r2)
    return np.where(hit.any(axis=1), t[np.argmax(hit, axis=1)], np.inf)


def _hit_discs(hit, px, py, bx, by, radii_sq) -> None:
    """Mark in ``hit`` (L, K, C) the path samples within any of N discs at each level.

    ``px``, ``py`` (K, C) are the paths, ``bx``, ``by`` the centres, (K, N) (moving) or
    (1, N) (fixed), and ``radii_sq`` (L, N) the discs' squared radii at each level, m^2
    (float32).
    """
    d2 = px[:, None, :] - bx[..., None]  # (K, N, C), squared and summed in place
    d2 *= d2
    dy = py[:, None, :] - by[..., None]
    dy *= dy
    d2 += dy
    for lvl in range(hit.shape[0]):
        hit[lvl] |= (d2 <= radii_sq[lvl][None, :, None]).any(axis=1)
