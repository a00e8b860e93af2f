"""Current estimation (thesis sec. IV.B.4 eq. 4.14, sec. V.E.1: 290 deg / 1.5 kn recovered)
and the no-Doppler observer, against the simulator's injected current."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.filter.current import CurrentConfig, CurrentEstimator
from companion.filter.observer import CurrentObserver
from companion.formats.truth import to_ship_state, with_sensor_noise
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def _states(model="nonlinear", scenario="thesis", duration_s=600.0, waves=False, every=2):
    sim = Simulator(SimConfig(model=model, rudder_limit_deg=20, current_set_deg=290,
                              current_drift_kn=1.5, waves=waves, seed=3),
                    get_scenario(scenario) if isinstance(scenario, str) else scenario)
    samples = sim.run(duration_s)
    return [to_ship_state(s) for s in samples[::every]]  # 5 Hz


def _err(est):
    return (abs((est.set_deg - 290.0 + 180.0) % 360.0 - 180.0), abs(est.drift_kn - 1.5))


def _noisy(states, seed=1):
    """Sensor noise of the sim_bridge/sensors.py defaults (USCGC Healy, thesis table E.1)."""
    rng = np.random.default_rng(seed)
    return [with_sensor_noise(s, rng) for s in states]


def test_noise_free_current_recovered_290_1p5():
    est = CurrentEstimator()
    errs = []
    for s in _states():
        e = est.update(s)
        if e.valid:
            errs.append(_err(e))
    assert est.estimate.mode == "doppler" and est.estimate.valid
    assert est.samples_used > 100
    assert max(a for a, _ in errs) < 1.0 and max(b for _, b in errs) < 0.03
    # in fact exact to rounding, like the thesis' 290.02 / 1.50
    assert _err(est.estimate)[0] < 1e-6 and _err(est.estimate)[1] < 1e-6


def test_updates_only_at_low_turn_rate_and_rudder():
    cfg = CurrentConfig(gate_timeout_s=math.inf)
    est = CurrentEstimator(cfg)
    from sim_bridge.sim.manoeuvres import TurningCircle
    states = _states(scenario=TurningCircle(20.0, start_s=60.0), duration_s=300.0)
    used = []
    for s in states:
        n = est.samples_used
        est.update(s)
        if est.samples_used > n:
            used.append(s)
    assert used, "straight start must be used"
    for s in used:
        assert abs(s.r_radps) <= math.radians(est.cfg.max_turn_rate_degps) + 1e-12
        assert abs(s.delta_rad) <= math.radians(cfg.max_rudder_deg) + 1e-12
    assert 59.0 < used[-1].t_s < 62.0   # nothing once the turn is under way
    assert est.estimate.valid     # held through the turn
    # default: after gate_timeout_s without a quiet sample the gate opens (continuous manoeuvring)
    est2 = CurrentEstimator()
    for s in states:
        est2.update(s)
    assert est2.samples_used > len(used) and est2.estimate.valid
    assert abs(est2.estimate.drift_kn - 1.5) < 0.01


def test_noisy_current_with_waves_within_3deg_0p1kn():
    est = CurrentEstimator()
    states = _noisy(_states(waves=True))
    errs = []
    for s in states:
        e = est.update(s)
        if e.valid and s.t_s > 30.0:
            errs.append(_err(e))
    assert len(errs) > 500
    assert max(a for a, _ in errs) < 3.0
    assert max(b for _, b in errs) < 0.1


def test_wrong_rotation_would_fail():
    """The same data with the heading-rotation sign flipped must miss by far: the tolerance
    above is not loose enough to pass a wrong eq. 4.14."""
    s = _states(scenario="straight", duration_s=20.0)[-1]
    wrong = dataclasses.replace(s, psi_rad=-s.psi_rad + 0.5)
    est = CurrentEstimator(CurrentConfig(window=1))
    e = est.update(wrong)
    assert _err(e)[0] > 3.0 or _err(e)[1] > 0.1


def _linear_model(h):
    import pathlib
    import sys
    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    from test_predict import true_linear
    return true_linear(h)


@pytest.mark.parametrize("log", ["longitudinal", "none"])
def test_no_doppler_observer_recovers_current_and_sway(log):
    """No transverse water speed (and, for 'none', no log at all): the observer on GPS
    velocity, heading and the (true linear) model recovers current and sway."""
    model = _linear_model(0.2)
    drop = {"v_mps"} if log == "longitudinal" else {"v_mps", "u_mps"}
    est = CurrentEstimator(observer=CurrentObserver())
    states = _states(model="linear", scenario="zigzag20", duration_s=600.0)
    sway_err = []
    errs = []
    for s in states:
        s2 = dataclasses.replace(s, valid=s.valid - drop)
        e = est.update(s2, model)
        if s.t_s > 200.0:
            assert e.mode == "observer"
            errs.append(_err(e))
            sway_err.append(abs(e.sway_mps - s.v_mps))
    assert est.estimate.valid
    assert max(a for a, _ in errs) < 3.0 and max(b for _, b in errs) < 0.1
    assert max(sway_err) < 0.1
    # sway is large here (20 deg zig-zag), so v = 0 would not pass
    assert max(abs(s.v_mps) for s in states) > 1.0


def test_no_doppler_observer_with_the_identified_model_on_the_nonlinear_ship():
    """The bench's no-Doppler loop: the identifier learns sway from the observer, which runs on
    the identifier's model (nonlinear ship, thesis excitation). With the current a slow random
    walk (0.03 m/s per hour) and the model trusted less than the GPS, the cross-heading
    ambiguity stays with the sway, not the current: sway within 0.03 m/s and current within
    1 deg / 0.05 kn after 300 s (the former tuning, current 0.002 and model 0.005 m/s/sqrt(s),
    let the loop drift to 0.16 m/s and 9 deg). With the pipeline's settings for this sway
    (no ELS noise terms, no cond reset: IdentConfig.nc_observer_sway) the worst sway is 0.017
    m/s and the worst drift 0.041 kn (0.021 m/s: 0.015 L over the containership's 120 s),
    against 0.022 m/s and 0.022 kn with the thesis' nc 5 and reset, whose models' paths were
    2-3x farther off (bench/fleet.py no_doppler rows)."""
    from companion.ident.identify import IdentConfig, Identifier
    est = CurrentEstimator(observer=CurrentObserver())
    ident = Identifier(IdentConfig().for_sway(logged=False))   # the pipeline's settings for it
    model = None
    sway, cur = [], []
    for k, s in enumerate(_states()):
        s2 = dataclasses.replace(s, valid=s.valid - {"v_mps"})
        e = est.update(s2, model)
        if math.isfinite(e.sway_mps):
            ident.update(dataclasses.replace(s2, v_mps=e.sway_mps, valid=s2.valid | {"v_mps"}))
        if k % 5 == 0:
            model = ident.snapshot()
        if s.t_s > 300.0:
            sway.append(abs(e.sway_mps - s.v_mps))
            cur.append(_err(e))
    assert model.usable and est.estimate.mode == "observer"
    assert max(sway) < 0.03
    assert max(a for a, _ in cur) < 1.0 and max(b for _, b in cur) < 0.05


def test_gate_stays_open_through_continuous_manoeuvring():
    """A zig-zag never passes the quiet gate: after gate_timeout_s the turning samples are used
    until a quiet sample comes again (every state, not one per timeout: that froze the estimate
    at what the first straight leg gave, its GPS velocity error with it; bench/fleet.py 1:50
    model with the ship's 2 Hz GPS: current 0.06 m/s off = 0.29 L over the horizon)."""
    est = CurrentEstimator()
    states = _noisy(_states(scenario="zigzag20", duration_s=600.0))
    t_open = None
    used_open = n_open = 0
    for s in states:
        k = est.samples_used
        est.update(s)
        if s.t_s > 60.0 + est.cfg.gate_timeout_s + 10.0 and not est._quiet(s):
            t_open = t_open or s.t_s
            n_open += 1
            used_open += est.samples_used > k
    assert t_open is not None and n_open > 500
    assert used_open > 0.9 * n_open
    assert est.estimate.valid and _err(est.estimate)[0] < 3.0 and _err(est.estimate)[1] < 0.1
