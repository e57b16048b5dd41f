"""Flight records: the telemetry log, the decision log, and replay.

``companion run`` and ``companion simulate`` write, when asked,

* ``--tlog FILE``: every MAVLink frame the companion read and wrote, stamped with
  the control step's instant on the epoch (:mod:`companion.link.record`; the
  format MAVProxy, MAVExplorer and ``mavlogdump.py`` read);
* ``--decisions FILE.jsonl``: per control step the estimate, the tracked
  obstacles, the backend in charge, the command and any stop reason
  (:mod:`companion.records.decisions`).

``companion replay FILE.tlog`` feeds the recorded inbound frames back through a
fresh companion at the recorded step instants and compares the setpoints it
sends with the recorded ones (:mod:`companion.records.replay`).

:class:`Records` wires both into a :class:`companion.app.Companion`: it wraps the
companion's transport in a :class:`~companion.link.record.RecordingTransport` and
adds the step hooks (the planning core never sees them).
"""

from __future__ import annotations

from pathlib import Path

from companion.link.record import RecordingTransport, TimeBase, TlogWriter
from companion.link.transport import Transport

__all__ = ["Records"]


class Records:
    """The flight records of one companion run.

    Parameters
    ----------
    tlog, decisions
        Paths of the telemetry log and the decision log; None: not written.
    time_base
        Maps the companion's clock to epoch microseconds (the tlog's stamps).

    Use: ``transport = records.wrap(transport)`` before the companion is built,
    then ``records.attach(app, start_s=..., header={...})``, and ``records.close()``
    at the end. Set :meth:`set_time` before anything the companion writes outside
    a step (the zero setpoint at exit).
    """

    def __init__(
        self, *, tlog: str | Path | None, decisions: str | Path | None, time_base: TimeBase
    ):
        self.tlog_path = Path(tlog) if tlog else None
        self.decisions_path = Path(decisions) if decisions else None
        self.time_base = time_base
        self.transport: RecordingTransport | None = None
        self.decision_log = None
        self._writer = TlogWriter(self.tlog_path) if self.tlog_path else None

    def wrap(self, transport: Transport) -> Transport:
        """The transport to give the companion (recording when a tlog is asked for)."""
        if self._writer is None:
            return transport
        self.transport = RecordingTransport(transport, self._writer, self.time_base)
        return self.transport

    def attach(self, app, *, start_s: float, header: dict | None = None) -> None:
        """Add the step hooks to ``app`` (and open the decision log)."""
        if self.transport is not None:
            app.hooks.append(_StampHook(self.transport))
        if self.decisions_path is not None:
            from companion.records.decisions import DecisionLog

            self.decision_log = DecisionLog(
                self.decisions_path,
                config=app.config,
                avoidance=str(app.avoidance),
                engage=app.engage,
                start_s=start_s,
                time_base=self.time_base,
                header=header,
            )
            app.hooks.append(self.decision_log)

    def set_time(self, now_s: float) -> None:
        """Stamp what is written from now on with ``now_s`` (outside a control step)."""
        if self.transport is not None:
            self.transport.now_s = now_s

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        if self.decision_log is not None:
            self.decision_log.close()


class _StampHook:
    """Sets the recording transport's clock to each control step's instant."""

    def __init__(self, transport: RecordingTransport):
        self.transport = transport

    def before_step(self, now_s: float) -> None:
        self.transport.now_s = now_s

    def after_step(self, app, now_s: float, decision) -> None:
        pass
