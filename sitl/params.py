"""A minimal ArduPilot Rover parameter set, enough for ground stations and MAVSDK.

``PARAM_REQUEST_LIST`` streams every parameter as ``PARAM_VALUE``;
``PARAM_REQUEST_READ`` answers one (by name or index); ``PARAM_SET`` changes
one within its range and answers with the value now held (an out-of-range or
unknown value leaves it unchanged and says so in a STATUSTEXT). Values travel
as floats, as ArduPilot sends them.

``WP_SPEED`` (m/s) is the AUTO cruise speed and the cap on GUIDED speed
setpoints; ``WP_RADIUS`` (m) the AUTO waypoint acceptance radius;
``FENCE_ENABLE``, ``FENCE_TYPE``, ``FENCE_ACTION`` and ``FENCE_RADIUS`` drive the
geofence (see :class:`sitl.simulator.Simulator`), with ArduPilot Rover's defaults
(``FENCE_TYPE`` 6: circle around home + polygons; ``FENCE_ACTION`` 1: RTL or
Hold). ``FENCE_MARGIN`` and ``AVOID_ENABLE`` are stored only (ArduPilot does not
breach on the margin; Rover's own fence avoidance is not simulated). The others
are informative.
"""

from __future__ import annotations

import dataclasses
import math

from companion.link.codec import mavlink

__all__ = ["Parameter", "ParameterTable"]

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32


@dataclasses.dataclass
class Parameter:
    name: str
    value: float
    ptype: int
    low: float
    high: float
    doc: str
    read_only: bool = False


class ParameterTable:
    """Named parameters in a fixed order (indices are stable)."""

    def __init__(self, *, wp_speed_m_s: float, wp_radius_m: float, max_speed_m_s: float):
        rows = [
            Parameter("SYSID_THISMAV", 1, INT16, 1, 255, "MAVLink system id", read_only=True),
            Parameter("SYSID_MYGCS", 255, INT16, 1, 255, "ground station system id"),
            Parameter("FRAME_CLASS", 1, INT8, 0, 3, "1 = rover", read_only=True),
            Parameter("INITIAL_MODE", 0, INT8, 0, 16, "mode after boot", read_only=True),
            Parameter("ARMING_CHECK", 1, INT32, 0, 1 << 20, "pre-arm checks"),
            Parameter("WP_SPEED", wp_speed_m_s, REAL32, 0.01, max_speed_m_s, "AUTO speed, m/s"),
            Parameter("CRUISE_SPEED", wp_speed_m_s, REAL32, 0.0, max_speed_m_s, "m/s"),
            Parameter("WP_RADIUS", wp_radius_m, REAL32, 0.1, 100.0, "waypoint radius, m"),
            Parameter("GUID_TIMEOUT", 3.0, REAL32, 3.0, 3.0, "guided timeout, s", True),
            Parameter("FENCE_ENABLE", 0, INT8, 0, 1, "geofence enable"),
            Parameter("FENCE_TYPE", 6, INT8, 0, 15, "bitmask: 2 circle on home, 4 polygons"),
            Parameter("FENCE_ACTION", 1, INT8, 0, 6, "breach: 0 report, 1 RTL or Hold, 2 Hold"),
            Parameter("FENCE_MARGIN", 2.0, REAL32, 0.0, 100.0, "fence margin, m (not a breach)"),
            Parameter("FENCE_RADIUS", 300.0, REAL32, 30.0, 10000.0, "circle fence radius, m"),
            Parameter("AVOID_ENABLE", 3, INT8, 0, 7, "bitmask: 1 fence, 2 proximity, 4 beacon"),
            Parameter("MIS_RESTART", 0, INT8, 0, 1, "0 = resume mission", read_only=True),
            Parameter("GPS_TYPE", 1, INT8, 0, 30, "GPS type", read_only=True),
            Parameter("BATT_MONITOR", 0, INT8, 0, 30, "battery monitor", read_only=True),
        ]
        self._rows = rows
        self._by_name = {p.name: i for i, p in enumerate(rows)}

    def __len__(self) -> int:
        return len(self._rows)

    def __getitem__(self, name: str) -> float:
        return self._rows[self._by_name[name]].value

    def index_of(self, name: str) -> int:
        return self._by_name.get(name, -1)

    def row(self, index: int) -> Parameter:
        return self._rows[index]

    def value_message(self, mav, index: int):
        p = self._rows[index]
        return mav.param_value_encode(
            p.name.encode("ascii"), float(p.value), p.ptype, len(self._rows), index
        )

    def set(self, name: str, value: float) -> tuple[int, str]:
        """Set ``name``; returns (index or -1, message: empty when accepted)."""
        i = self._by_name.get(name, -1)
        if i < 0:
            return -1, f"Unknown parameter {name}"
        p = self._rows[i]
        if p.read_only:
            return i, f"Param {name} is read-only"
        if not math.isfinite(value) or not p.low <= value <= p.high:
            return i, f"Param {name} out of range {p.low:g}..{p.high:g}: {value:g}"
        p.value = float(int(value)) if p.ptype != REAL32 else float(value)
        return i, ""
