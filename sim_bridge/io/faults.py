"""Fault injection between the sensors and the outputs (seeded, deterministic).

- drop a sensor for a period (no readings from it in [start, end));
- corrupt a share of the NMEA sentences: bad checksum, truncation or garbage bytes;
- GPS position jumps (an offset in metres north/east during [start, end));
- a stuck rudder sensor (it keeps reporting the value it had when it stuck).

Sans-I/O: ``Faults.apply(reading)`` and ``Faults.corrupt(sentence)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np

from companion.core.geo import radii_m
from sim_bridge.io.sensors import SENSOR_NAMES, SensorReading


@dataclass(frozen=True)
class SensorDrop:
    sensor: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class GpsJump:
    start_s: float
    end_s: float
    north_m: float
    east_m: float


@dataclass(frozen=True)
class FaultConfig:
    drops: tuple[SensorDrop, ...] = ()
    corrupt_pct: float = 0.0           # percent of NMEA sentences corrupted
    gps_jumps: tuple[GpsJump, ...] = ()
    stuck_rudder_start_s: float = math.inf
    stuck_rudder_end_s: float = math.inf
    seed: int = 1

    @property
    def active(self) -> bool:
        return bool(self.drops or self.corrupt_pct > 0 or self.gps_jumps
                    or math.isfinite(self.stuck_rudder_start_s))


def parse_drop(text: str) -> SensorDrop:
    """``SENSOR:START_S:END_S`` -> SensorDrop (ValueError with a usable message)."""
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in SENSOR_NAMES:
        raise ValueError(f"bad --fault-drop {text!r}: type SENSOR:START_S:END_S with SENSOR one of "
                         f"{', '.join(SENSOR_NAMES)}, e.g. gps:60:90")
    try:
        return SensorDrop(parts[0], float(parts[1]), float(parts[2]))
    except ValueError:
        raise ValueError(f"bad --fault-drop {text!r}: START_S and END_S must be numbers, e.g. gps:60:90") from None


def parse_gps_jump(text: str) -> GpsJump:
    """``START_S:END_S:NORTH_M:EAST_M`` -> GpsJump."""
    try:
        a, b, n, e = (float(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"bad --fault-gps-jump {text!r}: type START_S:END_S:NORTH_M:EAST_M, "
                         "e.g. 100:110:50:0") from None
    return GpsJump(a, b, n, e)


class Faults:
    """Applies a FaultConfig; counts what it did in ``counts``."""

    def __init__(self, config: FaultConfig | None = None) -> None:
        self.config = config or FaultConfig()
        self._rng = np.random.default_rng(self.config.seed)
        self._stuck: dict[str, float] | None = None
        self.counts = {"dropped": 0, "corrupted": 0, "gps_jumped": 0, "rudder_stuck": 0}

    def apply(self, r: SensorReading) -> SensorReading | None:
        c = self.config
        for d in c.drops:
            if d.sensor == r.sensor and d.start_s <= r.t_s < d.end_s:
                self.counts["dropped"] += 1
                return None
        if r.sensor == "gps":
            for j in c.gps_jumps:
                if j.start_s <= r.t_s < j.end_s:
                    v = dict(r.values)
                    m, n = radii_m(v["lat_deg"])
                    v["lat_deg"] += math.degrees(j.north_m / m)
                    v["lon_deg"] += math.degrees(j.east_m / (n * math.cos(math.radians(v["lat_deg"]))))
                    self.counts["gps_jumped"] += 1
                    return replace(r, values=MappingProxyType(v))
        if r.sensor == "rudder" and c.stuck_rudder_start_s <= r.t_s < c.stuck_rudder_end_s:
            if self._stuck is None:
                self._stuck = dict(r.values)
            self.counts["rudder_stuck"] += 1
            return replace(r, values=MappingProxyType(dict(self._stuck)))
        return r

    def corrupt(self, s: str) -> str:
        """Maybe corrupt one sentence (``corrupt_pct`` percent of them)."""
        if self.config.corrupt_pct <= 0.0:
            return s
        if float(self._rng.random()) * 100.0 >= self.config.corrupt_pct:
            return s
        self.counts["corrupted"] += 1
        kind = int(self._rng.integers(3))
        if kind == 0:  # bad checksum: flip the last hex digit
            last = s[-1]
            return s[:-1] + ("0" if last != "0" else "1")
        if kind == 1:  # truncation (a cut line, as after a serial overrun)
            return s[: int(self._rng.integers(1, max(2, len(s) - 1)))]
        # garbage bytes spliced in (line noise); printable so the log stays text
        pos = int(self._rng.integers(1, len(s)))
        junk = "".join(chr(int(x)) for x in self._rng.integers(33, 127, size=int(self._rng.integers(1, 6))))
        return s[:pos] + junk + s[pos:]
