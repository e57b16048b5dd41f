"""Property tests of the planner (hypothesis): random corridors, widths, headings, obstacles.

For every request the planner either returns a path that stays in the corridor
and clear of every obstacle (judged here independently of the planner's own
geometry: each sample within half the leg's width, less half the body, of some
leg, and at least the radius plus half the body from every obstacle's centre),
with finite numbers and speeds within the limits; or it says it is infeasible
with a reason. Never NaN, never an exception. ``ci`` profile: 60 examples;
``HYPOTHESIS_PROFILE=long`` for 5000.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import event, given
from hypothesis import strategies as st

from companion.plan.planner import PlanRequest, plan_path
from companion.plan.types import Circle, Limits, PlanStatus, Pose

LIMITS = Limits(max_speed_m_s=10.0, max_tangential_accel_m_s2=3.0, max_radial_accel_m_s2=5.0)
VEHICLE_WIDTH_M = 2.0
TOL_M = 0.02  # sampling and float slack (the planner keeps a safety margin on top)


@st.composite
def requests(draw):
    n = draw(st.integers(2, 5))
    heading = draw(st.floats(-math.pi, math.pi))
    pts = [np.zeros(2)]
    for _ in range(n - 1):
        length = draw(st.floats(8.0, 80.0))
        pts.append(pts[-1] + length * np.array([math.cos(heading), math.sin(heading)]))
        heading += draw(st.floats(-2.6, 2.6))
    wp = np.array(pts)
    widths = np.array([draw(st.floats(3.0, 30.0)) for _ in range(n - 1)])
    obstacles = []
    for _ in range(draw(st.integers(0, 6))):
        leg = draw(st.integers(0, n - 2))
        a, b = wp[leg], wp[leg + 1]
        u = draw(st.floats(0.0, 1.0))
        d = b - a
        normal = np.array([-d[1], d[0]]) / max(np.hypot(*d), 1e-9)
        off = draw(st.floats(-0.6, 0.6)) * widths[leg]
        c = a + u * d + off * normal
        obstacles.append(Circle((float(c[0]), float(c[1])), draw(st.floats(0.2, 4.0))))
    start_heading = draw(
        st.one_of(
            st.just(math.atan2(*(wp[1] - wp[0])[::-1])),  # along the first leg
            st.floats(-math.pi, math.pi),
        ),
    )
    return PlanRequest(
        waypoints_m=wp,
        widths_m=widths,
        start=Pose(0.0, 0.0, start_heading, 0.0),
        obstacles=tuple(obstacles),
        vehicle_width_m=VEHICLE_WIDTH_M,
        limits=LIMITS,
    )


def _seg_dist(xy, a, b):
    d = b - a
    t = np.clip(((xy - a) @ d) / max(d @ d, 1e-18), 0.0, 1.0)
    return np.hypot(*(xy - (a + t[:, None] * d)).T)


@given(req=requests())
def test_a_plan_is_in_bounds_and_clear_or_infeasible_with_a_reason(req):
    res = plan_path(req)  # never raises
    event(f"status {res.status}")
    if res.status is not PlanStatus.OK:
        assert isinstance(res.reason, str) and res.reason.strip(), res.status
        return
    t = res.trajectory
    xy = t.xy_m
    for arr in (xy, t.s_m, t.speed_m_s, t.heading_rad, t.curvature_1_m):
        assert np.isfinite(np.asarray(arr, float)).all()
    assert t.speed_m_s.max() <= LIMITS.max_speed_m_s + 1e-9
    assert t.speed_m_s.min() >= -1e-9
    wp, w = req.waypoints_m, req.widths_m
    # in bounds: within some leg's half width less half the body (a union of capsules,
    # a superset of the planner's corridor; the start may sit anywhere inside it)
    slack = np.full(xy.shape[0], -np.inf)
    for i in range(len(w)):
        slack = np.maximum(slack, (w[i] - VEHICLE_WIDTH_M) / 2.0 - _seg_dist(xy, wp[i], wp[i + 1]))
    assert slack.min() >= -TOL_M, f"leaves the corridor by {-slack.min():.3f} m"
    # clear: the body's half width from every obstacle
    for ob in req.obstacles:
        gap = np.hypot(*(xy - np.asarray(ob.center_m)).T) - ob.radius_m - VEHICLE_WIDTH_M / 2
        assert gap.min() >= -TOL_M, f"into obstacle {ob} by {-gap.min():.3f} m"
