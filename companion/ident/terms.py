"""Regressor terms of the identified models (docs/design.md sec. 4; Pollard 2003 tables 4.3/4.4).

Every function here is written in plain arithmetic so it takes Python floats (the predictor's
inner loop, the skill check) and numpy arrays alike (an ensemble of states or parameter draws
along a leading axis, the uncertainty corridor); inputs that are the same for every member
(rudder, thrust) may stay scalars.

Lateral terms act on the prime-I states ``(v', p', r', phi) = (v/U, pL/U, rL/U, phi)`` at
speed U, with ``k = (U0/U)^2`` (U0 the service speed). They are the thesis' ch. VI backlog
("nonlinear, linear-in-parameters steering terms"): cubic Abkowitz / Son-Nomoto products,
second-order modulus terms, and ``phi_U2``, the roll restoring moment's speed dependence
(rho g nabla GM is dimensional, so its prime-I coefficient scales as (U0/U)^2), and
``delta_U2``, the rudder's (the propeller slipstream over the rudder stays with the shaft
speed while the ship slows), with ``v_U`` and ``r_U`` the rudder's share of the sway and
yaw damping (the flow angle at the rudder, scaled as u_R / U): the terms of the steering input
``d`` and of the shaft speed ``sn`` = n|n| / n_ref^2 (a term function's sixth and seventh
arguments, 0 and 1 unless given).

Surge (eq. 2.6) is dimensional with internally scaled columns (each ~O(1), so P0 = 5000 I
suits every one): ``[u, |u|u, v r, r^2, delta^2, |n|n, extra..., 1]``; ``extra`` ``vv`` is the
hull's X_vv (missing from eq. 2.6), ``un`` = u |n| (thrust falls with the advance ratio,
K_T = a - b J). The constant-shaft form (``thrust=False``, a ship without shaft-speed data)
leaves out the columns with the shaft speed (``|n|n``, ``un``): with n constant its thrust is
a constant, taken up by the bias column, and ``u |n|`` is a multiple of ``u``; the hull's terms
(resistance, v r, r^2, delta^2, v^2) stay, so the speed lost in a turn and regained after it
are still predicted.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

# Each term as an arithmetic expression in the prime-I states v, p, r, f (= phi) and k =
# (U0/U)^2: the model step (companion.ident.model) is generated from these texts, and
# LATERAL_TERMS holds the same expressions as functions.
LATERAL_TERM_EXPR = {
    "vvv": "v * v * v",
    "rrr": "r * r * r",
    "vvr": "v * v * r",
    "vrr": "v * r * r",
    "vvphi": "v * v * f",
    "vphiphi": "v * f * f",
    "rrphi": "r * r * f",
    "rphiphi": "r * f * f",
    "|v|v": "abs(v) * v",
    "|r|r": "abs(r) * r",
    "|v|r": "abs(v) * r",
    "|r|v": "abs(r) * v",
    "|phi|phi": "abs(f) * f",
    # roll restoring W' GM' phi with W' proportional to 1/U^2 (docs/containership.md 1.5)
    "phi_U2": "f * (k - 1.0)",
    # rudder force with the propeller's slipstream: its part of the rudder inflow u_R^2 goes with
    # the shaft speed, not with U, so its prime-I gain scales as (n/n_ref)^2 (U0/U)^2 (sn =
    # n|n| / n_ref^2, 1 without shaft-speed data: a constant shaft)
    "delta_U2": "d * (k * sn - 1.0)",
    # ... and the rudder's share of the sway and yaw damping: its angle of attack is delta less
    # the flow angle v_R / u_R at the rudder, so F_N ~ u_R^2 delta - u_R v_R, whose damping part
    # (v_R ~ U (v' - l_R r')) scales in prime-I units as u_R / U, i.e. as (n/n_ref)(U0/U)
    "v_U": "v * (abs(k * sn) ** 0.5 - 1.0)",
    "r_U": "r * (abs(k * sn) ** 0.5 - 1.0)",
}
LATERAL_TERMS = {name: eval(f"lambda v, p, r, f, k, d=0.0, sn=1.0: {e}")  # noqa: S307 (constant texts above)
                 for name, e in LATERAL_TERM_EXPR.items()}
# the states each term is made of: a term is used only by structures that have them all
_V, _R, _F = frozenset("v"), frozenset("r"), frozenset(("phi",))
TERM_STATES = {"vvv": _V, "rrr": _R, "vvr": _V | _R, "vrr": _V | _R, "vvphi": _V | _F,
               "vphiphi": _V | _F, "rrphi": _R | _F, "rphiphi": _R | _F, "|v|v": _V, "|r|r": _R,
               "|v|r": _V | _R, "|r|v": _V | _R, "|phi|phi": _F, "phi_U2": _F,
               "delta_U2": frozenset(), "v_U": _V, "r_U": _R}
assert set(TERM_STATES) == set(LATERAL_TERMS)
# the terms of the shaft speed ``sn`` (the slipstream's): their callers must give it
SHAFT_TERMS = frozenset(name for name, e in LATERAL_TERM_EXPR.items() if "sn" in e)


def shaft_ratio(n_abs_n_rpm2, n_ref_rpm: float):
    """``sn`` = n|n| / n_ref^2 of the slipstream terms, 1 where the thrust is unknown or not
    ahead (a constant shaft); scalars or arrays."""
    if isinstance(n_abs_n_rpm2, np.ndarray):
        return np.where(n_abs_n_rpm2 > 0.0, n_abs_n_rpm2 / n_ref_rpm ** 2, 1.0)
    return n_abs_n_rpm2 / n_ref_rpm ** 2 if n_abs_n_rpm2 is not None and n_abs_n_rpm2 > 0.0 else 1.0

SURGE_BASE = ("f1", "f2", "f3", "f4", "g1", "g2")     # eq. 2.6; the bias column "e0" is last
SURGE_EXTRA = ("vv", "un")
SURGE_THRUST = frozenset(("g2", "un"))                # the columns with the shaft speed n


def surge_names(extra: tuple[str, ...], thrust: bool = True) -> tuple[str, ...]:
    """Names of the surge columns for the extra terms ``extra``; without ``thrust`` (the
    constant-shaft form) the shaft-speed columns are left out."""
    names = SURGE_BASE + tuple(extra) + ("e0",)
    return names if thrust else tuple(n for n in names if n not in SURGE_THRUST)


# The scaled surge columns as expressions in u, v, r, dsq (sum delta^2), nn (sum n|n|) and the
# constants U0, L, n_ref; ``sgnsqrt(nn)`` is |n| signed (one shaft's equivalent; twin shafts
# scale the coefficient only). Each is written so that ``a * <column>`` evaluates exactly as
# the regression's column times a (the model step is generated from these texts).
SURGE_COLUMN_EXPR = {
    "f1": "u / U0",
    "f2": "abs(u) * u / (U0 * U0)",
    "f3": "v * r * L / (U0 * U0)",
    "f4": "r * r * L * L / (U0 * U0)",
    "g1": "dsq",
    "g2": "nn / (n_ref * n_ref)",
    "vv": "v * v / (U0 * U0)",
    "un": "u * sgnsqrt(nn) / (U0 * n_ref)",
}


def sgnsqrt(x: float) -> float:
    return math.copysign(math.sqrt(abs(x)), x)


@cache
def _columns_fn(names: tuple[str, ...]):
    body = ", ".join(SURGE_COLUMN_EXPR[n] for n in names[:-1])
    return eval(f"lambda u, v, r, dsq, nn, U0, L, n_ref: [{body}, 1.0]",  # noqa: S307
                {"abs": abs, "sgnsqrt": sgnsqrt})


def surge_columns(u, v, r, dsq, nn, U0: float, L: float, n_ref: float,
                  extra: tuple[str, ...] = (), thrust: bool = True) -> list:
    """The scaled eq. 2.6 regressor ``[u, |u|u, v r, r^2, delta^2, |n|n, extra..., 1]``
    (``surge_names``; ``nn`` is not used without ``thrust``)."""
    return _columns_fn(surge_names(tuple(extra), thrust))(u, v, r, dsq, nn, U0, L, n_ref)


# per unit of each scaled column, the dimensional regressor's scale (discrete_params)
SURGE_SCALE = {"f1": lambda U0, L, nr: 1.0 / U0, "f2": lambda U0, L, nr: 1.0 / U0 ** 2,
               "f3": lambda U0, L, nr: L / U0 ** 2, "f4": lambda U0, L, nr: L * L / U0 ** 2,
               "g1": lambda U0, L, nr: 1.0, "g2": lambda U0, L, nr: 1.0 / nr ** 2,
               "vv": lambda U0, L, nr: 1.0 / U0 ** 2, "un": lambda U0, L, nr: 1.0 / (U0 * nr),
               "e0": lambda U0, L, nr: 1.0}
