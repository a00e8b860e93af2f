"""Where the pipeline's events go: predictions file, params/states CSV, MAVLink advisory
packets, NMEA for chart plotters. Shared by ``run``, ``replay`` and ``demo`` so every mode
writes the same files the same way."""

from __future__ import annotations

import csv
import logging
import math
from pathlib import Path

from companion.core.mav import mavlink
from companion.engine.pipeline import Event
from companion.formats.advisory import AdvisoryConfig, AdvisoryEncoder
from companion.formats.nmea_advisory import NmeaAdvisory
from companion.formats.params_csv import ParamsCsvWriter
from companion.formats.predictions import PredictionWriter
from companion.io.replay import states_csv_columns

log = logging.getLogger("companion")


def _fmt(x) -> str:
    if isinstance(x, float):
        return "nan" if math.isnan(x) else repr(x)
    if isinstance(x, frozenset):
        return ";".join(sorted(x))
    if isinstance(x, tuple):
        return ";".join(repr(v) for v in x)
    return str(x)


class Sinks:
    """Consumes pipeline events; ``handle`` returns the MAVLink packets to send (advisory
    only: HEARTBEAT, PREDPATH, NAMED_VALUE_FLOAT, STATUSTEXT - never a command)."""

    def __init__(self, outputs, sysid: int = 1, mavlink: bool = True) -> None:
        self.outputs = outputs
        self._files = []
        self.predictions = self._open(outputs.predictions, PredictionWriter) if outputs.predictions else None
        self.params = None
        if outputs.params_csv:
            fh = self._open_text(outputs.params_csv)
            self.params = ParamsCsvWriter(fh, every_s=0.0)
        self.states = None
        if outputs.states_csv:
            fh = self._open_text(outputs.states_csv)
            self.states = csv.writer(fh, lineterminator="\n")
            self.states.writerow(states_csv_columns())
        self.nmea = NmeaAdvisory() if outputs.nmea_out else None
        self.sysid = sysid
        self.encoder = AdvisoryEncoder(AdvisoryConfig(sysid=sysid)) if mavlink else None
        self.t0: float | None = None
        self.nmea_lines: list[str] = []

    def _open(self, path, cls):
        obj = cls(path)
        self._files.append(obj)
        return obj

    def _open_text(self, path):
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fh = open(p, "w", newline="", encoding="ascii")
        self._files.append(fh)
        return fh

    def set_sysid(self, sysid: int) -> None:
        """The vehicle's sysid became known (its HEARTBEAT): speak as (sysid, 191)."""
        if self.encoder is not None and sysid != self.sysid and 1 <= sysid <= 255:
            self.sysid = sysid
            self.encoder = AdvisoryEncoder(AdvisoryConfig(sysid=sysid))

    def heartbeat(self) -> bytes | None:
        return self.encoder.pack(self.encoder.heartbeat()) if self.encoder is not None else None

    def handle(self, events: list[Event]) -> list[bytes]:
        packets: list[bytes] = []
        for e in events:
            if self.t0 is None:
                self.t0 = e.t_s
            if e.kind == "state":
                if self.states is not None:
                    s = e.payload
                    self.states.writerow([_fmt(getattr(s, c)) for c in states_csv_columns()])
            elif e.kind == "params":
                if self.params is not None:
                    row = dict(e.payload)
                    row.setdefault("t_s", e.t_s)
                    self.params.write(row)
            elif e.kind == "status":
                text, warning = e.payload
                log.warning("%s", text) if warning else log.info("%s", text)
                if self.encoder is not None:
                    sev = mavlink.MAV_SEVERITY_WARNING if warning else mavlink.MAV_SEVERITY_INFO
                    packets.append(self.encoder.pack(self.encoder.status_text(text, sev)))
            elif e.kind == "prediction":
                p = e.payload
                if self.predictions is not None:
                    self.predictions.write(p)
                if self.encoder is not None:
                    boot_ms = int((e.t_s - self.t0) * 1000.0)
                    msgs = self.encoder.transitions(p) + self.encoder.prediction_messages(p, boot_ms)
                    packets.extend(self.encoder.pack(m) for m in msgs)
                if self.nmea is not None:
                    self.nmea_lines.extend(self.nmea.sentences(p))
            elif e.kind == "trial":
                packets.extend(self._trial(e.payload))
        return packets

    def _trial(self, ans) -> list[bytes]:
        """COMMAND_ACK to the requester, then one PREDPATH per trial path (docs/outputs.md)."""
        from companion.predict.trial import MAV_CMD_TRIAL, TRIAL_ARRAY_ID_BASE, trial_orders
        if ans.reason:
            log.info("trial request %d from %s: %s", ans.request_id, ans.requester, ans.reason)
        if self.encoder is None:
            return []
        enc = self.encoder
        out = [enc.pack(enc.command_ack(MAV_CMD_TRIAL, ans.result, *ans.requester))]
        for req, p in zip(ans.requests, ans.predictions):
            out.append(enc.pack(enc.predpath(p, TRIAL_ARRAY_ID_BASE + max(ans.request_id, 0), trial_orders(req))))
        return out

    def take_nmea(self) -> list[str]:
        out, self.nmea_lines = self.nmea_lines, []
        return out

    def close(self) -> None:
        for f in self._files:
            try:
                f.close()
            except Exception:  # noqa: BLE001 - closing must not hide the real error
                log.exception("closing an output failed")
        self._files = []
