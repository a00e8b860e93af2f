"""Linear models on the nonlinear containership (thesis sec. V.D, V.F), 20 deg rudder limit."""

from __future__ import annotations

import functools
import math

import numpy as np

from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier
from sim_bridge.sim.manoeuvres import TurningCircle, thesis_excitation
from sim_bridge.sim.simulator import SimConfig, Simulator

T_TURN = 240.0          # thesis_excitation: steady +20 deg from 240 s to 330 s
T_F = 0.2 / (1 - 0.99)  # forgetting time constant, 20 s


@functools.cache
def run():
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20, step_s=0.2), thesis_excitation())
    states = [to_ship_state(s) for s in sim.run(600.0)]
    # the thesis' linear sway-roll-yaw model (sec. V.F) with the eq. 2.6 surge equation
    ident = Identifier(IdentConfig(surge="nonlinear", lateral_terms=(), surge_terms=(), diff_window_s=0.0,
                                   surge_diff_window_s=0.0))
    snaps, uerr = {}, []
    for i, s in enumerate(states):
        if i > 0 and i % 25 == 0 and ident.n_updates > 300:
            m = ident.snapshot()
            p = states[i - 1]
            u = m.surge_step(p.u_mps, p.v_mps, p.r_radps, p.delta_sq_rad2, p.n_abs_n_rpm2, False)
            uerr.append(abs(u - s.u_mps) / s.u_mps)
        ident.update(s)
        if i % 5 == 0 and round(s.t_s) in (205, 225, 240, 300, 600):
            snaps[round(s.t_s)] = ident.snapshot()
    return states, snaps, uerr


def test_linear_model_readapts_to_steady_turn():
    states, snaps, _ = run()
    r_ss = next(s.r_radps for s in states if s.t_s >= 329.0)   # near-steady turn rate
    d = math.radians(20.0)

    U = next(math.hypot(s.u_mps, s.v_mps) for s in states if s.t_s >= 329.0)

    def err(t):
        """Model steady state at 20 deg incl. bias terms: A' x + B' d + e0' = 0, p' = 0."""
        m = snaps[t]
        M = np.vstack([m.A_p, [0.0, 1.0, 0.0, 0.0]])
        x = np.linalg.solve(M, -np.append(m.B_p * d + m.e0_p, 0.0))
        return abs(x[2] * U / m.length_m - r_ss) / abs(r_ss)

    e_before, e_after = err(round(T_TURN)), err(round(T_TURN + 3 * T_F))
    print(f"\nsteady 20 deg turn: r_ss {math.degrees(r_ss):.3f} deg/s; model steady-state r error "
          f"{e_before:.2f} at turn start -> {e_after:.3f} after 3 T_f (60 s)")
    assert e_before > 0.5
    assert e_after < 0.25


def test_surge_settles_and_predicts():
    _, snaps, uerr = run()
    f = [snaps[t].discrete_params() for t in (205, 225, 240)]
    for k in ("surge_f1", "surge_f2", "surge_g2", "surge_e0"):
        assert math.isfinite(f[-1][k])
    # settled: the one-step u prediction (all terms) barely moves between 225 and 240 s
    print(f"\nsurge one-step error max {max(uerr):.2e} of speed; f1 {f[1]['surge_f1']:.7f} -> "
          f"{f[2]['surge_f1']:.7f}")
    assert abs(f[2]["surge_f1"] - f[1]["surge_f1"]) < 1e-4
    assert max(uerr) < 0.01
    assert np.all(np.isfinite(snaps[600].eig))


# ---- the default model: nonlinear steering terms, usability latch (companion.ident.identify) --------

@functools.cache
def run_default():
    """Default identifier on the same data: per second (t, usable, converged), final model."""
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20, step_s=0.2), thesis_excitation())
    ident = Identifier(IdentConfig())
    flags = []
    for i, s in enumerate(to_ship_state(x) for x in sim.run(600.0)):
        ident.update(s)
        if i % 5 == 0:
            flags.append((s.t_s, ident.usable, ident.converged))
    return ident, flags


def _steady_turn(m, delta_rad, U):
    """The model's steady turn (prime-I rates = 0, p' = 0) at rudder delta and speed U."""
    from scipy.optimize import fsolve

    from companion.ident.terms import LATERAL_TERMS

    k = (m.u0_mps / U) ** 2

    def f(z):
        v, r, phi = z
        x = np.array([v, 0.0, r, phi])
        t = np.array([LATERAL_TERMS[n](v, 0.0, r, phi, k, delta_rad) for n in m.terms])
        return m.A_p @ x + m.B_p * delta_rad + m.e0_p + (m.N_p @ t if m.terms else 0.0)

    sg = math.copysign(1.0, delta_rad)
    z, info, ok, _ = fsolve(f, [-0.1 * sg, 0.3 * sg, -0.05 * sg], full_output=True)
    assert ok == 1
    return z[1] * U / m.length_m, z[2]


def test_nonlinear_terms_hold_over_the_envelope():
    """Thesis ch. VI: with |v|v, |r|r, |v|r, |r|v and the speed-dependent roll restoring term,
    one model identified on the thesis excitation reproduces the true steady turns from 5 to 20
    deg of rudder either way (truth: the simulator run to a steady turn); the linear model,
    re-linearised about the latest turn, cannot (turn rate up to 36 % off, heel up to 3.6 deg)."""
    ident, _ = run_default()
    lin = Identifier(IdentConfig(lateral_terms=()))
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20, step_s=0.2), thesis_excitation())
    for s in sim.run(600.0):
        lin.update(to_ship_state(s))
    worst = {"default": [0.0, 0.0], "linear": [0.0, 0.0]}
    for d_deg in (-20.0, -10.0, 5.0, 10.0, 15.0, 20.0):
        tr = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20, step_s=0.2),
                       TurningCircle(d_deg)).run(700.0)[-1]
        U = math.hypot(tr.u_mps, tr.v_mps)
        for name, m in (("default", ident.snapshot()), ("linear", lin.snapshot())):
            r, phi = _steady_turn(m, math.radians(d_deg), U)
            w = worst[name]
            w[0] = max(w[0], abs(r - tr.r_radps) / abs(tr.r_radps))
            w[1] = max(w[1], abs(math.degrees(phi - tr.phi_rad)))
    print(f"\nsteady turns 5-20 deg: worst turn-rate error / heel error (deg): {worst}")
    assert worst["default"][0] < 0.15 and worst["default"][1] < 0.6
    assert worst["linear"][0] > 0.25 and worst["linear"][1] > 2.0


def test_usable_latch_holds_while_the_eigenvalues_move():
    """On the nonlinear ship the eigenvalue-steadiness flag (``converged``) flickers as the
    forgetting estimator adapts; ``usable`` sets within the first excitation and then holds
    (from 100 s; in the first seconds the growth gate may still withhold a young model)."""
    _, flags = run_default()
    t_set = next(t for t, u, _ in flags if u)
    after = [(u, c) for t, u, c in flags if t >= 100.0]
    print(f"\nusable from {t_set:.0f} s; after that usable {np.mean([u for u, _ in after]):.2f}, "
          f"converged {np.mean([c for _, c in after]):.2f} of the time")
    assert t_set < 120.0
    assert all(u for u, _ in after)
    assert np.mean([c for _, c in after]) < 0.9      # the old criterion would have flickered


def test_usable_clears_on_a_wrong_model_and_on_divergence():
    ident, _ = run_default()
    ident = Identifier.from_dict(ident.to_dict())     # a copy; the cached run stays intact
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20, step_s=0.2), thesis_excitation())
    for s in sim.run(120.0):
        ident.update(to_ship_state(s))
    assert ident.usable
    ns = len(ident.states)
    for e in ident.est:          # flip the rudder gain: the model steers the wrong way
        e.theta[ns] *= -1.0
    ident._skill_check()
    ident._skill_check()
    assert not ident.usable and ident.snapshot().skill["all"] > 1.0
    # a divergence reset clears it too (the latch waits for new evidence)
    ident2 = Identifier.from_dict(run_default()[0].to_dict())
    for s in sim.run(60.0):
        ident2.update(to_ship_state(s))
    assert ident2.usable
    ident2.est[0]._diverged("test")
    ident2._track_convergence()
    assert not ident2.usable and not ident2.snapshot().usable
