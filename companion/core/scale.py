"""The ship's scale: length L, service speed U0 and the time L/U0 (docs/design.md sec. 3b).

Estimator settings that describe the ship's motion (process noise, gates, windows, time
constants, speed thresholds) are stated in the prime-I units of the thesis (Pollard 2003,
sec. II.D): lengths in L, speeds in U0, times in L/U0. ``ShipScale`` turns such a
nondimensional figure into SI for one ship, so one configuration with only ``[ship]`` filled
in fits a 3 m free-running model and a 320 m VLCC alike. Sensor properties (a gyro's noise,
GPS noise, a sensor's staleness) are not scaled: they belong to the instrument, not the hull.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ShipScale:
    """L (m) and U0 (m/s); the defaults are Fossen's containership (175 m, 7 m/s)."""

    length_m: float = 175.0
    u0_mps: float = 7.0

    def __post_init__(self) -> None:
        if not (self.length_m > 0 and self.u0_mps > 0):
            raise ValueError("ship length and service speed must be positive")

    @property
    def time_s(self) -> float:
        """The ship's time unit L/U0 (25 s for the containership)."""
        return self.length_m / self.u0_mps

    def to_si(self, x_nd: float, speed_power: float, time_power: float) -> float:
        """A figure given in units of U0^speed_power / (L/U0)^time_power -> SI.

        E.g. a heading jerk PSD, (rad/s^3)^2 s, has speed_power 0 and time_power 5; an
        acceleration PSD, (m/s^2)^2 s, speed_power 2 and time_power 3; a time constant
        speed_power 0 and time_power -1."""
        return x_nd * self.u0_mps ** speed_power / self.time_s ** time_power


CONTAINERSHIP = ShipScale()

ScaledTable = dict[str, tuple[float, float, float]]


def resolve_scaled(cfg, table: ScaledTable, scale: ShipScale | None = None):
    """A copy of the dataclass ``cfg`` with every field of ``table`` that is unset (None)
    derived for ``scale`` (default: the containership). ``table``: name -> (value in the
    ship's units, speed power, time power), see ``ShipScale.to_si``."""
    sc = scale or CONTAINERSHIP
    fill = {name: sc.to_si(nd, sp, tp) for name, (nd, sp, tp) in table.items()
            if getattr(cfg, name) is None}
    return dataclasses.replace(cfg, **fill) if fill else cfg

__all__ = ["CONTAINERSHIP", "ScaledTable", "ShipScale", "resolve_scaled"]
