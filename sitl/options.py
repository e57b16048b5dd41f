"""Options of a simulator run (everything that is not the scenario).

:class:`SimOptions` is a frozen, keyword-only dataclass whose fields are
declared with :func:`companion.settings.param` (unit, range, meaning), so the
same definition documents the command line, builds from a TOML table with
:func:`companion.settings.build`, and is range-checked when constructed from
Python: a bad value raises :class:`companion.settings.SettingsError` naming
the field.
"""

from __future__ import annotations

import dataclasses
import enum
import math

from companion.link.signing import SigningKey
from companion.settings import SettingsError, check_ranges, param

__all__ = ["Mode", "SimOptions", "DEFAULT_RATES_HZ"]


class Mode(enum.IntEnum):
    """ArduPilot Rover's custom mode numbers (``HEARTBEAT.custom_mode``)."""

    MANUAL = 0
    HOLD = 4
    AUTO = 10
    RTL = 11
    GUIDED = 15
    INITIALISING = 16


#: Telemetry sent on every endpoint unless changed by MAV_CMD_SET_MESSAGE_INTERVAL
#: or REQUEST_DATA_STREAM, in Hz (close to what ArduPilot streams to a companion).
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "MISSION_CURRENT": 1.0,
    "GPS_RAW_INT": 5.0,
    "GLOBAL_POSITION_INT": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "ATTITUDE": 20.0,
    "VFR_HUD": 2.0,
    "EKF_STATUS_REPORT": 1.0,
    "HOME_POSITION": 0.2,
    "OBSTACLE_DISTANCE": 10.0,  # replaced by the scenario's sensor.rate_hz
}


@dataclasses.dataclass(frozen=True, kw_only=True)
class SimOptions:
    """How to run a scenario: clock, link impairment, start-up state, autopilot settings."""

    physics_dt_s: float = param(
        0.01, doc="physics step (simulated time per step)", unit="s", gt=0, le=0.1
    )
    seed: int | None = param(
        None, doc="seed of every random draw; default: the scenario's seed", ge=0
    )
    loss: float = param(
        0.0, doc="share of packets dropped, each direction, each endpoint (seeded)", ge=0, lt=1
    )
    latency_s: float = param(
        0.0,
        doc="delay added to every packet, each direction (simulated time)",
        unit="s",
        ge=0,
        le=10,
    )
    preload_mission: bool = param(
        False, doc="store the scenario's mission (with corridor-width items) at start"
    )
    arm: bool = param(False, doc="arm as soon as the estimate is ready")
    mode: Mode | None = param(
        None, doc="mode to enter when the estimate is ready (default MANUAL, as INITIAL_MODE)"
    )
    ready_after_s: float = param(
        1.0,
        doc="time after boot until GPS fix, EKF origin and home are set (arming refused before)",
        unit="s",
        ge=0,
        le=120,
    )
    gps_rate_hz: float = param(10.0, doc="rate of new noisy position fixes", unit="Hz", gt=0, le=50)
    wp_speed_m_s: float | None = param(
        None,
        doc="WP_SPEED: AUTO cruise speed and GUIDED speed cap; default vehicle.max_speed_m_s",
        unit="m/s",
        gt=0,
    )
    wp_radius_m: float = param(
        2.0, doc="WP_RADIUS: waypoint acceptance radius in AUTO", unit="m", gt=0
    )
    max_steer_angle_rad: float = param(
        0.6,
        doc="steering angle limit of the bicycle model (vehicle.wheelbase_m set)",
        unit="rad",
        gt=0,
        lt=1.5,
    )
    mission_capacity: int = param(700, doc="mission items the storage holds (home included)", ge=2)
    fence_capacity: int = param(
        84, doc="fence items the storage holds (ArduPilot on a Pixhawk: 84)", ge=1
    )
    rally_capacity: int = param(10, doc="rally points the storage holds", ge=1)
    mission_resend_s: float = param(
        1.0, doc="upload: re-request an item not received after this long", unit="s", gt=0
    )
    mission_timeout_s: float = param(
        8.0,
        doc="upload: give up (OPERATION_CANCELLED) after this long without an item",
        unit="s",
        gt=0,
    )
    record_trace: bool = param(True, doc="keep the truth of every physics step for the trace CSV")
    gps_dropouts_s: tuple[tuple[float, float], ...] = param(
        (),
        doc="GPS dropouts as (start, duration) pairs: no new position fix and no "
        "GLOBAL_POSITION_INT, GPS_RAW_INT or LOCAL_POSITION_NED from start for duration",
        unit="s",
        ge=0,
    )
    link_outages_s: tuple[tuple[float, float], ...] = param(
        (),
        doc="link outages as (start, duration) pairs: the endpoints named in "
        "link_outage_endpoints hear nothing and send nothing (no HEARTBEAT either) from start "
        "for duration",
        unit="s",
        ge=0,
    )
    link_outage_endpoints: tuple[str, ...] = param(
        ("companion",),
        doc="endpoints a link outage silences (by name; empty: every endpoint)",
    )

    signing_key: SigningKey | None = param(
        None,
        doc="MAVLink 2 signing key (companion.link.signing.SigningKey): sign everything sent, "
        "accept only frames signed with it (see signing_allow_unsigned_reads)",
    )
    signing_allow_unsigned_reads: bool = param(
        True,
        doc="with a signing key, still answer unsigned read-only traffic (heartbeats, param and "
        "mission downloads, time sync); commands, setpoints, mode changes, mission uploads and "
        "param writes are accepted signed only",
    )
    signing_timestamp: int = param(
        0,
        doc="signing timestamp at t = 0, in 10 us units since 2015-01-01 UTC (python -m sitl "
        "takes the wall clock); it advances with simulated time",
        ge=0,
    )

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.signing_key is not None and not isinstance(self.signing_key, SigningKey):
            raise SettingsError("signing_key", "must be a companion.link.signing.SigningKey")
        if self.mode is not None and not isinstance(self.mode, Mode):
            try:
                object.__setattr__(self, "mode", Mode(self.mode))
            except ValueError:
                raise SettingsError("mode", f"not a Rover mode number: {self.mode!r}") from None
        if self.mode is Mode.INITIALISING:
            raise SettingsError("mode", "INITIALISING cannot be requested")
        for name in ("gps_dropouts_s", "link_outages_s"):
            for i, pair in enumerate(getattr(self, name)):
                if len(pair) != 2 or not all(math.isfinite(float(v)) for v in pair):
                    raise SettingsError(
                        f"{name}[{i}]", f"needs (start, duration), finite, got {pair!r}"
                    )
        if self.mission_timeout_s <= self.mission_resend_s:
            raise SettingsError(
                "mission_timeout_s",
                f"must exceed mission_resend_s ({self.mission_resend_s:g} s), got "
                f"{self.mission_timeout_s:g} s",
            )
