"""Reduced accuracy check of the identified model's 2-minute predictions (docs/design.md
sec. 7b), against the simulator's held-order truth on the nonlinear containership
with a 20 deg rudder limit. The full suite and table is bench/accuracy.py; this keeps three
short scenarios whose tolerances a wrong model fails (the thesis' linear model, 0.13 L median
over the bench suite, fails the first two; CTRV fails all three).

Truth: ``Simulator.fork().advance_held`` (the true ship with the present orders held), never
the companion's own output. Identification sees the states at 5 Hz from t = 0; predictions are
scored after the warm-up.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from companion.filter.current import CurrentEstimator
from companion.formats.truth import to_ship_state, with_sensor_noise
from companion.ident.identify import IdentConfig, Identifier
from companion.predict.predictor import PredictConfig, Predictor
from sim_bridge.sim.manoeuvres import Then, TurningCircle, ZigZag
from sim_bridge.sim.simulator import SimConfig, Simulator

L = 175.0
H = 120.0


@functools.cache
def run(name: str, linear: bool = False):
    """Per scored instant: 120 s end-point errors (model, ctrv), max-roll error, usable.
    ``linear``: the thesis' linear sway-roll-yaw model instead of the default."""
    scen, t0, t1, every, over, noisy = {
        "zigzag20_cur": (lambda: ZigZag(20.0, 20.0), 240.0, 360.0, 4.0,
                         dict(current_set_deg=290.0, current_drift_kn=1.5), False),
        "steady_turn": (lambda: Then(ZigZag(10.0, 10.0), TurningCircle(15.0), 200.0), 300.0, 400.0,
                        5.0, {}, False),
        "zigzag20_noisy": (lambda: ZigZag(20.0, 20.0), 240.0, 360.0, 4.0, {}, True),
    }[name]
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20.0, step_s=0.1, seed=1, **over), scen())
    ident = Identifier(IdentConfig(lateral_terms=()) if linear else IdentConfig())
    cur = CurrentEstimator()
    pred = Predictor(PredictConfig(rudder_limit_deg=20.0))
    rng = np.random.default_rng(7)
    out = []
    every_k = int(round(every / 0.1))
    for k in range(int(round(t1 / 0.1)) + 1):
        tr = sim.truth
        if k % 2 == 0:
            s = to_ship_state(tr)
            if noisy:
                s = with_sensor_noise(s, rng)
            ce = cur.update(s)
            ident.update(s)
            pred.observe(s)
            if k % every_k == 0 and tr.t_s >= t0 - 1e-9:
                m = ident.snapshot()
                n, e, _, phi = sim.fork().advance_held(int(round(H / 0.1)))
                port, stbd = max(0.0, -math.degrees(min(phi))), max(0.0, math.degrees(max(phi)))
                rec = {"usable": m.usable}
                for kind in ("model", "ctrv"):
                    p = pred.predict(s, dataclasses.replace(m, usable=True) if kind == "model" else None,
                                     ce, predictor=kind)
                    rec[kind] = math.hypot(tr.north_m + p.ne_m[-1][0] - n[-1], tr.east_m + p.ne_m[-1][1] - e[-1])
                    rec[kind + "_roll"] = max(abs(p.max_roll_port_deg - port), abs(p.max_roll_stbd_deg - stbd))
                out.append(rec)
        sim.step()
    return out


def _med(recs, key):
    return float(np.median([r[key] for r in recs]))


def test_zigzag_model_beats_ctrv_five_fold():
    recs = run("zigzag20_cur")
    m, c = _med(recs, "model"), _med(recs, "ctrv")
    print(f"\nzig-zag 20/20 + current: 120 s median model {m:.1f} m ({m / L:.3f} L), CTRV {c:.1f} m "
          f"({c / m:.1f}x); max-roll error median {_med(recs, 'model_roll'):.2f} deg")
    assert len(recs) >= 30
    assert m < 0.05 * L          # goal: < 0.1 L over all instants
    assert c > 5.0 * m           # goal: >= 5x CTRV on manoeuvring instants
    assert _med(recs, "model_roll") < 0.5     # goal: < 1 deg once converged
    assert all(r["usable"] for r in recs)     # published: the model, not the CTRV fall-back


def test_steady_turn_under_005_L():
    recs = run("steady_turn")
    m = _med(recs, "model")
    print(f"\nsteady 15 deg turn: 120 s median model {m:.1f} m ({m / L:.3f} L), CTRV "
          f"{_med(recs, 'ctrv'):.1f} m; roll error {_med(recs, 'model_roll'):.2f} deg")
    assert m < 0.05 * L
    assert max(r["model"] for r in recs) < 0.1 * L
    assert _med(recs, "model_roll") < 0.5
    assert all(r["usable"] for r in recs)


def test_noisy_sensors_still_well_below_ctrv():
    """Raw sensor noise (no pre-filter): the integrated regression keeps the differenced-rate
    noise from biasing the model (with the one-step delta form this scenario's median is ~5x
    worse)."""
    recs = run("zigzag20_noisy")
    m, c = _med(recs, "model"), _med(recs, "ctrv")
    print(f"\nnoisy zig-zag: 120 s median model {m:.1f} m ({m / L:.3f} L), CTRV {c:.1f} m")
    assert m < 0.1 * L
    assert c > 2.5 * m
    assert np.mean([r["usable"] for r in recs]) > 0.9


def test_the_thesis_linear_model_fails_the_zigzag_tolerance():
    """The same check on the thesis' linear sway-roll-yaw model must fail (so it can)."""
    recs = run("zigzag20_cur", linear=True)
    m, c = _med(recs, "model"), _med(recs, "ctrv")
    print(f"\nlinear model on the zig-zag: median {m:.1f} m, CTRV {c:.1f} m")
    assert not (m < 0.05 * L and c > 5.0 * m)
