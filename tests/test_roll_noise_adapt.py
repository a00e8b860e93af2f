"""The roll filter's noise learned from the data (companion.filter.prefilter
``_Chain._follow_amplitude``, ``_scatter_var``; docs/design.md sec. 3b): the roll process
noise follows the roll the ship shows, instead of the containership's roll carried to every
hull by the T^-5 of its L/U0 scaling, and the roll sensor's noise comes from its readings'
scatter. Checked against the simulator's truth on the Otter USV (stiff 2 m catamaran, 0.1 deg
AHRS at 10 Hz: with the scaled PSD the filtered roll swung by degrees between readings, README
"Fleet") and on the containership (whose roll filter must not change), and on synthetic data
with a known noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.measurements import Kind, Measurement
from companion.core.scale import ShipScale
from companion.filter.prefilter import PreFilter, PreFilterConfig
from companion.inputs.nmea import NmeaParser
from sim_bridge.io.bridge import Bridge
from sim_bridge.io.nmea_out import NmeaRenderer
from sim_bridge.io.sensors import SensorConfig, SensorSuite
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

DEG = math.pi / 180.0


def _roll_errors(ship: str, units: float, cfg: PreFilterConfig, skip_units: float = 4.0):
    """Filtered roll minus the simulator's true roll (deg) at every estimator state after
    ``skip_units`` L/U0 of a 20/20 zig-zag with the ship's default instruments, and the
    pre-filter."""
    spec = Simulator(SimConfig(ship=ship), None).ship
    T = spec.time_s
    sim = Simulator(SimConfig(ship=ship, seed=0), get_scenario("zigzag20", T))
    bridge = Bridge(sim, SensorSuite(SensorConfig.for_ship(spec, seed=0)), NmeaRenderer(None))
    parser, pf = NmeaParser(), PreFilter(cfg, ShipScale(spec.length_m, spec.u0_mps))
    t_true, phi_true, errs = [0.0], [sim.truth.phi_rad], []
    for _ in range(int(round(units * T / sim.h))):
        outs = bridge.step()
        t_true.append(sim.truth.t_s)
        phi_true.append(sim.truth.phi_rad)
        for o in outs:
            for m in parser.parse(o.data.decode("ascii").strip(), o.t_s):
                pf.add(m)
        for s in pf.poll(sim.truth.t_s):
            if s.t_s > skip_units * T and s.ok("phi_rad"):
                errs.append(math.degrees(s.phi_rad - float(np.interp(s.t_s, t_true, phi_true))))
    return np.array(errs), pf


def test_otter_roll_follows_the_true_roll():
    """AHRS 0.1 deg (SensorConfig.for_ship), true roll 0.36 deg at most, estimator states at
    4.9 Hz (the 1 Hz GNSS sets the step): the learned filter is within 1.7x the sensor's own
    noise of the truth and never degrees off (0.14 deg RMS, 0.37 at worst); with the fixed
    scaled PSD (the old filter) it was 0.40 deg RMS, 3.2 deg at worst."""
    err, pf = _roll_errors("otter", 30.0, PreFilterConfig())
    assert len(err) > 150
    rms, worst = float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err)))
    assert rms < 0.17 and worst < 0.5, (rms, worst)
    # the AHRS's noise (0.1 deg white + 0.01 deg steps) as learned from its readings
    assert 0.07 < math.degrees(pf.roll_noise_rad) < 0.13
    assert pf.status()["roll_noise_deg"] == pytest.approx(math.degrees(pf.roll_noise_rad), abs=1e-4)
    old, _ = _roll_errors("otter", 30.0, PreFilterConfig(roll_psd_amplitude_deg=0.0))
    assert float(np.sqrt(np.mean(old ** 2))) > 1.8 * rms and float(np.max(np.abs(old))) > 2.0


def test_containership_roll_filter_stays_sharp():
    """The containership's 0.01 deg roll sensor on a 3 deg zig-zag roll (the roll the PSD is
    stated for): the same filter as before, within 0.01 deg RMS of the truth, the noise at
    its floor."""
    err, pf = _roll_errors("containership", 12.0, PreFilterConfig())
    old, _ = _roll_errors("containership", 12.0, PreFilterConfig(roll_psd_amplitude_deg=0.0))
    assert float(np.sqrt(np.mean(err ** 2))) < 0.01
    assert float(np.max(np.abs(err))) < 0.05
    assert float(np.sqrt(np.mean(err ** 2))) <= 1.05 * float(np.sqrt(np.mean(old ** 2)))
    assert pf.roll_noise_rad == pytest.approx(PreFilterConfig().roll_std_rad)
    assert pf.roll.q_scale == 1.0


def _synthetic(cfg: PreFilterConfig):
    """A 0.3 deg roll at 1 rad/s plus 0.1 deg white noise at 10 Hz on a 2 m, 1.5 m/s hull:
    the pre-filter and the RMS error of its roll / of the readings over the last half."""
    rng = np.random.default_rng(3)
    pf = PreFilter(cfg, ShipScale(2.0, 1.5))
    errs, raw = [], []
    for k in range(1200):
        t = 0.1 * k
        truth = 0.3 * DEG * math.sin(t)
        z = truth + 0.1 * DEG * rng.standard_normal()
        pf.add(Measurement(t, Kind.ROLL, (z,), "ahrs"))
        pf.add(Measurement(t, Kind.HEADING, (0.0,), "hdg"))
        for s in pf.poll(t):
            if k > 600 and s.ok("phi_rad") and abs(s.t_s - t) < 1e-9:
                errs.append(s.phi_rad - truth)
                raw.append(z - truth)
    return pf, float(np.sqrt(np.mean(np.square(errs))) / np.sqrt(np.mean(np.square(raw))))


def test_noise_and_process_noise_learned_on_a_known_signal():
    """The PSD from [ship] (L/U0 = 1.33 s): the noise is learned within 35 % (a running mean
    over 20 readings), the process noise scaled to (0.3 / 2)^2 at most (peak-held over 2 L/U0),
    and the roll estimate's error a third of the fixed PSD's, which follows the noise and
    extrapolates it (4.6x the readings' error)."""
    pf, ratio = _synthetic(PreFilterConfig())
    assert math.degrees(pf.roll_noise_rad) == pytest.approx(0.1, rel=0.35)
    assert 0.005 < pf.roll.q_scale <= (0.3 / 2.0) ** 2 * 1.05
    _, old = _synthetic(PreFilterConfig(roll_psd_amplitude_deg=0.0))
    assert old > 3.0 and ratio < old / 2.5

