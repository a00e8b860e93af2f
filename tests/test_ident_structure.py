"""Model structure by excitation, physical bounds inside the regression, no flapping
(companion.ident.identify; docs/design.md sec. 5). Judged against the simulator's truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier, RollExcitation
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def _states(ship: str, scenario: str, units: float, every: int = 2):
    sim = Simulator(SimConfig(ship=ship, seed=0), None)
    T = sim.ship.time_s
    sim = Simulator(SimConfig(ship=ship, seed=0), get_scenario(scenario, T))
    out = [to_ship_state(sim.step()) for _ in range(int(units * T / sim.h))]
    return sim.ship, out[::every]


@pytest.fixture(scope="module")
def container_zigzag20():
    return _states("containership", "zigzag20", 20.0)


def _cfg(spec, **kw) -> IdentConfig:
    return IdentConfig(length_m=spec.length_m, u0_mps=spec.u0_mps, **kw)


def test_roll_excitation_hysteresis_against_the_sensor_noise():
    ex = RollExcitation(math.radians(0.02), 10.0, 3.0, memory_s=100.0, slow_s=250.0)
    rng = np.random.default_rng(1)
    t = 0.0
    for _ in range(2000):                       # noise alone (and a 2 deg list): not excited
        t += 0.2
        assert not ex.add(t, math.radians(2.0 + 0.02 * rng.standard_normal()))
    assert "not excited" in ex.why() and "sensor noise 0.02 deg" in ex.why()
    for _ in range(200):                        # a 1 deg roll oscillation: excited
        t += 0.2
        ex.add(t, math.radians(2.0 + math.sin(0.3 * t)))
    assert ex.excited
    for _ in range(100):                        # calm again: stays on until the RMS decays below 3 sigma
        t += 0.2
        ex.add(t, math.radians(2.0 + 0.02 * rng.standard_normal()))
    assert ex.excited
    for _ in range(3000):
        t += 0.2
        ex.add(t, math.radians(2.0 + 0.02 * rng.standard_normal()))
    assert not ex.excited


def test_unexcited_roll_runs_sway_yaw_and_says_why():
    """The KVLCC2 (3-DOF: no roll at all) with a roll sensor's noise: the roll rows would be
    identified from noise, so the identifier runs sway-yaw although roll is measured; the
    containership's zig-zag (2-3 deg roll) stays sway-roll-yaw."""
    spec, states = _states("kvlcc2", "zigzag10", 12.0)
    rng = np.random.default_rng(0)
    ident = Identifier(_cfg(spec), vessel="v")
    for s in states:
        ident.update(dataclasses.replace(s, phi_rad=math.radians(0.01) * rng.standard_normal(),
                                         p_radps=math.radians(0.005) * rng.standard_normal()))
    m = ident.snapshot()
    assert m.kind == "sway_yaw" and ident.n_restructures == 1
    assert "roll not excited" in m.status and "deg RMS" in m.status
    assert m.usable, m.status
    cspec, cstates = _states("containership", "zigzag10", 8.0)
    c = Identifier(_cfg(cspec), vessel="c")
    for s in cstates:
        c.update(s)
    assert c.snapshot().kind == "sway_roll_yaw" and c.n_restructures == 0


@pytest.mark.parametrize("roll", [True, False])
@pytest.mark.parametrize("bias_deg", [0.0, 3.0])
def test_rudder_bias_within_1_deg_of_the_truth(container_zigzag20, roll, bias_deg):
    """The published rudder bias against the simulator's truth: none in the data, or a 3 deg
    rudder sensor bias. After the 12 L/U0 warm-up every estimate is within 1 deg of the truth
    with the roll rows and without (the bias term of each fast row also takes up the
    nonlinear hull's misfit over a zig-zag half-period, measured up to 2.1 deg without roll;
    the published bias has the slow memory ``bias_memory_LU``, docs/design.md sec. 5). The
    hull damps all the while (own linear coefficients and cross-flow drag terms <= 0)."""
    spec, states = container_zigzag20
    ident = Identifier(_cfg(spec), vessel="v")
    T = spec.length_m / spec.u0_mps
    b = []
    for s in states:
        s = dataclasses.replace(s, delta_rad=s.delta_rad + math.radians(bias_deg))
        if not roll:
            s = dataclasses.replace(s, valid=s.valid - {"p_radps", "phi_rad"})
        ident.update(s)
        if s.t_s > 12 * T and s.t_s % 5.0 < 0.3:
            m = ident.snapshot()
            b.append(math.degrees(m.bias_rudder_rad) - bias_deg)
            yaw = m.outputs.index("r")
            assert m.N_p[yaw][m.terms.index("|r|r")] <= 1e-12
            assert m.N_p[m.outputs.index("v")][m.terms.index("|v|v")] <= 1e-12
            assert all(m.A_p[i][m.states.index(o)] <= 1e-12 for i, o in enumerate(m.outputs))
    assert ident.snapshot().kind == ("sway_roll_yaw" if roll else "sway_yaw")
    assert len(b) > 20 and float(np.max(np.abs(b))) < 1.0, np.round(b, 2)


def test_bias_bounded_inside_the_regression(container_zigzag20):
    """A 10 deg rudder sensor bias is beyond the configured 5 deg: the bias term stays within
    the bound while the regression goes on (the other columns take up the rest)."""
    spec, states = container_zigzag20
    ident = Identifier(_cfg(spec, model="sway_yaw"), vessel="v")
    b = math.radians(10.0)
    T = spec.length_m / spec.u0_mps
    for s in states:
        ident.update(dataclasses.replace(s, delta_rad=s.delta_rad + b))
        if s.t_s > 4 * T and s.t_s % 5.0 < 0.3:
            m = ident.snapshot()
            yaw = m.outputs.index("r")
            assert abs(m.e0_p[yaw] / m.B_p[yaw]) <= math.radians(5.0) + 1e-9   # the yaw row: exact
            # the bias reported (least squares over the rows): the sway row may also hold a
            # log misalignment of up to 5 deg
            assert abs(math.degrees(m.bias_rudder_rad)) <= 5.25
    free = Identifier(_cfg(spec, model="sway_yaw", bias_max_deg=0.0), vessel="v")
    for s in states:
        free.update(dataclasses.replace(s, delta_rad=s.delta_rad + b))
    assert abs(math.degrees(free.snapshot().bias_rudder_rad)) > 7.0   # unbounded: finds it


def test_no_roll_sway_yaw_usable_without_flapping(container_zigzag20):
    """The containership without a roll sensor: sway-yaw is published from 8 L/U0 on with at
    most one usability change per usable_dwell_LU."""
    spec, states = container_zigzag20
    ident = Identifier(_cfg(spec), vessel="v")
    T = spec.length_m / spec.u0_mps
    flags = []
    for s in states:
        ident.update(dataclasses.replace(s, valid=s.valid - {"p_radps", "phi_rad"}))
        if s.t_s > 8 * T:
            flags.append(ident.usable)
    assert np.mean(flags) > 0.9
    changes = sum(a != b for a, b in zip(flags, flags[1:]))
    assert changes <= 1
