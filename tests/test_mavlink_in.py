"""MAVLink decoding: hand-built messages with known values, and the bridge's Rover emulator
(ArduPilot-like, fed by the simulator's truth) against that truth."""

from __future__ import annotations

import math

import pytest

from companion.core.mav import make_mav, mavlink
from companion.core.measurements import Kind
from companion.core.units import DEG
from companion.filter.prefilter import PreFilter
from companion.inputs.mavlink import MavlinkConfig, MavlinkDecoder, ServoMap

M = mavlink


def roundtrip(msg, sysid=1, compid=1):
    """Pack as (sysid, compid) and parse back: a message object as a link would give it."""
    enc = make_mav(sysid, compid)
    dec = make_mav(255, 190)
    return dec.parse_buffer(msg.pack(enc))[0]


def by_kind(ms):
    return {(m.kind, m.index): m for m in ms}


def test_heartbeat_identifies_vehicle_and_locks_sysid():
    d = MavlinkDecoder()
    gcs = roundtrip(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), sysid=255, compid=190)
    assert d.decode(gcs, 0.0) == [] and d.vehicle is None
    hb = roundtrip(M.MAVLink_heartbeat_message(11, 3, 0, 0, 4, 3), sysid=7, compid=1)
    d.decode(hb, 1.0)
    assert d.vehicle["sysid"] == 7 and d.vehicle["type"] == 11 and d.vehicle["autopilot"] == 3
    att = M.MAVLink_attitude_message(0, 0.1, 0.0, 1.0, 0.01, 0.0, 0.02)
    assert d.decode(roundtrip(att, sysid=3), 2.0) == []          # another vehicle
    assert d.counts["ignored:other_system"] == 1
    assert len(d.decode(roundtrip(att, sysid=7), 2.0)) == 5


def test_own_companion_messages_ignored():
    d = MavlinkDecoder()
    att = M.MAVLink_attitude_message(0, 0.1, 0.0, 1.0, 0.01, 0.0, 0.02)
    assert d.decode(roundtrip(att, sysid=1, compid=191), 0.0) == []
    assert d.counts["ignored:own"] == 1


def test_attitude_and_positions_in_si():
    d = MavlinkDecoder()
    att = by_kind(d.decode(roundtrip(M.MAVLink_attitude_message(0, 0.1, 0.02, -1.0, 0.01, 0.0, 0.02)), 5.0))
    assert att[(Kind.ROLL, 0)].value == pytest.approx(0.1)
    assert att[(Kind.HEADING, 0)].value == pytest.approx(2 * math.pi - 1.0, rel=1e-6)
    assert att[(Kind.YAW_RATE, 0)].value == pytest.approx(0.02)
    assert att[(Kind.ROLL_RATE, 0)].value == pytest.approx(0.01)
    assert att[(Kind.HEADING, 0)].t_s == 5.0 and att[(Kind.HEADING, 0)].source == "mav:ATTITUDE"
    gp = M.MAVLink_global_position_int_message(0, 366000000, -1219000000, 0, 0, 350, -120, 0, 9000)
    g = by_kind(d.decode(roundtrip(gp), 6.0))
    assert g[(Kind.POSITION, 0)].values == pytest.approx((36.6, -121.9))
    assert g[(Kind.V_GROUND_NED, 0)].values == pytest.approx((3.5, -1.2))
    assert g[(Kind.HEADING, 0)].value == pytest.approx(math.pi / 2)
    raw = M.MAVLink_gps_raw_int_message(0, 3, 366000000, -1219000000, 0, 100, 100, 514, 27000, 10)
    r = by_kind(d.decode(roundtrip(raw), 7.0))
    assert r[(Kind.SOG_COG, 0)].values == pytest.approx((5.14, 270 * DEG))
    nofix = M.MAVLink_gps_raw_int_message(0, 1, 0, 0, 0, 100, 100, 0, 0, 0)
    assert d.decode(roundtrip(nofix), 8.0) == [] and d.counts["no_fix"] == 1


def test_servo_map_defaults():
    sm = ServoMap()
    assert sm.rudder_rad(1500) == 0.0
    assert sm.rudder_rad(2000) == pytest.approx(20 * DEG)
    assert sm.rudder_rad(1000) == pytest.approx(-20 * DEG)
    assert sm.rudder_rad(1750) == pytest.approx(10 * DEG)
    assert sm.rudder_rad(2200) == pytest.approx(20 * DEG)  # clipped
    assert sm.rpm(2000) == pytest.approx(160.0) and sm.rpm(1750) == pytest.approx(80.0)
    assert sm.rpm(1200) == 0.0
    assert ServoMap(throttle_reverse=True).rpm(1000) == pytest.approx(-160.0)
    d = MavlinkDecoder()
    so = M.MAVLink_servo_output_raw_message(0, 0, 1900, 0, 1875, 0, 0, 0, 0, 0)
    ms = by_kind(d.decode(roundtrip(so), 1.0))
    assert ms[(Kind.RUDDER_ORDER, 0)].value == pytest.approx(16 * DEG)  # a servo output is an order
    assert ms[(Kind.SHAFT_RPM, 0)].value == pytest.approx(120.0)


def test_rpm_and_esc():
    d = MavlinkDecoder(MavlinkConfig(rpm_shaft_index=(1, 2), esc_shaft_index=(1, 2), esc_rpm_divisor=7.0))
    ms = d.decode(roundtrip(M.MAVLink_rpm_message(95.0, -1.0)), 1.0)
    assert [(m.index, m.value) for m in ms] == [(1, 95.0)]  # -1 = unhealthy sensor
    esc = M.MAVLink_esc_telemetry_1_to_4_message([30] * 4, [1200] * 4, [100] * 4, [0] * 4, [700, 1400, 0, 0], [1] * 4)
    ms = d.decode(roundtrip(esc), 2.0)
    assert [(m.index, m.value) for m in ms] == [(1, 100.0), (2, 200.0)]


def test_garbage_never_raises():
    d = MavlinkDecoder()

    class Odd:
        def get_type(self):
            return "ATTITUDE"

        def get_srcSystem(self):
            return 1

        def get_srcComponent(self):
            return 1

    assert d.decode(Odd(), 0.0) == []
    assert d.counts["decoder_error:AttributeError"] == 1
    p = make_mav(255, 190)
    bad = p.parse_buffer(b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00" + b"\x00" * 20) or []
    for m in bad:
        d.decode(m, 0.0)


def test_rover_emulator_stream_against_truth():
    rm = pytest.importorskip("sim_bridge.io.rover_mavlink")
    from sim_bridge.sim.manoeuvres import get_scenario
    from sim_bridge.sim.simulator import SimConfig, Simulator

    truth = Simulator(SimConfig(rudder_limit_deg=20.0), get_scenario("zigzag20")).run(120.0)
    emu = rm.RoverEmulator(rm.RoverConfig(default_rate_hz=10.0))
    dec, parser, pf = MavlinkDecoder(), make_mav(255, 190), PreFilter()
    states = []
    for s in truth:
        for pkt in emu.step(s.t_s, s):
            for msg in parser.parse_buffer(pkt) or []:
                for m in dec.decode(msg, s.t_s):
                    pf.add(m)
        states.extend(pf.poll(s.t_s))
    assert dec.vehicle["type"] == 11 and dec.vehicle["autopilot"] == 3
    tt = {round(s.t_s, 1): s for s in truth}
    late = [st for st in states if st.t_s > 20.0]
    for st in late:
        tr = tt[round(st.t_s, 1)]
        assert st.ok("psi_rad", "r_radps", "phi_rad", "north_m", "delta_rad")
        assert abs((st.psi_rad - tr.psi_rad + math.pi) % (2 * math.pi) - math.pi) < 0.05 * DEG
        assert abs(st.r_radps - tr.r_radps) < 0.02 * DEG
        assert abs(st.north_m - tr.north_m) < 1.0
        # SERVO_OUTPUT_RAW carries the order through the 1000-2000 us map (1 us = 0.04 deg) ...
        assert abs(st.delta_order_rad - max(-20 * DEG, min(20 * DEG, tr.delta_c_rad))) < 0.1 * DEG
        # ... and the pre-filter's steering-gear model gives the rudder angle the ship has
        assert abs(st.delta_rad - tr.delta_rad) < 0.5 * DEG
