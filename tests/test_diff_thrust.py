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
    assert [(m.kind, m.index) for m in out] == [(Kind.SHAFT_RPM, 2), (Kind.SHAFT_RPM, 1)]
    assert [m.values[0] for m in out] == pytest.approx([80.0, -40.0])
    ms = [m._replace(t_s=0.1 * k) for k in range(11) for m in out]
    _, states = _states(ms, 1.0)
    assert states[-1].diff_thrust == pytest.approx((6400.0 + 1600.0) / (6400.0 + 1600.0))
    rpm = _decode(dec, mav.rpm_encode(690.0, 710.0))
    assert [(m.index, m.values[0]) for m in rpm] == [(1, 690.0), (2, 710.0)]
    # a rudder boat keeps rpm1 on shaft 0
    assert [m.index for m in _decode(MavlinkDecoder(), mav.rpm_encode(60.0, 0.0))] == [0]
    # outside values are validated: an absurd shaft speed is refused, not used
    bad = [Measurement(0.1 * k, Kind.SHAFT_RPM, (1e6 if i == 1 else 700.0,), "mav:RPM", i)
           for k in range(11) for i in (1, 2)]
    pf, states = _states(bad, 1.0)
    assert not states[-1].ok("diff_thrust") and pf.rejected.get(Kind.SHAFT_RPM, 0) > 0
