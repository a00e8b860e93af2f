"""Timestamped NMEA 0183 log lines, in the two formats people already use.

- NMEA 4 TAG block with a UNIX-time ``c:`` field:  ``\\c:1700000000123*hh\\$GPGGA,...*hh``
  (c: in milliseconds here, as the Signal K server and OpenCPN-style loggers write it; a reader
  also accepts seconds, told apart by magnitude).
- Signal K multiplexed log line: ``<epoch ms>;N;<sentence>``.

Both writer and reader live here so the bridge, the companion and replay share one definition.
"""

from __future__ import annotations

from functools import reduce
from operator import xor
from typing import NamedTuple


def checksum_int(body: str) -> int:
    """NMEA checksum: XOR of every character of ``body`` (between $ and *)."""
    return reduce(xor, body.encode("ascii", "replace"), 0)


def nmea_checksum(body: str) -> str:
    """The checksum as written after ``*``: two upper-case hex digits."""
    return f"{checksum_int(body):02X}"


def format_tag_block(sentence: str, unix_s: float) -> str:
    """TAG-block line (no newline) for ``sentence`` received at ``unix_s``."""
    tag = f"c:{int(round(unix_s * 1000.0))}"
    return f"\\{tag}*{nmea_checksum(tag)}\\{sentence.strip()}"


def format_signalk(sentence: str, unix_s: float) -> str:
    """Signal K multiplexed log line (no newline)."""
    return f"{int(round(unix_s * 1000.0))};N;{sentence.strip()}"


class LoggedLine(NamedTuple):
    unix_s: float | None  # None: the line carried no time
    sentence: str


def parse_logged_line(line: str) -> LoggedLine:
    """Split a TAG-block, Signal K or bare NMEA line into (time, sentence).

    Never raises: a malformed time prefix yields ``unix_s=None`` and the rest of the line,
    which the NMEA parser then judges.
    """
    s = line.strip()
    if s.startswith("\\"):
        end = s.find("\\", 1)
        if end > 0:
            tag, rest = s[1:end], s[end + 1:]
            fields = tag.split("*", 1)[0].split(",")
            for f in fields:
                if f.startswith("c:"):
                    try:
                        v = float(f[2:])
                    except ValueError:
                        return LoggedLine(None, rest)
                    # >1e11 can only be milliseconds (1e11 s is the year 5138)
                    return LoggedLine(v / 1000.0 if v > 1e11 else v, rest)
            return LoggedLine(None, rest)
    head, sep, rest = s.partition(";")
    if sep and head.isdigit():
        kind, sep2, sentence = rest.partition(";")
        if sep2:
            return LoggedLine(int(head) / 1000.0, sentence)
    return LoggedLine(None, s)


def _ddmm(value_deg: float, deg_digits: int, decimals: int, pos: str, neg: str) -> tuple[str, str]:
    a = abs(value_deg)
    d = int(a)
    m = (a - d) * 60.0
    if round(m, decimals) >= 60.0:  # 59.99999.. would print as 60.0000
        d, m = d + 1, 0.0
    return f"{d:0{deg_digits}d}{m:0{decimals + 3}.{decimals}f}", pos if value_deg >= 0 else neg


def format_lat(lat_deg: float, decimals: int = 4) -> tuple[str, str]:
    """NMEA ``ddmm.mmmm`` latitude field and N/S."""
    return _ddmm(lat_deg, 2, decimals, "N", "S")


def format_lon(lon_deg: float, decimals: int = 4) -> tuple[str, str]:
    """NMEA ``dddmm.mmmm`` longitude field and E/W."""
    return _ddmm(lon_deg, 3, decimals, "E", "W")
