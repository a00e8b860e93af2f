"""Pre-filter against the simulator's truth (docs/design.md sec. 1 and 8).

Stream: the 20/20 zig-zag of the nonlinear containership (rudder limit 20 deg), the bridge's
simulated sensors with their default noise (gyro 10 Hz 0.1 deg quantised, roll 10 Hz 0.01 deg,
GPS 2 Hz ...), rendered as NMEA by the bridge and parsed by companion.inputs.nmea.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.measurements import Kind, Measurement
from companion.core.units import DEG
from companion.filter.prefilter import PreFilter
from companion.inputs.nmea import NmeaParser
from sim_bridge.io.nmea_out import NmeaRenderer
from sim_bridge.io.sensors import SensorSuite
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

UNIX0 = 1.7e9
T_END = 400.0


def _stream(twin: bool = False):
    sim = Simulator(SimConfig(rudder_limit_deg=20.0, twin=twin), get_scenario("zigzag20"))
    truth = sim.run(T_END)
    suite, ren, par = SensorSuite(), NmeaRenderer(), NmeaParser()
    meas: list[Measurement] = []
    for s in truth:
        for r in suite.sample(s):
            for line in ren.render(r, UNIX0 + r.t_s):
                meas.extend(par.parse(line, r.t_s))
    return truth, meas


@pytest.fixture(scope="module")
def zigzag():
    return _stream()


def run(meas, cfg=None, t_end=T_END):
    pf = PreFilter(cfg)
    out = []
    i = 0
    # poll every 0.1 s of input time, as the live loop does
    for k in range(int(t_end * 10) + 1):
        t = k * 0.1
        while i < len(meas) and meas[i].t_s <= t:
            pf.add(meas[i])
            i += 1
        out.extend(pf.poll(t))
    return pf, out


def truth_at(truth, name, t):
    tt = np.array([s.t_s for s in truth])
    return np.interp(t, tt, np.array([getattr(s, name) for s in truth]))


def lag_s(t, est, truth, name):
    """Delay of est relative to truth that maximises their correlation (s, + = est late)."""
    taus = np.arange(-2.0, 2.0001, 0.02)
    cors = [np.corrcoef(est, truth_at(truth, name, t - tau))[0, 1] for tau in taus]
    return float(taus[int(np.argmax(cors))])


def _rate_test(truth, meas, angle_kind, src_type, rate_name, wrap):
    only = [m for m in meas if m.kind == angle_kind and m.source.endswith(src_type)]
    _, states = run(only)
    t = np.array([s.t_s for s in states])
    est = np.array([getattr(s, rate_name) for s in states])
    sel = t > 30.0  # after the start-up transient
    assert all(rate_name in s.valid for s, ok in zip(states, sel) if ok)
    err_kf = est[sel] - truth_at(truth, rate_name, t[sel])
    # the thesis' method: first differences of the same angle samples
    ta = np.array([m.t_s for m in only])
    a = np.array([m.value for m in only])
    d = np.diff(a)
    if wrap:
        d = (d + math.pi) % (2 * math.pi) - math.pi
    fd = d / np.diff(ta)
    tfd = ta[1:]
    s2 = tfd > 30.0
    err_fd = fd[s2] - truth_at(truth, rate_name, tfd[s2] - 0.05)  # fd is centred half a step back
    rms_kf = float(np.sqrt(np.mean(err_kf ** 2)))
    rms_fd = float(np.sqrt(np.mean(err_fd ** 2)))
    lag = lag_s(t[sel], est[sel], truth, rate_name)
    return rms_kf, rms_fd, lag


def test_yaw_rate_from_heading_alone(zigzag):
    truth, meas = zigzag
    rms_kf, rms_fd, lag = _rate_test(truth, meas, Kind.HEADING, ":HDT", "r_radps", wrap=True)
    assert rms_kf * 5.0 < rms_fd, (rms_kf, rms_fd)
    assert abs(lag) < 0.5, lag
    # and against the size of the signal: a zig-zag yaw rate is ~0.5 deg/s
    assert rms_kf < 0.03 * DEG


def test_roll_rate_from_roll_alone(zigzag):
    truth, meas = zigzag
    rms_kf, rms_fd, lag = _rate_test(truth, meas, Kind.ROLL, ":XDR", "p_radps", wrap=False)
    assert rms_kf * 5.0 < rms_fd, (rms_kf, rms_fd)
    assert abs(lag) < 0.5, lag


def test_full_stream_states_match_truth(zigzag):
    truth, meas = zigzag
    pf, states = run(meas)
    assert len(states) == int(T_END * 5) + 1 - round(states[0].t_s * 5)
    late = [s for s in states if s.t_s > 30.0]
    t = np.array([s.t_s for s in late])
    for name, tol in (("r_radps", 0.02 * DEG), ("p_radps", 0.1 * DEG), ("phi_rad", 0.02 * DEG),
                      ("u_mps", 0.02), ("v_mps", 0.02), ("north_m", 2.0), ("east_m", 2.0),
                      ("vn_mps", 0.15), ("ve_mps", 0.15)):
        est = np.array([getattr(s, name) for s in late])
        assert all(name in s.valid for s in late), name
        rms = float(np.sqrt(np.mean((est - truth_at(truth, name, t)) ** 2)))
        assert rms < tol, (name, rms)
    psi = np.array([s.psi_rad for s in late])
    e = (psi - truth_at(truth, "psi_rad", t) + math.pi) % (2 * math.pi) - math.pi
    assert float(np.sqrt(np.mean(e ** 2))) < 0.05 * DEG
    rud = np.array([s.delta_rad for s in late])
    assert np.max(np.abs(rud - truth_at(truth, "delta_rad", t))) < 1.0 * DEG  # 5 Hz sensor, hold
    st = pf.status()
    assert st["sources"]["heading"]["active"] == "nmea0:THS"  # THS outranks HDT
    assert st["accepted"]["heading"] > 1900


def test_gps_jump_rejected(zigzag):
    truth, meas = zigzag
    # a 300 m jump north in the fixes at 200.0-201.0 s (one bad second of GGA + RMC)
    bad = []
    for m in meas:
        if m.kind == Kind.POSITION and 200.0 <= m.t_s < 201.0:
            m = m._replace(values=(m.values[0] + 300.0 / 111_000.0, m.values[1]))
        bad.append(m)
    pf, states = run(bad)
    assert pf.rejected.get(Kind.POSITION, 0) >= 2
    around = [s for s in states if 199.0 <= s.t_s <= 210.0]
    t = np.array([s.t_s for s in around])
    n_err = np.array([s.north_m for s in around]) - truth_at(truth, "north_m", t)
    assert np.max(np.abs(n_err)) < 5.0
    assert all("north_m" in s.valid for s in around)


def test_persistent_gps_offset_is_taken_after_gate_reset(zigzag):
    truth, meas = zigzag
    moved = [m._replace(values=(m.values[0] + 300.0 / 111_000.0, m.values[1]))
             if m.kind == Kind.POSITION and m.t_s >= 200.0 else m for m in meas]
    pf, states = run(moved, t_end=220.0)
    s = states[-1]
    assert abs(s.north_m - (truth_at(truth, "north_m", s.t_s) + 300.0 * 1.0)) < 30.0
    assert pf.health.counts["filter_init:position"] >= 2


def test_dropped_sensor_flagged_within_2s(zigzag):
    truth, meas = zigzag
    t_drop = 250.0
    cut = [m for m in meas if not (m.kind in (Kind.HEADING, Kind.YAW_RATE) and m.t_s >= t_drop)
           and not (m.kind == Kind.ROLL and m.t_s >= t_drop)
           and not (m.kind == Kind.POSITION and m.t_s >= t_drop)]
    pf, states = run(cut, t_end=270.0)
    for name in ("psi_rad", "r_radps", "phi_rad", "p_radps", "north_m", "lat_deg"):
        first_bad = next(s.t_s for s in states if s.t_s >= t_drop - 0.5 and name not in s.valid)
        assert first_bad - t_drop <= 2.0 + 1e-9, (name, first_bad)
        assert all(name not in s.valid for s in states if s.t_s >= first_bad)
    assert pf.missing["psi_rad"] > 0
    # the rudder was not dropped and stays valid
    assert all("delta_rad" in s.valid for s in states if s.t_s > 10.0)


def test_source_fallback_on_staleness(zigzag):
    truth, meas = zigzag
    # a second heading source (ATTITUDE-like, biased +2 deg) beside the gyro's HDT/THS;
    # the gyro stops at 150 s: the fall-back takes over, the status shows it
    extra = [Measurement(m.t_s + 0.01, Kind.HEADING, ((m.value + 2 * DEG) % (2 * math.pi),), "mav:ATTITUDE")
             for m in meas if m.kind == Kind.HEADING and m.source.endswith("HDT")]
    mixed = sorted([m for m in meas if not (m.kind == Kind.HEADING and m.t_s >= 150.0)] + extra,
                   key=lambda m: m.t_s)
    pf, states = run(mixed, t_end=200.0)
    s140 = next(s for s in states if s.t_s == pytest.approx(140.0))
    s190 = next(s for s in states if s.t_s == pytest.approx(190.0))
    e140 = (s140.psi_rad - truth_at(truth, "psi_rad", 140.0) + math.pi) % (2 * math.pi) - math.pi
    e190 = (s190.psi_rad - truth_at(truth, "psi_rad", 190.0) + math.pi) % (2 * math.pi) - math.pi
    assert abs(e140) < 0.2 * DEG           # gyro in use, the biased source skipped
    assert abs(e190 - 2 * DEG) < 0.2 * DEG  # fall-back in use
    st = pf.status()["sources"]["heading"]
    assert st["active"] == "mav:ATTITUDE" and st["switches"] >= 1
    assert st["sources"]["mav:ATTITUDE"]["skipped"] > 1000


def test_u_from_vhw_or_sog_when_no_vbw(zigzag):
    truth, meas = zigzag
    no_vbw = [m for m in meas if m.kind != Kind.V_WATER_BODY]
    _, states = run(no_vbw, t_end=100.0)
    last = states[-1]
    assert "u_mps" in last.valid and "v_mps" not in last.valid
    assert abs(last.u_mps - truth_at(truth, "u_mps", last.t_s)) < 0.05
    only_gps = [m for m in no_vbw if m.kind != Kind.WATER_SPEED]
    pf, states = run(only_gps, t_end=100.0)
    last = states[-1]
    assert "u_mps" in last.valid and math.isnan(last.v_mps)
    U = truth_at(truth, "U_mps", last.t_s)
    assert abs(last.u_mps - U) < 0.1  # SOG: no current here, so |V_ground| = U
    assert pf.status()["sources"]["u"]["active"].endswith(("RMC", "VTG"))


def test_twin_rudder_twin_shaft_superposition():
    truth, meas = _stream(twin=True)
    _, states = run(meas, t_end=120.0)
    late = [s for s in states if s.t_s > 20.0]
    t = np.array([s.t_s for s in late])
    d_true = truth_at(truth, "delta_rad", t) + truth_at(truth, "delta2_rad", t)
    assert np.max(np.abs(np.array([s.delta_rad for s in late]) - d_true)) < 2.0 * DEG
    assert all(len(s.rudders_rad) == 2 and len(s.shafts_rpm) == 2 for s in late)
    n1, n2 = truth_at(truth, "n_rpm", t), truth_at(truth, "n2_rpm", t)
    nn = np.array([s.n_abs_n_rpm2 for s in late])
    assert np.max(np.abs(nn - (n1 * abs(n1) + n2 * abs(n2))) / (n1 * n1 + n2 * n2)) < 0.02
    dsq = np.array([s.delta_sq_rad2 for s in late])
    assert np.all(dsq >= 0) and all("delta_sq_rad2" in s.valid for s in late)


def test_clock_jumps_and_time_backwards():
    pf = PreFilter()
    out = []

    def feed(t0, n):
        for k in range(n):
            t = t0 + k * 0.1
            pf.add(Measurement(t, Kind.HEADING, ((0.1 * t) % (2 * math.pi),), "nmea0:HDT"))
            out.extend(pf.poll(t))

    feed(1000.0, 100)          # 10 s
    n1 = len(out)
    feed(500.0, 100)           # clock went back 510 s
    assert pf.health.counts["clock_backwards"] == 1
    feed(90_000.0, 100)        # and jumped forward a day
    assert pf.health.counts["clock_jump_forward"] == 1
    assert len(out) < 3 * 51   # no states emitted across the gaps
    assert n1 == 50
    ts = [s.t_s for s in out]
    assert ts[-1] == pytest.approx(90_009.8)
    # a slightly late measurement (already emitted instant) is counted and dropped
    pf.add(Measurement(90_000.5, Kind.HEADING, (0.0,), "nmea0:HDT"))
    assert pf.health.counts["late"] == 1
    # after each restart the yaw rate converges again to the true 0.1 rad/s
    assert out[-1].r_radps == pytest.approx(0.1, abs=0.002) and "r_radps" in out[-1].valid


def test_corrupted_heading_rejected_and_nan_ignored(zigzag):
    truth, meas = zigzag
    bad = []
    for m in meas:
        if m.kind == Kind.HEADING and m.t_s in (100.0, 100.5):
            m = m._replace(values=((m.value + math.pi) % (2 * math.pi),))
        bad.append(m)
    bad.append(Measurement(101.05, Kind.ROLL, (math.nan,), "x:XDR"))
    pf, states = run(sorted(bad, key=lambda m: m.t_s), t_end=120.0)
    assert pf.rejected[Kind.HEADING] == 2  # THS at both instants (HDT is the skipped spare)
    s = next(s for s in states if s.t_s == pytest.approx(101.0))
    e = (s.psi_rad - truth_at(truth, "psi_rad", 101.0) + math.pi) % (2 * math.pi) - math.pi
    assert abs(e) < 0.3 * DEG


def test_same_input_same_output_bit_for_bit(zigzag):
    _, meas = zigzag
    a = run(meas[:6000], t_end=60.0)[1]
    b = run(meas[:6000], t_end=60.0)[1]
    assert a == b and len(a) > 250


def test_heading_wrap_through_north():
    # a ship turning through north at 1 deg/s: no spike in r at the wrap
    pf = PreFilter()
    out = []
    for k in range(600):
        t = k * 0.1
        psi = (350.0 + t) % 360.0
        pf.add(Measurement(t, Kind.HEADING, (psi * DEG,), "nmea0:HDT"))
        out.extend(pf.poll(t))
    r = [s.r_radps for s in out if s.t_s > 5.0]
    assert max(abs(x - DEG) for x in r) < 0.01 * DEG
