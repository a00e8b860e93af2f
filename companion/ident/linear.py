"""Linear algebra of the identified lateral model (Pollard 2003 eq. 4.10; docs/design.md sec. 3-4):
prime-I scaling, the augmented discrete F with the a-priori roll row, the ZOH-equivalent
continuous model, eigenvalues, Nomoto K and T, and the sensor biases from the bias terms
(sec. V.E.2). Used by the snapshot (companion.ident.model) and the convergence tracker.
"""

from __future__ import annotations

import math

import numpy as np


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
    snapshot runs at 1 Hz and 6 simulated hours must run fast). Falls back to the matrix
    logarithm of that 6x6 (``real_logm``) when V is ill-conditioned (nearly defective F, as a
    young model's), and to Euler when the logarithm is not real."""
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
    M = np.eye(n + 2)
    M[:n, :n] = F
    M[:n, n] = G
    M[:n, n + 1] = E
    try:
        Lm = real_logm(M)
        if not np.all(np.isfinite(Lm)) or np.abs(np.imag(Lm)).max() > 1e-6 * max(1.0, np.abs(Lm).max()):
            raise ValueError("complex logarithm")
        Lm = np.real(Lm) / tau
        return Lm[:n, :n], Lm[:n, n], Lm[:n, n + 1]
    except (ValueError, np.linalg.LinAlgError):
        return (F - np.eye(n)) / tau, G / tau, E / tau


def _sqrtm_db(A: np.ndarray) -> np.ndarray:
    """Principal square root by the Denman-Beavers iteration (Higham 2008, eq. 6.15)."""
    Y, Z = A, np.eye(A.shape[0])
    for _ in range(100):
        Y1 = 0.5 * (Y + np.linalg.inv(Z))
        Z = 0.5 * (Z + np.linalg.inv(Y))
        if np.abs(Y1 - Y).max() <= 1e-15 * max(1.0, float(np.abs(Y1).max())):
            return Y1
        Y = Y1
    raise ValueError("no real matrix square root (the iteration does not converge)")


def real_logm(M: np.ndarray) -> np.ndarray:
    """Principal logarithm of a real matrix with no eigenvalue on the closed negative real
    axis, defective or not, by inverse scaling and squaring (Higham, Functions of Matrices, 2008,
    ch. 11): square roots until ||X - I||_1 <= 0.25, then log X = 2 atanh(Z), Z = (X - I)(X +
    I)^-1, summed as its series (||Z|| <= 1/7), times 2^k. numpy only: scipy.linalg (logm) would
    cost a companion computer ~37 MB of memory for this fallback. ValueError when there is no
    real logarithm, LinAlgError for a singular M."""
    n = M.shape[0]
    eye = np.eye(n)
    X = np.array(M, dtype=float)
    k = 0
    while np.abs(X - eye).sum(axis=0).max() > 0.25:
        if k >= 60 or not np.all(np.isfinite(X)):
            raise ValueError("no real matrix logarithm")
        X = _sqrtm_db(X)
        k += 1
    Z = np.linalg.solve(X + eye, X - eye)    # (X + I)^-1 (X - I): they commute
    Z2 = Z @ Z
    term = Z
    L = Z.copy()
    for j in range(1, 60):
        term = term @ Z2
        add = term / (2 * j + 1)
        L += add
        if np.abs(add).max() <= 1e-18 * max(1.0, float(np.abs(L).max())):
            break
    return (2.0 * 2.0 ** k) * L


try:  # numpy's eigvals kernel without the wrapper's checks (the convergence tracker runs it at 1 Hz)
    from numpy.linalg import _umath_linalg

    def _eigvals(F: np.ndarray) -> np.ndarray:
        """The eigenvalues of real F as complex, those of ``np.linalg.eigvals(F).astype(complex)``
        (the same LAPACK kernel); a non-finite result goes through numpy, which raises as before."""
        w = _umath_linalg.eigvals(F, signature="d->D") if F.dtype == np.float64 and F.ndim == 2 else None
        if w is None or not np.isfinite(w).all():
            return np.linalg.eigvals(F).astype(complex)
        # numpy returns real eigenvalues as real: their imaginary parts become +0 (never -0)
        return w if w.imag.any() else w.real.astype(complex)
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    def _eigvals(F: np.ndarray) -> np.ndarray:
        return np.linalg.eigvals(F).astype(complex)


def discrete_eigenvalues(F: np.ndarray, tau: float, U_mps: float, L_m: float, mu=None) -> np.ndarray:
    """Continuous dimensional eigenvalues log(mu)/tau * U/L of discrete F (eq. 4.10), sorted
    (``mu``: the eigenvalues of F if already known)."""
    mu = _eigvals(F) if mu is None else np.asarray(mu).astype(complex)
    mu[mu == 0] = 1e-300
    return np.sort_complex(np.log(mu) / tau * (U_mps / L_m))


def nomoto_KT(A: np.ndarray, B: np.ndarray, r_index: int) -> tuple[float, float]:
    """Nomoto gain K (1/s) and equivalent time constant T (s) of r/delta for continuous A, B:
    K = G(0) = -c A^-1 B, T = T1 + T2 - T3 = -G'(0)/G(0) = -(c A^-2 B)/(c A^-1 B)."""
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        return math.nan, math.nan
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
    if rows.sum() == 0 or not (np.all(np.isfinite(B_p)) and np.all(np.isfinite(e0_p))
                               and (A_phi_p is None or np.all(np.isfinite(A_phi_p)))):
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

