"""Mission files a ground-station user already has: QGC WPL 110, QGC ``.plan``, DARPA RDDF.

Readers turn a file into a :class:`MissionFile`: the list of
:class:`~companion.mission.items.MissionItem` (seq 0 is home, as on ArduPilot),
the :class:`~companion.mission.items.GeoRoute` they describe (home, then every
``NAV_WAYPOINT``; corridor widths and speed limits from the corridor items of
:mod:`companion.mission.items`, param1 = 9110) and the origin of the local
frame (home). Writers produce files MAVProxy (``wp load``) and QGroundControl
open. Every malformed input raises :class:`~companion.mission.items.MissionError`
whose message names the file, the line or item, and the field::

    mission.txt line 4: latitude 123.0 out of range -90..90
    plan.json mission.items[2]: command 16 needs params[4..6] (lat, lon, alt)

Formats
-------
QGC WPL 110 (MAVProxy, Mission Planner, QGroundControl)
    A header line ``QGC WPL 110``, then one item per line, tab- or
    space-separated: ``index current frame command p1 p2 p3 p4 lat lon alt
    autocontinue``. Index 0 is home; indexes count up from 0. Lines starting
    with ``#`` (MAVProxy's comments) and blank lines are skipped.
QGC ``.plan`` (QGroundControl)
    JSON with ``"fileType": "Plan"``; ``mission.plannedHomePosition`` = [lat,
    lon, alt] is home (seq 0); ``mission.items[i]`` (seq i + 1) is a
    ``SimpleItem`` with ``command``, ``frame``, ``params`` (7 values, ``null``
    meaning NaN), ``autoContinue`` and optionally ``doJumpId`` (a ``DO_JUMP``'s
    param1 names a ``doJumpId``; it is turned into the target's seq, as
    QGroundControl does). ``ComplexItem`` (survey, corridor scan, structure scan,
    landing pattern) is refused with a message naming the item: QGroundControl
    generates its waypoints only when it uploads. ``geoFence`` is kept as read.
DARPA RDDF (Grand Challenge 2004/2005 route definition data file)
    One waypoint per line, comma-separated: ``number, latitude (deg), longitude
    (deg), lateral boundary offset (ft), speed limit (mph)``; the 2004 files add
    three phase-line (deadline) fields ``hour, minute, second`` (``####`` when
    unset), accepted and ignored. See :func:`route_from_rddf_rows` for which
    waypoint's offset and limit govern a segment.

The format is chosen from the content (a ``{`` opens a ``.plan``, a ``QGC``
header a WPL, ``int, float, ...`` lines an RDDF); the file extension is only a
hint for files whose content says nothing (``.plan``/``.json``,
``.waypoints``/``.txt``/``.mission``, ``.rddf``/``.csv``).

Precision
---------
The writers here print every float with Python's shortest round-trip
representation, so ``read -> write -> read`` gives bit-identical items in both
WPL and ``.plan`` (NaN written as ``nan`` in WPL and ``null`` in a ``.plan``,
as QGroundControl does). Other tools carry less: MAVProxy's ``wp save`` prints
``%f``, i.e. 1e-6 deg (0.11 m of latitude) and 1e-6 in every param; the MAVLink
wire (``MISSION_ITEM_INT``) carries lat/lon as integers of 1e-7 deg (1.1 cm)
and params and altitude as float32 (about 7 significant digits); MAVProxy's
``wp load`` truncates lat/lon to 1e-7 deg (``int(x * 1e7)``) rather than
rounding. RDDF files carry what their authors typed (DARPA's: 7 decimals of a
degree, 1.1 cm); feet and miles per hour convert exactly (1 ft = 0.3048 m,
1 mph = 0.44704 m/s).
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from companion.link.codec import mavlink
from companion.mission.geodesy import LocalFrame
from companion.mission.items import (
    MAV_CMD_NAV_WAYPOINT,
    GeoRoute,
    MissionError,
    MissionItem,
    check_corridor_item,
    geo_route_from_local,
    is_corridor_item,
    items_from_route,
    local_from_geo_route,
    route_from_items,
)

if TYPE_CHECKING:
    from companion.mission.scenario import Scenario

__all__ = [
    "MissionFormat",
    "MissionFile",
    "LocalMission",
    "RddfRow",
    "FEET_TO_M",
    "MPH_TO_M_S",
    "RDDF_NO_SPEED_LIMIT_MPH",
    "load_mission",
    "parse_mission",
    "save_wpl",
    "save_plan",
    "route_from_rddf_rows",
    "mission_to_local",
    "scenario_to_items",
    "write_scenario_missions",
]

FEET_TO_M = 0.3048  # international foot, exact
MPH_TO_M_S = 0.44704  # 1609.344 m / 3600 s, exact
RDDF_NO_SPEED_LIMIT_MPH = 999.0  # "speed limit of 999 indicates unlimited speed"

MAV_CMD_DO_JUMP = mavlink.MAV_CMD_DO_JUMP
MAV_FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL
MAV_AUTOPILOT_ARDUPILOTMEGA = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_TYPE_GROUND_ROVER = mavlink.MAV_TYPE_GROUND_ROVER

_WPL_HEADER = "QGC WPL 110"
_WPL_LAYOUT = "index current frame command p1 p2 p3 p4 lat lon alt autocontinue"
_RDDF_LAYOUT = "number, latitude, longitude, lateral boundary offset ft, speed limit mph"

# How each MissionItem field is called in the messages of each format.
_WPL_NAMES = {
    "param1": "param1",
    "param2": "param2",
    "param3": "param3",
    "param4": "param4",
    "x_lat_deg": "latitude",
    "y_lon_deg": "longitude",
    "z_alt_m": "altitude",
}
_PLAN_NAMES = {
    "param1": "params[0]",
    "param2": "params[1]",
    "param3": "params[2]",
    "param4": "params[3]",
    "x_lat_deg": "params[4] (latitude)",
    "y_lon_deg": "params[5] (longitude)",
    "z_alt_m": "params[6] (altitude)",
}
_ITEM_NAMES = {k: k for k in _WPL_NAMES}


class MissionFormat(enum.StrEnum):
    """A mission file format."""

    WPL = "wpl"  # QGC WPL 110 text (MAVProxy, Mission Planner)
    PLAN = "plan"  # QGroundControl .plan JSON
    RDDF = "rddf"  # DARPA Grand Challenge route definition data file


_SUFFIX_HINTS = {
    ".plan": MissionFormat.PLAN,
    ".json": MissionFormat.PLAN,
    ".waypoints": MissionFormat.WPL,
    ".txt": MissionFormat.WPL,
    ".mission": MissionFormat.WPL,
    ".wpl": MissionFormat.WPL,
    ".rddf": MissionFormat.RDDF,
    ".csv": MissionFormat.RDDF,
}


@dataclasses.dataclass(frozen=True, kw_only=True)
class MissionFile:
    """A mission read from a file.

    Attributes
    ----------
    source : str
        The path (or name) the mission was read from; used in messages.
    format : MissionFormat
        The format it was read as.
    items : tuple of MissionItem
        The mission in seq order; seq 0 is home.
    route : GeoRoute
        Home then every ``NAV_WAYPOINT``, with per-leg widths (m) and speed
        limits (m/s, 0 = none), from :func:`~companion.mission.items.route_from_items`.
    origin : LocalFrame
        The local frame to plan in: home's latitude, longitude (deg) and
        altitude (m, taken as the ellipsoid height).
    default_width_m : float
        Width given to legs no corridor item covers, m.
    geofence : dict or None
        A ``.plan``'s ``geoFence`` object as read (None for other formats or
        when absent).
    """

    source: str
    format: MissionFormat
    items: tuple[MissionItem, ...]
    route: GeoRoute
    origin: LocalFrame
    default_width_m: float
    geofence: dict | None = None

    @property
    def home(self) -> MissionItem:
        """The home item (seq 0)."""
        return self.items[0]


class LocalMission(NamedTuple):
    """A mission's route in a local east-north frame (read-only arrays)."""

    waypoints_m: np.ndarray  # (N, 2) [east, north], m
    widths_m: np.ndarray  # (N - 1,) full corridor width of each leg, m
    speed_limits_m_s: np.ndarray  # (N - 1,) speed limit of each leg, m/s; 0 = none


@dataclasses.dataclass(frozen=True, kw_only=True)
class RddfRow:
    """One RDDF line, in the file's own units."""

    line: int
    number: int
    lat_deg: float
    lon_deg: float
    lbo_ft: float
    speed_limit_mph: float


# ---------------------------------------------------------------------------
# Validation shared by every reader and writer


def _has_location(command: int) -> bool:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return bool(getattr(entry, "has_location", False)) if entry is not None else False


def _frame_name(frame: int) -> str:
    entry = mavlink.enums["MAV_FRAME"].get(frame)
    return f"{frame} ({entry.name})" if entry is not None else str(frame)


def _check_item(item: MissionItem, where: str, names: Mapping[str, str], *, is_home: bool) -> None:
    """Raise MissionError if ``item`` cannot be part of a mission we plan on."""
    if not 0 <= item.command <= 65535:
        raise MissionError(f"{where}: command {item.command} out of range 0..65535")
    if not 0 <= item.frame <= 255:
        raise MissionError(f"{where}: frame {item.frame} out of range 0..255")
    for key in ("param1", "param2", "param3", "param4", "x_lat_deg", "y_lon_deg", "z_alt_m"):
        value = getattr(item, key)
        if math.isinf(value):
            raise MissionError(f"{where}: {names[key]} {value!r} is not a finite number")
    if is_corridor_item(item):
        check_corridor_item(item, where, names["param2"], names["param3"])
    on_route = is_home or item.command == MAV_CMD_NAV_WAYPOINT
    what = "home" if is_home else f"command {item.command}"
    if on_route and not item.is_global:
        raise MissionError(
            f"{where}: frame {_frame_name(item.frame)} is not a global (lat/lon) frame; "
            f"{what} is a point of the route and needs latitude/longitude"
        )
    if (on_route or _has_location(item.command)) and item.is_global:
        checks = (
            ("x_lat_deg", -90.0, 90.0),
            ("y_lon_deg", -180.0, 180.0),
            ("z_alt_m", -math.inf, math.inf),
        )
        for key, lo, hi in checks:
            value = getattr(item, key)
            if math.isnan(value):
                raise MissionError(f"{where}: {names[key]} {value!r} is not a number ({what})")
            if not lo <= value <= hi:
                raise MissionError(f"{where}: {names[key]} {value!r} out of range {lo:g}..{hi:g}")
        if on_route and item.x_lat_deg == 0.0 and item.y_lon_deg == 0.0:
            raise MissionError(
                f"{where}: {what} at latitude 0, longitude 0: position unset "
                "(a ground station writes 0, 0 when it has no position)"
            )


def _check_default_width(default_width_m: float) -> None:
    if not (isinstance(default_width_m, int | float) and math.isfinite(default_width_m)):
        raise MissionError(f"default corridor width must be > 0 m, got {default_width_m!r}")
    if default_width_m <= 0:
        raise MissionError(f"default corridor width must be > 0 m, got {default_width_m!r}")


def _mission_file(
    *,
    source: str,
    fmt: MissionFormat,
    items: list[MissionItem],
    default_width_m: float,
    geofence: dict | None = None,
) -> MissionFile:
    try:
        route = route_from_items(items, default_width_m)
    except MissionError as err:
        raise MissionError(f"{source}: {err}") from None
    home = items[0]
    return MissionFile(
        source=source,
        format=fmt,
        items=tuple(items),
        route=route,
        origin=LocalFrame(home.x_lat_deg, home.y_lon_deg, home.z_alt_m),
        default_width_m=float(default_width_m),
        geofence=geofence,
    )


# ---------------------------------------------------------------------------
# Reading


def load_mission(
    path: str | Path, *, default_width_m: float, format: MissionFormat | str | None = None
) -> MissionFile:
    """Read a QGC WPL 110, QGC ``.plan`` or DARPA RDDF mission file.

    Parameters
    ----------
    path
        The file. Its extension is a hint only (see the module docstring).
    default_width_m
        Full corridor width of legs that no corridor item covers, m (> 0).
    format
        Force a format instead of detecting it.

    Returns
    -------
    MissionFile

    Raises
    ------
    MissionError
        The file cannot be read or is malformed; the message names the file,
        the line or item and the field.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise MissionError(f"{path}: cannot read mission file: {err.strerror or err}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise MissionError(f"{path}: not a text file (byte {err.start} is not UTF-8)") from None
    return parse_mission(
        text, default_width_m=default_width_m, source=str(path), format=format, suffix=path.suffix
    )


def parse_mission(
    text: str,
    *,
    default_width_m: float,
    source: str = "<mission>",
    format: MissionFormat | str | None = None,
    suffix: str = "",
) -> MissionFile:
    """Parse the text of a mission file (see :func:`load_mission`).

    ``source`` names the text in messages; ``suffix`` (e.g. ``".plan"``) is
    the extension hint used when the content does not tell the format.
    """
    _check_default_width(default_width_m)
    text = text.removeprefix("\ufeff")
    fmt = MissionFormat(format) if format is not None else _detect_format(text, source, suffix)
    if fmt is MissionFormat.WPL:
        items = _parse_wpl(text, source)
        return _mission_file(source=source, fmt=fmt, items=items, default_width_m=default_width_m)
    if fmt is MissionFormat.PLAN:
        items, geofence = _parse_plan(text, source)
        return _mission_file(
            source=source,
            fmt=fmt,
            items=items,
            default_width_m=default_width_m,
            geofence=geofence,
        )
    rows = _parse_rddf(text, source)
    route = route_from_rddf_rows(rows, source=source)
    items = items_from_route(route, alt_m=0.0)
    return _mission_file(source=source, fmt=fmt, items=items, default_width_m=default_width_m)


def _first_content_line(text: str) -> str:
    for line in text.splitlines():
        s = line.strip()
        if s and not s.startswith("#"):
            return s
    return ""


def _detect_format(text: str, source: str, suffix: str) -> MissionFormat:
    if not text.strip():
        raise MissionError(f"{source}: file is empty")
    if text.lstrip().startswith("{"):
        return MissionFormat.PLAN
    first_line = text.splitlines()[0].strip() if text.splitlines() else ""
    if first_line.startswith("QGC"):
        return MissionFormat.WPL
    fields = [f.strip() for f in _first_content_line(text).split(",")]
    if len(fields) in (5, 8) and _parse_int_or_none(fields[0]) is not None:
        return MissionFormat.RDDF
    hint = _SUFFIX_HINTS.get(suffix.lower())
    if hint is not None:
        return hint
    raise MissionError(
        f"{source}: cannot tell the mission format: expected a '{_WPL_HEADER}' header, "
        f"QGroundControl .plan JSON, or DARPA RDDF lines '{_RDDF_LAYOUT}'"
    )


def _parse_int_or_none(text: str) -> int | None:
    try:
        return int(text)
    except ValueError:
        return None


def _parse_int(text: str, where: str, name: str) -> int:
    value = _parse_int_or_none(text)
    if value is None:
        raise MissionError(f"{where}: {name} {text!r} is not an integer")
    return value


def _parse_float(text: str, where: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise MissionError(f"{where}: {name} {text!r} is not a number") from None


def _parse_wpl(text: str, source: str) -> list[MissionItem]:
    lines = text.splitlines()
    header = lines[0].strip() if lines else ""
    if header != _WPL_HEADER:
        detail = (
            f"{header!r} is not supported, only {_WPL_HEADER!r}"
            if header.startswith("QGC WPL")
            else f"bad header {header!r}, expected {_WPL_HEADER!r}"
        )
        raise MissionError(f"{source} line 1: {detail}")
    items: list[MissionItem] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        where = f"{source} line {lineno}"
        fields = s.split()
        if len(fields) != 12:
            raise MissionError(f"{where}: expected 12 fields ({_WPL_LAYOUT}), got {len(fields)}")
        index = _parse_int(fields[0], where, "index")
        if index != len(items):
            raise MissionError(f"{where}: index {index} out of order, expected {len(items)}")
        current = _parse_int(fields[1], where, "current")
        autocontinue = _parse_int(fields[11], where, "autocontinue")
        for name, value in (("current", current), ("autocontinue", autocontinue)):
            if value not in (0, 1):
                raise MissionError(f"{where}: {name} must be 0 or 1, got {value}")
        floats = [
            _parse_float(fields[4 + k], where, name)
            for k, name in enumerate(
                ("param1", "param2", "param3", "param4", "latitude", "longitude", "altitude")
            )
        ]
        item = MissionItem(
            seq=index,
            command=_parse_int(fields[3], where, "command"),
            frame=_parse_int(fields[2], where, "frame"),
            current=current,
            autocontinue=autocontinue,
            param1=floats[0],
            param2=floats[1],
            param3=floats[2],
            param4=floats[3],
            x_lat_deg=floats[4],
            y_lon_deg=floats[5],
            z_alt_m=floats[6],
        )
        _check_item(item, where, _WPL_NAMES, is_home=index == 0)
        items.append(item)
    if not items:
        raise MissionError(f"{source}: no mission items after the header (index 0, home, missing)")
    return items


def _json_number(value: Any, where: str, name: str, *, allow_null: bool = False) -> float:
    if value is None and allow_null:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        kind = "null" if value is None else type(value).__name__
        raise MissionError(f"{where}: {name} must be a number, got {kind} {value!r}")
    return float(value)


def _json_int(value: Any, where: str, name: str) -> int:
    number = _json_number(value, where, name)
    if not number.is_integer():
        raise MissionError(f"{where}: {name} must be an integer, got {value!r}")
    return int(number)


def _parse_plan(text: str, source: str) -> tuple[list[MissionItem], dict | None]:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise MissionError(
            f"{source}: not valid JSON: {err.msg} (line {err.lineno} column {err.colno})"
        ) from None
    if not isinstance(doc, dict):
        raise MissionError(f"{source}: a .plan is a JSON object, got {type(doc).__name__}")
    if doc.get("fileType") != "Plan":
        raise MissionError(f'{source}: fileType must be "Plan", got {doc.get("fileType")!r}')
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise MissionError(f"{source}: mission: missing or not an object")
    where = f"{source} mission.plannedHomePosition"
    home_json = mission.get("plannedHomePosition")
    if not isinstance(home_json, list) or len(home_json) != 3:
        raise MissionError(f"{where}: must be [latitude, longitude, altitude], got {home_json!r}")
    lat, lon, alt = (
        _json_number(v, where, f"[{k}]", allow_null=True) for k, v in enumerate(home_json)
    )
    home = MissionItem(
        seq=0,
        command=MAV_CMD_NAV_WAYPOINT,
        frame=MAV_FRAME_GLOBAL,
        x_lat_deg=lat,
        y_lon_deg=lon,
        z_alt_m=alt,
    )
    names = {"x_lat_deg": "[0] (latitude)", "y_lon_deg": "[1] (longitude)", "z_alt_m": "[2]"}
    _check_item(home, where, {**_PLAN_NAMES, **names}, is_home=True)
    items_json = mission.get("items")
    if not isinstance(items_json, list):
        raise MissionError(f"{source} mission.items: missing or not a list")
    items = [home]
    jump_ids: dict[int, int] = {}
    for i, obj in enumerate(items_json):
        where = f"{source} mission.items[{i}]"
        items.append(_plan_item(obj, seq=i + 1, where=where, jump_ids=jump_ids))
    for i, item in enumerate(items[1:]):
        if item.command == MAV_CMD_DO_JUMP:
            target = jump_ids.get(int(item.param1)) if math.isfinite(item.param1) else None
            if target is None:
                raise MissionError(
                    f"{source} mission.items[{i}]: DO_JUMP to doJumpId {item.param1:g}, "
                    "which no item has"
                )
            items[i + 1] = dataclasses.replace(item, param1=float(target))
    geofence = doc.get("geoFence")
    if geofence is not None and not isinstance(geofence, dict):
        raise MissionError(f"{source} geoFence: must be an object, got {geofence!r}")
    return items, geofence


def _plan_item(obj: Any, *, seq: int, where: str, jump_ids: dict[int, int]) -> MissionItem:
    if not isinstance(obj, dict):
        raise MissionError(f"{where}: must be an object, got {obj!r}")
    kind = obj.get("type")
    if kind == "ComplexItem":
        raise MissionError(
            f"{where}: ComplexItem {obj.get('complexItemType', '?')!r} is not supported: "
            "QGroundControl makes its waypoints only on upload; upload it and save the "
            "mission from the vehicle, or replace it with simple waypoints"
        )
    if kind != "SimpleItem":
        raise MissionError(f'{where}: type must be "SimpleItem", got {kind!r}')
    for key in ("command", "frame", "params", "autoContinue"):
        if key not in obj:
            raise MissionError(f"{where}: {key} missing")
    command = _json_int(obj["command"], where, "command")
    frame = _json_int(obj["frame"], where, "frame")
    auto = obj["autoContinue"]
    if auto not in (True, False, 0, 1) or isinstance(auto, float):
        raise MissionError(f"{where}: autoContinue must be true or false, got {auto!r}")
    params = obj["params"]
    if not isinstance(params, list) or len(params) != 7:
        raise MissionError(f"{where}: params must be a list of 7 numbers, got {params!r}")
    values = [_json_number(v, where, f"params[{k}]", allow_null=True) for k, v in enumerate(params)]
    if "doJumpId" in obj:
        jump_ids[_json_int(obj["doJumpId"], where, "doJumpId")] = seq
    item = MissionItem(
        seq=seq,
        command=command,
        frame=frame,
        autocontinue=int(bool(auto)),
        param1=values[0],
        param2=values[1],
        param3=values[2],
        param4=values[3],
        x_lat_deg=values[4],
        y_lon_deg=values[5],
        z_alt_m=values[6],
    )
    needs_position = item.command == MAV_CMD_NAV_WAYPOINT or _has_location(item.command)
    if needs_position and item.is_global and any(math.isnan(v) for v in values[4:]):
        raise MissionError(f"{where}: command {command} needs params[4..6] (lat, lon, alt)")
    _check_item(item, where, _PLAN_NAMES, is_home=False)
    return item


def _parse_rddf(text: str, source: str) -> list[RddfRow]:
    rows: list[RddfRow] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        where = f"{source} line {lineno}"
        fields = [f.strip() for f in s.split(",")]
        if len(fields) not in (5, 8):
            raise MissionError(
                f"{where}: expected 5 comma-separated fields ({_RDDF_LAYOUT}) "
                f"or 8 (with the 2004 phase-line hour, minute, second), got {len(fields)}"
            )
        number = _parse_int(fields[0], where, "waypoint number")
        lat, lon, lbo, mph = (
            _parse_float(fields[k], where, name)
            for k, name in (
                (1, "latitude"),
                (2, "longitude"),
                (3, "lateral boundary offset"),
                (4, "speed limit"),
            )
        )
        for name, value, lo, hi, unit in (
            ("latitude", lat, -90.0, 90.0, " deg"),
            ("longitude", lon, -180.0, 180.0, " deg"),
            ("lateral boundary offset", lbo, 0.0, math.inf, " ft"),
            ("speed limit", mph, 0.0, math.inf, " mph"),
        ):
            if not math.isfinite(value):
                raise MissionError(f"{where}: {name} {value!r} is not a finite number")
            if not lo <= value <= hi:
                raise MissionError(f"{where}: {name} {value!r}{unit} out of range {lo:g}..{hi:g}")
        if lat == 0.0 and lon == 0.0:
            raise MissionError(f"{where}: waypoint at latitude 0, longitude 0: position unset")
        if rows and number != rows[-1].number + 1:
            raise MissionError(
                f"{where}: waypoint number {number} does not follow {rows[-1].number}"
            )
        rows.append(
            RddfRow(
                line=lineno,
                number=number,
                lat_deg=lat,
                lon_deg=lon,
                lbo_ft=lbo,
                speed_limit_mph=mph,
            )
        )
    if not rows:
        raise MissionError(f"{source}: no RDDF waypoints")
    return rows


def route_from_rddf_rows(rows: Sequence[RddfRow], *, source: str = "<rddf>") -> GeoRoute:
    """The route of an RDDF: per segment, width 2 x LBO and the speed limit, in SI units.

    Which waypoint governs a segment: the lateral boundary offset (LBO) and the
    speed limit on waypoint i's line govern the segment from waypoint i to
    waypoint i + 1; the final waypoint's values govern no segment and are not
    used. The segment's corridor is its centre line inflated by the LBO on
    each side (full width = 2 x LBO), the stadium of
    :mod:`companion.mission.scenario`.

    Sources. The RDDF is defined in the DARPA Grand Challenge 2004 and 2005
    rules (DARPA, "Route Data Definition File"); that document was not
    reachable when this was written, so the rule rests on:

    * the official 2004 race RDDF as published with DARPA's explanation at
      robosuv.com ("RDDF 2004"): each line gives "the lateral boundary offset
      (how far the vehicle is allowed right/left of the center line), and the
      speed limit for that section"; "Corridor is 2x LBO"; its first waypoint
      carries the opening section's limit ("First out of starting blocks",
      10 mph) and its last one 0 mph ("STOP: 0mph = Finish Line"), a limit no
      segment could be driven at: a line's values govern the segment leaving it;
    * Team Overbot's ``rddf.h`` (2004 entrant): fields ``NUM, LAT, LONG, LB,
      SP LIM, PL HR, PL MIN, PL SEC``, "Speed limit of 999 indicates unlimited
      speed" (it becomes 0, no limit, here), ``####`` for unset phase lines.

    Parameters
    ----------
    rows
        The file's lines, in order.
    source
        Name of the file, for messages.

    Raises
    ------
    MissionError
        A segment whose LBO is 0 (no corridor) or whose speed limit is 0 mph.
    """
    widths, limits = [], []
    for row, nxt in zip(rows[:-1], rows[1:], strict=True):
        where = f"{source} line {row.line}"
        segment = f"the segment from waypoint {row.number} to {nxt.number}"
        if row.lbo_ft <= 0:
            raise MissionError(
                f"{where}: lateral boundary offset {row.lbo_ft!r} ft leaves no corridor "
                f"for {segment}"
            )
        if row.speed_limit_mph <= 0:
            raise MissionError(
                f"{where}: speed limit {row.speed_limit_mph!r} mph: {segment} cannot be driven"
            )
        widths.append(2.0 * row.lbo_ft * FEET_TO_M)
        no_limit = row.speed_limit_mph >= RDDF_NO_SPEED_LIMIT_MPH
        limits.append(0.0 if no_limit else row.speed_limit_mph * MPH_TO_M_S)
    return GeoRoute(
        lat_deg=tuple(r.lat_deg for r in rows),
        lon_deg=tuple(r.lon_deg for r in rows),
        widths_m=tuple(widths),
        speed_limits_m_s=tuple(limits),
        item_seqs=tuple(range(len(rows))),
    )


# ---------------------------------------------------------------------------
# Writing


def _fmt(value: float) -> str:
    """Shortest text that reads back as the same float (``nan`` for NaN)."""
    return repr(float(value))


def _check_items_for_writing(items: Sequence[MissionItem]) -> list[MissionItem]:
    items = list(items)
    if not items:
        raise MissionError("cannot write an empty mission: seq 0 (home) is required")
    for k, item in enumerate(items):
        if item.seq != k:
            raise MissionError(f"item {k}: seq {item.seq} out of order, expected {k}")
        _check_item(item, f"item {k}", _ITEM_NAMES, is_home=k == 0)
    return items


def save_wpl(items: Sequence[MissionItem], path: str | Path) -> Path:
    """Write a QGC WPL 110 file (tab-separated, as MAVProxy and QGroundControl read it).

    Parameters
    ----------
    items
        The mission in seq order, seq 0 being home.
    path
        Destination file.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    MissionError
        An item out of seq order, or one the readers would refuse.
    """
    items = _check_items_for_writing(items)
    lines = [_WPL_HEADER]
    for it in items:
        fields = [
            str(it.seq),
            str(it.current),
            str(it.frame),
            str(it.command),
            *(_fmt(v) for v in (it.param1, it.param2, it.param3, it.param4)),
            *(_fmt(v) for v in (it.x_lat_deg, it.y_lon_deg, it.z_alt_m)),
            str(it.autocontinue),
        ]
        lines.append("\t".join(fields))
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _json_value(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


def save_plan(
    items: Sequence[MissionItem],
    path: str | Path,
    *,
    home: LocalFrame | Sequence[float] | None = None,
    geofence: Mapping[str, Any] | None = None,
) -> Path:
    """Write a QGroundControl ``.plan`` file.

    Parameters
    ----------
    items
        The mission in seq order. Seq 0 is home: it becomes
        ``plannedHomePosition`` (unless ``home`` is given) and is not written
        as a mission item; items 1.. become ``SimpleItem`` s with ``doJumpId``
        = seq.
    path
        Destination file.
    home
        ``plannedHomePosition``: a :class:`LocalFrame` or (lat deg, lon deg,
        alt m). Default: item 0's position.
    geofence
        The ``geoFence`` object to write; default an empty fence.

    Returns
    -------
    Path
        ``path``.
    """
    items = _check_items_for_writing(items)
    if home is None:
        home_pos = [items[0].x_lat_deg, items[0].y_lon_deg, items[0].z_alt_m]
    elif isinstance(home, LocalFrame):
        home_pos = [home.lat_deg, home.lon_deg, home.alt_m]
    else:
        home_pos = [float(v) for v in home]
        if len(home_pos) != 3:
            raise MissionError(f"home must be (lat_deg, lon_deg, alt_m), got {home!r}")
    _check_item(
        dataclasses.replace(
            items[0], x_lat_deg=home_pos[0], y_lon_deg=home_pos[1], z_alt_m=home_pos[2]
        ),
        "home",
        _ITEM_NAMES,
        is_home=True,
    )
    plan_items = [
        {
            "type": "SimpleItem",
            "command": it.command,
            "frame": it.frame,
            "autoContinue": bool(it.autocontinue),
            "doJumpId": it.seq,
            "params": [
                _json_value(v)
                for v in (
                    it.param1,
                    it.param2,
                    it.param3,
                    it.param4,
                    it.x_lat_deg,
                    it.y_lon_deg,
                    it.z_alt_m,
                )
            ],
        }
        for it in items[1:]
    ]
    doc = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "vehicleType": MAV_TYPE_GROUND_ROVER,
            "plannedHomePosition": home_pos,
            "items": plan_items,
        },
        "geoFence": dict(geofence)
        if geofence is not None
        else {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
    }
    path = Path(path)
    path.write_text(json.dumps(doc, indent=4, allow_nan=False) + "\n", encoding="utf-8")
    return path


# ---------------------------------------------------------------------------
# Local frame and scenarios


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def mission_to_local(mission_file: MissionFile, *, frame: LocalFrame | None = None) -> LocalMission:
    """The route of a mission in local east-north metres.

    Parameters
    ----------
    mission_file
        A mission read by :func:`load_mission`.
    frame
        The local frame; default ``mission_file.origin`` (home).

    Returns
    -------
    LocalMission
        ``waypoints_m`` (N, 2) [east, north] m (pymap3d, WGS84), ``widths_m``
        (N - 1,) m, ``speed_limits_m_s`` (N - 1,) m/s (0: none).
    """
    frame = mission_file.origin if frame is None else frame
    waypoints, widths = local_from_geo_route(frame, mission_file.route)
    return LocalMission(
        waypoints_m=_read_only(waypoints),
        widths_m=_read_only(widths),
        speed_limits_m_s=_read_only(mission_file.route.speed_limits_m_s),
    )


def scenario_to_items(scenario: Scenario) -> list[MissionItem]:
    """Mission items of a scenario's route: home at its first waypoint, width items, waypoints.

    Home (seq 0, ``MAV_FRAME_GLOBAL``) carries the origin's altitude so that
    the frame read back from the items (:attr:`MissionFile.origin`) is the
    scenario's when the first waypoint is at the origin; waypoints are
    ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` at 0 m. A corridor item precedes each
    leg whose width differs from the previous leg's.

    Parameters
    ----------
    scenario
        A loaded scenario (:func:`companion.mission.scenario.load_scenario`).
    """
    origin = scenario.origin
    frame = LocalFrame(origin.lat_deg, origin.lon_deg, origin.alt_m)
    route = geo_route_from_local(frame, scenario.mission.waypoints_m, scenario.mission.widths_m)
    items = items_from_route(route, alt_m=0.0)
    items[0] = dataclasses.replace(items[0], z_alt_m=float(origin.alt_m))
    return items


def write_scenario_missions(scenario: Scenario, out_dir: str | Path) -> dict[str, Path]:
    """Export a scenario's mission as ``<name>.waypoints`` (WPL 110) and ``<name>.plan``.

    Parameters
    ----------
    scenario
        A loaded scenario.
    out_dir
        Directory to write into (created if missing).

    Returns
    -------
    dict
        ``{"wpl": Path, "plan": Path}``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    items = scenario_to_items(scenario)
    return {
        "wpl": save_wpl(items, out_dir / f"{scenario.name}.waypoints"),
        "plan": save_plan(items, out_dir / f"{scenario.name}.plan"),
    }
