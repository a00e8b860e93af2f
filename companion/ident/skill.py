"""Is the identified model worth publishing? (docs/design.md sec. 5-7; Pollard 2003 sec. V.G)

- ``skill``: the present model run open loop over the last window of recorded inputs from the
  recorded start state, the way the predictor uses it (eq. 4.18-4.19, the step of
  companion.ident.model), each output's RMS error divided by that of persistence (the start
  state held, which is what the constant-turn-rate fall-back does for the rates). The path
  outputs v', r', u/U0 in prime-I units make the aggregate ``all``; roll rate is reported, not
  judged (wave-driven roll is beyond a steering model, and the path does not depend on it).
- ``UsabilityLatch``: hysteresis on that skill: below the set level on two consecutive checks
  sets it, above the clear level (worse than persistence) on two clears it.
- ``ConvergenceTracker``: eigenvalues steady over a window (reported; a forgetting estimator
  on a nonlinear ship never stops moving them, so usability does not rest on it).
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np

from companion.ident.model import StepCoefs


class SurgeRecord(NamedTuple):
    """The recorded surge inputs of one step and the measured surge at its ends."""

    v_mps: float
    r_radps: float
    delta_sq_rad2: float
    n_abs_n_rpm2: float
    dt_s: float
    u0_mps: float        # u at the step's start
    u1_mps: float        # u at its end (measured)


class StepRecord(NamedTuple):
    """One regression step, kept for the skill check."""

    t_s: float
    x_prev: tuple        # prime-I model states at the step's start
    x_now: tuple         # ... at its end (measured)
    delta_rad: float     # the step's rudder input (input_hold)
    tau: float           # h U / L over the step
    U_mps: float         # speed at the step's start
    surge: SurgeRecord | None


def skill(k: StepCoefs, buf, roll_row: str) -> tuple[dict[str, float], float, float]:
    """Open-loop skill over ``buf`` (StepRecords): per output RMS(sim - measured) /
    RMS(start - measured), ``all`` over the path outputs. Returns (skill, sum of squared path
    errors of persistence, number of records)."""
    s = k.structure
    states, outputs = s.states, s.outputs
    outs = [states.index(o) for o in outputs]
    ip = states.index("p") if "p" in states else -1
    iphi = states.index("phi") if "phi" in states else -1
    trap = roll_row == "trapezoid"
    x = list(buf[0].x_prev)
    x0 = list(x)
    no = len(outs)
    err = [0.0] * no
    pers = [0.0] * no
    pos = [("v", "p", "r", "phi").index(x) for x in states]
    U0sq = s.u0_mps ** 2
    x4 = [0.0, 0.0, 0.0, 0.0]
    for rec in buf:
        for q, s_ in zip(pos, x):
            x4[q] = s_
        rates = k.rates(x4[0], x4[1], x4[2], x4[3], rec.delta_rad, U0sq / (rec.U_mps * rec.U_mps))
        xnew = list(x)
        for j, q in zip(outs, rates):
            xnew[j] = x[j] + rec.tau * q
        if iphi >= 0:
            xnew[iphi] = x[iphi] + rec.tau * (0.5 * (x[ip] + xnew[ip]) if trap else x[ip])
        x = xnew
        for i, j in enumerate(outs):
            e = x[j] - rec.x_now[j]
            err[i] += e * e
            e = x0[j] - rec.x_now[j]
            pers[i] += e * e
    names = list(outputs)
    if s.surge == "nonlinear" and all(rec.surge is not None for rec in buf):
        L, U0 = s.length_m, s.u0_mps
        g = U0 * U0 / L
        u = u0 = buf[0].surge.u0_mps
        eu = pu = 0.0
        for rec in buf:
            sr = rec.surge
            u += sr.dt_s * g * k.surge_acc(u, sr.v_mps, sr.r_radps, sr.delta_sq_rad2, sr.n_abs_n_rpm2)
            e = (u - sr.u1_mps) / U0
            eu += e * e
            e = (u0 - sr.u1_mps) / U0
            pu += e * e
        err.append(eu)
        pers.append(pu)
        names.append("u")
    out: dict[str, float] = {}
    for name, e, p_ in zip(names, err, pers):
        # a simulation that blew up (inf / nan error) is judged as bad as it gets
        out[name] = (math.sqrt(e / p_) if math.isfinite(e) else math.inf) if p_ > 0 else math.nan
    path = [i for i, name in enumerate(names) if name != "p"]
    E, P = sum(err[i] for i in path), sum(pers[i] for i in path)
    out["all"] = math.sqrt(E / P) if (math.isfinite(E) and P > 0) else math.inf
    return out, P, len(buf)


class UsabilityLatch:
    """Set after ``n_confirm`` consecutive skills below ``set_skill``, cleared after as many
    above ``clear_skill``; in between the counts restart. No flapping: after a clear the latch
    is set again no sooner than ``dwell_s`` (10 L/U0 by default) later, so it turns usable at
    most once per dwell; clearing is never delayed (a model worse than the fall-back, a
    diverging prediction or a numeric fault is not published). ``reason`` says why."""

    def __init__(self, set_skill: float, clear_skill: float, n_confirm: int = 2,
                 dwell_s: float = 0.0) -> None:
        self.set_skill, self.clear_skill, self.n_confirm = set_skill, clear_skill, n_confirm
        self.dwell_s = dwell_s
        self.on = False
        self.n_good = self.n_bad = 0
        self.changed_s = -math.inf
        self.n_changes = 0
        self.reason = "not usable: no skill check yet"

    def judge(self, sk: float, t_s: float = math.nan) -> None:
        if sk < self.set_skill:
            self.n_good, self.n_bad = self.n_good + 1, 0
        elif sk > self.clear_skill:
            self.n_good, self.n_bad = 0, self.n_bad + 1
        else:
            self.n_good = self.n_bad = 0
        held = t_s - self.changed_s < self.dwell_s    # False for nan: no dwell without a clock
        if not self.on and self.n_good >= self.n_confirm and not held:
            self._set(True, t_s, f"usable: skill {sk:.2f}")
        elif self.on and self.n_bad >= self.n_confirm:
            self._set(False, t_s, f"not usable: skill {sk:.2f}, worse than the fall-back")
        elif self.on:
            self.reason = f"usable: skill {sk:.2f}"
        elif sk < self.set_skill and held:
            self.reason = f"not usable: skill {sk:.2f}, held off {self.dwell_s - (t_s - self.changed_s):.0f} s"
        elif not self.reason.startswith("not usable: model path") and not self.reason.startswith("not usable: numeric"):
            self.reason = f"not usable: skill {sk:.2f} (needs {self.n_confirm} checks below {self.set_skill:g})"

    def _set(self, on: bool, t_s: float, reason: str) -> None:
        self.on = on
        if not on:
            self.changed_s = t_s     # the dwell runs from the last clear
        self.n_changes += 1
        self.reason = reason

    def clear(self, t_s: float = math.nan, why: str = "") -> None:
        if self.on:
            self._set(False, t_s, f"not usable: {why}")
        elif why:
            self.changed_s = t_s if math.isfinite(t_s) else self.changed_s
            self.reason = f"not usable: {why}"
        self.n_good = 0


class ConvergenceTracker:
    """Eigenvalues steady (relative change below ``tol``) over ``window_s`` and at least
    ``min_s`` of updates -> converged."""

    def __init__(self, window_s: float, tol: float, min_s: float) -> None:
        self.window_s, self.tol, self.min_s = window_s, tol, min_s
        self.hist: deque[tuple[float, np.ndarray]] = deque()
        self.converged = False
        self.since_s = math.nan

    def add(self, t_s: float, eig: np.ndarray, updated_s: float, h_s: float) -> bool:
        h = self.hist
        h.append((t_s, eig))
        while h and h[0][0] < t_s - self.window_s - 1e-9:
            h.popleft()
        ok = bool(np.all(np.isfinite(eig))) and len(h) > 1 \
            and h[-1][0] - h[0][0] >= self.window_s - h_s - 1e-9 and updated_s >= self.min_s
        if ok:
            scale = np.maximum(np.abs(eig), 1e-6)
            for _, old in h:
                if old.shape != eig.shape or np.max(np.abs(old - eig) / scale) > self.tol:
                    ok = False
                    break
        if ok and not self.converged:
            self.since_s = t_s
        self.converged = ok
        return ok
