"""KVLCC2 VLCC by the MMG standard method (Yasukawa & Yoshimura 2015, J Mar Sci Technol
20:37-52, "Introduction of MMG standard method for ship maneuvering predictions").

3-DOF (surge, sway, yaw) at the midship origin, full scale (L_pp 320 m, B 58 m, d 20.8 m,
displacement 312 600 m^3, x_G 11.2 m, D_P 9.86 m, A_R 112.5 m^2, H_R 15.80 m), with the
paper's model-test coefficients (its tables 3-5): hull derivatives, propeller open-water
K_T(J), wake change in manoeuvring (C_1, C_2), rudder and hull-rudder interaction. No roll:
the ship heels a fraction of a degree in a turn, and the model has no roll equation, so
p = phi = 0 (docs/simulator.md).

State in the simulator's common order ``[u v r x y psi p phi delta n]`` (v = sway velocity at
midship, n in rpm). Extensions beyond the paper (it holds n constant): the rudder servo is
rate limited (paper: 15.8 deg/s at its 7 m model = 2.34 deg/s full scale) and the shaft
follows its order with the container.m engine lag (Son & Nomoto 1982) so an RPM change can be
simulated; a current is added to the kinematics and a nondimensional yaw moment tau_N (wave
model) to N'_H.
"""

from __future__ import annotations

import math

# --- principal particulars (full scale, paper table 1) ---
L = 320.0
B = 58.0
DRAFT = 20.8
NABLA = 312600.0
X_G = 11.2
D_P = 9.86
A_R = 112.5
H_R = 15.80
U0_MPS = 15.5 * 1852.0 / 3600.0     # service speed 15.5 kn (paper's full-scale case)
RHO = 1025.0

# --- nondimensional mass (by 0.5 rho L^2 d), inertia (by 0.5 rho L^4 d), table 3 ---
M_ND = NABLA / (0.5 * L * L * DRAFT)
XG_ND = X_G / L
IZG_ND = M_ND * 0.25 ** 2            # radius of gyration k_zz = 0.25 L
MX_ND, MY_ND, JZ_ND = 0.022, 0.223, 0.011

# --- hull derivatives (table 4) ---
R0 = 0.022
Xvv, Xvr, Xrr, Xvvvv = -0.040, 0.002, 0.011, 0.771
Yv, Yr, Yvvv, Yvvr, Yvrr, Yrrr = -0.315, 0.083, -1.607, 0.379, -0.391, 0.008
Nv, Nr, Nvvv, Nvvr, Nvrr, Nrrr = -0.137, -0.049, -0.030, -0.294, 0.055, -0.013

# --- propeller (table 5) ---
T_P, W_P0 = 0.220, 0.40
K0, K1, K2 = 0.2931, -0.2753, -0.1385
XP_ND = -0.48
C1, C2_POS, C2_NEG = 2.0, 1.6, 1.1

# --- rudder and interaction (table 5) ---
T_R, A_H, XH_ND = 0.387, 0.312, -0.464
XR_ND = -0.5
EPS, KAPPA, LR_ND = 1.09, 0.50, -0.710
GAMMA_NEG, GAMMA_POS = 0.395, 0.640  # beta_R < 0 / > 0
F_ALPHA = 2.747
ETA = D_P / H_R

RUDDER_LIMIT_DEG = 35.0
RUDDER_RATE_DPS = 15.8 / math.sqrt(L / 7.0)   # 15.8 deg/s at the 7 m model, Froude scaled

# --- derived constants (dimensional, SI) ---
_Q = 0.5 * RHO * L * DRAFT          # force scale / U^2
_QN = _Q * L                        # moment scale / U^2
_m = M_ND * _Q * L                  # = rho * nabla
_mx = MX_ND * _Q * L
_my = MY_ND * _Q * L
_Jz = JZ_ND * 0.5 * RHO * L ** 4 * DRAFT
_IzG = IZG_ND * 0.5 * RHO * L ** 4 * DRAFT
_xG = X_G
_A = _m + _my                       # sway row: A v' + C r' = Y - (m+mx) u r
_Cc = _xG * _m
_Dz = _IzG + _xG * _xG * _m + _Jz   # yaw row: C v' + D r' = N - xG m u r
_DET = _A * _Dz - _Cc * _Cc
_XR = XR_ND * L
_XH = XH_ND * L
_RUDDER_N = 0.5 * RHO * A_R * F_ALPHA


class ShipStoppedError(ValueError):
    """The MMG model divides by U and needs a turning shaft."""


def _kt(J: float) -> float:
    return K0 + K1 * J + K2 * J * J


def thrust_n(u: float, beta_p: float, n_rps: float) -> tuple[float, float, float, float]:
    """(thrust N, J, K_T, 1 - w_P) of the propeller at surge ``u``, inflow angle ``beta_p``."""
    c2 = C2_POS if beta_p > 0.0 else C2_NEG
    one_wp = (1.0 - W_P0) * (1.0 + (1.0 - math.exp(-C1 * abs(beta_p))) * (c2 - 1.0))
    J = u * one_wp / (n_rps * D_P)
    kt = _kt(J)
    return (1.0 - T_P) * RHO * n_rps * n_rps * D_P ** 4 * kt, J, kt, one_wp


def xdot(x, delta_c: float, n_c_rpm: float, dmax: float, ddmax: float,
         cur_n: float = 0.0, cur_e: float = 0.0, tau_K: float = 0.0,
         tau_N: float = 0.0) -> list[float]:
    """MMG state derivative (paper eqs. 4-14), common simulator state order."""
    u, vm, r, psi, delta, n_rpm = x[0], x[1], x[2], x[5], x[8], x[9]
    U2 = u * u + vm * vm
    if U2 <= 0.0 or n_rpm <= 0.0:
        raise ShipStoppedError(f"KVLCC2 MMG model undefined: U={math.sqrt(U2):.4g} m/s, n={n_rpm:.4g} rpm "
                               "(needs way on and a turning shaft)")
    U = math.sqrt(U2)
    beta = math.atan2(-vm, u)
    v_nd = vm / U
    r_nd = r * L / U
    ns = n_rpm / 60.0

    # hull (eq. 8)
    XH = _Q * U2 * (-R0 + Xvv * v_nd * v_nd + Xvr * v_nd * r_nd + Xrr * r_nd * r_nd + Xvvvv * v_nd ** 4)
    YH = _Q * U2 * (Yv * v_nd + Yr * r_nd + Yvvv * v_nd ** 3 + Yvvr * v_nd * v_nd * r_nd
                    + Yvrr * v_nd * r_nd * r_nd + Yrrr * r_nd ** 3)
    NH = _QN * U2 * (Nv * v_nd + Nr * r_nd + Nvvv * v_nd ** 3 + Nvvr * v_nd * v_nd * r_nd
                     + Nvrr * v_nd * r_nd * r_nd + Nrrr * r_nd ** 3 + tau_N)

    # propeller (eqs. 9-11)
    beta_p = beta - XP_ND * r_nd
    XP, J, kt, one_wp = thrust_n(u, beta_p, ns)

    # rudder (eqs. 12-14)
    beta_r = beta - LR_ND * r_nd
    gamma = GAMMA_POS if beta_r > 0.0 else GAMMA_NEG
    vR = U * gamma * beta_r
    if J > 0.0:
        core = 1.0 + 8.0 * kt / (math.pi * J * J)
        sq = math.sqrt(core) if core > 0.0 else 0.0
        uR = EPS * u * one_wp * math.sqrt(ETA * (1.0 + KAPPA * (sq - 1.0)) ** 2 + (1.0 - ETA))
    else:  # at rest in the water (J = 0): slipstream only
        uR = EPS * math.sqrt(ETA * KAPPA ** 2 * 8.0 * K0 * ns * ns * D_P ** 2 / math.pi)
    alpha = delta - math.atan2(vR, uR)
    FN = _RUDDER_N * (uR * uR + vR * vR) * math.sin(alpha)
    sd, cd = math.sin(delta), math.cos(delta)
    XR = -(1.0 - T_R) * FN * sd
    YR = -(1.0 + A_H) * FN * cd
    NR = -(_XR + A_H * _XH) * FN * cd

    X = XH + XR + XP
    Y = YH + YR
    N = NH + NR
    # equations of motion at midship (eq. 4)
    udot = (X + (_m + _my) * vm * r + _xG * _m * r * r) / (_m + _mx)
    fy = Y - (_m + _mx) * u * r
    fn = N - _xG * _m * u * r
    vdot = (_Dz * fy - _Cc * fn) / _DET
    rdot = (_A * fn - _Cc * fy) / _DET

    # actuators: rate-limited rudder, engine lag as container.m
    dc = max(-dmax, min(dmax, delta_c))
    dd = max(-ddmax, min(ddmax, dc - delta))
    tm = 5.65 / ns if ns > 0.3 else 18.83
    ndot = (n_c_rpm / 60.0 - ns) / tm * 60.0

    cps, sps = math.cos(psi), math.sin(psi)
    return [udot, vdot, rdot, cps * u - sps * vm + cur_n, sps * u + cps * vm + cur_e, r,
            0.0, 0.0, dd, ndot]


def steady_n_rpm(u_mps: float) -> float:
    """Shaft speed whose straight-line equilibrium is ``u_mps`` (R0 = thrust, beta = 0)."""
    # (1 - t_P) rho D^4 (K0 n^2 + K1 a n + K2 a^2) = R0 q u^2,  a = (1 - w_P0) u / D_P
    a = (1.0 - W_P0) * u_mps / D_P
    c = (1.0 - T_P) * RHO * D_P ** 4
    A, Bq, Cq = c * K0, c * K1 * a, c * K2 * a * a - R0 * _Q * u_mps * u_mps
    ns = (-Bq + math.sqrt(Bq * Bq - 4.0 * A * Cq)) / (2.0 * A)
    return ns * 60.0
