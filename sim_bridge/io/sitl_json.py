"""ArduPilot SITL JSON physics backend (docs/protocols.md sec. 4.2 and 5): any ship of the
fleet (``--ship``, default the containership) as the physics of a real ``ardurover --model JSON``.

SITL sends binary servo packets ``'<HHI16H'`` (magic 18458; 32 channels ``'<HHI32H'``,
magic 29569) to UDP 9002; we answer each new frame with one compact JSON state (no spaces,
leading and trailing newline, ``velocity`` before anything named ``velocity_*``). Servo 1 ->
rudder order, servo 3 -> shaft order (the same PWM map as rover_mavlink; PWM 2000 = the
ship's rudder limit); a rudder-less ship (skid steering, SERVO1_FUNCTION 73 / SERVO3_FUNCTION
74) takes servo 1 / 3 as the left / right throttle. Physics time
advances 1/frame_rate per new frame; the simulator is stepped whenever physics time has
passed its next step (so with ``--step`` = 1/SIM_RATE_HZ it is exactly one step per frame;
with a coarser step the state is held between steps - the containership's time constants
are tens of seconds). A repeated frame_count gets the previous reply again (SITL re-sends
when a reply was lost); a smaller one means SITL restarted: the physics resets.

EKF caveat (sec. 5): ArduPilot's EKF will not take GPS from a disarmed vehicle that is
already moving, and the containership cannot start from rest. ``hold_s`` keeps the ship
still at its start (zero velocity, physics frozen) for that long so the EKF can align
(it uses GPS after ~40 s); after it the ship sails from its initial state.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import socket
import struct
import sys
from collections.abc import Callable
from dataclasses import dataclass

from sim_bridge.io.rover_mavlink import pwm_to_rpm, pwm_to_rudder_rad, skid_unmix

log = logging.getLogger(__name__)

MAGIC_16 = 18458
MAGIC_32 = 29569
PKT_16 = struct.Struct("<HHI16H")   # 40 bytes
PKT_32 = struct.Struct("<HHI32H")   # 72 bytes
G_MPS2 = 9.80665


@dataclass(frozen=True)
class ServoPacket:
    frame_rate_hz: int
    frame_count: int
    pwm: tuple[int, ...]


def parse_servo_packet(data: bytes) -> ServoPacket | None:
    """Decode a SITL servo packet; None if it is not one (wrong size or magic)."""
    if len(data) == PKT_16.size:
        magic, rate, count, *pwm = PKT_16.unpack(data)
        ok = magic == MAGIC_16
    elif len(data) == PKT_32.size:
        magic, rate, count, *pwm = PKT_32.unpack(data)
        ok = magic == MAGIC_32
    else:
        return None
    return ServoPacket(rate, count, tuple(pwm)) if ok and rate > 0 else None


def state_json(t_s: float, s, hold: bool = False) -> bytes:
    """The JSON reply for truth ``s`` at physics time ``t_s`` (compact, newline-framed).

    accel_body is the specific force in body FRD: kinematic acceleration (udot - r v,
    vdot + r u, p v) minus gravity in body axes (0, g sin phi, g cos phi) - so a level ship
    at rest reads (0, 0, -g)."""
    if hold:
        u = v = p = r = ud = vd = vn = ve = 0.0
    else:
        u, v, p, r = s.u_mps, s.v_mps, s.p_radps, s.r_radps
        ud, vd, vn, ve = s.udot_mps2, s.vdot_mps2, s.vn_mps, s.ve_mps
    phi = s.phi_rad
    yaw = (s.psi_rad + math.pi) % (2.0 * math.pi) - math.pi
    acc = (ud - r * v, vd + r * u - G_MPS2 * math.sin(phi), p * v - G_MPS2 * math.cos(phi))

    def num(x: float) -> float:
        return round(float(x), 6) if math.isfinite(x) else 0.0  # SITL cannot parse NaN

    obj = {
        "timestamp": round(t_s, 6),
        "imu": {"gyro": [num(p), 0.0, num(r)], "accel_body": [num(a) for a in acc]},
        "position": [num(s.north_m), num(s.east_m), 0.0],
        "attitude": [num(phi), 0.0, num(yaw)],
        "velocity": [num(vn), num(ve), 0.0],
    }
    return ("\n" + json.dumps(obj, separators=(",", ":")) + "\n").encode("ascii")


class SitlJsonPhysics:
    """Sans-I/O core: ``handle(datagram) -> reply bytes or None``."""

    def __init__(self, make_sim: Callable[[], object], steer_full_deg: float | None = None,
                 rpm_full: float | None = None, hold_s: float = 0.0, min_rpm: float | None = None) -> None:
        self._make_sim = make_sim
        self.sim = sim = make_sim()
        # PWM 2000 = the ship's rudder limit and top shaft speed unless told otherwise
        self.steer_full_deg = steer_full_deg or sim.cfg.rudder_limit_deg
        self.rpm_full = rpm_full or sim.ship.n_max_rpm
        self.hold_s = hold_s
        self.skid = sim.rudderless   # SERVO1 / SERVO3 = ThrottleLeft / ThrottleRight
        if min_rpm is None:  # container.m / MMG cannot run at n <= 0: throttle idle = 15 % n0
            min_rpm = sim.cfg.min_rpm if sim.cfg.min_rpm < 0 else max(sim.cfg.min_rpm, 0.15 * sim.n0_rpm)
        self.min_rpm = min_rpm
        self.sim_errors = 0
        self.t_s = 0.0
        self._last_count: int | None = None
        self._last_reply: bytes | None = None
        self.frames = 0
        self.resets = 0
        self.bad_packets = 0
        self.duplicates = 0

    def reset(self) -> None:
        self.sim = self._make_sim()
        self.t_s = 0.0
        self._last_count = None
        self._last_reply = None
        self.resets += 1

    def handle(self, data: bytes) -> bytes | None:
        pkt = parse_servo_packet(data)
        if pkt is None:
            self.bad_packets += 1
            return None
        if self._last_count is not None:
            if pkt.frame_count == self._last_count:
                self.duplicates += 1
                return self._last_reply
            if pkt.frame_count < self._last_count:
                log.info("SITL frame count went back (%d -> %d): physics reset",
                         self._last_count, pkt.frame_count)
                self.reset()
        self._last_count = pkt.frame_count
        self.frames += 1
        dt = 1.0 / pkt.frame_rate_hz
        hold = self.t_s < self.hold_s
        pwm1, pwm3 = pkt.pwm[0], pkt.pwm[2]
        if self.skid and pwm1 > 0 and pwm3 > 0:
            dc, nc = skid_unmix(pwm_to_rpm(pwm1, self.rpm_full), pwm_to_rpm(pwm3, self.rpm_full),
                                self.steer_full_deg, self.rpm_full)
            self.sim.set_helm(delta_c_rad=dc, n_c_rpm=max(self.min_rpm, nc))
        elif not self.skid and (pwm1 > 0 or pwm3 > 0):  # 0 = channel not output yet (SITL booting)
            self.sim.set_helm(
                delta_c_rad=pwm_to_rudder_rad(pwm1, self.steer_full_deg) if pwm1 > 0 else None,
                n_c_rpm=max(self.min_rpm, pwm_to_rpm(pwm3, self.rpm_full)) if pwm3 > 0 else None)
        self.t_s += dt
        if not hold:
            h = self.sim.h
            # step while the sim's next sample time is not past the physics clock
            try:
                while self.sim.truth.t_s + h <= self.t_s - self.hold_s + 1e-9:
                    self.sim.step()
            except (RuntimeError, ValueError) as e:  # e.g. the ship stopped: freeze, keep answering
                self.sim_errors += 1
                if self.sim_errors == 1 or self.sim_errors % 10000 == 0:
                    log.warning("physics frozen at t = %.2f s: %s (%d frames)", self.t_s, e, self.sim_errors)
        self._last_reply = state_json(self.t_s, self.sim.truth, hold=hold)
        return self._last_reply


def serve(core: SitlJsonPhysics, host: str = "0.0.0.0", port: int = 9002,
          max_frames: int | None = None, idle_timeout_s: float | None = None,
          sock: socket.socket | None = None) -> int:
    """Thin UDP loop: reply to the sender of each servo packet (``sock``: an already bound
    socket to use instead, e.g. bound to port 0 in tests)."""
    if sock is None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
    sock.settimeout(1.0 if idle_timeout_s is None else min(1.0, idle_timeout_s))
    idle = 0.0
    try:
        while max_frames is None or core.frames < max_frames:
            try:
                data, peer = sock.recvfrom(2048)
            except TimeoutError:
                idle += sock.gettimeout()
                if idle_timeout_s is not None and idle >= idle_timeout_s:
                    break
                continue
            idle = 0.0
            reply = core.handle(data)
            if reply is not None:
                try:
                    sock.sendto(reply, peer)
                except OSError as e:
                    log.warning("reply to %s failed: %s", peer, e)
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
    return 0


def _run(args: argparse.Namespace) -> int:
    # the autopilot steers through the servos: the scenario only sets the start (default straight)
    if getattr(args, "scenario", None) is None and not getattr(args, "schedule", None):
        args.scenario = "straight"
    if getattr(args, "rudder_limit", None) is None and getattr(args, "ship", "containership") == "containership":
        args.rudder_limit = 20.0   # PWM 2000 = 20 deg = the companion's default servo map
    try:
        from sim_bridge import cli
        build = cli.build_simulator
        build(args)  # validate options once, with a clear error
    except Exception as e:  # noqa: BLE001 - any option error becomes one line, no traceback
        if isinstance(e, SystemExit) and not isinstance(e.code, str):
            raise
        print(f"sim-bridge ardupilot-json: error: {e}", file=sys.stderr)
        return 2
    core = SitlJsonPhysics(lambda: build(args), steer_full_deg=args.steer_full_deg,
                           rpm_full=args.rpm_full, hold_s=args.hold_s)
    try:
        return serve(core, args.host, args.port)
    except OSError as e:
        print(f"sim-bridge ardupilot-json: error: cannot listen on UDP {args.host}:{args.port} ({e}); "
              "pick a free port with --port", file=sys.stderr)
        return 2


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``ardupilot-json``. Simulator options come from the ``run`` parser's
    builder: if sim_bridge.cli exposes ``add_sim_arguments`` it is used here too."""
    p = subparsers.add_parser("ardupilot-json", help="serve ArduPilot SITL JSON physics (UDP 9002)")
    p.add_argument("--host", default="0.0.0.0", help="address to bind (default 0.0.0.0)")
    p.add_argument("--port", type=int, default=9002, help="UDP port to listen on (default 9002)")
    p.add_argument("--steer-full-deg", type=float, metavar="DEG",
                   help="rudder order at servo1 PWM 2000 (default: the ship's rudder limit; the "
                        "containership runs with a 20 deg limit here, the companion's default map)")
    p.add_argument("--rpm-full", type=float, metavar="RPM",
                   help="shaft order at servo3 PWM 2000 (default: the ship's top rpm, 160 for the "
                        "containership); rudder-less ships: SERVO1/SERVO3 = left/right throttle")
    p.add_argument("--hold-s", type=float, default=60.0, metavar="S",
                   help="hold the ship still this long so ArduPilot's EKF aligns (default 60)")
    try:
        from sim_bridge import cli
        add_sim = getattr(cli, "add_sim_arguments", None)
        if add_sim is not None:
            add_sim(p)
    except ImportError:
        pass
    p.set_defaults(func=_run)
    return p
