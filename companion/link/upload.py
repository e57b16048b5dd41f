"""The client side of the MAVLink mission upload protocol, and of setting parameters.

:class:`MissionUpload` uploads one list of items of one mission type (the
companion uses it for the corridor fence, ``MAV_MISSION_TYPE_FENCE``):
``MISSION_COUNT`` -> the vehicle asks for each item with ``MISSION_REQUEST_INT``
(or ``MISSION_REQUEST``, as ArduPilot does) -> ``MISSION_ITEM_INT`` ->
... -> ``MISSION_ACK``. With nothing heard for ``timeout_s`` it sends again what
it sent last (``MISSION_COUNT`` before the first request, else the last item
asked for), up to ``retries`` times, then gives up.

:class:`ParamSetter` sets parameters one at a time: ``PARAM_SET``, then waits
for the ``PARAM_VALUE`` echo of that name (ArduPilot sends one after every
``PARAM_SET``); a value other than the one asked for is a refusal. A value given
as a function of the current one (set a bit of a bitmask) reads it first with
``PARAM_REQUEST_READ``. Timeouts and retries as above.

Both are driven by :class:`companion.link.client.AutopilotLink`: it feeds them
the messages from the autopilot and the time; nothing here reads a clock.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from companion.link.codec import mavlink
from companion.mission.items import MissionItem

__all__ = ["MissionUpload", "ParamSetter", "ParamRequest", "result_name"]


def result_name(code: int) -> str:
    """``MAV_MISSION_ACCEPTED`` ... for a ``MAV_MISSION_RESULT`` code."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(int(code))
    return entry.name if entry is not None else str(code)


class MissionUpload:
    """One upload in progress (see the module docstring).

    Parameters
    ----------
    send
        ``send(message)``: to the autopilot.
    mav
        The encoder (``pymavlink`` ``MAVLink`` object).
    target
        (system, component) of the autopilot.
    items
        What to upload; their seq is rewritten to 0..n-1.
    mission_type
        ``MAV_MISSION_TYPE_*``.
    timeout_s, retries
        Wait per step, s, and resends before giving up.
    """

    def __init__(
        self,
        send: Callable[[Any], None],
        mav,
        target: tuple[int, int],
        items: list[MissionItem],
        mission_type: int,
        *,
        timeout_s: float,
        retries: int,
    ):
        self.send = send
        self.mav = mav
        self.target = target
        self.items = [
            dataclasses.replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)
        ]
        self.mission_type = mission_type
        self.timeout_s = timeout_s
        self.retries = retries
        self.last_sent_s = -math.inf
        self.attempts = 0
        self.last_seq: int | None = None  # the last item sent
        self.resends = 0
        #: None while running; then (accepted, reason)
        self.outcome: tuple[bool, str] | None = None

    @property
    def count(self) -> int:
        return len(self.items)

    def _send_count(self) -> None:
        self.send(self.mav.mission_count_encode(*self.target, len(self.items), self.mission_type))

    def _send_item(self, seq: int) -> None:
        f = self.items[seq].to_int_fields()
        self.send(self.mav.mission_item_int_encode(*self.target, **f))
        self.last_seq = seq

    def timer(self, now_s: float) -> None:
        """Start, or resend after a timeout, or give up."""
        if self.outcome is not None or now_s - self.last_sent_s < self.timeout_s:
            return
        if self.attempts > self.retries:
            step = "MISSION_COUNT" if self.last_seq is None else f"item {self.last_seq}"
            self.outcome = (False, f"no answer to {step} after {self.retries} retries")
            return
        if self.attempts:
            self.resends += 1
        if self.last_seq is None:
            self._send_count()
        else:
            self._send_item(self.last_seq)
        self.last_sent_s = now_s
        self.attempts += 1

    def on_request(self, now_s: float, seq: int, mission_type: int) -> None:
        if self.outcome is not None or mission_type != self.mission_type:
            return
        if not 0 <= seq < len(self.items):
            return  # not ours to answer; the vehicle will time out or ACK an error
        self._send_item(seq)
        self.last_sent_s, self.attempts = now_s, 1

    def on_ack(self, now_s: float, result: int, mission_type: int) -> None:
        if self.outcome is not None or mission_type != self.mission_type:
            return
        if result == mavlink.MAV_MISSION_ACCEPTED:
            if self.items and self.last_seq != len(self.items) - 1:
                return  # a stale ACK (of an earlier upload): keep going
            self.outcome = (True, "")
        else:
            self.outcome = (False, f"refused: {result_name(result)}")


@dataclasses.dataclass
class ParamRequest:
    """One parameter to set: a value, or a function of the current value."""

    name: str
    value: float | Callable[[float], float]
    param_type: int = mavlink.MAV_PARAM_TYPE_INT8
    current: float | None = None  # read before setting (value a function)
    wanted: float | None = None
    sent_s: float = -math.inf
    attempts: int = 0


class ParamSetter:
    """Parameters to set, one at a time (see the module docstring).

    ``results`` collects ``(name, value, accepted, reason, previous)`` as each
    finishes; the link turns them into events.
    """

    def __init__(self, send: Callable[[Any], None], mav, target, *, timeout_s: float, retries: int):
        self.send = send
        self.mav = mav
        self.target = target
        self.timeout_s = timeout_s
        self.retries = retries
        self.queue: list[ParamRequest] = []
        self.results: list[tuple[str, float, bool, str, float | None]] = []

    def add(self, req: ParamRequest) -> None:
        self.queue.append(req)

    def _send(self, now_s: float, req: ParamRequest) -> None:
        name = req.name.encode("ascii")
        if callable(req.value) and req.current is None:
            self.send(self.mav.param_request_read_encode(*self.target, name, -1))
        else:
            if req.wanted is None:
                req.wanted = float(req.value(req.current) if callable(req.value) else req.value)
            self.send(self.mav.param_set_encode(*self.target, name, req.wanted, req.param_type))
        req.sent_s = now_s
        req.attempts += 1

    def timer(self, now_s: float) -> None:
        if not self.queue:
            return
        req = self.queue[0]
        if now_s - req.sent_s < self.timeout_s:
            return
        if req.attempts > self.retries:
            self.queue.pop(0)
            step = "PARAM_REQUEST_READ" if req.wanted is None else "PARAM_SET"
            self.results.append(
                (req.name, math.nan, False, f"no PARAM_VALUE after {step}", req.current)
            )
            self.timer(now_s)
            return
        self._send(now_s, req)

    def on_param_value(self, now_s: float, name: str, value: float) -> None:
        if not self.queue or self.queue[0].name != name:
            return
        req = self.queue[0]
        if req.wanted is None:  # the read before a set
            req.current = float(value)
            req.attempts = 0
            self._send(now_s, req)
            return
        self.queue.pop(0)
        ok = math.isclose(float(value), req.wanted, rel_tol=1e-6, abs_tol=1e-6)
        reason = "" if ok else f"the autopilot kept {value:g}"
        self.results.append((req.name, req.wanted, ok, reason, req.current))
        if self.queue:
            self._send(now_s, self.queue[0])
