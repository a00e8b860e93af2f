"""Linear models on the nonlinear containership (thesis sec. V.D, V.F), 20 deg rudder limit."""

from __future__ import annotations

import functools
import math

import numpy as np

from companion.identify import IdentConfig, Identifier
from sim_bridge.manoeuvres import thesis_excitation
from sim_bridge.simulator import SimConfig, Simulator
from sim_bridge.truth import to_ship_state

T_TURN = 240.0          # thesis_excitation: steady +20 deg from 240 s to 330 s
T_F = 0.2 / (1 - 0.99)  # forgetting time constant, 20 s


@functools.lru_cache(maxsize=None)
def run():
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20, step_s=0.2), thesis_excitation())
    states = [to_ship_state(s) for s in sim.run(600.0)]
    # the thesis' linear sway-roll-yaw model (sec. V.F) with the eq. 2.6 surge equation
    ident = Identifier(IdentConfig(surge="nonlinear", lateral_terms=(), surge_terms=()))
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
