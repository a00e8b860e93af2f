"""Standard MAVLink telemetry log (.tlog) writer (docs/protocols.md sec. 3).

Record = 8-byte big-endian unsigned microseconds since the Unix epoch + the raw packet.
pymavlink's mavlogdump.py and MAVExplorer read it. Each record is written with one
``write`` and flushed, so a crash (even kill -9) leaves every earlier record readable; a full
disk leaves the file cut at the last whole record (companion.core.recordfile).
"""

from __future__ import annotations

import struct
from pathlib import Path

from companion.core.recordfile import RecordFile

_TS = struct.Struct(">Q")


class TlogWriter:
    """Append timestamped MAVLink packets to a tlog file.

    ``link`` (0-3) goes into the two low bits of the timestamp, as pymavlink and MAVProxy do
    (MAVProxy writes 3 for packets it sent itself); readers expose it as ``msg._link``.
    """

    def __init__(self, path: str | Path, append: bool = False) -> None:
        self.path = Path(path)
        if self.path.parent and not self.path.parent.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: RecordFile | None = RecordFile(self.path, append=append)
        self.records = 0

    def write_packet(self, unix_time_s: float, packet: bytes, link: int = 0) -> None:
        if self._f is None:
            raise ValueError("tlog is closed")
        usec = (int(round(unix_time_s * 1e6)) & ~3) | (link & 3)
        self._f.write(_TS.pack(usec) + bytes(packet))
        self.records += 1

    def write_msg(self, unix_time_s: float, msg, mav, link: int = 0) -> bytes:
        """Pack ``msg`` with encoder ``mav`` (see companion.core.mav.make_mav) and log it."""
        buf = msg.pack(mav)
        self.write_packet(unix_time_s, buf, link)
        return buf

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
