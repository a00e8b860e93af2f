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
tick get the first tick's time. A tick more than an hour from the previous one is believed
only when the next tick agrees with it (a single RMC with a wrong date is skipped). '#'
comment lines are skipped.

Records with equal times keep file order then line order, so the same files give the same
sequence (and the same states CSV, companion.formats.states_csv) every time.
"""

from __future__ import annotations

import heapq
import math
import re
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

from companion.formats.nmea_log import parse_logged_line
from companion.formats.nmea_time import ddmmyy_unix_s, hms_s, ymd_unix_s
from companion.io.recording import TUNNEL_NMEA, TUNNEL_TICK, unpack_tunnel


class Record(NamedTuple):
    t_s: float
    kind: str         # "nmea" | "mavlink"
    payload: object   # str sentence | pymavlink message
    source: str = ""


class ReplayError(ValueError):
    """A file that cannot be replayed at all (missing, unknown type): one-line message."""


# -- tlog -------------------------------------------------------------------------------------
def iter_tlog(path: str | Path, stats: dict | None = None) -> Iterator[Record]:
    """Records of a tlog, streamed (companion.formats.tlog.TlogReader: the file is never read
    whole) and decoded by pymavlink's MAVLink parser. NMEA lines and ticks carried as TUNNEL
    (companion.io.recording; read by ``unpack_tunnel``, pymavlink's checks without its message
    object) come out as ``nmea`` and ``tick`` records; corrupt bytes are skipped by the
    reader's resync and counted in ``stats['tlog_bad']`` (the file's bytes not in a good
    record). A message carries its record's stamp and link as pymavlink's ``mavlogfile``
    gives them (``msg._timestamp`` in s, ``msg._link``)."""
    from companion.core.mav import make_mav
    from companion.formats.tlog import TlogReader

    mav_decode = make_mav(255, 0).decode

    def decode(packet: bytearray):   # our TUNNEL records without pymavlink's message object
        tun = unpack_tunnel(packet)
        return tun if tun is not None else mav_decode(packet)

    pending = b""
    with open(path, "rb") as fh:
        reader = TlogReader(fh, decode)
        try:
            for usec, m in reader:
                t = (usec & ~3) / 1e6
                if type(m) is tuple:   # (payload_type, target_component, data)
                    ptype, comp, data = m
                    if ptype == TUNNEL_TICK:
                        yield Record(t, "tick", None, "")
                        continue
                    pending += data
                    if ptype == TUNNEL_NMEA:
                        yield Record(t, "nmea", pending.decode("ascii", "replace"), f"nmea{comp}")
                        pending = b""
                    continue
                m._timestamp = usec * 1.0e-6
                m._link = usec & 3
                yield Record(t, "mavlink", m, "mav")
        finally:
            if stats is not None:
                stats["tlog_bad"] = stats.get("tlog_bad", 0) + reader.bad_bytes


# -- NMEA logs ----------------------------------------------------------------------------------
def _clock_of(sentence: str, date_s: list) -> float | None:
    """UNIX time from an RMC / ZDA (date + time) or GGA (time, last date) sentence."""
    body = sentence.split("*", 1)[0]
    f = body.split(",")
    typ = f[0][-3:] if f and f[0][:1] == "$" else ""
    if typ == "RMC" and len(f) > 9:
        day = ddmmyy_unix_s(f[9])
    elif typ == "ZDA" and len(f) > 4:
        try:
            day = ymd_unix_s(int(f[4]), int(f[3]), int(f[2]))
        except ValueError:
            return None
    elif typ == "GGA" and len(f) > 1:
        day = date_s[0]
    else:
        return None
    sod = hms_s(f[1])
    if day is None or math.isnan(sod):
        return None
    date_s[0] = day
    return day + sod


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
    jump_s = 3600.0             # ticks further than this from the last one need confirming
    cand: float | None = None   # such a tick, waiting for the next one
    t_last = 0.0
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
            if clk is not None and t_tick is not None and not -jump_s <= clk - t_tick <= jump_s:
                # A tick far from the clock so far: believed only when the next tick agrees
                # (one RMC dated 2079 must not stop the clock for the rest of the log).
                if cand is None or not -jump_s <= clk - cand <= jump_s:
                    cand, clk = clk, None
                else:
                    cand, t_tick = None, None
                    for k, b in enumerate(bare):
                        yield Record(t_last + min(last_dt, max_span_s) * k / len(bare), "nmea", b, source)
                    bare = []
            elif clk is not None:
                cand = None  # the clock goes on: a waiting far tick was a single bad one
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
                t_tick = t_last = clk
            bare.append(sentence)
    if bare:
        t0 = t_tick if t_tick is not None else 0.0
        for k, b in enumerate(bare):
            yield Record(t0 + last_dt * k / len(bare), "nmea", b, source)


_NMEA_LINE = re.compile(rb"\s*(\\[^\\]*\\)?[$!]|\s*\d{10,16};[A-Za-z];[$!]|#")


def _kind_of(path: Path) -> str:
    """"tlog" or "nmea" from the name, else from the first 64 KB; ReplayError when the file
    is neither (one line, for the user)."""
    suffix = path.suffix.lower()
    if suffix in (".tlog", ".mavlink"):
        return "tlog"
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if suffix in (".nmea", ".log", ".txt", ".nmea0183") or not head:
        return "nmea"
    if len(head) >= 9 and head[8] in (0xFD, 0xFE):
        return "tlog"
    lines = head.splitlines()[:200]
    if any(_NMEA_LINE.match(ln) for ln in lines):
        return "nmea"
    raise ReplayError(f"{path} is not a log: neither tlog records nor NMEA lines ($..., TAG-block or "
                      "Signal K) in its first 64 KB; give a .tlog or an NMEA log")


def iter_records(paths: Iterable[str | Path], stats: dict | None = None) -> Iterator[Record]:
    """All records of all files, merged in time order (stable: file order, then line order)."""
    streams = []
    k_nmea = 0
    for p in paths:
        path = Path(p)
        if not path.is_file():
            raise ReplayError(f"no such log file: {path} (give a .tlog or an NMEA log path)")
        if _kind_of(path) == "tlog":
            it = iter_tlog(path, stats)
        else:
            it = iter_nmea_log(path, f"nmea{k_nmea}")
            k_nmea += 1
        streams.append(it)
    if len(streams) == 1:    # one file: its own order (the merge's key is for several)
        yield from streams[0]
        return
    keyed = [_keyed(i, it) for i, it in enumerate(streams)]
    for _t, _i, _j, rec in heapq.merge(*keyed, key=lambda x: (x[0], x[1], x[2])):
        yield rec


def _keyed(i: int, records: Iterator[Record]) -> Iterator[tuple[float, int, int, Record]]:
    return ((r.t_s, i, j, r) for j, r in enumerate(records))


__all__ = ["Record", "ReplayError", "iter_nmea_log", "iter_records", "iter_tlog"]
