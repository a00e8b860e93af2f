"""The companion's one configuration object (a dataclass tree), loaded from TOML and the CLI.

Each core module owns the dataclass of its own settings; this module composes them, so a
setting is defined once, next to the code that uses it. ``companion config --example`` prints
a commented TOML file with every default.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from companion.app.configload import ConfigError, from_dict
from companion.core.scale import ShipScale
from companion.display.config import DisplayConfig
from companion.filter.current import CurrentConfig
from companion.filter.observer import ObserverConfig
from companion.filter.prefilter import PreFilterConfig
from companion.ident.identify import IdentConfig
from companion.inputs.mavlink import MavlinkConfig
from companion.inputs.nmea import NmeaConfig
from companion.predict.corridor import CorridorConfig
from companion.predict.predictor import PredictConfig


@dataclass
class ShipConfig:
    """The vessel. Defaults: Fossen's containership (L = 175 m, U0 = 7 m/s)."""

    name: str = "containership"
    length_m: float = 175.0        # prime-I normalisation length L (docs/design.md sec. 3)
    beam_m: float = 0.0            # the display's ship outline; 0: L / 6.9 (the containership's ratio)
    u0_mps: float = 7.0            # service speed U0
    # 2 for twin-rudder ships (eq. 2.1 superposition); 0 for a rudderless boat steered by the
    # differential thrust of its shafts (skid steer, docs/design.md sec. 2): shafts >= 2
    rudders: int = 1
    shafts: int = 1
    # Sway through the water: unset = detected, from a transverse water-speed log (VBW) while
    # one is valid, else from the observer on GPS and the model (every MAVLink-only boat);
    # false = never use a log's transverse speed (a log known to be bad athwartships).
    doppler_log: bool | None = None

    def __post_init__(self) -> None:
        if self.length_m <= 0 or self.u0_mps <= 0:
            raise ValueError("ship.length_m and ship.u0_mps must be positive (e.g. length_m = 175.0)")
        if not 0 <= self.beam_m < self.length_m:
            raise ValueError("ship.beam_m must be 0 (L / 6.9) or positive and below length_m (e.g. beam_m = 25.4)")
        if self.rudders not in (0, 1, 2) or self.shafts not in (1, 2, 3, 4):
            raise ValueError("ship.rudders must be 0, 1 or 2 and ship.shafts 1..4 (a rudderless skid-steer boat: "
                             "rudders = 0, shafts = 2)")
        if self.rudders == 0 and self.shafts < 2:
            raise ValueError("ship.rudders = 0 (no rudder) steers by the differential thrust of two shafts: "
                             "set shafts = 2, or rudders = 1 for a boat with a rudder")


@dataclass
class LinksConfig:
    """Where data comes from and where advisory output goes (pymavlink URL syntax)."""

    nmea: list[str] = field(default_factory=lambda: ["udpin:0.0.0.0:10110"])
    mavlink: str = "tcp:127.0.0.1:5762"    # ArduPilot SITL SERIAL1; "" for none
    out: list[str] = field(default_factory=list)   # extra MAVLink outputs, e.g. udpout:127.0.0.1:14550
    sysid: int = 0                 # 0: take the vehicle's sysid from its HEARTBEAT (1 until seen)
    request_rates: bool = True     # ask the autopilot for telemetry rates (SET_MESSAGE_INTERVAL)
    request_rate_hz: float = 10.0
    # "receive": inputs are timed when they arrive (a ship's live feed). "source": the sender's
    # clock (NMEA TAG-block c: times, MAVLink time_boot_ms via SYSTEM_TIME), for a simulator
    # running faster than real time or a multiplexer that stamps its lines.
    clock: str = "receive"
    # MAVLink 2 signing (ArduPilot can require it): a file with the key as 64 hex digits or a
    # passphrase (MAVProxy "signing setup"); "" for none. Unsigned input is then refused
    # unless signing_allow_unsigned.
    signing_key_file: str = ""
    signing_allow_unsigned: bool = False
    # Sender times are validated (companion.engine.clock): a step back by more than
    # clock_tolerance_s, or a sender time more than clock_max_offset_s from the receive clock,
    # is dropped, or when the next reading confirms it, re-based (0 = no offset check).
    clock_tolerance_s: float = 2.0
    clock_max_offset_s: float = 3.2e8      # about ten years

    def __post_init__(self) -> None:
        if self.clock not in ("receive", "source"):
            raise ValueError(f"links.clock must be \"receive\" or \"source\", got {self.clock!r}")


@dataclass
class OutputsConfig:
    tlog: str = ""                 # companion tlog (in + out + NMEA lines): "" for none
    nmea_capture: str = ""         # raw NMEA capture with receive times ("" for none)
    predictions: str = ""          # JSON Lines predictions file
    params_csv: str = ""
    states_csv: str = ""
    nmea_out: list[str] = field(default_factory=list)   # NMEA for chart plotters (own ship + WPL)
    model_file: str = ""           # identified model for warm start ("" = default per ship name)
    # predictions published (and the model snapshot the predictor and observer use taken) at
    # this rate; None: 25 per L/U0 (1 Hz for the containership), within PREDICT_RATE_HZ_DERIVED
    predict_rate_hz: float | None = None
    params_every_s: float = 1.0
    status_every_s: float = 1.0    # the live status line and input rates (run)

    def __post_init__(self) -> None:
        if not 0.1 <= self.status_every_s <= 3600.0:
            raise ValueError(f"outputs.status_every_s must be 0.1..3600 s, got {self.status_every_s!r}")

    def resolved(self, scale: ShipScale | None = None) -> OutputsConfig:
        """A copy with the publication rate derived from the ship (docs/design.md sec. 3b):
        one prediction per 0.04 L/U0, so the skill, corridor and trust figures counted per
        publication keep their memory in L/U0 on every ship."""
        if self.predict_rate_hz is not None:
            return self
        lo, hi = PREDICT_RATE_HZ_DERIVED
        rate = (scale or ShipScale()).to_si(_PREDICTIONS_PER_LU, 0, 1)
        return dataclasses.replace(self, predict_rate_hz=min(max(rate, lo), hi))


_PREDICTIONS_PER_LU = 25.0                # 1 Hz at L/U0 = 25 s
PREDICT_RATE_HZ_DERIVED = (0.2, 25.0)     # live MAVLink output stays within this


@dataclass
class Config:
    """The whole companion configuration: one section per concern (see config --example)."""

    ship: ShipConfig = field(default_factory=ShipConfig)
    links: LinksConfig = field(default_factory=LinksConfig)
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    nmea_in: NmeaConfig = field(default_factory=NmeaConfig)
    mavlink_in: MavlinkConfig = field(default_factory=MavlinkConfig)
    # Live inputs from several links arrive out of step by tens of ms: hold the estimator
    # grid 0.2 s behind the newest input so none of them arrives "late".
    prefilter: PreFilterConfig = field(default_factory=lambda: PreFilterConfig(hold_back_s=0.2))
    identify: IdentConfig = field(default_factory=IdentConfig)
    current: CurrentConfig = field(default_factory=CurrentConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    predict: PredictConfig = field(default_factory=PredictConfig)
    corridor: CorridorConfig = field(default_factory=CorridorConfig)
    display: DisplayConfig = field(default_factory=DisplayConfig)

    def __post_init__(self) -> None:
        if self.ship.rudders == 0 and self.mavlink_in.servo.steering == "rudder":
            raise ValueError('ship.rudders = 0 (no rudder) but mavlink_in.servo.steering = "rudder": '
                             'set steering = "skid" (or "auto": detected from the servo functions)')
        if self.ship.rudders == 0 and not self.prefilter.diff_thrust_steering:
            raise ValueError("ship.rudders = 0 (no rudder) steers by differential thrust: "
                             "set prefilter.diff_thrust_steering = true")


def vessel_identity(cfg: Config, sysid: int | None = None) -> str:
    """What a learned model belongs to, for its default file name: the ship's name, the
    MAVLink system id when known (``links.sysid`` / ``mavlink_in.vehicle_sysid``) and a hash
    of the settings that define the model's inputs and units ([ship], the servo map, the
    model structure). A motorboat session with another [ship] or sysid never overwrites the
    containership's model. E.g. ``containership-sys1-3f2a9c01``."""
    name = "".join(c if c.isalnum() or c in "-_" else "_" for c in cfg.ship.name) or "ship"
    defining = {"ship": dataclasses.asdict(cfg.ship), "servo": dataclasses.asdict(cfg.mavlink_in.servo),
                "model": cfg.identify.model}
    digest = hashlib.sha256(json.dumps(defining, sort_keys=True).encode()).hexdigest()[:8]
    return f"{name}-sys{sysid}-{digest}" if sysid else f"{name}-{digest}"


def load_config(path: str | Path | None) -> Config:
    """Defaults, overlaid by the TOML file at ``path`` (if given)."""
    if not path:
        return Config()
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {p} not found; create one with: companion config --example > {p}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {p} is not valid TOML ({e}); "
                          "compare with: companion config --example") from None
    return from_dict(Config, data)


# -- validation -------------------------------------------------------------------------------
# Every number must be finite; these ranges (inclusive) are what the code can use. Keys not
# listed only have to be finite and >= 0 unless they are in SIGNED (a latitude may be < 0).
POSITIVE = object()   # > 0, no upper bound
RANGES: dict[str, tuple[float, float] | object] = {
    "ship.length_m": (1.0, 500.0), "ship.u0_mps": (0.1, 30.0),
    "links.sysid": (0, 255), "links.request_rate_hz": (0.1, 100.0),
    "links.clock_tolerance_s": (0.0, 60.0),
    "outputs.predict_rate_hz": (0.0, 50.0), "outputs.params_every_s": (0.0, 3600.0),
    "outputs.status_every_s": (0.1, 3600.0),
    "nmea_in.max_line_chars": (82, 4096), "nmea_in.rsa_scale": POSITIVE,
    "nmea_in.engine_to_shaft_ratio": POSITIVE, "mavlink_in.esc_rpm_divisor": POSITIVE,
    "prefilter.rate_hz": (0.5, 100.0), "prefilter.hold_back_s": (0.0, 10.0),
    "prefilter.steps_per_reading": (0.0, 1000.0), "prefilter.rate_learn_s": (0.1, 30.0),
    "prefilter.gate_prob": (0.5, 1.0 - 1e-12), "prefilter.clock_jump_s": (1.0, 3600.0),
    "prefilter.gate_reset_s": (0.0, 3600.0), "prefilter.reinit_after_s": (0.1, 3600.0),
    "prefilter.origin_lat_deg": (-90.0, 90.0), "prefilter.origin_lon_deg": (-180.0, 180.0),
    "identify.lam": (0.5, 1.0), "identify.surge_lam": (0.5, 1.0), "identify.p0": POSITIVE,
    "identify.nc": (0, 50), "identify.surge_nc": (0, 50), "identify.check_every": (1, 100000),
    "predict.horizon_s": (1.0, 3600.0),
    "predict.track_every_s": (0.01, 3600.0),
    "observer.valid_std_mps": POSITIVE, "observer.init_std_mps": POSITIVE,
    "current.window": (1, 10000),
}
SIGNED = {"nmea_in.variation_deg", "prefilter.origin_lat_deg", "prefilter.origin_lon_deg"}
# noise figures must be > 0 (a zero variance makes a Kalman gain singular)
POSITIVE_SUFFIXES = ("_std_rad", "_std_radps", "_std_mps", "_std_m", "_psd", "_radps", "_divisor")
MAX_PREDICTION_STEPS = 100_000   # horizon / step: a track this long is ~100 MB of Python floats


def _limit_text(rng) -> str:
    return "> 0" if rng is POSITIVE else f"{rng[0]:g} .. {rng[1]:g}"


def _check_number(key: str, v, errors: list[str]) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return
    rng = RANGES.get(key)
    if not math.isfinite(v):
        errors.append(f"{key} = {v!r}: must be a finite number"
                      + (f" in {_limit_text(rng)}" if rng is not None else ""))
        return
    name = key.rsplit(".", 1)[-1]
    if rng is None and name.endswith(POSITIVE_SUFFIXES):
        rng = POSITIVE
    if rng is POSITIVE:
        if v <= 0:
            errors.append(f"{key} = {v!r}: must be > 0")
    elif rng is not None:
        if not rng[0] <= v <= rng[1]:
            errors.append(f"{key} = {v!r}: allowed {_limit_text(rng)}")
    elif v < 0 and key not in SIGNED:
        errors.append(f"{key} = {v!r}: must be >= 0")


def _walk(obj, where: str, errors: list[str]) -> None:
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        key = f"{where}.{f.name}" if where else f.name
        if dataclasses.is_dataclass(v):
            _walk(v, key, errors)
        elif isinstance(v, dict):
            for k, x in v.items():
                _check_number(f"{key}.{k}", x, errors)
                if isinstance(x, (int, float)) and not isinstance(x, bool) and x <= 0 and math.isfinite(x):
                    errors.append(f"{key}.{k} = {x!r}: must be > 0")
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                _check_number(f"{key}[{i}]", x, errors)
        else:
            _check_number(key, v, errors)


def check_config(cfg: Config) -> Config:
    """Validate ``cfg`` as ``run`` will use it (``config --check`` and every command call
    this one function): every number finite and in range, sizes that fit in memory, then the
    pipeline built once from it. Raises ConfigError, one line per problem."""
    errors: list[str] = []
    _walk(cfg, "", errors)
    p = cfg.predict
    if cfg.ship.length_m > 0 and cfg.ship.u0_mps > 0:   # the horizon and step as run uses them
        p = dataclasses.replace(p, length_m=cfg.ship.length_m, u0_mps=cfg.ship.u0_mps).resolved()
    for step_key in ("track_every_s",):
        step = getattr(p, step_key)
        n_steps = p.horizon_s / step if step > 0 and math.isfinite(step) else 0.0
        if math.isfinite(p.horizon_s) and n_steps > MAX_PREDICTION_STEPS:
            errors.append(f"predict.horizon_s / predict.{step_key} = {p.horizon_s:g} / {step:g}: more than "
                          f"{MAX_PREDICTION_STEPS} steps per prediction; lengthen the step or shorten the horizon")
    if errors:
        raise ConfigError("\n".join(errors))
    try:
        from companion.engine.pipeline import Pipeline
        Pipeline(cfg)
    except ConfigError:
        raise
    except Exception as e:  # noqa: BLE001 - whatever the modules refuse, said as one line
        raise ConfigError(f"the configuration cannot be used: {type(e).__name__}: {e}") from None
    return cfg


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def example_toml() -> str:
    """A TOML file holding every setting at its default, each section with its docstring.
    Settings derived from ``[ship]`` (docs/design.md sec. 3b) are shown commented out, with
    the value they take for the default ship; nested tables (``[mavlink_in.servo]``) follow
    their section."""
    cfg = Config()
    scale = ShipScale(cfg.ship.length_m, cfg.ship.u0_mps)
    out = ["# companion configuration. Every value shown is the default; delete what you don't change.",
           "# Lines commented out with '(from [ship])' are derived from [ship] length_m and u0_mps",
           "# (docs/design.md sec. 3b); a value set here overrides the rule.",
           "# Load with: companion run --config THIS_FILE.toml", ""]

    def section(name: str, sec) -> None:
        doc = (type(sec).__doc__ or "").strip().splitlines()
        out.append(f"[{name}]")
        if doc and not doc[0].startswith(type(sec).__name__ + "("):
            out.append(f"# {doc[0]}")
        derived = sec.resolved(scale) if hasattr(sec, "resolved") else sec
        nested = []
        for sf in dataclasses.fields(sec):
            v = getattr(sec, sf.name)
            if dataclasses.is_dataclass(v):
                nested.append((f"{name}.{sf.name}", v))
                continue
            if v is None:
                d = getattr(derived, sf.name)
                if d is not None:
                    shown = f"{d:.6g}" if isinstance(d, float) else _toml_value(d)
                    out.append(f"# {sf.name} = {shown}   # (from [ship])")
                continue
            try:
                out.append(f"{sf.name} = {_toml_value(v)}")
            except TypeError:
                continue
        out.append("")
        for sub_name, sub in nested:
            section(sub_name, sub)

    for f in dataclasses.fields(cfg):
        section(f.name, getattr(cfg, f.name))
    return "\n".join(out)
