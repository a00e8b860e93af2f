"""Is the identified model worth publishing? (docs/design.md sec. 5-7; Pollard 2003 sec. V.G)

- ``skill``: the present model run open loop over the last window of recorded inputs from the
  recorded start state, the way the predictor uses it (eq. 4.18-4.19, the step of
  companion.ident.model), each output's RMS error divided by that of persistence (the start
  state held, which is what the constant-turn-rate fall-back does for the rates). The path
  outputs v', r', u/U0 in prime-I units make the aggregate ``all``; roll rate is reported, not
  judged (wave-driven roll is beyond a steering model, and the path does not depend on it).
- ``hindcast``: the navigator's check over the prediction horizon: the model's path and the
  constant-turn-rate arc from the window's start against the track the ship sailed, in L;
  ``PathJudge`` says good (a tie with the arc or better), bad or neither.
- ``UsabilityLatch``: hysteresis on the verdicts (companion.ident.identify combines the two
  checks, docs/design.md sec. 5 "Publication"): two good checks set it, two bad ones clear
  it, at most one set per dwell.
- ``ConvergenceTracker``: eigenvalues steady over a window (reported; a forgetting estimator
  on a nonlinear ship never stops moving them, so usability does not rest on it).
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np

from companion.ident.model import StepCoefs
from companion.ident.terms import shaft_ratio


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


def _sn(rec: StepRecord, n_ref_rpm: float) -> float:
    """The recorded shaft-speed ratio of the slipstream terms (``terms.shaft_ratio``)."""
    return shaft_ratio(rec.surge.n_abs_n_rpm2 if rec.surge is not None else None, n_ref_rpm)


def skill(k: StepCoefs, buf, roll_row: str) -> tuple[dict[str, float], float, float]:
    """Open-loop skill over ``buf`` (StepRecords): per output RMS(sim - measured) /
    RMS(start - measured), ``all`` over the path outputs. Returns (skill, sum of squared path
    errors of persistence, number of records)."""
    s = k.structure
    states, outputs = s.states, s.outputs
    iv = states.index("v") if "v" in states else -1
    ip = states.index("p") if "p" in states else -1
    ir = states.index("r")
    iphi = states.index("phi") if "phi" in states else -1
    qv, qp, qr = (outputs.index(o) if o in outputs else -1 for o in ("v", "p", "r"))
    trap = roll_row == "trapezoid"
    rates = k.rates
    x0 = buf[0].x_prev
    # scalar states (a state the structure lacks stays 0, as ``rates`` takes it)
    v = v0 = x0[iv] if iv >= 0 else 0.0
    p = p0 = x0[ip] if ip >= 0 else 0.0
    r = r0 = x0[ir]
    f = x0[iphi] if iphi >= 0 else 0.0
    ev = ep = er = pv = pp = pr = 0.0
    U0sq = s.u0_mps ** 2
    nref = s.n_ref_rpm
    for rec in buf:
        tau = rec.tau
        xn = rec.x_now
        q = rates(v, p, r, f, rec.delta_rad, U0sq / (rec.U_mps * rec.U_mps), _sn(rec, nref))
        if qv >= 0:
            v = v + tau * q[qv]
            e = v - xn[iv]
            ev += e * e
            e = v0 - xn[iv]
            pv += e * e
        if qp >= 0:
            p1 = p + tau * q[qp]
            f = f + tau * (0.5 * (p + p1) if trap else p)
            p = p1
            e = p - xn[ip]
            ep += e * e
            e = p0 - xn[ip]
            pp += e * e
        r = r + tau * q[qr]
        e = r - xn[ir]
        er += e * e
        e = r0 - xn[ir]
        pr += e * e
    by_out = {"v": (ev, pv), "p": (ep, pp), "r": (er, pr)}
    err = [by_out[o][0] for o in outputs]
    pers = [by_out[o][1] for o in outputs]
    names = list(outputs)
    if s.surge_regressed and all(rec.surge is not None for rec in buf):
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


class Hindcast(NamedTuple):
    """Where the model's and the arc's paths from the start of the window ended, against the
    track the ship sailed (all through the water, in the start heading's frame), in L."""

    model_L: float       # end-point distance of the model's path from the sailed track
    arc_L: float         # ... of the constant-turn-rate arc's (the fall-back)
    span_s: float        # the window's length
    moved: float         # mean square change of the path outputs from the start (prime-I)


def hindcast(k: StepCoefs, buf, roll_row: str) -> Hindcast:
    """The navigator's check on the whole window ``buf`` (StepRecords): from its first
    recorded state, the model run open loop with the recorded rudder (its own sway, yaw and,
    with a surge model, speed; without one the start speed held, as the predictor does) and
    the constant-turn-rate arc (start yaw rate, speed and drift angle held) are integrated to
    paths, and so are the measured states (the sailed track through the water). Distances
    are in L and times in tau = h U / L, so the check is scale-free (docs/design.md sec. 7b).
    A model path that blows up ends infinitely far away.

    The model runs on scalar states (v, p, r, phi; a state the structure lacks stays 0, as
    ``StepCoefs.rates`` takes it) and each step's cos / sin is taken once: the same float
    operations as a state list would give, at half the cost (bench/budget.py)."""
    s = k.structure
    states, outputs = s.states, s.outputs
    outs = [states.index(o) for o in outputs]
    iv = states.index("v") if "v" in states else -1
    ir = states.index("r")
    ip = states.index("p") if "p" in states else -1
    iphi = states.index("phi") if "phi" in states else -1
    # each output's place in the tuple ``rates`` returns (-1: not an output)
    qv, qp, qr = (outputs.index(o) if o in outputs else -1 for o in ("v", "p", "r"))
    moved_idx = [j for j in outs if j != ip]
    trap = roll_row == "trapezoid"
    L, U0 = s.length_m, s.u0_mps
    U0sq = U0 * U0
    nref = s.n_ref_rpm
    g = U0sq / L
    surge = s.surge_regressed and all(rec.surge is not None for rec in buf)
    rates, surge_acc = k.rates, k.surge_acc
    first = buf[0]
    x0 = first.x_prev
    cos, sin, sqrt = math.cos, math.sin, math.sqrt
    Ua = first.U_mps
    u = first.surge.u0_mps if surge else Ua
    va0 = x0[iv] if iv >= 0 else 0.0
    ra = x0[ir] * Ua / L                    # the arc's yaw rate (rad/s), held
    ca, sa = sqrt(max(0.0, 1.0 - va0 * va0)), va0   # its course relative to the heading
    # the model's states
    v = x0[iv] if iv >= 0 else 0.0
    p = x0[ip] if ip >= 0 else 0.0
    r = x0[ir]
    f = x0[iphi] if iphi >= 0 else 0.0
    # sailed track, arc, model: heading and position (in L)
    pt = at = pm = 0.0
    nt = et = na = ea = nm = em = 0.0
    moved = 0.0
    dt = 0.0
    try:
        for rec in buf:
            tau_r = rec.tau
            dt = tau_r * L / rec.U_mps
            xp, xn = rec.x_prev, rec.x_now
            # the sailed track from the measured states (means over the step)
            vt = 0.5 * (xp[iv] + xn[iv]) if iv >= 0 else 0.0
            dpsi = tau_r * 0.5 * (xp[ir] + xn[ir])
            c = pt + 0.5 * dpsi
            ut = sqrt(max(0.0, 1.0 - vt * vt))
            cc, sc = cos(c), sin(c)
            nt += tau_r * (ut * cc - vt * sc)
            et += tau_r * (ut * sc + vt * cc)
            pt += dpsi
            # the arc
            da = ra * dt
            c = at + 0.5 * da
            step = Ua * dt / L
            cc, sc = cos(c), sin(c)
            na += step * (ca * cc - sa * sc)
            ea += step * (ca * sc + sa * cc)
            at += da
            # the model at its own speed
            Um = u / sqrt(max(1e-6, 1.0 - v * v)) if surge else Ua
            tau = dt * Um / L
            q = rates(v, p, r, f, rec.delta_rad, U0sq / (Um * Um), _sn(rec, nref))
            v1 = v + tau * q[qv] if qv >= 0 else v
            r1 = r + tau * q[qr]
            if qp >= 0:
                p1 = p + tau * q[qp]
                f += tau * (0.5 * (p + p1) if trap else p)
                p = p1
            if surge:
                sr = rec.surge
                u += dt * g * surge_acc(u, v * Um, r * Um / L, sr.delta_sq_rad2, sr.n_abs_n_rpm2)
            vbar = 0.5 * (v + v1)
            dpsi = tau * 0.5 * (r + r1)
            c = pm + 0.5 * dpsi
            ub = sqrt(max(0.0, 1.0 - vbar * vbar))
            cc, sc = cos(c), sin(c)
            nm += tau * (ub * cc - vbar * sc)
            em += tau * (ub * sc + vbar * cc)
            pm += dpsi
            v, r = v1, r1
            for j in moved_idx:
                e = xn[j] - x0[j]
                moved += e * e
    except (ArithmeticError, ValueError):
        nm = math.inf
    dm = math.hypot(nm - nt, em - et)
    return Hindcast(dm if math.isfinite(dm) else math.inf, math.hypot(na - nt, ea - et),
                    buf[-1].t_s - first.t_s + dt, moved / max(1, len(buf)))


class PathJudge(NamedTuple):
    """The verdict on one hindcast: the model is good when its path ended no farther from the
    sailed track than the arc's plus ``tie_L`` (in a steady turn both are near perfect:
    publishing the model is fine when it is not worse within the noise), bad when farther than
    that and than ``worse_rel`` times the arc's."""

    tie_L: float
    worse_rel: float

    def verdict(self, h: Hindcast) -> int:
        """+1 good, -1 bad, 0 in between."""
        if h.model_L <= h.arc_L + self.tie_L:
            return 1
        if not h.model_L <= h.arc_L * self.worse_rel:
            return -1
        return 0


class UsabilityLatch:
    """Set after ``n_confirm`` consecutive good checks, cleared after as many bad ones
    (``judge_verdict``; ``judge`` on a skill: below ``set_skill`` good, above ``clear_skill``
    bad); in between the counts restart. No flapping: the latch is set no sooner than
    ``dwell_s`` (10 L/U0 by default) after it was last set, so it turns usable at most once per
    dwell and changes at most twice; clearing is never delayed (a model worse than the
    fall-back, a diverging prediction or a numeric fault is not published). The dwell runs
    from the set, not the clear: a young model cleared soon after it was published comes back
    once the dwell since its first publication is over. ``reason`` says why."""

    def __init__(self, set_skill: float, clear_skill: float, n_confirm: int = 2,
                 dwell_s: float = 0.0) -> None:
        self.set_skill, self.clear_skill, self.n_confirm = set_skill, clear_skill, n_confirm
        self.dwell_s = dwell_s
        self.on = False
        self.n_good = self.n_bad = 0
        self.set_s = self._prev_set_s = -math.inf
        self.n_changes = 0
        self.reason = "not usable: no skill check yet"

    def judge(self, sk: float, t_s: float = math.nan) -> None:
        """Judge a skill (model / persistence RMS error)."""
        v = 1 if sk < self.set_skill else (-1 if sk > self.clear_skill else 0)
        self.judge_verdict(v, t_s, f"skill {sk:.2f}", "worse than the fall-back",
                           f"needs {self.n_confirm} checks below {self.set_skill:g}")

    def judge_verdict(self, verdict: int, t_s: float, what: str, bad_why: str, wait_why: str) -> None:
        """One check: ``verdict`` +1 good, -1 bad, 0 neither; ``what`` the figure it rests on
        (the reason's text), ``bad_why`` why a clear, ``wait_why`` what a set still needs."""
        if verdict > 0:
            self.n_good, self.n_bad = self.n_good + 1, 0
        elif verdict < 0:
            self.n_good, self.n_bad = 0, self.n_bad + 1
        else:
            self.n_good = self.n_bad = 0
        held = t_s - self.set_s < self.dwell_s    # False for nan: no dwell without a clock
        if not self.on and self.n_good >= self.n_confirm and not held:
            self._set(True, t_s, f"usable: {what}")
        elif self.on and self.n_bad >= self.n_confirm:
            self._set(False, t_s, f"not usable: {what}, {bad_why}")
        elif self.on:
            self.reason = f"usable: {what}"
        elif verdict > 0 and held:
            self.reason = f"not usable: {what}, held off {self.dwell_s - (t_s - self.set_s):.0f} s"
        elif not self.reason.startswith("not usable: model path") and not self.reason.startswith("not usable: numeric"):
            self.reason = f"not usable: {what} ({wait_why})"

    def _set(self, on: bool, t_s: float, reason: str) -> None:
        self.on = on
        if on:
            self._prev_set_s, self.set_s = self.set_s, t_s   # the dwell runs from the last set
        self.n_changes += 1
        self.reason = reason

    def retract(self, why: str) -> None:
        """Undo a set nobody saw (its first publication was refused, so the user was never told
        it was usable): off again, and the dwell runs from the set before, so one young model's
        refused path does not hold off the next good one for a whole dwell (KVLCC2 10/10
        zig-zag and RPM change: published 78 -> 100 %, docs/design.md sec. 5). Not a change, nor a flap."""
        if not self.on:
            return
        self.on = False
        self.set_s = self._prev_set_s
        self.n_changes -= 1
        self.n_good = 0
        self.reason = f"not usable: {why}"

    def clear(self, t_s: float = math.nan, why: str = "") -> None:
        if self.on:
            self._set(False, t_s, f"not usable: {why}")
        elif why:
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
            olds = [old for _, old in h]
            if any(old.shape != eig.shape for old in olds):
                ok = False
            else:   # every window entry at once: each row's largest relative change (nan stays nan)
                scale = np.maximum(np.abs(eig), 1e-6)
                ok = not bool((np.max(np.abs(np.array(olds) - eig) / scale, axis=1) > self.tol).any())
        if ok and not self.converged:
            self.since_s = t_s
        self.converged = ok
        return ok
