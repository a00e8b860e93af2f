"""A containership identified online on the thesis excitation, with the companion's corridor
stage fed as the pipeline feeds it, kept at several instants so tests can fork the true ship
from there (tests/test_corridor.py, tests/test_trial.py). Computed once per test process."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from companion.filter.current import CurrentEstimator
from companion.formats.truth import to_ship_state
from companion.ident.identify import IdentConfig, Identifier
from companion.predict.corridor import CorridorConfig
from companion.predict.predictor import PredictConfig, Predictor
from companion.predict.roll_advice import advise
from companion.predict.trial import standard_trials
from companion.predict.trust import TrustStage
from sim_bridge.sim.manoeuvres import thesis_excitation
from sim_bridge.sim.simulator import SimConfig, Simulator

L_M, U0_MPS = 175.0, 7.0
RUDDER_LIMIT_DEG = 20.0
ADVICE_LIMIT_DEG = 6.0


@dataclass
class Instant:
    """What the companion knew at t_s, and the true ship to fork from."""

    t_s: float
    sim: Simulator          # a fork of the true ship at t_s (fork again before use)
    state: object
    model: object
    current: object
    prediction: object
    trials: list            # Predictions of standard_trials(RUDDER_LIMIT_DEG) from t_s
    advice: object          # RudderAdvice for ADVICE_LIMIT_DEG from t_s


@dataclass
class Identified:
    stage: TrustStage
    ident: Identifier
    predictor: Predictor
    instants: list[Instant]


@functools.lru_cache(maxsize=2)
def identified(duration_s: float = 420.0, keep_every_s: float = 10.0, keep_from_s: float = 300.0) -> Identified:
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=RUDDER_LIMIT_DEG, step_s=0.1, seed=1),
                    thesis_excitation())
    ident = Identifier(IdentConfig(length_m=L_M, u0_mps=U0_MPS))
    cur = CurrentEstimator()
    pcfg = PredictConfig(rudder_limit_deg=RUDDER_LIMIT_DEG)
    pred = Predictor(pcfg)
    stage = TrustStage(CorridorConfig(), pcfg, L_M)
    keep = []
    for k in range(int(round(duration_s / 0.1)) + 1):
        tr = sim.truth
        if k % 2 == 0:                     # 5 Hz states, 1 Hz publication as the pipeline
            s = to_ship_state(tr)
            ce = cur.update(s, None)
            ident.update(s)
            pred.observe(s)
            stage.observe(s)
            if k % 10 == 0:
                m = ident.snapshot()
                p = stage.publish(pred.predict(s, m, ce), s, m, ident, ce, pred)
                t = tr.t_s
                if t >= keep_from_s - 1e-6 and math.isclose(t % keep_every_s, 0.0, abs_tol=1e-6):
                    trials = stage.trials(s, m, ident, ce, pred, standard_trials(RUDDER_LIMIT_DEG))
                    adv = advise(stage.corridor, s, m, ident, ce, pred.rudder_rate.rate_radps, ADVICE_LIMIT_DEG)
                    keep.append(Instant(t, sim.fork(), s, m, ce, p, trials, adv))
        sim.step()
    return Identified(stage, ident, pred, keep)
