"""The bridge: simulator -> sensors -> faults -> NMEA 0183 / MAVLink -> links and logs.

``Bridge`` is the sans-I/O core: ``step()`` advances the simulator one step and returns the
bytes to send as ``Output(channel, data, t_s)`` with channel ``"nmea"`` (one sentence + CR LF
per output) or ``"mavlink"`` (one packet); ``feed_mavlink(data)`` takes bytes from a ground
station (RC_CHANNELS_OVERRIDE / MANUAL_CONTROL steer the ship, stream requests) and returns
the replies. ``run_bridge`` is the thin I/O loop around it (links, logs, pacing).

Times: the simulation clock t_s maps to UNIX time ``start_epoch + t_s`` in NMEA logs (TAG
block ``c:`` in ms by default, or Signal K ``<ms>;N;<sentence>``), tlogs, GGA/RMC UTC and
SYSTEM_TIME.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from typing import NamedTuple

from sim_bridge.io.faults import FaultConfig, Faults, parse_drop, parse_gps_jump
from sim_bridge.io.nmea_out import NmeaConfig, NmeaRenderer
from sim_bridge.io.rover_mavlink import HelmOrder, RoverConfig, RoverEmulator
from sim_bridge.io.sensors import SENSOR_NAMES, SensorConfig, SensorSuite

log = logging.getLogger(__name__)

DEFAULT_START_EPOCH = 1700000000.0  # 2023-11-14T22:13:20Z
NMEA_PORT = 10110
MAVLINK_UDP_DEFAULT = "127.0.0.1:14550"
MAVLINK_TCP_PORT = 5760


class Output(NamedTuple):
    channel: str   # "nmea" | "mavlink"
    data: bytes
    t_s: float     # simulation time


class Bridge:
    """One simulator, its instruments and its MAVLink face (sans-I/O)."""

    def __init__(self, sim, sensors: SensorSuite | None = None, nmea: NmeaRenderer | None = None,
                 rover: RoverEmulator | None = None, faults: Faults | None = None,
                 start_epoch_s: float = DEFAULT_START_EPOCH) -> None:
        self.sim = sim
        self.sensors = sensors
        self.nmea = nmea
        self.rover = rover
        self.faults = faults or Faults()
        self.start_epoch_s = start_epoch_s
        self._helm = HelmOrder()
        self.steps = 0

    @property
    def t_s(self) -> float:
        return self.sim.truth.t_s

    def unix_s(self, t_s: float) -> float:
        return self.start_epoch_s + t_s

    def _apply_helm(self) -> None:
        if self.rover is None:
            return
        h = self.rover.helm(self.t_s)
        if h == self._helm:
            return
        if h.empty:
            self.sim.clear_helm()
        else:
            self.sim.set_helm(delta_c_rad=h.delta_c_rad, n_c_rpm=h.n_c_rpm)
        self._helm = h

    def step(self) -> list[Output]:
        """Advance the simulator one step; return what the ship's devices send."""
        self._apply_helm()
        s = self.sim.step()
        self.steps += 1
        out: list[Output] = []
        if self.sensors is not None and self.nmea is not None:
            unix = self.unix_s(s.t_s)
            for r in self.sensors.sample(s):
                r2 = self.faults.apply(r)
                if r2 is None:
                    continue
                for line in self.nmea.render(r2, unix):
                    line = self.faults.corrupt(line)
                    out.append(Output("nmea", (line + "\r\n").encode("ascii", "replace"), s.t_s))
        if self.rover is not None:
            out += [Output("mavlink", p, s.t_s) for p in self.rover.step(s.t_s, s)]
        return out

    def feed_mavlink(self, data: bytes) -> list[Output]:
        """Bytes from a ground station -> replies (COMMAND_ACK); helm orders take effect on
        the next ``step``."""
        if self.rover is None or not data:
            return []
        t = self.t_s
        return [Output("mavlink", p, t) for p in self.rover.receive(data, t)]


def nmea_sentences(sim, duration_s: float, start_epoch_s: float = DEFAULT_START_EPOCH,
                   sensors: SensorSuite | None = None) -> list[tuple[float, str]]:
    """(simulation time s, sentence without CR LF) of the ship's NMEA instruments for
    ``duration_s``: the bridge offline, for tests and benches that feed the companion. The
    instruments default to the ship's own (``SensorConfig.for_ship``: a rudderless boat has
    no rudder sensor)."""
    sensors = sensors or SensorSuite(SensorConfig.for_ship(sim.ship))
    bridge = Bridge(sim, sensors, NmeaRenderer(), None, Faults(), start_epoch_s=start_epoch_s)
    out = []
    while bridge.t_s < duration_s:
        out += [(o.t_s, o.data.rstrip(b"\r\n").decode("ascii")) for o in bridge.step()]
    return out


# --- command line ----------------------------------------------------------------------

def add_bridge_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the bridge's output, pacing, sensor and fault options to ``parser``."""
    g = parser.add_argument_group("bridge outputs")
    g.add_argument("--nmea-out", action="append", default=[], metavar="URL",
                   help=f"NMEA 0183 out: udpout:HOST[:PORT] (default port {NMEA_PORT}), "
                        "tcpin:HOST:PORT, serial:/dev/ttyX:BAUD (repeatable)")
    g.add_argument("--nmea-log", metavar="PATH", help="write a timestamped NMEA log")
    g.add_argument("--nmea-log-format", choices=("tag", "signalk"), default="tag",
                   help="NMEA log line format: tag = NMEA 4 TAG block with c: UNIX ms (default), "
                        "signalk = '<ms>;N;<sentence>'")
    g.add_argument("--nmea-out-tags", action="store_true",
                   help="prefix live NMEA output with TAG blocks carrying the simulation time "
                        "(c: UNIX ms), as an IEC 61162-450 multiplexer does; lets a receiver run on "
                        "the sender's clock at any --speedup")
    g.add_argument("--start-epoch", type=float, default=DEFAULT_START_EPOCH, metavar="UNIX_S",
                   help=f"UNIX time of simulation t=0 in logs and GPS time (default {DEFAULT_START_EPOCH:.0f})")
    g.add_argument("--mavlink-out", action="append", default=[], metavar="URL",
                   help=f"MAVLink 2 out as an ArduPilot Rover boat: udpout:HOST[:PORT] (default "
                        f"{MAVLINK_UDP_DEFAULT}), tcpin:HOST[:PORT] (default port {MAVLINK_TCP_PORT}), "
                        "serial:/dev/ttyX:BAUD (repeatable)")
    g.add_argument("--tlog", metavar="PATH", help="write the MAVLink sent as a .tlog")
    g.add_argument("--mavlink-rate", type=float, default=1.0, metavar="HZ",
                   help="default rate of every MAVLink message before any request (default 1, as Rover)")
    g.add_argument("--steer-full-deg", type=float, metavar="DEG",
                   help="rudder angle at steering PWM 2000 (1000 = minus it; default: the ship's rudder "
                        "limit, so the companion's [mavlink_in.servo] rudder_max_deg must equal it)")
    g.add_argument("--rpm-full", type=float, metavar="RPM",
                   help="shaft speed at throttle PWM 2000 (default: the ship's maximum, 160 for the "
                        "containership)")
    p = parser.add_argument_group("pacing (default: --realtime with live outputs, --fast with logs only)")
    m = p.add_mutually_exclusive_group()
    m.add_argument("--realtime", action="store_true", help="pace to the wall clock")
    m.add_argument("--speedup", type=float, metavar="X", help="run X times faster than real time")
    m.add_argument("--fast", action="store_true", help="as fast as possible")
    s = parser.add_argument_group("sensors (defaults after USCGC Healy, thesis app. E; an ArduPilot "
                                  "boat's for rudder-less craft)")
    s.add_argument("--no-sensor", action="append", default=[], metavar="NAME[,NAME]",
                   help="leave sensors out (repeatable): roll, doppler (VBW/VHW/VDR), rpm, rudder (RSA), "
                        "rot, order (ROR), gps, heading; e.g. --no-sensor roll,doppler. "
                        "'--no-sensor rudder' keeps the ROR order: a rudder-order-only bridge")
    s.add_argument("--no-noise", action="store_true", help="no white noise (bias, quantisation stay)")
    s.add_argument("--froude-sensors", action="store_true",
                   help="with --scale 1:N, instruments of the full-scale ship's nondimensional quality "
                        "(rates x sqrt(N), position noise / N, speed noise / sqrt(N), NMEA fields with "
                        "the decimals to carry them; default: the same absolute instruments as full scale)")
    s.add_argument("--sensor-seed", type=int, default=0, metavar="N", help="sensor noise seed (default 0)")
    s.add_argument("--rudder-bias", type=float, default=0.0, metavar="DEG",
                   help="rudder sensor bias, deg (thesis sec. V.E: +1.5)")
    s.add_argument("--roll-bias", type=float, default=0.0, metavar="DEG",
                   help="roll sensor bias, deg (thesis sec. V.E: -2)")
    for what, meta in (("rate", "HZ"), ("noise", "STD"), ("quantum", "STEP"), ("dropout", "P")):
        s.add_argument(f"--sensor-{what}", action="append", default=[], metavar=f"NAME={meta}",
                       help=f"per-sensor {what} (repeatable); NAME one of {', '.join(SENSOR_NAMES)}")
    f = parser.add_argument_group("fault injection")
    f.add_argument("--fault-drop", action="append", default=[], metavar="SENSOR:START_S:END_S",
                   help="no output from SENSOR during [START_S, END_S) (repeatable)")
    f.add_argument("--fault-corrupt", type=float, default=0.0, metavar="PCT",
                   help="corrupt PCT%% of NMEA sentences (bad checksum, truncation, garbage)")
    f.add_argument("--fault-gps-jump", action="append", default=[], metavar="START_S:END_S:NORTH_M:EAST_M",
                   help="offset GPS positions during [START_S, END_S) (repeatable)")
    f.add_argument("--fault-stuck-rudder", metavar="START_S[:END_S]",
                   help="rudder sensor freezes at START_S (until END_S)")
    f.add_argument("--fault-seed", type=int, default=1, metavar="N", help="fault RNG seed (default 1)")


def bridge_requested(args: argparse.Namespace) -> bool:
    """True when any bridge output was asked for."""
    return bool(getattr(args, "nmea_out", None) or getattr(args, "nmea_log", None)
                or getattr(args, "mavlink_out", None) or getattr(args, "tlog", None))


_SPEC_FIELD = {"rate": "rate_hz", "noise": "noise_std", "quantum": "quantum", "dropout": "dropout_prob"}


def sensor_config_from_args(args: argparse.Namespace, ship=None) -> SensorConfig:
    """SensorConfig from the ``--no-sensor`` / ``--sensor-*`` options on the ship's default
    suite (ValueError with a usable message)."""
    kw = dict(seed=getattr(args, "sensor_seed", 0), noise=not getattr(args, "no_noise", False),
              rudder_bias_deg=getattr(args, "rudder_bias", 0.0),
              roll_bias_deg=getattr(args, "roll_bias", 0.0))
    cfg = SensorConfig.for_ship(ship, **kw) if ship is not None else SensorConfig(**kw)
    scale = _froude_scale(args)
    if scale != 1.0:
        cfg = cfg.froude_scaled(scale)      # before the per-sensor options: those still win
    omit = [n.strip() for item in getattr(args, "no_sensor", []) or [] for n in item.split(",") if n.strip()]
    if omit:
        cfg = cfg.without(*omit)
    for what, fld in _SPEC_FIELD.items():
        for item in getattr(args, f"sensor_{what}", []) or []:
            name, sep, val = item.partition("=")
            try:
                x = float(val)
            except ValueError:
                x = math.nan
            if not sep or name not in SENSOR_NAMES or not math.isfinite(x) or x < 0:
                raise ValueError(f"bad --sensor-{what} {item!r}: type NAME=VALUE with NAME one of "
                                 f"{', '.join(SENSOR_NAMES)} and VALUE >= 0, e.g. gps=5")
            cfg = cfg.with_spec(name, **{fld: x})
    return cfg


def _froude_scale(args: argparse.Namespace) -> float:
    """The length ratio the instruments are scaled by: --scale with --froude-sensors, else 1."""
    return float(getattr(args, "scale", 1.0) or 1.0) if getattr(args, "froude_sensors", False) else 1.0


def fault_config_from_args(args: argparse.Namespace) -> FaultConfig:
    drops = tuple(parse_drop(d) for d in getattr(args, "fault_drop", []) or [])
    jumps = tuple(parse_gps_jump(j) for j in getattr(args, "fault_gps_jump", []) or [])
    pct = getattr(args, "fault_corrupt", 0.0) or 0.0
    if not 0.0 <= pct <= 100.0:
        raise ValueError(f"bad --fault-corrupt {pct}: type a percentage 0-100, e.g. --fault-corrupt 5")
    st, en = math.inf, math.inf
    stuck = getattr(args, "fault_stuck_rudder", None)
    if stuck:
        try:
            parts = [float(x) for x in stuck.split(":")]
            if len(parts) not in (1, 2):
                raise ValueError
        except ValueError:
            raise ValueError(f"bad --fault-stuck-rudder {stuck!r}: type START_S or START_S:END_S, "
                             "e.g. 120:180") from None
        st = parts[0]
        en = parts[1] if len(parts) == 2 else math.inf
    return FaultConfig(drops=drops, corrupt_pct=pct, gps_jumps=jumps, stuck_rudder_start_s=st,
                       stuck_rudder_end_s=en, seed=getattr(args, "fault_seed", 1))


def servo_scale(sim, args: argparse.Namespace) -> tuple[float, float]:
    """(rudder deg, rpm) at PWM 2000: the options, else the ship's rudder limit and top rpm."""
    steer = getattr(args, "steer_full_deg", None) or sim.cfg.rudder_limit_deg
    rpm = getattr(args, "rpm_full", None) or sim.ship.n_max_rpm
    if not (math.isfinite(steer) and steer > 0 and math.isfinite(rpm) and rpm > 0):
        raise ValueError("--steer-full-deg and --rpm-full must be positive, e.g. --steer-full-deg 20")
    return steer, rpm


def build_bridge(sim, args: argparse.Namespace, nmea: bool = True, mavlink: bool = True) -> Bridge:
    """A Bridge configured from parsed arguments (ValueError on bad option values)."""
    epoch = getattr(args, "start_epoch", DEFAULT_START_EPOCH)
    rate = getattr(args, "mavlink_rate", 1.0)
    if not rate > 0:
        raise ValueError(f"bad --mavlink-rate {rate}: type a rate in Hz > 0, e.g. --mavlink-rate 1")
    steer, rpm = servo_scale(sim, args)
    rover = RoverEmulator(RoverConfig(default_rate_hz=rate, start_epoch_s=epoch, steer_full_deg=steer,
                                      rpm_full=rpm, skid_steer=sim.rudderless)) if mavlink else None
    sensors = SensorSuite(sensor_config_from_args(args, getattr(sim, "ship", None))) if nmea else None
    renderer = NmeaRenderer(NmeaConfig.for_scale(_froude_scale(args))) if nmea else None
    return Bridge(sim, sensors, renderer, rover, Faults(fault_config_from_args(args)), start_epoch_s=epoch)


def _mavlink_url(url: str) -> tuple[str, int]:
    """Fill pymavlink-like defaults: udpout -> 127.0.0.1:14550, tcpin -> port 5760."""
    kind, _, rest = url.partition(":")
    if kind == "udpout" and not rest:
        return "udpout:" + MAVLINK_UDP_DEFAULT, 14550
    return url, (MAVLINK_TCP_PORT if kind == "tcpin" else 14550)


def _duration_s(sim, args) -> float:
    for name in ("duration_s", "duration"):
        v = getattr(args, name, None)
        if isinstance(v, (int, float)) and v > 0:
            return float(v)
    name = getattr(args, "scenario", None)
    if isinstance(name, str) and not getattr(args, "schedule", None):
        try:
            from sim_bridge.sim.manoeuvres import default_duration_s
            return float(default_duration_s(name, sim.ship.time_s))
        except (ImportError, KeyError, ValueError):
            pass
    return math.inf


class Pacer:
    """Sleeps so that simulation time runs ``speed`` times the wall clock (inf = no sleep).
    When behind (slow machine) it does not burst to catch up more than ``max_lag_s``."""

    def __init__(self, speed: float, t0_s: float, max_lag_s: float = 1.0) -> None:
        self.speed = speed
        self._t0 = t0_s
        self._w0 = time.monotonic()
        self.max_lag_s = max_lag_s

    def wait_s(self, t_s: float) -> float:
        if not math.isfinite(self.speed):
            return 0.0
        target = self._w0 + (t_s - self._t0) / self.speed
        now = time.monotonic()
        if now - target > self.max_lag_s:  # fell behind: re-anchor instead of bursting
            self._w0 += now - target - self.max_lag_s
        return max(0.0, target - now)


def _read_all(link, max_reads: int = 64) -> bytes:
    """What a link has now (never waits; bounded so a flood cannot stall the simulation)."""
    chunks = []
    for _ in range(max_reads):
        data = link.read(0.0)
        if not data:
            break
        chunks.append(data)
    return b"".join(chunks)


def run_bridge(sim, args: argparse.Namespace) -> int:
    """Run the bridge on ``sim`` until the run's duration ends (or Ctrl-C); exit code."""
    from companion.formats.nmea_log import format_signalk, format_tag_block
    from companion.formats.tlog import TlogWriter
    from companion.io.links import UrlError, open_link
    from sim_bridge.io.truth_out import TruthFiles

    def fail(msg: str) -> int:
        print(f"sim-bridge: error: {msg}", file=sys.stderr)
        return 2

    nmea_links, mav_links = [], []
    nlog = tlog = None
    try:
        want_nmea = bool(args.nmea_out or args.nmea_log)
        want_mav = bool(args.mavlink_out or args.tlog)
        bridge = build_bridge(sim, args, nmea=want_nmea, mavlink=want_mav)
        if args.speedup is not None and not args.speedup > 0:
            return fail(f"bad --speedup {args.speedup}: type a factor > 0, e.g. --speedup 10")
        for u in args.nmea_out:
            nmea_links.append(open_link(u, default_port=NMEA_PORT, default_baud=4800,
                                        serial_must_open=True))
        for u in args.mavlink_out:
            url, port = _mavlink_url(u)
            mav_links.append(open_link(url, default_port=port, default_baud=115200,
                                       serial_must_open=True))
        if any(link.name.startswith("file:") for link in nmea_links + mav_links):
            return fail("a file is not an output link: use --nmea-log PATH or --tlog PATH")
        if args.nmea_log:
            nlog = open(args.nmea_log, "w", encoding="ascii", newline="\n")
        if args.tlog:
            tlog = TlogWriter(args.tlog)
        truth_files = TruthFiles(sim, getattr(args, "truth_csv", None),
                                 getattr(args, "held_truth_csv", None),
                                 getattr(args, "held_truth_every", None),
                                 getattr(args, "held_truth_horizon", None))
    except (ValueError, UrlError) as e:
        return fail(str(e))
    except OSError as e:
        return fail(f"cannot open an output ({e}); check the address/device and that it is free")
    fmt = format_signalk if args.nmea_log_format == "signalk" else format_tag_block
    tags = bool(getattr(args, "nmea_out_tags", False))
    live = bool(nmea_links or mav_links)
    if args.fast:
        speed = math.inf
    elif args.speedup is not None:
        speed = args.speedup
    elif args.realtime or live:
        speed = 1.0
    else:
        speed = math.inf
    duration = _duration_s(sim, args)
    t_end = bridge.t_s + duration
    pacer = Pacer(speed, bridge.t_s)
    counts = {"nmea": 0, "mavlink": 0}

    def emit(outs: list[Output]) -> None:
        for o in outs:
            counts[o.channel] += 1
            if o.channel == "nmea":
                data = o.data
                if tags and nmea_links:
                    data = (format_tag_block(o.data.decode("ascii", "replace"), bridge.unix_s(o.t_s))
                            + "\r\n").encode("ascii", "replace")
                for link in nmea_links:
                    link.send(data)
                if nlog is not None:
                    nlog.write(fmt(o.data.decode("ascii", "replace"), bridge.unix_s(o.t_s)) + "\n")
            else:
                for link in mav_links:
                    link.send(o.data)
                if tlog is not None:
                    tlog.write_packet(bridge.unix_s(o.t_s), o.data)

    try:
        while bridge.t_s < t_end - 1e-9:
            for link in mav_links:
                emit(bridge.feed_mavlink(_read_all(link)))
            for link in nmea_links:
                _read_all(link)  # discard anything NMEA listeners send back
            truth_files.record(sim)
            emit(bridge.step())
            w = pacer.wait_s(bridge.t_s)
            if w > 0:
                time.sleep(w)
    except KeyboardInterrupt:
        pass
    except (RuntimeError, ValueError) as e:  # e.g. the simulated ship stopped (SimulationError)
        print(f"sim-bridge: simulation ended at t = {bridge.t_s:.1f} s: {e}", file=sys.stderr)
        return 1
    finally:
        for link in nmea_links + mav_links:
            link.close()
        if nlog is not None:
            nlog.close()
        if tlog is not None:
            tlog.close()
        truth_files.close()
    log.info("bridge: %.1f s simulated, %d NMEA sentences, %d MAVLink packets",
             bridge.t_s, counts["nmea"], counts["mavlink"])
    return 0


__all__ = ["Bridge", "Output", "add_bridge_arguments", "bridge_requested", "run_bridge",
           "build_bridge", "sensor_config_from_args", "fault_config_from_args", "Pacer",
           "DEFAULT_START_EPOCH"]
