"""The decision log (``--decisions FILE.jsonl``): one JSON object per line.

The first line is the header, then one line per control step::

    {"schema_version": 1, "kind": "header", "source": "simulate", "avoidance": "hybrid",
     "engage": true, "start_s": 0.0, "loop_period_s": 0.05,
     "time_base": {"origin_us": 946684800000000, "origin_s": 0.0}, "config": {...}, ...}
    {"schema_version": 1, "kind": "step", "t_s": 12.35, "t_us": 946684812350000,
     "engaged": true,
     "estimate": {"initialized": true, "x_m": 80.1, "y_m": 2.3, "heading_rad": 0.02,
                  "speed_m_s": 7.9, "yaw_rate_rad_s": 0.0, "position_sigma_m": 0.07,
                  "position_age_s": 0.02},
     "obstacles": [{"id": 3, "x_m": 95.0, "y_m": 1.0, "radius_m": 1.5, "vx_m_s": 0.0,
                    "vy_m_s": 0.0, "moving": false, "center_sigma_m": 0.2,
                    "turn_rate_rad_s": 0.0}],
     "backend": "static", "speed_m_s": 7.9, "yaw_rate_rad_s": 0.01, "stop_reason": null,
     "warning": null, "done": false, "alarm": false, "replanned": false, "plan_version": 2}

``t_s`` is the step's instant on the companion's clock (simulated seconds in
``companion simulate``, ``time.monotonic()`` in ``companion run``) exactly as
passed to :meth:`companion.app.Companion.step` (JSON floats round-trip), ``t_us``
the same instant on the epoch as stamped in the ``.tlog`` (``time_base``). The
header holds what a replay needs to re-derive the same decisions: the whole
companion config (after ``simulate`` put the scenario's vehicle in), the
avoidance mode, ``engage`` and ``start_s``. ``speed_m_s`` / ``yaw_rate_rad_s``
(ENU, counter-clockwise positive) are the decision; they went out as a setpoint
only when ``engaged``. Readers must check ``schema_version`` (this is 1); new
fields may be added without changing it, a change of meaning changes it.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from pathlib import Path

from companion.config import Config, parse_config
from companion.link.record import TimeBase

__all__ = ["SCHEMA_VERSION", "DecisionLog", "DecisionLogError", "read_decisions", "config_dict"]

SCHEMA_VERSION = 1


class DecisionLogError(ValueError):
    """A decision log that cannot be read (the message names the file and line)."""


def _num(x: float) -> float | None:
    """A finite float, or None (JSON has no inf or nan)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _plain(obj):
    if isinstance(obj, enum.Enum):
        return obj.value
    raise TypeError(f"not JSON: {type(obj).__name__}")


def config_dict(config: Config) -> dict:
    """The config as plain JSON-able data (:func:`companion.config.parse_config` reads it back)."""
    return json.loads(json.dumps(dataclasses.asdict(config), default=_plain))


class DecisionLog:
    """Writes the decision log; a :class:`companion.app.Companion` step hook.

    Parameters
    ----------
    path
        The ``.jsonl`` file (created, or truncated).
    header
        Extra header fields (``source``, ``scenario``, ...).
    config, avoidance, engage, start_s, time_base
        What the companion runs with (the header a replay rebuilds it from).
    flush_every
        Lines between flushes (a crash loses at most these).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        config: Config,
        avoidance: str,
        engage: bool,
        start_s: float,
        time_base: TimeBase,
        header: dict | None = None,
        flush_every: int = 20,
    ):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.path = Path(path)
        self.time_base = time_base
        self._f = open(path, "w", encoding="utf-8")  # noqa: SIM115 - closed by close()
        self._flush_every = flush_every
        self._pending = 0
        self.steps = 0
        try:
            self._write_header(config, avoidance, engage, start_s, time_base, header)
        except BaseException:
            self._f.close()  # nobody holds the log yet to close it
            raise

    def _write_header(self, config, avoidance, engage, start_s, time_base, header) -> None:
        head = {
            "schema_version": SCHEMA_VERSION,
            "kind": "header",
            **(header or {}),
            "avoidance": str(avoidance),
            "engage": bool(engage),
            "start_s": float(start_s),
            "loop_period_s": 1.0 / config.loop.rate_hz,
            "time_base": time_base.as_dict(),
            "config": config_dict(config),
        }
        self._write(head)

    def _write(self, obj: dict) -> None:
        self._f.write(json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n")
        self._pending += 1
        if self._pending >= self._flush_every:
            self._f.flush()
            self._pending = 0

    def before_step(self, now_s: float) -> None:
        pass

    def after_step(self, app, now_s: float, decision) -> None:
        view = app.last_view  # the pose and obstacles the step decided on
        est = view.estimate
        obstacles = [
            {
                "id": int(o.track_id),
                "x_m": _num(o.center_m[0]),
                "y_m": _num(o.center_m[1]),
                "radius_m": _num(o.radius_m),
                "vx_m_s": _num(o.velocity_m_s[0]),
                "vy_m_s": _num(o.velocity_m_s[1]),
                "moving": bool(o.is_moving),
                "center_sigma_m": _num(o.center_sigma_m),
                "turn_rate_rad_s": _num(o.turn_rate_rad_s),
            }
            for o in view.obstacles
        ]
        self._write(
            {
                "schema_version": SCHEMA_VERSION,
                "kind": "step",
                "t_s": float(now_s),
                "t_us": self.time_base.us(now_s),
                "engaged": bool(app.engaged),
                "estimate": {
                    "initialized": bool(est.initialized),
                    "x_m": _num(est.x_m),
                    "y_m": _num(est.y_m),
                    "heading_rad": _num(est.heading_rad),
                    "speed_m_s": _num(est.speed_m_s),
                    "yaw_rate_rad_s": _num(est.yaw_rate_rad_s),
                    "position_sigma_m": _num(est.position_sigma_m),
                    "position_age_s": _num(est.position_age_s),
                },
                "obstacles": obstacles,
                "backend": decision.backend,
                "speed_m_s": _num(decision.speed_m_s),
                "yaw_rate_rad_s": _num(decision.yaw_rate_rad_s),
                "stop_reason": decision.stop_reason,
                "warning": decision.warning,
                "done": bool(decision.done),
                "alarm": bool(decision.alarm),
                "replanned": bool(decision.replanned),
                "plan_version": int(decision.plan_version),
            }
        )
        self.steps += 1

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


@dataclasses.dataclass(frozen=True)
class DecisionRecord:
    """A read decision log: the header, the config it names and the steps."""

    header: dict
    config: Config
    steps: list[dict]

    @property
    def time_base(self) -> TimeBase:
        tb = self.header["time_base"]
        return TimeBase(int(tb["origin_us"]), float(tb["origin_s"]))


def read_decisions(path: str | Path) -> DecisionRecord:
    """Read a decision log (raises :class:`DecisionLogError` naming the file and line).

    A last line cut short (a process killed while writing) is ignored.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise DecisionLogError(f"{path}: {exc.strerror or exc}") from None
    objs = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            if i == len(lines):
                break  # a torn last line
            raise DecisionLogError(f"{path}:{i}: not JSON ({exc.msg})") from None
        if not isinstance(obj, dict):
            raise DecisionLogError(f"{path}:{i}: expected a JSON object")
        version = obj.get("schema_version")
        if version != SCHEMA_VERSION:
            raise DecisionLogError(
                f"{path}:{i}: schema_version {version!r}, this companion reads {SCHEMA_VERSION}"
            )
        objs.append(obj)
    if not objs or objs[0].get("kind") != "header":
        raise DecisionLogError(f"{path}: the first line is not a decision-log header")
    header = objs[0]
    try:
        config = parse_config(header["config"], source=f"{path} header config")
    except KeyError:
        raise DecisionLogError(f"{path}: the header has no config") from None
    steps = [o for o in objs[1:] if o.get("kind") == "step"]
    return DecisionRecord(header=header, config=config, steps=steps)
