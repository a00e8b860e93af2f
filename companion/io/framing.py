"""Framing: bytes from a transport (companion.io.links) cut into NMEA lines or MAVLink
messages. Pure objects, no I/O, so they are tested without sockets."""

from __future__ import annotations

import re

_EOL = re.compile(rb"\r\n|\r|\n")


class LineSplitter:
    """Bytes -> lines. CR LF, LF and a bare CR all end a line (some multiplexers send CR
    only); empty lines are dropped. A run of ``max_line`` bytes with no line end is passed on
    as it is (the parser counts it as too long) so garbage cannot grow the buffer."""

    def __init__(self, max_line: int = 1024) -> None:
        self.buf = b""
        self.max_line = max_line

    def feed(self, data: bytes, datagram: bool = False) -> list[bytes]:
        """The complete lines in ``data`` (plus what was buffered). ``datagram``: the chunk
        is a set of whole lines, a missing final line end is implied (NMEA over UDP)."""
        buf = self.buf + data
        parts = _EOL.split(buf)
        if datagram:
            self.buf = b""
        else:
            self.buf = parts.pop()  # a CR LF split across reads gives an empty line: dropped
        out = [p for p in parts if p]
        if len(self.buf) > self.max_line:  # no line end in sight: pass on, keep nothing
            out.append(self.buf.rstrip(b"\r"))
            self.buf = b""
        return out

    def flush(self) -> list[bytes]:
        """What is left at the end of a stream (a last line without a line end)."""
        rest, self.buf = self.buf.rstrip(b"\r"), b""
        return [rest] if rest else []


class MavlinkFramer:
    """Bytes -> pymavlink messages (MAVLink 1 and 2, the ardupilotmega dialect). Corrupt
    bytes are skipped and counted (``bad_bytes``); ``signing`` optionally checks MAVLink 2
    signatures (see :func:`companion.core.mav.setup_signing`)."""

    def __init__(self, sysid: int = 255, compid: int = 190, signing_key: bytes | None = None,
                 allow_unsigned: bool = False) -> None:
        from companion.core.mav import make_mav, setup_signing

        self.mav = make_mav(sysid, compid)
        if signing_key is not None:
            setup_signing(self.mav, signing_key, allow_unsigned=allow_unsigned)
        self.bad_bytes = 0
        self.signing_rejected = 0  # messages refused for a bad or missing signature
        self.messages = 0

    def feed(self, data: bytes) -> list:
        if not data:
            return []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises on some corrupt input; resync
            self.bad_bytes += len(data)
            return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                if "signature" in str(getattr(m, "reason", "")):
                    self.signing_rejected += 1
                else:
                    self.bad_bytes += len(getattr(m, "data", b"") or b"") or 1
                continue
            out.append(m)
        self.messages += len(out)
        return out


__all__ = ["LineSplitter", "MavlinkFramer"]
