"""The simulated ship as an ArduPilot Rover boat on MAVLink 2 (docs/protocols.md sec. 2, 4, 5).

HEARTBEAT type SURFACE_BOAT (11), autopilot ARDUPILOTMEGA (3), sysid 1 compid 1, and
ATTITUDE, GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD, SERVO_OUTPUT_RAW, RPM, SYS_STATUS,
SYSTEM_TIME, each at 1 Hz by default as the real Rover SITL does with no request (sec. 5).
Rates follow REQUEST_DATA_STREAM (ArduPilot's stream groups) and
MAV_CMD_SET_MESSAGE_INTERVAL (COMMAND_ACK ACCEPTED; unknown id -> DENIED); other commands
get UNSUPPORTED, MAV_CMD_REQUEST_MESSAGE sends the message once. Emission is limited by the
bridge step (at most one of each message per step).

Values are the simulator's truth (an ArduPilot EKF output is smooth): attitude roll + stbd
down, yaw in [-pi, pi); GLOBAL_POSITION_INT vx/vy = ground velocity NED; VFR_HUD airspeed =
groundspeed (no airspeed sensor, as ArduPilot does).

PWM map (servo 1 steering, servo 3 throttle; 1000-2000 us centred 1500, ArduPilot's
normalised (pwm - 1500)/500 in [-1, 1]):
    rudder_rad = (pwm1 - 1500)/500 * steer_full_deg   (+ = stbd; default 20 deg)
    rpm        = (pwm3 - 1500)/500 * rpm_full         (default 160 rpm = container n_max)
SERVO_OUTPUT_RAW shows the *orders* (delta_c, n_c) through the inverse map, clipped to
1000-2000 (a servo output is the order sent to the actuator, not the actuator's position).

Helm input: RC_CHANNELS_OVERRIDE (ch1 steering, ch3 throttle; 0 / UINT16_MAX = release
that channel; an override lapses after 3 s like RC_OVERRIDE_TIME) or MANUAL_CONTROL
(y = steering, z = throttle, both -1000..1000, same timeout). Sans-I/O: ``receive(bytes,
t_s)`` parses and returns reply packets; ``step(t_s, truth)`` returns due packets;
``helm(t_s)`` returns the helm order in force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.core.mav import make_mav, mavlink
from companion.formats.truth import TruthSample

M = mavlink
MSG_NAMES = ("HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "GPS_RAW_INT", "ATTITUDE",
             "GLOBAL_POSITION_INT", "VFR_HUD", "SERVO_OUTPUT_RAW", "RPM")
MSG_IDS = {
    "HEARTBEAT": M.MAVLINK_MSG_ID_HEARTBEAT, "SYS_STATUS": M.MAVLINK_MSG_ID_SYS_STATUS,
    "SYSTEM_TIME": M.MAVLINK_MSG_ID_SYSTEM_TIME, "GPS_RAW_INT": M.MAVLINK_MSG_ID_GPS_RAW_INT,
    "ATTITUDE": M.MAVLINK_MSG_ID_ATTITUDE,
    "GLOBAL_POSITION_INT": M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "VFR_HUD": M.MAVLINK_MSG_ID_VFR_HUD, "SERVO_OUTPUT_RAW": M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    "RPM": M.MAVLINK_MSG_ID_RPM,
}
_BY_ID = {v: k for k, v in MSG_IDS.items()}

# ArduPilot's stream groups (GCS_Mavlink.cpp), restricted to the messages emulated here
STREAMS = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT"),
    M.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW",),
    M.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT",),
    M.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    M.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    M.MAV_DATA_STREAM_EXTRA3: ("SYSTEM_TIME", "RPM"),
}
OVERRIDE_TIMEOUT_S = 3.0  # RC_OVERRIDE_TIME default


@dataclass(frozen=True)
class RoverConfig:
    sysid: int = 1
    compid: int = 1
    default_rate_hz: float = 1.0
    steer_full_deg: float = 20.0        # the ship's rudder limit: PWM 2000 = full rudder
    rpm_full: float = 160.0
    skid_steer: bool = False            # rudder-less: SERVO1/SERVO3 = ThrottleLeft/ThrottleRight
    start_epoch_s: float = 1700000000.0  # UNIX time of sim t = 0 (SYSTEM_TIME, GPS time)
    battery_mv: int = 12600
    override_timeout_s: float = OVERRIDE_TIMEOUT_S


@dataclass(frozen=True)
class HelmOrder:
    """Order from the ground station; None = that axis not overridden."""

    delta_c_rad: float | None = None
    n_c_rpm: float | None = None

    @property
    def empty(self) -> bool:
        return self.delta_c_rad is None and self.n_c_rpm is None


def pwm_to_rudder_rad(pwm: float, steer_full_deg: float = 20.0) -> float:
    return (pwm - 1500.0) / 500.0 * math.radians(steer_full_deg)


def rudder_rad_to_pwm(delta_rad: float, steer_full_deg: float = 20.0) -> int:
    return int(min(2000, max(1000, round(1500.0 + 500.0 * delta_rad / math.radians(steer_full_deg)))))


def skid_mix(steer_rad: float, n_c_rpm: float, steer_full_deg: float,
             rpm_full: float) -> tuple[float, float]:
    """(port, stbd) shaft orders of a skid-steer boat from the steering order (a
    rudder-equivalent angle, full differential at ``steer_full_deg``) and the throttle order:
    ``n_c +- s * rpm_full`` clipped to +-rpm_full, as the simulator's Otter mixes them."""
    x = max(-1.0, min(1.0, steer_rad / math.radians(steer_full_deg))) * rpm_full
    return (max(-rpm_full, min(rpm_full, n_c_rpm + x)), max(-rpm_full, min(rpm_full, n_c_rpm - x)))


def skid_unmix(port_rpm: float, stbd_rpm: float, steer_full_deg: float,
               rpm_full: float) -> tuple[float, float]:
    """Inverse of :func:`skid_mix`: (steering order rad, throttle rpm) from the two shafts."""
    return ((port_rpm - stbd_rpm) / (2.0 * rpm_full) * math.radians(steer_full_deg),
            0.5 * (port_rpm + stbd_rpm))


def pwm_to_rpm(pwm: float, rpm_full: float = 160.0) -> float:
    return (pwm - 1500.0) / 500.0 * rpm_full


def rpm_to_pwm(rpm: float, rpm_full: float = 160.0) -> int:
    return int(min(2000, max(1000, round(1500.0 + 500.0 * rpm / rpm_full))))


class RoverEmulator:
    """MAVLink 2 face of the simulated ship (sans-I/O)."""

    def __init__(self, config: RoverConfig | None = None) -> None:
        self.config = c = config or RoverConfig()
        self.mav = make_mav(c.sysid, c.compid)
        self.interval_s: dict[str, float] = {n: 1.0 / c.default_rate_hz for n in MSG_NAMES}
        self._next_t: dict[str, float] = {n: 0.0 for n in MSG_NAMES}
        self._once: list[str] = []
        self._acks: list = []
        self._steer: tuple[float, float] | None = None   # (rudder rad, time received)
        self._throttle: tuple[float, float] | None = None
        self.received = 0
        self.bad_messages = 0

    # --- input ---------------------------------------------------------------------------
    def receive(self, data: bytes, t_s: float) -> list[bytes]:
        """Parse bytes from a ground station; return reply packets (COMMAND_ACK etc.)."""
        out: list[bytes] = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # robust_parsing is on; any residual decoder error is just bad data
            self.bad_messages += 1
            msgs = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_messages += 1
                continue
            self.received += 1
            out += self.handle(m, t_s)
        return out

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        c = self.config
        return target_system in (0, c.sysid) and (target_component in (None, 0, c.compid))

    def handle(self, m, t_s: float) -> list[bytes]:
        """Act on one decoded message; return reply packets."""
        t = m.get_type()
        c = self.config
        if t == "RC_CHANNELS_OVERRIDE" and self._for_us(m.target_system, m.target_component):
            # 0 and UINT16_MAX = "release / ignore this channel" (MAVLink spec)
            if m.chan1_raw not in (0, 65535):
                self._steer = (pwm_to_rudder_rad(m.chan1_raw, c.steer_full_deg), t_s)
            elif m.chan1_raw == 0:
                self._steer = None
            if m.chan3_raw not in (0, 65535):
                self._throttle = (pwm_to_rpm(m.chan3_raw, c.rpm_full), t_s)
            elif m.chan3_raw == 0:
                self._throttle = None
        elif t == "MANUAL_CONTROL" and m.target in (0, c.sysid):
            self._steer = (m.y / 1000.0 * math.radians(c.steer_full_deg), t_s)
            self._throttle = (m.z / 1000.0 * c.rpm_full, t_s)
        elif t == "REQUEST_DATA_STREAM" and self._for_us(m.target_system, m.target_component):
            names = (MSG_NAMES[1:] if m.req_stream_id == M.MAV_DATA_STREAM_ALL
                     else STREAMS.get(m.req_stream_id, ()))
            for n in names:
                if m.start_stop and m.req_message_rate > 0:
                    self.interval_s[n] = 1.0 / m.req_message_rate
                else:
                    self.interval_s[n] = math.inf
                self._next_t[n] = t_s
        elif t == "COMMAND_LONG" and self._for_us(m.target_system, m.target_component):
            return [self._command(m, t_s)]
        elif t == "PARAM_REQUEST_READ" and self._for_us(m.target_system, m.target_component):
            return self._params(m.param_id, m.param_index)
        elif t == "PARAM_REQUEST_LIST" and self._for_us(m.target_system, m.target_component):
            return self._params(None, -1)
        return []

    def servo_functions(self) -> dict[str, int]:
        """SERVO1..4_FUNCTION as ArduPilot Rover would hold them: GroundSteering (26) /
        Throttle (70) on 1 / 3, or ThrottleLeft (73) / ThrottleRight (74) for skid steering."""
        a, b = (73, 74) if self.config.skid_steer else (26, 70)
        return {"SERVO1_FUNCTION": a, "SERVO2_FUNCTION": 0, "SERVO3_FUNCTION": b, "SERVO4_FUNCTION": 0}

    def _params(self, name, index: int) -> list[bytes]:
        """PARAM_VALUE replies (only the steering-layout parameters are simulated)."""
        table = self.servo_functions()
        names = list(table)
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        name = (name or "").rstrip("\x00")
        if name:
            pick = [name] if name in table else []
        elif index >= 0:
            pick = [names[index]] if index < len(names) else []
        else:
            pick = names
        return [self.mav.param_value_encode(n.encode(), float(table[n]), M.MAV_PARAM_TYPE_INT8,
                                            len(names), names.index(n)).pack(self.mav) for n in pick]

    def _command(self, m, t_s: float) -> bytes:
        res = M.MAV_RESULT_UNSUPPORTED
        if m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _BY_ID.get(int(m.param1))
            if name is None:
                res = M.MAV_RESULT_DENIED
            else:
                us = m.param2
                if us == -1:
                    self.interval_s[name] = math.inf
                elif us == 0:
                    self.interval_s[name] = 1.0 / self.config.default_rate_hz
                elif us > 0:
                    self.interval_s[name] = us * 1e-6
                self._next_t[name] = t_s
                res = M.MAV_RESULT_ACCEPTED
        elif m.command == M.MAV_CMD_REQUEST_MESSAGE:
            name = _BY_ID.get(int(m.param1))
            if name is None:
                res = M.MAV_RESULT_DENIED
            else:
                self._once.append(name)
                res = M.MAV_RESULT_ACCEPTED
        ack = self.mav.command_ack_encode(m.command, res, 0, 0, m.get_srcSystem(), m.get_srcComponent())
        return ack.pack(self.mav)

    def helm(self, t_s: float) -> HelmOrder:
        """The override in force at ``t_s`` (lapsed axes are None)."""
        to = self.config.override_timeout_s
        d = self._steer[0] if self._steer and t_s - self._steer[1] < to else None
        n = self._throttle[0] if self._throttle and t_s - self._throttle[1] < to else None
        return HelmOrder(d, n)

    # --- output --------------------------------------------------------------------------
    def step(self, t_s: float, s: TruthSample) -> list[bytes]:
        """Packets due at ``t_s`` for truth ``s``."""
        due = []
        for n in MSG_NAMES:
            if t_s + 1e-9 >= self._next_t[n] and math.isfinite(self.interval_s[n]):
                due.append(n)
                # next slot on the grid; after a stall skip missed slots instead of bursting
                nxt = self._next_t[n] + self.interval_s[n]
                self._next_t[n] = nxt if nxt > t_s else t_s + self.interval_s[n]
        for n in self._once:
            if n not in due:
                due.append(n)
        self._once.clear()
        return [self.message(n, s).pack(self.mav) for n in due]

    def message(self, name: str, s: TruthSample):
        """The pymavlink message ``name`` for truth ``s``."""
        c = self.config
        mav = self.mav
        boot_ms = int(round(s.t_s * 1000.0)) & 0xFFFFFFFF
        lat, lon = int(round(s.lat_deg * 1e7)), int(round(s.lon_deg * 1e7))
        hdg_deg = math.degrees(s.psi_rad) % 360.0
        sog = math.hypot(s.vn_mps, s.ve_mps)
        cog_cdeg = int(round(math.degrees(math.atan2(s.ve_mps, s.vn_mps)) % 360.0 * 100.0)) % 36000
        if name == "HEARTBEAT":
            return mav.heartbeat_encode(
                M.MAV_TYPE_SURFACE_BOAT, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
                | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
                0, M.MAV_STATE_ACTIVE, 3)  # custom_mode 0 = Rover MANUAL
        if name == "SYS_STATUS":
            sensors = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
                       | M.MAV_SYS_STATUS_AHRS)
            return mav.sys_status_encode(sensors, sensors, sensors, 100, c.battery_mv, -1, -1,
                                         0, 0, 0, 0, 0, 0)
        if name == "SYSTEM_TIME":
            return mav.system_time_encode(int(round((c.start_epoch_s + s.t_s) * 1e6)), boot_ms)
        if name == "GPS_RAW_INT":
            return mav.gps_raw_int_encode(
                int(round(s.t_s * 1e6)), M.GPS_FIX_TYPE_3D_FIX, lat, lon, 0, 90, 150,
                int(round(sog * 100.0)), cog_cdeg, 12)
        if name == "ATTITUDE":
            yaw = (s.psi_rad + math.pi) % (2.0 * math.pi) - math.pi
            return mav.attitude_encode(boot_ms, s.phi_rad, 0.0, yaw, s.p_radps, 0.0, s.r_radps)
        if name == "GLOBAL_POSITION_INT":
            return mav.global_position_int_encode(
                boot_ms, lat, lon, 0, 0, int(round(s.vn_mps * 100.0)),
                int(round(s.ve_mps * 100.0)), 0, int(round(hdg_deg * 100.0)) % 36000)
        if name == "VFR_HUD":
            thr = int(round(100.0 * s.n_c_rpm / c.rpm_full))
            return mav.vfr_hud_encode(sog, sog, int(round(hdg_deg)) % 360, max(-100, min(100, thr)),
                                      0.0, 0.0)
        if name == "SERVO_OUTPUT_RAW":
            pw = [0] * 16
            if c.skid_steer:   # ArduPilot skid steering: SERVOn_FUNCTION 73 (left) / 74 (right)
                port, stbd = skid_mix(s.delta_c_rad, s.n_c_rpm, c.steer_full_deg, c.rpm_full)
                pw[0], pw[2] = rpm_to_pwm(port, c.rpm_full), rpm_to_pwm(stbd, c.rpm_full)
            else:
                pw[0] = rudder_rad_to_pwm(s.delta_c_rad, c.steer_full_deg)
                pw[2] = rpm_to_pwm(s.n_c_rpm, c.rpm_full)
            return mav.servo_output_raw_encode(int(round(s.t_s * 1e6)) & 0xFFFFFFFF, 0, *pw)
        if name == "RPM":
            n2 = 0.0 if math.isnan(s.n2_rpm) else s.n2_rpm
            return mav.rpm_encode(s.n_rpm, n2)
        raise KeyError(name)


__all__ = ["RoverEmulator", "RoverConfig", "HelmOrder", "pwm_to_rudder_rad", "rudder_rad_to_pwm",
           "pwm_to_rpm", "rpm_to_pwm", "skid_mix", "skid_unmix", "MSG_NAMES"]
