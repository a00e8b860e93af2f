"""A MAVLink-only boat: the bridge's ArduPilot SITL JSON physics (the containership), driven by
a fake SITL whose autopilot steers a 10/10 zig-zag by steering PWM, and the companion on the
autopilot's MAVLink telemetry only (no NMEA, no Doppler log, no RPM sensor), with the default
configuration. What the fake SITL does, as a real ArduRover does (docs/protocols.md sec. 4-5):

- sends binary servo packets (``'<HHI16H'``) to the physics and reads its JSON state back;
- turns that state into its telemetry through the bridge's Rover MAVLink emulation
  (sim_bridge.io.rover_mavlink): ATTITUDE, GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD,
  SERVO_OUTPUT_RAW (its own PWM orders), SYSTEM_TIME, HEARTBEAT, 1 Hz until the companion's
  SET_MESSAGE_INTERVAL requests (built by the live companion's own function) raise them to
  10 Hz; no RPM message (a Rover SITL has no RPM sensor);
- the telemetry is packed to MAVLink 2 bytes and parsed back by pymavlink, as on a link.

Judged against the held-order truth (the physics' simulator forked at the prediction's start
instant with the present orders held, docs/design.md sec. 7b), after 12 L/U0 of warm-up.
"""

from __future__ import annotations

import functools
import math
import struct
import time

import numpy as np

from companion.app.config import Config
from companion.app.live import REQUESTED_MESSAGES, interval_request
from companion.core.events import PredictionEvent, StateEvent
from companion.core.geo import LocalFrame
from companion.core.mav import make_mav, mavlink
from companion.engine.pipeline import Pipeline
from companion.formats.truth import TruthSample
from companion.predict.predictor import Predictor
from sim_bridge.io.rover_mavlink import RoverConfig, RoverEmulator, pwm_to_rpm, pwm_to_rudder_rad
from sim_bridge.io.sitl_json import SitlJsonPhysics
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

L_M, U0_MPS = 175.0, 7.0
T_NDIM = L_M / U0_MPS              # 25 s
FRAME_HZ = 10                      # SIM_RATE_HZ of the fake SITL (one physics step per frame)
STEER_FULL_DEG = 20.0              # PWM 2000: the companion's default servo map
WARMUP_S = 12 * T_NDIM             # 300 s
T_END_S = WARMUP_S + 300.0
SCORE_EVERY_S = 5.0
HORIZON_S = 120.0
EPOCH_S = RoverConfig().start_epoch_s
PKT = struct.Struct("<HHI16H")


def _make_sim():
    return Simulator(SimConfig(model="nonlinear", rudder_limit_deg=STEER_FULL_DEG, step_s=1.0 / FRAME_HZ),
                     get_scenario("straight"))


class FakeSitl:
    """The autopilot side: servo packets out, JSON in, MAVLink telemetry out."""

    def __init__(self, core: SitlJsonPhysics) -> None:
        self.core = core
        t0 = core.sim.truth
        assert (t0.north_m, t0.east_m) == (0.0, 0.0)
        self.home = LocalFrame(t0.lat_deg, t0.lon_deg)
        self.rover = RoverEmulator(RoverConfig(steer_full_deg=STEER_FULL_DEG))
        self.frame = 0
        self.psi0: float | None = None
        self.order_deg = 10.0      # 10/10 zig-zag, first order to starboard
        self.pwm_throttle = 1500 + int(round(500 * 66.85 / 160.0))   # service rpm, rpm_full 160
        self.state: dict | None = None

    def _steering_pwm(self) -> int:
        if self.state is not None:
            psi = self.state["attitude"][2]
            if self.psi0 is None:
                self.psi0 = psi
            dev = math.degrees((psi - self.psi0 + math.pi) % (2 * math.pi) - math.pi)
            if self.order_deg > 0 and dev >= 10.0:
                self.order_deg = -10.0
            elif self.order_deg < 0 and dev <= -10.0:
                self.order_deg = 10.0
        return int(round(1500 + 500 * self.order_deg / STEER_FULL_DEG))

    def frame_step(self) -> list[bytes]:
        """One SITL frame: servo packet -> physics -> JSON -> telemetry packets due now."""
        import json
        self.frame += 1
        pwm = [0] * 16
        pwm[0], pwm[2] = self._steering_pwm(), self.pwm_throttle
        reply = self.core.handle(PKT.pack(18458, FRAME_HZ, self.frame, *pwm))
        j = self.state = json.loads(reply)
        n, e = j["position"][0], j["position"][1]
        lat, lon = self.home.to_latlon(n, e)
        vn, ve = j["velocity"][0], j["velocity"][1]
        nan = math.nan
        # what the autopilot knows: its EKF's attitude, rates, position, velocity; its own orders
        s = TruthSample(t_s=j["timestamp"], north_m=n, east_m=e, lat_deg=lat, lon_deg=lon,
                        u_mps=nan, v_mps=nan, p_radps=j["imu"]["gyro"][0], r_radps=j["imu"]["gyro"][2],
                        phi_rad=j["attitude"][0], psi_rad=j["attitude"][2], delta_rad=nan,
                        delta_c_rad=pwm_to_rudder_rad(pwm[0], STEER_FULL_DEG),
                        n_rpm=nan, n_c_rpm=pwm_to_rpm(pwm[2], 160.0), U_mps=math.hypot(vn, ve),
                        current_n_mps=0.0, current_e_mps=0.0, vn_mps=vn, ve_mps=ve)
        return self.rover.step(s.t_s, s)


def _parse(parser, data: bytes):
    return [m for m in (parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


@functools.cache
def run():
    core = SitlJsonPhysics(_make_sim, steer_full_deg=STEER_FULL_DEG, hold_s=0.0)
    sitl = FakeSitl(core)
    cfg = Config()
    cfg.links.clock = "source"          # the sender's clock: the run goes faster than real time
    pipe = Pipeline(cfg)
    from_sitl = mavlink.MAVLink(None)
    from_sitl.robust_parsing = True
    enc = make_mav(1, 191)
    requested = False
    forks: dict[int, Simulator] = {}
    preds, scored = [], []
    # the navigator's baseline from the same filtered state: the constant-turn-rate arc
    arc = Predictor(cfg.predict)
    last_state = None
    n_held = int(round(HORIZON_S * FRAME_HZ))
    t_wall = time.perf_counter()
    roll_max_deg = 0.0
    for _ in range(int(T_END_S * FRAME_HZ)):
        packets = sitl.frame_step()
        roll_max_deg = max(roll_max_deg, abs(math.degrees(core.sim.truth.phi_rad)))
        k = int(round(core.sim.truth.t_s * FRAME_HZ))
        if core.sim.truth.t_s >= WARMUP_S - 1.0:
            forks[k] = core.sim.fork()          # orders as they stand at this instant
            forks.pop(k - 3 * FRAME_HZ, None)   # a prediction starts < 1 s back
        for pkt in packets:
            for msg in _parse(from_sitl, pkt):
                for ev in pipe.feed_mavlink(msg, EPOCH_S + core.t_s):
                    if isinstance(ev, StateEvent):
                        last_state = ev.state
                        arc.observe(ev.state)
                    if not isinstance(ev, PredictionEvent):
                        continue
                    p = ev.prediction
                    t_phys = p.t - EPOCH_S
                    preds.append((t_phys, p.model == "model" and p.valid,
                                  max(p.max_roll_port_deg, p.max_roll_stbd_deg)))
                    kf = int(round(t_phys * FRAME_HZ))
                    fork = forks.get(kf)
                    if (fork is not None and abs(kf / FRAME_HZ - t_phys) < 1e-3 and t_phys >= WARMUP_S
                            and last_state is not None
                            and (not scored or t_phys >= scored[-1][0] + SCORE_EVERY_S - 1e-3)):
                        fork = fork.fork()
                        n, e, psi, phi = fork.advance_held(n_held)
                        pn, pe = sitl.home.to_ned(p.path[-1][1], p.path[-1][2])
                        q = arc.predict(last_state, None, pipe.current.estimate, predictor="ctrv")
                        an, ae = sitl.home.to_ned(q.path[-1][1], q.path[-1][2])
                        assert abs(q.path[-1][0] - p.path[-1][0]) < 1e-6     # the same horizon
                        scored.append((t_phys, math.hypot(pn - n[-1], pe - e[-1]), p.model == "model",
                                       math.hypot(an - n[-1], ae - e[-1]),
                                       abs(math.degrees(psi[-1] - psi[0]))))
        if not requested and pipe.mavlink.vehicle is not None:
            # what the live companion sends once it has seen the vehicle's HEARTBEAT
            for name in REQUESTED_MESSAGES:
                sitl.rover.receive(interval_request(enc, 1, name, 10.0).pack(enc), core.t_s)
            sitl.rover.interval_s["RPM"] = math.inf   # a Rover SITL has no RPM sensor
            requested = True
    return dict(preds=preds, scored=scored, pipe=pipe, roll_max_deg=roll_max_deg,
                wall_s=time.perf_counter() - t_wall)


def test_mavlink_only_sitl_zigzag_identifies_with_the_observer():
    r = run()
    pipe = r["pipe"]
    preds = [p for p in r["preds"] if p[0] >= WARMUP_S]
    assert len(preds) > 0.9 * (T_END_S - WARMUP_S)          # 1 Hz predictions throughout
    assert pipe.sway_source == "observer"                    # no transverse log on MAVLink
    assert pipe.prefilter.rejected.get("heading", 0) == 0
    share = sum(ok for _, ok, _ in preds) / len(preds)
    published = [ok for _, ok, _ in r["preds"]]
    changes = sum(a != b for a, b in zip(published, published[1:]))   # model <-> fallback
    run_nd = (r["preds"][-1][0] - r["preds"][0][0]) / T_NDIM
    err = [s[1] for s in r["scored"]]
    med = float(np.median(err)) if err else math.inf
    # the fleet bench's goal on instants whose held path turns more than 10 deg: the model's
    # median end-point error at most a third of the constant-turn-rate arc's
    turning = [s for s in r["scored"] if s[4] > 10.0]
    med_turn = float(np.median([s[1] for s in turning])) if turning else math.inf
    arc_turn = float(np.median([s[3] for s in turning])) if turning else math.nan
    figures = (f"model published on {share:.0%} of instants after 12 L/U0; {changes} usable changes in "
               f"{run_nd:.0f} L/U0; 120 s median end-point error {med:.1f} m = {med / L_M:.3f} L "
               f"({len(err)} scored); turning > 10 deg ({len(turning)}): model {med_turn:.1f} m, arc "
               f"{arc_turn:.1f} m; max roll published {max(m for _, ok, m in preds if ok):.1f} deg, "
               f"true {r['roll_max_deg']:.1f} deg; wall {r['wall_s']:.0f} s")
    print(figures)
    assert share >= 0.8, figures
    assert changes <= max(1, run_nd / 10.0), figures
    assert med <= 0.1 * L_M, figures
    assert len(turning) >= 10 and med_turn <= arc_turn / 3.0, figures
    assert all(m <= 2.0 * r["roll_max_deg"] for t, ok, m in preds if ok), figures
    # MAVLink carries the steering servo's order, not the rudder angle: the pre-filter's
    # steering-gear model gives the rudder (docs/design.md sec. 3b)
    assert pipe.prefilter.status()["rudder"] == "order"


def test_mavlink_only_sitl_never_publishes_twice_the_largest_roll():
    """Over the whole run (a young model included): a published max roll is either within
    twice the largest roll the ship reached, or unknown (NaN: the prediction left the ship's
    envelope, companion/predict); after the warm-up it is always known."""
    r = run()
    published = [(t, m) for t, ok, m in r["preds"] if ok]
    known = [m for _, m in published if math.isfinite(m)]
    assert known and max(known) <= 2.0 * r["roll_max_deg"], (max(known), r["roll_max_deg"])
    assert all(math.isfinite(m) for t, m in published if t >= WARMUP_S)
