"""Differential thrust as the steering input of a rudderless boat steered by two shafts
(ArduPilot skid steer; the simulator's Otter USV): the two shaft speeds from NMEA RPM and
from MAVLink, the steering input the pre-filter forms from them (analytic), and on the
simulated Otter the identified model against the constant-turn-rate arc, both scored on the
held-order truth (docs/design.md sec. 2; README "Vessel types")."""

from __future__ import annotations

import math

import pytest

from companion.core.mav import make_mav, mavlink
from companion.core.measurements import Kind, Measurement
from companion.filter.prefilter import PreFilter, PreFilterConfig, diff_thrust
from companion.inputs.mavlink import MavlinkConfig, MavlinkDecoder, ServoMap
from companion.inputs.nmea import NmeaParser
from sim_bridge.io.nmea_out import sentence


def _states(measurements, t_end_s):
    pf = PreFilter(PreFilterConfig())
    for m in measurements:
        pf.add(m)
    return pf, pf.poll(t_end_s)


def _nn(n):
    return n * abs(n)


def test_nmea_rpm_shafts_give_the_differential_thrust():
    """$ERRPM shaft 1 (stbd) and 2 (port): (port n|n| - stbd n|n|) / sum n^2."""
    p = NmeaParser()
    ms = []
    for k in range(11):
        t = 0.1 * k
        for line in (sentence("ER", "RPM", ["S", "1", "600.0", "", "A"]),
                     sentence("ER", "RPM", ["S", "2", "-800.0", "", "A"])):
            ms += p.parse(line, t)
    assert sorted({(m.kind, m.index, m.values[0]) for m in ms}) == [
        (Kind.SHAFT_RPM, 1, 600.0), (Kind.SHAFT_RPM, 2, -800.0)]
    pf, states = _states(ms, 1.0)
    s = states[-1]
    want = (_nn(-800.0) - _nn(600.0)) / (800.0 ** 2 + 600.0 ** 2)   # port astern: to port
    assert s.steering == "diff_thrust" and s.ok("diff_thrust")
    assert s.diff_thrust == pytest.approx(want) and s.steer == pytest.approx(want) and want == -1.0
    assert s.delta_sq_rad2 == pytest.approx(want * want) and not s.ok("delta_rad")
    assert s.n_abs_n_rpm2 == pytest.approx(_nn(600.0) + _nn(-800.0))   # the surge's sum thrust
    assert pf.status()["steering"] == "differential thrust"


def test_analytic_values_and_what_is_not_a_steering_input():
    d = diff_thrust([(1, (0.0, (600.0,))), (2, (0.0, (800.0,)))])
    assert d == pytest.approx((640000.0 - 360000.0) / 1e6)           # port faster: + (to stbd)
    assert diff_thrust([(1, (0.0, (0.0,))), (2, (0.0, (0.0,)))]) == 0.0   # stopped: no moment
    assert math.isnan(diff_thrust([(0, (0.0, (600.0,)))]))              # one centre-line shaft
    assert math.isnan(diff_thrust([(1, (0.0, (600.0,))), (3, (0.0, (600.0,)))]))  # stbd only
    # triple screw: the centre shaft adds to the thrust, not to the moment
    d3 = diff_thrust([(0, (0.0, (500.0,))), (1, (0.0, (400.0,))), (2, (0.0, (600.0,)))])
    assert d3 == pytest.approx((360000.0 - 160000.0) / (250000.0 + 160000.0 + 360000.0))
    # the rudder steers a twin-screw ship with rudders: no differential-thrust input then
    ms = [Measurement(0.1 * k, Kind.SHAFT_RPM, (n,), "nmea0:RPM", i)
          for k in range(11) for i, n in ((1, 60.0), (2, 70.0))]
    ms += [Measurement(0.1 * k, Kind.RUDDER, (0.05,), "nmea0:RSA", 0) for k in range(11)]
    _, states = _states(ms, 1.0)
    s = states[-1]
    assert s.steering == "rudder" and s.steer == pytest.approx(0.05) and not s.ok("diff_thrust")
    # ... nor once the rudder sensor has gone stale (the input kind never changes silently)
    ms2 = ms + [Measurement(1.0 + 0.1 * k, Kind.SHAFT_RPM, (n,), "nmea0:RPM", i)
                for k in range(1, 40) for i, n in ((1, 60.0), (2, 70.0))]
    _, states = _states(sorted(ms2, key=lambda m: m.t_s), 4.9)
    assert states[-1].steering == "" and math.isnan(states[-1].steer)


def _decode(dec, msg):
    return dec.decode(mavlink.MAVLink(None).decode(bytearray(msg.pack(make_mav(1, 1)))), 1.0)


def test_mavlink_skid_steer_servo_outputs_and_rpm_give_both_shafts():
    """ArduPilot skid steer: SERVO1 = ThrottleLeft (73), SERVO3 = ThrottleRight (74) in
    SERVO_OUTPUT_RAW, numbered as NMEA shafts (port 2, stbd 1); the RPM message's rpm1/rpm2
    are stbd/port on such a boat."""
    mav = make_mav(1, 1)
    dec = MavlinkDecoder(MavlinkConfig(servo=ServoMap(steering="skid", rpm_max=160.0)))
    pw = [0] * 16
    pw[0], pw[2] = 1750, 1375            # left (port) +80 rpm, right (stbd) -40 rpm
    out = _decode(dec, mav.servo_output_raw_encode(0, 0, *pw))
    # the servo outputs are the ESCs' orders, and the shaft speeds while nothing reports those
    assert [(m.kind, m.index) for m in out] == [(Kind.SHAFT_RPM, 2), (Kind.SHAFT_ORDER, 2),
                                                (Kind.SHAFT_RPM, 1), (Kind.SHAFT_ORDER, 1)]
    assert [m.values[0] for m in out] == pytest.approx([80.0, 80.0, -40.0, -40.0])
    ms = [m._replace(t_s=0.1 * k) for k in range(11) for m in out]
    _, states = _states(ms, 1.0)
    want = (6400.0 + 1600.0) / (6400.0 + 1600.0)
    assert states[-1].diff_thrust == pytest.approx(want) and states[-1].diff_thrust_order == pytest.approx(want)
    assert states[-1].n_order_rpm == pytest.approx(20.0)
    # with the actual speeds from the RPM message (ranked first), the order stays the servos'
    rpm_ms = [Measurement(0.1 * k, Kind.SHAFT_RPM, (n,), "mav:RPM", i) for k in range(11)
              for i, n in ((1, 10.0), (2, 30.0))]
    _, states = _states(sorted(ms + rpm_ms, key=lambda m: m.t_s), 1.0)
    assert states[-1].diff_thrust == pytest.approx((900.0 - 100.0) / 1000.0)
    assert states[-1].diff_thrust_order == pytest.approx(want)
    rpm = _decode(dec, mav.rpm_encode(690.0, 710.0))
    assert [(m.index, m.values[0]) for m in rpm] == [(1, 690.0), (2, 710.0)]
    # a rudder boat keeps rpm1 on shaft 0
    assert [m.index for m in _decode(MavlinkDecoder(), mav.rpm_encode(60.0, 0.0))] == [0]
    # outside values are validated: an absurd shaft speed is refused, not used
    bad = [Measurement(0.1 * k, Kind.SHAFT_RPM, (1e6 if i == 1 else 700.0,), "mav:RPM", i)
           for k in range(11) for i in (1, 2)]
    pf, states = _states(bad, 1.0)
    assert not states[-1].ok("diff_thrust") and pf.rejected.get(Kind.SHAFT_RPM, 0) > 0


def _otter_run(scenario: str, duration_units: float = 30.0, every_units: float = 0.75):
    """The simulated Otter through noise-free measurements at 20 Hz (gyro, roll, two-axis log,
    GPS, the two shaft speeds), the pre-filter, identification and prediction with the default
    settings and only L, U0; at each scored instant after 12 L/U0 the model and the
    constant-turn-rate arc from the same state against the held-order truth (4.8 L/U0).
    Returns (model errors, arc errors) at the horizon (m), the identifier and the last state."""
    import dataclasses

    from companion.core.scale import ShipScale
    from companion.ident.identify import IdentConfig, Identifier
    from companion.predict.predictor import PredictConfig, Predictor
    from sim_bridge.sim.manoeuvres import get_scenario
    from sim_bridge.sim.simulator import SimConfig, Simulator

    sim = Simulator(SimConfig(ship="otter"), None)
    sp = sim.ship
    T, L, U0 = sp.time_s, sp.length_m, sp.u0_mps
    sim = Simulator(SimConfig(ship="otter"), get_scenario(scenario, T))
    pf = PreFilter(PreFilterConfig(origin_lat_deg=sim.truth.lat_deg, origin_lon_deg=sim.truth.lon_deg),
                   ShipScale(L, U0))
    ident = Identifier(IdentConfig(length_m=L, u0_mps=U0, h_s=pf.h_s))
    horizon = 4.8 * T
    pred = Predictor(PredictConfig(horizon_s=horizon, track_every_s=horizon / 48, length_m=L, u0_mps=U0))
    every = max(1, int(round(pf.h_s / sim.h)))   # the estimator may step finer than the simulator
    n_h = int(round(horizon / sim.h))
    score_every = int(round(every_units * T / sim.h))
    errs: dict[str, list[float]] = {"model": [], "ctrv": []}
    s = None
    for k in range(int(round(duration_units * T / sim.h)) + 1):
        tr = sim.truth
        t = tr.t_s
        if True:
            for m in (Measurement(t, Kind.HEADING, (tr.psi_rad % (2 * math.pi),), "nmea0:HDT"),
                      Measurement(t, Kind.YAW_RATE, (tr.r_radps,), "nmea0:ROT"),
                      Measurement(t, Kind.ROLL, (tr.phi_rad,), "nmea0:XDR"),
                      Measurement(t, Kind.V_WATER_BODY, (tr.u_mps, tr.v_mps), "nmea0:VBW"),
                      Measurement(t, Kind.POSITION, (tr.lat_deg, tr.lon_deg), "nmea0:GGA"),
                      Measurement(t, Kind.V_GROUND_NED, (tr.vn_mps, tr.ve_mps), "nmea0:VTG"),
                      Measurement(t, Kind.SHAFT_RPM, (tr.n_rpm,), "nmea0:RPM", 1),     # stbd
                      Measurement(t, Kind.SHAFT_RPM, (tr.n2_rpm,), "nmea0:RPM", 2)):   # port
                pf.add(m)
            for s in pf.poll(t):
                ident.update(s)
                pred.observe(s)
            if t >= 12.0 * T and k % score_every == 0 and k % every == 0 and s is not None:
                model = dataclasses.replace(ident.snapshot(), usable=True)
                north, east, _, _ = sim.fork().advance_held(n_h)
                for kind in errs:
                    end = pred.predict(s, model, None, predictor=kind).ne_m[-1]
                    errs[kind].append(math.hypot(end[0] - (north[-1] - north[0]),
                                                 end[1] - (east[-1] - east[0])))
        sim.step()
    return errs["model"], errs["ctrv"], ident, s


def test_otter_identified_on_differential_thrust_beats_the_turn_rate_arc():
    """Zig-zag 10/10 by differential thrust (the Otter has no rudder): the model identified
    with the differential thrust as its steering input predicts the held-order path better
    than the constant-turn-rate arc from the same states."""
    import numpy as np

    model, arc, ident, s = _otter_run("zigzag10")
    assert s.steering == "diff_thrust" and ident.steering == "diff_thrust"
    assert "steering: differential thrust" in ident.snapshot().status
    assert ident.n_updates > 100 and len(model) >= 20
    assert np.all(np.isfinite(model))
    m, c = float(np.median(model)), float(np.median(arc))
    assert m < 0.8 * c, (m, c)


def test_nmea_prc_rpm_demand_is_the_shaft_order():
    """PRC (propulsion remote control status): the RPM demand of a shaft (mode R) is its
    order; a per-cent demand is not an rpm and is not used."""
    p = NmeaParser()
    ms = p.parse(sentence("II", "PRC", ["50.0", "A", "650.5", "R", "", "V", "B", "2"]), 1.0)
    assert [(m.kind, m.index, m.values[0]) for m in ms] == [(Kind.SHAFT_ORDER, 2, 650.5)]
    assert p.parse(sentence("II", "PRC", ["50.0", "A", "60.0", "P", "", "V", "B", "1"]), 1.0) == []
    assert p.parse(sentence("II", "PRC", ["50.0", "A", "60.0", "V", "", "V", "B", "1"]), 1.0) == []
    assert p.parse(sentence("II", "PRC", ["50.0", "A", "1e9", "R", "", "V", "B", "1"]), 1.0) == []


def test_bridge_otter_outputs_carry_both_shafts():
    """The bridge's Otter (ArduPilot-boat instruments: compass, 1 Hz GNSS, ESC shaft speeds)
    sends an RPM sentence per shaft (1 = stbd, 2 = port) and, as a skid-steer Rover, its
    ThrottleLeft / ThrottleRight orders in SERVO_OUTPUT_RAW and both shaft speeds in RPM; the
    companion's steering input from either follows the truth's differential thrust."""
    from companion.app.config import Config, ShipConfig
    from companion.core.events import StateEvent
    from companion.engine.pipeline import Pipeline
    from sim_bridge.io.bridge import nmea_sentences
    from sim_bridge.io.rover_mavlink import RoverConfig, RoverEmulator, skid_mix
    from sim_bridge.io.sensors import SensorConfig, SensorSuite
    from sim_bridge.sim.manoeuvres import get_scenario
    from sim_bridge.sim.simulator import SimConfig, Simulator

    sp = Simulator(SimConfig(ship="otter"), None).ship
    T = sp.time_s
    sens = SensorConfig.for_ship(sp, noise=False)
    assert {"heading", "gps", "rpm"} <= set(sens.specs) and "rudder" not in sens.specs
    assert sens.specs["gps"].rate_hz == 1.0
    sim = Simulator(SimConfig(ship="otter"), get_scenario("zigzag20", T))
    truth = {}
    lines = nmea_sentences(sim, 10 * T, sensors=SensorSuite(sens))
    # by default the ship's own (noisy) instruments: no rudder sensor on a rudderless boat
    default = [ln for _, ln in nmea_sentences(Simulator(SimConfig(ship="otter"), get_scenario("zigzag20", T)), T)]
    assert not any(ln[3:6] in ("RSA", "ROR") for ln in default)
    assert {ln.split(",")[2] for ln in default if ln[3:6] == "RPM"} == {"1", "2"}
    sim2 = Simulator(SimConfig(ship="otter"), get_scenario("zigzag20", T))
    for s in sim2.run(10 * T):
        truth[round(s.t_s, 2)] = s
    rpm = [ln for _, ln in lines if ln[3:6] == "RPM"]
    assert {ln.split(",")[2] for ln in rpm} == {"1", "2"}
    cfg = Config()
    cfg.ship = ShipConfig(name="otter", length_m=sp.length_m, u0_mps=sp.u0_mps, shafts=2)
    pipe = Pipeline(cfg)
    states = [e.state for t, ln in lines for e in pipe.feed_nmea(ln, t) if isinstance(e, StateEvent)]
    checked = 0
    esc_hz = sens.specs["rpm"].rate_hz
    for s in states[10:]:
        # the truth when the state's ESC reading was taken: the last 5 Hz reading at or before
        # the state (the estimator steps between readings; one at the very instant may be next)
        k = math.floor(s.t_s * esc_hz + 1e-6)
        cands = [truth.get(round(j / esc_hz, 2)) for j in (k, k - 1)]
        if any(tr is None for tr in cands):
            continue
        wants = [(_nn(tr.n2_rpm) - _nn(tr.n_rpm)) / (tr.n2_rpm ** 2 + tr.n_rpm ** 2) for tr in cands]
        want = min(wants, key=lambda w: abs(s.diff_thrust - w))
        assert s.steering == "diff_thrust"
        assert abs(s.diff_thrust - want) < 0.05
        if abs(want) > 0.5:
            assert s.diff_thrust * want > 0
            checked += 1
    assert checked > 20
    assert pipe.prefilter.status()["steering"] == "differential thrust"
    # MAVLink: the servo outputs are the orders (the skid-steer mix of the truth's orders)
    emu = RoverEmulator(RoverConfig(skid_steer=True, steer_full_deg=sp.rudder_limit_deg, rpm_full=sp.n_max_rpm))
    dec = MavlinkDecoder(MavlinkConfig(servo=ServoMap(steering="skid", rpm_max=sp.n_max_rpm)))
    for s in list(truth.values())[:: 40]:
        port, stbd = skid_mix(s.delta_c_rad, s.n_c_rpm, sp.rudder_limit_deg, sp.n_max_rpm)
        ms = _decode(dec, emu.message("SERVO_OUTPUT_RAW", s))
        orders = {m.index: m.values[0] for m in ms if m.kind == Kind.SHAFT_ORDER}
        assert orders[2] == pytest.approx(port, abs=sp.n_max_rpm / 500 + 1e-9)
        assert orders[1] == pytest.approx(stbd, abs=sp.n_max_rpm / 500 + 1e-9)
        got = {m.index: m.values[0] for m in _decode(dec, emu.message("RPM", s))}
        assert got == {1: pytest.approx(s.n_rpm, abs=1e-3), 2: pytest.approx(s.n2_rpm, abs=1e-3)}
