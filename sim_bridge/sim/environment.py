"""Environment of the simulated ship: constant current, random wave moments, true wind.

* Current: constant, given as *set* (direction toward which it flows, deg true) and *drift*
  (kn). It is added to the position kinematics (dx/dt += Vc_n, dy/dt += Vc_e), so the ground
  track carries it exactly and the water-relative motion is unchanged.
* Waves: thesis table 4.1 drives the truth model with "1st order roll and yaw random wave
  models" (ch. II sec. C, ch. IV sec. A.1). Implemented as two independent first-order
  Gauss-Markov processes w_dot = -w/T_c + noise, sampled exactly at the integration step
  (w[k+1] = a w[k] + sigma sqrt(1 - a^2) e[k], a = exp(-h/T_c), e ~ N(0, 1) from a seeded
  numpy Generator) and held over each step like an input. They are added to the
  nondimensional roll and yaw moments K', N' (as MSS exRRD2 adds its wave moment to K').
  Defaults give about 0.55 deg rms roll (peaks ~1.8 deg) and 0.25 deg rms heading wander
  at 7 m/s on a straight course (30 min runs, seeds 0-2).
* Wind: true wind speed and the direction it comes *from*; the relative (apparent) wind
  seen on board is computed from the ship's ground velocity and heading at every sample
  (no wind forces: the thesis captures wind in its bias terms, sec. IV.A).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.units import kn_to_mps


@dataclass
class WaveConfig:
    """First-order random wave disturbance (nondimensional prime-system moments)."""

    roll_std: float = 2.0e-6       # rms of tau_K
    yaw_std: float = 2.0e-6        # rms of tau_N
    roll_tc_s: float = 4.0         # correlation time constants
    yaw_tc_s: float = 8.0


def current_ned(set_deg: float, drift_kn: float) -> tuple[float, float]:
    """(north, east) current in m/s for a set (toward, deg true) and drift (kn)."""
    s = math.radians(set_deg)
    d = kn_to_mps(drift_kn)
    return d * math.cos(s), d * math.sin(s)


class WaveDisturbance:
    """Seeded first-order random roll and yaw moments, advanced once per integration step."""

    __slots__ = ("_rng", "_aK", "_aN", "_bK", "_bN", "tau_K", "tau_N", "enabled")

    def __init__(self, cfg: WaveConfig, step_s: float, seed: int, enabled: bool) -> None:
        self.enabled = enabled
        self._rng = np.random.default_rng(seed)
        self._aK = math.exp(-step_s / cfg.roll_tc_s)
        self._aN = math.exp(-step_s / cfg.yaw_tc_s)
        self._bK = cfg.roll_std * math.sqrt(1.0 - self._aK * self._aK)
        self._bN = cfg.yaw_std * math.sqrt(1.0 - self._aN * self._aN)
        # Start in the stationary distribution so there is no warm-up transient.
        if enabled:
            e = self._rng.standard_normal(2)
            self.tau_K = cfg.roll_std * float(e[0])
            self.tau_N = cfg.yaw_std * float(e[1])
        else:
            self.tau_K = 0.0
            self.tau_N = 0.0

    def advance(self) -> None:
        if self.enabled:
            e = self._rng.standard_normal(2)
            self.tau_K = self._aK * self.tau_K + self._bK * float(e[0])
            self.tau_N = self._aN * self.tau_N + self._bN * float(e[1])

    def copy(self) -> WaveDisturbance:
        """Independent copy continuing the same random sequence (for forks)."""
        c = WaveDisturbance.__new__(WaveDisturbance)
        c.enabled = self.enabled
        c._aK, c._aN, c._bK, c._bN = self._aK, self._aN, self._bK, self._bN
        c.tau_K, c.tau_N = self.tau_K, self.tau_N
        if self.enabled:
            c._rng = np.random.Generator(type(self._rng.bit_generator)())
            c._rng.bit_generator.state = self._rng.bit_generator.state
        else:
            c._rng = self._rng  # never drawn from
        return c


def relative_wind(wind_speed_mps: float, wind_from_rad: float, vn_mps: float, ve_mps: float,
                  psi_rad: float) -> tuple[float, float]:
    """Apparent wind (speed m/s, angle from the bow rad in [-pi, pi), + starboard) for a true
    wind blowing *from* ``wind_from_rad`` and a ship moving over ground at (vn, ve)."""
    # air velocity relative to the ship, NED (wind blows toward from+pi)
    wn = -wind_speed_mps * math.cos(wind_from_rad) - vn_mps
    we = -wind_speed_mps * math.sin(wind_from_rad) - ve_mps
    speed = math.hypot(wn, we)
    if speed == 0.0:
        return 0.0, 0.0
    # direction the apparent wind comes from, relative to the bow
    from_rad = math.atan2(-we, -wn)
    ang = (from_rad - psi_rad + math.pi) % (2.0 * math.pi) - math.pi
    return speed, ang
