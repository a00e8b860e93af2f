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


class TlogReader:
    """The records of a tlog, streamed from binary file ``fh`` in chunks of ``chunk`` bytes
    (the file is never read whole): iterating yields ``(usec, msg)``, the record's stamp with
    its link bits and ``decode(packet)`` of its MAVLink packet (pymavlink's
    ``MAVLink.decode``: CRC and payload). The record length comes from the packet header
    (MAVLink 1: 8 + len, MAVLink 2: 12 + len, + 13 signed).

    A record that does not decode (``decode`` raises) is corrupt: the reader steps on a byte
    at a time to the next record that decodes and whose stamp is within ``resync_window_s``
    of the last good one (pymavlink's own resync rule for tlogs), and counts the bytes passed
    over, with a cut-off tail, in ``bad_bytes``."""

    _V1, _V2 = 0xFE, 0xFD

    def __init__(self, fh, decode, chunk: int = 16384, resync_window_s: float = 3 * 86400.0) -> None:
        self._fh = fh
        self._decode = decode
        self._chunk = chunk
        self._window_us = int(resync_window_s * 1e6)
        self.bad_bytes = 0
        self.good_bytes = 0

    def __iter__(self):
        read, decode, unpack = self._fh.read, self._decode, _TS.unpack_from
        buf = b""
        pos = 0
        eof = False
        last_us = -1             # stamp of the last good record (-1: none yet)
        resync = False           # after a corrupt record: the stamp must be plausible
        while True:
            if len(buf) - pos < 300 and not eof:   # a whole record (<= 8 + 280 bytes) in buf
                more = read(self._chunk)
                eof = not more
                buf = buf[pos:] + more
                pos = 0
            avail = len(buf) - pos
            if avail < 10:
                break
            magic = buf[pos + 8]
            if magic == self._V2:
                n = 12 + buf[pos + 9] + (13 if buf[pos + 10] & 1 else 0)
            elif magic == self._V1:
                n = 8 + buf[pos + 9]
            else:
                n = 0
            if n and avail < 8 + n:
                if eof:
                    break            # a cut-off last record
                n = 0
            msg = None
            if n:
                (usec,) = unpack(buf, pos)
                if not resync or last_us < 0 or abs(usec - last_us) <= self._window_us:
                    try:
                        msg = decode(bytearray(buf[pos + 8: pos + 8 + n]))
                    except Exception:   # pymavlink's MAVError (bad CRC, length) and the like
                        msg = None
            if msg is None:
                self.bad_bytes += 1
                pos += 1
                resync = True
                continue
            resync = False
            last_us = usec
            pos += 8 + n
            self.good_bytes += 8 + n
            yield usec, msg
        self.bad_bytes += len(buf) - pos
