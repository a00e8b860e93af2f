"""How far to trust the path: uncertainty corridor and max-roll interval (docs/outputs.md
"Corridor"; Pollard 2003 sec. VI: the ELS covariance is computed but unused).

An ensemble of the identified model, integrated as one numpy array with a leading member axis:

- **parameter draws**: per MISO output (thesis III.B.6: each its own P) theta ~ N(theta_hat,
  m P sigma2), the identifier's named estimates (``IdentifiedModel.estimates``: P sigma2 with
  sigma2 the residual variance, thesis eq. 3.20) and m the steps of the integrated regression
  (``IdentConfig.diff_window_s``): overlapping windows count each datum m times, so P sigma2
  alone is m-fold over-confident. Antithetic pairs (z, -z) keep the ensemble centred;
- **state draws**: the start state's uncertainty (heading, yaw and roll rate, roll, speed) at the
  pre-filter's noise figures;
- **model structure** (``turn_error``): the parameter covariance does not see a linear model's
  error in a sustained turn; the path is given a relative error ``turn_rel`` of its heading
  change, a spread that is nil on a straight course and grows in a turn;
- **current**: its displacement is sigma t exactly (the kinematics add it), so it is added to
  the calibrated spread, not drawn (``Corridor.current_std``): the estimate's figure, or while
  there is none (the path ignores the current) the GPS-minus-log speed;
- **integration**: the same prime-I rate model as the predictor (x' += tau (A' x' + B' delta +
  N' t(x') + e0'), tau = h U / L, surge eq. 2.6, kinematics with cos phi) at a coarser step
  (``step_LU`` in L/U0) with Heun's method where the members' paths are published (trials,
  advice) and the two-step Adams-Bashforth method (half the rate evaluations) where only their
  spread is (the held-order corridor, hindcasts), the rudder moving toward the order at the
  observed slew rate as in the predictor.

The corridor is the ensemble's spread about its own nominal member (mean parameters, mean
state), put around the published path: per point the along- and cross-track standard
deviations (axes: the nominal course over ground there) times ``k = sqrt(-2 ln(1 - p))``, so
the true point lies inside the ellipse with these semi-axes with probability p (2-D Gaussian).

**Calibration** (``Calibrator``): P under forgetting and a linear model on a nonlinear ship are
over-confident, so the model spread is multiplied by a factor measured on the ship's own track:
every ``calib_every_H`` of the horizon the ensemble of the publication about one horizon ago is
re-run over the rudder, RPM and speed the ship really had since (a *hindcast*, with the current
known now: the model is judged, not the current), and the along- and cross-track errors of the
pre-filtered track from it are recorded per offset bucket (``calib_buckets`` of the horizon),
one point per hindcast and bucket (its nodes there are not independent), with the raw spreads.
Per point the factor that puts it on the ellipse of probability p (the current's spread is not
scaled); the bucket's factor is the p-quantile of these, so that p of recent points fall
inside. A diverged hindcast is a miss. The held-order corridor is judged by the points that
are held-order samples, where there are ``calib_min`` of them: those whose nominal path the
orders given since the publication kept within ``calib_held_gate`` model sigmas of the
held-order path published then (``held_departure``); the others also hold the model's response
to new orders. A bucket with too few hindcasts takes the larger of
``young_inflation`` and the nearest shorter bucket's factor: a young model draws a wide
corridor, not a wrong narrow one. The current estimate's change over each hindcast's horizon
is the forward corridor's current spread (``Corridor.current_std``). The max-roll interval is
inflated by its own factor from whole-horizon hindcasts.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from collections import deque
from dataclasses import dataclass

import numpy as np

from companion.core.units import DEG
from companion.ident.terms import SHAFT_TERMS, shaft_ratio


@dataclass
class CorridorConfig:
    """Uncertainty corridor and its calibration (docs/outputs.md "Corridor")."""

    enabled: bool = True
    probability: float = 0.95       # the corridor's stated probability (0.5 .. 0.999)
    members: int = 24               # ensemble draws (antithetic pairs) besides the nominal one
    step_LU: float = 0.08           # ensemble step in L/U0 (2 s for L/U0 = 25 s) ...
    max_step_s: float = 2.0         # ... at most this
    max_steps: int = 600            # bound on the ensemble's steps (small craft, long horizons)
    seed: int = 2003                # the draws are fixed: same log -> same corridor
    overlap_inflation: bool = True  # m P sigma2 (module docstring), not P sigma2
    # start-state uncertainty, 1 sigma (sensor figures: the pre-filter's posterior is tighter)
    heading_std_deg: float = 0.1
    yaw_rate_std_degps: float = 0.01
    roll_std_deg: float = 0.05
    roll_rate_std_degps: float = 0.02
    speed_std_mps: float = 0.02
    current_std_mps: float = 0.03   # a valid current estimate (Doppler log, 20 s smoothing)
    current_unknown_std_mps: float = 0.25   # no estimate yet: a tidal current's prior (~0.5 kn),
                                            # or the GPS-minus-log speed if larger
    turn_rel: float = 0.02          # model-structure term: relative error of the heading change (turn_error)
    order_rel: float = 0.1          # a new order's (trial) response: relative error (order_error)
    # calibration on the ship's own track (hindcasts)
    calib_every_H: float = 1 / 48   # a hindcast every this share of the horizon (2.5 s of 120 s) ...
    calib_buckets: int = 12         # ... its offsets grouped in this many buckets (10 s wide)
    calib_window: int = 120         # last N hindcasts per bucket (5 min)
    calib_min: int = 24             # fewer: the bucket is young (1 min of hindcasts)
    calib_held_gate: float = 2.0    # a hindcast point is a held-order sample if the orders given since its
                                    # publication moved the path by at most this many model sigmas
    young_inflation: float = 1.5    # factor of a young bucket (at least)
    inflation_min: float = 0.5      # a calibrated factor never shrinks the ensemble's spread below half
    # held orders beyond the inputs the hindcasts have seen (their steering |input| x this, their
    # thrust n|n| / this .. x this): the calibration says nothing of them, factor 1 at least
    calib_input_margin: float = 1.2
    inflation_max: float = 50.0
    # max-roll spread = ensemble spread (+) roll sensor / identified roll-bias uncertainty (+)
    # a share of the predicted heel change (the linear roll model's error, README "Limits")
    roll_std_floor_deg: float = 0.25
    roll_model_rel: float = 0.1
    roll_unknown_deg: float = 45.0  # an upper max-roll bound above this: max roll not published

    def __post_init__(self) -> None:
        if not 0.5 <= self.probability <= 0.999:
            raise ValueError("corridor.probability must be in [0.5, 0.999], e.g. 0.95")
        if self.members < 2 or self.members % 2:
            raise ValueError("corridor.members must be an even number >= 2 (antithetic pairs), e.g. 24")
        if not (self.step_LU > 0 and self.max_step_s > 0 and self.max_steps >= 10):
            raise ValueError("corridor.step_LU and max_step_s must be > 0, max_steps >= 10")
        if not 0.0 <= self.turn_rel <= 1.0:
            raise ValueError("corridor.turn_rel must be in [0, 1] (a relative error of the turn), e.g. 0.02")
        if not (0 < self.calib_every_H <= 1 and self.calib_buckets >= 1):
            raise ValueError("corridor: 0 < calib_every_H <= 1 (a share of the horizon), calib_buckets >= 1")
        if not self.calib_held_gate > 0:
            raise ValueError("corridor.calib_held_gate must be > 0 (model sigmas; inf = every hindcast point), e.g. 2")
        if not self.calib_input_margin >= 1.0:
            raise ValueError("corridor.calib_input_margin must be >= 1 (a ratio to the inputs seen), e.g. 1.2")
        if not 1.0 <= self.young_inflation <= self.inflation_max or self.inflation_min <= 0:
            raise ValueError("corridor: 0 < inflation_min, 1 <= young_inflation <= inflation_max")


def half_width(k: float, f, raw_std_m, current_std_m=0.0):
    """Corridor half-width: k x the calibrated model spread (f x raw) (+) the current's."""
    return k * np.hypot(f * raw_std_m, current_std_m)


def ellipse_k(p: float) -> float:
    """Semi-axis in sigmas of the 2-D Gaussian ellipse holding probability p (chi2 with 2 dof)."""
    return math.sqrt(-2.0 * math.log(1.0 - p))


def interval_z(p: float) -> float:
    """Two-sided 1-D Gaussian interval half-width in sigmas for probability p."""
    return statistics.NormalDist().inv_cdf(0.5 + 0.5 * p)


# ---- the ensemble model ----------------------------------------------------------------------

@dataclass(frozen=True)
class EnsembleParams:
    """Identified-model parameters for ``Mp`` members (member 0 = the estimate itself).

    ``theta`` (Mp, 3, nz): prime-I rate coefficients of v', p', r' on the regressor
    ``[v', p', r', phi, delta, terms(x')..., 1]`` (zero rows for outputs the model lacks: held);
    ``surge`` (Mp, ns) on ``surge_regressor``'s layout, or None for constant surge."""

    theta: np.ndarray
    surge: np.ndarray | None
    terms: tuple[str, ...]
    surge_terms: tuple[str, ...]
    outputs: tuple[str, ...]
    length_m: float
    u0_mps: float
    n_ref_rpm: float
    h_s: float

    @property
    def n_members(self) -> int:
        return self.theta.shape[0]


def _stdnormal(cfg: CorridorConfig, n: int) -> np.ndarray:
    """(members, n) fixed antithetic standard-normal draws (seeded: deterministic)."""
    half = cfg.members // 2
    z = np.random.default_rng(cfg.seed).standard_normal((half, n))
    return np.concatenate([z, -z])


def draw_params(model, cfg: CorridorConfig, overlap_steps: tuple[int, int] = (1, 1)) -> EnsembleParams | None:
    """Member 0 = the snapshot's estimate; members 1.. drawn from each MISO output's
    N(theta, m P sigma2) over its base parameters (``model.estimates``: companion.ident.model
    OutputEstimate; the ELS noise terms only act on the first prediction step and are left
    out). ``overlap_steps`` = m of the lateral and surge integrated regressions. None when
    the model has no estimates (a given model, not an identified one)."""
    ests = tuple(getattr(model, "estimates", ()))
    if not ests:
        return None
    terms = tuple(model.terms)
    col = {"v": 0, "p": 1, "r": 2, "phi": 3, "delta": 4, "1": 5 + len(terms)}
    col.update({t: 5 + j for j, t in enumerate(terms)})
    nz = 6 + len(terms)
    Mp = cfg.members + 1
    Z = _stdnormal(cfg, sum(e.n_base for e in ests))
    theta = np.zeros((Mp, 3, nz))
    surge = None
    off = 0
    for est in ests:
        nb = est.n_base
        mean = np.asarray(est.theta[:nb], float)
        lateral = est.output != "u"
        m = float(overlap_steps[0 if lateral else 1]) if cfg.overlap_inflation else 1.0
        dev = _chol_draws(np.asarray(est.cov[:nb, :nb], float) * m, Z[:, off:off + nb])
        off += nb
        if dev is None:
            return None
        if lateral:
            cols = [col[c] for c in est.columns[:nb]]
            row = col[est.output]
            theta[0, row, cols] = mean
            theta[1:, row, cols] = mean + dev
        elif getattr(model, "surge_kind", "") == "nonlinear":
            surge = np.vstack([mean, mean + dev])
    return EnsembleParams(theta=theta, surge=surge, terms=terms,
                          surge_terms=tuple(getattr(model, "surge_terms", ())), outputs=tuple(model.outputs),
                          length_m=float(model.length_m), u0_mps=float(model.u0_mps),
                          n_ref_rpm=float(model.n_ref_rpm), h_s=float(model.h_s))


def _chol_draws(C: np.ndarray, z: np.ndarray) -> np.ndarray | None:
    """z @ L^T with C = L L^T (eigen-decomposition: C may be only semi-definite)."""
    if not np.all(np.isfinite(C)):
        return None
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    Lm = V * np.sqrt(np.maximum(w, 0.0))
    return z @ Lm.T


# ---- inputs: rudder and shaft toward their orders --------------------------------------------

@dataclass(frozen=True)
class OrderSchedule:
    """Orders for one path: from ``t_s`` (offset from the start) on, rudder order (effective
    rudder, rad; nan = keep the present order/rudder) and shaft order (rpm; nan = keep)."""

    steps: tuple[tuple[float, float, float], ...]   # (t_offset_s, rudder_order_rad, rpm_order)

    @staticmethod
    def held() -> OrderSchedule:
        return OrderSchedule(())


@dataclass(frozen=True)
class InputTrack:
    """Rudder and thrust inputs at the ensemble's nodes, one row per path: (T, K+1)."""

    delta_rad: np.ndarray
    delta_sq_rad2: np.ndarray
    n_abs_n_rpm2: np.ndarray
    thrust_known: bool


def input_track(state, schedules: list[OrderSchedule], t_nodes: np.ndarray, pcfg,
                rudder_rate_radps: float) -> InputTrack:
    """The rudder moved toward its order rate-limited at the observed slew rate with the
    servo lag inside (as ``Predictor``), the shaft toward its order with a first-order lag,
    sub-stepped at the model step so the rate limit acts as in the predictor."""
    n_rud = max(1, len(state.rudders_rad))
    d0 = state.delta_rad if math.isfinite(state.delta_rad) else 0.0
    s0 = state.delta_sq_rad2
    if state.steering == "diff_thrust":   # a rudderless boat: its differential thrust (order), held
        d0 = state.diff_thrust_order if state.ok("diff_thrust_order") else state.diff_thrust
        s0 = d0 * d0
    o0 = state.delta_order_rad if (pcfg.follow_rudder_order and math.isfinite(state.delta_order_rad)) else math.nan
    lim = pcfg.rudder_limit_deg * DEG * n_rud
    tc = pcfg.rudder_servo_tc_s
    n_now = state.n_rpm
    nabs0 = state.n_abs_n_rpm2 if math.isfinite(state.n_abs_n_rpm2) else 0.0
    thrust_known = state.ok("n_abs_n_rpm2")
    nper = nabs0 / (n_now * abs(n_now)) if (math.isfinite(n_now) and abs(n_now) > 1e-6) else math.nan
    n_ord0 = state.n_order_rpm if (pcfg.follow_rpm_order and math.isfinite(state.n_order_rpm)) else math.nan
    T, K1 = len(schedules), len(t_nodes)
    D = np.empty((T, K1))
    S = np.empty((T, K1))
    NN = np.empty((T, K1))
    sub = 0.2
    for j, sch in enumerate(schedules):
        delta, order = d0, o0
        n_cur, n_ord = n_now, n_ord0
        steps = sorted(sch.steps)
        si = 0
        t = 0.0
        for k, tk in enumerate(t_nodes):
            while t < tk - 1e-9:
                while si < len(steps) and steps[si][0] <= t + 1e-9:
                    _, ro, no = steps[si]
                    if math.isfinite(ro):
                        order = min(max(ro, -lim), lim)
                    if math.isfinite(no):
                        n_ord = no
                    si += 1
                t_end = min(tk, steps[si][0]) if si < len(steps) else tk
                seg = t_end - t
                if math.isfinite(order):
                    tt = 0.0
                    while tt < seg - 1e-9 and abs(order - delta) > 1e-9:
                        h = min(sub, seg - tt)
                        lag = 1.0 - math.exp(-h / tc) if tc > 0 else 1.0
                        mx = rudder_rate_radps * n_rud * h
                        delta += min(max((order - delta) * lag, -mx), mx)
                        tt += h
                if math.isfinite(n_ord) and math.isfinite(n_cur):
                    a = math.exp(-seg / pcfg.shaft_tc_s) if pcfg.shaft_tc_s > 0 else 0.0
                    n_cur = n_ord + (n_cur - n_ord) * a
                t = t_end
            D[j, k] = delta
            # sum of squares of equal rudders (eq. 2.1) once the rudder moves, else as measured
            S[j, k] = s0 if (not math.isfinite(order) and math.isfinite(s0)) \
                else delta * delta / n_rud
            if math.isfinite(nper) and math.isfinite(n_cur):
                NN[j, k] = nper * n_cur * abs(n_cur)
            elif math.isfinite(n_ord) and not math.isfinite(nper):
                NN[j, k] = max(1, len(state.shafts_rpm)) * n_ord * abs(n_ord)   # ship stopped: eq. 2.2
            else:
                NN[j, k] = nabs0
    return InputTrack(D, S, NN, thrust_known)


# ---- integration ------------------------------------------------------------------------------

@dataclass
class EnsembleStart:
    """Start state per member (arrays broadcastable to (T, Mp))."""

    u: np.ndarray
    v: np.ndarray
    p: np.ndarray
    r: np.ndarray
    phi: np.ndarray
    psi: np.ndarray
    cn: np.ndarray
    ce: np.ndarray


@dataclass(frozen=True)
class EnsembleRun:
    """Integrated members at the nodes: arrays (T, Mp, K+1); ``t_s`` (K+1,)."""

    t_s: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray
    psi_rad: np.ndarray
    phi_rad: np.ndarray
    vn_mps: np.ndarray
    ve_mps: np.ndarray


def _surge_terms(a: np.ndarray, inputs: InputTrack, ep: EnsembleParams):
    """``companion.ident.identify.surge_acc`` split for the inner loop: per member the state
    coefficients on (u, |u|u, v r, r^2, v^2) and per (path, member, node) the input part
    (delta^2, n|n|, u|n| and the constant), so a step costs five products."""
    U0, L, nr = ep.u0_mps, ep.length_m, ep.n_ref_rpm
    U2 = U0 * U0
    cu, cuu, cvr, crr = a[:, 0] / U0, a[:, 1] / U2, a[:, 2] * L / U2, a[:, 3] * L * L / U2
    dsq, nn = inputs.delta_sq_rad2[:, None, :], inputs.n_abs_n_rpm2[:, None, :]   # (T, 1, K)
    c = a[:, 4, None] * dsq + a[:, 5, None] * nn / (nr * nr)
    cvv = np.zeros_like(cu)
    gu = np.zeros_like(c)
    i = 6
    for t in ep.surge_terms:
        if t == "vv":
            cvv = a[:, i] / U2
        else:   # "un": u |n| with |n| = sqrt|n|n|
            gu = gu + a[:, i, None] * np.copysign(np.sqrt(np.abs(nn)), nn) / (U0 * nr)
        i += 1
    c = c + a[:, i, None]
    return cu, cuu, cvr, crr, cvv, c, gu


# prime-I state rows of the integration array: the first four are also the regressor's first
# four rows (one copy per step), phi and psi adjacent (one cosine for both)
_V, _P, _R, _PHI, _PSI, _U, _N, _E = range(8)


def integrate(ep: EnsembleParams, start: EnsembleStart, inputs: InputTrack, t_nodes: np.ndarray,
              roll_kinematics: bool = True, scheme: str = "heun") -> EnsembleRun:
    """Every (path, member) at once: one array of shape (8, T x Mp) holds v', p', r', phi, psi,
    u, north, east, and a rate evaluation is a few dozen numpy calls whatever the number of
    paths and members (the lateral rates and the surge acceleration are one contraction of
    one regressor with the members' coefficients). ``scheme`` "heun" (Heun's method, the
    paths themselves are published: trials, advice) or "ab2" (two-step Adams-Bashforth, one
    rate evaluation per step instead of two, for the spread alone: ``ab2_ok`` says when it is
    stable at this step)."""
    from companion.ident.identify import LATERAL_TERMS
    L, U0 = ep.length_m, ep.u0_mps
    T = inputs.delta_rad.shape[0]
    Mp = ep.n_members
    B = T * Mp
    K1 = len(t_nodes)
    nt = len(ep.terms)
    fns = tuple(LATERAL_TERMS[t] for t in ep.terms)
    surge_on = ep.surge is not None and inputs.thrust_known
    # regressor rows: [v', p', r', phi, delta, terms..., 1] then, with surge, the dimensional
    # [u, |u|u, v r, r^2, v^2, u g(k), c(k)] (``_surge_terms``)
    nl = 6 + nt
    nz = nl + (7 if surge_on else 0)
    Z = np.zeros((nz, B))
    Z[nl - 1] = 1.0
    coef = np.zeros((B, 4, nz))                   # outputs v', p', r' (times U/L), u' (as is)
    coef[:, 0:3, :nl] = np.broadcast_to(ep.theta[None], (T,) + ep.theta.shape).reshape(B, 3, nl)
    delta = np.repeat(inputs.delta_rad, Mp, axis=0).T.copy()            # (K, B)
    # the slipstream term's shaft-speed ratio n|n| / n_ref^2 (1 without a thrust input)
    s_n = np.ones_like(delta)
    if inputs.thrust_known and SHAFT_TERMS.intersection(ep.terms):
        s_n = shaft_ratio(np.repeat(np.asarray(inputs.n_abs_n_rpm2, float), Mp, axis=0).T, ep.n_ref_rpm)
    if surge_on:
        cu, cuu, cvr, crr, cvv, c, gu = _surge_terms(ep.surge, inputs, ep)
        k_u = U0 * U0 / L
        one = np.ones_like(cu)
        for j, x in enumerate((cu, cuu, cvr, crr, cvv, one, one)):
            coef[:, 3, nl + j] = k_u * np.tile(x, T)
        c = np.broadcast_to(c, (T, Mp, K1)).reshape(B, K1).T.copy()
        gu = np.broadcast_to(gu, (T, Mp, K1)).reshape(B, K1).T.copy()
    has_p = "p" in ep.outputs

    def bc(x):
        return np.broadcast_to(np.asarray(x, float), (T, Mp)).reshape(B).copy()

    Y = np.zeros((8, B))
    u0, v0 = bc(start.u), bc(start.v)
    U = np.maximum(np.sqrt(u0 * u0 + v0 * v0), 1e-3)
    Y[_U] = u0
    Y[_V] = v0 / U
    Y[_P] = bc(start.p) * L / U if has_p else 0.0
    Y[_R] = bc(start.r) * L / U
    Y[_PHI] = bc(start.phi)
    Y[_PSI] = bc(start.psi)
    cn, ce = bc(start.cn), bc(start.ce)
    cos2 = np.empty((2, B))                        # (cos phi, cos psi)
    U_min = 0.1 * U0   # prime-I rates are not identified near U = 0: evaluated at 0.1 U0 there

    def deriv(Y, k, F):
        u, vp, pp, rp, phi = Y[_U], Y[_V], Y[_P], Y[_R], Y[_PHI]
        U = np.maximum(np.abs(u) / np.sqrt(np.maximum(1.0 - vp * vp, 0.1)), U_min)
        Z[0:4] = Y[0:4]
        Z[4] = delta[k]
        if fns:
            kk = (U0 * U0) / (U * U)
            for j, f in enumerate(fns):
                Z[5 + j] = f(vp, pp, rp, phi, kk, delta[k], s_n[k])
        g = U / L
        v = vp * U
        r = rp * g
        if surge_on:
            Z[nl] = u
            Z[nl + 1] = np.abs(u) * u
            Z[nl + 2] = v * r
            Z[nl + 3] = r * r
            Z[nl + 4] = v * v
            Z[nl + 5] = u * gu[k]
            Z[nl + 6] = c[k]
        D = np.matmul(coef, Z.T[:, :, None])[:, :, 0]                  # (B, 4)
        np.multiply(D[:, 0:3].T, g, out=F[0:3])
        F[_U] = D[:, 3]
        F[_PHI] = pp * g
        np.cos(Y[_PHI:_PSI + 1], out=cos2)
        cs, sn = cos2[1], np.sin(Y[_PSI])
        if roll_kinematics:
            F[_PSI] = r * cos2[0]
            vc = v * cos2[0]
        else:
            F[_PSI] = r
            vc = v
        F[_N] = u * cs - vc * sn + cn
        F[_E] = u * sn + vc * cs + ce
        return F

    # a ship going ahead with no astern thrust cannot gather sternway: u stays >= 0 (the surge
    # model, identified ahead, would extrapolate through zero after "stop engine")
    ahead = bool(np.all(Y[_U] >= 0.0) and np.all(inputs.n_abs_n_rpm2 >= 0.0))
    Ys = np.empty((K1, 8, B))
    Vs = np.empty((K1, 2, B))                     # ground velocity (vn, ve) at the nodes
    F0 = np.empty((8, B))
    F1 = np.empty((8, B))
    Yh = np.empty((8, B))
    ab2 = scheme == "ab2"
    Fp = np.empty((8, B))                         # the previous rate (ab2)
    with np.errstate(all="ignore"):
        deriv(Y, 0, F0)
        for k in range(K1):
            Ys[k] = Y
            Vs[k] = F0[_N:_E + 1]
            if k + 1 == K1:
                break
            h = float(t_nodes[k + 1] - t_nodes[k])
            if ab2 and k > 0:                       # Adams-Bashforth 2: (3 F_k - F_k-1) h / 2
                np.multiply(F0, 1.5 * h, out=F1)
                Fp *= 0.5 * h
                F1 -= Fp
            else:                                   # Heun (ab2's first step too)
                np.multiply(F0, h, out=Yh)
                Yh += Y
                deriv(Yh, k + 1, F1)
                F1 += F0
                F1 *= 0.5 * h
            Y += F1
            if ahead:
                np.maximum(Y[_U], 0.0, out=Y[_U])
            if ab2:
                F0, Fp = Fp, F0
            deriv(Y, k + 1, F0)
    res = Ys[:, [_N, _E, _PSI, _PHI]].transpose(1, 2, 0).reshape(4, T, Mp, K1)
    vel = Vs.transpose(1, 2, 0).reshape(2, T, Mp, K1)
    return EnsembleRun(t_nodes, res[0], res[1], res[2], res[3], vel[0], vel[1])


AB2_MAX_HLAMBDA = 0.5   # |h lambda| of the fastest linear mode for "ab2" (stable to 1 on the real axis)


def ab2_ok(ep: EnsembleParams, h_s: float) -> bool:
    """Two-step Adams-Bashforth is stable at step ``h_s`` for every member: the eigenvalues of
    each member's linear lateral system (v', p', r', phi at U0; rates times U0/L) times h
    within AB2_MAX_HLAMBDA. Heun's region is twice as large on the real axis."""
    th = ep.theta[:, :, 0:4]
    A = np.zeros((th.shape[0], 4, 4))
    A[:, 0:3, :] = th
    A[:, 3, 1] = 1.0
    if not np.all(np.isfinite(A)) or h_s <= 0:
        return False
    lam = np.linalg.eigvals(A) * (h_s * ep.u0_mps / ep.length_m)
    return bool(np.all(np.abs(lam) <= AB2_MAX_HLAMBDA))


# ---- spread -> corridor ---------------------------------------------------------------------

@dataclass(frozen=True)
class Spread:
    """Raw (uncalibrated) 1-sigma ensemble spread about the nominal member, per node, and the
    max-roll spread. Arrays (T, K+1) / (T,)."""

    t_s: np.ndarray
    along_std_m: np.ndarray
    cross_std_m: np.ndarray
    roll_port_std_deg: np.ndarray
    roll_stbd_std_deg: np.ndarray
    roll_diverged: np.ndarray        # bool (T,): members' max roll unbounded / non-finite
    nominal: EnsembleRun             # member 0 of each path (T, 1, K+1)
    current_std_mps: float = 0.0     # the current's uncertainty, 1 sigma per axis (``current_std``)
    # an order's extrapolation beyond the calibrated model (trials, advice): along, cross (T, K+1) m
    extra_along_m: np.ndarray | None = None
    extra_cross_m: np.ndarray | None = None


def _robust_std(dev: np.ndarray) -> np.ndarray:
    """1 sigma from the members' deviations (T, M, K) about the nominal: the 68.3 % quantile
    of |deviation| (a Gaussian's sigma), diverged members counting as infinitely far. Robust
    to the few wild draws of a young model; infinite only when more than a third diverge."""
    a = np.abs(dev)
    a[~np.isfinite(a)] = np.inf
    return np.quantile(a, 0.6827, axis=1, method="higher")


def spread(run: EnsembleRun, roll_bias_rad: float = 0.0, turn_rel: float = 0.0) -> Spread:
    """Members that diverge (an early model's wild draws) make the spread infinite: unbounded.
    ``turn_rel`` > 0 adds the model-structure term (``turn_error``) in quadrature."""
    with np.errstate(all="ignore"):
        return _spread(run, roll_bias_rad, turn_rel)


def turn_error(run: EnsembleRun) -> tuple[np.ndarray, np.ndarray]:
    """Along- and cross-track displacement (m per unit relative error, (T, K+1)) of each path's
    nominal member if its heading change were (1 + eps) times as large: the course at tau turned
    by eps (psi(tau) - psi0), the ground velocity with it, integrated. The error of a model whose
    turning is off by a fraction (structure the parameter covariance does not see: a linear
    model in a sustained hard turn) grows so: nothing on a straight course, fast in a turn."""
    t = run.t_s
    psi = run.psi_rad[:, 0, :]
    vn, ve = run.vn_mps[:, 0, :], run.ve_mps[:, 0, :]
    d = psi - psi[:, :1]
    gn, ge = -d * ve, d * vn
    dt = np.diff(t)[None, :]
    zn = np.concatenate([np.zeros_like(gn[:, :1]), np.cumsum(0.5 * dt * (gn[:, 1:] + gn[:, :-1]), axis=1)], axis=1)
    ze = np.concatenate([np.zeros_like(ge[:, :1]), np.cumsum(0.5 * dt * (ge[:, 1:] + ge[:, :-1]), axis=1)], axis=1)
    sp = np.hypot(vn, ve)
    tn = np.where(sp > 1e-6, vn / sp, np.cos(psi))
    te = np.where(sp > 1e-6, ve / sp, np.sin(psi))
    return zn * tn + ze * te, -zn * te + ze * tn


def order_error(run: EnsembleRun) -> tuple[np.ndarray, np.ndarray]:
    """|along|, |cross| (m, (T, K+1)) of each path's nominal member from the last path's (the
    held orders), in the axes of each path's course: a trial's response to its new order. The
    hindcasts calibrate the model on orders the ship was given; a new order is an
    extrapolation (a rudder angle it was not steered at, a speed it has not run at), so its
    response is taken as uncertain by a share of itself, nil for the held orders."""
    dn = run.north_m[:, 0, :] - run.north_m[-1:, 0, :]
    de = run.east_m[:, 0, :] - run.east_m[-1:, 0, :]
    vn, ve = run.vn_mps[:, 0, :], run.ve_mps[:, 0, :]
    sp = np.hypot(vn, ve)
    with np.errstate(all="ignore"):
        tn = np.where(sp > 1e-6, vn / sp, np.cos(run.psi_rad[:, 0, :]))
        te = np.where(sp > 1e-6, ve / sp, np.sin(run.psi_rad[:, 0, :]))
    return np.abs(dn * tn + de * te), np.abs(-dn * te + de * tn)


def _first_paths(x, n: int):
    """An EnsembleRun or Spread with only its first ``n`` paths (arrays along the path axis)."""
    out = {}
    for f in dataclasses.fields(x):
        v = getattr(x, f.name)
        if f.name != "t_s" and isinstance(v, np.ndarray) and v.ndim >= 1:
            v = v[:n]
        out[f.name] = v
    return type(x)(**out)


def _spread(run: EnsembleRun, roll_bias_rad: float, turn_rel: float = 0.0) -> Spread:
    n, e = run.north_m, run.east_m
    dn = n[:, 1:, :] - n[:, :1, :]
    de = e[:, 1:, :] - e[:, :1, :]
    vn, ve = run.vn_mps[:, :1, :], run.ve_mps[:, :1, :]
    sp = np.hypot(vn, ve)
    with np.errstate(all="ignore"):
        tn = np.where(sp > 1e-6, vn / sp, np.cos(run.psi_rad[:, :1, :]))
        te = np.where(sp > 1e-6, ve / sp, np.sin(run.psi_rad[:, :1, :]))
    along = dn * tn + de * te
    cross = -dn * te + de * tn
    a_std = _robust_std(along)
    c_std = _robust_std(cross)
    if turn_rel > 0:
        sa, sc = turn_error(run)
        a_std = np.hypot(a_std, turn_rel * sa)
        c_std = np.hypot(c_std, turn_rel * sc)
    phi = np.degrees(run.phi_rad - roll_bias_rad)
    wild = ~np.isfinite(phi).all(axis=2) | (np.abs(phi) > 90.0).any(axis=2)    # (T, Mp): capsized
    port = np.maximum(0.0, -phi.min(axis=2))
    stbd = np.maximum(0.0, phi.max(axis=2))
    port[wild] = np.inf
    stbd[wild] = np.inf
    rp = _robust_std((port[:, 1:] - port[:, :1])[..., None])[:, 0]
    rs = _robust_std((stbd[:, 1:] - stbd[:, :1])[..., None])[:, 0]
    div = wild[:, 0] | ~np.isfinite(rp) | ~np.isfinite(rs)
    nominal = EnsembleRun(run.t_s, n[:, :1], e[:, :1], run.psi_rad[:, :1], run.phi_rad[:, :1],
                          vn, ve)
    return Spread(run.t_s, a_std, c_std, rp, rs, div, nominal)


# ---- calibration ------------------------------------------------------------------------------

class Calibrator:
    """Inflation factors from hindcasts (module docstring): per offset bucket the recent
    hindcast points (squared along- and cross-track errors, raw model spreads and the current's
    spread), and the roll analogue. The factor f scales the model spread only (the current's
    displacement is sigma t exactly, ``half_width``), so it is solved for per point: the f
    that puts the point on the ellipse of the probability asked for."""

    def __init__(self, cfg: CorridorConfig, horizon_s: float) -> None:
        self.cfg = cfg
        self.nb = cfg.calib_buckets
        self.bucket_s = float(horizon_s) / self.nb
        # per bucket: rows (a^2, c^2, A^2, X^2, C^2, held) = errors and raw spreads along, across,
        # current; held = 1 for a held-order sample (``Corridor.held_departure``)
        self.pts: list[deque] = [deque(maxlen=cfg.calib_window) for _ in range(self.nb)]
        self.roll: deque = deque(maxlen=cfg.calib_window)
        self.n_scored = 0
        # factors per probability, kept until the next ``add`` (every prediction asks; only a
        # hindcast changes them)
        self._factors: dict[float, np.ndarray] = {}

    def add(self, t_off: np.ndarray, along_err_m: np.ndarray, cross_err_m: np.ndarray,
            along_std_m: np.ndarray, cross_std_m: np.ndarray, current_std_m: np.ndarray | float = 0.0,
            held: np.ndarray | bool = True) -> None:
        """One hindcast at its offsets: one point per bucket (its last offset there, the one
        nearest where ``factor_at`` puts the bucket's factor), so a bucket's window counts
        hindcasts, not their correlated nodes. A point the nominal member never reached (a
        diverged hindcast: non-finite error) counts as a miss at any factor. ``held``: per
        offset, whether the point is a sample of the held-order error (``factors``)."""
        t_off = np.asarray(t_off, float)
        with np.errstate(all="ignore"):   # a diverged hindcast: squares overflow to inf
            b = np.broadcast_arrays(along_err_m, cross_err_m, along_std_m, cross_std_m, current_std_m,
                                    np.asarray(held, float), t_off)
            sq = np.vstack([np.square(np.array(b[:5], float)), np.array(b[5:6], float)])
        last: dict[int, int] = {}
        for i, t in enumerate(t_off):
            if t > 0:
                last[min(self.nb - 1, int(t / self.bucket_s - 1e-9))] = i
        for b, i in last.items():
            self.pts[b].append(tuple(float(x) for x in sq[:, i]))
            self.n_scored += 1
        if last:
            self._factors.clear()

    def add_roll(self, d: float) -> None:
        if math.isfinite(d):
            self.roll.append(abs(d))

    @staticmethod
    def needed_factor2(pts: np.ndarray, chi2: float) -> np.ndarray:
        """Per point (rows a^2, c^2, A^2, X^2, C^2) the smallest g = f^2 with
        a^2 / (g A^2 + C^2) + c^2 / (g X^2 + C^2) <= chi2: 0 if the current's spread alone
        holds it, inf for a non-finite error (a miss whatever the factor); an unbounded raw
        spread holds its axis at any factor. The positive root of the quadratic in g."""
        a2, c2, A, X, C = (np.array(pts[:, j], float) for j in range(5))
        with np.errstate(all="ignore"):
            miss = ~(np.isfinite(a2) & np.isfinite(c2) & ~np.isnan(A) & ~np.isnan(X) & np.isfinite(C))
            for e, s in ((a2, A), (c2, X)):
                unb = np.isinf(s)
                e[unb], s[unb] = 0.0, 1.0
            A, X = np.maximum(A, 1e-6), np.maximum(X, 1e-6)
            al = chi2 * A * X
            be = chi2 * C * (A + X) - a2 * X - c2 * A
            ga = C * (chi2 * C - a2 - c2)
            disc = np.sqrt(np.maximum(be * be - 4.0 * al * ga, 0.0))
            g = np.where(be > 0, -2.0 * ga / (be + disc), (disc - be) / (2.0 * al))
            g = np.where(a2 + c2 <= chi2 * C, 0.0, np.maximum(g, 0.0))
        g[miss] = np.inf
        return g

    def factors(self, probability: float | None = None) -> np.ndarray:
        """Inflation per bucket for ``probability`` (default the configured one): the factor
        that puts that share of the recent held-order hindcast points inside the ellipse (all
        recent points while fewer than ``calib_min`` of them are held-order ones: no order
        was held long enough to say); a young bucket takes the larger of ``young_inflation``
        and the shorter bucket's factor."""
        c = self.cfg
        p = c.probability if probability is None else probability
        done = self._factors.get(p)
        if done is not None:
            return done.copy()
        chi2 = -2.0 * math.log(1.0 - p)
        out = np.empty(self.nb)
        prev = c.young_inflation
        big = (10.0 * c.inflation_max) ** 2         # a miss: beyond any allowed factor
        for b, q in enumerate(self.pts):
            if len(q) >= c.calib_min:
                pts = np.array(q)
                held = pts[:, 5] > 0.5
                if np.count_nonzero(held) >= c.calib_min:
                    pts = pts[held]
                g = np.minimum(self.needed_factor2(pts, chi2), big)
                f = math.sqrt(float(np.quantile(g, p)))
                f = min(max(f, c.inflation_min), c.inflation_max)
            else:
                f = max(prev, c.young_inflation)
            out[b] = f
            prev = f
        if len(self._factors) >= 8:
            self._factors.clear()
        self._factors[p] = out.copy()
        return out

    def factor_at(self, t_off: np.ndarray, probability: float | None = None) -> np.ndarray:
        f = self.factors(probability)
        centres = (np.arange(self.nb) + 1.0) * self.bucket_s
        return np.interp(t_off, centres, f)

    def roll_factor(self, probability: float | None = None) -> float:
        c = self.cfg
        p = c.probability if probability is None else probability
        if len(self.roll) < c.calib_min:
            return max(c.young_inflation, float(self.factors(p)[-1]))
        f = float(np.quantile(np.fromiter(self.roll, float), p)) / interval_z(p)
        return min(max(f, c.inflation_min), c.inflation_max)


# ---- the engine the pipeline calls ----------------------------------------------------------

@dataclass
class CorridorResult:
    """Calibrated corridor for one path, at its track offsets."""

    probability: float
    t_s: np.ndarray
    along_hw_m: np.ndarray
    cross_hw_m: np.ndarray
    along_std_raw_m: np.ndarray
    cross_std_raw_m: np.ndarray
    inflation: np.ndarray
    roll_port_deg: tuple[float, float]      # interval of the port max roll (nan, nan if unknown)
    roll_stbd_deg: tuple[float, float]
    roll_known: bool
    current_std_m: np.ndarray | float = 0.0   # the current's 1-sigma displacement at t_s (m)


@dataclass(frozen=True)
class HeldPath:
    """A publication's nominal held-order path (offsets from its position, m, at its ensemble
    nodes ``t_s``) and the current it was drawn with (m/s; 0 without a valid estimate)."""

    t_s: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray
    current_n_mps: float
    current_e_mps: float


@dataclass(frozen=True)
class _Pub:
    """What a hindcast needs of a past publication."""

    t_s: float
    state: object
    params: EnsembleParams
    current: object
    held: HeldPath | None = None


class Corridor:
    """Ensemble corridor + calibration (module docstring).

    ``observe(state)`` every state; ``attach(prediction, state, model, ident, current,
    rudder_rate)`` at publication: sets the prediction's corridor fields (and runs a hindcast
    every ``calib_every_s``)."""

    def __init__(self, cfg: CorridorConfig, pcfg) -> None:
        self.cfg = cfg
        self.pcfg = pcfg = pcfg.resolved()   # unset figures from its length_m, u0_mps
        self.calib = Calibrator(cfg, pcfg.horizon_s)
        self._ep_key = None
        self._ep = None
        self._hist: deque = deque()        # recent states (hindcast inputs and track)
        self._pubs: deque = deque()        # recent publications
        self._next_hind = -math.inf
        self._scheme_key: tuple | None = None
        self._current = None                # the latest current estimate (hindcasts)
        self._scheme_val = "heun"
        self.n_hindcasts = 0
        self.every_s = cfg.calib_every_H * pcfg.horizon_s   # hindcast cadence (scale-free)
        # per hindcast: the current estimate's change from its publication to now, mean square per axis
        self._cur_change: deque = deque(maxlen=cfg.calib_window)
        # per hindcast: the inputs its points were scored on for at least half a horizon
        # (max |steering|, min and max thrust n|n|): what the calibration has seen (``unseen_input``)
        self._seen_inputs: deque = deque(maxlen=cfg.calib_window)
        self._held_input: InputTrack | None = None   # of the last held-order ensemble run
        self.last_factor_floor = 0.0       # of the last held-order corridor (benches)
        self.last: CorridorResult | None = None   # of the last published prediction (benches)

    def observe(self, state) -> None:
        h = self._hist
        if h and state.t_s <= h[-1].t_s:
            h.clear()                       # time went back (a new log): start over
        h.append(state)
        keep = self.pcfg.horizon_s + 2 * self.every_s + 5.0
        while h and h[0].t_s < state.t_s - keep:
            h.popleft()

    # -- ensemble set-up shared with trial manoeuvres ------------------------------------------
    def nodes(self, model, horizon_s: float | None = None) -> np.ndarray:
        c = self.cfg
        L, U0 = float(model.length_m), float(model.u0_mps)
        h = min(c.max_step_s, c.step_LU * L / U0)
        H = float(self.pcfg.horizon_s if horizon_s is None else horizon_s)
        n = int(min(c.max_steps, max(10, math.ceil(H / h - 1e-9))))
        every = self.pcfg.track_every_s
        if every > 0 and abs(H / every - round(H / every)) < 1e-9:
            m = int(round(H / every))       # nodes on the published track spacing where possible
            n = m * max(1, int(math.ceil(n / m - 1e-9))) if n > m else m
        return np.linspace(0.0, H, n + 1)

    def params(self, ident, model) -> EnsembleParams | None:
        """Parameter draws for the model snapshot (cached per snapshot); ``ident`` (the
        Identifier, or None) gives the integrated regressions' overlap m."""
        key = (id(model), getattr(model, "t_s", None), getattr(model, "n_updates", None))
        if key == self._ep_key:
            return self._ep
        icfg = getattr(ident, "cfg", None)
        m = (int(getattr(icfg, "diff_steps", 1)), int(getattr(icfg, "surge_diff_steps", 1)))
        self._ep = draw_params(model, self.cfg, m)
        self._ep_key = key
        return self._ep

    def start(self, state, current, n_members: int) -> EnsembleStart:
        c = self.cfg
        Z = np.vstack([np.zeros(8), _stdnormal(c, 8)])[:n_members]   # member 0: the mean state
        u = state.u_mps if math.isfinite(state.u_mps) else (
            current.surge_mps if current is not None and math.isfinite(current.surge_mps) else
            (state.sog_mps if math.isfinite(state.sog_mps) else 0.0))
        v = state.v_mps if math.isfinite(state.v_mps) else (
            current.sway_mps if current is not None and math.isfinite(current.sway_mps) else 0.0)
        cur_ok = current is not None and current.valid
        cn = current.vn_mps if cur_ok else 0.0
        ce = current.ve_mps if cur_ok else 0.0

        def f(x):
            return x if math.isfinite(x) else 0.0
        return EnsembleStart(
            u=u + c.speed_std_mps * Z[:, 0], v=v + c.speed_std_mps * Z[:, 1],
            p=f(state.p_radps) + c.roll_rate_std_degps * DEG * Z[:, 2],
            r=f(state.r_radps) + c.yaw_rate_std_degps * DEG * Z[:, 3],
            phi=f(state.phi_rad) + c.roll_std_deg * DEG * Z[:, 4],
            psi=f(state.psi_rad) + c.heading_std_deg * DEG * Z[:, 5],
            cn=np.full(n_members, cn), ce=np.full(n_members, ce))

    def current_std(self, state, current) -> float:
        """1-sigma per axis of the current the path uses (the estimate, or none while it is
        not valid). For an estimate: how much the estimate moved over one horizon (RMS per
        axis over the recent hindcasts, which judge the model with the current known at the
        end: what they cannot see is that change; an error the estimate keeps is in their
        residuals), ``current_std_mps`` until ``calib_min`` of them. Without an estimate the
        larger of a tidal current's prior and the GPS-minus-log speed. Its displacement grows
        as sigma t exactly (the kinematics add the current), so it is added to the calibrated
        model spread, not drawn and scaled with it (``half_width``)."""
        c = self.cfg
        if current is not None and current.valid:
            ch = self._cur_change
            return math.sqrt(sum(ch) / len(ch)) if len(ch) >= c.calib_min else c.current_std_mps
        return max(c.current_unknown_std_mps, gps_minus_log_mps(state))

    def run(self, state, model, ident, current, schedules: list[OrderSchedule],
            rudder_rate_radps: float, spread_only: bool = False) -> tuple[Spread, EnsembleRun] | None:
        """The ensemble for ``schedules`` from ``state``; ``spread_only``: its members' paths are
        not published (the held-order corridor: the predictor draws the path), so the cheaper
        "ab2" scheme is used where stable. Otherwise (trials, advice: new orders) the held-order
        path runs in the same batch and each path's departure from it, the model's response
        to the new order, is taken as uncertain by ``order_rel`` of itself (``order_error``)."""
        ep = self.params(ident, model)
        if ep is None:
            return None
        extra = not spread_only and self.cfg.order_rel > 0
        scheds = list(schedules) + ([OrderSchedule.held()] if extra else [])
        t_nodes = self.nodes(model)
        inp = input_track(state, scheds, t_nodes, self.pcfg, rudder_rate_radps)
        if spread_only:
            self._held_input = inp
        run = integrate(ep, self.start(state, current, ep.n_members), inp, t_nodes,
                        self.pcfg.roll_kinematics, self._scheme(ep, t_nodes) if spread_only else "heun")
        sp = spread(run, roll_bias(model, self.pcfg), self.cfg.turn_rel)
        sp = dataclasses.replace(sp, current_std_mps=self.current_std(state, current))
        if extra:
            ea, ec = order_error(run)
            n = len(schedules)
            run = _first_paths(run, n)
            sp = dataclasses.replace(_first_paths(sp, n), nominal=_first_paths(sp.nominal, n),
                                     extra_along_m=self.cfg.order_rel * ea[:n],
                                     extra_cross_m=self.cfg.order_rel * ec[:n])
        return sp, run

    def unseen_input(self, inp: InputTrack | None, row: int = 0, diff_thrust: bool = False) -> bool:
        """Whether path ``row`` of ``inp`` steers harder, or runs the shaft outside the thrust,
        than any input the recent hindcasts were scored on for half a horizon (by
        ``calib_input_margin``): a turning circle after zig-zags, a new shaft order. Their
        factors measured the model on other inputs (the steady turn's and the RPM change's 1 H
        coverage 0.88 and 0.74 for one horizon after the new order, 0.95 and 0.97 with the
        ensemble's own spread)."""
        seen = self._seen_inputs
        if inp is None or len(seen) < self.cfg.calib_min:
            return False                    # young: its buckets are inflated already
        k = self.cfg.calib_input_margin
        d_max = max(s[0] for s in seen)
        eps = 0.05 if diff_thrust else 0.5 * DEG   # input resolution: steering at rest
        if float(np.max(np.abs(inp.delta_rad[row]))) > k * d_max + eps:
            return True
        lo = min(s[1] for s in seen)
        hi = max(s[2] for s in seen)
        nn = inp.n_abs_n_rpm2[row]
        if inp.thrust_known and math.isfinite(lo) and math.isfinite(hi) and np.all(np.isfinite(nn)):
            return bool(np.max(nn) > k * hi if hi > 0 else np.max(nn) > hi / k) or \
                bool(np.min(nn) < lo / k if lo > 0 else np.min(nn) < k * lo)
        return False

    def calibrate(self, sp: Spread, j: int, t_off: np.ndarray, nominal_roll: tuple[float, float],
                  start_roll_deg: float, probability: float | None = None,
                  factor_floor: float = 0.0) -> CorridorResult:
        """Path j of ``sp`` at offsets ``t_off``: half-widths and the roll intervals;
        ``factor_floor``: the least calibration factor (``unseen_input``)."""
        c = self.cfg
        p = c.probability if probability is None else probability
        a = np.interp(t_off, sp.t_s, sp.along_std_m[j])
        x = np.interp(t_off, sp.t_s, sp.cross_std_m[j])
        f = np.maximum(self.calib.factor_at(t_off, p), factor_floor)
        k = ellipse_k(p)
        cur = sp.current_std_mps * t_off
        if sp.extra_along_m is not None and sp.extra_cross_m is not None:
            # a new order's extrapolation: not calibrated on the track (it has not sailed it)
            cur_a = np.hypot(cur, np.interp(t_off, sp.t_s, sp.extra_along_m[j]))
            cur_x = np.hypot(cur, np.interp(t_off, sp.t_s, sp.extra_cross_m[j]))
        else:
            cur_a = cur_x = cur
        hw_roll = interval_z(p) * self.calib.roll_factor(p)
        known = not bool(sp.roll_diverged[j])
        ivs = []
        for nom, sd, floor in ((nominal_roll[0], sp.roll_port_std_deg[j], max(0.0, -start_roll_deg)),
                               (nominal_roll[1], sp.roll_stbd_std_deg[j], max(0.0, start_roll_deg))):
            hw = hw_roll * self.roll_sigma(float(sd), nom - floor)
            lo, hi = max(0.0, nom - hw), nom + hw   # the measured start roll is uncertain too
            if not (math.isfinite(hi) and hi <= c.roll_unknown_deg):
                known = False
            ivs.append((lo, hi))
        if not known:
            ivs = [(math.nan, math.nan), (math.nan, math.nan)]
        with np.errstate(over="ignore", invalid="ignore"):   # an unbounded spread stays +inf
            return CorridorResult(p, t_off, half_width(k, f, a, cur_a), half_width(k, f, x, cur_x), a, x, f,
                                  ivs[0], ivs[1], known, cur)

    def attach(self, pred, state, model, ident, current, rudder_rate_radps: float):
        """The prediction with corridor fields (only for the identified model: the baselines'
        uncertainty is not modelled, their corridor fields stay empty)."""
        if not self.cfg.enabled or pred.model in ("ctrv", "dr") \
                or not pred.model_usable:
            return pred
        res = self.run(state, model, ident, current, [OrderSchedule.held()], rudder_rate_radps, spread_only=True)
        if res is None:
            return pred
        sp, _ = res
        cur_ok = current is not None and current.valid
        held = HeldPath(sp.t_s, sp.nominal.north_m[0, 0], sp.nominal.east_m[0, 0],
                        current.vn_mps if cur_ok else 0.0, current.ve_mps if cur_ok else 0.0)
        self._pubs.append(_Pub(state.t_s, state, self._ep, current, held))
        self._current = current
        while self._pubs and self._pubs[0].t_s < state.t_s - self.pcfg.horizon_s - 2 * self.every_s:
            self._pubs.popleft()
        if state.t_s >= self._next_hind:
            self._next_hind = state.t_s + self.every_s
            self.hindcast(state.t_s)
        t_off = np.array([q[0] for q in pred.path])
        unseen = self.unseen_input(self._held_input, diff_thrust=state.steering == "diff_thrust")
        floor = 1.0 if unseen else 0.0   # the ensemble's own spread
        self.last_factor_floor = floor
        self.last = self.calibrate(sp, 0, t_off, (pred.max_roll_port_deg, pred.max_roll_stbd_deg), pred.roll_deg,
                                   factor_floor=floor)
        apply(pred, self.last)
        return pred

    # -- calibration -----------------------------------------------------------------------
    def hindcast(self, t_now: float) -> bool:
        """Re-run the ensemble of the publication about one horizon ago (or the oldest one
        kept) over the inputs the ship really had since, and score the track it really sailed
        (module docstring). True when scored."""
        H = self.pcfg.horizon_s
        pubs = [p for p in self._pubs if p.t_s >= t_now - H - 1e-6]
        hist = [s for s in self._hist if s.ok("north_m", "east_m")]
        if not pubs or len(hist) < 3:
            return False
        pub = pubs[0]
        span = t_now - pub.t_s
        if span < self.calib.bucket_s:
            return False
        hs = [s for s in hist if s.t_s >= pub.t_s - 1e-6]
        ts = np.array([s.t_s for s in hs])
        if len(ts) < 3 or ts[0] > pub.t_s + 0.5 or np.max(np.diff(ts)) > 2.0:
            return False                    # a hole in the track: nothing to score against
        st0 = pub.state
        nodes = self.nodes_for(pub.params, span)
        tq = pub.t_s + nodes

        def col(name, default=math.nan):
            vals = [getattr(s, name) for s in hs]
            return np.interp(tq, ts, np.array([v if math.isfinite(v) else default for v in vals]))
        d = col("diff_thrust" if st0.steering == "diff_thrust" else "delta_rad", 0.0)
        dsq = col("delta_sq_rad2")
        if not np.all(np.isfinite(dsq)):
            dsq = d * d
        nn = col("n_abs_n_rpm2", 0.0)
        inp = InputTrack(d[None], dsq[None], nn[None], st0.ok("n_abs_n_rpm2"))
        if span >= 0.9 * H:
            early = nodes <= span - 0.5 * H   # inputs whose response was scored for half a horizon
            nn_e = nn[early] if st0.ok("n_abs_n_rpm2") else np.array([math.nan])
            self._seen_inputs.append((float(np.max(np.abs(d[early]))), float(np.min(nn_e)), float(np.max(nn_e))))
        # the model is judged, not the current: the best estimate known now (hindsight)
        cur_now = self._current if self._current is not None else pub.current
        if cur_now is not None and cur_now.valid:
            # hindsight current: its residual error is the model's to explain (f); its change
            # since the publication is the forward corridor's current term (``current_std``)
            cur_std = np.zeros_like(nodes)
            was = pub.current
            if was is not None and was.valid and span >= 0.9 * H:   # its change over a whole horizon
                ch = 0.5 * ((was.vn_mps - cur_now.vn_mps) ** 2 + (was.ve_mps - cur_now.ve_mps) ** 2)
                if math.isfinite(ch):
                    self._cur_change.append(ch)
        else:
            cur_std = self.cfg.current_unknown_std_mps * nodes
        if cur_now is not None and not cur_now.valid and math.isfinite(cur_now.vn_mps) \
                and math.isfinite(cur_now.ve_mps):
            cur_now = dataclasses.replace(cur_now, valid=True)   # the raw estimate beats none
        run = integrate(pub.params, self.start(st0, cur_now, pub.params.n_members), inp, nodes,
                        self.pcfg.roll_kinematics, self._scheme(pub.params, nodes))
        sp = spread(run, 0.0, self.cfg.turn_rel)
        own = spread(run, 0.0)                   # the ensemble's own spread: the held-order gate's yardstick
        held = self.held_departure(pub, cur_now, nodes, sp.nominal) \
            <= self.cfg.calib_held_gate * np.hypot(own.along_std_m[0], own.cross_std_m[0])
        n_true = col("north_m") - st0.north_m
        e_true = col("east_m") - st0.east_m
        dn = n_true - sp.nominal.north_m[0, 0]
        de = e_true - sp.nominal.east_m[0, 0]
        vn, ve = sp.nominal.vn_mps[0, 0], sp.nominal.ve_mps[0, 0]
        spd = np.maximum(np.hypot(vn, ve), 1e-6)
        with np.errstate(all="ignore"):  # a diverged hindcast gives inf/nan: a miss (Calibrator.add)
            a = (dn * vn + de * ve) / spd
            c = (-dn * ve + de * vn) / spd
        self.calib.add(nodes, a, c, sp.along_std_m[0], sp.cross_std_m[0], cur_std, held)
        phi = np.degrees(col("phi_rad"))
        if np.all(np.isfinite(phi)) and not sp.roll_diverged[0] and span >= 0.9 * H:
            # max roll is judged on whole horizons only: a short window says little of it
            nphi = np.degrees(sp.nominal.phi_rad[0, 0])
            p0 = float(nphi[0])
            for true_max, nom_max, sd, start in (
                    (max(0.0, -phi.min()), max(0.0, -nphi.min()), sp.roll_port_std_deg[0], max(0.0, -p0)),
                    (max(0.0, phi.max()), max(0.0, nphi.max()), sp.roll_stbd_std_deg[0], max(0.0, p0))):
                self.calib.add_roll((true_max - nom_max) / self.roll_sigma(float(sd), nom_max - start))
        self.n_hindcasts += 1
        return True

    @staticmethod
    def held_departure(pub: _Pub, current, nodes: np.ndarray, nominal: EnsembleRun) -> np.ndarray:
        """|hindcast nominal path - the held-order path published then| (m, at ``nodes``), the
        current's change between the two taken out (its displacement (c_now - c_then) t): how
        far the orders the ship was given since ``pub`` took it from the held orders the
        corridor is drawn for. A point with a small departure is a sample of the held-order
        error (``Calibrator.factors``); the others also hold the model's response to the new
        orders, which a held-order corridor does not claim (trials take it as ``order_rel``).
        +inf (not a held-order sample) without a held path."""
        hp = pub.held
        if hp is None:
            return np.full_like(nodes, np.inf)
        ok = current is not None and current.valid
        cn = current.vn_mps if ok else 0.0
        ce = current.ve_mps if ok else 0.0
        with np.errstate(all="ignore"):
            dn = nominal.north_m[0, 0] - np.interp(nodes, hp.t_s, hp.north_m) - (cn - hp.current_n_mps) * nodes
            de = nominal.east_m[0, 0] - np.interp(nodes, hp.t_s, hp.east_m) - (ce - hp.current_e_mps) * nodes
            d = np.hypot(dn, de)
        return np.where(np.isfinite(d), d, np.inf)

    def _scheme(self, ep: EnsembleParams, t_nodes: np.ndarray) -> str:
        """"ab2" where every member's linear lateral modes are well inside its stability
        region at this step (cached per parameter set), else "heun"."""
        h = float(t_nodes[1] - t_nodes[0]) if len(t_nodes) > 1 else 0.0
        key = (id(ep), h)
        if key != self._scheme_key:
            self._scheme_key = key
            self._scheme_val = "ab2" if ab2_ok(ep, h) else "heun"
        return self._scheme_val

    def roll_sigma(self, ensemble_std_deg: float, heel_change_deg: float) -> float:
        """1-sigma max-roll uncertainty before calibration (CorridorConfig)."""
        c = self.cfg
        return math.sqrt(ensemble_std_deg ** 2 + c.roll_std_floor_deg ** 2
                         + (c.roll_model_rel * heel_change_deg) ** 2)

    def nodes_for(self, ep: EnsembleParams, span_s: float) -> np.ndarray:
        h = min(self.cfg.max_step_s, self.cfg.step_LU * ep.length_m / ep.u0_mps)
        n = int(min(self.cfg.max_steps, max(2, math.ceil(span_s / h - 1e-9))))
        return np.linspace(0.0, span_s, n + 1)


def gps_minus_log_mps(state) -> float:
    """|ground velocity (GPS) - water velocity (log surge and sway turned by the heading)|:
    the current the path ignores while there is no estimate yet (0 when not measured)."""
    if not state.ok("vn_mps", "ve_mps", "u_mps", "psi_rad"):
        return 0.0
    v = state.v_mps if math.isfinite(state.v_mps) else 0.0
    c, s = math.cos(state.psi_rad), math.sin(state.psi_rad)
    d = math.hypot(state.vn_mps - (state.u_mps * c - v * s), state.ve_mps - (state.u_mps * s + v * c))
    return d if math.isfinite(d) else 0.0


def roll_bias(model, pcfg) -> float:
    """The identified roll-sensor bias the published roll is corrected by (rad; 0 if none)."""
    pb = getattr(model, "bias_roll_rad", 0.0) if pcfg.correct_roll_bias else 0.0
    return pb if isinstance(pb, float) and math.isfinite(pb) else 0.0


def apply(pred, res: CorridorResult) -> None:
    """Put a corridor result on a Prediction (fields of companion.formats.predictions)."""
    pred.corridor_p = res.probability
    pred.along_hw_m = [float(x) for x in res.along_hw_m]
    pred.cross_hw_m = [float(x) for x in res.cross_hw_m]
    pred.corridor_inflation = float(res.inflation[-1])
    pred.max_roll_port_iv_deg = res.roll_port_deg
    pred.max_roll_stbd_iv_deg = res.roll_stbd_deg
    if not res.roll_known:
        withhold_roll(pred)                   # an unbounded roll guess is not published


def withhold_roll(pred) -> None:
    """The max roll and its intervals not published (nan); the path stays."""
    pred.max_roll_port_deg = pred.max_roll_stbd_deg = math.nan
    pred.max_roll_port_iv_deg = pred.max_roll_stbd_iv_deg = (math.nan, math.nan)
