"""The live companion's links, opened from the configuration (docs/architecture.md "I/O edge").

Inputs (``links.nmea``, ``links.mavlink``) each get a reader thread (companion.io.readers)
putting onto one shared inbox the live loop sleeps on. The autopilot link also carries what
we send; extra MAVLink outputs (``links.out``, e.g. a ground station) get a MAVLink reader
whose items are routed as ``"gcs"`` (the session takes only trial-manoeuvre requests from
them), NMEA outputs (``outputs.nmea_out``) one that discards what their peers say but keeps
them connected. Sending never blocks: a link that is down or a peer that does not read drops and
counts (companion.io.links).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

from companion.io.links import LinkUrlError, parse_url
from companion.io.readers import Inbox, InputLink, Received, open_input

NMEA_PORT = 10110
GCS_INDEX_BASE = 1000   # inbox index of the extra MAVLink outputs (ground stations)


def check_urls(cfg) -> str | None:
    """Every link URL parsed before anything starts: the first error as one line, or None."""
    try:
        for u in list(cfg.links.nmea) + ([cfg.links.mavlink] if cfg.links.mavlink else []) + list(cfg.links.out):
            parse_url(u)
        for u in cfg.outputs.nmea_out:
            parse_url(u, default_port=NMEA_PORT, default_baud=4800)
    except LinkUrlError as e:
        return str(e)
    if not cfg.links.nmea and not cfg.links.mavlink:
        return "no input: give --nmea URL and/or --mavlink URL"
    return None


class Input(NamedTuple):
    """One received item with what the loop needs to route it (a tuple: one per line)."""

    t_rx_s: float
    kind: str         # "nmea" | "mavlink"
    source_index: int  # k of nmea<k> (NMEA), 0 (MAVLink)
    payload: object


class LiveLinks:
    """All links of a live run. ``wait(timeout_s)`` blocks until input arrives (or the
    timeout) and returns it sorted by receive time (ties keep link order)."""

    def __init__(self, cfg, clock: Callable[[], float] = time.time, signing_key: bytes | None = None) -> None:
        self.inbox = Inbox()
        self.inputs: list[InputLink] = []
        self.autopilot: InputLink | None = None
        self.outs: list[InputLink] = []
        self.nmea_outs: list[InputLink] = []
        self._source_index: list[int] = []
        try:
            for k, url in enumerate(cfg.links.nmea):
                self._add_input(url, "nmea", f"nmea{k}", k, clock)
            if cfg.links.mavlink:
                self.autopilot = self._add_input(cfg.links.mavlink, "mavlink", "mav", 0, clock, signing_key,
                                                 cfg.links.signing_allow_unsigned)
            for k, url in enumerate(cfg.links.out):
                # read as MAVLink onto the inbox, routed as "gcs": of a ground station's
                # messages only a trial-manoeuvre request is an input (companion.predict.trial)
                self.outs.append(open_input(url, "mavlink", name=f"out{k}", index=GCS_INDEX_BASE + k,
                                            inbox=self.inbox, clock=clock))
            for k, url in enumerate(cfg.outputs.nmea_out):
                try:
                    self.nmea_outs.append(open_input(url, "discard", name=f"nmea_out{k}",
                                                     default_port=NMEA_PORT, default_baud=4800))
                except OSError as e:
                    raise OSError(f"cannot open the NMEA output {url}: {e.strerror or e}") from None
        except (LinkUrlError, ValueError, OSError):
            self.stop()
            raise

    def _add_input(self, url: str, kind: str, name: str, source_index: int, clock,
                   signing_key: bytes | None = None, allow_unsigned: bool = False) -> InputLink:
        link = open_input(url, kind, name=name, index=len(self.inputs), inbox=self.inbox, clock=clock,
                          signing_key=signing_key, allow_unsigned=allow_unsigned)
        self.inputs.append(link)
        self._source_index.append(source_index)
        return link

    def wait(self, timeout_s: float | None) -> list[Input]:
        batch = self.inbox.get_batch(timeout_s)
        batch.sort(key=lambda r: (r.t_rx_s, r.link))  # stable: equal times keep link order
        return [self._route(r) for r in batch]

    def _route(self, r: Received) -> Input:
        if r.link >= GCS_INDEX_BASE:
            return Input(r.t_rx_s, "gcs", r.link - GCS_INDEX_BASE, r.payload)
        link = self.inputs[r.link]
        return Input(r.t_rx_s, link.kind, self._source_index[r.link], r.payload)

    def send_autopilot(self, packet: bytes) -> None:
        if self.autopilot is not None:
            self.autopilot.send(packet)

    def send_outputs(self, packet: bytes) -> None:
        for o in self.outs:
            o.send(packet)

    def send_nmea(self, lines: list[str]) -> None:
        for line in lines:
            data = (line + "\r\n").encode("ascii", "replace")
            for o in self.nmea_outs:
                o.send(data)

    def all_links(self) -> list[InputLink]:
        return self.inputs + self.outs + self.nmea_outs

    def losses(self) -> dict[str, int]:
        """Input and output losses over all links (for the status and the exit summary)."""
        out = {"rx_dropped": 0, "queue_full": 0, "bad_bytes": 0, "signing_rejected": 0,
               "send_dropped_bytes": 0}
        for ln in self.all_links():
            st = ln.status()
            out["rx_dropped"] += st["rx_dropped"]
            out["queue_full"] += st["dropped_queue_full"]
            out["bad_bytes"] += st["bad_bytes"]
            out["signing_rejected"] += st["signing_rejected"]
            out["send_dropped_bytes"] += st["dropped_bytes"]
        return out

    def stop(self) -> None:
        links = self.all_links()
        for ln in links:  # all readers told first: they stop together, not one after another
            ln.request_stop()
        for ln in links:
            ln.stop()


__all__ = ["Input", "LiveLinks", "check_urls"]
