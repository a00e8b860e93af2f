"""Constant-shaft surge on a ship without shaft-speed data (companion.ident.identify module
docstring "Constant-shaft surge"; issue 12 "constant-shaft surge without RPM"). Judged against
the simulator's held-order truth: the speed a ship regains after a turn comes from its hull
(resistance against a constant thrust), so it is predictable without RPM."""

from __future__ import annotations

import dataclasses
import math

import pytest

from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier
from companion.predict.predictor import PredictConfig, Predictor
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

_RPM = ("n_rpm", "n_abs_n_rpm2", "n_order_rpm", "shafts_rpm")


def _no_rpm(s):
    """The state a ship without an RPM sensor (nor shaft order) has."""
    return dataclasses.replace(s, n_rpm=math.nan, n_abs_n_rpm2=math.nan, n_order_rpm=math.nan,
                               shafts_rpm=(), valid=s.valid.difference(_RPM))


def _checked_states(sim, ident, pred, checks):
    """Sail ``sim``, the identifier and predictor fed the no-RPM state at the identifier's
    step; at each step index of ``checks`` yield (L/U0 of the check, state, model snapshot)."""
    every = max(1, int(round(ident.cfg.h_s / sim.h)))
    state = None
    for k in range(max(checks) + 1):
        tr = sim.step()
        if k % every == 0:
            state = _no_rpm(to_ship_state(tr))
            ident.update(state)
            pred.observe(state)
        if k in checks:
            assert state is not None
            yield checks[k], state, ident.snapshot()


@pytest.mark.parametrize("ship", ["kvlcc2", "containership"])
def test_speed_regained_after_a_pullout_is_predicted_without_rpm(ship):
    """35 deg turn for 15 L/U0, then rudder amidships: the ship accelerates back toward its
    service speed (the KVLCC2 from about half of it). From 1.5, 2 and 3 L/U0 after the
    pull-out, with the orders held for the 4.8 L/U0 horizon: the held surge (the old
    predictor without RPM) sails at the present speed, 0.6 L short on the KVLCC2; the
    constant-shaft surge must predict at least 3/4 of the speed the held-order truth regains
    and end within 0.1 L of it."""
    sim = Simulator(SimConfig(ship=ship, seed=0), None)
    spec, T = sim.ship, sim.ship.time_s
    sim = Simulator(SimConfig(ship=ship, seed=0), get_scenario("turn35_pullout", T))
    ident = Identifier(IdentConfig(length_m=spec.length_m, u0_mps=spec.u0_mps), vessel="v")
    horizon = 4.8 * T
    pred = Predictor(PredictConfig(horizon_s=horizon, length_m=spec.length_m, u0_mps=spec.u0_mps))
    checks = {int(round(x * T / sim.h)): x for x in (16.5, 17.0, 18.0)}
    for at_LU, state, model in _checked_states(sim, ident, pred, checks):
        assert model.surge_kind == "constant_shaft" and "surge constant_shaft (no shaft speed)" in model.status
        assert not model.needs_thrust
        u0 = sim.truth.u_mps
        n_h, e_h, _, _ = sim.fork().advance_held(int(round(horizon / sim.h)))
        # the held-order truth's end speed from its last positions (no current)
        u_end = math.hypot(n_h[-1] - n_h[-11], e_h[-1] - e_h[-11]) / (10 * sim.h)
        q = pred.predict(state, dataclasses.replace(model, usable=True), None, predictor="model")
        assert q.model == "model"
        (t1, n1, e1), (t2, n2, e2) = [(p[0], *sim.frame.to_ned(p[1], p[2])) for p in q.path[-2:]]
        u_pred = math.hypot(n2 - n1, e2 - e1) / (t2 - t1)
        err_L = math.hypot(n2 - n_h[-1], e2 - e_h[-1]) / spec.length_m
        at = f"{at_LU} L/U0: speed {u0:.2f} -> true {u_end:.2f}, predicted {u_pred:.2f} m/s, end {err_L:.3f} L"
        assert u_end - u0 > 0.05 * spec.u0_mps, "the manoeuvre regains speed (the test's premise): " + at
        assert abs(u_pred - u_end) <= 0.25 * (u_end - u0), at
        assert err_L <= 0.1, at


def test_surge_form_follows_the_shaft_speed_data():
    """Constant-shaft surge while no shaft speed comes (after 1 L/U0 before any surge update),
    the thrust form back once it comes again (after structure_switch_LU), its estimator kept."""
    sim = Simulator(SimConfig(ship="containership", seed=0), None)
    spec, T = sim.ship, sim.ship.time_s
    sim = Simulator(SimConfig(ship="containership", seed=0), get_scenario("zigzag10", T))
    ident = Identifier(IdentConfig(length_m=spec.length_m, u0_mps=spec.u0_mps), vessel="v")
    every = max(1, int(round(ident.cfg.h_s / sim.h)))
    kinds = []
    for k in range(int(round(12.0 * T / sim.h))):
        tr = sim.step()
        if k % every:
            continue
        s = to_ship_state(tr)
        ident.update(_no_rpm(s) if tr.t_s < 6.0 * T else s)
        kinds.append((tr.t_s / T, ident.snapshot().surge_kind if k % 50 == 0 else kinds[-1][1] if kinds else ""))
    first_cs = next(t for t, kd in kinds if kd == "constant_shaft")
    back = next(t for t, kd in kinds if t > first_cs and kd == "nonlinear")
    assert 1.0 <= first_cs <= 1.2
    assert 6.0 + ident.cfg.structure_switch_LU <= back <= 6.0 + ident.cfg.structure_switch_LU + 0.2
    m = ident.snapshot()
    assert m.surge_kind == "nonlinear" and m.needs_thrust and "surge" not in m.status.split(";")[0]
    assert "constant_shaft" in ident._surge_shelf


def test_constant_shaft_surge_warm_starts_as_saved():
    """A model saved without shaft-speed data warm-starts its constant-shaft surge (not refused
    as another structure), and says so."""
    sim = Simulator(SimConfig(ship="containership", seed=0), None)
    spec, T = sim.ship, sim.ship.time_s
    sim = Simulator(SimConfig(ship="containership", seed=0), get_scenario("zigzag10", T))
    cfg = IdentConfig(length_m=spec.length_m, u0_mps=spec.u0_mps)
    ident = Identifier(cfg, vessel="v")
    every = max(1, int(round(ident.cfg.h_s / sim.h)))
    for k in range(int(round(3.0 * T / sim.h))):
        tr = sim.step()
        if k % every == 0:
            ident.update(_no_rpm(to_ship_state(tr)))
    assert ident.snapshot().surge_kind == "constant_shaft"
    warm = Identifier.from_dict(ident.to_dict(), cfg, vessel="v")
    assert warm.warm_start.startswith("accepted"), warm.warm_start
    m = warm.snapshot()
    assert m.surge_kind == "constant_shaft" and "surge constant_shaft (as saved)" in m.status
    assert (warm.surge_est.theta == ident.surge_est.theta).all()


def _sailed_L(n, e, L):
    return sum(math.hypot(n[i + 1] - n[i], e[i + 1] - e[i]) for i in range(len(n) - 1)) / L


@pytest.mark.parametrize("reset", [True, False])
def test_shaft_change_is_tracked_without_rpm(reset):
    """KVLCC2, 10/10 zig-zag, the shaft to 0.6 n0 at 12 L/U0 unseen (no RPM): the thrust the
    constant-shaft surge takes up in its bias and u columns changes with the shaft, so the row
    must track it (the covariance reset, ``surge_reset_cond_no_shaft``). From 15, 18 and 21
    L/U0, the ship still slowing down toward its new speed, with the orders held for 4.8 L/U0:
    the model's path must be as long as the held-order truth's within 0.05 L (0.031, 0.000,
    0.015 L short; without the reset 0.114, 0.056, 0.144 L short, which the parametrised False
    case checks)."""
    sim = Simulator(SimConfig(ship="kvlcc2", seed=0), None)
    spec, T = sim.ship, sim.ship.time_s
    L = spec.length_m
    sim = Simulator(SimConfig(ship="kvlcc2", seed=0), get_scenario("rpm_change", T))
    cfg = IdentConfig(length_m=L, u0_mps=spec.u0_mps)
    if not reset:
        cfg = dataclasses.replace(cfg, surge_reset_cond_no_shaft=0.0)
    ident = Identifier(cfg, vessel="v")
    horizon = 4.8 * T
    pred = Predictor(PredictConfig(horizon_s=horizon, length_m=L, u0_mps=spec.u0_mps))
    checks = {int(round(x * T / sim.h)): x for x in (15.0, 18.0, 21.0)}
    short = []
    for _, state, model in _checked_states(sim, ident, pred, checks):
        assert model.surge_kind == "constant_shaft"
        n_h, e_h, _, _ = sim.fork().advance_held(int(round(horizon / sim.h)))
        q = pred.predict(state, dataclasses.replace(model, usable=True), None, predictor="model")
        assert q.model == "model"
        ne = [sim.frame.to_ned(p[1], p[2]) for p in q.path]
        short.append(_sailed_L(n_h, e_h, L) - _sailed_L([p[0] for p in ne], [p[1] for p in ne], L))
    at = ", ".join(f"{x:+.3f}" for x in short)
    if reset:
        assert max(abs(x) for x in short) <= 0.05, f"model path short of the truth's by {at} L"
    else:   # the test can fail: without the reset the row keeps the old thrust's balance
        assert max(abs(x) for x in short) > 0.05, f"model path short of the truth's by {at} L"
