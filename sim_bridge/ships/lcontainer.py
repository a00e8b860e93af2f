"""Linear sway-roll-yaw containership at U0, as MSS ``Lcontainer.m`` (docs/containership.md sec. 2).

State (9, this order): ``[u v r x y psi p phi delta]``; no shaft state, du/dt = 0 (u stays
U0). With nu = [v r p], eta = [y psi phi] and T = diag(1, 1/L, 1/L)::

    (T M T^-1) nu_dot + (U/L)(T N T^-1) nu + (U/L)^2 (T G T^-1) eta = (U^2/L) T b delta

where U = sqrt(U0^2 + v^2). Kinematics use U0 as surge speed. The rudder servo is the
container.m one. Extensions (off by default): current in the kinematics and nondimensional
disturbance moments tau_K, tau_N added to the roll and yaw rows of the right-hand side
(the same prime-system moments the nonlinear model takes).
"""

from __future__ import annotations

import math

from sim_bridge.ships.containership import L, _actuators

# Rows: sway, yaw, roll; columns v, r, p (G: y, psi, phi) - docs/containership.md sec. 2.
M = ((0.01497, 0.0003525, -0.0002205),
     (0.0003525, 0.000875, 0.0),
     (-0.0002205, 0.0, 0.0000210))
N = ((0.012035, 0.00522, 0.0),
     (0.0038436, 0.00243, -0.000213),
     (-0.000314, 0.0000692, 0.0000075))
G_PHI = (0.0000704, 0.0001468, 0.0004966)   # only the phi column of G is nonzero
B = (-0.002578, 0.00126, 0.0000855)

_T = (1.0, 1.0 / L, 1.0 / L)


def _inv3(a):
    (a11, a12, a13), (a21, a22, a23), (a31, a32, a33) = a
    c11 = a22 * a33 - a23 * a32
    c12 = a23 * a31 - a21 * a33
    c13 = a21 * a32 - a22 * a31
    det = a11 * c11 + a12 * c12 + a13 * c13
    return ((c11 / det, (a13 * a32 - a12 * a33) / det, (a12 * a23 - a13 * a22) / det),
            (c12 / det, (a11 * a33 - a13 * a31) / det, (a13 * a21 - a11 * a23) / det),
            (c13 / det, (a12 * a31 - a11 * a32) / det, (a11 * a22 - a12 * a21) / det))


# Transformed matrices (precomputed): TMT^-1, TNT^-1, TG T^-1 phi column, T b.
_MT = tuple(tuple(_T[i] * M[i][j] / _T[j] for j in range(3)) for i in range(3))
_MI = _inv3(_MT)
_NT = tuple(tuple(_T[i] * N[i][j] / _T[j] for j in range(3)) for i in range(3))
_GT = tuple(_T[i] * G_PHI[i] / _T[2] for i in range(3))
_BT = tuple(_T[i] * B[i] for i in range(3))
(_n11, _n12, _n13), (_n21, _n22, _n23), (_n31, _n32, _n33) = _NT
(_i11, _i12, _i13), (_i21, _i22, _i23), (_i31, _i32, _i33) = _MI
_g1, _g2, _g3 = _GT
_b1, _b2, _b3 = _BT


def xdot(x, delta_c: float, n_c_rpm: float, dmax: float, ddmax: float,
         cur_n: float = 0.0, cur_e: float = 0.0, tau_K: float = 0.0,
         tau_N: float = 0.0, u0_mps: float = 7.0) -> list[float]:
    """Lcontainer.m state derivative. ``n_c_rpm`` is ignored (no shaft); same call signature
    as :func:`sim_bridge.ships.containership.xdot` so the simulator can swap models."""
    vv, rr, psi, pp, phi, delta = x[1], x[2], x[5], x[6], x[7], x[8]
    U = math.sqrt(u0_mps * u0_mps + vv * vv)
    dd, _ = _actuators(delta, delta_c, 1.0, 1.0, dmax, ddmax)
    a = U / L
    a2 = a * a
    s = U * U / L
    # Disturbances enter like prime-system moments on the yaw (row 2) and roll (row 3)
    # rows; those rows carry T_i = 1/L, matching how b delta is scaled.
    f1 = s * _b1 * delta - a * (_n11 * vv + _n12 * rr + _n13 * pp) - a2 * _g1 * phi
    f2 = s * (_b2 * delta + tau_N / L) - a * (_n21 * vv + _n22 * rr + _n23 * pp) - a2 * _g2 * phi
    f3 = s * (_b3 * delta + tau_K / L) - a * (_n31 * vv + _n32 * rr + _n33 * pp) - a2 * _g3 * phi
    cps, sps, cph = math.cos(psi), math.sin(psi), math.cos(phi)
    vc = vv * cph
    return [
        0.0,
        _i11 * f1 + _i12 * f2 + _i13 * f3,
        _i21 * f1 + _i22 * f2 + _i23 * f3,
        cps * u0_mps - sps * vc + cur_n,
        sps * u0_mps + cps * vc + cur_e,
        cph * rr,
        _i31 * f1 + _i32 * f2 + _i33 * f3,
        pp,
        dd,
    ]
