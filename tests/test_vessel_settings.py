"""Settings for any vessel: scale-free defaults, Doppler-log detection, servo maps for rudder
and skid-steer boats, the vessel identity of the model file (docs/design.md sec. 3b)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from companion.app.config import Config, ShipConfig, vessel_identity
from companion.core.events import StateEvent, StatusEvent
from companion.core.mav import make_mav, mavlink
from companion.core.measurements import Kind
from companion.core.scale import ShipScale
from companion.core.units import DEG
from companion.engine.pipeline import Pipeline
from companion.filter.current import CurrentConfig
from companion.filter.observer import ObserverConfig
from companion.filter.prefilter import PreFilterConfig
from companion.inputs.mavlink import MavlinkConfig, MavlinkDecoder, ServoMap
from sim_bridge.io.nmea_out import NmeaRenderer
from sim_bridge.io.sensors import SensorSuite
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def test_containership_keeps_its_tuned_figures_and_froude_scaling_is_exact():
    pf = PreFilterConfig().resolved(ShipScale())
    assert pf.heading_jerk_psd == pytest.approx((0.02 * DEG) ** 2, rel=1e-12)
    assert pf.position_acc_psd == pytest.approx(0.02, rel=1e-12)
    assert pf.rate_valid_std_radps == pytest.approx(0.5 * DEG, rel=1e-12)
    assert pf.cog_min_speed_mps == pytest.approx(0.2, rel=1e-12)
    ob = ObserverConfig().resolved(ShipScale())
    assert ob.q_sway_model_mps_per_sqrt_s == pytest.approx(0.015) and ob.sway_decay_tc_s == pytest.approx(30.0)
    cu = CurrentConfig().resolved(ShipScale())
    assert cu.gate_timeout_s == pytest.approx(120.0) and cu.max_turn_rate_degps == pytest.approx(0.1)
    # Froude scale 1:50: lengths x s, times and speeds x sqrt(s); every derived figure follows
    s = 1.0 / 50.0
    big, small = ShipScale(175.0, 7.0), ShipScale(175.0 * s, 7.0 * math.sqrt(s))
    a, b = PreFilterConfig().resolved(big), PreFilterConfig().resolved(small)
    assert b.heading_jerk_psd == pytest.approx(a.heading_jerk_psd / s ** 2.5)      # rad^2/s^5
    assert b.position_acc_psd == pytest.approx(a.position_acc_psd * s / s ** 1.5)  # (m/s^2)^2 s
    assert b.rate_valid_std_radps == pytest.approx(a.rate_valid_std_radps / math.sqrt(s))
    assert b.cog_min_speed_mps == pytest.approx(a.cog_min_speed_mps * math.sqrt(s))
    c2 = CurrentConfig().resolved(small)
    assert c2.lowpass_tau_s == pytest.approx(20.0 * math.sqrt(s))
    # sensor properties stay absolute
    assert b.heading_std_rad == a.heading_std_rad and b.position_std_m == a.position_std_m
    assert b.stale_s == a.stale_s
    # a figure set by the user wins over the rule
    assert PreFilterConfig(heading_jerk_psd=1.0).resolved(small).heading_jerk_psd == 1.0


def _nmea_states(with_vbw_until_s: float, t_end_s: float = 120.0):
    """The containership's NMEA sensors; the Doppler log (VBW) stops at ``with_vbw_until_s``."""
    sim = Simulator(SimConfig(step_s=0.1), get_scenario("zigzag10"))
    suite, ren = SensorSuite(), NmeaRenderer()
    lines = []
    for tr in sim.run(t_end_s):
        for r in suite.sample(tr):
            for line in ren.render(r, 1.7e9 + r.t_s):
                if line[3:6] == "VBW" and r.t_s >= with_vbw_until_s:
                    continue
                lines.append((r.t_s, line))
    return lines


def test_sway_from_the_doppler_log_while_seen_then_from_the_observer():
    pipe = Pipeline(Config())
    assert ShipConfig().doppler_log is None  # detected, not assumed
    said, sources = [], []
    for t, line in _nmea_states(with_vbw_until_s=60.0):
        for e in pipe.feed_nmea(line, t):
            if isinstance(e, StatusEvent) and "sway" in e.text:
                said.append((e.t_s, e.text))
            if isinstance(e, StateEvent):
                sources.append((e.t_s, pipe.sway_source, pipe.current.estimate.mode))
    assert [text for _, text in said] == ["PRED: sway from the Doppler log",
                                          "PRED: no transverse log, sway from the observer"]
    # the log's staleness (3.5 s) and the hysteresis (0.4 L/U0 = 10 s) after it stops, the
    # observer takes over
    assert 59.0 + 3.5 + 10.0 - 0.5 < said[1][0] < 60.0 + 3.5 + 10.0 + 0.5   # last VBW at 59 s (1 Hz)
    assert all(src == "log" and mode == "doppler" for t, src, mode in sources if 5.0 < t < 60.0)
    assert all(src == "observer" and mode == "observer" for t, src, mode in sources if t > 75.0)
    assert pipe.status()["sway"] == "observer"
    # doppler_log = false: the log's transverse speed is never used
    pipe2 = Pipeline(dataclasses.replace(Config(), ship=ShipConfig(doppler_log=False)))
    for t, line in _nmea_states(with_vbw_until_s=1e9, t_end_s=30.0):
        pipe2.feed_nmea(line, t)
    assert pipe2.sway_source == "observer" and pipe2.current.estimate.mode == "observer"


def _servo_msg(mav, pwm1, pwm3):
    pw = [0] * 16
    pw[0], pw[2] = pwm1, pwm3
    return mav.servo_output_raw_encode(0, 0, *pw)


def _param(mav, name, value):
    return mav.param_value_encode(name.encode(), float(value), mavlink.MAV_PARAM_TYPE_REAL32, 20, 0)


def _decode(dec, msg):
    m = make_mav(1, 1)
    return dec.decode(mavlink.MAVLink(None).decode(bytearray(msg.pack(m))), 1.0)


def test_servo_map_rudder_and_skid_steering():
    mav = make_mav(1, 1)
    dec = MavlinkDecoder()
    assert dec.steering_mode == "rudder"
    out = _decode(dec, _servo_msg(mav, 2000, 1750))
    assert [(m.kind, m.index) for m in out] == [(Kind.RUDDER_ORDER, 0), (Kind.SHAFT_RPM, 0)]
    assert out[0].value == pytest.approx(20.0 * DEG) and out[1].value == pytest.approx(80.0)
    # the autopilot says SERVO1 = ThrottleLeft (73), SERVO3 = ThrottleRight (74): skid steer
    for name, v in (("SERVO1_FUNCTION", 73), ("SERVO3_FUNCTION", 74), ("SERVO2_FUNCTION", 0)):
        _decode(dec, _param(mav, name, v))
    assert dec.steering_mode == "skid"
    out = _decode(dec, _servo_msg(mav, 1750, 1250))   # port ahead, stbd astern: turning to stbd
    out = [m for m in out if m.kind == Kind.SHAFT_RPM]   # (and the same as SHAFT_ORDER)
    assert [(m.kind, m.index) for m in out] == [(Kind.SHAFT_RPM, 2), (Kind.SHAFT_RPM, 1)]  # NMEA numbers
    assert [m.value for m in out] == pytest.approx([80.0, -80.0])
    # configured, no parameters needed; other channels
    dec2 = MavlinkDecoder(MavlinkConfig(servo=ServoMap(steering="skid", left_channel=2, right_channel=4)))
    pw = [0] * 16
    pw[1], pw[3] = 1000, 2000
    out = _decode(dec2, mav.servo_output_raw_encode(0, 0, *pw))
    assert [m.value for m in out if m.kind == Kind.SHAFT_RPM] == pytest.approx([-160.0, 160.0])
    # "rudder" ignores the parameters
    dec3 = MavlinkDecoder(MavlinkConfig(servo=ServoMap(steering="rudder")))
    for name, v in (("SERVO1_FUNCTION", 73), ("SERVO3_FUNCTION", 74)):
        _decode(dec3, _param(mav, name, v))
    assert dec3.steering_mode == "rudder"
    with pytest.raises(ValueError):
        ServoMap(steering="tank")


def test_vessel_identity_tells_vessels_apart():
    base = Config()
    ident = vessel_identity(base)
    assert ident.startswith("containership-") and ident == vessel_identity(Config())
    boat = dataclasses.replace(base, ship=ShipConfig(name="containership", length_m=2.0, u0_mps=1.5))
    assert vessel_identity(boat) != ident                     # same name, another hull
    assert vessel_identity(base, 1) != vessel_identity(base, 2) and "sys1" in vessel_identity(base, 1)
    skid = dataclasses.replace(base, mavlink_in=MavlinkConfig(servo=ServoMap(steering="skid")))
    assert vessel_identity(skid) != ident
    odd = dataclasses.replace(base, ship=ShipConfig(name="../my boat"))
    assert "/" not in vessel_identity(odd) and " " not in vessel_identity(odd)


def test_small_craft_over_mavlink_is_not_gated_out():
    """The Otter USV (2 m, 1.5 m/s: L/U0 = 1.3 s) steered by differential thrust in a 20/20
    zig-zag, its truth through the bridge's Rover MAVLink emulation (skid steer): with its own
    [ship] no heading, rate or position is rejected; with the containership's [ship] the same
    stream is gated (the motorboat's "lost: heading" of the issue's SITL run)."""
    from sim_bridge.io.rover_mavlink import RoverConfig, RoverEmulator
    from sim_bridge.ships.registry import get_ship

    sp = get_ship("otter")
    truth = Simulator(SimConfig(ship="otter"), get_scenario("zigzag20", sp.time_s)).run(30 * sp.time_s)

    def run(length_m, u0_mps):
        cfg = Config()
        cfg.ship = ShipConfig(name="otter", length_m=length_m, u0_mps=u0_mps)
        cfg.links.clock = "source"
        # the emulation does not answer PARAM_REQUEST_READ: say how the boat steers
        cfg.mavlink_in.servo = ServoMap(steering="skid")
        pipe = Pipeline(cfg)
        emu = RoverEmulator(RoverConfig(default_rate_hz=10.0, skid_steer=True,
                                        steer_full_deg=sp.rudder_limit_deg, rpm_full=sp.n_max_rpm))
        parser = make_mav(255, 190)
        events = []
        for s in truth:
            for pkt in emu.step(s.t_s, s):
                for msg in parser.parse_buffer(pkt) or []:
                    events += pipe.feed_mavlink(msg, s.t_s)
        states = [e.state for e in events if isinstance(e, StateEvent)]
        return pipe, states, [e for e in events if isinstance(e, StatusEvent) and "lost" in e.text]

    pipe, states, lost = run(sp.length_m, sp.u0_mps)
    assert len(states) > 150 and not lost
    assert pipe.prefilter.rejected == {}
    assert all(s.ok("psi_rad", "r_radps", "lat_deg", "vn_mps") for s in states[10:])
    assert pipe.status()["sway"] == "observer"
    # differential thrust: two shaft speeds (port, stbd), no rudder
    assert all(len(s.shafts_rpm) == 2 and not s.ok("delta_rad") for s in states[10:])
    assert any(abs(s.shafts_rpm[0] - s.shafts_rpm[1]) > 100.0 for s in states)
    big, _, _ = run(175.0, 7.0)
    assert sum(big.prefilter.rejected.values()) > 20


class _FakeLinks:
    """LiveLinks' interface: one autopilot link that delivers queued items once."""

    def __init__(self, items):
        self.items = list(items)
        self.autopilot = object()
        self.to_autopilot, self.to_outputs = [], []

    def wait(self, timeout_s):
        out, self.items = self.items, []
        return out

    def send_autopilot(self, pkt):
        self.to_autopilot.append(pkt)

    def send_outputs(self, pkt):
        self.to_outputs.append(pkt)

    def send_nmea(self, lines):
        pass


@pytest.mark.parametrize("links_sysid", [0, 42])
def test_rate_requests_go_to_the_vehicle_whatever_links_sysid(tmp_path, links_sysid):
    from companion.app.live import LiveSession, StatusLine
    from companion.app.live_links import Input
    from companion.engine.sinks import Sinks
    from companion.io.recording import Recorder

    cfg = Config()
    cfg.links.sysid = links_sysid
    veh = make_mav(7, 1)
    hb = mavlink.MAVLink(None).decode(bytearray(veh.heartbeat_encode(
        mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4).pack(veh)))
    links = _FakeLinks([Input(100.0, "mavlink", 0, hb)])
    sysid = links_sysid or 1
    session = LiveSession(cfg, Pipeline(cfg), links, Sinks(cfg.outputs, sysid=sysid),
                          Recorder(None, None, sysid=sysid), tmp_path / "m.json", StatusLine(True),
                          clock=lambda: 100.0)
    session.step()
    parser = mavlink.MAVLink(None)
    sent = [m for p in links.to_autopilot for m in (parser.parse_buffer(p) or [])]
    cmds = [m for m in sent if m.get_type() == "COMMAND_LONG"]
    assert len(cmds) == 7 and all(m.target_system == 7 for m in cmds)
    assert {m.command for m in cmds} == {mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    params = [m for m in sent if m.get_type() == "PARAM_REQUEST_READ"]
    assert sorted(m.param_id for m in params) == ["SERVO1_FUNCTION", "SERVO2_FUNCTION",
                                                  "SERVO3_FUNCTION", "SERVO4_FUNCTION"]
    assert {m.get_srcSystem() for m in cmds} == {links_sysid or 7}   # ours: as configured, else the vehicle's
    to_gcs = [m.get_type() for p in links.to_outputs for m in (parser.parse_buffer(p) or [])]
    assert "HEARTBEAT" in to_gcs and not {"COMMAND_LONG", "PARAM_REQUEST_READ"} & set(to_gcs)


def test_example_config_shows_the_derived_settings_and_loads_back():
    import tomllib

    from companion.app.config import example_toml
    from companion.app.configload import from_dict

    text = example_toml()
    assert "# heading_jerk_psd = 1.21847e-07   # (from [ship])" in text   # (0.02 deg/s^3)^2 s
    assert "[mavlink_in.servo]" in text and 'steering = "auto"' in text
    cfg = from_dict(Config, tomllib.loads(text))
    assert cfg.prefilter.heading_jerk_psd is None       # still derived when loaded back
    assert cfg == dataclasses.replace(Config(), prefilter=cfg.prefilter) and cfg.prefilter.hold_back_s == 0.2
