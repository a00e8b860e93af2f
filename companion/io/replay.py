"""Replay of recorded sessions (docs/outputs.md, tlog and replay).

``iter_records(paths)`` reads tlogs and timestamped NMEA logs and yields
``Record(t_s, kind, payload, source)`` in time order across all files, as fast as the CPU
allows (no sleeping: pacing is the caller's business):

- ``kind == "mavlink"``: ``payload`` is a pymavlink message, ``t_s`` its tlog time;
- ``kind == "tick"``: the live run advanced its clock with no input at ``t_s`` (no payload);
- ``kind == "nmea"``: ``payload`` is the sentence (str, no TAG block), ``source`` the NMEA
  source (``nmea<k>``: the file's index among the NMEA files given, or for NMEA lines
  carried in a tlog, the recorded source index).

NMEA files: TAG-block ``c:`` and Signal K ``<ms>;N;`` lines carry their receive time
(companion.formats.nmea_log). Bare NMEA is timed from its own RMC / GGA / ZDA clock: the lines
between two clock ticks get times spread evenly over that interval (a sensor's 10 Hz lines
within a GPS second then keep their order and roughly their spacing). Lines before the first
tick get the first tick's time. '#' comment lines are skipped.

Records with equal times keep file order then line order, so the same files give the same
sequence, and ``write_states_csv`` the same bytes, every time.
"""

from __future__ import annotations

import calendar
import csv
import heapq
import math
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

from companion.core.mav import make_mav
from companion.core.state import ShipState
from companion.formats.nmea_log import parse_logged_line
from companion.io.recording import TUNNEL_NMEA, TUNNEL_NMEA_CONT, TUNNEL_TICK

_TS = struct.Struct(">Q")


class Record(NamedTuple):
    t_s: float
    kind: str         # "nmea" | "mavlink"
    payload: object   # str sentence | pymavlink message
    source: str = ""


class ReplayError(ValueError):
    """A file that cannot be replayed at all (missing, unknown type): one-line message."""


# -- tlog -------------------------------------------------------------------------------------
def iter_tlog(path: str | Path, stats: dict | None = None) -> Iterator[Record]:
    """Records of a tlog. NMEA lines carried as TUNNEL (companion.io.recording) come out as
    ``nmea`` records; corrupt stretches are skipped (counted in ``stats['tlog_bad']``)."""
    data = Path(path).read_bytes()
    mav = make_mav(255, 190)
    n = len(data)
    i = 0
    pending = b""
    bad = 0
    last_us = None
    while i + 8 < n:
        usec = _TS.unpack_from(data, i)[0]
        magic = data[i + 8]
        if magic == 0xFD and i + 10 <= n:
            plen = 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        elif magic == 0xFE and i + 10 <= n:
            plen = 8 + data[i + 9]
        else:
            plen = -1
        plausible = plen > 0 and i + 8 + plen <= n and (last_us is None or abs(usec - last_us) < 3 * 86400e6)
        msgs = None
        if plausible:
            try:
                msgs = mav.parse_buffer(data[i + 8:i + 8 + plen])
            except Exception:  # noqa: BLE001 - a corrupt record, resync below
                msgs = None
        if not msgs or msgs[0].get_type() == "BAD_DATA":
            bad += 1
            i += 1  # resync byte by byte
            continue
        last_us = usec
        t = (usec & ~3) / 1e6
        for m in msgs:
            if m.get_type() == "TUNNEL" and m.payload_type == TUNNEL_TICK:
                yield Record(t, "tick", None, "")
            elif m.get_type() == "TUNNEL" and m.payload_type in (TUNNEL_NMEA, TUNNEL_NMEA_CONT):
                pending += bytes(m.payload[:m.payload_length])
                if m.payload_type == TUNNEL_NMEA:
                    yield Record(t, "nmea", pending.decode("ascii", "replace"), f"nmea{m.target_component}")
                    pending = b""
            else:
                m._link = usec & 3
                yield Record(t, "mavlink", m, "mav")
        i += 8 + plen
    if stats is not None:
        stats["tlog_bad"] = stats.get("tlog_bad", 0) + bad


# -- NMEA logs ----------------------------------------------------------------------------------
def _clock_of(sentence: str, date_s: list) -> float | None:
    """UNIX time from an RMC / ZDA (date + time) or GGA (time, last date) sentence."""
    body = sentence.split("*", 1)[0]
    f = body.split(",")
    typ = f[0][-3:] if f and f[0][:1] == "$" else ""
    try:
        if typ == "RMC" and len(f) > 9 and len(f[9]) == 6 and len(f[1]) >= 6:
            d = f[9]
            yy = int(d[4:6])
            date_s[0] = float(calendar.timegm((2000 + yy if yy < 80 else 1900 + yy, int(d[2:4]), int(d[0:2]), 0, 0, 0)))
            return date_s[0] + _sod(f[1])
        if typ == "ZDA" and len(f) > 4 and len(f[1]) >= 6:
            date_s[0] = float(calendar.timegm((int(f[4]), int(f[3]), int(f[2]), 0, 0, 0)))
            return date_s[0] + _sod(f[1])
        if typ == "GGA" and len(f) > 1 and len(f[1]) >= 6:
            return date_s[0] + _sod(f[1])
    except (ValueError, OverflowError):
        return None
    return None


def _sod(hms: str) -> float:
    return int(hms[0:2]) * 3600.0 + int(hms[2:4]) * 60.0 + float(hms[4:])


def _has_dated_clock(path) -> bool:
    with open(path, encoding="ascii", errors="replace") as fh:
        for line in fh:
            if ("RMC," in line or "ZDA," in line) and _clock_of(line.strip(), [0.0]) is not None:
                return True
    return False


def iter_nmea_log(path: str | Path, source: str = "nmea0", max_span_s: float = 2.0) -> Iterator[Record]:
    """Records of a timestamped (TAG / Signal K) or bare NMEA log (see the module docstring).

    Bare lines between two clock ticks are spread over at most ``max_span_s``; a longer gap
    between ticks (a clock jump, a pause in the log) is not spread over. When the file has
    RMC or ZDA, GGA's time of day is used only once a date is known.
    """
    bare: list[str] = []        # bare lines waiting for the next clock tick
    t_tick: float | None = None
    date_s = [0.0]
    dated = _has_dated_clock(path)
    last_dt = 1.0
    with open(path, encoding="ascii", errors="replace", newline=None) as fh:
        for raw in fh:
            line = raw.strip()
            if not line or (line[0] == "#" and not line.startswith("#EC")):
                continue
            ts, sentence = parse_logged_line(line)
            if ts is not None:
                yield Record(ts, "nmea", sentence, source)
                continue
            clk = _clock_of(sentence, date_s)
            if clk is not None and dated and date_s[0] == 0.0:
                clk = None  # a GGA before the first date: wait for RMC / ZDA
            if clk is not None and t_tick is not None and date_s[0] == 0.0 and clk < t_tick - 43200.0:
                date_s[0] += 86400.0  # GGA-only log over midnight: the time of day wrapped
                clk += 86400.0
            if clk is not None and (t_tick is None or clk > t_tick):
                if t_tick is None:
                    t0, span = clk, 0.0
                elif clk - t_tick <= max_span_s:
                    t0, span = t_tick, clk - t_tick
                    last_dt = span
                else:
                    t0, span = t_tick, min(last_dt, max_span_s)
                for k, b in enumerate(bare):
                    yield Record(t0 + span * k / len(bare), "nmea", b, source)
                bare = []
                t_tick = clk
            bare.append(sentence)
    if bare:
        t0 = t_tick if t_tick is not None else 0.0
        for k, b in enumerate(bare):
            yield Record(t0 + last_dt * k / len(bare), "nmea", b, source)


def _is_tlog(path: Path) -> bool:
    if path.suffix.lower() in (".tlog", ".mavlink"):
        return True
    if path.suffix.lower() in (".nmea", ".log", ".txt", ".nmea0183"):
        return False
    head = path.read_bytes()[:9]
    return len(head) == 9 and head[8] in (0xFD, 0xFE)


def iter_records(paths: Iterable[str | Path], stats: dict | None = None) -> Iterator[Record]:
    """All records of all files, merged in time order (stable: file order, then line order)."""
    streams = []
    k_nmea = 0
    for i, p in enumerate(paths):
        path = Path(p)
        if not path.is_file():
            raise ReplayError(f"no such log file: {path} (give a .tlog or an NMEA log path)")
        if _is_tlog(path):
            it = iter_tlog(path, stats)
        else:
            it = iter_nmea_log(path, f"nmea{k_nmea}")
            k_nmea += 1
        streams.append(((r.t_s, i, j, r) for j, r in enumerate(it)))
    for _t, _i, _j, rec in heapq.merge(*streams, key=lambda x: (x[0], x[1], x[2])):
        yield rec


# -- states CSV -------------------------------------------------------------------------------
def states_csv_columns() -> list[str]:
    """Columns of the pre-filtered state CSV: ShipState's fields (named as the bridge's truth
    CSV: t_s, lat_deg, lon_deg, u_mps, ...) plus ``valid`` (';'-joined valid field names)."""
    return ShipState.csv_columns() + ["valid"]


def _fmt(x) -> str:
    if isinstance(x, float):
        return "nan" if math.isnan(x) else repr(x)  # repr round-trips: bit-for-bit output
    return str(x)


def write_states_csv(states: Iterable[ShipState], path: str | Path) -> int:
    """Write states to CSV; returns the number of rows."""
    cols = ShipState.csv_columns()
    n = 0
    with open(path, "w", newline="", encoding="ascii") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols + ["valid"])
        for s in states:
            w.writerow([_fmt(getattr(s, c)) for c in cols] + [";".join(sorted(s.valid))])
            n += 1
    return n


__all__ = ["Record", "ReplayError", "iter_nmea_log", "iter_records", "iter_tlog",
           "states_csv_columns", "write_states_csv"]
