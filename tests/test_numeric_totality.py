"""Numeric totality (docs/design.md sec. 5 and 7): random finite and non-finite, unstable and
ill-conditioned models and states through identification, prediction and advisory encoding
never raise, and a published prediction is finite and inside the ship's envelope."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.core.state import ShipState
from companion.formats.advisory import AdvisoryEncoder
from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier
from companion.predict.predictor import Predictor, current_from
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

ANY = st.floats(allow_nan=True, allow_infinity=True)
WILD = st.one_of(ANY, st.floats(-1e6, 1e6), st.floats(-2.0, 2.0), st.sampled_from([0.0, 1e-300, -1e308]))
FIELDS = ("u_mps", "v_mps", "p_radps", "r_radps", "phi_rad", "psi_rad", "delta_rad", "delta_sq_rad2",
          "n_rpm", "n_abs_n_rpm2", "delta_order_rad", "n_order_rpm", "vn_mps", "ve_mps", "sog_mps")
SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@functools.cache
def _model():
    """A real snapshot to perturb (its structure, terms and surge)."""
    sim = Simulator(SimConfig(rudder_limit_deg=20), get_scenario("zigzag10"))
    ident = Identifier(IdentConfig())
    for k in range(800):
        tr = sim.step()
        if k % 2 == 0:
            ident.update(to_ship_state(tr))
    return ident.snapshot()


def _state(vals: dict, t: float = 100.0) -> ShipState:
    kw = {n: vals.get(n, 0.0) for n in FIELDS}
    return ShipState(t_s=t, lat_deg=36.6, lon_deg=-121.9, **kw,
                     valid=frozenset(FIELDS) | {"lat_deg", "lon_deg"})


def _check_published(p, pr: Predictor) -> None:
    assert math.isfinite(p.max_roll_port_deg) and math.isfinite(p.max_roll_stbd_deg)
    for pt in p.path:
        assert all(math.isfinite(x) for x in pt), pt
    roll_lim, speed_lim, _ = pr.envelope.bounds(math.radians(p.roll_deg), 0.0)
    if p.model == "model":   # a published model path stays in the envelope (+ a physical bias)
        lim = math.degrees(roll_lim) + 2 * pr.cfg.roll_bias_max_deg + 1e-6
        assert max(p.max_roll_port_deg, p.max_roll_stbd_deg) <= lim
        assert max(abs(pt[4]) for pt in p.path) <= lim
    reach = p.horizon_s * speed_lim * 10.0 + 1.0
    assert all(math.hypot(n, e) <= reach for n, e in p.ne_m)
    enc = AdvisoryEncoder()
    for m in enc.prediction_messages(p, 0):
        enc.pack(m)


@SETTINGS
@given(st.fixed_dictionaries({n: WILD for n in FIELDS}))
def test_any_state_through_the_predictor(vals):
    s = _state(vals)
    for model in (_model(), dataclasses.replace(_model(), usable=True)):
        pr = Predictor()
        pr.observe(s)
        for kind in ("model", "ctrv", "dr"):
            p = pr.predict(s, model, current_from(0.3, -0.2), predictor=kind)
            _check_published(p, pr)


def _arr(draw, shape, elems):
    n = int(np.prod(shape))
    return np.array(draw(st.lists(elems, min_size=n, max_size=n)), dtype=float).reshape(shape)


@st.composite
def models(draw):
    """Random parameters: huge, tiny, unstable, non-finite, ill-conditioned (scaled rows)."""
    m = _model()
    elems = st.one_of(st.floats(-1e3, 1e3), WILD)
    scale = draw(st.sampled_from([1.0, 1e-8, 1e8]))
    kw = {name: _arr(draw, getattr(m, name).shape, elems) * scale
          for name in ("A_p", "B_p", "e0_p", "N_p", "C", "surge_a")}
    return dataclasses.replace(m, usable=True, bias_roll_rad=draw(WILD), **kw)


@SETTINGS
@given(models(), st.fixed_dictionaries({n: st.floats(-3.0, 3.0) for n in FIELDS}))
def test_any_model_through_the_predictor(model, vals):
    vals.update(u_mps=7.0, sog_mps=7.0, vn_mps=7.0, phi_rad=vals["phi_rad"] / 10)
    s = _state(vals)
    pr = Predictor()
    pr.observe(s)
    p = pr.predict(s, model, current_from(0.3, -0.2))
    _check_published(p, pr)
    if p.model != "model":
        assert pr.fault and not p.model_usable and pr.n_diverged == 1


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.fixed_dictionaries({n: WILD for n in FIELDS}), min_size=5, max_size=40))
def test_any_states_through_the_identifier(seq):
    ident = Identifier(IdentConfig(usable_window_s=2.0, usable_check_s=1.0))
    for k, vals in enumerate(seq):
        ident.update(_state(vals, t=0.2 * k))
        m = ident.snapshot()
        assert isinstance(m.status, str)
    assert ident.n_states == len(seq)
    m = ident.snapshot()
    if m.usable:
        assert np.all(np.isfinite(m.A_p)) and np.all(np.isfinite(m.B_p))
    pr = Predictor()
    _check_published(pr.predict(_state(seq[-1]), m), pr)
