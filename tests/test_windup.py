"""Covariance windup (thesis sec. V.B, fig. 5.11-5.13): exponential forgetting alone winds P up
under straight running; directional forgetting + reset keeps it bounded for an hour and the
converged parameters do not drift."""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np
from scipy.linalg import expm

from companion.core.state import ShipState
from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier
from sim_bridge.sim.manoeuvres import thesis_excitation
from sim_bridge.sim.simulator import SimConfig, Simulator

# docs/containership.md sec. 2 (order v r p phi), permuted to v p r phi
_A = np.array([[-0.0229832, -2.77905, -0.0920590, -0.116933],
               [-0.000951134, -0.104688, 0.00994907, 7.51062e-07],
               [0.00203869, -0.298553, -0.0198093, -0.0448522],
               [0.0, 0.0, 1.0, 0.0]])
_B = np.array([-0.0489579, 0.00241670, 0.00357681, 0.0])
P4 = [0, 2, 1, 3]
A_TRUE, B_TRUE = _A[np.ix_(P4, P4)], _B[P4]
EIG_TRUE = np.linalg.eigvals(A_TRUE)
VALID = frozenset({"u_mps", "v_mps", "p_radps", "r_radps", "phi_rad", "delta_rad"})
T_EXCITE = 400.0
# the thesis' linear estimator (sec. V.B); the default's nonlinear terms are not at issue here
# the thesis model, which always identifies roll (no structure switch on an unexcited roll)
THESIS = dict(lateral_terms=(), surge="constant", diff_window_s=0.0, roll_off_snr=0.0)


def eig_error(est, true=EIG_TRUE):
    return min(max(abs(est[list(p)] - true) / np.abs(true)) for p in itertools.permutations(range(4)))


@functools.cache
def excited() -> tuple[ShipState, ...]:
    sim = Simulator(SimConfig(model="linear", rudder_limit_deg=20, step_s=0.2), thesis_excitation())
    return tuple(to_ship_state(s) for s in sim.run(T_EXCITE))


def straight(t0: float, duration_s: float, jitter_deg: float, seed: int = 0):
    """Straight running after the excitation: the true linear ship (exact ZOH, 0.2 s) under
    autopilot-sized rudder jitter held 5 s at a time (poor excitation)."""
    rng = np.random.default_rng(seed)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A_TRUE, B_TRUE
    E = expm(M * 0.2)
    last = excited()[-1]                 # continue from the true state at the end of the excitation
    assert abs(last.t_s - t0) < 1e-9
    x = np.array([last.v_mps, last.p_radps, last.r_radps, last.phi_rad])
    d = last.delta_rad
    for k in range(int(duration_s / 0.2)):
        if k % 25 == 24:
            d = math.radians(jitter_deg) * rng.uniform(-1, 1)
        x = E[:4, :4] @ x + E[:4, 4] * d
        yield ShipState(t_s=t0 + 0.2 * (k + 1), u_mps=7.0, v_mps=x[0],
                        p_radps=x[1], r_radps=x[2], phi_rad=x[3], delta_rad=d, valid=VALID)


def converged(cfg: IdentConfig) -> Identifier:
    ident = Identifier(cfg)
    for s in excited():
        ident.update(s)
    return ident


def test_exponential_forgetting_winds_up():
    lam = 0.99
    ident = converged(IdentConfig(forgetting="exponential", reset_cond=0.0, **THESIS))
    tr0 = [e.trace for e in ident.est]
    traces = []
    for s in straight(T_EXCITE, 300.0, jitter_deg=0.0):
        ident.update(s)
        traces.append([e.trace for e in ident.est])
    traces = np.array(traces)
    conds = [np.linalg.cond(e.P) for e in ident.est]
    growth = traces[-1] / traces[-501]                 # over the last 100 s
    print(f"\nexponential only: trace {np.round(tr0, 3)} -> {traces[-1]} after 300 s straight; "
          f"cond {conds}; growth per 100 s {growth} (lam^-500 = {lam ** -500:.3g})")
    assert np.all(traces[-1] > 1e8) and np.all(traces[-1] > 30 * np.array(tr0))
    assert np.all(np.array(conds) > 1e9)
    # exponential, at the forgetting rate: every unexcited direction grows as lam^-k
    assert np.all(growth > 0.5 * lam ** -500) and np.all(growth < 1.05 * lam ** -500)
    assert np.all(traces[-1] > 50 * traces[-1001])      # still growing at the forgetting rate


def test_directional_forgetting_with_reset_bounded_for_an_hour():
    ident = converged(IdentConfig(**THESIS))  # defaults: directional + reset at 0.5e6 -> P + 10 I
    m0 = ident.snapshot()
    err0 = eig_error(m0.eig)
    tr_max = np.zeros(3)
    cond_max = np.zeros(3)
    worst_err = 0.0
    for k, s in enumerate(straight(T_EXCITE, 3600.0, jitter_deg=0.2)):
        ident.update(s)
        if k % 50 == 0:
            tr_max = np.maximum(tr_max, [e.trace for e in ident.est])
            cond_max = np.maximum(cond_max, [e.cond for e in ident.est])
            worst_err = max(worst_err, eig_error(ident._eigs(ident._lateral_params()[0])))
    m1 = ident.snapshot()
    print(f"\ndirectional + reset, 1 h straight: max trace {np.round(tr_max, 1)}, max cond "
          f"{cond_max}, resets {[e.n_resets for e in ident.est]}; eig error {err0:.4f} -> "
          f"{eig_error(m1.eig):.4f} (worst {worst_err:.4f})")
    assert np.all(np.isfinite(m1.A_p)) and all(e.n_divergences == 0 for e in ident.est)
    assert np.all(tr_max < 5000.0 * 12)           # never above the initial P0 scale
    assert np.all(cond_max < 0.5e6 * 1.5)
    assert worst_err < 0.10
    np.testing.assert_allclose(m1.A_p[:, :3], m0.A_p[:, :3], atol=0.05 * np.abs(m0.A_p).max())
    np.testing.assert_allclose(m1.B_p, m0.B_p, rtol=0.05)
    for e in ident.est:
        w = np.linalg.eigvalsh(e.P)
        assert w[0] > 0 and np.array_equal(e.P, e.P.T)


def test_thesis_directional_form_stays_finite_with_reset():
    """Eq. 3.62 (inverse of P) with the reset: no NaN escapes, divergences are reported."""
    ident = converged(IdentConfig(forgetting="directional_thesis", **THESIS))
    for s in straight(T_EXCITE, 600.0, jitter_deg=0.2):
        ident.update(s)
    m = ident.snapshot()
    assert np.all(np.isfinite(m.A_p)) and np.all(np.isfinite(m.eig))
    assert all(np.isfinite(e.P).all() for e in ident.est)
    print(f"\neq. 3.62 form: eig error {eig_error(m.eig):.4f}, divergences "
          f"{[e.n_divergences for e in ident.est]}, resets {[e.n_resets for e in ident.est]}")
