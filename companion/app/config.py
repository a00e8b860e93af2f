"""The companion's one configuration object (a dataclass tree), loaded from TOML and the CLI.

Each core module owns the dataclass of its own settings; this module composes them, so a
setting is defined once, next to the code that uses it. ``companion config --example`` prints
a commented TOML file with every default.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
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
    rudders: int = 1               # 2 for twin-rudder ships (eq. 2.1 superposition)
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
        if self.rudders not in (1, 2) or self.shafts not in (1, 2, 3, 4):
            raise ValueError("ship.rudders must be 1 or 2 and ship.shafts 1..4")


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
    predict_rate_hz: float = 1.0
    params_every_s: float = 1.0
    status_every_s: float = 1.0    # the live status line and input rates (run)

    def __post_init__(self) -> None:
        if not 0.1 <= self.status_every_s <= 3600.0:
            raise ValueError(f"outputs.status_every_s must be 0.1..3600 s, got {self.status_every_s!r}")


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
