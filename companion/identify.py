"""Online identification of the steering and surge models (thesis ch. IV.B, tables 4.3/4.4).

``Identifier(cfg).update(state)`` at the estimator rate; ``.snapshot()`` -> ``IdentifiedModel``
(implements ``companion.state.PredictionModel``).

Lateral models (DESIGN.md sec. 4), prime-I non-dimensional states ``x' = (v/U, pL/U, rL/U, phi)``:

- ``yaw``: r (Nomoto 1st order), ``sway_yaw``: v, r, ``sway_roll_yaw``: v, p, r with phi as a
  regressor (roll-angle integration is known a priori and not estimated).
- Each output is its own MISO ELS estimator with its own P (thesis III.B.6), regressor
  ``[states', delta_R, 1, eps[k-1..k-nc]]`` at k-1; the bias term ``1`` per output is switchable.

Speed-dependent sample interval: this module uses the **delta-operator regression** the thesis
recommended but did not build (sec. IV.B.3, DESIGN.md sec. 3) rather than the eq. 4.13
rescaling: the regression output is ``(x'[k] - x'[k-1]) / tau_k`` with ``tau_k = h_k U / L``
(U the mean speed over the step), so the estimated ``A', B', e0'`` are prime-I rates that do
not depend on speed or on the sample interval (irregular intervals are handled too). The
thesis' discrete parameters at the service speed follow as ``F = I + tau0 A'``, ``G = tau0 B'``,
``e0 = tau0 e0'`` with ``tau0 = h U0 / L``; at another speed this is exactly eq. 4.13
(``F(U) = I + (U/U0)(F - I)``). Those F/G/e0 are what ``params_row`` reports.

Surge (table 4.4, dimensional): ``constant`` (u[k+1] = u[k]) or ``nonlinear`` (eq. 2.6)
``u[k+1] = f1 u + f2 |u|u + f3 v r + f4 r^2 + g1 delta^2 + g2 |n|n + e0_u``, estimated in the same
delta form on internally scaled regressors (so P0 = 5000 I suits every column), with
directional forgetting and ELS available (thesis ch. VI recommendation).

Twin rudders/shafts: ``ShipState.delta_rad``, ``delta_sq_rad2`` and ``n_abs_n_rpm2`` are already
the superposed inputs (eq. 2.1, 2.2), so nothing else is needed here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from companion.els import ElsConfig, MisoEstimator
from companion.state import ShipState

MODELS = {
    # kind: (outputs, model states), in the order v, p, r, phi
    "yaw": (("r",), ("r",)),
    "sway_yaw": (("v", "r"), ("v", "r")),
    "sway_roll_yaw": (("v", "p", "r"), ("v", "p", "r", "phi")),
}
SURGE_TERMS = ("f1", "f2", "f3", "f4", "g1", "g2", "e0")


@dataclass
class IdentConfig:
    """Identification settings. Defaults: thesis tables 5.1-5.3 (vpr ELS, nc 5, lambda 0.99,
    directional forgetting, auto reset at cond > 0.5e6 with P + 10 I, P0 = 5000 I)."""

    model: str = "sway_roll_yaw"     # yaw | sway_yaw | sway_roll_yaw
    surge: str = "constant"          # constant | nonlinear (table 4.4 case 1 / 2)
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

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"identify.model must be one of {sorted(MODELS)}, got {self.model!r}")
        if self.surge not in ("constant", "nonlinear"):
            raise ValueError("identify.surge must be 'constant' or 'nonlinear'")
        if self.length_m <= 0 or self.u0_mps <= 0 or self.h_s <= 0:
            raise ValueError("identify.length_m, u0_mps and h_s must be positive")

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
    """Diagonal of S with x' = S x (prime-I, DESIGN.md sec. 3) for the named states."""
    s = {"v": 1.0 / U_mps, "p": L_m / U_mps, "r": L_m / U_mps, "phi": 1.0}
    return np.array([s[n] for n in states])


def augmented_F(A_p: np.ndarray, outputs, states, tau: float, roll_row: str = "euler") -> np.ndarray:
    """Square discrete F over the model states (eq. 4.10): estimated rows I + tau A', plus the
    a-priori roll-integration row: ``euler`` [0 tau 0 1] (DESIGN.md sec. 4) or ``trapezoid``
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


def continuous_from_discrete(F: np.ndarray, G: np.ndarray, E: np.ndarray, tau: float):
    """A, B, E of the ZOH-equivalent continuous model: logm of the augmented transition matrix
    [[F G E], [0 1 0], [0 0 1]] divided by tau (eq. 4.10). Falls back to Euler if logm fails."""
    from scipy.linalg import logm
    n = F.shape[0]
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


def discrete_eigenvalues(F: np.ndarray, tau: float, U_mps: float, L_m: float) -> np.ndarray:
    """Continuous dimensional eigenvalues log(mu)/tau * U/L of discrete F (eq. 4.10), sorted."""
    mu = np.linalg.eigvals(F).astype(complex)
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
    """An immutable identified model (PredictionModel for companion.predict).

    ``A_p`` (n_out x n_states), ``B_p``, ``e0_p``: prime-I continuous-rate parameters (delta form);
    ``C``/``eps``: ELS noise coefficients and latest posterior residuals per output;
    ``A``/``B``: dimensional continuous matrices (logm, eq. 4.10) in state order ``states``;
    ``eig``: their eigenvalues (1/s); biases in rad (measured = true + bias).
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

    # -- PredictionModel -------------------------------------------------------------------
    def lateral_step(self, v: float, p: float, r: float, phi: float, delta_R_rad: float,
                     U_mps: float, first: bool) -> tuple[float, float, float]:
        """[v p r][k+1] (eq. 4.15-4.19): x' += tau (A' x' + B' delta + e0' [+ C eps if first])."""
        U = max(U_mps, 1e-3)
        L = self.length_m
        tau = self.h_s * U / L
        vals = {"v": v / U, "p": p * L / U, "r": r * L / U, "phi": phi}
        x = np.array([vals[s] for s in self.states])
        rate = self.A_p @ x + self.B_p * delta_R_rad + self.e0_p
        if first and self.C.size:
            rate = rate + np.sum(self.C * self.eps, axis=1)
        out = {"v": v, "p": 0.0 if "p" not in self.outputs else p, "r": r}
        back = {"v": U, "p": U / L, "r": U / L}
        for i, o in enumerate(self.outputs):
            out[o] = (vals[o] + tau * float(rate[i])) * back[o]
        return out["v"], out["p"], out["r"]

    def surge_step(self, u: float, v: float, r: float, delta_sq_rad2: float,
                   n_abs_n_rpm2: float, first: bool) -> float:
        """u[k+1] (eq. 2.6); the constant-surge model returns u."""
        if self.surge_kind == "constant":
            return u
        s = surge_regressor(u, v, r, delta_sq_rad2, n_abs_n_rpm2, self.u0_mps, self.length_m,
                            self.n_ref_rpm)
        acc = float(self.surge_a @ s)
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
            for k in range(self.C.shape[1]):
                out[f"c_{o}_{k + 1}"] = float(self.C[i, k])
        if self.surge_kind == "nonlinear":
            L, U0, h, nr = self.length_m, self.u0_mps, self.h_s, self.n_ref_rpm
            a = self.surge_a
            k = h * U0 * U0 / L                     # du per step per unit scaled acceleration
            scale = (1.0 / U0, 1.0 / U0 ** 2, L / U0 ** 2, L * L / U0 ** 2, 1.0, 1.0 / nr ** 2, 1.0)
            for name, ai, si in zip(SURGE_TERMS, a, scale):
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
        return row


def surge_regressor(u, v, r, dsq, nn, U0, L, n_ref):
    """Scaled eq. 2.6 regressor [u, |u|u, v r, r^2, delta^2, |n|n, 1] (numerics: ~O(1) each)."""
    return np.array([u / U0, abs(u) * u / U0 ** 2, v * r * L / U0 ** 2, r * r * L * L / U0 ** 2,
                     dsq, nn / n_ref ** 2, 1.0])


# ---- the identifier ------------------------------------------------------------------------

class Identifier:
    """Feeds ShipStates to one MISO ELS per lateral output plus the surge estimator."""

    def __init__(self, cfg: IdentConfig | None = None) -> None:
        self.cfg = cfg = cfg if cfg is not None else IdentConfig()
        self.outputs, self.states = MODELS[cfg.model]
        bias_on = {"v": cfg.bias_v, "p": cfg.bias_p, "r": cfg.bias_r}
        self.bias_rows = np.array([bias_on[o] for o in self.outputs])
        ns = len(self.states)
        ecfg = cfg.lateral_els()
        self.est = [MisoEstimator(ns + 1 + int(b), ecfg) for b in self.bias_rows]
        self.surge_est = MisoEstimator(len(SURGE_TERMS), cfg.surge_els()) \
            if cfg.surge == "nonlinear" else None
        self._need = {"u_mps", "r_radps", "delta_rad"}
        if "v" in self.states:
            self._need.add("v_mps")
        if "p" in self.states:
            self._need |= {"p_radps", "phi_rad"}
        if self.surge_est is not None:
            self._need |= {"v_mps", "delta_sq_rad2", "n_abs_n_rpm2"}
        self._need_t = tuple(sorted(self._need))
        self._prev: tuple | None = None
        self._x = np.zeros(ns + 2)
        self.t_s = math.nan
        self.n_states = 0
        self.n_invalid = 0
        self.n_gaps = 0
        self.n_updates = 0
        self._eig_hist: deque = deque()
        self._converged = False
        self._converged_since = math.nan

    # -- data ------------------------------------------------------------------------------
    def update(self, state: ShipState) -> bool:
        """One state at the estimator rate. Returns True when the estimators were updated."""
        self.n_states += 1
        cfg = self.cfg
        vals = [getattr(state, n) for n in self._need_t]
        if not state.ok(*self._need_t) or not all(map(math.isfinite, vals)) \
                or not math.isfinite(state.t_s):
            self.n_invalid += 1
            self._prev = None        # never regress across a hole
            return False
        u, r = state.u_mps, state.r_radps
        v = state.v_mps if "v_mps" in self._need else 0.0
        U = math.hypot(u, v)
        if U < cfg.min_speed_mps:
            self.n_invalid += 1
            self._prev = None
            return False
        L = cfg.length_m
        xs = {"v": v / U, "r": r * L / U}
        if "p" in self.states:
            xs["p"] = state.p_radps * L / U
            xs["phi"] = state.phi_rad
        x_now = [xs[s] for s in self.states]
        cur = (state.t_s, U, x_now, state.delta_rad, u, v, r,
               state.delta_sq_rad2 if self.surge_est is not None else 0.0,
               state.n_abs_n_rpm2 if self.surge_est is not None else 0.0)
        prev = self._prev
        self._prev = cur
        self.t_s = state.t_s
        if prev is None:
            return False
        dt = state.t_s - prev[0]
        if not (0.0 < dt <= cfg.max_gap_factor * cfg.h_s):
            self.n_gaps += 1
            return False
        tau = dt * 0.5 * (U + prev[1]) / L
        ns = len(self.states)
        x = self._x
        x[:ns] = prev[2]
        x[ns] = prev[3] if cfg.input_hold == "zoh" else 0.5 * (prev[3] + state.delta_rad)
        x[ns + 1] = 1.0
        for i, o in enumerate(self.outputs):
            j = self.states.index(o)
            y = (x_now[j] - prev[2][j]) / tau
            est = self.est[i]
            est.update(x[: est.n_base], y)
        if self.surge_est is not None:
            s = surge_regressor(prev[4], prev[5], prev[6], prev[7], prev[8], cfg.u0_mps, L,
                                cfg.n_ref_rpm)
            self.surge_est.update(s, (u - prev[4]) / dt * L / cfg.u0_mps ** 2)
        self.n_updates += 1
        if self.n_updates % max(1, int(round(1.0 / cfg.h_s))) == 0:
            self._track_convergence()
        return True

    # -- parameters ------------------------------------------------------------------------
    def _lateral_params(self):
        ns = len(self.states)
        no = len(self.outputs)
        nc = self.cfg.nc
        A_p = np.zeros((no, ns))
        B_p = np.zeros(no)
        e0_p = np.zeros(no)
        C = np.zeros((no, nc))
        eps = np.zeros((no, nc))
        for i, est in enumerate(self.est):
            th = est.theta
            A_p[i] = th[:ns]
            B_p[i] = th[ns]
            if self.bias_rows[i]:
                e0_p[i] = th[ns + 1]
            C[i] = th[est.n_base:]
            eps[i] = est.eps
        return A_p, B_p, e0_p, C, eps

    def _eigs(self, A_p: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        tau0 = cfg.h_s * cfg.u0_mps / cfg.length_m
        F = augmented_F(A_p, self.outputs, self.states, tau0, cfg.roll_row)
        return discrete_eigenvalues(F, tau0, cfg.u0_mps, cfg.length_m)

    def _track_convergence(self) -> None:
        cfg = self.cfg
        lam = self._eigs(self._lateral_params()[0])
        t = self.t_s
        h = self._eig_hist
        h.append((t, lam))
        while h and h[0][0] < t - cfg.converge_window_s - 1e-9:
            h.popleft()
        ok = bool(np.all(np.isfinite(lam))) and len(h) > 1 \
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

    @property
    def converged(self) -> bool:
        return self._converged

    def snapshot(self) -> IdentifiedModel:
        cfg = self.cfg
        L, U0 = cfg.length_m, cfg.u0_mps
        A_p, B_p, e0_p, C, eps = self._lateral_params()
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
        Ac_p, Bc_p, _ = continuous_from_discrete(F, G, E, tau0)
        S = prime_scale(self.states, U0, L)
        A = (U0 / L) * (Ac_p * S[None, :]) / S[:, None]
        B = (U0 / L) * Bc_p / S
        eig = discrete_eigenvalues(F, tau0, U0, L)
        K, T = nomoto_KT(A, B, self.states.index("r"))
        A_phi = A_p[:, self.states.index("phi")] if "phi" in self.states else None
        db, pb = sensor_biases(B_p, A_phi, e0_p, self.bias_rows)
        traces = {o: e.trace for o, e in zip(self.outputs, self.est)}
        conds = {o: e.cond for o, e in zip(self.outputs, self.est)}
        sa = np.zeros(len(SURGE_TERMS))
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
        finite = bool(np.all(np.isfinite(A_p)) and np.all(np.isfinite(B_p)) and np.all(np.isfinite(eig)))
        conv = self._converged and finite
        n_div = sum(e.n_divergences for e in self.est)
        head = "converged" if conv else ("identifying" if self.n_updates else "no data")
        status = f"{head}; updates {self.n_updates}, invalid {self.n_invalid}, gaps {self.n_gaps}" \
                 f", resets {sum(e.n_resets for e in self.est)}, divergences {n_div}; " + " ".join(statuses)
        return IdentifiedModel(
            kind=cfg.model, outputs=self.outputs, states=self.states, h_s=cfg.h_s, length_m=L,
            u0_mps=U0, t_s=self.t_s, A_p=_ro(A_p), B_p=_ro(B_p), e0_p=_ro(e0_p), C=_ro(C),
            eps=_ro(eps), surge_kind=cfg.surge, surge_a=_ro(sa), surge_C=_ro(sC),
            surge_eps=_ro(seps), n_ref_rpm=cfg.n_ref_rpm, A=_ro(A), B=_ro(B), eig=_ro(eig),
            bias_rudder_rad=db, bias_roll_rad=pb, K_nomoto_1ps=K, T_nomoto_s=T, traces=traces,
            conds=conds, converged=conv, usable=conv, status=status, n_updates=self.n_updates)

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
    def from_dict(cls, d: dict, cfg: IdentConfig | None = None) -> "Identifier":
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
