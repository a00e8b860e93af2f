"""Online identification of the steering and surge models (thesis ch. IV.B, tables 4.3/4.4).

``Identifier(cfg).update(state)`` at the estimator rate; ``.snapshot()`` -> ``IdentifiedModel``
(implements ``companion.core.state.PredictionModel``).

Lateral models (docs/design.md sec. 4), prime-I non-dimensional states ``x' = (v/U, pL/U, rL/U, phi)``:

- ``yaw``: r (Nomoto 1st order), ``sway_yaw``: v, r, ``sway_roll_yaw``: v, p, r with phi as a
  regressor (roll-angle integration is known a priori and not estimated).
- Each output is its own MISO ELS estimator with its own P (thesis III.B.6), regressor
  ``[states', delta_R, terms', 1, eps[k-1..k-nc]]`` at k-1; the bias term ``1`` per output is
  switchable.

Speed-dependent sample interval: this module uses the **delta-operator regression** the thesis
recommended but did not build (sec. IV.B.3, docs/design.md sec. 3) rather than the eq. 4.13
rescaling: the regression output is ``(x'[k] - x'[k-1]) / tau_k`` with ``tau_k = h_k U / L``
(U the mean speed over the step), so the estimated ``A', B', e0'`` are prime-I rates that do
not depend on speed or on the sample interval (irregular intervals are handled too). The
thesis' discrete parameters at the service speed follow as ``F = I + tau0 A'``, ``G = tau0 B'``,
``e0 = tau0 e0'`` with ``tau0 = h U0 / L``; at another speed this is exactly eq. 4.13
(``F(U) = I + (U/U0)(F - I)``). Those F/G/e0 are what ``params_row`` reports.

Integrated regression (``diff_window_s``, default 4 s): the one-step delta form differentiates
the measured rates, and sensor noise on x'[k-1] then sits in both the output and the regressor
(an errors-in-variables bias of order sigma^2 / (tau var x'), ~65 % on the yaw damping with a
0.5 deg/min gyro, tests/test_identify_linear.py). Summing the same one-step equations over m
steps, ``x'[k] - x'[k-m] = sum_j tau_j theta . phi_j``, keeps the parameters (it is exact for
the same model) but weights a state's noise by 1/(m tau) in the output and 1/m in the regressor,
so the bias shrinks about m-fold. Bench: with sensor noise (no pre-filter) the 120 s median goes
from 0.24 L to 0.05 L; with perfect sensors it costs 0.029 -> 0.031 L.

Surge (table 4.4, dimensional): ``constant`` (u[k+1] = u[k]) or ``nonlinear`` (eq. 2.6)
``u[k+1] = f1 u + f2 |u|u + f3 v r + f4 r^2 + g1 delta^2 + g2 |n|n + e0_u``, estimated in the same
delta form on internally scaled regressors (so P0 = 5000 I suits every column), with
directional forgetting and ELS available (thesis ch. VI recommendation).

Nonlinear steering terms (thesis ch. VI backlog, docs/design.md sec. 9: "nonlinear
(linear-in-parameters) steering terms for high-bandwidth maneuvers"): ``lateral_terms`` appends
products of the prime-I states to every lateral regressor, e.g. the cubic hull terms of the
Abkowitz / Son-Nomoto form (``vvv``, ``rrr``, ``vvr``, ``vrr``, ...) or second-order modulus
terms (``|v|v``, ``|r|r``, ...); ``phi_U2`` is the roll restoring moment's speed dependence
(rho g nabla GM is dimensional, so its prime-I coefficient scales as (U0/U)^2). They stay linear
in the parameters, so the same MISO ELS estimates them, and the prediction integrates the same
regressor. A linear model with 20 s forgetting re-linearises about each turn and over-predicts
turn and heel after every helm reversal at 20 deg; with the terms one model holds over the
whole envelope. Eigenvalues, A, B, biases and Nomoto K, T are those of the linear part (the
linearisation about straight running).

Surge (eq. 2.6) may take ``surge_terms`` too: ``vv`` (v^2, the hull's X_vv, missing from 2.6)
and ``un`` (u |n|: thrust falls with the advance ratio, K_T = a - b J).

Usability (``IdentifiedModel.usable``, what the predictor trusts) is a latch with hysteresis
on a *simulation skill* check, not on the eigenvalues: a forgetting estimator on a nonlinear
ship never stops moving its eigenvalues (the ``converged`` flag, eigenvalues steady over
``converge_window_s``, is kept and reported, but it flickers there), and one-step residuals are
dominated by sensor noise on differenced rates. Every ``usable_check_s`` the current model is
run open loop over the last ``usable_window_s`` of recorded inputs (rudder, speed, and for
surge the recorded v, r, n) from the recorded start state, the way the predictor uses it
(eq. 4.18-4.19), and each output's RMS error is divided by that of persistence (the start state
held, which is what CTRV does for the rates); the skill aggregates the path outputs v, r, u in
prime-I units (``skill["all"]``; roll is reported, not judged: wave-driven roll is beyond a
steering model), and a window that moved less than ``usable_min_change`` is not judged.
Skill below ``usable_set_skill`` on two consecutive checks sets the latch; above
``usable_clear_skill`` (worse than persistence, where the CTRV fall-back is the better
predictor) on two consecutive checks, a divergence reset, or non-finite parameters clear it.
Sensor noise adds to both errors alike and does not accumulate, so the check holds with noisy
data. A model
with a fast unstable mode about the present state (real part above ``usable_max_growth_1ps``)
is not usable while it lasts.

Twin rudders/shafts: ``ShipState.delta_rad``, ``delta_sq_rad2`` and ``n_abs_n_rpm2`` are already
the superposed inputs (eq. 2.1, 2.2), so nothing else is needed here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, field, fields
from typing import ClassVar

import numpy as np

from companion.core.state import ShipState
from companion.ident.els import ElsConfig, MisoEstimator

MODELS = {
    # kind: (outputs, model states), in the order v, p, r, phi
    "yaw": (("r",), ("r",)),
    "sway_yaw": (("v", "r"), ("v", "r")),
    "sway_roll_yaw": (("v", "p", "r"), ("v", "p", "r", "phi")),
}
SURGE_TERMS = ("f1", "f2", "f3", "f4", "g1", "g2", "e0")     # eq. 2.6, e0 last

# Nonlinear lateral regressors on prime-I states (v, p, r, phi) = (v/U, pL/U, rL/U, phi) at
# speed U (U0 the service speed). Scalar functions: the predictor's fast path calls them too.
LATERAL_TERMS = {
    "vvv": lambda v, p, r, f, k: v * v * v,
    "rrr": lambda v, p, r, f, k: r * r * r,
    "vvr": lambda v, p, r, f, k: v * v * r,
    "vrr": lambda v, p, r, f, k: v * r * r,
    "vvphi": lambda v, p, r, f, k: v * v * f,
    "vphiphi": lambda v, p, r, f, k: v * f * f,
    "rrphi": lambda v, p, r, f, k: r * r * f,
    "rphiphi": lambda v, p, r, f, k: r * f * f,
    "|v|v": lambda v, p, r, f, k: abs(v) * v,
    "|r|r": lambda v, p, r, f, k: abs(r) * r,
    "|v|r": lambda v, p, r, f, k: abs(v) * r,
    "|r|v": lambda v, p, r, f, k: abs(r) * v,
    "|phi|phi": lambda v, p, r, f, k: abs(f) * f,
    # k = (U0/U)^2: roll restoring W' GM' phi with W' proportional to 1/U^2 (docs/containership.md 1.5)
    "phi_U2": lambda v, p, r, f, k: f * (k - 1.0),
}
# the states each term is made of: a term is used only by models that have them all
_V, _R, _F = frozenset("v"), frozenset("r"), frozenset(("phi",))
TERM_STATES = {"vvv": _V, "rrr": _R, "vvr": _V | _R, "vrr": _V | _R, "vvphi": _V | _F,
               "vphiphi": _V | _F, "rrphi": _R | _F, "rphiphi": _R | _F, "|v|v": _V, "|r|r": _R,
               "|v|r": _V | _R, "|r|v": _V | _R, "|phi|phi": _F, "phi_U2": _F}
assert set(TERM_STATES) == set(LATERAL_TERMS)

# Extra surge regressors (scaled like surge_regressor): v^2 (X_vv) and u |n| (K_T = a - b J)
SURGE_EXTRA = ("vv", "un")


@dataclass
class IdentConfig:
    """Identification settings. Estimator defaults: thesis tables 5.1-5.3 (vpr ELS, nc 5,
    lambda 0.99, directional forgetting, auto reset at cond > 0.5e6 with P + 10 I, P0 = 5000 I).
    Model defaults go beyond the thesis, each measured over the whole bench/accuracy.py suite
    (module docstring): nonlinear surge (eq. 2.6) with v^2 and u|n|, the nonlinear steering
    terms, the regression integrated over 4 s (5 s surge). The thesis' own linear one-step
    model is ``lateral_terms=(), surge_terms=(), diff_window_s=0, surge_diff_window_s=0``
    (and ``surge="constant"`` for its first verification cases)."""

    model: str = "sway_roll_yaw"     # yaw | sway_yaw | sway_roll_yaw
    surge: str = "nonlinear"         # constant | nonlinear (table 4.4 case 1 / 2)
    length_m: float = 175.0          # prime-I length L (the lead may copy ship.length_m here)
    u0_mps: float = 7.0              # service speed U0 (eq. 4.13; reporting of F, G at U0)
    h_s: float = 0.2                 # estimator / model step
    lam: float = 0.99
    nc: int = 5
    p0: float = 5000.0
    forgetting: str = "directional"  # exponential | directional (no inverse) | directional_thesis
    conditional: bool = False        # conditional updating, eq. 5.1
    reset_cond: float = 0.5e6
    reset_add: float = 10.0
    check_every: int = 10
    bias_v: bool = True
    bias_p: bool = True
    bias_r: bool = True
    surge_lam: float = 0.995
    surge_nc: int = 0
    surge_forgetting: str = "directional"
    surge_conditional: bool = False
    n_ref_rpm: float = 70.0          # scale of the |n|n regressor (numerics only)
    min_speed_mps: float = 0.5       # prime-I undefined near U = 0: skip
    max_gap_factor: float = 3.0      # a step longer than this x h_s restarts the regression chain
    converge_window_s: float = 20.0  # eigenvalues steady over this window ...
    converge_tol: float = 0.05       # ... to this relative change -> converged
    min_converge_s: float = 10.0
    input_hold: str = "mean"         # zoh: delta[k-1]; mean: (delta[k-1] + delta[k]) / 2 (servo moves in a step)
    roll_row: str = "trapezoid"      # a-priori phi row in the augmented F: euler [0 tau 0 1] | trapezoid
    # nonlinear steering terms (LATERAL_TERMS), thesis ch. VI; () = the thesis' linear model
    lateral_terms: tuple[str, ...] = ("|v|v", "|r|r", "|v|r", "|r|v", "phi_U2")
    surge_terms: tuple[str, ...] = ("vv", "un")   # extra surge terms (SURGE_EXTRA); () = eq. 2.6
    diff_window_s: float = 4.0       # lateral regression integrated over this window (0 = one-step delta form)
    surge_diff_window_s: float = 5.0  # surge regression likewise
    usable_window_s: float = 30.0    # simulation-skill window (usability)
    usable_check_s: float = 10.0     # ... run every this many seconds
    usable_set_skill: float = 0.5    # model / persistence RMS error below this (twice) sets usable
    usable_clear_skill: float = 1.0  # ... above this (twice: worse than persistence) clears it
    usable_min_change: float = 0.01  # prime-I RMS change (all outputs) a window needs to be judged
    usable_max_growth_1ps: float = 0.01   # a mode growing faster than this is not usable

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"identify.model must be one of {sorted(MODELS)}, got {self.model!r}")
        self.lateral_terms = tuple(self.lateral_terms)
        self.surge_terms = tuple(self.surge_terms)
        bad = [t for t in self.lateral_terms if t not in LATERAL_TERMS]
        if bad:
            raise ValueError(f"identify.lateral_terms: unknown {bad}; known: {sorted(LATERAL_TERMS)}")
        bad = [t for t in self.surge_terms if t not in SURGE_EXTRA]
        if bad:
            raise ValueError(f"identify.surge_terms: unknown {bad}; known: {list(SURGE_EXTRA)}")
        if self.surge not in ("constant", "nonlinear"):
            raise ValueError("identify.surge must be 'constant' or 'nonlinear'")
        if self.length_m <= 0 or self.u0_mps <= 0 or self.h_s <= 0:
            raise ValueError("identify.length_m, u0_mps and h_s must be positive")
        if not (self.diff_window_s >= 0 and self.surge_diff_window_s >= 0):
            raise ValueError("identify.diff_window_s and surge_diff_window_s must be >= 0")

    @property
    def diff_steps(self) -> int:
        """Steps m of the integrated lateral regression (1 = the one-step delta form)."""
        return max(1, int(round(self.diff_window_s / self.h_s)))

    @property
    def surge_diff_steps(self) -> int:
        return max(1, int(round(self.surge_diff_window_s / self.h_s)))

    def lateral_els(self) -> ElsConfig:
        return ElsConfig(lam=self.lam, nc=self.nc, p0=self.p0, forgetting=self.forgetting,
                         conditional=self.conditional, reset_cond=self.reset_cond,
                         reset_add=self.reset_add, check_every=self.check_every)

    def surge_els(self) -> ElsConfig:
        return ElsConfig(lam=self.surge_lam, nc=self.surge_nc, p0=self.p0,
                         forgetting=self.surge_forgetting, conditional=self.surge_conditional,
                         reset_cond=self.reset_cond, reset_add=self.reset_add,
                         check_every=self.check_every)


# ---- plain math on numpy arrays ------------------------------------------------------------

def prime_scale(states: tuple[str, ...], U_mps: float, L_m: float) -> np.ndarray:
    """Diagonal of S with x' = S x (prime-I, docs/design.md sec. 3) for the named states."""
    s = {"v": 1.0 / U_mps, "p": L_m / U_mps, "r": L_m / U_mps, "phi": 1.0}
    return np.array([s[n] for n in states])


def augmented_F(A_p: np.ndarray, outputs, states, tau: float, roll_row: str = "euler") -> np.ndarray:
    """Square discrete F over the model states (eq. 4.10): estimated rows I + tau A', plus the
    a-priori roll-integration row: ``euler`` [0 tau 0 1] (docs/design.md sec. 4) or ``trapezoid``
    phi[k+1] = phi[k] + tau (p'[k] + p'[k+1]) / 2 (second order, closer to the ZOH truth)."""
    n = len(states)
    F = np.eye(n)
    for i, o in enumerate(outputs):
        F[states.index(o), :] += tau * A_p[i]
    if "phi" in states:
        ip, iphi = states.index("p"), states.index("phi")
        if roll_row == "trapezoid":
            F[iphi, :] += 0.5 * tau * F[ip, :]
            F[iphi, ip] += 0.5 * tau
        else:
            F[iphi, ip] += tau
    return F


def continuous_from_discrete(F: np.ndarray, G: np.ndarray, E: np.ndarray, tau: float, eig=None):
    """A, B, E of the ZOH-equivalent continuous model (eq. 4.10): A = log(F) / tau and, since
    G = tau phi1(A tau) B with phi1(x) = (e^x - 1)/x, B = phi1(A tau)^-1 G / tau (E likewise).

    Computed on the eigen-decomposition F = V diag(mu) V^-1 (``eig`` = (mu, V) if already
    known): log F = V diag(log mu) V^-1, phi1(A tau)^-1 = V diag(log mu / (mu - 1)) V^-1. That is
    the same matrix logarithm as scipy's logm of [[F G E], [0 1 0], [0 0 1]] for a diagonalisable
    F, at a fraction of the cost (a 4x4 eig instead of a 6x6 Schur-Pade logm, ~100x faster: the
    snapshot runs at 1 Hz and 6 simulated hours must run fast). Falls back to logm when V is
    ill-conditioned (nearly defective F), and to Euler when the logarithm is not real."""
    n = F.shape[0]
    try:
        mu, V = eig if eig is not None else np.linalg.eig(F)
        if not (np.all(np.isfinite(mu)) and np.all(np.abs(mu) > 1e-12)) or np.linalg.cond(V) > 1e8:
            raise np.linalg.LinAlgError("ill-conditioned eigenvectors")
        mu = mu.astype(complex)
        if np.any((np.abs(mu.imag) < 1e-12) & (mu.real < 0)):
            raise ValueError("negative real eigenvalue: no real logarithm")
        lmu = np.log(mu)
        d = mu - 1.0
        small = np.abs(d) < 1e-6
        g = np.where(small, 1.0 - d / 2.0 + d * d / 3.0, lmu / np.where(small, 1.0, d))
        Vi = np.linalg.inv(V)
        A = (V * lmu) @ Vi
        W = (V * g) @ Vi
        BE = W @ np.column_stack([G, E])
        sc = max(1.0, float(np.abs(A).max()))
        if np.abs(A.imag).max() > 1e-8 * sc or np.abs(BE.imag).max() > 1e-8 * max(1.0, float(np.abs(BE).max())):
            raise ValueError("complex logarithm")
        return A.real / tau, BE[:, 0].real / tau, BE[:, 1].real / tau
    except (ValueError, np.linalg.LinAlgError):
        pass
    from scipy.linalg import logm
    M = np.eye(n + 2)
    M[:n, :n] = F
    M[:n, n] = G
    M[:n, n + 1] = E
    try:
        Lm = logm(M)
        if not np.all(np.isfinite(Lm)) or np.abs(np.imag(Lm)).max() > 1e-6 * max(1.0, np.abs(Lm).max()):
            raise ValueError("complex logarithm")
        Lm = np.real(Lm) / tau
        return Lm[:n, :n], Lm[:n, n], Lm[:n, n + 1]
    except (ValueError, np.linalg.LinAlgError):
        return (F - np.eye(n)) / tau, G / tau, E / tau


def discrete_eigenvalues(F: np.ndarray, tau: float, U_mps: float, L_m: float, mu=None) -> np.ndarray:
    """Continuous dimensional eigenvalues log(mu)/tau * U/L of discrete F (eq. 4.10), sorted
    (``mu``: the eigenvalues of F if already known)."""
    mu = (np.linalg.eigvals(F) if mu is None else np.asarray(mu)).astype(complex)
    mu[mu == 0] = 1e-300
    return np.sort_complex(np.log(mu) / tau * (U_mps / L_m))


def nomoto_KT(A: np.ndarray, B: np.ndarray, r_index: int) -> tuple[float, float]:
    """Nomoto gain K (1/s) and equivalent time constant T (s) of r/delta for continuous A, B:
    K = G(0) = -c A^-1 B, T = T1 + T2 - T3 = -G'(0)/G(0) = -(c A^-2 B)/(c A^-1 B)."""
    try:
        x1 = np.linalg.solve(A, B)
        x2 = np.linalg.solve(A, x1)
    except np.linalg.LinAlgError:
        return math.nan, math.nan
    g0 = -x1[r_index]
    if not math.isfinite(g0) or g0 == 0:
        return math.nan, math.nan
    return float(g0), float(-x2[r_index] / x1[r_index])


def sensor_biases(B_p: np.ndarray, A_phi_p: np.ndarray | None, e0_p: np.ndarray,
                  rows: np.ndarray) -> tuple[float, float]:
    """Rudder and roll sensor biases from the bias terms (sec. V.E.2): measured = true + bias
    gives e0 = -(B delta_bias + A_phi phi_bias) per row; least squares over the rows that carry
    a bias term. Returns (delta_bias_rad, phi_bias_rad); nan where not identifiable."""
    if rows.sum() == 0:
        return math.nan, math.nan
    if A_phi_p is None:
        M = -B_p[rows].reshape(-1, 1)
    else:
        M = -np.column_stack([B_p[rows], A_phi_p[rows]])
    if M.shape[0] < M.shape[1]:
        return math.nan, math.nan
    sol = np.linalg.lstsq(M, e0_p[rows], rcond=None)[0]
    if not np.all(np.isfinite(sol)):
        return math.nan, math.nan
    return float(sol[0]), (float(sol[1]) if len(sol) > 1 else math.nan)


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float if not np.iscomplexobj(a) else complex)
    a.setflags(write=False)
    return a


# ---- the snapshot --------------------------------------------------------------------------

@dataclass(frozen=True)
class IdentifiedModel:
    """An immutable identified model (PredictionModel for companion.predict.predictor).

    ``A_p`` (n_out x n_states), ``B_p``, ``e0_p``: prime-I continuous-rate parameters (delta form);
    ``C``/``eps``: ELS noise coefficients and latest posterior residuals per output;
    ``A``/``B``: dimensional continuous matrices (matrix log, eq. 4.10) in state order ``states``;
    ``eig``: their eigenvalues (1/s); biases in rad (measured = true + bias);
    ``terms``/``N_p``: nonlinear steering terms and their prime-I rate coefficients
    (n_out x n_terms); ``surge_terms``: extra surge regressors; ``skill``: per-output open-loop
    simulation error relative to persistence over the last usability window (skill).
    """

    kind: str
    outputs: tuple[str, ...]
    states: tuple[str, ...]
    h_s: float
    length_m: float
    u0_mps: float
    t_s: float
    A_p: np.ndarray
    B_p: np.ndarray
    e0_p: np.ndarray
    C: np.ndarray
    eps: np.ndarray
    surge_kind: str
    surge_a: np.ndarray
    surge_C: np.ndarray
    surge_eps: np.ndarray
    n_ref_rpm: float
    A: np.ndarray
    B: np.ndarray
    eig: np.ndarray
    bias_rudder_rad: float
    bias_roll_rad: float
    K_nomoto_1ps: float
    T_nomoto_s: float
    traces: dict
    conds: dict
    converged: bool
    usable: bool
    status: str
    n_updates: int
    terms: tuple = ()
    N_p: np.ndarray = field(default_factory=lambda: _ro(np.zeros((0, 0))))
    surge_terms: tuple = ()
    skill: dict = field(default_factory=dict)

    # -- PredictionModel -------------------------------------------------------------------
    prime_I: ClassVar[bool] = True   # lateral_step takes the next step's speed (U1_mps)

    def __post_init__(self) -> None:
        # plain floats for the scalar surge step (called every prediction step)
        object.__setattr__(self, "_sa", tuple(float(a) for a in self.surge_a))

    def lateral_step(self, v: float, p: float, r: float, phi: float, delta_R_rad: float,
                     U_mps: float, first: bool, U1_mps: float | None = None) -> tuple[float, float, float]:
        """[v p r][k+1] (eq. 4.15-4.19): x' += tau (A' x' + B' delta + e0' + N' t(x')
        [+ C eps if first]), tau = h U / L. The new prime state is converted back to dimensional
        units at ``U1_mps`` (the speed at k+1, if known) rather than at U: v' = v/U is what the
        regression estimated, so with the speed falling in a turn converting at the old speed
        would inflate v and r by U[k]/U[k+1] every step."""
        U = max(U_mps, 1e-3)
        L = self.length_m
        tau = self.h_s * U / L
        vals = {"v": v / U, "p": p * L / U, "r": r * L / U, "phi": phi}
        x = np.array([vals[s] for s in self.states])
        rate = self.A_p @ x + self.B_p * delta_R_rad + self.e0_p
        if self.terms:
            k = (self.u0_mps / U) ** 2
            a = (vals["v"], vals.get("p", 0.0), vals["r"], vals.get("phi", 0.0), k)
            rate = rate + self.N_p @ np.array([LATERAL_TERMS[t](*a) for t in self.terms])
        if first and self.C.size:
            rate = rate + np.sum(self.C * self.eps, axis=1)
        out = {"v": v, "p": 0.0 if "p" not in self.outputs else p, "r": r}
        Ub = U1_mps if (U1_mps is not None and U1_mps > 1e-3) else U
        back = {"v": Ub, "p": Ub / L, "r": Ub / L}
        for i, o in enumerate(self.outputs):
            out[o] = (vals[o] + tau * float(rate[i])) * back[o]
        return out["v"], out["p"], out["r"]

    def surge_step(self, u: float, v: float, r: float, delta_sq_rad2: float,
                   n_abs_n_rpm2: float, first: bool) -> float:
        """u[k+1] (eq. 2.6); the constant-surge model returns u."""
        if self.surge_kind == "constant":
            return u
        acc = surge_acc(self._sa, u, v, r, delta_sq_rad2, n_abs_n_rpm2, self.u0_mps, self.length_m,
                        self.n_ref_rpm, self.surge_terms)
        if first and self.surge_C.size:
            acc += float(self.surge_C @ self.surge_eps)
        return u + self.h_s * acc * self.u0_mps ** 2 / self.length_m

    # -- reporting -------------------------------------------------------------------------
    def discrete_params(self) -> dict[str, float]:
        """Thesis-form discrete parameters at U0 (table 4.3/4.4): F = I + tau0 A', G, e0."""
        tau0 = self.h_s * self.u0_mps / self.length_m
        out: dict[str, float] = {}
        for i, o in enumerate(self.outputs):
            for j, s in enumerate(self.states):
                out[f"f_{o}_{s}"] = float((1.0 if o == s else 0.0) + tau0 * self.A_p[i, j])
            out[f"g_{o}"] = float(tau0 * self.B_p[i])
            out[f"e0_{o}"] = float(tau0 * self.e0_p[i])
            for j, t in enumerate(self.terms):
                out[f"n_{o}_{t}"] = float(tau0 * self.N_p[i, j])
            for k in range(self.C.shape[1]):
                out[f"c_{o}_{k + 1}"] = float(self.C[i, k])
        if self.surge_kind == "nonlinear":
            L, U0, h, nr = self.length_m, self.u0_mps, self.h_s, self.n_ref_rpm
            a = self.surge_a
            k = h * U0 * U0 / L                     # du per step per unit scaled acceleration
            scale = (1.0 / U0, 1.0 / U0 ** 2, L / U0 ** 2, L * L / U0 ** 2, 1.0, 1.0 / nr ** 2) \
                + tuple(_SURGE_EXTRA_SCALE[t](U0, nr) for t in self.surge_terms) + (1.0,)
            names = SURGE_TERMS[:-1] + self.surge_terms + SURGE_TERMS[-1:]
            for name, ai, si in zip(names, a, scale):
                out[f"surge_{name}"] = float(k * ai * si + (1.0 if name == "f1" else 0.0))
            for kk in range(self.surge_C.shape[0]):
                out[f"surge_c_{kk + 1}"] = float(self.surge_C[kk])
        return out

    def params_row(self) -> dict[str, float]:
        """One CSV row: every parameter, eigenvalue (re, im), bias, trace, cond (named columns)."""
        row: dict[str, float] = {"t_s": float(self.t_s), "n_updates": float(self.n_updates),
                                 "converged": float(self.converged), "usable": float(self.usable)}
        row.update(self.discrete_params())
        for i, lam in enumerate(self.eig):
            row[f"eig{i + 1}_re"] = float(lam.real)
            row[f"eig{i + 1}_im"] = float(lam.imag)
        row["bias_rudder_deg"] = math.degrees(self.bias_rudder_rad)
        row["bias_roll_deg"] = math.degrees(self.bias_roll_rad)
        row["K_nomoto_1ps"] = self.K_nomoto_1ps
        row["T_nomoto_s"] = self.T_nomoto_s
        for k, v in self.traces.items():
            row[f"trace_{k}"] = float(v)
        for k, v in self.conds.items():
            row[f"cond_{k}"] = float(v)
        # fixed columns (the params CSV takes its header from the first row)
        for k in list(self.outputs) + (["u"] if self.surge_kind == "nonlinear" else []) + ["all"]:
            row[f"skill_{k}"] = float(self.skill.get(k, math.nan))
        return row


def surge_regressor(u, v, r, dsq, nn, U0, L, n_ref, extra=()):
    """Scaled eq. 2.6 regressor [u, |u|u, v r, r^2, delta^2, |n|n, extra..., 1] (numerics: ~O(1)
    each). ``extra``: ``vv`` = v^2 / U0^2, ``un`` = u |n| / (U0 n_ref) with |n| = sqrt|n|n|
    (one shaft's equivalent; twin shafts scale the coefficient only)."""
    base = [u / U0, abs(u) * u / U0 ** 2, v * r * L / U0 ** 2, r * r * L * L / U0 ** 2,
            dsq, nn / n_ref ** 2]
    for t in extra:
        if t == "vv":
            base.append(v * v / U0 ** 2)
        else:  # "un"
            base.append(u * math.copysign(math.sqrt(abs(nn)), nn) / (U0 * n_ref))
    base.append(1.0)
    return np.array(base)


def surge_acc(a, u, v, r, dsq, nn, U0, L, n_ref, extra=()) -> float:
    """``a . surge_regressor(...)`` in scalar float math (the prediction's inner loop)."""
    acc = (a[0] * u / U0 + a[1] * abs(u) * u / (U0 * U0) + a[2] * v * r * L / (U0 * U0)
           + a[3] * r * r * L * L / (U0 * U0) + a[4] * dsq + a[5] * nn / (n_ref * n_ref))
    i = 6
    for t in extra:
        if t == "vv":
            acc += a[i] * v * v / (U0 * U0)
        else:
            acc += a[i] * u * math.copysign(math.sqrt(abs(nn)), nn) / (U0 * n_ref)
        i += 1
    return acc + a[i]


# per unit of the scaled extra regressor, the dimensional regressor's scale (discrete_params)
_SURGE_EXTRA_SCALE = {"vv": lambda U0, nr: 1.0 / U0 ** 2, "un": lambda U0, nr: 1.0 / (U0 * nr)}


# ---- the identifier ------------------------------------------------------------------------

class _Window:
    """Running sums of the integrated regression over the last ``m`` steps: ``add`` one step's
    tau-weighted regressor ``wx``, its weight ``wt`` (tau) and output change ``dy``; returns
    (sum wx / sum wt, sum dy / sum wt) once m steps are in, else (None, None). Sums are updated
    incrementally and recomputed exactly every 1000 steps (rounding drift)."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.steps: deque = deque()
        self.n = 0
        self.sx = self.sy = None
        self.st = 0.0

    def clear(self) -> None:
        self.steps.clear()
        self.sx = self.sy = None
        self.st = 0.0

    def add(self, wx: np.ndarray, wt: float, dy: np.ndarray):
        st = self.steps
        if self.sx is None:
            self.sx, self.sy, self.st = np.zeros_like(wx), np.zeros_like(dy), 0.0
        st.append((wx, wt, dy))
        self.sx += wx
        self.st += wt
        self.sy += dy
        if len(st) > self.m:
            ox, ot, oy = st.popleft()
            self.sx -= ox
            self.st -= ot
            self.sy -= oy
        self.n += 1
        if self.n % 1000 == 0:
            self.sx = sum(a[0] for a in st)
            self.st = sum(a[1] for a in st)
            self.sy = sum(a[2] for a in st)
        if len(st) < self.m:
            return None, None
        return self.sx / self.st, self.sy / self.st


class Identifier:
    """Feeds ShipStates to one MISO ELS per lateral output plus the surge estimator."""

    def __init__(self, cfg: IdentConfig | None = None) -> None:
        self.cfg = cfg = cfg if cfg is not None else IdentConfig()
        self.outputs, self.states = MODELS[cfg.model]
        # terms of states the model lacks (v in the yaw model, phi without roll) are dropped
        self.terms = tuple(t for t in cfg.lateral_terms if TERM_STATES[t] <= set(self.states))
        self._term_fns = tuple(LATERAL_TERMS[t] for t in self.terms)
        bias_on = {"v": cfg.bias_v, "p": cfg.bias_p, "r": cfg.bias_r}
        self.bias_rows = np.array([bias_on[o] for o in self.outputs])
        ns, nt = len(self.states), len(self.terms)
        ecfg = cfg.lateral_els()
        # regressor [states, delta, terms, 1]: the bias column last so it can be left off
        self.est = [MisoEstimator(ns + 1 + nt + int(b), ecfg) for b in self.bias_rows]
        self.surge_names = SURGE_TERMS[:-1] + tuple(cfg.surge_terms) + SURGE_TERMS[-1:]
        self.surge_est = MisoEstimator(len(self.surge_names), cfg.surge_els()) \
            if cfg.surge == "nonlinear" else None
        self._need = {"u_mps", "r_radps", "delta_rad"}
        if "v" in self.states:
            self._need.add("v_mps")
        if "p" in self.states:
            self._need |= {"p_radps", "phi_rad"}
        self._need_t = tuple(sorted(self._need))
        # surge inputs: missing ones skip the surge update only (a ship without shaft-speed data
        # still identifies its steering)
        self._need_surge = ("v_mps", "delta_sq_rad2", "n_abs_n_rpm2") if self.surge_est is not None else ()
        self._prev: tuple | None = None
        self._x = np.zeros(ns + 2 + nt)
        self._out_idx = [self.states.index(o) for o in self.outputs]
        self.t_s = math.nan
        self.n_states = 0
        self.n_invalid = 0
        self.n_gaps = 0
        self.n_updates = 0
        self._eig_hist: deque = deque()
        self._converged = False
        self._converged_since = math.nan
        # usability: recent regression records for the simulation-skill check
        self._buf: deque = deque()
        self._lw = _Window(cfg.diff_steps)          # integrated-regression windows
        self._sw = _Window(cfg.surge_diff_steps)
        self._next_check = -math.inf
        self._skill: dict[str, float] = {}
        self._n_good = self._n_bad = 0
        self._usable = False
        self._n_div_seen = 0
        self._max_growth = math.nan
        self._cache: tuple[int, IdentifiedModel] | None = None

    # -- data ------------------------------------------------------------------------------
    def _clear_windows(self) -> None:
        self._buf.clear()
        self._lw.clear()
        self._sw.clear()

    def update(self, state: ShipState) -> bool:
        """One state at the estimator rate. Returns True when the estimators were updated."""
        self.n_states += 1
        cfg = self.cfg
        vals = [getattr(state, n) for n in self._need_t]
        if not state.ok(*self._need_t) or not all(map(math.isfinite, vals)) \
                or not math.isfinite(state.t_s):
            self.n_invalid += 1
            self._prev = None        # never regress across a hole
            self._clear_windows()
            return False
        u, r = state.u_mps, state.r_radps
        v = state.v_mps if "v_mps" in self._need else 0.0
        U = math.hypot(u, v)
        if U < cfg.min_speed_mps:
            self.n_invalid += 1
            self._prev = None
            self._clear_windows()
            return False
        L = cfg.length_m
        xs = {"v": v / U, "r": r * L / U}
        if "p" in self.states:
            xs["p"] = state.p_radps * L / U
            xs["phi"] = state.phi_rad
        x_now = [xs[s] for s in self.states]
        if self._term_fns:
            k = (cfg.u0_mps / U) ** 2
            a = (xs.get("v", 0.0), xs.get("p", 0.0), xs["r"], xs.get("phi", 0.0), k)
            t_now = [f(*a) for f in self._term_fns]
        else:
            t_now = ()
        sv = (state.v_mps, state.delta_sq_rad2, state.n_abs_n_rpm2) if self._need_surge else ()
        surge_ok = bool(sv) and state.ok(*self._need_surge) and all(map(math.isfinite, sv))
        cur = (state.t_s, U, x_now, state.delta_rad, u, sv[0] if surge_ok else math.nan, r,
               sv[1] if surge_ok else math.nan, sv[2] if surge_ok else math.nan, t_now)
        prev = self._prev
        self._prev = cur
        self.t_s = state.t_s
        if prev is None:
            return False
        dt = state.t_s - prev[0]
        if not (0.0 < dt <= cfg.max_gap_factor * cfg.h_s):
            self.n_gaps += 1
            self._clear_windows()
            return False
        tau = dt * 0.5 * (U + prev[1]) / L
        ns, nt = len(self.states), len(self.terms)
        x = self._x
        x[:ns] = prev[2]
        x[ns] = prev[3] if cfg.input_hold == "zoh" else 0.5 * (prev[3] + state.delta_rad)
        x[ns + 1: ns + 1 + nt] = prev[9]
        x[ns + 1 + nt] = 1.0
        dx = [x_now[j] - prev[2][j] for j in self._out_idx]
        if cfg.diff_steps > 1:
            # Integrated form over the last m steps: x'[k] - x'[k-m] = sum tau_j (theta . phi_j),
            # so y = sum dx / sum tau against the tau-weighted mean regressor: the same parameters
            # as the one-step delta form (exact for it), but sensor noise on a state enters y with
            # weight 1/(m tau) and the regressor with 1/m, so the errors-in-variables bias of
            # differencing noisy rates shrinks about m-fold (thesis sec. V.H: noisy rates).
            xr, ys = self._lw.add(tau * x, tau, np.array(dx))
        else:
            xr, ys = x, [d / tau for d in dx]
        if xr is not None:
            for i, est in enumerate(self.est):
                est.update(xr[: est.n_base], ys[i])
        srec = None
        if surge_ok and math.isfinite(prev[5]):
            s = surge_regressor(prev[4], prev[5], prev[6], prev[7], prev[8], cfg.u0_mps, L,
                                cfg.n_ref_rpm, cfg.surge_terms)
            ka = L / cfg.u0_mps ** 2
            if cfg.surge_diff_steps > 1:
                sr, sy = self._sw.add(dt * s, dt, np.array([u - prev[4]]))
                if sr is not None:
                    self.surge_est.update(sr, float(sy[0]) * ka)
            else:
                self.surge_est.update(s, (u - prev[4]) / dt * ka)
            srec = (prev[5], prev[6], prev[7], prev[8], dt, prev[4], u)
        else:
            self._sw.clear()
        self.n_updates += 1
        buf = self._buf
        buf.append((state.t_s, prev[2], x_now, float(x[ns]), tau, prev[1], srec))
        while buf and buf[0][0] < state.t_s - cfg.usable_window_s - 1e-9:
            buf.popleft()
        if self.n_updates % max(1, int(round(1.0 / cfg.h_s))) == 0:
            self._track_convergence()
        if state.t_s >= self._next_check and len(buf) > 1 \
                and buf[-1][0] - buf[0][0] >= cfg.usable_window_s - 2 * cfg.h_s:
            self._next_check = state.t_s + cfg.usable_check_s
            self._skill_check()
        return True

    # -- parameters ------------------------------------------------------------------------
    def _lateral_params(self):
        """(A_p, B_p, e0_p, C, eps, N_p) from the estimators (layout [states, delta, terms, 1])."""
        ns, nt = len(self.states), len(self.terms)
        no = len(self.outputs)
        nc = self.cfg.nc
        A_p = np.zeros((no, ns))
        B_p = np.zeros(no)
        e0_p = np.zeros(no)
        N_p = np.zeros((no, nt))
        C = np.zeros((no, nc))
        eps = np.zeros((no, nc))
        for i, est in enumerate(self.est):
            th = est.theta
            A_p[i] = th[:ns]
            B_p[i] = th[ns]
            N_p[i] = th[ns + 1: ns + 1 + nt]
            if self.bias_rows[i]:
                e0_p[i] = th[ns + 1 + nt]
            C[i] = th[est.n_base:]
            eps[i] = est.eps
        return A_p, B_p, e0_p, C, eps, N_p

    def _eigs(self, A_p: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        tau0 = cfg.h_s * cfg.u0_mps / cfg.length_m
        F = augmented_F(A_p, self.outputs, self.states, tau0, cfg.roll_row)
        return discrete_eigenvalues(F, tau0, cfg.u0_mps, cfg.length_m)

    def _skill_check(self) -> None:
        """Open-loop run of the present model over the buffered window (module docstring):
        per output, RMS(simulated - measured) / RMS(start value - measured); then the latch."""
        cfg = self.cfg
        buf = self._buf
        A_p, B_p, e0_p, _, _, N_p = self._lateral_params()
        if not (np.all(np.isfinite(A_p)) and np.all(np.isfinite(N_p))):
            return
        states = self.states
        outs = [states.index(o) for o in self.outputs]
        rows = [(j, A_p[i].tolist(), float(B_p[i]), float(e0_p[i]), N_p[i].tolist())
                for i, j in enumerate(outs)]
        ip = states.index("p") if "p" in states else -1
        iphi = states.index("phi") if "phi" in states else -1
        trap = cfg.roll_row == "trapezoid"
        fns = self._term_fns
        U0sq = cfg.u0_mps ** 2
        col = {"v": 0, "p": 1, "r": 2, "phi": 3}
        pos = [col[s_] for s_ in states]
        x = [float(v) for v in buf[0][1]]
        x0 = list(x)
        no = len(outs)
        err = [0.0] * no
        pers = [0.0] * no
        a = [0.0, 0.0, 0.0, 0.0]
        for (_, _, xn, d, tau, U, _) in buf:
            if fns:
                for q, s_ in zip(pos, x):
                    a[q] = s_
                kk = U0sq / (U * U)
                tv = [f(a[0], a[1], a[2], a[3], kk) for f in fns]
            xnew = list(x)
            for (j, Ar, b, e0, Nr) in rows:
                rate = b * d + e0
                for c_, s_ in zip(Ar, x):
                    rate += c_ * s_
                if fns:
                    for c_, t_ in zip(Nr, tv):
                        rate += c_ * t_
                xnew[j] = x[j] + tau * rate
            if iphi >= 0:
                xnew[iphi] = x[iphi] + tau * (0.5 * (x[ip] + xnew[ip]) if trap else x[ip])
            x = xnew
            for i, j in enumerate(outs):
                e = x[j] - xn[j]
                err[i] += e * e
                e = x0[j] - xn[j]
                pers[i] += e * e
        n = len(buf)
        names = list(self.outputs)
        if self.surge_est is not None and all(rec[6] is not None for rec in buf):
            th = self.surge_est.theta[: self.surge_est.n_base].tolist()
            L, U0 = cfg.length_m, cfg.u0_mps
            g = U0 * U0 / L
            u = u0 = buf[0][6][5]
            eu = pu = 0.0
            for rec in buf:
                v_, r_, dsq, nn, dt, _, u_meas = rec[6]
                u += dt * g * surge_acc(th, u, v_, r_, dsq, nn, U0, L, cfg.n_ref_rpm, cfg.surge_terms)
                e = (u - u_meas) / U0
                eu += e * e
                e = (u0 - u_meas) / U0
                pu += e * e
            err.append(eu)
            pers.append(pu)
            names.append("u")
        skill = {}
        for name, e, p_ in zip(names, err, pers):
            # a simulation that blew up (inf / nan error) is judged as bad as it gets
            skill[name] = (math.sqrt(e / p_) if math.isfinite(e) else math.inf) if p_ > 0 else math.nan
        # Aggregate over the path outputs v', r', u/U0 in prime-I units (similar scales): the
        # outputs that moved most dominate, so small sway wobbles cannot swing it. Roll rate is
        # reported but not judged: wave-driven roll is beyond any steering model, and the path,
        # which the fall-back replaces, does not depend on it. A window whose aggregate change
        # is below usable_min_change (straight running, or sensor noise alone) is not judged.
        path = [i for i, name in enumerate(names) if name != "p"]
        E, P = sum(err[i] for i in path), sum(pers[i] for i in path)
        tot = math.sqrt(E / P) if (math.isfinite(E) and P > 0) else math.inf
        skill["all"] = tot
        self._skill = skill
        if not P > n * cfg.usable_min_change ** 2:
            return
        sk = tot
        if sk < cfg.usable_set_skill:
            self._n_good, self._n_bad = self._n_good + 1, 0
        elif sk > cfg.usable_clear_skill:
            self._n_good, self._n_bad = 0, self._n_bad + 1
        else:
            self._n_good = self._n_bad = 0
        if not self._usable and self._n_good >= 2:
            self._usable = True
        elif self._usable and self._n_bad >= 2:
            self._usable = False

    def _track_convergence(self) -> None:
        cfg = self.cfg
        lam = self._eigs(self._lateral_params()[0])
        t = self.t_s
        h = self._eig_hist
        h.append((t, lam))
        while h and h[0][0] < t - cfg.converge_window_s - 1e-9:
            h.popleft()
        finite = bool(np.all(np.isfinite(lam)))
        ok = finite and len(h) > 1 \
            and h[-1][0] - h[0][0] >= cfg.converge_window_s - cfg.h_s - 1e-9 \
            and self.n_updates * cfg.h_s >= cfg.min_converge_s
        if ok:
            scale = np.maximum(np.abs(lam), 1e-6)
            for _, old in h:
                if old.shape != lam.shape or np.max(np.abs(old - lam) / scale) > cfg.converge_tol:
                    ok = False
                    break
        if ok and not self._converged:
            self._converged_since = t
        self._converged = ok
        self._max_growth = self._local_growth() if finite else math.inf
        self._update_usable(finite)

    def _local_growth(self) -> float:
        """Largest real part (1/s) of the model linearised about the present state: A' plus the
        nonlinear terms' Jacobian N' dt/dx' (numerical). Without terms it is the eigenvalue of
        the linear model; with them the linear part alone (the linearisation about straight
        running) may be unstable while the model is stable where the ship is."""
        cfg = self.cfg
        A_p, *_, N_p = self._lateral_params()
        U = cfg.u0_mps
        if self.terms and self._prev is not None:
            U, x = self._prev[1], dict(zip(self.states, self._prev[2]))
            a = [x.get("v", 0.0), x.get("p", 0.0), x["r"], x.get("phi", 0.0)]
            k = (cfg.u0_mps / U) ** 2
            col = {"v": 0, "p": 1, "r": 2, "phi": 3}
            J = np.zeros((len(self.terms), len(self.states)))
            h = 1e-6
            for j, s in enumerate(self.states):
                lo, hi = list(a), list(a)
                lo[col[s]] -= h
                hi[col[s]] += h
                J[:, j] = [(f(*hi, k) - f(*lo, k)) / (2 * h) for f in self._term_fns]
            A_p = A_p + N_p @ J
        tau0 = cfg.h_s * cfg.u0_mps / cfg.length_m
        F = augmented_F(A_p, self.outputs, self.states, tau0, cfg.roll_row)
        if not np.all(np.isfinite(F)):
            return math.inf
        return float(np.max(discrete_eigenvalues(F, tau0, U, cfg.length_m).real))

    def _update_usable(self, finite: bool) -> None:
        """Clear the usability latch on a divergence reset or non-finite parameters (the skill
        check in ``_skill_check`` sets and clears it otherwise)."""
        n_div = sum(e.n_divergences for e in self.est)
        if self.surge_est is not None:
            n_div += self.surge_est.n_divergences
        if n_div != self._n_div_seen or not finite:
            self._n_div_seen = n_div
            self._usable = False
            self._n_good = 0
            self._buf.clear()

    @property
    def converged(self) -> bool:
        return self._converged

    @property
    def usable(self) -> bool:
        """The latch, gated by stability: no mode growing faster than usable_max_growth_1ps."""
        return self._usable and self._max_growth <= self.cfg.usable_max_growth_1ps

    def snapshot(self) -> IdentifiedModel:
        """The current model; cached until the next ``update`` (snapshot and params_row are both
        called at 1 Hz by the pipeline)."""
        if self._cache is not None and self._cache[0] == self.n_states:
            return self._cache[1]
        m = self._snapshot()
        self._cache = (self.n_states, m)
        return m

    def _snapshot(self) -> IdentifiedModel:
        cfg = self.cfg
        L, U0 = cfg.length_m, cfg.u0_mps
        A_p, B_p, e0_p, C, eps, N_p = self._lateral_params()
        tau0 = cfg.h_s * U0 / L
        F = augmented_F(A_p, self.outputs, self.states, tau0, cfg.roll_row)
        ns = len(self.states)
        G = np.zeros(ns)
        E = np.zeros(ns)
        for i, o in enumerate(self.outputs):
            G[self.states.index(o)] = tau0 * B_p[i]
            E[self.states.index(o)] = tau0 * e0_p[i]
        if cfg.roll_row == "trapezoid" and "phi" in self.states:
            ip, iphi = self.states.index("p"), self.states.index("phi")
            G[iphi] += 0.5 * tau0 * G[ip]
            E[iphi] += 0.5 * tau0 * E[ip]
        try:
            ev = np.linalg.eig(F) if np.all(np.isfinite(F)) else None
        except np.linalg.LinAlgError:
            ev = None
        if ev is not None:
            Ac_p, Bc_p, _ = continuous_from_discrete(F, G, E, tau0, ev)
            eig = discrete_eigenvalues(F, tau0, U0, L, ev[0])
        else:
            Ac_p, Bc_p = np.full((ns, ns), math.nan), np.full(ns, math.nan)
            eig = np.full(ns, math.nan, dtype=complex)
        S = prime_scale(self.states, U0, L)
        A = (U0 / L) * (Ac_p * S[None, :]) / S[:, None]
        B = (U0 / L) * Bc_p / S
        K, T = nomoto_KT(A, B, self.states.index("r"))
        A_phi = A_p[:, self.states.index("phi")] if "phi" in self.states else None
        db, pb = sensor_biases(B_p, A_phi, e0_p, self.bias_rows)
        traces = {o: e.trace for o, e in zip(self.outputs, self.est)}
        conds = {o: e.cond for o, e in zip(self.outputs, self.est)}
        sa = np.zeros(len(self.surge_names))
        sC = np.zeros(0)
        seps = np.zeros(0)
        statuses = [f"{o}:{e.status}" for o, e in zip(self.outputs, self.est)]
        if self.surge_est is not None:
            se = self.surge_est
            sa = se.theta[: se.n_base].copy()
            sC = se.theta[se.n_base:].copy()
            seps = se.eps.copy()
            traces["u"] = se.trace
            conds["u"] = se.cond
            statuses.append(f"u:{se.status}")
        finite = bool(np.all(np.isfinite(A_p)) and np.all(np.isfinite(B_p)) and np.all(np.isfinite(eig))
                      and np.all(np.isfinite(N_p)))
        conv = self._converged and finite
        usable = self.usable and finite
        n_div = sum(e.n_divergences for e in self.est)
        head = "converged" if conv else ("identifying" if self.n_updates else "no data")
        if usable and not conv:
            head = "usable (adapting)"
        status = f"{head}; updates {self.n_updates}, invalid {self.n_invalid}, gaps {self.n_gaps}" \
                 f", resets {sum(e.n_resets for e in self.est)}, divergences {n_div}; " + " ".join(statuses)
        return IdentifiedModel(
            kind=cfg.model, outputs=self.outputs, states=self.states, h_s=cfg.h_s, length_m=L,
            u0_mps=U0, t_s=self.t_s, A_p=_ro(A_p), B_p=_ro(B_p), e0_p=_ro(e0_p), C=_ro(C),
            eps=_ro(eps), surge_kind=cfg.surge, surge_a=_ro(sa), surge_C=_ro(sC),
            surge_eps=_ro(seps), n_ref_rpm=cfg.n_ref_rpm, A=_ro(A), B=_ro(B), eig=_ro(eig),
            bias_rudder_rad=db, bias_roll_rad=pb, K_nomoto_1ps=K, T_nomoto_s=T, traces=traces,
            conds=conds, converged=conv, usable=usable, status=status, n_updates=self.n_updates,
            terms=self.terms, N_p=_ro(N_p), surge_terms=tuple(cfg.surge_terms),
            skill=dict(self._skill))

    def params_row(self) -> dict[str, float]:
        return self.snapshot().params_row()

    # -- warm start ------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-serialisable state for the next run's warm start."""
        d = {"version": 1, "cfg": asdict(self.cfg), "t_s": self.t_s, "n_updates": self.n_updates,
             "lateral": [e.to_dict() for e in self.est]}
        if self.surge_est is not None:
            d["surge"] = self.surge_est.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict, cfg: IdentConfig | None = None) -> Identifier:
        """Warm start: estimates and P from ``d``; ``cfg`` (if given) wins, and estimators whose
        size changed with the config start fresh. The convergence flag restarts."""
        if cfg is None:
            known = {f.name for f in fields(IdentConfig)}
            cfg = IdentConfig(**{k: v for k, v in d.get("cfg", {}).items() if k in known})
        ident = cls(cfg)
        lat = d.get("lateral", [])
        stored_model = d.get("cfg", {}).get("model")
        if stored_model == cfg.model and len(lat) == len(ident.est):
            ident.est = [MisoEstimator.from_dict(ld, cfg.lateral_els())
                         if ld.get("n_base") == e.n_base else e for ld, e in zip(lat, ident.est)]
        if ident.surge_est is not None and "surge" in d \
                and d["surge"].get("n_base") == ident.surge_est.n_base:
            ident.surge_est = MisoEstimator.from_dict(d["surge"], cfg.surge_els())
        ident.n_updates = int(d.get("n_updates", 0))
        return ident
