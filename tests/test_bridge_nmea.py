"""Every emitted sentence parses with pynmea2 (check=True) and decodes back to the truth
within the sensor's quantisation (noise off)."""

import math

import pynmea2
import pytest

import companion.formats.nmea_types  # noqa: F401  (registers THS, HRM, ROR)
from companion.formats.nmea_log import parse_logged_line
from sim_bridge.io.bridge import Bridge
from sim_bridge.io.faults import FaultConfig, Faults, GpsJump, SensorDrop
from sim_bridge.io.nmea_out import NmeaRenderer
from sim_bridge.io.sensors import SensorConfig, SensorSuite
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

KN = 1852.0 / 3600.0


def _bridge(twin=False, faults=None, seconds=60.0):
    sim = Simulator(SimConfig(step_s=0.1, twin=twin, current_set_deg=290.0, current_drift_kn=1.5),
                    get_scenario("zigzag20"))
    b = Bridge(sim, SensorSuite(SensorConfig(noise=False)), NmeaRenderer(), None, faults)
    out = []
    for _ in range(int(seconds / 0.1)):
        outs = b.step()
        out += [(sim.truth, o) for o in outs]
    return out


def _ang(a, b):
    return (a - b + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize("twin", [False, True])
def test_every_sentence_parses_and_matches_truth(twin):
    seen = set()
    for s, o in _bridge(twin=twin):
        line = o.data.decode("ascii")
        assert line.endswith("\r\n") and len(line) <= 82
        m = pynmea2.parse(line.strip(), check=True)
        k = m.sentence_type
        seen.add(k)
        if k in ("HDT", "THS"):
            assert m.talker == "HE"
            assert abs(_ang(float(m.heading), math.degrees(s.psi_rad))) <= 0.05 + 1e-6
        elif k == "ROT":
            assert abs(float(m.rate_of_turn) - math.degrees(s.r_radps) * 60) <= 0.05 + 1e-6
            assert m.status == "A"
        elif k == "XDR":
            t = m.get_transducer(0)
            assert (t.type, t.units, t.id) == ("A", "D", "ROLL")
            assert abs(float(t.value) - math.degrees(s.phi_rad)) <= 0.005 + 1e-6
        elif k == "HRM":
            assert abs(float(m.heel) - math.degrees(s.phi_rad)) <= 0.005 + 1e-6
        elif k == "RSA":
            assert abs(float(m.rsa_starboard) - math.degrees(s.delta_rad)) <= 0.05 + 1e-6
            if twin:
                assert abs(float(m.rsa_port) - math.degrees(s.delta2_rad)) <= 0.05 + 1e-6
            else:
                assert m.rsa_port is None
        elif k == "RPM":
            assert m.source == "S"
            want = s.n2_rpm if m.engine_no == 2 else s.n_rpm
            assert m.engine_no in ((1, 2) if twin else (0,))
            assert abs(m.speed - want) <= 0.05 + 1e-6
        elif k in ("GGA", "RMC"):
            assert m.talker == "GP"
            # ddmm.mmmmm: 1e-5 min = 0.02 m
            assert abs(m.latitude - s.lat_deg) < 1e-6 and abs(m.longitude - s.lon_deg) < 1e-6
            if k == "GGA":
                assert m.gps_qual == 1 and m.is_valid
            else:
                sog = math.hypot(s.vn_mps, s.ve_mps) / KN
                assert abs(m.spd_over_grnd - sog) <= 0.005 + 1e-6
                assert abs(_ang(m.true_course, math.degrees(math.atan2(s.ve_mps, s.vn_mps)))) <= 0.05 + 1e-6
                assert m.datestamp.year == 2023
        elif k == "VTG":
            assert abs(float(m.spd_over_grnd_kts) - math.hypot(s.vn_mps, s.ve_mps) / KN) <= 0.005 + 1e-6
        elif k == "VBW":
            c, sn = math.cos(s.psi_rad), math.sin(s.psi_rad)
            assert abs(float(m.lon_water_spd) - s.u_mps / KN) <= 0.005 + 1e-6
            assert abs(float(m.trans_water_spd) - s.v_mps / KN) <= 0.005 + 1e-6
            assert abs(float(m.lon_grnd_spd) - (s.vn_mps * c + s.ve_mps * sn) / KN) <= 0.005 + 1e-6
            assert abs(float(m.trans_grnd_spd) - (-s.vn_mps * sn + s.ve_mps * c) / KN) <= 0.005 + 1e-6
            assert m.is_valid
        elif k == "VHW":
            assert abs(float(m.water_speed_knots) - s.u_mps / KN) <= 0.005 + 1e-6
        elif k == "VDR":
            assert abs(m.deg_t - 290.0) <= 0.05 + 1e-6 and abs(m.current - 1.5) <= 0.005 + 1e-6
        elif k == "ROR":
            assert abs(float(m.ror_starboard) - math.degrees(s.delta_c_rad)) <= 0.05 + 1e-6
    assert seen == {"HDT", "THS", "ROT", "XDR", "HRM", "RSA", "RPM", "GGA", "RMC", "VTG", "VBW",
                    "VHW", "VDR", "ROR"}


def test_hrm_roll_period_and_amplitudes_from_a_sine():
    from sim_bridge.io.sensors import SensorReading
    r = NmeaRenderer()
    line = ""
    for k in range(600):  # 60 s of a 12 s, 3 deg roll at 10 Hz
        t = k * 0.1
        line = r.render(SensorReading(t, "roll", {"roll_deg": 3.0 * math.sin(2 * math.pi * t / 12.0)}),
                        1.7e9 + t)[1]
    m = pynmea2.parse(line, check=True)
    assert float(m.roll_period) == pytest.approx(12.0, abs=0.1)
    assert float(m.roll_amp_port) == pytest.approx(3.0, abs=0.01)
    assert float(m.roll_amp_stbd) == pytest.approx(3.0, abs=0.01)


def test_faults_drop_jump_corrupt():
    jump = GpsJump(10.0, 20.0, 100.0, 0.0)
    f = Faults(FaultConfig(drops=(SensorDrop("heading", 5.0, 15.0),), gps_jumps=(jump,),
                           corrupt_pct=10.0, stuck_rudder_start_s=30.0))
    outs = _bridge(faults=f, seconds=40.0)
    bad = 0
    hdt_times, stuck = [], set()
    for s, o in outs:
        line = o.data.decode("ascii").strip()
        try:
            m = pynmea2.parse(line, check=True)
        except (pynmea2.ParseError, pynmea2.ChecksumError, pynmea2.SentenceTypeError, ValueError, AttributeError):
            bad += 1
            continue
        if m.sentence_type == "HDT":
            hdt_times.append(o.t_s)
        if m.sentence_type == "GGA" and 10.0 <= o.t_s < 20.0:
            from companion.core.geo import radii_m
            dn = math.radians(m.latitude - s.lat_deg) * radii_m(s.lat_deg)[0]
            assert dn == pytest.approx(100.0, abs=0.1)
        if m.sentence_type == "RSA" and o.t_s >= 30.0:
            stuck.add(m.rsa_starboard)
    assert not any(5.0 <= t < 15.0 for t in hdt_times) and hdt_times
    assert 0.05 < bad / len(outs) < 0.15 and f.counts["corrupted"] >= bad
    assert len(stuck) == 1  # frozen while the true rudder keeps moving (zig-zag)


def test_log_formats_roundtrip(tmp_path):
    import argparse

    from sim_bridge.io.bridge import add_bridge_arguments, run_bridge
    for fmt in ("tag", "signalk"):
        p = argparse.ArgumentParser()
        add_bridge_arguments(p)
        path = tmp_path / f"n_{fmt}.log"
        args = p.parse_args(["--nmea-log", str(path), "--nmea-log-format", fmt, "--no-noise",
                             "--start-epoch", "1600000000", "--fast"])
        args.duration_s = 10.0
        sim = Simulator(SimConfig(step_s=0.1), get_scenario("straight"))
        assert run_bridge(sim, args) == 0
        lines = path.read_text().splitlines()
        assert len(lines) > 100
        times = []
        for ln in lines:
            lg = parse_logged_line(ln)
            pynmea2.parse(lg.sentence, check=True)
            times.append(lg.unix_s)
        assert 1600000000.0 < times[0] <= 1600000000.2 and times[-1] == pytest.approx(1600000010.0, abs=0.01)
        assert lines[0].startswith("\\c:" if fmt == "tag" else "1600000000")


def test_deterministic_with_noise_and_faults():
    def run():
        sim = Simulator(SimConfig(step_s=0.1), get_scenario("zigzag20"))
        b = Bridge(sim, SensorSuite(SensorConfig(seed=3)), NmeaRenderer(), None,
                   Faults(FaultConfig(corrupt_pct=5.0, seed=4)))
        return b"".join(o.data for _ in range(300) for o in b.step())
    a, b2 = run(), run()
    assert a == b2 and len(a) > 10000
