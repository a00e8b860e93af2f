"""NMEA 0183 sentence rendering for the simulated instruments (docs/protocols.md sec. 1.2).

One reading -> the sentences a real device of that kind sends, with the talker ids such
devices use: gyro HE (HDT, THS, ROT), inclinometer II (XDR roll, HRM), rudder angle
indicator / steering AG (RSA, ROR), engine room ER (RPM, source S per shaft), GNSS GP
(GGA + RMC + VTG, quality 1), Doppler log VD (VBW, VHW, VDR). Signs as the standards say:
ROT "-" = bow to port, RSA/ROR "-" = bow to port, roll/heel + = stbd down, VBW transverse
"-" = port. Twin rudder: RSA field 1 = stbd = rudder 1, field 3 = port = rudder 2; twin
shafts: RPM number 1 = stbd (shaft 1), 2 = port (odd stbd, even port); single = 0.

Sentences are returned without CR LF; each is <= 80 characters (82 with CR LF) and carries
its checksum. Sans-I/O: ``NmeaRenderer.render(reading, unix_s)`` returns strings.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from companion.formats.nmea_log import format_lat, format_lon, nmea_checksum
from sim_bridge.io.sensors import SensorReading

MAX_LEN = 80  # without CR LF


def sentence(talker: str, kind: str, fields: list[str]) -> str:
    """``$TTSSS,f1,...*hh`` with a correct checksum."""
    body = ",".join([talker + kind, *fields])
    s = f"${body}*{nmea_checksum(body)}"
    if len(s) > MAX_LEN:
        raise ValueError(f"NMEA sentence longer than {MAX_LEN} chars: {s}")
    return s


def _f(x: float, nd: int) -> str:
    """Fixed-point field; '-0.0' is written '0.0'."""
    s = f"{x:.{nd}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s


def _lat(lat_deg: float, decimals: int = 5) -> tuple[str, str]:
    return format_lat(lat_deg, decimals)


def _lon(lon_deg: float, decimals: int = 5) -> tuple[str, str]:
    return format_lon(lon_deg, decimals)


def _utc(unix_s: float) -> tuple[str, str]:
    """(hhmmss.ss, ddmmyy) of a UNIX time."""
    cs = int(round(unix_s * 100.0))
    secs, frac = divmod(cs, 100)
    tm = time.gmtime(secs)
    return (f"{tm.tm_hour:02d}{tm.tm_min:02d}{tm.tm_sec:02d}.{frac:02d}",
            f"{tm.tm_mday:02d}{tm.tm_mon:02d}{tm.tm_year % 100:02d}")


@dataclass(frozen=True)
class NmeaConfig:
    """Which sentences to send. ``hdt``/``ths`` both on: a gyro with both outputs."""

    hdt: bool = True
    ths: bool = True
    rot: bool = True
    xdr: bool = True
    hrm: bool = True
    rsa: bool = True
    rpm: bool = True
    gps: bool = True       # GGA + RMC + VTG
    vbw: bool = True
    vhw: bool = True
    vdr: bool = True
    ror: bool = True
    gps_sats: int = 10
    gps_hdop: float = 0.9
    # decimals of the speed fields (kn: SOG, VBW, VHW) and of the lat/lon minutes; a Froude
    # model's instruments need more (``for_scale``) or the field format, not the sensor,
    # sets their resolution
    speed_decimals: int = 2
    position_decimals: int = 5

    @classmethod
    def for_scale(cls, s: float, **kw) -> NmeaConfig:
        """Field decimals that keep Froude-scaled instruments (length ratio ``s``: speeds x
        sqrt(s), positions x s) at the full-scale resolution in the ship's units."""
        extra = lambda f: max(0, math.ceil(-math.log10(f) - 1e-9))  # noqa: E731
        return cls(speed_decimals=2 + extra(math.sqrt(s)), position_decimals=5 + extra(s), **kw)


class RollStats:
    """Roll period and amplitudes for HRM from the roll readings (upward zero crossings give
    the period; the largest excursion of the last half-cycle each side gives the amplitude;
    peak hold since start)."""

    def __init__(self) -> None:
        self.period_s = math.nan
        self.amp_port = math.nan
        self.amp_stbd = math.nan
        self.peak_port = 0.0
        self.peak_stbd = 0.0
        self._last: tuple[float, float] | None = None
        self._last_up_t: float | None = None
        self._cur_max = 0.0
        self._cur_min = 0.0

    def update(self, t_s: float, roll_deg: float) -> None:
        self.peak_stbd = max(self.peak_stbd, roll_deg)
        self.peak_port = max(self.peak_port, -roll_deg)
        self._cur_max = max(self._cur_max, roll_deg)
        self._cur_min = min(self._cur_min, roll_deg)
        if self._last is not None:
            t0, r0 = self._last
            if r0 < 0.0 <= roll_deg:  # upward crossing ends a port half-cycle
                tc = t0 + (t_s - t0) * (-r0) / (roll_deg - r0)
                if self._last_up_t is not None:
                    self.period_s = tc - self._last_up_t
                self._last_up_t = tc
                self.amp_port = -self._cur_min
                self._cur_min = 0.0
            elif r0 > 0.0 >= roll_deg:
                self.amp_stbd = self._cur_max
                self._cur_max = 0.0
        self._last = (t_s, roll_deg)


def _opt(x: float, nd: int) -> str:
    return "" if math.isnan(x) else _f(x, nd)


class NmeaRenderer:
    """Renders sensor readings as NMEA 0183 sentences."""

    def __init__(self, config: NmeaConfig | None = None) -> None:
        self.config = config or NmeaConfig()
        self.roll = RollStats()
        self._reset_utc: tuple[str, str] | None = None
        self._heading_deg = math.nan  # last gyro heading, repeated in VHW as integrated logs do

    def render(self, r: SensorReading, unix_s: float) -> list[str]:
        fn = getattr(self, "_" + r.sensor, None)
        return fn(r, unix_s) if fn is not None else []

    def _heading(self, r: SensorReading, unix_s: float) -> list[str]:
        h = _f(r.values["heading_deg"], 1)
        self._heading_deg = r.values["heading_deg"] if r.valid else math.nan
        out = []
        if self.config.hdt:
            out.append(sentence("HE", "HDT", [h if r.valid else "", "T"]))
        if self.config.ths:
            out.append(sentence("HE", "THS", [h if r.valid else "", "A" if r.valid else "V"]))
        return out

    def _rot(self, r: SensorReading, unix_s: float) -> list[str]:
        if not self.config.rot:
            return []
        return [sentence("HE", "ROT", [_f(r.values["rot_deg_per_min"], 1), "A" if r.valid else "V"])]

    def _roll(self, r: SensorReading, unix_s: float) -> list[str]:
        roll = r.values["roll_deg"]
        self.roll.update(r.t_s, roll)
        out = []
        if self.config.xdr:
            out.append(sentence("II", "XDR", ["A", _f(roll, 2), "D", "ROLL"]))
        if self.config.hrm:
            if self._reset_utc is None:
                self._reset_utc = _utc(unix_s)
            hms, dmy = self._reset_utc
            st = self.roll
            out.append(sentence("II", "HRM", [
                _f(roll, 2), _opt(st.period_s, 1), _opt(st.amp_port, 2), _opt(st.amp_stbd, 2),
                "A" if r.valid else "V", _f(st.peak_port, 2), _f(st.peak_stbd, 2),
                hms.split(".")[0], dmy[0:2], dmy[2:4]]))
        return out

    def _rudder(self, r: SensorReading, unix_s: float) -> list[str]:
        if not self.config.rsa:
            return []
        st = "A" if r.valid else "V"
        r1 = _f(r.values["rudder1_deg"], 1)
        if "rudder2_deg" in r.values:
            return [sentence("AG", "RSA", [r1, st, _f(r.values["rudder2_deg"], 1), st])]
        return [sentence("AG", "RSA", [r1, st, "", "V"])]

    def _rpm(self, r: SensorReading, unix_s: float) -> list[str]:
        if not self.config.rpm:
            return []
        st = "A" if r.valid else "V"
        if "shaft2_rpm" in r.values:
            shafts = [(1, r.values["shaft1_rpm"]), (2, r.values["shaft2_rpm"])]
        else:
            shafts = [(0, r.values["shaft1_rpm"])]
        # pitch field empty: fixed-pitch propellers
        return [sentence("ER", "RPM", ["S", str(no), _f(rpm, 1), "", st]) for no, rpm in shafts]

    def _gps(self, r: SensorReading, unix_s: float) -> list[str]:
        if not self.config.gps:
            return []
        v = r.values
        hms, dmy = _utc(unix_s)
        nd, pd = self.config.speed_decimals, self.config.position_decimals
        la, ns = _lat(v["lat_deg"], pd)
        lo, ew = _lon(v["lon_deg"], pd)
        sog, cog = _f(v["sog_kn"], nd), _f(v["cog_deg"], 1)
        q = "1" if r.valid else "0"
        kmh = _f(v["sog_kn"] * 1.852, nd)
        return [
            sentence("GP", "GGA", [hms, la, ns, lo, ew, q, f"{self.config.gps_sats:02d}",
                                   _f(self.config.gps_hdop, 1), "0.0", "M", "0.0", "M", "", ""]),
            sentence("GP", "RMC", [hms, "A" if r.valid else "V", la, ns, lo, ew, sog, cog, dmy,
                                   "", "", "A" if r.valid else "N"]),
            sentence("GP", "VTG", [cog, "T", "", "M", sog, "N", kmh, "K", "A" if r.valid else "N"]),
        ]

    def _log(self, r: SensorReading, unix_s: float) -> list[str]:
        v = r.values
        st = "A" if r.valid else "V"
        out = []
        nd = self.config.speed_decimals
        if self.config.vbw:
            out.append(sentence("VD", "VBW", [
                _f(v["water_long_kn"], nd), _f(v["water_trans_kn"], nd), st,
                _f(v["ground_long_kn"], nd), _f(v["ground_trans_kn"], nd), st]))
        if self.config.vhw:
            # heading: the last gyro heading (empty until there is one), as an integrated log
            kn = v["water_long_kn"]
            out.append(sentence("VD", "VHW", [_opt(self._heading_deg, 1), "T", "", "M",
                                              _f(kn, nd), "N", _f(kn * 1.852, nd), "K"]))
        return out

    def _current(self, r: SensorReading, unix_s: float) -> list[str]:
        if not self.config.vdr:
            return []
        v = r.values
        return [sentence("VD", "VDR", [_f(v["set_deg"], 1), "T", "", "M", _f(v["drift_kn"], 2), "N"])]

    def _order(self, r: SensorReading, unix_s: float) -> list[str]:
        if not self.config.ror:
            return []
        o = _f(r.values["rudder_order_deg"], 1)
        return [sentence("AG", "ROR", [o, "A", o, "A", "B"])]
