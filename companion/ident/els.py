"""Recursive MISO least squares: RLS, ELS and the thesis' forgetting family (thesis ch. III).

One output, many inputs: ``y[k] = phi[k]^T theta + e[k]`` (docs/design.md sec. 5). ELS appends the
last ``nc`` posterior residuals ``eps[k-1..k-nc]`` to the regressor (eq. 3.38:
``eps[k] = y[k] - phi[k]^T theta[k]``, computed with the *updated* estimate); RLS is ELS with
``nc = 0``. A MIMO model is a set of these, each with its own P (thesis III.B.6).

Covariance update options (``ElsConfig.forgetting``):

- ``"exponential"``: eq. 3.56-3.58, ``P = (P - P phi phi^T P / (lam + phi^T P phi)) / lam``.
  Winds P up under poor excitation (thesis sec. V.B); kept to show it.
- ``"directional"`` (default): directional forgetting with no matrix inverse, the
  Bittanti-Bolzern-Campi (1990) form of Kulhavy's restricted forgetting: information is
  forgotten only along the current regressor, ``P <- P - beta/(1 + beta r) P phi phi^T P`` with
  ``r = phi^T P phi`` and ``beta = lam - (1 - lam)/r``. Along a repeated regressor ``r`` tends to
  ``(1 - lam)/lam`` (bounded), unexcited directions are left alone (no windup).
- ``"directional_thesis"``: the thesis' eq. 3.62 (after Astrom & Wittenmark), on the information
  matrix ``R = P^-1``: ``R <- R + (1 + (lam - 1) phi^T R phi / (phi^T phi)^2) phi phi^T`` then
  ``P = R^-1``. Needs an inverse each update and loses positive definiteness when P is
  ill-conditioned (thesis fig. 5.12); kept reproducible for comparison.

Also: conditional updating (eq. 3.59/5.1: update only if ``phi^T P phi > 2(1 - lam)``),
automatic covariance reset (``cond(P) > 0.5e6 -> P + 10 I``, thesis sec. V.B.3), initial
``P = 5000 I`` (table 5.1), divergence detection (non-finite or runaway estimate -> restore the
last healthy estimate and ``P0``, status says so) and symmetric-PD enforcement (the rank-one
updates are written to be exactly symmetric; eigenvalues are floored at each health check).
"""

from __future__ import annotations

import math
import sys
from dataclasses import asdict, dataclass

import numpy as np

FORGETTING_MODES = ("exponential", "directional", "directional_thesis")
_TINY = sys.float_info.min      # smallest normal float
_R_SMALL = 1e-150               # phi'P phi below this: the rank-one update in its scaled form

try:  # numpy's eigvalsh kernel without the wrapper (half the time of an 11 x 11 eigvalsh)
    from numpy.linalg import _umath_linalg

    def _eigvalsh(P: np.ndarray) -> np.ndarray:
        w = _umath_linalg.eigvalsh_lo(P, signature="d->d")
        return w if np.isfinite(w[..., 0]).all() else np.linalg.eigvalsh(P)  # raises as numpy does
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _eigvalsh = np.linalg.eigvalsh


@dataclass
class ElsConfig:
    """Settings of one MISO estimator. Defaults: thesis table 5.1 (vpr model)."""

    lam: float = 0.99                 # forgetting factor; T_f = h/(1 - lam) = 20 s at 5 Hz
    nc: int = 5                       # ELS noise terms (0 = plain RLS)
    p0: float = 5000.0                # initial P = p0 I
    forgetting: str = "directional"   # one of FORGETTING_MODES
    conditional: bool = False         # conditional updating, eq. 3.59 / 5.1
    cond_threshold: float = -1.0      # excitation threshold; < 0 means 2 (1 - lam)
    reset_cond: float = 0.5e6         # automatic reset when cond(P) exceeds this (0 = off)
    reset_add: float = 10.0           # ... then P <- P + reset_add I
    check_every: int = 10             # cond(P) / PD check every N updates (eigvalsh is the cost)
    diverge_trace: float = 1e14       # trace(P) above this counts as divergence
    theta_max: float = 1e8            # |theta_i| above this counts as divergence

    def __post_init__(self) -> None:
        if self.forgetting not in FORGETTING_MODES:
            raise ValueError(f"forgetting must be one of {FORGETTING_MODES}, got {self.forgetting!r}")
        if not 0.0 < self.lam <= 1.0:
            raise ValueError("lam must be in (0, 1], e.g. 0.99")
        if self.nc < 0 or self.p0 <= 0 or self.check_every < 1:
            raise ValueError("nc >= 0, p0 > 0 and check_every >= 1 required")

    @property
    def threshold(self) -> float:
        return 2.0 * (1.0 - self.lam) if self.cond_threshold < 0 else self.cond_threshold


def batch_least_squares(Phi: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Off-line least squares theta = argmin |Y - Phi theta|^2 (the RLS limit, thesis eq. 3.17)."""
    return np.linalg.lstsq(Phi, Y, rcond=None)[0]


class MisoEstimator:
    """Recursive MISO RLS/ELS estimator (thesis eq. 3.38, 3.56-3.62).

    ``update(x, y)`` takes the base regressor ``x`` (states/inputs, length ``n_base``); the
    estimator appends its own residual history for ELS. Parameters are
    ``theta = [theta_base (n_base), c_1 .. c_nc]``.
    """

    def __init__(self, n_base: int, cfg: ElsConfig | None = None,
                 theta0: np.ndarray | None = None) -> None:
        self.cfg = cfg if cfg is not None else ElsConfig()
        self.n_base = int(n_base)
        self.n = self.n_base + self.cfg.nc
        self.theta = np.zeros(self.n)
        if theta0 is not None:
            self.theta[: len(theta0)] = theta0
        self.P = np.eye(self.n) * self.cfg.p0
        # The regressor buffer; its tail is the residual history eps[k-1], eps[k-2], ... (most
        # recent first), so building phi copies only the base part. Every array of an
        # estimator is changed in place, never rebound (MisoBank keeps them as views).
        self._phi = np.zeros(self.n)
        self.eps = self._phi[self.n_base:]
        self._outer = np.empty((self.n, self.n))    # work buffers of the rank-one update
        self._Pphi = np.empty(self.n)
        self._Pphi_col = self._Pphi[:, None]
        self._good_theta = self.theta.copy()
        self.n_updates = 0                      # accepted data points
        self.n_skipped = 0                      # conditional updating: data without excitation
        self.n_rejected = 0                     # non-finite inputs
        self.n_resets = 0                       # automatic covariance resets (cond)
        self.n_divergences = 0
        self.cond = 1.0
        self.status = "init"
        self.last_error = 0.0                   # prior (one-step prediction) error
        self.resid_var = 0.0                    # EW mean of squared prior errors

    # -- helpers ---------------------------------------------------------------------------
    @property
    def trace(self) -> float:
        return float(np.trace(self.P))

    def regressor(self, x: np.ndarray) -> np.ndarray:
        """The full ELS regressor for base regressor ``x`` and the current residual history."""
        phi = self._phi
        phi[: self.n_base] = x
        return phi

    def predict(self, x: np.ndarray, with_noise: bool = False) -> float:
        """phi^T theta; ``with_noise`` adds the ELS noise terms (first prediction step, eq. 4.15)."""
        y = float(np.dot(self.theta[: self.n_base], x))
        if with_noise and self.cfg.nc:
            y += float(np.dot(self.theta[self.n_base:], self.eps))
        return y

    # -- the update ------------------------------------------------------------------------
    def update(self, x: np.ndarray, y: float) -> float:
        """One data point. Returns the prior error ``y - phi^T theta[k-1]`` (nan if rejected)."""
        cfg = self.cfg
        phi = self._phi
        phi[: self.n_base] = x
        P = self.P
        # ndarray.dot: the same BLAS calls as @ with less overhead per call
        Pphi = np.dot(P, phi, out=self._Pphi)
        r = float(phi.dot(Pphi))
        e = y - float(phi.dot(self.theta))
        if not (r >= 0.0 and math.isfinite(r) and math.isfinite(e)):
            # A non-finite x or y always shows here (P has a positive diagonal, so a nan or
            # inf in phi makes phi'P phi non-finite): the finiteness test costs nothing on
            # good data.
            if not math.isfinite(y) or not np.isfinite(x).all():
                self.n_rejected += 1
                return math.nan
            self._diverged("non-finite or negative phi'P phi")
            return math.nan
        self.last_error = e
        # residual variance over the forgetting memory (scales P to a parameter covariance)
        self.resid_var += (1.0 - cfg.lam) * (e * e - self.resid_var) if self.n_updates else e * e - self.resid_var
        if cfg.conditional and r <= cfg.threshold:
            # No excitation: keep theta and P (eq. 5.1); the residual is the prior error.
            self.n_skipped += 1
            self._push_eps(e)
            self.status = "hold (no excitation)"
            return e
        lam = cfg.lam
        mode = cfg.forgetting
        if mode == "directional":
            self.theta += Pphi * (e / (1.0 + r))
            if r >= _R_SMALL:
                # P -= s Pphi Pphi^T: the outer product is exactly symmetric, so P stays so.
                # 1 + beta r = lam (1 + r) > 0: never singular.
                o = np.multiply(self._Pphi_col, Pphi, out=self._outer)
                o *= (lam - (1.0 - lam) / r) / (lam * (1.0 + r))
                P -= o
            elif r > 0.0:
                # A regressor so small that (1 - lam)/r would overflow: the same update with
                # w = Pphi/sqrt(r), whose size is bounded by P's.
                w = Pphi / math.sqrt(r)
                P -= np.multiply.outer(w, w) * ((lam * r - (1.0 - lam)) / (lam * (1.0 + r)))
        elif mode == "exponential":
            den = lam + r
            self.theta += Pphi * (e / den)
            o = np.multiply(self._Pphi_col, Pphi, out=self._outer)
            o *= 1.0 / den
            P -= o
            P *= 1.0 / lam
        else:  # directional_thesis, eq. 3.62, information form
            try:
                R = np.linalg.inv(P)
                pp = float(phi @ phi)
                if pp * pp >= _TINY:
                    R += (1.0 + (lam - 1.0) * float(phi @ R @ phi) / (pp * pp)) * np.multiply.outer(phi, phi)
                else:
                    # phi so small that (phi'phi)^2 underflows: eq. 3.62 with the unit vector
                    # q = phi/|phi|, R += phi phi' + (lam - 1) q'R q q q' (the same matrix).
                    big = float(np.abs(phi).max())
                    q = phi / big if big > 0.0 else phi
                    nq = math.sqrt(float(q @ q))
                    if nq > 0.0:
                        q = q / nq
                    forget = (lam - 1.0) * float(q @ R @ q)
                    R += np.multiply.outer(phi, phi)
                    R += forget * np.multiply.outer(q, q)
                Pn = np.linalg.inv(R)
            except np.linalg.LinAlgError:
                self._diverged("singular information matrix (eq. 3.62)")
                return math.nan
            P[:] = 0.5 * (Pn + Pn.T)
            self.theta += (P @ phi) * e
        self.n_updates += 1
        if cfg.nc:
            self._push_eps(y - float(phi.dot(self.theta)))  # posterior residual, eq. 3.38
        if self.n_updates % cfg.check_every == 0:
            self.check()
        elif not math.isfinite(self.theta[0] + self.theta[-1]):
            self._diverged("non-finite estimate")
        return e

    def _push_eps(self, eps: float) -> None:
        h = self.eps
        if len(h):
            h[1:] = h[:-1]
            h[0] = eps if math.isfinite(eps) else 0.0

    # -- health ----------------------------------------------------------------------------
    def check(self, eigvals: np.ndarray | None = None) -> None:
        """cond(P), PD floor, automatic reset and divergence detection (every check_every).
        ``eigvals``: P's eigenvalues when already computed (MisoBank: one call for all)."""
        cfg = self.cfg
        P = self.P
        theta_max = float(np.abs(self.theta).max())     # nan or inf if theta is not finite
        if not math.isfinite(float(P.sum()) + theta_max) \
                and not (np.isfinite(P).all() and np.isfinite(self.theta).all()):
            self._diverged("non-finite P or theta")
            return
        if theta_max > cfg.theta_max or P.trace() > cfg.diverge_trace:
            self._diverged("runaway estimate or covariance")
            return
        w = _eigvalsh(P) if eigvals is None else eigvals
        wmax = float(w[-1])
        floor = wmax * 1e-13
        if w[0] <= floor:
            # Restore positive definiteness: clip eigenvalues (rounding can only have pushed them).
            w2, V = np.linalg.eigh(P)
            P[:] = (V * np.maximum(w2, max(floor, 1e-300))) @ V.T
            P[:] = 0.5 * (P + P.T)
            w = np.maximum(w2, floor)
        self.cond = wmax / max(float(w[0]), 1e-300)
        self.status = "ok"
        if cfg.reset_cond > 0 and self.cond > cfg.reset_cond:
            P += np.eye(self.n) * cfg.reset_add
            self.n_resets += 1
            w = np.linalg.eigvalsh(P)
            self.cond = float(w[-1] / w[0])
            self.status = "reset (cond)"
        self._good_theta[:] = self.theta

    def _diverged(self, why: str) -> None:
        self.n_divergences += 1
        self.theta[:] = self._good_theta if np.isfinite(self._good_theta).all() else 0.0
        self.P[:] = np.eye(self.n) * self.cfg.p0
        self.eps[:] = 0.0
        self.cond = 1.0
        self.status = f"diverged ({why}) -> reset"

    # -- persistence -----------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"n_base": self.n_base, "cfg": asdict(self.cfg), "theta": self.theta.tolist(),
                "P": self.P.tolist(), "eps": self.eps.tolist(), "n_updates": self.n_updates,
                "resid_var": self.resid_var}

    @classmethod
    def from_dict(cls, d: dict, cfg: ElsConfig | None = None) -> MisoEstimator:
        """Warm start. A given ``cfg`` wins over the stored one; sizes must match or P0 is used."""
        cfg = cfg if cfg is not None else ElsConfig(**d["cfg"])
        est = cls(int(d["n_base"]), cfg)
        th = np.asarray(d.get("theta", []), float)
        P = np.asarray(d.get("P", []), float)
        if th.shape == (est.n,) and P.shape == (est.n, est.n) and np.isfinite(th).all() \
                and np.isfinite(P).all():
            est.theta[:] = th
            est.P[:] = 0.5 * (P + P.T)
            eps = np.asarray(d.get("eps", []), float)
            if eps.shape == est.eps.shape and np.isfinite(eps).all():
                est.eps[:] = eps
            est.n_updates = int(d.get("n_updates", 0))
            rv = float(d.get("resid_var", 0.0))
            est.resid_var = rv if math.isfinite(rv) and rv >= 0 else 0.0
            est.check()
            est._good_theta[:] = est.theta
            est.status = "warm start"
        elif th.shape[0] >= est.n_base and np.isfinite(th[: est.n_base]).all():
            est.theta[: est.n_base] = th[: est.n_base]
            est.status = "warm start (theta only)"
        return est


class MisoBank:
    """Several MISO estimators of one size and one configuration fed the same base regressor
    (the lateral outputs of the MIMO model, thesis III.B.6: each output its own P), updated as
    one: their theta, P and regressors live in stacked arrays and each step of
    ``MisoEstimator.update`` is one numpy operation over the stack. A stacked matmul runs the
    same BLAS kernel per member as ``ndarray.dot`` and the elementwise steps are the same IEEE
    operations in the same order, so every member ends bit for bit where its own ``update``
    would have put it (tests/test_els.py). Off the common path (a non-finite, tiny or
    unexcited data point, conditional updating, the information-form forgetting, members of
    different sizes or settings) each member runs its own ``update``.

    ``update(ests, x, ys)``: the estimators (ordinary ``MisoEstimator`` objects: the first time
    a set is passed their arrays move into the stack and stay their views), the common base
    regressor ``x`` (each member takes its first ``n_base`` entries) and one output per member.
    """

    def __init__(self) -> None:
        self._members: tuple[MisoEstimator, ...] = ()
        self._fast = False

    def _adopt(self, ests: list[MisoEstimator]) -> None:
        self._members = tuple(ests)
        e0 = ests[0]
        self._fast = (len(ests) > 1 and e0.cfg.forgetting in ("directional", "exponential")
                      and not e0.cfg.conditional
                      and all(e.n == e0.n and e.n_base == e0.n_base and e.cfg == e0.cfg for e in ests))
        if not self._fast:
            return
        nb, n = e0.n_base, e0.n
        self._theta = np.stack([e.theta for e in ests])
        self._P = np.stack([e.P for e in ests])
        self._phi = np.stack([e._phi for e in ests])
        for i, e in enumerate(ests):   # from now on the members' arrays are views of the stack
            e.theta, e.P, e._phi = self._theta[i], self._P[i], self._phi[i]
            e.eps = e._phi[nb:]
            e._bank = self
        self._outer = np.empty((len(ests), n, n))
        self._cfg = e0.cfg
        self._nb = nb

    def update(self, ests: list[MisoEstimator], x: np.ndarray, ys) -> None:
        m = self._members
        if len(ests) != len(m) or any(a is not b or getattr(a, "_bank", None) is not self
                                      for a, b in zip(ests, m)):
            self._adopt(ests)
            m = self._members
        if not self._fast:
            for est, y in zip(ests, ys):
                est.update(x[: est.n_base], y)
            return
        cfg, nb = self._cfg, self._nb
        Phi, P, theta = self._phi, self._P, self._theta
        Phi[:, :nb] = x[:nb]
        y = np.array(ys, dtype=float)
        Pphi = np.matmul(P, Phi[:, :, None])[:, :, 0]
        r = np.matmul(Phi[:, None, :], Pphi[:, :, None])[:, 0, 0]
        e = y - np.matmul(Phi[:, None, :], theta[:, :, None])[:, 0, 0]
        # any non-finite e or r makes the sum non-finite (a finite sum that overflows only
        # sends the point through the members' own updates, which end where the stack would)
        if not (math.isfinite(float(e.sum()) + float(r.sum())) and r.min() >= _R_SMALL):
            for est, yi in zip(ests, ys):
                est.update(x[: est.n_base], yi)
            return
        lam = cfg.lam
        for est, ei in zip(m, e.tolist()):
            est.last_error = ei
            est.resid_var += (1.0 - lam) * (ei * ei - est.resid_var) if est.n_updates else ei * ei - est.resid_var
            est.n_updates += 1
        if cfg.forgetting == "directional":
            theta += Pphi * (e / (1.0 + r))[:, None]
            s = (lam - (1.0 - lam) / r) / (lam * (1.0 + r))
            o = np.multiply(Pphi[:, :, None], Pphi[:, None, :], out=self._outer)
            o *= s[:, None, None]
            P -= o
        else:  # exponential
            den = lam + r
            theta += Pphi * (e / den)[:, None]
            o = np.multiply(Pphi[:, :, None], Pphi[:, None, :], out=self._outer)
            o *= (1.0 / den)[:, None, None]
            P -= o
            P *= 1.0 / lam
        if cfg.nc:
            post = y - np.matmul(Phi[:, None, :], theta[:, :, None])[:, 0, 0]   # eq. 3.38
            Phi[:, nb + 1:] = Phi[:, nb:-1]
            Phi[:, nb] = np.where(np.isfinite(post), post, 0.0)
        due = [est.n_updates % cfg.check_every == 0 for est in m]
        if all(due):
            w = _eigvalsh(P) if np.isfinite(P).all() else None
            for i, est in enumerate(m):
                est.check(w[i] if w is not None else None)
        else:
            for est, d in zip(m, due):
                if d:
                    est.check()
                elif not math.isfinite(est.theta[0] + est.theta[-1]):
                    est._diverged("non-finite estimate")
