"""NMEA 0183 line -> measurements (layouts and signs: docs/protocols.md sec. 1.2).

Sans-I/O: ``NmeaParser(cfg).parse(line, t_rx_s, source)`` takes one line (str or bytes) and
its receive time and returns a list of :class:`~companion.core.measurements.Measurement` in SI.

The field splitting is our own rather than pynmea2's: it is several times faster (the ingest
goal is >= 20,000 sentences/s with the pre-filter) and it lets us accept real-world quirks
pynmea2 turns into strings: B&G's ``-3.-4`` decimals, empty fields, lower-case checksums,
TAG-block prefixes. Sentence layouts are those pynmea2 and gpsd document; THS and HRM (absent
from pynmea2) follow companion.formats.nmea_types.

Everything is counted in ``parser.health`` (one counter per kind of problem, plus
``ok:<TYPE>`` per accepted sentence type); the parser never raises on any input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import isfinite

from companion.core.health import Health, HealthConfig
from companion.core.measurements import Kind, Measurement
from companion.core.units import DEG, KNOT_MPS, wrap_2pi, wrap_pi
from companion.formats.nmea_log import checksum_int
from companion.formats.nmea_time import ddmmyy_unix_s, hms_s, ymd_unix_s

_KMH_MPS = 1.0 / 3.6


@dataclass
class NmeaConfig:
    """Settings of the NMEA parser."""

    # magnetic variation (deg, E +) for HDM and for HDG without its own variation field;
    # None: use the last variation seen in RMC/HDG, and drop HDM until one is seen
    variation_deg: float | None = None
    rsa_scale: float = 1.0                 # RSA is "proportional, not necessarily degrees"
    engine_rpm_as_shaft: bool = True       # RPM source E used as shaft speed ...
    engine_to_shaft_ratio: float = 1.0     # ... divided by this gearbox ratio
    # "auto": a sentence type without *hh is rejected once its source has sent that type with
    # a checksum (a truncated "$HEHDT,12" is not heading 12 deg; an old sensor that never
    # sends checksums is still read); "required": always rejected; "optional": never.
    checksum: str = "auto"
    max_line_chars: int = 200              # longer lines are garbage (limit is 82)
    health: HealthConfig | None = None

    def __post_init__(self) -> None:
        if self.checksum not in CHECKSUM_POLICIES:
            raise ValueError(f"nmea_in.checksum must be one of {', '.join(CHECKSUM_POLICIES)}, got {self.checksum!r}")
        if self.variation_deg is not None and not -180.0 <= self.variation_deg <= 180.0:
            raise ValueError(f"nmea_in.variation_deg = {self.variation_deg!r}: allowed -180 .. 180")


CHECKSUM_POLICIES = ("auto", "required", "optional")
MAX_VARIATION_DEG = 180.0   # magnetic variation / deviation beyond this is garbage (kept for later lines)
DATE_YEARS = (1980, 2200)   # a stored date outside these years is garbage
MAX_IGNORED_TYPES = 64      # distinct ignored sentence types counted by name


def _num(s: str) -> float:
    """Field -> float; nan when empty or unparsable. Accepts B&G's ``-3.-4`` / ``0.-5``."""
    if not s:
        return math.nan
    try:
        v = float(s)
    except ValueError:
        if ".-" in s:  # B&G: sign repeated after the decimal point
            t = s.replace("-", "")
            try:
                v = -float(t)
            except ValueError:
                return math.nan
            return v
        return math.nan
    if v != v or v in (math.inf, -math.inf):
        raise _NonFinite(s)
    return v


class _NonFinite(ValueError):
    pass


def _latlon(val: str, hemi: str, deg_digits: int) -> float:
    """ddmm.mmmm + N/S (or dddmm.mmmm + E/W) -> signed degrees; nan if empty/bad."""
    if not val or not hemi:
        return math.nan
    try:
        d = float(val[:deg_digits])
        m = float(val[deg_digits:])
    except ValueError:
        return math.nan
    if m >= 60.0 or m < 0 or d < 0:
        return math.nan
    v = d + m / 60.0
    if hemi in ("S", "W"):
        return -v
    if hemi in ("N", "E"):
        return v
    return math.nan


def _ew(val: float, d: str) -> float:
    """Signed (E +) from value and E/W letter; W negative."""
    return -val if d == "W" else val


# counters that annotate a line rather than give its outcome (every line has one outcome)
ANNOTATIONS = frozenset({"lines", "measurements", "no_checksum", "short_checksum"})


class NmeaParser:
    """Stateful (variation, date) NMEA 0183 parser. One per input stream keeps its state
    apart; sharing one across streams is also fine (state is only variation and date)."""

    def __init__(self, cfg: NmeaConfig | None = None) -> None:
        self.cfg = cfg or NmeaConfig()
        self.health = Health("nmea_in", self.cfg.health)
        self._variation_deg: float | None = None  # last seen (RMC / HDG)
        self._date_unix_s: float | None = None     # midnight UTC of the last seen date
        self._checksummed: set[tuple[str, str]] = set()  # (source, address) seen with *hh
        self._handlers = {
            "HDT": self._hdt, "THS": self._ths, "HDG": self._hdg, "HDM": self._hdm,
            "ROT": self._rot, "XDR": self._xdr, "HRM": self._hrm, "RSA": self._rsa,
            "ROR": self._ror, "RPM": self._rpm, "PRC": self._prc, "GGA": self._gga, "RMC": self._rmc,
            "VTG": self._vtg, "GLL": self._gll, "VBW": self._vbw, "VHW": self._vhw,
            "VDR": self._vdr, "MWV": self._mwv, "ZDA": self._zda,
        }

    @property
    def counts(self) -> dict[str, int]:
        return self.health.snapshot()

    # -- framing ---------------------------------------------------------------------------
    def parse(self, line: str | bytes, t_rx_s: float, source: str = "nmea0") -> list[Measurement]:
        """One line -> measurements. Never raises; problems are counted in ``self.health``."""
        h = self.health
        h.counts["lines"] += 1
        try:
            if isinstance(line, (bytes, bytearray)):
                line = bytes(line).decode("ascii", "replace")
            s = line.strip()
            if not s:
                h.counts["empty"] += 1
                return []
            if len(s) > self.cfg.max_line_chars:
                h.bad("too_long", t_rx_s, s)
                return []
            if s[0] == "\\":  # TAG block: \c:..*hh\$.... (time is the caller's business)
                end = s.find("\\", 1)
                if end < 0:
                    h.bad("bad_tag_block", t_rx_s, s)
                    return []
                s = s[end + 1:]
            if not s or s[0] not in "$!":
                h.bad("no_start", t_rx_s, s)
                return []
            star = s.rfind("*")
            if star >= 0:
                body, cs = s[1:star], s[star + 1:star + 3]
                try:
                    want = int(cs, 16)
                except ValueError:
                    h.bad("bad_checksum", t_rx_s, s)
                    return []
                if checksum_int(body) != want:
                    h.bad("bad_checksum", t_rx_s, s)
                    return []
                if len(cs) != 2:  # seen in the wild: "*5" for "*05"
                    h.counts["short_checksum"] += 1
                if self.cfg.checksum == "auto":
                    self._checksummed.add((source, body.split(",", 1)[0]))
            else:
                policy = self.cfg.checksum
                if policy == "required" or (policy == "auto" and (source, s[1:].split(",", 1)[0]) in self._checksummed):
                    h.bad("no_checksum_rejected", t_rx_s, s)
                    return []
                h.counts["no_checksum"] += 1
                body = s[1:]
            if s[0] == "!":  # AIS and other encapsulated sentences: not ours
                self._ignored(body[2:5])
                return []
            f = body.split(",")
            addr = f[0]
            if addr[:1] == "P":  # proprietary ($PFEC, $PGRM...)
                h.counts["ignored:proprietary"] += 1
                return []
            if len(addr) < 5 or not addr.isalnum():
                h.bad("bad_address", t_rx_s, s)
                return []
            typ = addr[-3:]
            handler = self._handlers.get(typ)
            if handler is None:
                self._ignored(typ)
                return []
            out = handler(f, t_rx_s, source + ":" + typ, s)
            if out is None:  # handler counted and logged the reason
                return []
            for m in out:
                for v in m.values:
                    if not isfinite(v):
                        h.bad("non_finite", t_rx_s, s)
                        return []
            h.counts["ok:" + typ] += 1
            h.counts["measurements"] += len(out)
            return out
        except _NonFinite:
            h.bad("non_finite", t_rx_s, line)
            return []
        except Exception as e:  # noqa: BLE001 - a parser bug must not stop the ship's input
            h.bad("parser_error:" + type(e).__name__, t_rx_s, line)
            return []

    # -- helpers -----------------------------------------------------------------------------
    def _ignored(self, typ: str) -> None:
        """Count a sentence type we do not read; garbage invents types without end, so only
        the first MAX_IGNORED_TYPES get their own counter (memory stays bounded)."""
        key = "ignored:" + typ
        counts = self.health.counts
        if key not in counts and sum(k.startswith("ignored:") for k in counts) >= MAX_IGNORED_TYPES:
            key = "ignored:other"
        counts[key] += 1

    def _reject(self, kind: str, t: float, line: str) -> None:
        self.health.bad(kind, t, line)
        return None

    @staticmethod
    def _field(f: list[str], i: int) -> str:
        return f[i] if i < len(f) else ""

    def _heading(self, deg: float, t: float, src: str, line: str):
        if math.isnan(deg):
            return self._reject("empty_field", t, line)
        if not -360.0 <= deg <= 720.0:
            return self._reject("out_of_range", t, line)
        return [Measurement(t, Kind.HEADING, (wrap_2pi(deg * DEG),), src)]

    def _variation(self) -> float | None:
        return self.cfg.variation_deg if self.cfg.variation_deg is not None else self._variation_deg

    # -- heading -----------------------------------------------------------------------------
    def _hdt(self, f, t, src, line):
        return self._heading(_num(self._field(f, 1)), t, src, line)

    def _ths(self, f, t, src, line):
        mode = self._field(f, 2)
        if mode == "V":  # invalid (gpsd ignores it too)
            return self._reject("status_invalid", t, line)
        return self._heading(_num(self._field(f, 1)), t, src, line)

    def _hdg(self, f, t, src, line):
        hdg = _num(self._field(f, 1))
        dev = _num(self._field(f, 2))
        var = _num(self._field(f, 4))
        if abs(dev) > MAX_VARIATION_DEG or abs(var) > MAX_VARIATION_DEG:
            return self._reject("out_of_range", t, line)
        if not math.isnan(var):
            self._variation_deg = _ew(var, self._field(f, 5))
        dev = 0.0 if math.isnan(dev) else _ew(dev, self._field(f, 3))
        v = self._variation()
        if v is None:
            return self._reject("no_variation", t, line)
        # true = sensor + deviation (E +) + variation (E +) (docs/protocols.md sec. 1.2)
        return self._heading(hdg + dev + v, t, src, line)

    def _hdm(self, f, t, src, line):
        v = self._variation()
        if v is None:
            return self._reject("no_variation", t, line)
        return self._heading(_num(self._field(f, 1)) + v, t, src, line)

    def _rot(self, f, t, src, line):
        if self._field(f, 2) == "V":
            return self._reject("status_invalid", t, line)
        rot = _num(self._field(f, 1))  # deg/min, - = bow to port
        if math.isnan(rot):
            return self._reject("empty_field", t, line)
        if abs(rot) > 3600.0:
            return self._reject("out_of_range", t, line)
        return [Measurement(t, Kind.YAW_RATE, (rot * DEG / 60.0,), src)]

    # -- attitude ----------------------------------------------------------------------------
    def _xdr(self, f, t, src, line):
        out = []
        n_ang = 0
        for i in range(1, len(f) - 3, 4):
            typ, val, units, name = f[i], f[i + 1], f[i + 2], f[i + 3].upper()
            if typ != "A" or units != "D":
                continue
            n_ang += 1
            v = _num(val)
            if math.isnan(v):
                continue  # missing value in a group: common, not an error of the sentence
            if name in ("ROLL", "HEEL"):
                if abs(v) > 90.0:
                    return self._reject("out_of_range", t, line)
                out.append(Measurement(t, Kind.ROLL, (v * DEG,), src))
            elif name in ("PTCH", "PITCH", "TRIM"):
                if abs(v) > 90.0:
                    return self._reject("out_of_range", t, line)
                out.append(Measurement(t, Kind.PITCH, (v * DEG,), src))
            elif name.startswith("RUDDER"):
                if abs(v) > 90.0:
                    return self._reject("out_of_range", t, line)
                idx = 1 if name.endswith(("P", "PORT")) and name != "RUDDER" else 0
                out.append(Measurement(t, Kind.RUDDER, (v * DEG,), src, idx))
        if not out:
            self.health.counts["xdr_nothing_used"] += 1
            return None
        return out

    def _hrm(self, f, t, src, line):
        if self._field(f, 5) == "V":
            return self._reject("status_invalid", t, line)
        heel = _num(self._field(f, 1))  # + stbd
        if math.isnan(heel):
            return self._reject("empty_field", t, line)
        if abs(heel) > 90.0:
            return self._reject("out_of_range", t, line)
        return [Measurement(t, Kind.ROLL, (heel * DEG,), src)]

    # -- rudder and shafts -------------------------------------------------------------------
    def _rudder_pair(self, f, t, src, line, kind, scale):
        out = []
        # field 1 stbd (or single) -> index 0; field 3 port -> index 1; status must be A
        for idx, (vi, si) in enumerate(((1, 2), (3, 4))):
            v = _num(self._field(f, vi))
            st = self._field(f, si)
            if math.isnan(v) or st == "V":
                continue
            v *= scale
            if abs(v) > 90.0:
                return self._reject("out_of_range", t, line)
            out.append(Measurement(t, kind, (v * DEG,), src, idx))
        if not out:
            return self._reject("empty_field", t, line)
        return out

    def _rsa(self, f, t, src, line):
        return self._rudder_pair(f, t, src, line, Kind.RUDDER, self.cfg.rsa_scale)

    def _ror(self, f, t, src, line):
        return self._rudder_pair(f, t, src, line, Kind.RUDDER_ORDER, 1.0)

    def _rpm(self, f, t, src, line):
        if self._field(f, 5) == "V":
            return self._reject("status_invalid", t, line)
        kind_src = self._field(f, 1)
        try:
            num = int(self._field(f, 2) or "0")
        except ValueError:
            return self._reject("bad_field", t, line)
        rpm = _num(self._field(f, 3))
        if math.isnan(rpm):
            return self._reject("empty_field", t, line)
        if kind_src == "E":
            if not self.cfg.engine_rpm_as_shaft:
                self.health.counts["ignored:engine_rpm"] += 1
                return None
            rpm /= self.cfg.engine_to_shaft_ratio
            src += ":E"
        elif kind_src != "S":
            return self._reject("bad_field", t, line)
        if abs(rpm) > 20000.0 or not 0 <= num <= 9:
            return self._reject("out_of_range", t, line)
        return [Measurement(t, Kind.SHAFT_RPM, (rpm,), src, num)]

    def _prc(self, f, t, src, line):
        """PRC, propulsion remote control status (IEC 61162-1): the RPM demand (field 3) of
        shaft field 8 (numbered as RPM) when its mode (field 4) is R, rpm; a demand in per
        cent of an rpm the companion does not know (P) or invalid (V) is not used."""
        mode = self._field(f, 4)
        if mode != "R":
            if mode == "P":
                self.health.counts["ignored:prc_percent"] += 1
                return None
            return self._reject("status_invalid", t, line)
        rpm = _num(self._field(f, 3))
        try:
            num = int(self._field(f, 8) or "0")
        except ValueError:
            return self._reject("bad_field", t, line)
        if math.isnan(rpm):
            return self._reject("empty_field", t, line)
        if abs(rpm) > 20000.0 or not 0 <= num <= 99:
            return self._reject("out_of_range", t, line)
        return [Measurement(t, Kind.SHAFT_ORDER, (rpm,), src, num)]

    # -- position, velocity, clock -----------------------------------------------------------
    def _fix(self, t, src, lat, lon, line):
        if math.isnan(lat) or math.isnan(lon):
            return self._reject("empty_field", t, line)
        if abs(lat) > 90.0 or abs(lon) > 180.0:
            return self._reject("out_of_range", t, line)
        return Measurement(t, Kind.POSITION, (lat, lon), src)

    def _utc(self, t, src, sod: float):
        if self._date_unix_s is None or math.isnan(sod):
            return None
        return Measurement(t, Kind.UTC, (self._date_unix_s + sod,), src)

    def _gga(self, f, t, src, line):
        q = self._field(f, 6)
        if q in ("", "0"):
            return self._reject("no_fix", t, line)
        if q not in ("1", "2", "3", "4", "5", "9"):  # 6 DR, 7 manual, 8 simulation
            return self._reject("fix_not_measured", t, line)
        m = self._fix(t, src, _latlon(self._field(f, 2), self._field(f, 3), 2),
                      _latlon(self._field(f, 4), self._field(f, 5), 3), line)
        if m is None:
            return None
        u = self._utc(t, src, hms_s(self._field(f, 1)))
        return [m] if u is None else [m, u]

    def _rmc(self, f, t, src, line):
        day = ddmmyy_unix_s(self._field(f, 9))
        if day is not None:
            self._date_unix_s = day
        var = _num(self._field(f, 10))
        if abs(var) > MAX_VARIATION_DEG:
            return self._reject("out_of_range", t, line)
        if not math.isnan(var):
            self._variation_deg = _ew(var, self._field(f, 11))
        if self._field(f, 2) != "A":
            return self._reject("status_invalid", t, line)
        mode = self._field(f, 12)
        if mode in ("N", "E", "M", "S"):  # not a measured fix (NMEA 2.3 mode)
            return self._reject("fix_not_measured", t, line)
        m = self._fix(t, src, _latlon(self._field(f, 3), self._field(f, 4), 2),
                      _latlon(self._field(f, 5), self._field(f, 6), 3), line)
        if m is None:
            return None
        out = [m]
        sog, cog = _num(self._field(f, 7)), _num(self._field(f, 8))
        if not math.isnan(sog):
            if not 0.0 <= sog < 200.0:
                return self._reject("out_of_range", t, line)
            if math.isnan(cog) and sog == 0.0:
                cog = 0.0  # at rest: course undefined, velocity is zero anyway
            if not math.isnan(cog):
                out.append(Measurement(t, Kind.SOG_COG, (sog * KNOT_MPS, wrap_2pi(cog * DEG)), src))
        u = self._utc(t, src, hms_s(self._field(f, 1)))
        if u is not None:
            out.append(u)
        return out

    def _vtg(self, f, t, src, line):
        mode = self._field(f, 9)
        if mode in ("N", "E", "M", "S"):
            return self._reject("fix_not_measured", t, line)
        cog = _num(self._field(f, 1))
        sog = _num(self._field(f, 5))
        if math.isnan(sog):
            kmh = _num(self._field(f, 7))
            sog = kmh * _KMH_MPS / KNOT_MPS if not math.isnan(kmh) else math.nan
        if math.isnan(sog):
            return self._reject("empty_field", t, line)
        if not 0.0 <= sog < 200.0:
            return self._reject("out_of_range", t, line)
        if math.isnan(cog):
            if sog != 0.0:
                return self._reject("empty_field", t, line)
            cog = 0.0
        return [Measurement(t, Kind.SOG_COG, (sog * KNOT_MPS, wrap_2pi(cog * DEG)), src)]

    def _gll(self, f, t, src, line):
        if self._field(f, 6) != "A":
            return self._reject("status_invalid", t, line)
        if self._field(f, 7) in ("N", "E", "M", "S"):
            return self._reject("fix_not_measured", t, line)
        m = self._fix(t, src, _latlon(self._field(f, 1), self._field(f, 2), 2),
                      _latlon(self._field(f, 3), self._field(f, 4), 3), line)
        return None if m is None else [m]

    def _zda(self, f, t, src, line):
        try:
            day, mon, year = int(f[2]), int(f[3]), int(f[4])
        except (ValueError, IndexError):
            return self._reject("bad_field", t, line)
        date = ymd_unix_s(year, mon, day) if DATE_YEARS[0] <= year <= DATE_YEARS[1] else None
        if date is None:
            return self._reject("out_of_range", t, line)
        self._date_unix_s = date
        u = self._utc(t, src, hms_s(self._field(f, 1)))
        return self._reject("bad_field", t, line) if u is None else [u]

    # -- water speed, current, wind ----------------------------------------------------------
    def _vbw(self, f, t, src, line):
        out = []
        # water: 1 longitudinal, 2 transverse (- = port), 3 status; ground: 4, 5, 6
        for kind, i in ((Kind.V_WATER_BODY, 1), (Kind.V_GROUND_BODY, 4)):
            lon, tr, st = _num(self._field(f, i)), _num(self._field(f, i + 1)), self._field(f, i + 2)
            if st != "A" or math.isnan(lon) or math.isnan(tr):
                continue
            if abs(lon) > 100.0 or abs(tr) > 100.0:
                return self._reject("out_of_range", t, line)
            out.append(Measurement(t, kind, (lon * KNOT_MPS, tr * KNOT_MPS), src))
        if not out:
            return self._reject("status_invalid", t, line)
        return out

    def _vhw(self, f, t, src, line):
        kn = _num(self._field(f, 5))
        if math.isnan(kn):
            kmh = _num(self._field(f, 7))
            v = kmh * _KMH_MPS
        else:
            v = kn * KNOT_MPS
        if math.isnan(v):
            return self._reject("empty_field", t, line)
        if abs(v) > 60.0:
            return self._reject("out_of_range", t, line)
        # VHW's heading fields are a copy of a compass we read directly: not used
        return [Measurement(t, Kind.WATER_SPEED, (v,), src)]

    def _vdr(self, f, t, src, line):
        set_deg = _num(self._field(f, 1))
        if math.isnan(set_deg):
            v = self._variation()
            m = _num(self._field(f, 3))
            set_deg = m + v if v is not None else math.nan
        drift = _num(self._field(f, 5))
        if math.isnan(set_deg) or math.isnan(drift):
            return self._reject("empty_field", t, line)
        if not 0.0 <= drift < 30.0:
            return self._reject("out_of_range", t, line)
        d = drift * KNOT_MPS  # set = direction the current flows toward
        return [Measurement(t, Kind.CURRENT, (d * math.cos(set_deg * DEG), d * math.sin(set_deg * DEG)), src)]

    def _mwv(self, f, t, src, line):
        if self._field(f, 5) != "A":
            return self._reject("status_invalid", t, line)
        ang, ref, spd, unit = _num(self._field(f, 1)), self._field(f, 2), _num(self._field(f, 3)), self._field(f, 4)
        if math.isnan(ang) or math.isnan(spd):
            return self._reject("empty_field", t, line)
        k = {"N": KNOT_MPS, "M": 1.0, "K": _KMH_MPS, "S": 1609.344 / 3600.0}.get(unit)
        if k is None or ref not in ("R", "T"):
            return self._reject("bad_field", t, line)
        if not 0.0 <= spd < 300.0 or not -360.0 <= ang <= 360.0:
            return self._reject("out_of_range", t, line)
        kind = Kind.WIND_REL if ref == "R" else Kind.WIND_TRUE
        return [Measurement(t, kind, (spd * k, wrap_pi(ang * DEG)), src)]


__all__ = ["ANNOTATIONS", "NmeaConfig", "NmeaParser"]
