"""Simulated ship sensors: per-sensor rate, white noise, bias, quantisation and dropouts.

Defaults follow the USCGC Healy instrumentation (thesis app. E, table E.1): gyro heading
resolution 0.1 deg, MMS roll 0.01 deg, rudder 0.1 deg, Doppler log 0.01 kn; rates heading
10 Hz, roll 10 Hz, rudder 5 Hz, RPM 1 Hz, GPS 2 Hz (1-5), log 1 Hz (1-2). The noise standard
deviation defaults to one resolution step (a sensor is rarely better than its last digit).
Rudder and roll bias options are in degrees (thesis sec. V.E.2 used +1.5 and -2).

Values are what the instrument reports, in its own units: heading 0-360 deg as a gyro gives
it, rate of turn in deg/min (rate-of-turn indicator), roll deg (+ stbd down), rudder deg
(+ stbd), shaft rev/min, speeds in knots. Sans-I/O: feed ``SensorSuite.sample`` truth samples
in time order, it returns the readings that fell due.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from companion.core.units import KNOT_MPS
from companion.formats.truth import TruthSample

SENSOR_NAMES = ("heading", "rot", "roll", "rudder", "rpm", "gps", "log", "current", "order")


@dataclass(frozen=True, slots=True)
class SensorReading:
    """One instrument output: time (sim clock, s), sensor name, named values (sensor units).
    ``valid`` False = the instrument flags its output invalid (status V)."""

    t_s: float
    sensor: str
    values: Mapping[str, float]
    valid: bool = True


@dataclass(frozen=True, slots=True)
class SensorSpec:
    """One sensor's error model. ``noise_std`` and ``quantum`` are in the sensor's units
    (for GPS: ``noise_std`` in metres of position, ``quantum`` unused: NMEA formatting
    quantises lat/lon; ``vel_noise_std`` its velocity's, m/s per axis, None: a tenth of the
    position noise per second, GNSS Doppler being much better). ``dropout_prob`` = chance a
    due sample is not sent at all."""

    rate_hz: float
    noise_std: float = 0.0
    bias: float = 0.0
    quantum: float = 0.0
    dropout_prob: float = 0.0
    vel_noise_std: float | None = None

    @property
    def velocity_noise_std(self) -> float:
        return 0.1 * self.noise_std if self.vel_noise_std is None else self.vel_noise_std


def _default_specs() -> dict[str, SensorSpec]:
    return {
        "heading": SensorSpec(10.0, 0.1, 0.0, 0.1),      # gyro, deg
        "rot": SensorSpec(10.0, 0.5, 0.0, 0.1),          # deg/min
        "roll": SensorSpec(10.0, 0.01, 0.0, 0.01),       # deg
        "rudder": SensorSpec(5.0, 0.1, 0.0, 0.1),        # deg
        "rpm": SensorSpec(1.0, 0.1, 0.0, 0.1),           # rev/min
        "gps": SensorSpec(2.0, 0.5, 0.0, 0.0),           # m (position), DGPS-like
        "log": SensorSpec(1.0, 0.01, 0.0, 0.01),         # kn (Doppler log)
        "current": SensorSpec(1.0, 0.0, 0.0, 0.01),      # kn (VDR drift; set to 0.1 deg)
        "order": SensorSpec(1.0, 0.0, 0.0, 0.1),         # rudder order deg (ROR), exact
    }


# --no-sensor names: what a bridge may lack, and the sensors each takes away
OMITTABLE = {"roll": ("roll",), "doppler": ("log", "current"), "log": ("log", "current"),
             "rpm": ("rpm",), "rudder": ("rudder",), "rot": ("rot",), "order": ("order",),
             "gps": ("gps",), "heading": ("heading",)}


def _small_craft_specs() -> dict[str, SensorSpec]:
    """An ArduPilot boat's instruments (rudder-less small craft, e.g. the Otter): a noisy
    magnetic compass (1 deg), MEMS gyro and AHRS roll, ESC shaft speeds, a 1 Hz GNSS; no
    speed log, no rudder sensor, no rudder order (sensor properties: absolute figures)."""
    return {
        "heading": SensorSpec(10.0, 1.0, 0.0, 0.1),      # compass, deg
        "rot": SensorSpec(10.0, 3.0, 0.0, 0.1),          # gyro, deg/min (0.05 deg/s)
        "roll": SensorSpec(10.0, 0.1, 0.0, 0.01),        # AHRS, deg
        "rpm": SensorSpec(5.0, 1.0, 0.0, 1.0),           # ESC telemetry, rev/min
        "gps": SensorSpec(1.0, 0.5, 0.0, 0.0),           # m, 1 Hz GNSS
    }


@dataclass(frozen=True)
class SensorConfig:
    """All sensors' settings. ``noise`` False turns white noise off everywhere (biases,
    quantisation and dropouts stay). GPS SOG/COG are quantised to 0.01 kn / 0.1 deg."""

    specs: Mapping[str, SensorSpec] = field(default_factory=_default_specs)
    seed: int = 0
    noise: bool = True
    rudder_bias_deg: float = 0.0
    roll_bias_deg: float = 0.0

    @classmethod
    def for_ship(cls, spec, **kw) -> SensorConfig:
        """The default instruments of a ship (sim_bridge.ships.registry.ShipSpec): a ship's
        bridge (Healy set, without rudder sensors when it has no rudder) or, for a rudder-less
        small craft, an ArduPilot boat's."""
        if spec.rudders == 0:
            return cls(specs=_small_craft_specs(), **kw)
        return cls(**kw)

    def without(self, *names: str) -> SensorConfig:
        """This suite less the named sensors (``OMITTABLE`` names, e.g. "doppler")."""
        drop: set[str] = set()
        for n in names:
            if n not in OMITTABLE:
                raise ValueError(f"unknown sensor {n!r}; leave out any of: {', '.join(OMITTABLE)}")
            drop.update(OMITTABLE[n])
        return replace(self, specs={k: v for k, v in self.specs.items() if k not in drop})

    def froude_scaled(self, s: float) -> SensorConfig:
        """The same instruments as a Froude model at length ratio ``s`` would need for the
        same nondimensional quality: rates / sqrt(s); position noise x s; speed noise and
        steps x sqrt(s) (the GPS velocity's too: scaled with its position noise it was 7x
        better than Froude at 1:50); rate-of-turn and shaft-speed noise and steps / sqrt(s);
        angles unchanged. (NMEA field formats still limit the resolution: SOG 0.01 kn, lat/lon
        1e-5 minute.)"""
        q = math.sqrt(s)
        scale = {"rot": 1.0 / q, "rpm": 1.0 / q, "gps": s, "log": q, "current": q}
        specs = {}
        for name, sp in self.specs.items():
            f = scale.get(name, 1.0)
            specs[name] = replace(sp, rate_hz=sp.rate_hz / q, noise_std=sp.noise_std * f,
                                  quantum=sp.quantum * f,
                                  vel_noise_std=sp.velocity_noise_std * q if name == "gps" else sp.vel_noise_std)
        return replace(self, specs=specs)

    def with_spec(self, name: str, **changes) -> SensorConfig:
        if name not in self.specs:
            raise ValueError(f"sensor {name!r} is not fitted in this suite (left out, or the ship has none)")
        specs = dict(self.specs)
        specs[name] = replace(specs[name], **changes)
        return replace(self, specs=specs)


def quantise(x: float, q: float) -> float:
    """Round to the nearest multiple of ``q`` (no-op for q <= 0)."""
    if q <= 0.0:
        return x
    return round(x / q) * q


class _Channel:
    """Due-time bookkeeping and error model of one sensor."""

    def __init__(self, spec: SensorSpec, rng: np.random.Generator, noise: bool) -> None:
        self.spec = spec
        self.rng = rng
        self.noise = noise
        self._next_k = 0  # index of the next sample time k / rate

    def due(self, t_s: float) -> bool:
        if self.spec.rate_hz <= 0.0:
            return False
        # integer tick count so 10 Hz stays 10 Hz over hours (no float drift)
        if t_s + 1e-9 < self._next_k / self.spec.rate_hz:
            return False
        self._next_k = math.floor(t_s * self.spec.rate_hz + 1e-9) + 1
        return True

    def dropped(self) -> bool:
        # draw always (when enabled) so dropouts do not shift the noise sequence
        return self.spec.dropout_prob > 0.0 and float(self.rng.random()) < self.spec.dropout_prob

    def err(self, scale: float = 1.0) -> float:
        return self.normal(self.spec.noise_std * scale)

    def normal(self, std: float) -> float:
        """A noise draw of ``std`` (0 without noise: noise off, or none in the spec)."""
        if not self.noise or self.spec.noise_std <= 0.0:
            return 0.0
        return float(self.rng.normal(0.0, std))

    def measure(self, x: float, extra_bias: float = 0.0) -> float:
        return quantise(x + self.spec.bias + extra_bias + self.err(), self.spec.quantum)


class SensorSuite:
    """Turns truth samples into instrument readings (sans-I/O, deterministic per seed)."""

    def __init__(self, config: SensorConfig | None = None) -> None:
        self.config = config or SensorConfig()
        ss = np.random.SeedSequence(self.config.seed)
        # one independent stream per sensor: changing one sensor leaves the others' noise alone
        rngs = [np.random.default_rng(s) for s in ss.spawn(len(SENSOR_NAMES))]
        self._ch = {name: _Channel(self.config.specs[name], rng, self.config.noise)
                    for name, rng in zip(SENSOR_NAMES, rngs) if name in self.config.specs}
        self.dropped = {name: 0 for name in self._ch}

    def sample(self, s: TruthSample) -> list[SensorReading]:
        """Readings due at ``s.t_s`` (in ``SENSOR_NAMES`` order)."""
        out: list[SensorReading] = []
        for name, ch in self._ch.items():
            if not ch.due(s.t_s):
                continue
            if ch.dropped():
                self.dropped[name] += 1
                continue
            out.append(SensorReading(s.t_s, name, MappingProxyType(getattr(self, "_" + name)(s, ch))))
        return out

    # --- per-sensor measurement models -------------------------------------------------
    @staticmethod
    def _heading(s: TruthSample, ch: _Channel) -> dict[str, float]:
        # wrap after quantising so 359.96 reads 0.0, never 360.0
        return {"heading_deg": ch.measure(math.degrees(s.psi_rad) % 360.0) % 360.0}

    @staticmethod
    def _rot(s: TruthSample, ch: _Channel) -> dict[str, float]:
        return {"rot_deg_per_min": ch.measure(math.degrees(s.r_radps) * 60.0)}

    def _roll(self, s: TruthSample, ch: _Channel) -> dict[str, float]:
        return {"roll_deg": ch.measure(math.degrees(s.phi_rad), self.config.roll_bias_deg)}

    def _rudder(self, s: TruthSample, ch: _Channel) -> dict[str, float]:
        b = self.config.rudder_bias_deg
        v = {"rudder1_deg": ch.measure(math.degrees(s.delta_rad), b)}
        if not math.isnan(s.delta2_rad):
            v["rudder2_deg"] = ch.measure(math.degrees(s.delta2_rad), b)
        return v

    @staticmethod
    def _rpm(s: TruthSample, ch: _Channel) -> dict[str, float]:
        v = {"shaft1_rpm": ch.measure(s.n_rpm)}
        if not math.isnan(s.n2_rpm):
            v["shaft2_rpm"] = ch.measure(s.n2_rpm)
        return v

    @staticmethod
    def _gps(s: TruthSample, ch: _Channel) -> dict[str, float]:
        from companion.core.geo import radii_m
        m, n = radii_m(s.lat_deg)
        dn, de = ch.err(), ch.err()
        lat = s.lat_deg + math.degrees(dn / m)
        lon = s.lon_deg + math.degrees(de / (n * math.cos(math.radians(s.lat_deg))))
        sd = ch.spec.velocity_noise_std
        vn, ve = s.vn_mps + ch.normal(sd), s.ve_mps + ch.normal(sd)
        sog_kn = quantise(math.hypot(vn, ve) / KNOT_MPS, 0.01)
        cog = quantise(math.degrees(math.atan2(ve, vn)) % 360.0, 0.1) % 360.0
        return {"lat_deg": lat, "lon_deg": lon, "sog_kn": sog_kn, "cog_deg": cog,
                "vn_mps": vn, "ve_mps": ve}

    @staticmethod
    def _log(s: TruthSample, ch: _Channel) -> dict[str, float]:
        c, sn = math.cos(s.psi_rad), math.sin(s.psi_rad)
        ug = s.vn_mps * c + s.ve_mps * sn     # ground velocity in body axes (bottom track)
        vg = -s.vn_mps * sn + s.ve_mps * c
        return {"water_long_kn": ch.measure(s.u_mps / KNOT_MPS),
                "water_trans_kn": ch.measure(s.v_mps / KNOT_MPS),
                "ground_long_kn": ch.measure(ug / KNOT_MPS),
                "ground_trans_kn": ch.measure(vg / KNOT_MPS)}

    @staticmethod
    def _current(s: TruthSample, ch: _Channel) -> dict[str, float]:
        drift = math.hypot(s.current_n_mps, s.current_e_mps) / KNOT_MPS
        set_deg = math.degrees(math.atan2(s.current_e_mps, s.current_n_mps)) % 360.0
        return {"set_deg": quantise(set_deg, 0.1) % 360.0, "drift_kn": ch.measure(drift)}

    @staticmethod
    def _order(s: TruthSample, ch: _Channel) -> dict[str, float]:
        return {"rudder_order_deg": ch.measure(math.degrees(s.delta_c_rad))}
