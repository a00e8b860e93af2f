"""Nonlinear 4-DOF containership (Son & Nomoto 1982), as MSS ``container.m``.

State order exactly as container.m (docs/containership.md sec. 1.1)::

    x = [u v r x y psi p phi delta n]          (single rudder / shaft, 10 states)
    x = [u v r x y psi p phi delta n delta2 n2] (twin rudder / twin shaft, 12 states)

u, v in m/s, r, p in rad/s, x, y (north, east) in m, angles in rad, n in rpm. Inputs are the
commanded rudder (rad) and shaft speed (rpm). Equations: docs/containership.md sec. 1.5; the
propeller inflow uses the post-2022 ``u'`` factor (sec. 1.5; the pre-2022 ``cos v'`` differs
by <= 2 cm over the reference runs).

Extensions beyond container.m (all zero / off by default, so the stock model is exact):

* the rudder angle limit is a parameter (stock 10 deg; the thesis needs 20 deg);
* a constant current (NED, m/s) is added to the position kinematics;
* nondimensional disturbance moments ``tau_K``, ``tau_N`` are added to K' and N' (wave model,
  sim_bridge.sim.environment);
* twin rudder / twin shaft: each rudder has half the rudder area and sits behind its own
  propeller, each shaft gives half the thrust (same commands, so with equal states the
  forces equal the single-screw ship's).

Written as scalar ``math`` code with precomputed constants: the simulator calls it 4x per
RK4 step and must run >= 500x real time.
"""

from __future__ import annotations

import math

# --- main particulars (docs/containership.md sec. 1.3) ---
L = 175.0
RHO = 1025.0
G = 9.81
NABLA = 21222.0
AR = 33.0376
DELTA_AR = 1.8219           # rudder aspect ratio Lambda
D = 6.533
GM = 0.3 / L                # nondimensional metacentric height
T_DED = 0.175               # thrust deduction t
N_MAX_RPM = 160.0
RUDDER_LIMIT_DEG = 10.0     # stock delta_max
RUDDER_RATE_DPS = 5.0       # stock Ddelta_max

# --- nondimensional mass and inertia (sec. 1.4) ---
m, mx, my = 0.00792, 0.000238, 0.007049
Ix, Iz, Jx, Jz = 0.0000176, 0.000456, 0.0000034, 0.000419
alphay, lx, ly = 0.05, 0.0313, 0.0313

Xuu, Xvr, Xrr, Xphiphi, Xvv = -0.0004226, -0.00311, 0.00020, -0.00020, -0.00386

Yv, Yr, Yp, Yphi = -0.0116, 0.00242, 0.0, -0.000063
Yvvv, Yrrr, Yvvr, Yvrr = -0.109, 0.00177, 0.0214, -0.0405
Yvvphi, Yvphiphi, Yrrphi, Yrphiphi = 0.04605, 0.00304, 0.009325, -0.001368

Kv, Kr, Kp, Kphi = 0.0003026, -0.000063, -0.0000075, -0.000021
Kvvv, Krrr, Kvvr, Kvrr = 0.002843, -0.0000462, -0.000588, 0.0010565
Kvvphi, Kvphiphi, Krrphi, Krphiphi = -0.0012012, -0.0000793, -0.000243, 0.00003569

Nv, Nr, Np, Nphi = -0.0038545, -0.00222, 0.000213, -0.0001424
Nvvv, Nrrr, Nvvr, Nvrr = 0.001492, -0.00229, -0.0424, 0.00156
Nvvphi, Nvphiphi, Nrrphi, Nrphiphi = -0.019058, -0.0053766, -0.0038592, 0.0024195

kk, epsilon, xR, wp, tau, xp, cpv, cpr, ga = 0.631, 0.921, -0.5, 0.184, 1.09, -0.526, 0.0, 0.0, 0.088
cRr, cRrrr, cRrrv, cRX, aH, zR, xH = -0.156, -0.275, 1.96, 0.71, 0.237, 0.033, -0.48

# --- derived constants (precomputed once) ---
m11 = m + mx
m22 = m + my
m32 = -my * ly
m42 = my * alphay
m33 = Ix + Jx
m44 = Iz + Jz
DET_M = m22 * m33 * m44 - m32 * m32 * m44 - m42 * m42 * m33
_WGM = 2.0 * G * NABLA / (L * L) * GM        # W' GM' U^2 (sec. 1.5)
_CT = 2.0 * D ** 4 / (L * L)                 # T' U^2 / (K_T n|n|)
_CFN = -(6.13 * DELTA_AR / (DELTA_AR + 2.25)) * (AR / (L * L))
_C8 = 8.0 * kk / math.pi
_MXY = m + my
_MXX = m + mx
_MXLX = mx * lx
_ZRF = (1.0 + aH) * zR
_YRF = 1.0 + aH
_NRF = xR + aH * xH
_N_MAX_RPS = N_MAX_RPM / 60.0
_ONE_WP = 1.0 - wp


class ShipStoppedError(ValueError):
    """container.m is undefined at zero speed or a stopped shaft (it divides by U and n)."""


def _stopped(U: float, n_rpm: float) -> ShipStoppedError:
    return ShipStoppedError(
        f"containership model undefined: speed U={U:.4g} m/s, shaft n={n_rpm:.4g} rpm "
        "(container.m needs U > 0 and n > 0); keep the shaft command above 0 rpm")


def _actuators(delta: float, delta_c: float, n_rpm: float, n_c_rpm: float,
               dmax: float, ddmax: float) -> tuple[float, float]:
    """Rudder servo and shaft dynamics (sec. 1.2): (delta_dot rad/s, n_dot rpm/s)."""
    if delta_c >= dmax:
        delta_c = dmax
    elif delta_c <= -dmax:
        delta_c = -dmax
    dd = delta_c - delta
    if dd >= ddmax:
        dd = ddmax
    elif dd <= -ddmax:
        dd = -ddmax
    nc = n_c_rpm / 60.0
    if nc >= _N_MAX_RPS:
        nc = _N_MAX_RPS
    elif nc <= -_N_MAX_RPS:
        nc = -_N_MAX_RPS
    ns = n_rpm / 60.0
    tm = 5.65 / ns if ns > 0.3 else 18.83
    return dd, (nc - ns) / tm * 60.0


def _hull(u, v, r, p, phi, U2, T, FNs, FNc, uu, vv, rr, pp, psi, cur_n, cur_e,
          tau_K, tau_N) -> list[float]:
    """Hull forces, mass matrix and kinematics (sec. 1.5): the first 8 derivatives
    [u v r x y psi p phi], from the prime states, thrust T' and the rudder normal-force terms
    sum F_N sin(delta) and sum F_N cos(delta). Shared by single and twin screw."""
    v2 = v * v
    r2 = r * r
    ph2 = phi * phi
    vr = v * r
    X = (Xuu * u * u + (1.0 - T_DED) * T + Xvr * vr + Xvv * v2 + Xrr * r2 + Xphiphi * ph2
         + cRX * FNs + _MXY * vr)
    v3, r3, v2r, vr2 = v2 * v, r2 * r, v2 * r, v * r2
    v2p, vp2, r2p, rp2 = v2 * phi, v * ph2, r2 * phi, r * ph2
    ur = u * r
    Y = (Yv * v + Yr * r + Yp * p + Yphi * phi + Yvvv * v3 + Yrrr * r3 + Yvvr * v2r + Yvrr * vr2
         + Yvvphi * v2p + Yvphiphi * vp2 + Yrrphi * r2p + Yrphiphi * rp2 + _YRF * FNc - _MXX * ur)
    K = (Kv * v + Kr * r + Kp * p + Kphi * phi + Kvvv * v3 + Krrr * r3 + Kvvr * v2r + Kvrr * vr2
         + Kvvphi * v2p + Kvphiphi * vp2 + Krrphi * r2p + Krphiphi * rp2 - _ZRF * FNc + _MXLX * ur
         - _WGM / U2 * phi + tau_K)
    N = (Nv * v + Nr * r + Np * p + Nphi * phi + Nvvv * v3 + Nrrr * r3 + Nvvr * v2r + Nvrr * vr2
         + Nvvphi * v2p + Nvphiphi * vp2 + Nrrphi * r2p + Nrphiphi * rp2 + _NRF * FNc + tau_N)

    s1 = U2 / L
    s2 = s1 / L
    cps, sps, cph = math.cos(psi), math.sin(psi), math.cos(phi)
    vc = vv * cph
    return [
        X * s1 / m11,
        -((-m33 * m44 * Y + m32 * m44 * K + m42 * m33 * N) / DET_M) * s1,
        ((-m42 * m33 * Y + m32 * m42 * K + N * m22 * m33 - N * m32 * m32) / DET_M) * s2,
        cps * uu - sps * vc + cur_n,
        sps * uu + cps * vc + cur_e,
        cph * rr,
        ((-m32 * m44 * Y + K * m22 * m44 - K * m42 * m42 + m32 * m42 * N) / DET_M) * s2,
        pp,
    ]


def xdot(x, delta_c: float, n_c_rpm: float, dmax: float, ddmax: float,
         cur_n: float = 0.0, cur_e: float = 0.0, tau_K: float = 0.0,
         tau_N: float = 0.0) -> list[float]:
    """container.m state derivative (sec. 1.5), single rudder and shaft.

    ``dmax``/``ddmax``: rudder angle (rad) and rate (rad/s) limits. ``cur_n``/``cur_e``: current
    (m/s) added to dx/dt, dy/dt. ``tau_K``/``tau_N``: nondimensional disturbance moments.
    """
    uu, vv, rr, _x, _y, psi, pp, phi, delta, n_rpm = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9]
    U2 = uu * uu + vv * vv
    if U2 <= 0.0 or n_rpm <= 0.0:
        raise _stopped(math.sqrt(U2), n_rpm)
    U = math.sqrt(U2)
    u = uu / U
    v = vv / U
    r = rr * L / U
    p = pp * L / U
    ns = n_rpm / 60.0

    dd, ndot = _actuators(delta, delta_c, n_rpm, n_c_rpm, dmax, ddmax)

    vR = ga * v + cRr * r + cRrrr * r * r * r + cRrrv * r * r * v
    vxr = v + xp * r
    uP = u * (_ONE_WP + tau * (vxr * vxr + cpv * v + cpr * r))
    J = uP * U / (ns * D)
    KT = 0.527 - 0.455 * J
    uR = uP * epsilon * math.sqrt(1.0 + _C8 * KT / (J * J))
    alphaR = delta + math.atan(vR / uR)
    FN = _CFN * (uR * uR + vR * vR) * math.sin(alphaR)
    T = _CT * KT * ns * abs(ns) / U2
    FNc = FN * math.cos(delta)

    return _hull(u, v, r, p, phi, U2, T, FN * math.sin(delta), FNc, uu, vv, rr, pp, psi,
                 cur_n, cur_e, tau_K, tau_N) + [dd, ndot]


def xdot_twin(x, delta_c: float, n_c_rpm: float, dmax: float, ddmax: float,
              cur_n: float = 0.0, cur_e: float = 0.0, tau_K: float = 0.0,
              tau_N: float = 0.0) -> list[float]:
    """Twin rudder / twin shaft variant (12 states, rudder 2 and shaft 2 appended).

    Each rudder: half the rudder area, inflow from its own propeller; each shaft: half the
    thrust. Same hull as :func:`xdot`.
    """
    uu, vv, rr, _x, _y, psi, pp, phi = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    d1, n1, d2, n2 = x[8], x[9], x[10], x[11]
    U2 = uu * uu + vv * vv
    if U2 <= 0.0 or n1 <= 0.0 or n2 <= 0.0:
        raise _stopped(math.sqrt(U2), min(n1, n2))
    U = math.sqrt(U2)
    u = uu / U
    v = vv / U
    r = rr * L / U
    p = pp * L / U

    dd1, ndot1 = _actuators(d1, delta_c, n1, n_c_rpm, dmax, ddmax)
    dd2, ndot2 = _actuators(d2, delta_c, n2, n_c_rpm, dmax, ddmax)

    vR = ga * v + cRr * r + cRrrr * r * r * r + cRrrv * r * r * v
    vxr = v + xp * r
    uP = u * (_ONE_WP + tau * (vxr * vxr + cpv * v + cpr * r))
    T = 0.0
    FNs = 0.0   # sum F_N sin(delta_i)
    FNc = 0.0   # sum F_N cos(delta_i)
    for ns_rpm, delta in ((n1, d1), (n2, d2)):
        ns = ns_rpm / 60.0
        J = uP * U / (ns * D)
        KT = 0.527 - 0.455 * J
        uR = uP * epsilon * math.sqrt(1.0 + _C8 * KT / (J * J))
        FN = 0.5 * _CFN * (uR * uR + vR * vR) * math.sin(delta + math.atan(vR / uR))
        T += 0.5 * _CT * KT * ns * abs(ns) / U2
        FNs += FN * math.sin(delta)
        FNc += FN * math.cos(delta)

    return _hull(u, v, r, p, phi, U2, T, FNs, FNc, uu, vv, rr, pp, psi, cur_n, cur_e,
                 tau_K, tau_N) + [dd1, ndot1, dd2, ndot2]


def steady_n_rpm(u_mps: float) -> float:
    """Shaft speed (rpm) whose straight-line equilibrium is surge ``u_mps`` (du/dt = 0 at
    v = r = 0, u' = 1): solves Xuu + (1-t) T' = 0 for n (sec. 1.5; 66.8523 rpm at 7 m/s)."""
    # Xuu + (1-t) CT KT ns^2 / U^2 = 0 with KT = 0.527 - 0.455 J, J = (1-wp) U/(ns D):
    # quadratic in ns: (1-t) CT (0.527 ns^2 - 0.455 (1-wp) U ns / D) + Xuu U^2 = 0
    a = (1.0 - T_DED) * _CT * 0.527
    b = -(1.0 - T_DED) * _CT * 0.455 * _ONE_WP * u_mps / D
    c = Xuu * u_mps * u_mps
    ns = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return ns * 60.0
