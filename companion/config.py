"""The companion's own TOML configuration (``--config FILE``).

Every table is a frozen dataclass of documented, range-checked parameters
(:func:`companion.settings.param`); an unknown key or a value out of range is
refused with a message naming it (``planner.gate_spacing_m: must be > 0 m, got 0``).
Absent tables take their defaults. Example::

    [vehicle]                 # companion.mission.scenario.VehicleSpec
    width_m = 2.0
    max_speed_m_s = 8
    [planner]                 # companion.plan.params.PlannerParams
    weight_length = 1
    weight_clearance = 1
    weight_curvature = 1
    gate_spacing_m = 1.0
    [mission]
    default_width_m = 10      # legs of a mission file that carry no width item
    [control]                 # companion.control.pure_pursuit.PurePursuitParams
    lookahead_min_m = 2.0
    [loop]                    # the control loop
    rate_hz = 20
    [link]                    # companion.link.client.LinkParams
    [estimator]               # companion.estimate.pose.PoseFilterParams
    [obstacles]               # companion.estimate.obstacles.ObstacleMapParams
    [seen]                    # companion.estimate.seen.SeenSpaceParams (sensing horizon)
    [supervisor]              # companion.supervisor.SupervisorParams
    [avoid]                   # companion.avoid.params.VOParams (velocity obstacles)
    [avoid_switching]         # companion.avoid.backend.VOBackendParams (when it drives)
    [avoid_orbits]            # companion.avoid.orbits.OrbitParams (movers on a circle)
    [progress]                # companion.control.progress.ProgressParams
    [fence]                   # companion.mission.fence.FenceParams (the corridor fence upload)
    upload = true
    margin_m = 3

Tables absent from the file take their defaults. Vehicle limits that several
parts need (yaw-rate and radial-acceleration limits of pure pursuit, lags of
the pose filter) are taken from ``[vehicle]`` unless the part's own table sets
them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from companion.avoid.backend import VOBackendParams
from companion.avoid.orbits import OrbitParams
from companion.avoid.params import VOParams
from companion.control.progress import ProgressParams
from companion.control.pure_pursuit import PurePursuitParams
from companion.estimate.obstacles import ObstacleMapParams
from companion.estimate.pose import PoseFilterParams
from companion.estimate.seen import SeenSpaceParams
from companion.link.client import LinkParams
from companion.mission.fence import FenceParams
from companion.mission.scenario import VehicleSpec
from companion.plan.params import PlannerParams
from companion.settings import build, load_toml, param
from companion.supervisor import SupervisorParams

__all__ = ["MissionDefaults", "LoopParams", "Config", "load_config", "parse_config"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class MissionDefaults:
    """Defaults applied to missions read from ground-station files."""

    default_width_m: float = param(
        10.0,
        doc="full corridor width of legs that no corridor item (param1 = 9110) covers",
        unit="m",
        gt=0,
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class LoopParams:
    """The control loop."""

    rate_hz: float = param(
        20.0,
        doc="control rate: estimate, supervisor, tracking and one setpoint per period "
        "(ArduPilot's guided timeout is 3 s)",
        unit="Hz",
        ge=2,
        le=100,
    )
    statustext_period_s: float = param(
        5.0, doc="shortest time between two STATUSTEXTs repeating a stop reason", unit="s", gt=0
    )
    latency_compensation: bool = param(
        True,
        doc="on a slow link: date telemetry by the one-way delay measured with TIMESYNC, "
        "and steer by the pose predicted to when the setpoint reaches the autopilot",
    )
    max_latency_s: float = param(
        0.5,
        doc="one-way delay compensated at most (a longer measured delay counts as this)",
        unit="s",
        ge=0,
        le=5,
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class Config:
    """The companion's configuration file."""

    vehicle: VehicleSpec = dataclasses.field(default_factory=VehicleSpec)
    planner: PlannerParams = dataclasses.field(default_factory=PlannerParams)
    mission: MissionDefaults = dataclasses.field(default_factory=MissionDefaults)
    control: PurePursuitParams | None = param(
        None, doc="pure pursuit; default: from the vehicle's limits"
    )
    progress: ProgressParams = dataclasses.field(default_factory=ProgressParams)
    estimator: PoseFilterParams | None = param(
        None, doc="pose filter; default: lags and acceleration limit from the vehicle"
    )
    obstacles: ObstacleMapParams = dataclasses.field(default_factory=ObstacleMapParams)
    seen: SeenSpaceParams = dataclasses.field(default_factory=SeenSpaceParams)
    supervisor: SupervisorParams = dataclasses.field(default_factory=SupervisorParams)
    avoid: VOParams = dataclasses.field(default_factory=VOParams)
    avoid_switching: VOBackendParams = dataclasses.field(default_factory=VOBackendParams)
    avoid_orbits: OrbitParams = dataclasses.field(default_factory=OrbitParams)
    link: LinkParams = dataclasses.field(default_factory=LinkParams)
    loop: LoopParams = dataclasses.field(default_factory=LoopParams)
    fence: FenceParams = dataclasses.field(default_factory=FenceParams)

    @property
    def pursuit(self) -> PurePursuitParams:
        """Pure pursuit parameters (the vehicle's yaw-rate and radial limits by default)."""
        if self.control is not None:
            return self.control
        return PurePursuitParams(
            max_yaw_rate_rad_s=self.vehicle.max_yaw_rate_rad_s,
            max_radial_accel_m_s2=self.vehicle.max_radial_accel_m_s2,
        )

    @property
    def pose_filter(self) -> PoseFilterParams:
        """Pose filter parameters (the vehicle's lags and acceleration limit by default)."""
        if self.estimator is not None:
            return self.estimator
        return PoseFilterParams(
            speed_time_constant_s=self.vehicle.speed_time_constant_s,
            yaw_rate_time_constant_s=self.vehicle.steering_time_constant_s,
            max_accel_m_s2=self.vehicle.max_tangential_accel_m_s2,
        )

    def with_vehicle(self, vehicle: VehicleSpec) -> Config:
        """The same configuration for another vehicle (e.g. a scenario's)."""
        return dataclasses.replace(self, vehicle=vehicle)


def parse_config(data: dict, source: str | None = None) -> Config:
    """Build a :class:`Config` from a parsed TOML table (raises ``SettingsError``)."""
    return build(Config, data, source=source)


def load_config(path: str | Path | None) -> Config:
    """Load and validate a config file; ``None`` gives the defaults."""
    if path is None:
        return Config()
    return parse_config(load_toml(path), source=str(path))
