"""Optional NMEA 0183 advisory output for chart plotters (docs/protocols.md sec. 1.3).

No standard sentence carries a predicted track, and OpenCPN turns incoming WPL into marks at
best (never a route), so the predicted end point goes out as a WPL mark (name ``PRED``, six
characters at most as many devices require), optionally with intermediate marks ``PRED1``...,
next to own-ship data: HDT (heading), RMC (position, SOG, COG; UTC from ``unix_s`` when given)
and VDR (estimated current set and drift). Pure: returns sentence strings (no CR LF).
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass

import pynmea2

from companion.core.state import ShipState
from companion.core.units import mps_to_kn
from companion.formats.nmea_log import format_lat, format_lon
from companion.formats.predictions import Prediction


@dataclass
class NmeaAdvisoryConfig:
    talker: str = "EC"              # electronic chart system / integrated navigation
    end_mark_name: str = "PRED"
    intermediate_marks: int = 0     # extra WPL marks evenly spaced along the path
    own_ship: bool = True


def _lat(lat_deg: float) -> tuple[str, str]:
    return format_lat(lat_deg, 4)


def _lon(lon_deg: float) -> tuple[str, str]:
    return format_lon(lon_deg, 4)


def _on_earth(lat_deg: float, lon_deg: float) -> bool:
    """A position a sentence can carry (a diverged prediction can hold inf or 1e308)."""
    return math.isfinite(lat_deg) and math.isfinite(lon_deg) and abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0


def _num(x: float, fmt: str) -> str:
    return format(x, fmt) if math.isfinite(x) else ""


class NmeaAdvisory:
    def __init__(self, cfg: NmeaAdvisoryConfig | None = None) -> None:
        self.cfg = cfg or NmeaAdvisoryConfig()
        if len(self.cfg.end_mark_name) > 6:
            raise ValueError("WPL mark names are limited to 6 characters on many devices")

    def wpl(self, lat_deg: float, lon_deg: float, name: str) -> str:
        la, ns = _lat(lat_deg)
        lo, ew = _lon(lon_deg)
        return pynmea2.WPL(self.cfg.talker, "WPL", (la, ns, lo, ew, name)).render()

    def own_ship(self, state: ShipState, unix_s: float | None = None) -> list[str]:
        t = self.cfg.talker
        out = []
        if math.isfinite(state.psi_rad):
            out.append(pynmea2.HDT(t, "HDT", (_num(math.degrees(state.psi_rad) % 360.0, ".1f"), "T")).render())
        if _on_earth(state.lat_deg, state.lon_deg):
            la, ns = _lat(state.lat_deg)
            lo, ew = _lon(state.lon_deg)
            if unix_s is not None:
                d = _dt.datetime.fromtimestamp(unix_s, _dt.UTC)
                hms, dmy = d.strftime("%H%M%S.") + f"{d.microsecond // 10000:02d}", d.strftime("%d%m%y")
            else:
                hms = dmy = ""
            sog = _num(mps_to_kn(state.sog_mps), ".2f")
            cog = _num(math.degrees(state.cog_rad) % 360.0 if math.isfinite(state.cog_rad) else math.nan, ".1f")
            out.append(pynmea2.RMC(t, "RMC", (hms, "A", la, ns, lo, ew, sog, cog, dmy, "", "", "A")).render())
        return out

    def vdr(self, p: Prediction) -> str | None:
        if not (math.isfinite(p.current_set_deg) and math.isfinite(p.current_drift_kn)):
            return None
        return pynmea2.VDR(self.cfg.talker, "VDR", (f"{p.current_set_deg:.1f}", "T", "", "M",
                                                    f"{p.current_drift_kn:.2f}", "N")).render()

    def sentences(self, p: Prediction, state: ShipState | None = None, unix_s: float | None = None) -> list[str]:
        """Own-ship data (when ``state`` given), VDR, intermediate marks, then the end mark."""
        out: list[str] = []
        if state is not None and self.cfg.own_ship:
            out += self.own_ship(state, unix_s)
        v = self.vdr(p)
        if v:
            out.append(v)
        if not p.valid or not p.path or not _on_earth(p.path[-1][1], p.path[-1][2]):
            return out
        k = self.cfg.intermediate_marks
        for i in range(1, k + 1):
            pt = p.path[round(i * (len(p.path) - 1) / (k + 1))]
            if _on_earth(pt[1], pt[2]):
                out.append(self.wpl(pt[1], pt[2], f"PRED{i}"[:6]))
        end = p.path[-1]
        out.append(self.wpl(end[1], end[2], self.cfg.end_mark_name))
        return out
