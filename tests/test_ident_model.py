"""One model definition (companion.ident.model): the scalar step, the ensemble step, the skill
check's rates and the regression's columns are the same arithmetic; the model file refuses a
warm start into another structure, scale or vessel (companion.ident.persistence)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier
from companion.ident.model import step_coefs
from companion.ident.terms import surge_columns
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


@pytest.fixture(scope="module")
def ident():
    sim = Simulator(SimConfig(rudder_limit_deg=20), get_scenario("zigzag10"))
    ident = Identifier(IdentConfig(), vessel="test ship")
    for k in range(1200):
        tr = sim.step()
        if k % 2 == 0:
            ident.update(to_ship_state(tr))
    return ident


ARGS = [(-0.3, 0.001, 0.005, -0.02, 0.1, 6.8), (0.5, -0.002, -0.004, 0.03, -0.2, 5.9)]


def test_ensemble_members_step_exactly_like_single_models(ident):
    m = ident.snapshot()
    rng = np.random.default_rng(1)
    ens = m.draw(6, rng)
    for first in (False, True):
        for a in ARGS:
            n = ens.n
            vec = [np.full(n, x) for x in a[:4]]
            v, p, r = ens.lateral_step(*vec, a[4], np.full(n, a[5]), first, np.full(n, a[5] * 0.99))
            u = ens.surge_step(np.full(n, a[5]), vec[0], vec[2], 0.01, 4900.0, first)
            for j in range(n):
                th = [ens.draws[o][j] for o in m.outputs]
                k = step_coefs(m.structure, th, m.eps, ens.draws["u"][j], m.surge_eps)
                assert k.lateral(*a, first, a[5] * 0.99) == (v[j], p[j], r[j])
                assert k.surge(a[5], a[0], a[2], 0.01, 4900.0, first) == u[j]
    # member 0 is the mean model, the others differ
    assert m.lateral_step(*ARGS[0], False) == tuple(x[0] for x in ens.lateral_step(
        *[np.full(6, x) for x in ARGS[0][:4]], ARGS[0][4], np.full(6, ARGS[0][5]), False))
    assert len(set(ens.coefs.c[0].tolist())) == 6


def test_draws_follow_the_estimated_covariance(ident):
    m = ident.snapshot()
    ens = m.draw(4000, np.random.default_rng(2))
    for est in m.estimates:
        d = ens.draws[est.output][1:, : est.n_base]
        sd = np.sqrt(np.diag(est.cov)[: est.n_base])
        assert np.allclose(d.std(axis=0), sd, rtol=0.1)
        assert np.allclose(d.mean(axis=0), est.theta[: est.n_base], atol=0.1 * sd.max())
        assert est.sigma2 > 0


def test_estimates_are_named_and_scaled_by_the_residual_variance(ident):
    m = ident.snapshot()
    names = [e.output for e in m.estimates]
    assert names == ["v", "p", "r", "u"]
    for est, e in zip(m.estimates, ident.est + [ident.surge_est]):
        assert len(est.columns) == len(est.theta) == est.cov.shape[0]
        assert est.columns[:4] == ("v", "p", "r", "phi") or est.output == "u"
        assert np.array_equal(est.cov, e.P * e.resid_var)
        assert est.sigma2 == e.resid_var


def test_skill_rates_are_the_prediction_step(ident):
    """The skill check integrates the prime-I rates; the predictor's step is x' + tau rate."""
    m = ident.snapshot()
    k = m._k
    L, h = m.length_m, m.h_s
    for (v, p, r, phi, d, U) in ARGS:
        x = (v / U, p * L / U, r * L / U, phi)
        q = k.rates(*x, d, (m.u0_mps / U) ** 2)
        tau = h * U / L
        want = ((x[0] + tau * q[0]) * U, (x[1] + tau * q[1]) * U / L, (x[2] + tau * q[2]) * U / L)
        assert m.lateral_step(v, p, r, phi, d, U, False) == pytest.approx(want, rel=1e-14)


def test_surge_step_is_the_regression_columns(ident):
    m = ident.snapshot()
    s = m.structure
    u, v, r, dsq, nn = 6.5, 0.3, 0.004, 0.02, 4000.0
    cols = surge_columns(u, v, r, dsq, nn, s.u0_mps, s.length_m, s.n_ref_rpm, s.surge_terms)
    acc = float(np.dot(m.surge_a, cols))
    want = u + m.h_s * acc * s.u0_mps ** 2 / s.length_m
    assert m.surge_step(u, v, r, dsq, nn, False) == pytest.approx(want, rel=1e-13)


@pytest.mark.parametrize("kind", ["yaw", "sway_yaw"])
def test_reduced_structures_hold_what_they_lack(kind):
    sim = Simulator(SimConfig(rudder_limit_deg=20), get_scenario("zigzag10"))
    ident = Identifier(IdentConfig(model=kind))
    for k in range(600):
        tr = sim.step()
        if k % 2 == 0:
            ident.update(to_ship_state(tr))
    m = ident.snapshot()
    v, p, r = m.lateral_step(0.3, 0.01, 0.004, 0.02, 0.1, 7.0, False)
    assert p == 0.0
    if kind == "yaw":
        assert v == 0.3
    else:
        assert v != 0.3
    assert r != 0.004 and math.isfinite(r)


def test_warm_start_into_the_same_ship_and_structure(ident):
    d = ident.to_dict()
    w = Identifier.from_dict(d, ident.cfg, vessel="test ship")
    assert w.warm_start.startswith("accepted")
    assert np.array_equal(w.est[2].theta, ident.est[2].theta)
    assert w.snapshot().lateral_step(*ARGS[0], False) == ident.snapshot().lateral_step(*ARGS[0], False)


@pytest.mark.parametrize("change,why", [
    (dict(length_m=100.0), "length_m"),
    (dict(u0_mps=5.0), "u0_mps"),
    (dict(lateral_terms=("|r|r",)), "terms"),
    (dict(model="sway_yaw"), "kind"),
    (dict(surge="constant"), "surge"),
])
def test_warm_start_into_another_structure_is_refused(ident, change, why):
    cfg = dataclasses.replace(ident.cfg, **change)
    w = Identifier.from_dict(ident.to_dict(), cfg, vessel="test ship")
    assert w.warm_start.startswith("refused:") and why in w.warm_start
    assert "\n" not in w.warm_start
    assert w.n_updates == 0 and not np.any(w.est[0].theta)
    assert "warm start refused" in w.snapshot().status


def test_warm_start_from_another_vessel_or_an_old_file_is_refused(ident):
    w = Identifier.from_dict(ident.to_dict(), ident.cfg, vessel="other ship")
    assert "vessel 'test ship'" in w.warm_start
    old = dict(ident.to_dict(), version=1)
    old.pop("structure")
    assert "version" in Identifier.from_dict(old, ident.cfg).warm_start
    assert Identifier.from_dict({"garbage": 1}, ident.cfg).warm_start.startswith("refused")


def test_structure_follows_the_sensors_down_and_up():
    """No roll sensor: the default sway-roll-yaw runs sway-yaw after structure_switch_LU and
    says why; the roll sensor back, it moves up again; a saved sway-yaw warm-starts sway-yaw."""
    sim = Simulator(SimConfig(rudder_limit_deg=20), get_scenario("zigzag10"))
    cfg = IdentConfig(structure_switch_LU=1.0)        # 25 s for the containership
    ident = Identifier(cfg, vessel="v")
    states = []
    for k in range(4000):
        tr = sim.step()
        if k % 2 == 0:
            states.append(to_ship_state(tr))
    no_roll = [dataclasses.replace(s, valid=s.valid - {"p_radps", "phi_rad"}) for s in states[:1000]]
    for s in no_roll:
        ident.update(s)
    m = ident.snapshot()
    assert m.kind == "sway_yaw" and ident.n_updates > 700 and ident.n_restructures == 1
    assert m.status.startswith("sway_yaw (no roll sensor)")
    saved = ident.to_dict()
    for s in states[1000:]:
        ident.update(s)
    assert ident.snapshot().kind == "sway_roll_yaw" and ident.n_restructures == 2
    w = Identifier.from_dict(saved, cfg, vessel="v")
    assert w.warm_start.startswith("accepted") and w.snapshot().kind == "sway_yaw"
