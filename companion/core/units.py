"""Unit conversions, in one place (docs/design.md sec. 2: SI inside, convert at the edges)."""

from __future__ import annotations

import math

KNOT_MPS = 1852.0 / 3600.0  # 1 kn in m/s (exact)
DEG = math.pi / 180.0


def kn_to_mps(kn: float) -> float:
    return kn * KNOT_MPS


def mps_to_kn(mps: float) -> float:
    return mps / KNOT_MPS


def wrap_pi(a_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a_rad + math.pi) % (2.0 * math.pi) - math.pi


def wrap_2pi(a_rad: float) -> float:
    """Wrap an angle to [0, 2 pi) (compass convention)."""
    return a_rad % (2.0 * math.pi)


def wrap_360(a_deg: float) -> float:
    return a_deg % 360.0
