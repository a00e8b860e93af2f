"""MAVLink message -> measurements (message facts: docs/protocols.md sec. 2.1, 2.4).

Sans-I/O: ``MavlinkDecoder(cfg).decode(msg, t_rx_s)`` takes one pymavlink message object
and its receive time. Decoded: HEARTBEAT (which vehicle), ATTITUDE, GLOBAL_POSITION_INT,
GPS_RAW_INT, VFR_HUD, SERVO_OUTPUT_RAW (steering PWM -> rudder order, throttle PWM -> shaft rpm
through :class:`ServoMap`; ThrottleLeft / ThrottleRight -> two shaft speeds on a skid-steer
boat), PARAM_VALUE (SERVOn_FUNCTION: how the boat steers), RPM, ESC_TELEMETRY_1_TO_4. Our own companion's messages
(compid 191) and other systems' are ignored and counted. Never raises.

Which vehicle: ``vehicle_sysid`` when configured; else the first vehicle HEARTBEAT's sysid,
until another vehicle that sent a HEARTBEAT streams telemetry while the chosen one does not
(``switch_after`` messages, twice as many as the chosen one's): a stray HEARTBEAT cannot take
the companion away from the autopilot. Several vehicles on one link are warned about once.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field

from companion.core.health import Health, HealthConfig
from companion.core.mav import COMPANION_COMPID
from companion.core.measurements import Kind, Measurement
from companion.core.units import DEG, wrap_2pi

# heartbeat types that are not a vehicle (GCS 6, gimbal 26, ADSB 27, onboard controller 18 ...)
_NOT_VEHICLE_TYPES = {6, 18, 26, 27, 30}
_AUTOPILOT_INVALID = 8

log = logging.getLogger("companion.mavlink_in")


# ArduPilot SERVOn_FUNCTION values (SRV_Channel.h) that say how a boat steers
FUNC_GROUND_STEERING, FUNC_THROTTLE, FUNC_THROTTLE_LEFT, FUNC_THROTTLE_RIGHT = 26, 70, 73, 74
# the parameters the live companion reads (PARAM_REQUEST_READ) to learn how the boat steers
SERVO_FUNCTION_PARAMS = tuple(f"SERVO{n}_FUNCTION" for n in range(1, 5))
# a skid-steer boat's shaft numbers (NMEA RPM numbering: 1 = stbd, 2 = port)
SKID_PORT_SHAFT, SKID_STBD_SHAFT = 2, 1


@dataclass
class ServoMap:
    """Servo PWM -> rudder order / shaft speeds; must match the vessel (rudder_max_deg at PWM max).

    Linear (ArduPilot Rover: MIN 1000 / TRIM 1500 / MAX 2000; docs/protocols.md sec. 4.1);
    ArduPilot normalises (pwm - trim) / 500 to [-1, 1].

    ``steering``:
    - ``"rudder"``: SERVO1 GroundSteering (function 26) -> rudder order, above trim = stbd,
      ``rudder_max_deg`` at PWM max (the pre-filter turns it into a rudder angle through a
      steering-gear model when no rudder angle sensor is seen); SERVO3 Throttle (70) -> one
      shaft speed.
    - ``"skid"``: a rudderless boat steered by differential thrust, ArduPilot's ThrottleLeft /
      ThrottleRight (functions 73 / 74 on ``left_channel`` / ``right_channel``, SERVO1 / SERVO3
      by default): two reversible shaft speeds numbered as NMEA RPM shafts, port = shaft 2,
      stbd = shaft 1, +-``rpm_max`` at PWM max / min; the pre-filter forms their differential
      thrust, the steering input (ShipState.diff_thrust).
    - ``"auto"`` (default): "rudder" until the autopilot's SERVOn_FUNCTION parameters
      (PARAM_VALUE, which the live companion asks for) show 73 and 74; then "skid" on those
      channels.

    The PWM of full rudder is the vessel's own figure: ArduPilot outputs an order in [-1, 1] and
    the steering gear turns that into an angle the companion cannot see. ``rudder_max_deg``
    must be the rudder angle at PWM 2000 on this vessel (``sim-bridge ardupilot-json`` maps
    PWM 2000 to the simulated ship's rudder limit, 20 deg by default, the same as here). An
    order beyond what the rudder reaches is learned by the model as saturation."""

    steering: str = "auto"              # "auto" | "rudder" | "skid"
    steering_channel: int = 1
    throttle_channel: int = 3
    left_channel: int = 1               # skid: ThrottleLeft (port)
    right_channel: int = 3              # skid: ThrottleRight (stbd)
    pwm_min_us: float = 1000.0
    pwm_trim_us: float = 1500.0
    pwm_max_us: float = 2000.0
    rudder_max_deg: float = 20.0        # at pwm_max (and -rudder_max at pwm_min)
    rpm_max: float = 160.0              # at pwm_max; 0 rpm at trim
    throttle_reverse: bool = False      # False: below trim = 0 rpm; True: astern, negative (skid: always)
    steering_reversed: bool = False

    def __post_init__(self) -> None:
        if self.steering not in ("auto", "rudder", "skid"):
            raise ValueError(f'mavlink_in.servo.steering must be "auto", "rudder" or "skid", got {self.steering!r}')

    def _norm(self, pwm: float, reverse: bool = True) -> float:
        if pwm >= self.pwm_trim_us:
            x = (pwm - self.pwm_trim_us) / (self.pwm_max_us - self.pwm_trim_us)
        elif reverse:
            x = (pwm - self.pwm_trim_us) / (self.pwm_trim_us - self.pwm_min_us)
        else:
            x = 0.0
        return max(-1.0, min(1.0, x))

    def rudder_rad(self, pwm: float) -> float:
        x = self._norm(pwm)
        return (-x if self.steering_reversed else x) * self.rudder_max_deg * DEG

    def rpm(self, pwm: float, reverse: bool | None = None) -> float:
        return self._norm(pwm, self.throttle_reverse if reverse is None else reverse) * self.rpm_max


@dataclass
class MavlinkConfig:
    vehicle_sysid: int | None = None    # None: the vehicle that streams telemetry (module doc)
    switch_after: int = 10              # telemetry messages before following another vehicle
    ignore_compids: tuple[int, ...] = (COMPANION_COMPID,)
    servo: ServoMap = field(default_factory=ServoMap)
    use_servo_rudder: bool = True       # steering PWM as the rudder order
    use_servo_rpm: bool = True
    # RPM.rpm1 -> shaft 0 (add an index for rpm2); on a skid-steer boat the default means
    # rpm1 = stbd (shaft 1), rpm2 = port (shaft 2), as the bridge's rover sends them
    rpm_shaft_index: tuple[int, ...] = (0,)
    esc_shaft_index: tuple[int, ...] = (0,)   # ESC 0 -> shaft 0
    esc_rpm_divisor: float = 1.0              # eRPM -> shaft rpm (pole pairs x gear)
    health: HealthConfig | None = None


class MavlinkDecoder:
    """Stateful (which vehicle) MAVLink decoder."""

    def __init__(self, cfg: MavlinkConfig | None = None) -> None:
        self.cfg = cfg or MavlinkConfig()
        self.health = Health("mavlink_in", self.cfg.health)
        self.vehicle: dict | None = None  # {sysid, compid, type, autopilot, t_s}
        self._sysid = self.cfg.vehicle_sysid
        self._telemetry: Counter[int] = Counter()   # sysid -> telemetry messages seen
        self._vehicles: dict[int, dict] = {}         # sysid -> its last vehicle HEARTBEAT
        self.servo_functions: dict[int, int] = {}   # channel -> SERVOn_FUNCTION (PARAM_VALUE)

    def skid_channels(self) -> tuple[int, int] | None:
        """(left, right) servo channels when the boat steers by differential thrust."""
        sm = self.cfg.servo
        if sm.steering == "skid":
            return sm.left_channel, sm.right_channel
        if sm.steering == "auto":
            by_func = {f: ch for ch, f in sorted(self.servo_functions.items())}
            if FUNC_THROTTLE_LEFT in by_func and FUNC_THROTTLE_RIGHT in by_func:
                return by_func[FUNC_THROTTLE_LEFT], by_func[FUNC_THROTTLE_RIGHT]
        return None

    @property
    def steering_mode(self) -> str:
        """"skid" or "rudder": how the servo outputs are read now (for the status)."""
        return "skid" if self.skid_channels() else "rudder"

    @property
    def counts(self) -> dict[str, int]:
        return self.health.snapshot()

    def decode(self, msg, t_rx_s: float) -> list[Measurement]:
        h = self.health
        try:
            typ = msg.get_type()
            if typ == "BAD_DATA":
                h.bad("bad_data", t_rx_s, getattr(msg, "data", b""))
                return []
            sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
            if compid in self.cfg.ignore_compids:
                h.counts["ignored:own"] += 1
                return []
            if typ == "HEARTBEAT":
                self._heartbeat(msg, sysid, compid, t_rx_s)
                return []
            fn = getattr(self, "_" + typ, None)
            if self._sysid is not None and sysid != self._sysid and not (fn and self._other(sysid)):
                h.counts["ignored:other_system"] += 1
                return []
            if fn is None:
                h.counts["ignored:" + typ] += 1
                return []
            self._telemetry[sysid] += 1
            out = fn(msg, t_rx_s, "mav:" + typ)
            if out is None:
                return []
            out = [m for m in out if m.finite()]
            h.counts["ok:" + typ] += 1
            h.counts["measurements"] += len(out)
            return out
        except Exception as e:  # noqa: BLE001 - never stop the input on one odd message
            h.bad("decoder_error:" + type(e).__name__, t_rx_s, msg)
            return []

    def _heartbeat(self, msg, sysid, compid, t) -> None:
        if msg.type in _NOT_VEHICLE_TYPES or msg.autopilot == _AUTOPILOT_INVALID:
            self.health.counts["heartbeat:not_vehicle"] += 1
            return
        if sysid not in self._vehicles and self._vehicles:
            self.health.counts["several_vehicles"] += 1
            log.warning("several vehicles on the MAVLink link (sysids %s): following %s; set "
                        "mavlink_in.vehicle_sysid to choose", ", ".join(map(str, sorted([*self._vehicles, sysid]))),
                        self._sysid)
        self._vehicles[sysid] = {"sysid": sysid, "compid": compid, "type": msg.type,
                                 "autopilot": msg.autopilot, "base_mode": msg.base_mode,
                                 "system_status": msg.system_status, "t_s": t}
        if self._sysid is None:
            self._sysid = sysid
        if sysid == self._sysid:
            self.vehicle = self._vehicles[sysid]
            self.health.counts["heartbeat:vehicle"] += 1

    def _other(self, sysid: int) -> bool:
        """Telemetry from a vehicle we do not follow: True when we now follow it instead
        (automatic choice only, see the module docstring)."""
        self._telemetry[sysid] += 1
        n = self._telemetry[sysid]
        if (self.cfg.vehicle_sysid is not None or sysid not in self._vehicles
                or n < self.cfg.switch_after or n <= 2 * self._telemetry[self._sysid]):
            return False
        log.warning("following vehicle sysid %s, which streams telemetry, instead of %s, which "
                    "only sent HEARTBEATs; set mavlink_in.vehicle_sysid to choose", sysid, self._sysid)
        self.health.counts["vehicle_switched"] += 1
        self._sysid = sysid
        self.vehicle = self._vehicles[sysid]
        self._telemetry[sysid] -= 1  # counted again as the chosen vehicle's
        return True

    # -- messages ----------------------------------------------------------------------------
    def _ATTITUDE(self, msg, t, src):
        return [Measurement(t, Kind.ROLL, (msg.roll,), src),
                Measurement(t, Kind.ROLL_RATE, (msg.rollspeed,), src),
                Measurement(t, Kind.PITCH, (msg.pitch,), src),
                Measurement(t, Kind.HEADING, (wrap_2pi(msg.yaw),), src),
                # body z rate = earth yaw rate to first order in roll/pitch
                Measurement(t, Kind.YAW_RATE, (msg.yawspeed,), src)]

    def _GLOBAL_POSITION_INT(self, msg, t, src):
        if msg.lat == 0 and msg.lon == 0:
            self.health.bad("no_fix", t, msg)
            return None
        out = [Measurement(t, Kind.POSITION, (msg.lat * 1e-7, msg.lon * 1e-7), src),
               Measurement(t, Kind.V_GROUND_NED, (msg.vx * 0.01, msg.vy * 0.01), src)]
        if msg.hdg != 65535:
            out.append(Measurement(t, Kind.HEADING, (wrap_2pi(msg.hdg * 0.01 * DEG),), src))
        return out

    def _GPS_RAW_INT(self, msg, t, src):
        if msg.fix_type < 2:
            self.health.bad("no_fix", t, msg)
            return None
        out = [Measurement(t, Kind.POSITION, (msg.lat * 1e-7, msg.lon * 1e-7), src)]
        if msg.vel != 65535 and msg.cog != 65535:
            out.append(Measurement(t, Kind.SOG_COG, (msg.vel * 0.01, wrap_2pi(msg.cog * 0.01 * DEG)), src))
        return out

    def _VFR_HUD(self, msg, t, src):
        # heading only (1 deg resolution, lowest priority); groundspeed has no course with it
        return [Measurement(t, Kind.HEADING, (wrap_2pi(msg.heading * DEG),), src)]

    def _PARAM_VALUE(self, msg, t, src):
        pid = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        pid = pid.rstrip("\x00")
        if pid.startswith("SERVO") and pid.endswith("_FUNCTION") and pid[5:-9].isdigit():
            self.servo_functions[int(pid[5:-9])] = int(round(msg.param_value))
        return []

    def _SERVO_OUTPUT_RAW(self, msg, t, src):
        sm = self.cfg.servo
        out = []
        skid = self.skid_channels()
        if skid is not None:
            # differential thrust: two reversible shaft orders, numbered as NMEA RPM shafts
            # (odd = stbd, even = port) so the pre-filter tells the sides apart by any source
            if self.cfg.use_servo_rpm:
                for idx, ch in zip((SKID_PORT_SHAFT, SKID_STBD_SHAFT), skid):
                    pwm = getattr(msg, f"servo{ch}_raw", 0)
                    if pwm:
                        # the order the ESC is given; also the shaft speed where no ESC
                        # telemetry or RPM sensor reports the actual one (ranked after them)
                        n_c = sm.rpm(pwm, reverse=True)
                        out.append(Measurement(t, Kind.SHAFT_RPM, (n_c,), src, idx))
                        out.append(Measurement(t, Kind.SHAFT_ORDER, (n_c,), src, idx))
            return out
        if self.cfg.use_servo_rudder:
            pwm = getattr(msg, f"servo{sm.steering_channel}_raw", 0)
            if pwm:
                # a servo output is the order sent to the steering gear, not the rudder's angle
                out.append(Measurement(t, Kind.RUDDER_ORDER, (sm.rudder_rad(pwm),), src, 0))
        if self.cfg.use_servo_rpm:
            pwm = getattr(msg, f"servo{sm.throttle_channel}_raw", 0)
            if pwm:
                out.append(Measurement(t, Kind.SHAFT_RPM, (sm.rpm(pwm),), src, 0))
        return out

    def _RPM(self, msg, t, src):
        out = []
        index = self.cfg.rpm_shaft_index
        if index == (0,) and self.skid_channels() is not None:
            index = (SKID_STBD_SHAFT, SKID_PORT_SHAFT)   # skid steer: rpm1 stbd, rpm2 port
        for val, idx in zip((msg.rpm1, msg.rpm2), index):
            if val >= 0.0:  # ArduPilot reports -1 for an unhealthy sensor
                out.append(Measurement(t, Kind.SHAFT_RPM, (float(val),), src, idx))
        return out

    def _ESC_TELEMETRY_1_TO_4(self, msg, t, src):
        return [Measurement(t, Kind.SHAFT_RPM, (msg.rpm[i] / self.cfg.esc_rpm_divisor,), src, idx)
                for i, idx in enumerate(self.cfg.esc_shaft_index) if i < 4]


__all__ = ["MavlinkConfig", "MavlinkDecoder", "ServoMap", "SERVO_FUNCTION_PARAMS"]
