"""Path prediction (thesis sec. IV.C, eq. 4.15-4.19) against independent truth: the linear
containership simulator's held-order paths with the true linear model of docs/containership.md
sec. 2, analytic circles and straight lines for the kinematics and the baselines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.geo import LocalFrame
from companion.core.state import ShipState
from companion.formats.predictions import PredictionWriter, dumps, loads, read_predictions
from companion.predict.predictor import DiscreteLinearModel, PredictConfig, Predictor, current_from

# docs/containership.md sec. 2, dimensional at U0 = 7 m/s, state order v, r, p, phi
A_DOC = np.array([[-0.0229832, -2.77905, -0.0920590, -0.116933],
                  [-0.000951134, -0.104688, 0.00994907, 7.51062e-07],
                  [0.00203869, -0.298553, -0.0198093, -0.0448522],
                  [0.0, 0.0, 1.0, 0.0]])
B_DOC = np.array([-0.0489579, 0.00241670, 0.00357681, 0.0])
ORDER = [0, 2, 1, 3]  # ours: v, p, r, phi


def true_linear(h_s: float, scaled: bool = True) -> DiscreteLinearModel:
    return DiscreteLinearModel(A_DOC[np.ix_(ORDER, ORDER)], B_DOC[ORDER], h_s,
                               U0_mps=7.0 if scaled else None)


ALL = frozenset(ShipState.csv_columns()) - {"t_s"}


def _state(**kw) -> ShipState:
    base = dict(t_s=100.0, lat_deg=36.6, lon_deg=-121.9, u_mps=7.0, v_mps=0.0, p_radps=0.0,
                r_radps=0.0, phi_rad=0.0, psi_rad=0.0, delta_rad=0.0, vn_mps=7.0, ve_mps=0.0)
    base.update(kw)
    valid = frozenset(k for k, v in base.items() if k != "t_s" and isinstance(v, float) and math.isfinite(v))
    return ShipState(valid=valid, **base)


@pytest.fixture(scope="module")
def linear_zigzag_runs():
    """Linear containership, 20 deg limit, true 20/20 zig-zag, current 290 deg / 1.5 kn:
    predictions every 25 s with the true model vs the simulator's held-order truth."""
    from companion.formats.truth import to_ship_state
    from sim_bridge.sim.environment import current_ned
    from sim_bridge.sim.manoeuvres import get_scenario
    from sim_bridge.sim.simulator import SimConfig, Simulator

    sim = Simulator(SimConfig(model="linear", rudder_limit_deg=20, current_set_deg=290,
                              current_drift_kn=1.5), get_scenario("zigzag20"))
    cur = current_from(*current_ned(290.0, 1.5))
    model = true_linear(0.1)
    pr = Predictor()
    frozen = Predictor(PredictConfig(follow_rudder_order=False))
    out = []
    for k in range(4501):
        tr = sim.truth
        st = to_ship_state(tr)
        pr.observe(st)
        moving = abs(tr.delta_c_rad - tr.delta_rad) > math.radians(2)
        if k > 0 and (k % 250 == 0 or (moving and k % 10 == 0)):
            p = pr.predict(st, model, cur)
            pf = frozen.predict(st, model, cur)
            n, e, psi, phi = sim.fork().advance_held(1200)
            out.append((tr, p, pf, n, e, psi, phi, moving))
        sim.step()
    return out


def _end_err(tr, p, n, e):
    return math.hypot(tr.north_m + p.ne_m[-1][0] - n[-1], tr.east_m + p.ne_m[-1][1] - e[-1])


def test_true_linear_model_matches_held_order_truth(linear_zigzag_runs):
    steady = [r for r in linear_zigzag_runs if not r[7]]
    assert len(steady) >= 15
    for tr, p, _, n, e, psi, phi, _ in steady:
        assert p.valid and p.model == "linear" and p.horizon_s == pytest.approx(120.0)
        assert _end_err(tr, p, n, e) < 0.5, tr.t_s
        # 60 s point too
        i60 = [q[0] for q in p.path].index(60.0)
        assert math.hypot(tr.north_m + p.ne_m[i60][0] - n[600], tr.east_m + p.ne_m[i60][1] - e[600]) < 0.3
        dh = (p.end_heading_deg - math.degrees(psi[-1]) + 180) % 360 - 180
        assert abs(dh) < 0.05
        assert p.max_roll_port_deg == pytest.approx(max(0.0, -math.degrees(min(phi))), abs=0.05)
        assert p.max_roll_stbd_deg == pytest.approx(max(0.0, math.degrees(max(phi))), abs=0.05)
    # the paths are big manoeuvres (a few hundred metres of transfer), so this is not trivial
    assert max(abs(r[1].ne_m[-1][1]) for r in steady) > 300.0


def test_rudder_moves_toward_order(linear_zigzag_runs):
    """Just after a helm order the rudder is still moving: following the order at the seen
    rudder rate must beat freezing it (thesis sec. V.G.2)."""
    moving = [r for r in linear_zigzag_runs if r[7]]
    assert len(moving) >= 4
    follow = [_end_err(tr, p, n, e) for tr, p, _, n, e, *_ in moving]
    frozen = [_end_err(tr, pf, n, e) for tr, _, pf, n, e, *_ in moving]
    assert max(follow) < 3.0
    assert np.median(frozen) > 10 * np.median(follow)


def test_unscaled_linear_model_is_worse():
    """Sanity of the truth comparison itself: the fixed-U0 matrices (v up to 3.6 m/s changes
    the scaling speed) must give visibly larger errors than the speed-scaled ones."""
    m1, m0 = true_linear(0.2, True), true_linear(0.2, False)
    s = _state(v_mps=-3.0, r_radps=0.01, delta_rad=math.radians(20))
    p1, p0 = Predictor().predict(s, m1), Predictor().predict(s, m0)
    d = math.hypot(p1.ne_m[-1][0] - p0.ne_m[-1][0], p1.ne_m[-1][1] - p0.ne_m[-1][1])
    assert d > 5.0


class _ConstRates:
    """Model that holds v, p, r (a constant-rate turn)."""
    h_s = 0.2
    usable = True
    name = "const"
    prime_I = False
    needs_thrust = False
    bias_roll_rad = math.nan

    def lateral_step(self, v, p, r, phi, d, U, first, U1=None):
        return v, p, r

    def surge_step(self, u, v, r, dsq, nn, first):
        return u


@pytest.mark.parametrize("r_degps,v", [(0.5, 0.0), (-0.3, -0.5), (0.0, 0.3)])
def test_constant_rate_turn_is_a_circle(r_degps, v):
    r = math.radians(r_degps)
    s = _state(r_radps=r, v_mps=v, psi_rad=math.radians(30))
    p = Predictor(PredictConfig(roll_kinematics=False)).predict(s, _ConstRates())
    psi0 = math.radians(30)
    U = math.hypot(7.0, v)
    beta = math.atan2(v, 7.0)
    for (t, *_), (n, e) in zip(p.path, p.ne_m):
        chi = psi0 + beta + r * t
        if abs(r) < 1e-12:
            n_ex, e_ex = U * t * math.cos(chi), U * t * math.sin(chi)
        else:
            n_ex = U / r * (math.sin(chi) - math.sin(psi0 + beta))
            e_ex = U / r * (math.cos(psi0 + beta) - math.cos(chi))
        assert math.hypot(n - n_ex, e - e_ex) < 0.02
    assert p.end_heading_deg == pytest.approx((30 + r_degps * 120) % 360, abs=1e-6)


def test_current_drifts_the_path():
    cur = current_from(0.5, -0.3)
    s = _state(r_radps=math.radians(0.4))
    a = Predictor().predict(s, _ConstRates())
    b = Predictor().predict(s, _ConstRates(), cur)
    dn = b.ne_m[-1][0] - a.ne_m[-1][0]
    de = b.ne_m[-1][1] - a.ne_m[-1][1]
    assert dn == pytest.approx(0.5 * 120, abs=1e-6) and de == pytest.approx(-0.3 * 120, abs=1e-6)
    assert b.current_set_deg == pytest.approx(math.degrees(math.atan2(-0.3, 0.5)) % 360)


def test_first_step_flag_and_bias_kept():
    calls = []

    class M(_ConstRates):
        def lateral_step(self, v, p, r, phi, d, U, first, U1=None):
            calls.append(first)
            return v, p, r + 1e-4  # a yaw bias term kept over the horizon

    p = Predictor().predict(_state(), M())
    assert calls[0] is True and not any(calls[1:]) and len(calls) == 600
    # r grows linearly: heading = 0.5 * 1e-4 * t^2 / h (rad)
    assert math.radians(p.end_heading_deg) == pytest.approx(0.5 * 1e-4 / 0.2 * 120 ** 2, rel=0.01)


def test_dead_reckoning_is_the_ground_velocity_vector():
    s = _state(vn_mps=3.0, ve_mps=-4.0, r_radps=0.02)
    p = Predictor(PredictConfig(predictor="dr")).predict(s)
    assert p.model == "dr" and p.valid
    fr = LocalFrame(s.lat_deg, s.lon_deg)
    for t, la, lo, *_ in p.path:
        n, e = fr.to_ned(la, lo)
        assert n == pytest.approx(3.0 * t, abs=1e-6) and e == pytest.approx(-4.0 * t, abs=1e-6)


def test_ctrv_is_an_arc_of_radius_sog_over_r():
    r = math.radians(-0.6)
    s = _state(vn_mps=5.0, ve_mps=2.0, r_radps=r, psi_rad=0.3)
    p = Predictor().predict(s, None, predictor="ctrv")
    sog = math.hypot(5.0, 2.0)
    chi = math.atan2(2.0, 5.0)
    # centre of the circle: to port of the track for r < 0
    cn, ce = -sog / r * math.sin(chi), sog / r * math.cos(chi)
    for n, e in p.ne_m:
        assert math.hypot(n - cn, e - ce) == pytest.approx(abs(sog / r), abs=1e-6)
    assert p.end_heading_deg == pytest.approx(math.degrees(0.3 + r * 120) % 360, abs=1e-6)


def test_fallback_while_model_not_usable():
    class Unusable(_ConstRates):
        usable = False

    s = _state(r_radps=0.01)
    p = Predictor().predict(s, Unusable())
    assert p.model == "ctrv"
    p = Predictor(PredictConfig(fallback="dr")).predict(s, None)
    assert p.model == "dr"
    with pytest.raises(ValueError):
        Predictor(PredictConfig(predictor="magic"))


def test_invalid_inputs_flagged():
    s = _state()
    s2 = ShipState(**{**{f: getattr(s, f) for f in ("t_s", "lat_deg", "lon_deg", "u_mps", "v_mps",
                                                    "psi_rad", "delta_rad")}, "valid": frozenset({"u_mps"})})
    p = Predictor().predict(s2, _ConstRates())
    assert not p.valid and not p.inputs_valid and p.model_usable


def test_jsonl_roundtrip_and_deterministic(tmp_path):
    s = _state(r_radps=math.radians(0.3), phi_rad=math.radians(-2.0))
    p = Predictor().predict(s, true_linear(0.2), current_from(-0.3, 0.2))
    line = dumps(p)
    q = loads(line)
    assert dumps(q) == line
    assert q.path[0][0] == 0.0 and q.path[0][1] == pytest.approx(36.6)
    assert len(q.path) == 61 and q.path[-1][0] == pytest.approx(120.0)
    for a, b in zip(p.path, q.path):
        assert all(abs(x - y) < 1e-3 for x, y in zip(a, b))
    f1, f2 = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    for f in (f1, f2):
        with PredictionWriter(f) as w:
            w.write(p)
            w.write(Predictor().predict(s, None))
    assert f1.read_bytes() == f2.read_bytes()
    got = list(read_predictions(f1))
    assert [g.model for g in got] == ["linear", "ctrv"]
    keys = __import__("json").loads(line).keys()
    for k in ("t", "lat", "lon", "heading_deg", "model", "valid", "path", "max_roll_port_deg",
              "max_roll_stbd_deg", "current_set_deg", "current_drift_kn"):
        assert k in keys


def _prime_model(surge_e0=0.0, bias_roll=math.nan):
    """An identified-model snapshot (companion.ident.identify.IdentifiedModel) with every lateral
    rate zero (the prime-I state x' = (v/U, pL/U, rL/U, phi) is held) and a surge equation of
    constant acceleration ``surge_e0`` (scaled units: du/dt = e0 U0^2 / L)."""
    import dataclasses

    from companion.ident.identify import IdentConfig, Identifier

    ident = Identifier(IdentConfig())
    m = ident.snapshot()
    sa = np.zeros(len(m.surge_a))
    sa[-1] = surge_e0
    return dataclasses.replace(m, A_p=np.zeros_like(m.A_p), B_p=np.zeros_like(m.B_p),
                               e0_p=np.zeros_like(m.e0_p), N_p=np.zeros_like(m.N_p),
                               C=np.zeros_like(m.C), surge_a=sa, usable=True,
                               bias_roll_rad=bias_roll)


@pytest.mark.parametrize("prime_update", [True, False])
def test_held_prime_state_keeps_the_turning_circle_while_slowing(prime_update):
    """A prime-I model holding r' = rL/U sails a circle of radius L/r' whatever its speed does
    (the nondimensional turn is the speed-independent one). Converting back at the speed of the
    *new* step keeps it; converting at the old speed (prime_speed_update=False) spirals in."""
    m = _prime_model(surge_e0=-0.15)                # du/dt = -0.042 m/s^2: 7 -> 4.5 m/s in 60 s
    r0 = math.radians(0.5)
    s = _state(r_radps=r0, n_abs_n_rpm2=4900.0)
    p = Predictor(PredictConfig(horizon_s=60.0, roll_kinematics=False,
                                prime_speed_update=prime_update)).predict(s, m)
    R = 7.0 / r0                                    # L / r' = U / r
    dist = [math.hypot(n, e - R) for n, e in p.ne_m]   # centre R to starboard of a north heading
    worst = max(abs(d - R) for d in dist)
    if prime_update:
        assert worst < 1e-4 * R, worst
    else:
        assert worst > 0.005 * R, worst


def test_published_roll_has_the_identified_roll_bias_removed():
    """The model runs in the roll sensor's frame; the published roll is the true one."""
    s = _state(phi_rad=math.radians(-3.0), p_radps=math.radians(0.2), n_abs_n_rpm2=4900.0)
    a = Predictor().predict(s, _prime_model())
    b = Predictor().predict(s, _prime_model(bias_roll=math.radians(-2.0)))
    for pa, pb in zip(a.path, b.path):
        assert pb[4] == pytest.approx(pa[4] + 2.0, abs=1e-9)
    assert b.max_roll_port_deg == pytest.approx(a.max_roll_port_deg - 2.0, abs=1e-9)
    c = Predictor(PredictConfig(correct_roll_bias=False)).predict(s, _prime_model(bias_roll=0.1))
    assert c.path[-1][4] == pytest.approx(a.path[-1][4], abs=1e-12)


def test_without_shaft_data_the_surge_is_held():
    """eq. 2.6 without its thrust input would stop the ship: with no valid n|n| the predictor
    holds the surge; with it, the (here decelerating) surge equation runs."""
    m = _prime_model(surge_e0=-0.01)
    held = Predictor().predict(_state(), m)
    assert held.ne_m[-1][0] == pytest.approx(7.0 * 120.0, abs=1e-6)
    run = Predictor().predict(_state(n_abs_n_rpm2=4900.0), m)
    a = -0.01 * 7.0 ** 2 / 175.0
    assert run.ne_m[-1][0] == pytest.approx(7.0 * 120.0 + 0.5 * a * 120.0 ** 2, rel=1e-3)
