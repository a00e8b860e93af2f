"""NMEA 0183 time fields, parsed in one place for the live parser (companion.inputs.nmea)
and the bare-log timing of replay (companion.io.replay): ``hhmmss.ss`` time of day (RMC, GGA,
ZDA, GLL), ``ddmmyy`` dates (RMC, two-digit year: 80-99 = 19xx) and ZDA's day, month, year."""

from __future__ import annotations

import calendar
import math


def hms_s(s: str) -> float:
    """``hhmmss(.ss)`` -> seconds of the day; NaN when malformed or out of range."""
    if len(s) < 6:
        return math.nan
    try:
        h, mi, sec = int(s[0:2]), int(s[2:4]), float(s[4:])
    except ValueError:
        return math.nan
    if h > 23 or mi > 59 or not 0 <= sec < 61:
        return math.nan
    return h * 3600.0 + mi * 60.0 + sec


def ymd_unix_s(year: int, month: int, day: int) -> float | None:
    """UNIX time of 00:00 UTC on that day; None when it cannot be a date."""
    try:
        return float(calendar.timegm((year, month, day, 0, 0, 0)))
    except (ValueError, OverflowError):
        return None


def ddmmyy_unix_s(d: str) -> float | None:
    """RMC's ``ddmmyy`` -> UNIX time of that day's 00:00 UTC; None when malformed."""
    if len(d) != 6 or not d.isdigit():
        return None
    yy = int(d[4:6])
    return ymd_unix_s(2000 + yy if yy < 80 else 1900 + yy, int(d[2:4]), int(d[0:2]))


__all__ = ["ddmmyy_unix_s", "hms_s", "ymd_unix_s"]
