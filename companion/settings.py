"""Typed settings loaded from TOML, validated on load.

Every configurable value in this project is a field of a frozen dataclass
declared with :func:`param`, which records its unit, its documentation and its
allowed range (ArduPilot's habit of documenting each parameter). :func:`build`
turns a parsed TOML table into such a dataclass and refuses anything it does
not understand with a :class:`SettingsError` whose message names the field,
e.g. ``obstacles[2].radius_m: must be > 0, got -1.0``.

Supported field types: ``float``, ``int``, ``bool``, ``str``, ``enum.Enum``
subclasses, ``X | None``, ``tuple[float, ...]`` (and of ints), fixed tuples
such as ``tuple[float, float]``, nested dataclasses and ``tuple[Dataclass, ...]``
(TOML arrays of tables), and ``tuple[tuple[float, float], ...]`` (point lists).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

__all__ = ["SettingsError", "param", "build", "check_ranges", "load_toml", "describe"]


class SettingsError(ValueError):
    """A settings file or table is invalid. The message names the field."""

    def __init__(self, field: str, message: str, source: str | None = None):
        self.field = field
        self.reason = message
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {message}" if field else f"{where}{message}")


def param(
    default: Any = dataclasses.MISSING,
    *,
    doc: str,
    unit: str = "",
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    min_len: int | None = None,
    max_len: int | None = None,
) -> Any:
    """Declare a documented, range-checked dataclass field.

    Parameters
    ----------
    default
        Default value; omit for a required field. Lists become tuples.
    doc
        One-line meaning of the parameter.
    unit
        SI unit (``"m"``, ``"m/s"``, ``"rad"``, ``"Hz"``), empty if none.
    gt, ge, lt, le
        Bounds applied to a number, or to every number of a tuple.
    min_len, max_len
        Bounds on the length of a tuple.
    """
    meta = {
        "doc": doc,
        "unit": unit,
        "gt": gt,
        "ge": ge,
        "lt": lt,
        "le": le,
        "min_len": min_len,
        "max_len": max_len,
    }
    if isinstance(default, list):
        default = tuple(default)
    return dataclasses.field(default=default, metadata=meta)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning syntax errors into :class:`SettingsError`."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SettingsError("", f"no such file: {p}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SettingsError("", f"not valid TOML: {exc}", source=str(p)) from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8; tomllib lets this one through
        raise SettingsError(
            "", f"not valid TOML: byte {exc.start} is not UTF-8", source=str(p)
        ) from None
    except OSError as exc:
        raise SettingsError("", f"cannot read {p}: {exc.strerror or exc}") from None


def build(cls: type[T], data: Mapping[str, Any], where: str = "", source: str | None = None) -> T:
    """Build dataclass ``cls`` from a mapping, validating every field.

    Parameters
    ----------
    cls
        A dataclass whose fields were declared with :func:`param` (plain
        fields are accepted too, without range checks).
    data
        The parsed TOML table.
    where
        Dotted path of this table, used in error messages.
    source
        File name, used in error messages.

    Raises
    ------
    SettingsError
        Unknown key, missing required key, wrong type or out-of-range value.
    """
    try:
        return _build(cls, data, where)
    except SettingsError as exc:
        if source and exc.source is None:
            raise SettingsError(exc.field, exc.reason, source) from None
        raise


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def _build(cls: type[T], data: Any, where: str) -> T:
    if not isinstance(data, Mapping):
        raise SettingsError(where, f"must be a table, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        known = ", ".join(sorted(fields))
        raise SettingsError(_join(where, unknown[0]), f"unknown field (known: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        path = _join(where, name)
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise SettingsError(path, "missing required field")
            continue
        value = _convert(hints[name], data[name], path)
        _check_range(f.metadata, value, path)
        kwargs[name] = value
    try:
        obj = cls(**kwargs)
    except SettingsError as exc:
        # Cross-field checks in __post_init__ name the field relative to their table.
        raise SettingsError(_join(where, exc.field), exc.reason) from None
    except (TypeError, ValueError) as exc:
        raise SettingsError(where, str(exc)) from None
    return obj


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            return None
        if len(non_none) == 1:
            return _convert(non_none[0], value, path)
        raise SettingsError(path, f"unsupported union type {tp}")
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SettingsError(path, f"must be a number, got {value!r}")
        out = float(value)
        if not math.isfinite(out):
            raise SettingsError(path, f"must be finite, got {value!r}")
        return out
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SettingsError(path, f"must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise SettingsError(path, f"must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise SettingsError(path, f"must be a string, got {value!r}")
        return value
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except ValueError:
            choices = ", ".join(repr(m.value) for m in tp)
            raise SettingsError(path, f"must be one of {choices}, got {value!r}") from None
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, path)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise SettingsError(path, f"must be an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise SettingsError(path, f"must have {len(args)} elements, got {len(value)}")
        return tuple(
            _convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    raise SettingsError(path, f"unsupported field type {tp}")


def _numbers(value: Any) -> list[float]:
    if isinstance(value, bool):
        return []
    if isinstance(value, int | float):
        return [float(value)]
    if isinstance(value, tuple):
        out: list[float] = []
        for v in value:
            out.extend(_numbers(v))
        return out
    return []


def _check_range(meta: Mapping[str, Any], value: Any, path: str) -> None:
    if not meta or value is None:
        return
    if isinstance(value, tuple):
        n = len(value)
        if meta.get("min_len") is not None and n < meta["min_len"]:
            raise SettingsError(path, f"needs at least {meta['min_len']} elements, got {n}")
        if meta.get("max_len") is not None and n > meta["max_len"]:
            raise SettingsError(path, f"takes at most {meta['max_len']} elements, got {n}")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    for x in _numbers(value):
        if meta.get("gt") is not None and not x > meta["gt"]:
            raise SettingsError(path, f"must be > {meta['gt']}{unit}, got {x:g}")
        if meta.get("ge") is not None and not x >= meta["ge"]:
            raise SettingsError(path, f"must be >= {meta['ge']}{unit}, got {x:g}")
        if meta.get("lt") is not None and not x < meta["lt"]:
            raise SettingsError(path, f"must be < {meta['lt']}{unit}, got {x:g}")
        if meta.get("le") is not None and not x <= meta["le"]:
            raise SettingsError(path, f"must be <= {meta['le']}{unit}, got {x:g}")


def check_ranges(obj: object) -> None:
    """Range-check every ``param`` field of a dataclass instance built from Python.

    :func:`build` checks what comes from a file; a dataclass constructed in code
    (``SimOptions(loss=2)``) calls this from its ``__post_init__`` to get the
    same refusals, naming the field.
    """
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise SettingsError(f.name, f"must be finite, got {value!r}")
        _check_range(f.metadata, value, f.name)


def describe(cls: type, prefix: str = "") -> list[tuple[str, str, str, str, str]]:
    """Rows (name, unit, default, range, doc) documenting every parameter of ``cls``.

    Used to generate the parameter tables of the README.
    """
    rows: list[tuple[str, str, str, str, str]] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        name = _join(prefix, f.name)
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp) and f.default_factory is not dataclasses.MISSING:
            rows.extend(describe(tp, name))
            continue
        m = f.metadata or {}
        bounds = []
        for key, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            if m.get(key) is not None:
                bounds.append(f"{sym} {m[key]:g}")
        default = "required" if f.default is dataclasses.MISSING else repr(f.default)
        if f.default_factory is not dataclasses.MISSING:
            default = "(table)"
        rows.append((name, m.get("unit", ""), default, ", ".join(bounds), m.get("doc", "")))
    return rows
