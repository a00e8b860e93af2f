"""Rudder limit learned from saturation, usability hysteresis, warm starts that fail their first
check, diverged predictions never saved (companion.predict.predictor, companion.ident.skill,
companion.ident.identify)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.core.state import ShipState
from companion.core.units import DEG
from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier
from companion.ident.skill import UsabilityLatch
from companion.predict.corridor import CorridorConfig
from companion.predict.predictor import Envelope, PredictConfig, Predictor, RudderLimitEstimator
from companion.predict.trust import TrustStage
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def _rudder_run(limit_deg: float, order_deg: float = 20.0, seconds: float = 60.0):
    """A rudder slewing at 2.5 deg/s toward +-order, stopping at +-limit, 10 Hz."""
    est = RudderLimitEstimator(PredictConfig())
    d = 0.0
    for k in range(int(seconds * 10)):
        t = 0.1 * k
        order = order_deg if (t // 20) % 2 == 0 else -order_deg
        step = max(-0.25, min(0.25, order - d))
        d = max(-limit_deg, min(limit_deg, d + step))
        est.update(t, d * DEG, order * DEG)
    return est.limit_rad


def test_rudder_limit_is_the_parked_angle_short_of_the_order():
    assert _rudder_run(10.0) == pytest.approx(10.0 * DEG)
    assert _rudder_run(25.0, order_deg=35.0) == pytest.approx(25.0 * DEG)
    assert math.isnan(_rudder_run(35.0, order_deg=20.0))    # reaches its orders: nothing learned


def test_configured_rudder_limit_wins_and_default_until_seen():
    pr = Predictor(PredictConfig())
    assert pr.rudder_limit_rad() == pytest.approx(35.0 * DEG)
    pr.rudder_limit.limit_rad = 10.0 * DEG
    assert pr.rudder_limit_rad() == pytest.approx(10.0 * DEG)
    assert Predictor(PredictConfig(rudder_limit_deg=20.0)).rudder_limit_rad() == pytest.approx(20.0 * DEG)


def test_usability_latch_sets_at_most_once_per_dwell_and_clears_at_once():
    """The dwell runs from the last set: a model cleared soon after its publication comes back
    once the dwell since that set is over, never twice within one dwell."""
    latch = UsabilityLatch(0.5, 1.0, dwell_s=250.0)
    for t in (0.0, 10.0):
        latch.judge(0.2, t)
    assert latch.on
    latch.judge(2.0, 20.0)
    latch.judge(2.0, 30.0)
    assert not latch.on and "worse than the fall-back" in latch.reason
    for t in range(40, 260, 10):        # good again, but held off for the dwell since the set at 10 s
        latch.judge(0.2, float(t))
        assert not latch.on and "held off" in latch.reason
    latch.judge(0.2, 260.0)
    assert latch.on and latch.n_changes == 3
    latch.clear(300.0, "model path diverged")
    assert not latch.on and latch.reason == "not usable: model path diverged"
    for t in range(310, 510, 10):       # the dwell since the set at 260 s
        latch.judge(0.2, float(t))
        assert not latch.on
    latch.judge(0.2, 510.0)
    assert latch.on and latch.n_changes == 5
    # a verdict between the bands restarts the count
    latch = UsabilityLatch(0.5, 1.0)
    latch.judge_verdict(1, 0.0, "path", "", "")
    latch.judge_verdict(0, 1.0, "path", "", "")
    latch.judge_verdict(1, 2.0, "path", "", "")
    assert not latch.on
    latch.judge_verdict(1, 3.0, "path", "", "")
    assert latch.on and latch.reason == "usable: path"


def test_a_set_never_shown_is_retracted_without_holding_the_next_off():
    """A set whose first publication was refused was never seen: retracted, it is not a change
    and the dwell still runs from the set before (none here), so the next good checks set it."""
    latch = UsabilityLatch(0.5, 1.0, dwell_s=250.0)
    for t in (0.0, 10.0):
        latch.judge(0.2, t)
    assert latch.on and latch.n_changes == 1
    latch.retract("model path diverged at +190 s")
    assert not latch.on and latch.n_changes == 0 and "diverged" in latch.reason
    latch.judge(0.2, 20.0)
    assert not latch.on                  # the count restarted: two good checks again
    latch.judge(0.2, 30.0)
    assert latch.on and latch.n_changes == 1
    # a retract after a shown set (at 30 s) and its clear keeps that set's dwell
    latch.clear(40.0, "worse")
    for t in (50.0, 60.0):
        latch.judge(0.2, t)
    assert latch.on is False and "held off" in latch.reason
    for t in (280.0, 290.0):
        latch.judge(0.2, t)
    assert latch.on and latch.n_changes == 3
    latch.retract("refused")
    assert not latch.on and latch.set_s == 30.0 and latch.n_changes == 2


@pytest.fixture(scope="module")
def trained():
    sim = Simulator(SimConfig(rudder_limit_deg=20), get_scenario("zigzag10"))
    ident = Identifier(IdentConfig(), vessel="v")
    states = []
    for k in range(3000):
        tr = sim.step()
        if k % 2 == 0:
            states.append(to_ship_state(tr))
    for s in states[:1200]:
        ident.update(s)
    assert ident.usable
    return ident, states


def test_a_warm_start_failing_its_first_check_is_dropped(trained):
    ident, states = trained
    d = ident.to_dict()
    ns = len(ident.states)
    for est in d["lateral"]:               # the saved model steers the wrong way, and is sure of it
        est["theta"][ns] *= -1.0
        est["P"] = [[x * 1e-9 for x in row] for row in est["P"]]
    w = Identifier.from_dict(d, ident.cfg, vessel="v")
    assert w.warm_start.startswith("accepted")
    t0 = states[1200].t_s
    for s in states[1200:]:
        w.update(dataclasses.replace(s, t_s=s.t_s - t0))
        if not w.warm_start.startswith("accepted"):
            break
    assert w.warm_start.startswith("dropped: first check skill"), w.warm_start
    assert not w.usable and "warm start dropped" in w.snapshot().status


def test_a_diverged_prediction_makes_the_model_unusable_and_unsaveable(trained):
    ident, states = trained
    w = Identifier.from_dict(ident.to_dict(), ident.cfg, vessel="v")
    for s in states[1200:1700]:
        w.update(s)
    assert w.usable and not w.not_saveable
    w.reject("model path diverged at +30 s: roll 95 deg beyond 19.0")
    assert not w.usable and w.not_saveable.startswith("model path diverged")
    assert "diverged predictions 1" in w.snapshot().status


def test_predictor_publishes_the_fallback_for_a_diverging_model(trained):
    ident, states = trained
    m = ident.snapshot()
    bad = dataclasses.replace(m, A_p=m.A_p * 0 + 50.0)          # grows without bound
    pr = Predictor()
    for s in states[:200]:
        pr.observe(s)
    p = pr.predict(states[200], bad)
    assert p.model == "ctrv" and not p.model_usable and pr.n_diverged == 1
    assert pr.fault.startswith("model path diverged at +")
    ok = pr.predict(states[200], m)
    assert ok.model == "model" and pr.fault == ""


def _observed(trained, k: int):
    """The trained model, a predictor that has observed the first k states, and state k."""
    ident, states = trained
    pr = Predictor()
    for s in states[:k]:
        pr.observe(s)
    return ident.snapshot(), pr, states[k]


def test_a_first_showing_is_held_to_the_tighter_yaw_rate_bound(trained):
    """Predictor.predict(first_show=True) refuses a path whose yaw rate passes
    first_show_r_factor x the envelope's bound, which the same path without it stays within."""
    ident, states = trained
    m, pr, s = _observed(trained, 300)
    p = pr.predict(s, m)
    assert p.model == "model"
    hd = np.unwrap(np.radians([pt[3] for pt in p.path]))
    dt = p.path[1][0] - p.path[0][0]
    r_max = float(np.max(np.abs(np.diff(hd)))) / dt
    _, _, r_lim = pr.envelope.bounds(s.phi_rad, math.hypot(s.u_mps, s.v_mps))
    assert 0.05 * r_lim < r_max < 0.5 * r_lim          # turning, well inside the bound
    pr.cfg = dataclasses.replace(pr.cfg, first_show_r_factor=0.8 * r_max / r_lim)
    refused = pr.predict(s, m, first_show=True)
    assert refused.model == "ctrv" and "yaw rate" in pr.fault
    assert pr.predict(s, m).model == "model" and pr.fault == ""


def test_the_filter_start_transient_is_not_roll_seen():
    """Envelope: roll states of the first roll_settle_LU x L/U0 (100 s here) are not counted."""
    env = Envelope(PredictConfig(length_m=175.0, u0_mps=7.0))
    for t, phi_deg in ((0.0, 0.1), (0.3, 1.3), (99.0, -0.9), (101.0, -0.2), (140.0, 0.15)):
        env.observe(ShipState(t_s=t, phi_rad=phi_deg * DEG, valid=frozenset({"phi_rad"})))
    assert env.max_roll_rad == pytest.approx(0.2 * DEG) and env.n_roll == 2
    assert env.roll_credible(0.65) and not env.roll_credible(0.66)       # 2 x 0.2 + 0.25 deg
    assert not Envelope(PredictConfig()).roll_credible(0.0)              # no roll seen: none published


def test_a_max_roll_beyond_twice_the_roll_seen_is_withheld(trained):
    """TrustStage.publish: the identified model's max roll is published while it stays within
    roll_publish_factor x the largest roll the ship has shown (+ margin), and withheld (nan,
    counted) beyond it, its path kept."""
    ident, states = trained
    m, pr, s = _observed(trained, 700)
    settled = [x for x in states[:701] if x.t_s >= states[0].t_s + 4.0 * 175.0 / 7.0]
    assert pr.envelope.max_roll_rad == pytest.approx(max(abs(x.phi_rad) for x in settled))
    stage = TrustStage(CorridorConfig(enabled=False), pr.cfg, 175.0)
    p = stage.publish(pr.predict(s, m), s, m, ident, None, pr)
    roll = max(p.max_roll_port_deg, p.max_roll_stbd_deg)
    assert p.model == "model" and 0.5 < roll <= 2.0 * math.degrees(pr.envelope.max_roll_rad) + 0.25
    assert stage.n_roll_withheld == 0
    pr.envelope.max_roll_rad = (roll - 0.3) / 2.0 * DEG        # the ship had rolled less
    q = stage.publish(pr.predict(s, m), s, m, ident, None, pr)
    assert math.isnan(q.max_roll_port_deg) and math.isnan(q.max_roll_stbd_deg) and stage.n_roll_withheld == 1
    assert q.valid and q.path == p.path


def test_absurd_states_are_refused_and_counted():
    ident = Identifier(IdentConfig())
    names = ("u_mps", "v_mps", "p_radps", "r_radps", "phi_rad", "delta_rad")
    for k in range(20):
        ident.update(ShipState(t_s=0.2 * k, u_mps=7.0, v_mps=0.0, p_radps=0.0, r_radps=5.0,
                               phi_rad=0.0, delta_rad=0.0, valid=frozenset(names)))
    assert ident.n_absurd == 20 and ident.n_updates == 0
