"""What the companion adds to a published prediction beyond the path itself (docs/outputs.md):
the uncertainty corridor (companion.predict.corridor), the null zone, roll-limited rudder
advice (companion.predict.roll_advice) and trial manoeuvres on request
(companion.predict.trial). One object the pipeline feeds; pure, no I/O."""

from __future__ import annotations

import dataclasses
import math

from companion.core.geo import LocalFrame
from companion.predict.corridor import Corridor, CorridorConfig, withhold_roll
from companion.predict.roll_advice import NO_ADVICE, RudderAdvice, advise
from companion.predict.trial import MAV_CMD_TRIAL, TrialAnswer, TrialRequest, parse_trial_command, run_trials

# MAV_RESULT codes (common.xml) for the trial request's COMMAND_ACK
MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED = 0, 1, 2


class TrustStage:
    """``observe`` every state; ``publish`` each prediction; ``trials`` on request."""

    def __init__(self, cfg: CorridorConfig, pcfg, length_m: float) -> None:
        self.cfg = cfg
        self.pcfg = pcfg.resolved()    # unset figures from its length_m, u0_mps (docs/design.md 3b)
        self.length_m = length_m
        self.corridor = Corridor(cfg, self.pcfg)
        self.advice: RudderAdvice = NO_ADVICE
        self._next_advice = -math.inf
        self.advice_every_s = 5.0
        self.n_roll_withheld = 0     # model max rolls beyond what the ship has shown (Envelope.roll_credible)

    def observe(self, state) -> None:
        if self.cfg.enabled:
            self.corridor.observe(state)

    def _sync_rudder_limit(self, predictor) -> None:
        """Steer the ensembles to the predictor's effective rudder limit (configured, else the
        saturation seen, companion.predict.predictor.RudderLimitEstimator)."""
        lim = math.degrees(predictor.rudder_limit_rad())
        if lim != self.pcfg.rudder_limit_deg:
            self.pcfg = dataclasses.replace(self.pcfg, rudder_limit_deg=lim)
            self.corridor.pcfg = self.pcfg

    def publish(self, pred, state, model, ident, current, predictor):
        self._sync_rudder_limit(predictor)
        rate = predictor.rudder_rate.rate_radps
        pred = self.corridor.attach(pred, state, model, ident, current, rate)
        if pred.model not in ("ctrv", "dr") and not predictor.envelope.roll_credible(
                max(pred.max_roll_port_deg, pred.max_roll_stbd_deg)):
            if math.isfinite(pred.max_roll_port_deg + pred.max_roll_stbd_deg):
                self.n_roll_withheld += 1
            withhold_roll(pred)
        lim = self.pcfg.roll_limit_deg
        if lim > 0:
            if pred.model_usable and pred.model not in ("ctrv", "dr") and model is not None:
                if state.t_s >= self._next_advice:
                    self._next_advice = state.t_s + self.advice_every_s
                    self.advice = advise(self.corridor, state, model, ident, current, rate, lim)
            else:
                self.advice = NO_ADVICE
            pred.rudder_adv_port_deg = self.advice.port_deg
            pred.rudder_adv_stbd_deg = self.advice.stbd_deg
        if self.pcfg.null_zone_L > 0:
            null_zone(pred, self.pcfg.null_zone_L * self.length_m)
        return pred

    def trials(self, state, model, ident, current, predictor, requests: list[TrialRequest]):
        self._sync_rudder_limit(predictor)
        return run_trials(self.corridor, state, model, ident, current,
                          predictor.rudder_rate.rate_radps, requests)


    def answer(self, msg, own_compid: int, state, model, ident, current, predictor) -> TrialAnswer | None:
        """A MAVLink trial request (companion.predict.trial) answered; None if ``msg`` is not
        one addressed to ``own_compid``."""
        requester = (msg.get_srcSystem(), msg.get_srcComponent())
        self._sync_rudder_limit(predictor)
        try:
            parsed = parse_trial_command(msg, own_compid, self.pcfg.rudder_limit_deg)
        except ValueError as e:
            return TrialAnswer(-1, requester, MAV_RESULT_DENIED, (), (), str(e))
        if parsed is None:
            return None
        rid, reqs = parsed
        preds = self.trials(state, model, ident, current, predictor, reqs) if state is not None else []
        if not preds:
            return TrialAnswer(rid, requester, MAV_RESULT_TEMPORARILY_REJECTED, tuple(reqs), (),
                               "no usable model or no heading/position yet")
        by_label = {r.label: r for r in reqs}
        return TrialAnswer(rid, requester, MAV_RESULT_ACCEPTED, tuple(by_label[p.trial] for p in preds),
                           tuple(preds))


def is_trial_request(msg) -> bool:
    """A COMMAND_LONG trial request (to whichever component: ``answer`` checks the target)."""
    return msg.get_type() == "COMMAND_LONG" and getattr(msg, "command", None) == MAV_CMD_TRIAL


def null_zone(pred, tol_m: float) -> bool:
    """Thesis recommendation (Pollard 2003 sec. VI): on a steady course show the straight heading
    line, not a model path that hardly differs from it. When every path point lies within
    ``tol_m`` of the line through the start along the start heading, the path is replaced by
    that line (same along-line progress per point) and ``null_zone`` set. True if replaced."""
    ne = pred.ne_m
    if not ne or len(ne) != len(pred.path) or not (math.isfinite(pred.heading_deg)
                                                   and math.isfinite(pred.lat) and math.isfinite(pred.lon)):
        return False
    psi = math.radians(pred.heading_deg)
    c, s = math.cos(psi), math.sin(psi)
    if max(abs(-n * s + e * c) for n, e in ne) >= tol_m:
        return False
    frame = LocalFrame(pred.lat, pred.lon)
    path, line = [], []
    for (t, _, _, _, roll), (n, e) in zip(pred.path, ne):
        d = n * c + e * s
        la, lo = frame.to_latlon(d * c, d * s)
        path.append((t, la, lo, pred.heading_deg, roll))
        line.append((d * c, d * s))
    pred.path, pred.ne_m = path, line
    pred.end_heading_deg = pred.heading_deg
    pred.null_zone = True
    return True
