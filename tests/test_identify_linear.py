"""Identification on the linear containership (thesis sec. V.A, V.E.2) against the true matrices
of docs/containership.md sec. 2 (state order there v, r, p, phi; ours v, p, r, phi)."""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import math

import numpy as np
import pytest
from scipy.linalg import expm

from companion.core.state import ShipState
from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier
from companion.ident.linear import prime_scale
from sim_bridge.sim.manoeuvres import thesis_excitation
from sim_bridge.sim.simulator import SimConfig, Simulator

L, U0 = 175.0, 7.0
# docs/containership.md sec. 2, order v r p phi
A_TRUE_VRP = np.array([[-0.0229832, -2.77905, -0.0920590, -0.116933],
                       [-0.000951134, -0.104688, 0.00994907, 7.51062e-07],
                       [0.00203869, -0.298553, -0.0198093, -0.0448522],
                       [0.0, 0.0, 1.0, 0.0]])
B_TRUE_VRP = np.array([-0.0489579, 0.00241670, 0.00357681, 0.0])
PERM = [0, 2, 1, 3]                      # v r p phi -> v p r phi
A_TRUE = A_TRUE_VRP[np.ix_(PERM, PERM)]
B_TRUE = B_TRUE_VRP[PERM]
EIG_TRUE = np.linalg.eigvals(A_TRUE)
ROLL_OMEGA = abs(EIG_TRUE[np.argmax(np.abs(EIG_TRUE.imag))])     # |lambda| of the roll pair
VALID = frozenset({"u_mps", "v_mps", "p_radps", "r_radps", "phi_rad", "delta_rad"})
# The thesis' verification build-up (ch. V.A) identifies the thesis' linear model; the default
# model adds nonlinear steering terms (companion.ident.identify, thesis ch. VI), tested separately.
THESIS = dict(lateral_terms=(), surge="constant", diff_window_s=0.0)


def eig_error(est: np.ndarray, true: np.ndarray) -> float:
    """Worst relative eigenvalue error |est - true| / |true| under the best pairing."""
    if len(est) != len(true) or not np.all(np.isfinite(est)):
        return math.inf
    return min(max(abs(est[list(p)] - true) / np.abs(true))
               for p in itertools.permutations(range(len(true))))


@functools.cache
def linear_states() -> tuple[ShipState, ...]:
    sim = Simulator(SimConfig(model="linear", rudder_limit_deg=20, integrator="rk4", step_s=0.2,
                              seed=0), thesis_excitation())
    return tuple(to_ship_state(s) for s in sim.run(600.0))


def run(states, cfg: IdentConfig, true_eig, every=5):
    """Feed states; return (identifier, time after which the eigenvalue error stays < 10 %)."""
    ident = Identifier(cfg)
    last_bad = 0.0
    errs = []
    for i, s in enumerate(states):
        ident.update(s)
        if i % every == 0 or i == len(states) - 1:
            e = eig_error(ident._eigs(ident._lateral_params()[0]), true_eig)
            errs.append(e)
            if e > 0.10:
                last_bad = s.t_s
    return ident, last_bad, errs


def decoupled_states(keep: list[int], U_of_t=None) -> list[ShipState]:
    """Truth from a sub-block of the true model (order v p r phi) driven by the simulator's
    own rudder history; ``U_of_t`` scales the prime-invariant model to other speeds."""
    src = linear_states()
    Ap = (L / U0) * (A_TRUE * (1 / prime_scale(("v", "p", "r", "phi"), U0, L))[None, :]) \
        * prime_scale(("v", "p", "r", "phi"), U0, L)[:, None]
    Bp = (L / U0) * B_TRUE * prime_scale(("v", "p", "r", "phi"), U0, L)
    x = np.zeros(4)
    out = []
    n_sub = 8
    cache: dict = {}
    for k, s in enumerate(src):
        U = U_of_t(s.t_s) if U_of_t else U0
        vals = dict(v_mps=x[0], p_radps=x[1], r_radps=x[2], phi_rad=x[3])
        out.append(ShipState(t_s=s.t_s, u_mps=math.sqrt(U * U - x[0] ** 2), delta_rad=s.delta_rad, valid=VALID, **vals))
        if k + 1 == len(src):
            break
        d0, d1 = s.delta_rad, src[k + 1].delta_rad
        h = (src[k + 1].t_s - s.t_s) / n_sub
        E = cache.get((U, h))
        if E is None:
            S = prime_scale(("v", "p", "r", "phi"), U, L)
            A = (U / L) * (Ap * S[None, :]) / S[:, None]
            B = (U / L) * Bp / S
            M = np.zeros((5, 5))
            M[np.ix_(keep, keep)] = A[np.ix_(keep, keep)]
            M[keep, 4] = B[keep]
            E = cache[(U, h)] = expm(M * h)
        for j in range(n_sub):       # rudder linear within the step (the servo moves)
            x = E[:4, :4] @ x + E[:4, 4] * (d0 + (d1 - d0) * (j + 0.5) / n_sub)
    return out


def test_sway_roll_yaw_matches_true_A_B():
    ident, t_conv, errs = run(linear_states(), IdentConfig(**THESIS), EIG_TRUE)
    m = ident.snapshot()
    print(f"\nsway-roll-yaw ELS nc=5: eigenvalues within 10 % from t = {t_conv:.0f} s "
          f"(thesis ~250 s); final worst error {errs[-1]:.4f}; eig {np.round(m.eig, 5)}")
    assert m.converged and m.usable
    assert t_conv < 300.0
    assert errs[-1] < 0.05
    roll = m.eig[np.argmax(np.abs(m.eig.imag))]
    assert abs(abs(roll) - ROLL_OMEGA) / ROLL_OMEGA < 0.05
    # identified continuous A, B (dimensional, order v p r phi) against the true matrices
    scale = np.abs(A_TRUE).max(axis=1, keepdims=True)
    rel = np.abs(m.A - A_TRUE) / scale
    print("A rel. error (row-scaled):\n", np.round(rel, 3))
    assert rel[:3].max() < 0.1
    np.testing.assert_allclose(m.B[:3], B_TRUE[:3], rtol=0.1)
    # Nomoto gain = true static yaw-rate gain r/delta
    K_true = float(-np.linalg.solve(A_TRUE, B_TRUE)[2])
    assert m.K_nomoto_1ps == pytest.approx(K_true, rel=0.05)


def test_rls_converges_faster_noise_free():
    ident, t_conv, errs = run(linear_states(), IdentConfig(nc=0, **THESIS), EIG_TRUE)
    print(f"\nsway-roll-yaw RLS: within 10 % from t = {t_conv:.0f} s; final {errs[-1]:.4f}")
    assert t_conv < 250.0 and errs[-1] < 0.03


@pytest.mark.parametrize("model,keep,thesis_s", [("yaw", [2], 30.0), ("sway_yaw", [0, 2], 65.0)])
def test_yaw_and_sway_yaw_models_converge(model, keep, thesis_s):
    states = decoupled_states(keep)
    A = A_TRUE[np.ix_(keep, keep)]
    true = np.linalg.eigvals(A)
    ident, t_conv, errs = run(states, IdentConfig(model=model, **THESIS), true, every=1)
    m = ident.snapshot()
    # first excitation at 30 s: report convergence time from the first rudder order
    print(f"\n{model}: eigenvalues within 10 % {t_conv - 30:.0f} s after the first rudder order "
          f"(thesis ~{thesis_s:.0f} s); final error {errs[-1]:.2e}; K {m.K_nomoto_1ps:.4f} "
          f"T {m.T_nomoto_s:.1f}")
    assert t_conv - 30.0 < 2 * thesis_s
    assert errs[-1] < 0.02
    assert m.converged
    if model == "yaw":
        assert m.K_nomoto_1ps == pytest.approx(-B_TRUE[2] / A_TRUE[2, 2], rel=0.02)
        assert m.T_nomoto_s == pytest.approx(-1 / A_TRUE[2, 2], rel=0.02)


def test_on_coupled_data_simpler_models_settle():
    """Yaw and sway-yaw on the full (rolling) linear ship: estimates settle (converged flag)."""
    for model in ("yaw", "sway_yaw"):
        ident = Identifier(IdentConfig(model=model, **THESIS))
        for s in linear_states():
            ident.update(s)
        m = ident.snapshot()
        assert m.converged and np.all(np.isfinite(m.eig)), model


def test_parameters_do_not_drift_with_speed():
    """Prime-invariant truth: 600 s of excitation at 7 m/s, then the same at 4.5 m/s (dimensional
    dynamics 36 % slower): the delta-form prime-I estimates stay put (docs/design.md sec. 3)."""
    slow = [dataclasses.replace(s, t_s=s.t_s + 610.0)
            for s in decoupled_states([0, 1, 2, 3], lambda t: 4.5)]
    ident = Identifier(IdentConfig(nc=0, **THESIS))
    for s in decoupled_states([0, 1, 2, 3]):
        ident.update(s)
    at300 = ident.snapshot()
    for s in slow:
        ident.update(s)
    end = ident.snapshot()
    e300, eend = eig_error(at300.eig, EIG_TRUE), eig_error(end.eig, EIG_TRUE)
    print(f"\nspeed change: eig error (at U0) after 600 s at 7 m/s {e300:.4f}, after 600 s more "
          f"at 4.5 m/s {eend:.4f}")
    assert e300 < 0.05 and eend < 0.05
    np.testing.assert_allclose(end.A_p, at300.A_p, atol=0.1 * np.abs(at300.A_p).max())


def test_biases_recovered():
    """Sec. V.E.2: rudder sensor reads +1.5 deg, roll sensor -2 deg (truth unbiased)."""
    st = [dataclasses.replace(s, delta_rad=s.delta_rad + math.radians(1.5),
                              phi_rad=s.phi_rad - math.radians(2.0)) for s in linear_states()]
    ident = Identifier(IdentConfig(**THESIS))
    worst = 0.0
    for s in st:
        ident.update(s)
        if s.t_s >= 440 and int(round(s.t_s * 5)) % 5 == 0:
            m = ident.snapshot()
            worst = max(worst, abs(math.degrees(m.bias_rudder_rad) - 1.5),
                        abs(math.degrees(m.bias_roll_rad) + 2.0))
    m = ident.snapshot()
    print(f"\nbiases at 600 s: rudder {math.degrees(m.bias_rudder_rad):.3f} deg (1.5), roll "
          f"{math.degrees(m.bias_roll_rad):.3f} deg (-2); worst 440-600 s {worst:.3f} deg")
    assert worst < 0.3


def test_snapshot_protocol_and_warm_start():
    ident = Identifier(IdentConfig())
    states = linear_states()
    for s in states[:2000]:
        ident.update(s)
    d = json.loads(json.dumps(ident.to_dict()))
    warm = Identifier.from_dict(d)
    m1, m2 = ident.snapshot(), warm.snapshot()
    np.testing.assert_allclose(m2.A_p, m1.A_p)
    # the true model's one-step response vs the snapshot's (PredictionModel.lateral_step)
    s = states[2000]
    v, p, r = m1.lateral_step(s.v_mps, s.p_radps, s.r_radps, s.phi_rad, s.delta_rad, 7.0, False)
    nxt = states[2001]
    assert abs(r - nxt.r_radps) < 2e-4 and abs(p - nxt.p_radps) < 2e-4 and abs(v - nxt.v_mps) < 5e-3
    assert m1.surge_step(7.0, 0.0, 0.0, 0.0, 0.0, True) == 7.0
    row = m1.params_row()
    assert all(isinstance(k, str) and isinstance(v, float) for k, v in row.items())
    assert {"f_v_v", "g_r", "e0_p", "c_v_5", "eig1_re", "bias_roll_deg", "trace_v", "cond_r"} <= set(row)
    # invalid states are skipped and counted
    bad = dataclasses.replace(states[10], valid=frozenset())
    n = ident.n_invalid
    assert ident.update(bad) is False and ident.n_invalid == n + 1


# ---- the default model (nonlinear terms, integrated regression) and the fast logarithm ------

def test_default_model_on_the_linear_ship():
    """The nonlinear steering terms have true coefficients 0 here: the default model must still
    find the true linear dynamics, and its terms must contribute little over the data."""
    ident, _, errs = run(linear_states(), IdentConfig(), EIG_TRUE)
    m = ident.snapshot()
    from companion.ident.terms import LATERAL_TERMS
    lin = non = 0.0
    for s in linear_states()[1500::25]:
        U = math.hypot(s.u_mps, s.v_mps)
        x = np.array([s.v_mps / U, s.p_radps * L / U, s.r_radps * L / U, s.phi_rad])
        t = np.array([LATERAL_TERMS[n](x[0], x[1], x[2], x[3], (U0 / U) ** 2, s.delta_rad) for n in m.terms])
        lin = max(lin, float(np.abs(m.A_p @ x).max()))
        non = max(non, float(np.abs(m.N_p @ t).max()))
    print(f"\ndefault model on the linear ship: final eig error {errs[-1]:.4f}; terms' largest rate "
          f"{non:.2e} vs linear part {lin:.2e}; terms {m.terms}")
    assert errs[-1] < 0.05
    assert non < 0.05 * lin
    assert m.usable


def _logm_reference(F, G, E, tau):
    from scipy.linalg import logm
    n = F.shape[0]
    M = np.eye(n + 2)
    M[:n, :n], M[:n, n], M[:n, n + 1] = F, G, E
    Lm = np.real(logm(M)) / tau
    return Lm[:n, :n], Lm[:n, n], Lm[:n, n + 1]


def test_eigen_logarithm_equals_scipy_logm():
    """Eq. 4.10 through eig(F) (companion.ident.identify.continuous_from_discrete) against scipy's
    logm of the augmented [[F G E], [0 1 0], [0 0 1]]: the true linear ship discretised, the
    identified model, and a defective F (falls back to logm)."""
    from companion.ident.linear import continuous_from_discrete
    tau = 0.2 * U0 / L
    M = np.zeros((6, 6))
    M[:4, :4] = A_TRUE * (L / U0)          # prime time: d/dt' = (L/U) d/dt
    M[:4, 4] = B_TRUE * (L / U0)
    M[:4, 5] = [1e-3, -2e-4, 5e-4, 0.0]
    Md = expm(M * tau)
    cases = [(Md[:4, :4], Md[:4, 4], Md[:4, 5])]
    m = Identifier(IdentConfig(**THESIS))
    for s in linear_states()[:1500]:
        m.update(s)
    from companion.ident.linear import augmented_F
    A_p, B_p, e0_p, *_ = m._lateral_params()
    F = augmented_F(A_p, m.outputs, m.states, tau, "trapezoid")
    cases.append((F, np.r_[tau * B_p, 0.0], np.r_[tau * e0_p, 0.0]))
    J = np.array([[0.99, 1.0, 0, 0], [0, 0.99, 0, 0], [0, 0, 0.95, 0.01], [0, 0, -0.01, 0.95]])
    cases.append((J, np.array([0.1, 0.2, 0.0, 0.1]), np.array([0.0, 0.01, 0.0, 0.0])))
    for F, G, E in cases:
        got = continuous_from_discrete(F, G, E, tau)
        ref = _logm_reference(F, G, E, tau)
        for a, b in zip(got, ref):
            np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-9 * max(1.0, np.abs(b).max()))
    # and the first case is the true continuous model
    got = continuous_from_discrete(*cases[0], tau)
    np.testing.assert_allclose(got[0], M[:4, :4], atol=1e-9)
    np.testing.assert_allclose(got[1], M[:4, 4], atol=1e-9)


def _euler_prime_data(noise_r=0.0, seed=0, n=6000):
    """States of a known prime-I delta-form model x' += tau (A' x' + B' d + e0' + N' t(x'))
    (the identifier's own model structure, mean rudder over the step) at U = 7 m/s, under
    random rudder steps; measurement noise on r (rad/s) optional."""
    from companion.ident.terms import LATERAL_TERMS
    rng = np.random.default_rng(seed)
    S = prime_scale(("v", "p", "r", "phi"), U0, L)
    Ap = (L / U0) * (A_TRUE * (1 / S)[None, :]) * S[:, None]
    Bp = (L / U0) * B_TRUE * S
    terms = ("|v|v", "|r|r", "|v|r", "|r|v", "phi_U2")
    Np = np.array([[-2.0, 0.3, 0.5, -0.8, 0.0], [0.05, -0.02, 0.01, 0.03, 0.0], [0.4, -0.6, -0.9, 0.2, 0.0]])
    e0 = np.array([1e-3, -2e-4, 3e-4])
    tau = 0.2 * U0 / L
    d = np.repeat(np.radians(rng.uniform(-20, 20, n // 50 + 1)), 50)[: n + 1]
    x = np.zeros(4)
    out = []
    for k in range(n):
        s = ShipState(t_s=0.2 * k, u_mps=math.sqrt(U0 ** 2 - (x[0] * U0) ** 2), v_mps=x[0] * U0,
                      p_radps=x[1] * U0 / L, r_radps=x[2] * U0 / L + noise_r * rng.normal(),
                      phi_rad=x[3], delta_rad=d[k], valid=VALID)
        out.append(s)
        t = np.array([LATERAL_TERMS[nm](x[0], x[1], x[2], x[3], 1.0) for nm in terms])
        rate = Ap[:3] @ x + Bp[:3] * 0.5 * (d[k] + d[k + 1]) + e0 + Np @ t
        phi1 = x[3] + tau * x[1]
        x[:3] += tau * rate
        x[3] = phi1
    return out, Ap[:3], Bp[:3], e0, Np, terms


@pytest.mark.parametrize("window_s", [0.0, 4.0])
def test_terms_and_integrated_regression_recover_a_known_model(window_s):
    """Noise free, the identified A', B', e0' and the nonlinear N' equal the generating ones for
    the one-step delta form and for the regression integrated over 4 s alike (the integrated
    form is exact for the same model)."""
    states, Ap, Bp, e0, Np, terms = _euler_prime_data()
    # lam = 1 and a large P0: plain least squares (P0 acts as a ridge of 1/P0, and the term
    # columns carry little energy: |v|v ~ 0.006 here)
    ident = Identifier(IdentConfig(nc=0, lam=1.0, p0=1e8, reset_cond=0.0, lateral_terms=terms,
                                   surge="constant", diff_window_s=window_s))
    for s in states:
        ident.update(s)
    A, B, E, _, _, N = ident._lateral_params()
    np.testing.assert_allclose(A, Ap, atol=1e-5 * np.abs(Ap).max())
    np.testing.assert_allclose(B, Bp, atol=1e-5 * np.abs(Bp).max())
    np.testing.assert_allclose(E, e0, atol=1e-6)
    np.testing.assert_allclose(N[:, :4], Np[:, :4], atol=1e-3 * np.abs(Np).max())


def test_integrated_regression_resists_rate_noise():
    """Gyro noise on r (0.5 deg/min, thesis table E.1 class) biases the one-step delta form
    (differenced noise correlates with the regressor); integrated over 4 s the bias shrinks."""
    states, Ap, Bp, *_ = _euler_prime_data(noise_r=math.radians(0.5 / 60.0), seed=3)
    err = {}
    for w in (0.0, 4.0):
        ident = Identifier(IdentConfig(nc=0, lam=1.0, p0=1e6, reset_cond=0.0, surge="constant",
                                       diff_window_s=w))
        for s in states:
            ident.update(s)
        A, B, *_ = ident._lateral_params()
        err[w] = abs(A[2, 2] - Ap[2, 2]) / abs(Ap[2, 2])
    print(f"\nr-row damping error with gyro noise: one-step {err[0.0]:.3f}, 4 s integrated {err[4.0]:.4f}")
    assert err[4.0] < 0.02 and err[0.0] > 5 * err[4.0]
