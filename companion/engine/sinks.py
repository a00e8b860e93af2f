"""Where the pipeline's events (companion.core.events) go: predictions file, params/states
CSV, MAVLink advisory packets, NMEA for chart plotters. Shared by ``run``, ``replay`` and
``demo`` so every mode writes the same files the same way.

A sink is any object with ``handle(event)`` and ``close()`` (:class:`Sink`); it dispatches
on the event's type and ignores the rest. To add one (a web page, a database), write the
class and append it in :meth:`Sinks.__init__` (or call :meth:`Sinks.add`): nothing else
changes. Packets for the links come from :class:`MavlinkAdvisorySink` (advisory only:
HEARTBEAT, PREDPATH, NAMED_VALUE_FLOAT, STATUSTEXT - never a command).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Protocol

from companion.core.events import Event, ParamsEvent, PredictionEvent, StateEvent, StatusEvent, TrialEvent
from companion.core.mav import mavlink, setup_signing
from companion.core.recordfile import RecordFile
from companion.formats.advisory import AdvisoryConfig, AdvisoryEncoder
from companion.formats.nmea_advisory import NmeaAdvisory
from companion.formats.params_csv import ParamsCsvWriter
from companion.formats.predictions import PredictionWriter
from companion.formats.states_csv import StatesCsvWriter
from companion.io.recording import OutputGuard

log = logging.getLogger("companion")


class Sink(Protocol):
    def handle(self, e: Event) -> None: ...

    def close(self) -> None: ...


def _open_text(path) -> RecordFile:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return RecordFile(p)   # one whole CSV row per write: a full disk cuts at a row boundary


class _GuardedFile:
    """A file output that may fail (full disk, I/O error): a failed write pauses this file
    alone, retried every 2 s of input time (companion.io.recording.OutputGuard); each change
    is kept in ``notes`` for :class:`Sinks` to tell as STATUSTEXT. The advisory output goes on."""

    key = ""

    def _guard_init(self, path) -> None:
        self.guard = OutputGuard(f"{self.key} {path}")
        self.notes: list[tuple[str, bool]] = []

    def _write(self, t_s: float, fn) -> None:
        g = self.guard
        was_ok = g.ok
        g.write(t_s, fn)
        if g.ok != was_ok:
            self.notes.append((f"OUT: {self.key} {'writing again' if g.ok else 'write failed: ' + g.error}",
                               not g.ok))


class PredictionsFileSink(_GuardedFile):
    """``--predictions``: every prediction as one JSON line."""

    key = "predictions"

    def __init__(self, path) -> None:
        self.writer = PredictionWriter(path)
        self._guard_init(path)

    def handle(self, e: Event) -> None:
        if isinstance(e, PredictionEvent):
            self._write(e.t_s, lambda: self.writer.write(e.prediction))

    def close(self) -> None:
        self.writer.close()


class ParamsCsvSink(_GuardedFile):
    """``--params-csv``: the identified parameters at ``outputs.params_every_s``."""

    key = "params_csv"

    def __init__(self, path) -> None:
        self.fh = _open_text(path)
        self.writer = ParamsCsvWriter(self.fh, every_s=0.0)  # the pipeline paces the rows
        self._guard_init(path)

    def handle(self, e: Event) -> None:
        if isinstance(e, ParamsEvent):
            row = dict(e.params)
            row.setdefault("t_s", e.t_s)
            self._write(e.t_s, lambda: self.writer.write(row))

    def close(self) -> None:
        self.fh.close()


class StatesCsvSink(_GuardedFile):
    """``--states-csv``: every pre-filtered state; the header is written with the first row
    (a full disk at start must not stop the run)."""

    key = "states_csv"

    def __init__(self, path) -> None:
        self.fh = _open_text(path)
        self.writer: StatesCsvWriter | None = None
        self._guard_init(path)

    def _row(self, state) -> None:
        if self.writer is None:
            self.writer = StatesCsvWriter(self.fh)   # the header; raises before it is kept
        self.writer.write(state)

    def handle(self, e: Event) -> None:
        if isinstance(e, StateEvent):
            self._write(e.t_s, lambda: self._row(e.state))

    def close(self) -> None:
        self.fh.close()


class StatusLogSink:
    """Status changes to the log (a warning when the event says so)."""

    def handle(self, e: Event) -> None:
        if isinstance(e, StatusEvent):
            (log.warning if e.warning else log.info)("%s", e.text)

    def close(self) -> None:
        pass


class NmeaAdvisorySink:
    """``--nmea-out``: own ship and the predicted end point as NMEA lines (taken by the
    live loop with :meth:`take`)."""

    def __init__(self) -> None:
        self.nmea = NmeaAdvisory()
        self.lines: list[str] = []

    def handle(self, e: Event) -> None:
        if isinstance(e, PredictionEvent):
            self.lines.extend(self.nmea.sentences(e.prediction))

    def take(self) -> list[str]:
        out, self.lines = self.lines, []
        return out

    def close(self) -> None:
        pass


class MavlinkAdvisorySink:
    """Advisory MAVLink packets for the links, spoken as (sysid, COMPANION_COMPID); taken
    with :meth:`take`. ``boot_ms`` counts from the first event."""

    def __init__(self, sysid: int = 1, signing_key: bytes | None = None) -> None:
        self.sysid = sysid
        self.signing_key = signing_key
        self.encoder = self._encoder(sysid)
        self.t0: float | None = None
        self.packets: list[bytes] = []

    def _encoder(self, sysid: int) -> AdvisoryEncoder:
        enc = AdvisoryEncoder(AdvisoryConfig(sysid=sysid))
        if self.signing_key is not None:  # MAVLink 2 signing (links.signing_key_file)
            setup_signing(enc.mav, self.signing_key)
        return enc

    def set_sysid(self, sysid: int) -> None:
        if sysid != self.sysid and 1 <= sysid <= 255:
            self.sysid = sysid
            self.encoder = self._encoder(sysid)

    def heartbeat(self) -> bytes:
        return self.encoder.pack(self.encoder.heartbeat())

    def handle(self, e: Event) -> None:
        if self.t0 is None:
            self.t0 = e.t_s
        enc = self.encoder
        if isinstance(e, StatusEvent):
            sev = mavlink.MAV_SEVERITY_WARNING if e.warning else mavlink.MAV_SEVERITY_INFO
            self.packets.append(enc.pack(enc.status_text(e.text, sev)))
        elif isinstance(e, PredictionEvent):
            boot_ms = int((e.t_s - self.t0) * 1000.0)
            p = e.prediction
            self.packets.extend(enc.pack(m) for m in enc.transitions(p) + enc.prediction_messages(p, boot_ms))
        elif isinstance(e, TrialEvent):
            self.packets.extend(self._trial(e.answer))

    def _trial(self, ans) -> list[bytes]:
        """COMMAND_ACK to the requester, then one PREDPATH per trial path (docs/outputs.md)."""
        from companion.predict.trial import MAV_CMD_TRIAL, TRIAL_ARRAY_ID_BASE, trial_orders
        if ans.reason:
            log.info("trial request %d from %s: %s", ans.request_id, ans.requester, ans.reason)
        enc = self.encoder
        out = [enc.pack(enc.command_ack(MAV_CMD_TRIAL, ans.result, *ans.requester))]
        for req, p in zip(ans.requests, ans.predictions, strict=False):
            out.append(enc.pack(enc.predpath(p, TRIAL_ARRAY_ID_BASE + max(ans.request_id, 0), trial_orders(req))))
        return out

    def take(self) -> list[bytes]:
        out, self.packets = self.packets, []
        return out

    def close(self) -> None:
        pass


class Sinks:
    """Every sink of a run; ``handle(events)`` feeds them all and returns the MAVLink packets
    to send. A file output that fails is paused alone and told once as STATUSTEXT
    (:class:`_GuardedFile`)."""

    def __init__(self, outputs, sysid: int = 1, mavlink: bool = True, signing_key: bytes | None = None) -> None:
        self.sinks: list[Sink] = []
        self.files: dict[str, _GuardedFile] = {}
        try:
            for cls in (PredictionsFileSink, ParamsCsvSink, StatesCsvSink):
                path = getattr(outputs, cls.key)
                if path:
                    self.files[cls.key] = self.add(cls(path))
        except OSError:
            self.close()
            raise
        self.add(StatusLogSink())
        self.nmea = self.add(NmeaAdvisorySink()) if outputs.nmea_out else None
        self.mavlink = self.add(MavlinkAdvisorySink(sysid, signing_key)) if mavlink else None

    def add(self, sink):
        """Add a sink (anything with ``handle(event)`` and ``close()``); returns it."""
        self.sinks.append(sink)
        return sink

    @property
    def sysid(self) -> int:
        return self.mavlink.sysid if self.mavlink is not None else 0

    def set_sysid(self, sysid: int) -> None:
        """The vehicle's sysid became known (its HEARTBEAT): speak as (sysid, COMPANION_COMPID)."""
        if self.mavlink is not None:
            self.mavlink.set_sysid(sysid)

    def heartbeat(self) -> bytes | None:
        return self.mavlink.heartbeat() if self.mavlink is not None else None

    def tell(self, text: str, warning: bool = True) -> list[bytes]:
        """A message from the live loop itself (a silent link, losses): logged, and the
        STATUSTEXT packet to send. Not an event: it has no estimator time."""
        (log.warning if warning else log.info)("%s", text)
        if self.mavlink is None:
            return []
        enc = self.mavlink.encoder
        sev = mavlink.MAV_SEVERITY_WARNING if warning else mavlink.MAV_SEVERITY_INFO
        return [enc.pack(enc.status_text(text, sev))]

    @property
    def predictions(self) -> PredictionWriter | None:
        f = self.files.get("predictions")
        return f.writer if isinstance(f, PredictionsFileSink) else None

    @property
    def guards(self) -> dict[str, OutputGuard]:
        return {k: f.guard for k, f in self.files.items()}

    def status(self) -> dict:
        return {k: g.status() for k, g in self.guards.items()}

    def handle(self, events: list[Event]) -> list[bytes]:
        for e in events:
            for s in self.sinks:
                s.handle(e)
            for f in self.files.values():
                # the guard has logged it; the bridge hears it as STATUSTEXT
                notes, f.notes = f.notes, []
                if self.mavlink is not None:
                    for text, warning in notes:
                        self.mavlink.handle(StatusEvent(e.t_s, text, warning))
        return self.mavlink.take() if self.mavlink is not None else []

    def take_nmea(self) -> list[str]:
        return self.nmea.take() if self.nmea is not None else []

    def close(self) -> None:
        for s in self.sinks:
            try:
                s.close()
            except Exception:  # noqa: BLE001 - closing must not hide the real error
                log.exception("closing an output failed")
        self.sinks = []


__all__ = ["MavlinkAdvisorySink", "NmeaAdvisorySink", "ParamsCsvSink",
           "PredictionsFileSink", "Sink", "Sinks", "StatesCsvSink", "StatusLogSink"]
