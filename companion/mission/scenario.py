"""Scenario files: the mission, the vehicle and the world, as TOML.

This module is the contract shared by the companion, the simulator (``sitl``)
and the tests. It depends on nothing but the standard library, numpy and
:mod:`companion.settings`, so that ``sitl`` can import it without importing
the companion's planner, estimator or controller.

Frames: local east-north metres around ``origin`` (x east, y north).
Headings in files are compass degrees (0 north, 90 east, clockwise); inside
the code they are ENU radians (0 east, counter-clockwise): see
:func:`compass_deg_to_enu_rad`.

Example::

    name = "paper-fig20"
    seed = 7
    [origin]
    lat_deg = 37.0
    lon_deg = -122.0
    [mission]
    waypoints_m = [[0, 0], [120, 0], [180, 90], [300, 90]]
    widths_m = [20, 16, 24]
    start_heading_deg = 90      # optional; start_m = [x, y] (optional) starts off the route
    [vehicle]
    width_m = 2.0
    max_speed_m_s = 10
    max_tangential_accel_m_s2 = 3
    max_radial_accel_m_s2 = 5
    [sensor]
    range_m = 40
    fov_deg = 120
    [noise]
    position_sigma_m = 0.2
    [[obstacles]]
    kind = "static"
    center_m = [60, 2]
    radius_m = 2
"""

from __future__ import annotations

import dataclasses
import enum
import math
from pathlib import Path

from companion.settings import SettingsError, build, load_toml, param

__all__ = [
    "Origin",
    "MissionSpec",
    "VehicleSpec",
    "SensorSpec",
    "NoiseSpec",
    "ObstacleKind",
    "ObstacleSpec",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "parse_scenario",
    "compass_deg_to_enu_rad",
    "enu_rad_to_compass_deg",
]

ScenarioError = SettingsError


def compass_deg_to_enu_rad(compass_deg: float) -> float:
    """Compass heading (deg, 0 north, 90 east, clockwise) to ENU yaw (rad, 0 east, CCW)."""
    return math.radians(90.0 - compass_deg)


def enu_rad_to_compass_deg(yaw_enu_rad: float) -> float:
    """ENU yaw (rad, 0 east, CCW) to compass heading in [0, 360) degrees."""
    return (90.0 - math.degrees(yaw_enu_rad)) % 360.0


@dataclasses.dataclass(frozen=True)
class Origin:
    """Where local (0, 0) sits on the WGS84 ellipsoid."""

    lat_deg: float = param(doc="latitude of the local origin", unit="deg", ge=-90, le=90)
    lon_deg: float = param(doc="longitude of the local origin", unit="deg", ge=-180, le=180)
    alt_m: float = param(0.0, doc="ellipsoid altitude of the local origin", unit="m")


@dataclasses.dataclass(frozen=True)
class MissionSpec:
    """Waypoints and the full corridor width of each leg."""

    waypoints_m: tuple[tuple[float, float], ...] = param(
        doc="waypoints [east, north]; the first is the start, the last the goal",
        unit="m",
        min_len=2,
    )
    widths_m: tuple[float, ...] = param(
        doc="full corridor width of each leg (one fewer than waypoints)", unit="m", gt=0
    )
    start_m: tuple[float, float] | None = param(
        None,
        doc="where the vehicle starts [east, north] (e.g. off the route, after a manual "
        "drive); default the first waypoint, which stays the home position",
        unit="m",
    )
    start_heading_deg: float | None = param(
        None,
        doc="initial compass heading (0 north, 90 east); default along the first leg",
        unit="deg",
        ge=-360,
        le=360,
    )
    goal_speed_m_s: float = param(0.0, doc="speed wanted at the goal", unit="m/s", ge=0)
    goal_radius_m: float = param(
        2.0,
        doc="the goal is reached when the vehicle's centre is this close to the last waypoint",
        unit="m",
        gt=0,
    )

    def __post_init__(self) -> None:
        if len(self.widths_m) != len(self.waypoints_m) - 1:
            raise SettingsError(
                "widths_m",
                f"needs one width per leg: {len(self.waypoints_m) - 1} for "
                f"{len(self.waypoints_m)} waypoints, got {len(self.widths_m)}",
            )
        # Repeated waypoints are merged by the planner (companion.plan); a mission
        # whose waypoints collapse to fewer than two is refused there, with a reason.

    @property
    def start_xy_m(self) -> tuple[float, float]:
        """Where the vehicle starts: ``start_m``, else the first waypoint."""
        x, y = self.start_m if self.start_m is not None else self.waypoints_m[0]
        return (float(x), float(y))

    @property
    def start_heading_enu_rad(self) -> float:
        """Initial heading in ENU radians (along the first leg when not given)."""
        if self.start_heading_deg is not None:
            return compass_deg_to_enu_rad(self.start_heading_deg)
        (x0, y0), (x1, y1) = self.waypoints_m[0], self.waypoints_m[1]
        return math.atan2(y1 - y0, x1 - x0)


@dataclasses.dataclass(frozen=True)
class VehicleSpec:
    """The rover's body and limits (paper eq. 2)."""

    width_m: float = param(
        2.0, doc="body width; corridor and obstacles grow by half", unit="m", gt=0
    )
    length_m: float = param(3.0, doc="body length (collision footprint)", unit="m", gt=0)
    max_speed_m_s: float = param(10.0, doc="top speed (WP_SPEED on ArduPilot)", unit="m/s", gt=0)
    max_tangential_accel_m_s2: float = param(
        3.0, doc="|dv/dt| limit (paper at_max)", unit="m/s^2", gt=0
    )
    max_radial_accel_m_s2: float = param(
        5.0, doc="v^2 |k| limit (paper ar_max)", unit="m/s^2", gt=0
    )
    max_yaw_rate_rad_s: float = param(
        1.5,
        doc="steering limit on the yaw rate; the velocity profile keeps v |k| within it",
        unit="rad/s",
        gt=0,
    )
    speed_time_constant_s: float = param(
        0.3,
        doc="first-order lag of speed to its demand (simulator; the velocity profile holds "
        "its yaw-rate cap this long at top speed before a tight curve)",
        unit="s",
        ge=0,
    )
    steering_time_constant_s: float = param(
        0.15, doc="first-order lag of yaw rate to its demand (simulator)", unit="s", ge=0
    )
    wheelbase_m: float | None = param(
        None,
        doc="bicycle model wheelbase; unset means the unicycle (kinematic) model",
        unit="m",
        gt=0,
    )


@dataclasses.dataclass(frozen=True)
class SensorSpec:
    """2D range sensor: a circular sector bisected by the heading (paper Sec. 5)."""

    range_m: float = param(40.0, doc="maximum detection range", unit="m", gt=0)
    fov_deg: float = param(120.0, doc="field of view", unit="deg", gt=0, le=360)
    rate_hz: float = param(10.0, doc="scan rate (OBSTACLE_DISTANCE)", unit="Hz", gt=0, le=100)
    num_rays: int = param(72, doc="rays per scan (OBSTACLE_DISTANCE holds 72)", gt=0, le=72)


@dataclasses.dataclass(frozen=True)
class NoiseSpec:
    """Noise the simulator adds to what it publishes (the truth is never published)."""

    position_sigma_m: float = param(0.2, doc="white noise on published position", unit="m", ge=0)
    heading_sigma_rad: float = param(0.01, doc="white noise on published heading", unit="rad", ge=0)
    speed_sigma_m_s: float = param(
        0.05, doc="white noise on published ground speed", unit="m/s", ge=0
    )
    range_sigma_m: float = param(0.02, doc="white noise on sensor ranges", unit="m", ge=0)


class ObstacleKind(enum.StrEnum):
    STATIC = "static"
    LINEAR = "linear"
    CIRCULAR = "circular"


@dataclasses.dataclass(frozen=True)
class ObstacleSpec:
    """A circular obstacle: static, moving on a straight line, or on a circle.

    ``static``: at ``center_m``. ``linear``: at ``center_m + velocity_m_s * t``.
    ``circular``: at ``orbit_center_m + orbit_radius_m * (cos, sin)(phase_rad +
    angular_speed_rad_s * t)``.
    """

    kind: ObstacleKind = param(doc="static, linear or circular")
    radius_m: float = param(doc="radius of the obstacle's body", unit="m", gt=0)
    center_m: tuple[float, float] | None = param(
        None, doc="position [east, north] (static; linear at t = 0)", unit="m"
    )
    velocity_m_s: tuple[float, float] | None = param(
        None, doc="velocity [east, north] (linear)", unit="m/s"
    )
    orbit_center_m: tuple[float, float] | None = param(
        None, doc="centre of the orbit (circular)", unit="m"
    )
    orbit_radius_m: float | None = param(None, doc="radius of the orbit (circular)", unit="m", gt=0)
    angular_speed_rad_s: float | None = param(
        None, doc="angular speed on the orbit, CCW positive (circular)", unit="rad/s"
    )
    phase_rad: float = param(0.0, doc="angle on the orbit at t = 0 (circular)", unit="rad")

    def __post_init__(self) -> None:
        need = {
            ObstacleKind.STATIC: ("center_m",),
            ObstacleKind.LINEAR: ("center_m", "velocity_m_s"),
            ObstacleKind.CIRCULAR: ("orbit_center_m", "orbit_radius_m", "angular_speed_rad_s"),
        }[self.kind]
        for name in need:
            if getattr(self, name) is None:
                raise SettingsError(name, f"required for a {self.kind.value} obstacle")

    @property
    def is_moving(self) -> bool:
        return self.kind is not ObstacleKind.STATIC

    def position_at(self, t_s: float) -> tuple[float, float]:
        """Centre [east, north] in metres at simulation time ``t_s``."""
        if self.kind is ObstacleKind.STATIC:
            return self.center_m  # type: ignore[return-value]
        if self.kind is ObstacleKind.LINEAR:
            (x, y), (vx, vy) = self.center_m, self.velocity_m_s  # type: ignore[misc]
            return (x + vx * t_s, y + vy * t_s)
        (cx, cy) = self.orbit_center_m  # type: ignore[misc]
        a = self.phase_rad + self.angular_speed_rad_s * t_s  # type: ignore[operator]
        r = self.orbit_radius_m
        return (cx + r * math.cos(a), cy + r * math.sin(a))  # type: ignore[operator]

    def velocity_at(self, t_s: float) -> tuple[float, float]:
        """Velocity [east, north] in m/s at simulation time ``t_s``."""
        if self.kind is ObstacleKind.STATIC:
            return (0.0, 0.0)
        if self.kind is ObstacleKind.LINEAR:
            return self.velocity_m_s  # type: ignore[return-value]
        a = self.phase_rad + self.angular_speed_rad_s * t_s  # type: ignore[operator]
        w, r = self.angular_speed_rad_s, self.orbit_radius_m
        return (-r * w * math.sin(a), r * w * math.cos(a))  # type: ignore[operator]


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One scenario file."""

    name: str = param(doc="short name used in reports and plots")
    origin: Origin = param(doc="geodetic origin of the local frame")
    mission: MissionSpec = param(doc="waypoints and corridor widths")
    seed: int = param(0, doc="seed of every random draw in the simulator", ge=0)
    vehicle: VehicleSpec = dataclasses.field(default_factory=VehicleSpec)
    sensor: SensorSpec = dataclasses.field(default_factory=SensorSpec)
    noise: NoiseSpec = dataclasses.field(default_factory=NoiseSpec)
    obstacles: tuple[ObstacleSpec, ...] = param((), doc="obstacles, unknown to the companion")
    time_limit_s: float = param(
        600.0, doc="simulated time after which a run is given up", unit="s", gt=0
    )
    description: str = param("", doc="free text: what the scenario is for")


def parse_scenario(data: dict, source: str | None = None) -> Scenario:
    """Build a :class:`Scenario` from a parsed TOML table.

    Raises
    ------
    ScenarioError
        With a message naming the offending field, e.g.
        ``obstacles[1].radius_m: must be > 0 m, got -2``.
    """
    obstacles = data.get("obstacles", [])
    if isinstance(obstacles, list):
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, dict):
                raise SettingsError(f"obstacles[{i}]", "must be a table", source)
    return build(Scenario, data, source=source)


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario TOML file."""
    return parse_scenario(load_toml(path), source=str(path))
