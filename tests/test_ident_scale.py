"""Scale-free identification settings (docs/design.md sec. 3b, companion.ident.identify
``SCALED``): speeds in U0, times in L/U0, forgetting memory T_f = h / (1 - lambda) in L/U0."""

from __future__ import annotations

import math

import pytest

from companion.core.scale import ShipScale
from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier
from sim_bridge.ships import containership as cs
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

# the containership's former absolute defaults (L = 175 m, U0 = 7 m/s, h = 0.2 s)
FORMER = {"min_speed_mps": 0.5, "converge_window_s": 20.0, "min_converge_s": 10.0,
          "diff_window_s": 4.0, "surge_diff_window_s": 5.0, "usable_window_s": 30.0,
          "usable_check_s": 10.0, "usable_max_growth_1ps": 0.01, "lam": 0.99, "surge_lam": 0.995}
RATES = {"usable_max_growth_1ps"}
S = 1.0 / 50.0                    # Froude length ratio model / ship
L_MODEL, U0_MODEL = 175.0 * S, 7.0 * math.sqrt(S)


def test_containership_keeps_its_figures_exactly():
    r = IdentConfig().resolved()
    assert {k: getattr(r, k) for k in FORMER} == FORMER      # bit-identical, not approx
    assert IdentConfig().diff_steps == 20 and IdentConfig().surge_diff_steps == 25
    assert IdentConfig().lateral_els().lam == 0.99 and IdentConfig().surge_els().lam == 0.995


def test_froude_scaled_ship_gets_scaled_figures():
    q = math.sqrt(S)             # times and speeds x sqrt(s), rates / sqrt(s)
    r = IdentConfig(length_m=L_MODEL, u0_mps=U0_MODEL).resolved()
    assert r.resolved(ShipScale(L_MODEL, U0_MODEL)) == r     # own L, U0 = the ship's scale
    for k, v in FORMER.items():
        if k in ("lam", "surge_lam"):
            continue
        want = v / q if k in RATES else v * q
        assert getattr(r, k) == pytest.approx(want, rel=1e-12), k
    # forgetting: the same memory in L/U0, so 1 - lambda grows by 1/sqrt(s) at the same h
    assert 1.0 - r.lam == pytest.approx((1.0 - 0.99) / q, rel=1e-9)
    assert 1.0 - r.surge_lam == pytest.approx((1.0 - 0.995) / q, rel=1e-9)
    # a value the user sets wins over the rule
    o = IdentConfig(length_m=L_MODEL, u0_mps=U0_MODEL, min_speed_mps=0.5, lam=0.99).resolved()
    assert o.min_speed_mps == 0.5 and o.lam == 0.99 and o.usable_window_s == r.usable_window_s


def test_model_at_0_3_mps_identifies():
    """The containership at 1:50 (L = 3.5 m, U0 = 0.99 m/s) running at 0.3 m/s: the former
    absolute 0.5 m/s threshold refused every state; the scaled one (0.07 m/s) does not."""
    U = 0.3
    n_rpm = cs.steady_n_rpm(U / math.sqrt(S)) / math.sqrt(S)
    sim = Simulator(SimConfig(scale=S, u0_mps=U, n0_rpm=n_rpm, step_s=0.05), get_scenario("zigzag20"))
    states = [to_ship_state(x) for k, x in enumerate(sim.run(40.0)) if k % 4 == 0]
    speeds = [math.hypot(s.u_mps, s.v_mps) for s in states]
    assert 0.25 < min(speeds) and max(speeds) < 0.35
    scaled = Identifier(IdentConfig(length_m=L_MODEL, u0_mps=U0_MODEL))
    n_scaled = sum(scaled.update(s) for s in states)
    absolute = Identifier(IdentConfig(length_m=L_MODEL, u0_mps=U0_MODEL, min_speed_mps=0.5))
    n_absolute = sum(absolute.update(s) for s in states)
    assert n_absolute == 0
    assert n_scaled > 0.9 * len(states) and scaled.n_updates == n_scaled
