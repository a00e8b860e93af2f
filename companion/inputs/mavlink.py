"""MAVLink message -> measurements (message facts: docs/protocols.md sec. 2.1, 2.4).

Sans-I/O: ``MavlinkDecoder(cfg).decode(msg, t_rx_s)`` takes one pymavlink message object
and its receive time. Decoded: HEARTBEAT (which vehicle), ATTITUDE, GLOBAL_POSITION_INT,
GPS_RAW_INT, VFR_HUD, SERVO_OUTPUT_RAW (steering PWM -> rudder, throttle PWM -> shaft rpm
through :class:`ServoMap`), RPM, ESC_TELEMETRY_1_TO_4. Our own companion's messages
(compid 191) and other systems' are ignored and counted. Never raises.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from companion.core.health import Health, HealthConfig
from companion.core.mav import COMPANION_COMPID
from companion.core.measurements import Kind, Measurement
from companion.core.units import DEG, wrap_2pi

# heartbeat types that are not a vehicle (GCS 6, gimbal 26, ADSB 27, onboard controller 18 ...)
_NOT_VEHICLE_TYPES = {6, 18, 26, 27, 30}
_AUTOPILOT_INVALID = 8


@dataclass
class ServoMap:
    """Linear PWM -> actuator map (ArduPilot Rover: SERVO1 steering, SERVO3 throttle,
    MIN 1000 / TRIM 1500 / MAX 2000; docs/protocols.md sec. 4.1). Steering above trim = stbd."""

    steering_channel: int = 1
    throttle_channel: int = 3
    pwm_min_us: float = 1000.0
    pwm_trim_us: float = 1500.0
    pwm_max_us: float = 2000.0
    rudder_max_deg: float = 20.0        # at pwm_max (and -rudder_max at pwm_min)
    rpm_max: float = 160.0              # at pwm_max; 0 rpm at trim
    throttle_reverse: bool = False      # False: below trim = 0 rpm; True: astern, negative
    steering_reversed: bool = False

    def rudder_rad(self, pwm: float) -> float:
        if pwm >= self.pwm_trim_us:
            x = (pwm - self.pwm_trim_us) / (self.pwm_max_us - self.pwm_trim_us)
        else:
            x = (pwm - self.pwm_trim_us) / (self.pwm_trim_us - self.pwm_min_us)
        x = max(-1.0, min(1.0, x))
        return (-x if self.steering_reversed else x) * self.rudder_max_deg * DEG

    def rpm(self, pwm: float) -> float:
        if pwm >= self.pwm_trim_us:
            x = (pwm - self.pwm_trim_us) / (self.pwm_max_us - self.pwm_trim_us)
        elif self.throttle_reverse:
            x = (pwm - self.pwm_trim_us) / (self.pwm_trim_us - self.pwm_min_us)
        else:
            x = 0.0
        return max(-1.0, min(1.0, x)) * self.rpm_max


@dataclass
class MavlinkConfig:
    vehicle_sysid: int | None = None    # None: the first vehicle heartbeat's sysid
    ignore_compids: tuple[int, ...] = (COMPANION_COMPID,)
    servo: ServoMap = field(default_factory=ServoMap)
    use_servo_rudder: bool = True       # steering PWM as rudder when no rudder sensor
    use_servo_rpm: bool = True
    rpm_shaft_index: tuple[int, ...] = (0,)   # RPM.rpm1 -> shaft 0 (add 1 for rpm2)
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
            if self._sysid is not None and sysid != self._sysid:
                h.counts["ignored:other_system"] += 1
                return []
            fn = getattr(self, "_" + typ, None)
            if fn is None:
                h.counts["ignored:" + typ] += 1
                return []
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
        if self._sysid is None:
            self._sysid = sysid
        if sysid == self._sysid:
            self.vehicle = {"sysid": sysid, "compid": compid, "type": msg.type,
                            "autopilot": msg.autopilot, "base_mode": msg.base_mode,
                            "system_status": msg.system_status, "t_s": t}
            self.health.counts["heartbeat:vehicle"] += 1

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

    def _SERVO_OUTPUT_RAW(self, msg, t, src):
        sm = self.cfg.servo
        out = []
        if self.cfg.use_servo_rudder:
            pwm = getattr(msg, f"servo{sm.steering_channel}_raw", 0)
            if pwm:
                out.append(Measurement(t, Kind.RUDDER, (sm.rudder_rad(pwm),), src, 0))
        if self.cfg.use_servo_rpm:
            pwm = getattr(msg, f"servo{sm.throttle_channel}_raw", 0)
            if pwm:
                out.append(Measurement(t, Kind.SHAFT_RPM, (sm.rpm(pwm),), src, 0))
        return out

    def _RPM(self, msg, t, src):
        out = []
        for val, idx in zip((msg.rpm1, msg.rpm2), self.cfg.rpm_shaft_index):
            if val >= 0.0:  # ArduPilot reports -1 for an unhealthy sensor
                out.append(Measurement(t, Kind.SHAFT_RPM, (float(val),), src, idx))
        return out

    def _ESC_TELEMETRY_1_TO_4(self, msg, t, src):
        return [Measurement(t, Kind.SHAFT_RPM, (msg.rpm[i] / self.cfg.esc_rpm_divisor,), src, idx)
                for i, idx in enumerate(self.cfg.esc_shaft_index) if i < 4]


__all__ = ["MavlinkConfig", "MavlinkDecoder", "ServoMap"]
