"""Velocity-obstacle manoeuvre for moving obstacles (paper Sec. 4): pure functions.

:func:`choose_velocity` takes the vehicle's pose and limits, the moving tracks, the
static scene, an attractor and the static plan's velocity, and returns a
:class:`VODecision` (speed, heading, yaw rate, status, the candidate grid and costs).
No clocks, sockets or globals: the supervisor backend keeps the previous decision and
passes it back for the side hysteresis.
"""

from companion.avoid.admissible import AdmissibleSet, admissible_set, speed_window
from companion.avoid.cones import ConeTerms, edge_hit_times, grown_radius, velocity_obstacles
from companion.avoid.manoeuvre import VODecision, VOStatus, choose_velocity
from companion.avoid.params import VOParams
from companion.avoid.types import MovingTracks, StaticScene, VehicleModel

__all__ = [
    "AdmissibleSet",
    "admissible_set",
    "speed_window",
    "ConeTerms",
    "edge_hit_times",
    "grown_radius",
    "velocity_obstacles",
    "VODecision",
    "VOStatus",
    "choose_velocity",
    "VOParams",
    "MovingTracks",
    "StaticScene",
    "VehicleModel",
]
