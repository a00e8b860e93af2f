"""The navigator's usability check (companion.ident.skill.hindcast, PathJudge): the model's and
the constant-turn-rate arc's paths from the start of the window against the sailed track,
checked against analytic paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from companion.ident.model import Structure, step_coefs
from companion.ident.skill import Hindcast, PathJudge, StepRecord, hindcast

L, U, H = 100.0, 5.0, 0.2
TAU = H * U / L


def _yaw_model(e0: float, n_r: float = 0.0):
    """Nomoto r' rows only: dr'/dtau = n_r r' + e0 (no rudder, no terms, constant surge)."""
    s = Structure(kind="yaw", terms=(), bias=(True,), surge="constant", surge_terms=(), length_m=L,
                  u0_mps=U, h_s=H, n_ref_rpm=70.0, roll_row="trapezoid")
    return step_coefs(s, [np.array([n_r, 0.0, e0])], [np.zeros(0)])


def _ramp(r0: float, c: float, n: int):
    """A ship whose r' grows by c per unit tau from r0, sampled every TAU."""
    r = [r0 + c * TAU * k for k in range(n + 1)]
    return [StepRecord(H * (k + 1), (r[k],), (r[k + 1],), 0.0, TAU, U, None) for k in range(n)]


def _end(psi) -> tuple[float, float]:
    T = TAU * N
    return (quad(lambda t: math.cos(psi(t)), 0.0, T, limit=200)[0],
            quad(lambda t: math.sin(psi(t)), 0.0, T, limit=200)[0])


N = 600     # 120 s: 6 L/U0 at L/U0 = 20 s


def test_hindcast_against_analytic_paths():
    r0, c = 0.2, 0.05            # r' from 0.2 to 0.5 over tau 6: heading 1.2 + 0.9 rad
    recs = _ramp(r0, c, N)
    track = _end(lambda t: r0 * t + 0.5 * c * t * t)
    arc = _end(lambda t: r0 * t)
    want_arc = math.hypot(track[0] - arc[0], track[1] - arc[1])
    exact = hindcast(_yaw_model(e0=c), recs, "trapezoid")      # the model of this very motion
    assert exact.model_L == pytest.approx(0.0, abs=1e-9)
    assert exact.arc_L == pytest.approx(want_arc, rel=2e-3)
    assert exact.span_s == pytest.approx(N * H)
    # a model with half the yaw acceleration: its path ends where the analytic one with c / 2 does
    half = hindcast(_yaw_model(e0=0.5 * c), recs, "trapezoid")
    mid = _end(lambda t: r0 * t + 0.25 * c * t * t)
    assert half.model_L == pytest.approx(math.hypot(track[0] - mid[0], track[1] - mid[1]), rel=2e-3)
    # a model that blows up (an undamped exponential in r') ends infinitely far away
    wild = hindcast(_yaw_model(e0=0.0, n_r=400.0), recs, "trapezoid")
    assert wild.model_L == math.inf and math.isfinite(wild.arc_L)


def test_steady_turn_is_a_tie_and_a_worse_path_is_bad():
    """In a steady turn the arc is exact: a model within the tie band of it is good, not worse;
    one farther than the arc by the band and by half as much again is bad; else neither."""
    recs = _ramp(0.3, 0.0, N)
    h = hindcast(_yaw_model(e0=0.0), recs, "trapezoid")
    assert h.model_L == pytest.approx(0.0, abs=1e-9) and h.arc_L == pytest.approx(0.0, abs=1e-9)
    j = PathJudge(tie_L=0.03, worse_rel=1.5)
    assert j.verdict(h) == 1
    assert j.verdict(Hindcast(0.025, 0.0, 120.0, 0.0)) == 1
    assert j.verdict(Hindcast(0.035, 0.0, 120.0, 0.0)) == -1
    assert j.verdict(Hindcast(0.10, 0.05, 120.0, 0.0)) == -1
    assert j.verdict(Hindcast(0.14, 0.1, 120.0, 0.0)) == 0      # beyond the tie, not 1.5 x the arc
    assert j.verdict(Hindcast(0.7, 0.5, 120.0, 0.0)) == 0      # 1.4 x a large arc error: no clear
    assert j.verdict(Hindcast(math.inf, 0.5, 120.0, 0.0)) == -1
    # a drifting model in the steady turn: its bias makes r' grow by 0.02 per unit tau
    off = hindcast(_yaw_model(e0=0.02), recs, "trapezoid")
    assert off.model_L > 0.1 and j.verdict(off) == -1


def test_a_steady_turn_keeps_the_model_published():
    """KVLCC2 (simulator truth with the default sensor noise), 35 deg turn for 15 L/U0 then
    pull-out: in the steady turn persistence of r is near perfect, so the rate skill exceeds 1
    on some checks, while the model's path over the horizon ties with the arc's: those checks
    count as good, and the model stays published after 12 L/U0 without a change."""
    from companion.formats.truth import to_ship_state, with_sensor_noise
    from companion.ident.identify import IdentConfig, Identifier
    from sim_bridge.sim.manoeuvres import get_scenario
    from sim_bridge.sim.simulator import SimConfig, Simulator

    sp = Simulator(SimConfig(ship="kvlcc2"), None).ship
    T = sp.time_s
    sim = Simulator(SimConfig(ship="kvlcc2", step_s=0.2), get_scenario("turn35_pullout", T))
    ident = Identifier(IdentConfig(length_m=sp.length_m, u0_mps=sp.u0_mps))
    rng = np.random.default_rng(3)
    flags, checks, next_check = [], [], ident._next_check
    for s in sim.run(30.0 * T):
        ident.update(with_sensor_noise(to_ship_state(s), rng))
        if ident._next_check != next_check:          # a check ran
            next_check = ident._next_check
            checks.append((s.t_s, ident._skill.get("all", math.nan), ident.usable, ident.hindcast))
        if s.t_s >= 12.0 * T:
            flags.append(ident.usable)
    failing = [c for c in checks if c[1] > 1.0 and c[2]]
    print(f"\nusable after 12 L/U0: {np.mean(flags):.2f}; {len(failing)} checks with skill > 1 while "
          f"published; {ident._latch.n_changes} changes in 30 L/U0")
    assert all(flags)
    assert failing, "the steady turn did not test the rate skill's failure"
    assert all(h.model_L <= h.arc_L + 0.03 for *_, h in failing)
    assert ident._latch.n_changes <= 3
