"""Sensor models against the simulator's truth (rates, quantisation, bias, noise, seeding)."""

import math

import numpy as np
import pytest

from sim_bridge.io.sensors import SensorConfig, SensorSuite, quantise
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def _run(cfg: SensorConfig, seconds: float = 60.0, scenario="zigzag20", step_s=0.05):
    sim = Simulator(SimConfig(step_s=step_s, current_set_deg=290.0, current_drift_kn=1.5),
                    get_scenario(scenario))
    suite = SensorSuite(cfg)
    pairs = []
    for _ in range(int(round(seconds / step_s))):
        s = sim.step()
        pairs += [(s, r) for r in suite.sample(s)]
    return pairs


def test_rates_match_healy_defaults():
    pairs = _run(SensorConfig(noise=False), seconds=60.0)
    counts = {}
    for _, r in pairs:
        counts[r.sensor] = counts.get(r.sensor, 0) + 1
    # 60 s: heading/roll/rot 10 Hz, rudder 5 Hz, gps 2 Hz, rpm/log 1 Hz (+-1 at the ends)
    for name, hz in dict(heading=10, roll=10, rot=10, rudder=5, gps=2, rpm=1, log=1).items():
        assert abs(counts[name] - 60 * hz) <= 1, (name, counts[name])


def test_noise_off_readings_equal_truth_within_quantum():
    pairs = _run(SensorConfig(noise=False), seconds=40.0)
    for s, r in pairs:
        v = r.values
        if r.sensor == "heading":
            d = (v["heading_deg"] - math.degrees(s.psi_rad) + 180) % 360 - 180
            assert abs(d) <= 0.05 + 1e-9 and 0.0 <= v["heading_deg"] < 360.0
        elif r.sensor == "roll":
            assert abs(v["roll_deg"] - math.degrees(s.phi_rad)) <= 0.005 + 1e-9
        elif r.sensor == "rudder":
            assert abs(v["rudder1_deg"] - math.degrees(s.delta_rad)) <= 0.05 + 1e-9
        elif r.sensor == "rot":
            assert abs(v["rot_deg_per_min"] - math.degrees(s.r_radps) * 60) <= 0.05 + 1e-9
        elif r.sensor == "log":
            assert abs(v["water_long_kn"] - s.u_mps / (1852 / 3600)) <= 0.005 + 1e-9
            assert abs(v["water_trans_kn"] - s.v_mps / (1852 / 3600)) <= 0.005 + 1e-9
        elif r.sensor == "current":
            assert abs(v["set_deg"] - 290.0) <= 0.05 + 1e-9 and abs(v["drift_kn"] - 1.5) <= 0.005 + 1e-9
        elif r.sensor == "gps":
            assert v["lat_deg"] == s.lat_deg and v["lon_deg"] == s.lon_deg


def test_biases_in_degrees_thesis_values():
    pairs = _run(SensorConfig(noise=False, rudder_bias_deg=1.5, roll_bias_deg=-2.0), seconds=20.0)
    rud = [r.values["rudder1_deg"] - math.degrees(s.delta_rad) for s, r in pairs if r.sensor == "rudder"]
    rol = [r.values["roll_deg"] - math.degrees(s.phi_rad) for s, r in pairs if r.sensor == "roll"]
    assert np.allclose(rud, 1.5, atol=0.05 + 1e-9)
    assert np.allclose(rol, -2.0, atol=0.005 + 1e-9)


def test_noise_statistics_and_seeding():
    pairs = _run(SensorConfig(seed=7), seconds=120.0, scenario="straight")
    err = np.array([(r.values["heading_deg"] - math.degrees(s.psi_rad) + 180) % 360 - 180
                    for s, r in pairs if r.sensor == "heading"])
    # default heading noise 0.1 deg (+ 0.1 deg quantisation: var += q^2/12)
    assert abs(err.mean()) < 0.02
    assert 0.08 < err.std() < 0.13
    again = _run(SensorConfig(seed=7), seconds=120.0, scenario="straight")
    assert [r.values for _, r in pairs] == [r.values for _, r in again]
    other = _run(SensorConfig(seed=8), seconds=120.0, scenario="straight")
    assert [r.values for _, r in pairs] != [r.values for _, r in other]


def test_dropouts_counted():
    cfg = SensorConfig(noise=False).with_spec("heading", dropout_prob=0.5)
    suite = SensorSuite(cfg)
    sim = Simulator(SimConfig(step_s=0.1))
    n = 0
    for _ in range(1000):
        n += sum(r.sensor == "heading" for r in suite.sample(sim.step()))
    assert 400 < n < 600 and n + suite.dropped["heading"] == 1000


def test_quantise():
    assert quantise(1.26, 0.1) == pytest.approx(1.3)
    assert quantise(-0.004, 0.01) == pytest.approx(0.0)
    assert quantise(3.3, 0.0) == 3.3
