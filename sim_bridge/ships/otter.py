"""Otter USV (Maritime Robotics), after Fossen's MSS ``otter.m`` / Python Vehicle Simulator
``otter.py`` (MIT licence; Fossen 2021, Handbook of Marine Craft Hydrodynamics and Motion
Control, 2nd ed.): a 2 m catamaran steered by two propellers, no rudder.

6-DOF (surge, sway, heave, roll, pitch, yaw) with the source's data: 55 kg hull + 25 kg
payload, two pontoons (beam 0.25 m, 0.395 m off the centreline), rigid-body and added-mass
Coriolis (Munk yaw moment dropped, as the source), linear damping (surge from the top speed
6 kn at full thrust, yaw time constant 1 s, relative damping in heave/roll/pitch), nonlinear
yaw damping, strip-theory cross-flow drag (Hoerner), hydrostatic restoring, trim moment
280 N m (its settled ballast value), bollard-pull propeller curves (positive / negative), and
first-order propeller dynamics (T_n = 1 s).

State in the simulator's common order with the extra DOF appended::

    [u v r north east psi p phi delta(0) n_stbd delta2(0) n_port w q z theta]

(shaft 1 = starboard = right propeller, shaft 2 = port = left, as NMEA RPM numbers them; the
two rudder slots stay 0). Inputs: the simulator's (steering order, throttle order). As an
ArduPilot skid-steer boat mixes them, the port/stbd propeller orders are
``n_c +- s * n_max`` with s = steering order / steering limit in [-1, 1] (positive = turn to
starboard: port propeller faster), clipped to the propeller limits. The current is added to
the kinematics (velocities are through the water).
"""

from __future__ import annotations

import math

import numpy as np

G = 9.81
RHO = 1025.0
RHO_CF = 1026.0          # the source's cross-flow-drag density
L = 2.0
B = 1.08
M_HULL, M_PAYLOAD = 55.0, 25.0
M_TOTAL = M_HULL + M_PAYLOAD
T_N = 1.0                # propeller time constant (s)
B_PONT, Y_PONT, CW_PONT, CB_PONT = 0.25, 0.395, 0.75, 0.4
U_MAX = 6 * 0.5144       # top speed at full thrust (m/s)
T_YAW = 1.0
K_POS = 0.02216 / 2      # bollard pull coefficients, one propeller (N s^2 / rad^2)
K_NEG = 0.01289 / 2
N_MAX_RADPS = math.sqrt((0.5 * 24.4 * G) / K_POS)
N_MIN_RADPS = -math.sqrt((0.5 * 13.6 * G) / K_NEG)
RPM_PER_RADPS = 60.0 / (2.0 * math.pi)
N_MAX_RPM = N_MAX_RADPS * RPM_PER_RADPS
N_MIN_RPM = N_MIN_RADPS * RPM_PER_RADPS
TRIM_MOMENT = 280.0


def _S(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _H(r):
    h = np.eye(6)
    h[0:3, 3:6] = _S(r).T
    return h


def _hoerner(b: float, t: float) -> float:
    x = (0.0109, 0.1766, 0.3530, 0.4519, 0.4728, 0.4929, 0.4933, 0.5585, 0.6464, 0.8336,
         0.9880, 1.3081, 1.6392, 1.8600, 2.3129, 2.6000, 3.0088, 3.4508, 3.7379, 4.0031)
    y = (1.9661, 1.9657, 1.8976, 1.7872, 1.5837, 1.2786, 1.2108, 1.0836, 0.9986, 0.8796,
         0.8284, 0.7599, 0.6914, 0.6571, 0.6307, 0.5962, 0.5868, 0.5859, 0.5599, 0.5593)
    return float(np.interp(b / (2.0 * t), x, y))


# --- mass, restoring and damping (otter.py constructor) ---
_rp = np.array([0.0, 0.0, -0.35])
_rg = (M_HULL * np.array([0.2, 0.0, -0.2]) + M_PAYLOAD * _rp) / M_TOTAL
_Srg, _Srp = _S(_rg), _S(_rp)
_Hrg = _H(_rg)
_Ig = (M_HULL * np.diag([(0.4 * B) ** 2, (0.25 * L) ** 2, (0.25 * L) ** 2])
       - M_HULL * _Srg @ _Srg - M_PAYLOAD * _Srp @ _Srp)
_MRB_CG = np.zeros((6, 6))
_MRB_CG[0:3, 0:3] = M_TOTAL * np.eye(3)
_MRB_CG[3:6, 3:6] = _Ig
_MRB = _Hrg.T @ _MRB_CG @ _Hrg
_MA = -np.diag([-0.1 * M_HULL, -1.5 * M_HULL, -1.0 * M_HULL, -0.2 * _Ig[0, 0], -0.8 * _Ig[1, 1],
                -1.7 * _Ig[2, 2]])
_M = _MRB + _MA
_MINV = np.linalg.inv(_M)

_nabla = M_TOTAL / RHO
DRAFT = _nabla / (2 * CB_PONT * B_PONT * L)
_Aw = CW_PONT * L * B_PONT
_IT = (2 * (1 / 12) * L * B_PONT ** 3 * (6 * CW_PONT ** 3 / ((1 + CW_PONT) * (1 + 2 * CW_PONT)))
       + 2 * _Aw * Y_PONT ** 2)
_IL = 0.8 * 2 * (1 / 12) * B_PONT * L ** 3
_KB = (1 / 3) * (5 * DRAFT / 2 - 0.5 * _nabla / (L * B_PONT))
_KG = DRAFT - _rg[2]
GM_T = _KB + _IT / _nabla - _KG
GM_L = _KB + _IL / _nabla - _KG
_G33 = RHO * G * 2 * _Aw
_G44 = RHO * G * _nabla * GM_T
_G55 = RHO * G * _nabla * GM_L
_Hcf = _H(np.array([-0.2, 0.0, 0.0]))
_GMAT = _Hcf.T @ np.diag([0.0, 0.0, _G33, _G44, _G55, 0.0]) @ _Hcf
_w3 = math.sqrt(_G33 / _M[2, 2])
_w4 = math.sqrt(_G44 / _M[3, 3])
_w5 = math.sqrt(_G55 / _M[4, 4])
_D = -np.diag([-24.4 * G / U_MAX, 0.0, -2 * 0.3 * _w3 * _M[2, 2], -2 * 0.2 * _w4 * _M[3, 3],
               -2 * 0.4 * _w5 * _M[4, 4], -_M[5, 5] / T_YAW])
_G0 = np.array([0.0, 0.0, 0.0, 0.0, TRIM_MOMENT, 0.0])
_CD2D = _hoerner(B_PONT, DRAFT)
_STRIPS_X = np.array([-L / 2 + i * L / 20 for i in range(21)])
_CF = 0.5 * RHO_CF * DRAFT * _CD2D * (L / 20)
_MA_SYM = 0.5 * (_MA + _MA.T)
_MA11, _MA12, _MA22 = _MA_SYM[0:3, 0:3], _MA_SYM[0:3, 3:6], _MA_SYM[3:6, 3:6]
ROLL_PERIOD_S = 2 * math.pi / _w4


def _thrust(n_radps: float) -> float:
    n = min(N_MAX_RADPS, max(N_MIN_RADPS, n_radps))
    return (K_POS if n > 0.0 else K_NEG) * n * abs(n)


def mix(steer: float, n_c_rpm: float) -> tuple[float, float]:
    """Skid-steer mixing: (port, stbd) propeller orders in rpm from the steering fraction
    ``steer`` in [-1, 1] (+ = turn to starboard) and the throttle order."""
    s = max(-1.0, min(1.0, steer)) * N_MAX_RPM
    lo, hi = N_MIN_RPM, N_MAX_RPM
    return min(hi, max(lo, n_c_rpm + s)), min(hi, max(lo, n_c_rpm - s))


def unmix(n_port_rpm: float, n_stbd_rpm: float) -> tuple[float, float]:
    """Inverse of :func:`mix` (without its clipping): (steering fraction, throttle rpm)."""
    return (n_port_rpm - n_stbd_rpm) / (2.0 * N_MAX_RPM), 0.5 * (n_port_rpm + n_stbd_rpm)


def xdot(x, delta_c: float, n_c_rpm: float, dmax: float, ddmax: float,
         cur_n: float = 0.0, cur_e: float = 0.0, tau_K: float = 0.0,
         tau_N: float = 0.0) -> list[float]:
    """Otter state derivative (otter.py ``dynamics``), common simulator state order.
    ``dmax`` is the steering order at full differential thrust; ``ddmax``, tau_K and tau_N
    are unused (no rudder; no wave model on this hull)."""
    u, v, r, psi, p, phi = x[0], x[1], x[2], x[5], x[6], x[7]
    n_stbd, n_port = x[9], x[11]
    w, q, z, theta = x[12], x[13], x[14], x[15]
    nu = np.array([u, v, w, p, q, r])

    # rigid-body Coriolis at the CG, moved to the origin; added-mass Coriolis (m2c)
    crb_cg = np.zeros((6, 6))
    crb_cg[0:3, 0:3] = M_TOTAL * _S(nu[3:6])
    crb_cg[3:6, 3:6] = -_S(_Ig @ nu[3:6])
    crb = _Hrg.T @ crb_cg @ _Hrg
    d1 = _MA11 @ nu[0:3] + _MA12 @ nu[3:6]
    d2 = _MA12.T @ nu[0:3] + _MA22 @ nu[3:6]
    ca = np.zeros((6, 6))
    ca[0:3, 3:6] = -_S(d1)
    ca[3:6, 0:3] = -_S(d1)
    ca[3:6, 3:6] = -_S(d2)
    ca[5, 0] = 0.0
    ca[5, 1] = 0.0

    t_port, t_stbd = _thrust(n_port / RPM_PER_RADPS), _thrust(n_stbd / RPM_PER_RADPS)
    # left (port) propeller at y = -0.395: its thrust turns the bow to starboard
    tau = np.array([t_port + t_stbd, 0.0, 0.0, 0.0, 0.0, Y_PONT * (t_port - t_stbd)])
    damp = -_D @ nu
    damp[5] -= 10.0 * _D[5, 5] * abs(r) * r
    ucf = (v + _STRIPS_X * r)
    ucf = np.abs(ucf) * ucf
    cross = np.array([0.0, -_CF * ucf.sum(), 0.0, 0.0, 0.0, -_CF * (_STRIPS_X * ucf).sum()])
    eta = np.array([x[3], x[4], z, phi, theta, psi])
    nudot = _MINV @ (tau + damp + cross - (crb + ca) @ nu - _GMAT @ eta - _G0)

    # propeller orders from the skid-steer mix; first-order response
    steer = delta_c / dmax if dmax > 0.0 else 0.0
    c_port, c_stbd = mix(steer, n_c_rpm)

    # 6-DOF Euler-angle kinematics (zyx)
    cph, sph, cth, sth = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    ndot = (cps * cth * u + (-sps * cph + cps * sth * sph) * v + (sps * sph + cps * cph * sth) * w + cur_n)
    edot = (sps * cth * u + (cps * cph + sph * sth * sps) * v + (-cps * sph + sth * sps * cph) * w + cur_e)
    zdot = -sth * u + cth * sph * v + cth * cph * w
    phidot = p + (q * sph + r * cph) * sth / cth
    thetadot = q * cph - r * sph
    psidot = (q * sph + r * cph) / cth
    return [nudot[0], nudot[1], nudot[5], ndot, edot, psidot, nudot[3], phidot, 0.0,
            (c_stbd - n_stbd) / T_N, 0.0, (c_port - n_port) / T_N,
            nudot[2], nudot[4], zdot, thetadot]


def steady_n_rpm(u_mps: float) -> float:
    """Equal propeller speed whose straight-line equilibrium is ``u_mps`` (2 k n^2 = -X_u u)."""
    return math.sqrt(24.4 * G / U_MAX * u_mps / (2.0 * K_POS)) * RPM_PER_RADPS


def initial_extra() -> list[float]:
    """Heave/pitch states [w q z theta] at the trimmed rest (g(eta) balances the trim)."""
    eta_eq = np.linalg.lstsq(_GMAT[2:5, 2:5], -_G0[2:5], rcond=None)[0]
    return [0.0, 0.0, float(eta_eq[0]), float(eta_eq[2])]
