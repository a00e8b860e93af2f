"""Flat-earth local tangent plane (NED) <-> WGS-84 latitude/longitude.

Uses the WGS-84 meridian and prime-vertical radii of curvature at the origin latitude
(the usual "flat earth" navigation approximation). Over the ranges here (a few km) the
error is below a few centimetres per kilometre.
"""

from __future__ import annotations

import math

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


def radii_m(lat0_deg: float) -> tuple[float, float]:
    """(meridian radius M, prime-vertical radius N) at latitude lat0, metres."""
    s = math.sin(math.radians(lat0_deg))
    d = 1.0 - WGS84_E2 * s * s
    n = WGS84_A / math.sqrt(d)
    m = WGS84_A * (1.0 - WGS84_E2) / (d * math.sqrt(d))
    return m, n


class LocalFrame:
    """NED tangent plane anchored at (lat0_deg, lon0_deg)."""

    __slots__ = ("lat0_deg", "lon0_deg", "_m", "_n_cos")

    def __init__(self, lat0_deg: float, lon0_deg: float) -> None:
        self.lat0_deg = float(lat0_deg)
        self.lon0_deg = float(lon0_deg)
        m, n = radii_m(self.lat0_deg)
        self._m = m
        self._n_cos = n * math.cos(math.radians(self.lat0_deg))

    def to_latlon(self, north_m: float, east_m: float) -> tuple[float, float]:
        return (self.lat0_deg + math.degrees(north_m / self._m),
                self.lon0_deg + math.degrees(east_m / self._n_cos))

    def to_ned(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        dlon = (lon_deg - self.lon0_deg + 180.0) % 360.0 - 180.0
        return (math.radians(lat_deg - self.lat0_deg) * self._m,
                math.radians(dlon) * self._n_cos)
