"""The companion's ``--tlog``: every MAVLink message in and out plus every received NMEA line,
so the tlog alone replays a session (docs/outputs.md); and the raw NMEA capture
with receive timestamps (companion.formats.nmea_log formats).

NMEA lines in the tlog — documented encoding, one TUNNEL (id 385) message per line:

- ``payload_type`` = :data:`TUNNEL_NMEA` (32800, a "local experiment" code > 32767 as the
  MAVLink spec allows) for a complete line, :data:`TUNNEL_NMEA_CONT` (32801) for a leading
  chunk of a line longer than 128 bytes (the next TUNNEL record continues it);
- ``payload`` = the line's bytes as received, without CR LF; ``payload_length`` their count;
- ``target_system`` = 0, ``target_component`` = the NMEA source index (``nmea<k>``);
- sent as the companion itself (sysid, compid 191), tlog time = receive time (UNIX s).

A TUNNEL with ``payload_type`` :data:`TUNNEL_TICK` (32802, empty payload) marks an instant at
which the live loop, hearing nothing, advanced the estimator clock (so stale sensors are
flagged); replay advances at the same instants. These records only ever go to the log, never
on a link. Messages we send are logged with
link bits 3, as MAVProxy does. The writer is :class:`companion.formats.tlog.TlogWriter` (one write per
record, unbuffered: a crash loses nothing already written). The TUNNEL packets are packed by
:func:`pack_tunnel`, byte for byte what pymavlink's ``MAVLink_tunnel_message.pack`` gives
(tests/test_recording_pack.py) at a third of its cost: one per received NMEA line.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from pathlib import Path

from companion.core.mav import COMPANION_COMPID, make_mav, mavlink
from companion.core.recordfile import RecordFile
from companion.formats.nmea_log import format_signalk, format_tag_block
from companion.formats.tlog import TlogWriter

log = logging.getLogger("companion")

TUNNEL_NMEA = 32800
TUNNEL_NMEA_CONT = 32801
TUNNEL_TICK = 32802  # no payload: the live loop advanced the estimator clock with no input
OUT_LINK = 3


def _tunnel_chunks(line: bytes) -> list[tuple[int, bytes]]:
    """(payload_type, bytes) of the TUNNEL records that carry one NMEA line."""
    raw = line.rstrip(b"\r\n")
    chunks = [raw[i:i + 128] for i in range(0, len(raw), 128)] or [b""]
    last = len(chunks) - 1
    return [(TUNNEL_NMEA if k == last else TUNNEL_NMEA_CONT, c) for k, c in enumerate(chunks)]


def tunnel_nmea_messages(line: bytes, source_index: int) -> list:
    """TUNNEL messages that carry one NMEA line (see the module docstring)."""
    return [mavlink.MAVLink_tunnel_message(0, source_index & 0xFF, ptype, len(c), list(c.ljust(128, b"\0")))
            for ptype, c in _tunnel_chunks(line)]


_TUNNEL = mavlink.MAVLink_tunnel_message
_TUNNEL_FIELDS = struct.Struct("<HBBB")      # payload_type, target_system, target_component, payload_length
_V2_HEADER = struct.Struct("<BBBBBBBHB")     # magic, len, incompat, compat, seq, sysid, compid, msgid (24 bit)
_TUNNEL_CRC_EXTRA = bytes([_TUNNEL.crc_extra])
_CRC = struct.Struct("<H")


def pack_tunnel(mav, payload_type: int, target_component: int, data: bytes) -> bytes:
    """The TUNNEL (target_system 0) carrying ``data`` (<= 128 bytes) packed by encoder ``mav``,
    exactly as ``MAVLink_tunnel_message(...).pack(mav)``: MAVLink 2 drops the payload's trailing
    zero bytes (one kept), CRC-16/MCRF4XX with the message's CRC extra, pymavlink's ``x25crc``.
    A signing encoder or MAVLink 1 goes through pymavlink itself."""
    if mav.signing.sign_outgoing or mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        return _TUNNEL(0, target_component, payload_type, len(data), list(data.ljust(128, b"\0"))).pack(mav)
    payload = (_TUNNEL_FIELDS.pack(payload_type, 0, target_component, len(data)) + data).rstrip(b"\0") or b"\0"
    head = _V2_HEADER.pack(0xFD, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                           _TUNNEL.id & 0xFFFF, _TUNNEL.id >> 16)
    body = head + payload
    return body + _CRC.pack(mavlink.x25crc(body[1:] + _TUNNEL_CRC_EXTRA).crc)



_TUNNEL_ID = bytes([_TUNNEL.id & 0xFF, (_TUNNEL.id >> 8) & 0xFF, _TUNNEL.id >> 16])
_OURS = (TUNNEL_NMEA, TUNNEL_NMEA_CONT, TUNNEL_TICK)


def unpack_tunnel(packet: bytearray) -> tuple[int, int, bytes] | None:
    """(payload_type, target_component, data) of a MAVLink 2 TUNNEL packet carrying NMEA or a
    tick (``_OURS``) with a good CRC: what pymavlink's ``decode`` gives for it (the same length
    and CRC checks, the payload's dropped trailing zeros restored, ``payload[:payload_length]``),
    without building its message object; half the records of a replayed tlog are these. None
    for anything else (another message, another payload type, a bad CRC): the caller decodes
    it with pymavlink, which raises or returns the message as before."""
    if packet[0] != 0xFD or packet[7:10] != _TUNNEL_ID:
        return None
    n = packet[1]
    end = 10 + n
    if len(packet) != end + 2 + (13 if packet[2] & 1 else 0):
        return None
    if mavlink.x25crc(bytes(packet[1:end]) + _TUNNEL_CRC_EXTRA).crc != packet[end] | packet[end + 1] << 8:
        return None
    body = bytes(packet[10:end]).ljust(_TUNNEL_FIELDS.size, b"\0")
    ptype, _, comp, length = _TUNNEL_FIELDS.unpack_from(body)
    if ptype not in _OURS:
        return None
    length = min(length, 128)   # pymavlink's payload is 128 bytes
    return ptype, comp, bytes(packet[10 + _TUNNEL_FIELDS.size: end])[:length].ljust(length, b"\0")


class OutputGuard:
    """One output file that may fail (full disk, I/O error, device gone): a failed write
    pauses this output alone, said once as a warning; it is retried every ``retry_s`` (input
    time) and said again when it writes again. Records not written are counted (``lost``).
    The writers cut a failed record off (companion.core.recordfile), so the file always ends
    on a record boundary."""

    def __init__(self, name: str, retry_s: float = 2.0) -> None:
        self.name = name
        self.retry_s = retry_s
        self.ok = True
        self.lost = 0
        self.failures = 0
        self.error = ""
        self._retry_at = -float("inf")

    def write(self, t_s: float, fn: Callable[[], object]) -> bool:
        """Run ``fn`` (one record's write) unless paused; False when the record was lost."""
        if not self.ok and t_s < self._retry_at:
            self.lost += 1
            return False
        try:
            fn()
        except (OSError, ValueError) as e:
            self.lost += 1
            self._retry_at = t_s + self.retry_s
            if self.ok:
                self.ok = False
                self.failures += 1
                self.error = str(getattr(e, "strerror", None) or e)
                log.warning("%s: write failed (%s); this output paused, retried every %.0f s, "
                            "the other outputs go on", self.name, self.error, self.retry_s)
            return False
        if not self.ok:
            self.ok = True
            log.warning("%s: writing again (%d records lost while it failed)", self.name, self.lost)
        return True

    def status(self) -> dict:
        return {"ok": self.ok, "lost": self.lost, "failures": self.failures, "error": self.error}


class Recorder:
    """tlog (MAVLink in/out + NMEA as TUNNEL) and optional raw NMEA capture; a failing file
    (full disk) is paused and retried (:class:`OutputGuard`), never the end of the run."""

    def __init__(self, tlog_path: str | Path | None, nmea_path: str | Path | None = None,
                 nmea_format: str = "tag", sysid: int = 1, append: bool = False) -> None:
        if nmea_format not in ("tag", "signalk"):
            raise ValueError(f"unknown NMEA log format {nmea_format!r}: use 'tag' or 'signalk'")
        self._tlog = TlogWriter(tlog_path, append=append) if tlog_path else None
        self.tlog_guard = OutputGuard(f"tlog {tlog_path}")
        self.nmea_guard = OutputGuard(f"NMEA capture {nmea_path}")
        self._mav = make_mav(sysid, COMPANION_COMPID)
        self._fmt = format_tag_block if nmea_format == "tag" else format_signalk
        self._nmea: RecordFile | None = None
        if nmea_path:
            p = Path(nmea_path)
            p.parent.mkdir(parents=True, exist_ok=True)
            self._nmea = RecordFile(p, append=append)  # one whole line per record
        self.records = 0

    def mavlink_in(self, unix_s: float, msg_or_bytes, link: int = 0) -> None:
        """A received MAVLink message (pymavlink message or its raw packet bytes)."""
        if self._tlog is None:
            return
        tlog = self._tlog
        buf = msg_or_bytes if isinstance(msg_or_bytes, (bytes, bytearray)) else msg_or_bytes.get_msgbuf()
        if self.tlog_guard.write(unix_s, lambda: tlog.write_packet(unix_s, bytes(buf), link & 3)):
            self.records += 1

    def mavlink_out(self, unix_s: float, packet: bytes) -> None:
        tlog = self._tlog
        if tlog is not None and self.tlog_guard.write(unix_s, lambda: tlog.write_packet(unix_s, packet, OUT_LINK)):
            self.records += 1

    def nmea(self, unix_s: float, line: str | bytes, source_index: int = 0) -> None:
        """A received NMEA line: into the tlog as TUNNEL and into the raw capture."""
        raw = line.encode("ascii", "replace") if isinstance(line, str) else bytes(line)
        tlog = self._tlog
        if tlog is not None:
            for ptype, chunk in _tunnel_chunks(raw):
                pkt = pack_tunnel(self._mav, ptype, source_index & 0xFF, chunk)
                if self.tlog_guard.write(unix_s, lambda pkt=pkt: tlog.write_packet(unix_s, pkt, 0)):
                    self.records += 1
        cap = self._nmea
        if cap is not None:
            text = raw.decode("ascii", "replace").strip()
            if text:
                self.nmea_guard.write(unix_s, lambda: cap.write(self._fmt(text, unix_s) + "\n"))

    def tick(self, unix_s: float) -> None:
        """The live loop advanced the clock with no input (see TUNNEL_TICK)."""
        tlog = self._tlog
        if tlog is not None:
            pkt = pack_tunnel(self._mav, TUNNEL_TICK, 0, b"")
            if self.tlog_guard.write(unix_s, lambda: tlog.write_packet(unix_s, pkt, 0)):
                self.records += 1

    def close(self) -> None:
        if self._tlog is not None:
            self._tlog.close()
        if self._nmea is not None:
            self._nmea.close()
            self._nmea = None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["OUT_LINK", "OutputGuard", "Recorder", "TUNNEL_NMEA", "TUNNEL_NMEA_CONT", "pack_tunnel",
           "tunnel_nmea_messages"]
