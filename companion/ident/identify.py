"""Online identification of the steering and surge models (thesis ch. IV.B, tables 4.3/4.4).

``Identifier(cfg).update(state)`` at the estimator rate; ``.snapshot()`` -> ``IdentifiedModel``
(companion.ident.model, a ``companion.core.state.PredictionModel``). The model's step and
regressor terms are defined once in companion.ident.model / companion.ident.terms; the skill
check and usability latch live in companion.ident.skill, the integrated-regression windows in
companion.ident.windows, the model file in companion.ident.persistence.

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
(rho g nabla GM is dimensional, so its prime-I coefficient scales as (U0/U)^2). With a
logged sway (``IdentConfig.terms_logged_sway``) also the rudder's: its normal force goes as
u_R^2 sin(alpha_R), alpha_R = delta less the flow angle v_R / u_R at the rudder (MMG), and the
propeller slipstream's part of the inflow u_R goes with the shaft speed n, not with U; so in
prime-I units the rudder gain scales as (u_R/U)^2 and its share of the sway and yaw damping as
u_R/U, both growing as the ship slows at a constant shaft speed: ``delta_U2`` = delta ((n/n_ref)^2
(U0/U)^2 - 1), ``v_U`` = v' ((n/n_ref)(U0/U) - 1), ``r_U`` likewise. The KVLCC2 sails a 20/20
zig-zag at 0.7 U0; without them the regression took the change up in the modulus terms'
poorly determined directions (that structure fitted in one batch over the straight start and
the zig-zag, 0.068 L at 4.8 L/U0, over the zig-zag alone 0.044 L). They stay linear in the
parameters, so the same MISO ELS estimates them, and the prediction integrates the same
regressor. A linear model with 20 s forgetting re-linearises about each turn and over-predicts
turn and heel after every helm reversal at 20 deg; with the terms one model holds over the
whole envelope. Eigenvalues, A, B, biases and Nomoto K, T are those of the linear part (the
linearisation about straight running, at U0 and n_ref).

Surge (eq. 2.6) may take ``surge_terms`` too: ``vv`` (v^2, the hull's X_vv, missing from 2.6)
and ``un`` (u |n|: thrust falls with the advance ratio, K_T = a - b J).

Constant-shaft surge (``surge = "constant_shaft"``): a ship without shaft-speed data still has
a surge equation. With the shaft at a constant (unmeasured) speed eq. 2.6's thrust terms
``g2 |n|n`` and ``u |n|`` are a constant and a multiple of u, taken up by the bias and the u
column; the hull's terms (resistance, ``v r``, ``r^2``, ``delta^2``, ``v^2``) stay, so the speed
lost in a turn (about half in a hard-over turn on a VLCC) and regained after it are predicted
where a held surge would sail the turn and the pull-out at the present speed. With
``surge = "nonlinear"`` (the default) the identifier runs this form while no valid shaft speed
has come for ``structure_switch_LU`` (1 L/U0 before the first surge update) and moves back
when one has come as long (``_select_surge``; the other form's estimator is kept for then).

Usability (``IdentifiedModel.usable``, what the predictor trusts) is a latch with hysteresis
on checks of the model against the recorded past (docs/design.md sec. 5 "Publication"), not on
the eigenvalues: a forgetting estimator on a nonlinear ship never stops moving its eigenvalues
(the ``converged`` flag, eigenvalues steady over ``converge_window_s``, is kept and reported,
but it flickers there), and one-step residuals are dominated by sensor noise on differenced
rates. Every ``usable_check_s`` the current model is run open loop from a recorded state with
the recorded inputs (rudder, speed, and for surge the shaft speed), the way the predictor uses
it (eq. 4.18-4.19): the *skill* over the last ``usable_window_s``, each output's RMS error over
that of persistence (the start state held, which is what CTRV does for the rates), aggregated
over the path outputs v, r, u in prime-I units (``skill["all"]``; roll is reported, not
judged: wave-driven roll is beyond a steering model); and the *hindcast* over the last
``usable_hindcast_s`` (the prediction horizon): where the model's path and the constant-turn-
rate arc ended against the sailed track, in L. A check is good when the skill is below
``usable_set_skill`` or the path ties with the arc's (``usable_tie_L``), bad when the skill is
above ``usable_clear_skill`` and the path is clearly worse (``usable_worse_rel``); a window that
moved less than ``usable_min_change`` is not judged. Two good checks set the latch (at most
once per ``usable_dwell_LU``); two bad ones, a divergence reset, non-finite parameters or a
path the predictor refused clear it. Sensor noise adds to both errors alike and does not
accumulate, so the checks hold with noisy data. A model with a fast unstable mode about the
present state (real part above ``usable_max_growth_1ps``) is not usable while it lasts.

Twin rudders/shafts: ``ShipState.delta_rad``, ``delta_sq_rad2`` and ``n_abs_n_rpm2`` are already
the superposed inputs (eq. 2.1, 2.2), so nothing else is needed here. The lateral input column
is the state's steering input ``ShipState.steer``: the effective rudder, or on a rudderless
boat steered by two shafts their differential thrust (``diff_thrust``; the surge keeps the sum
thrust ``n_abs_n_rpm2``). Same ELS, same model definition; the status says which.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from companion.core.scale import ScaledTable, ShipScale, resolve_scaled
from companion.core.state import ShipState
from companion.ident.els import ElsConfig, MisoBank, MisoEstimator
from companion.ident.linear import (
    augmented_F,
    continuous_from_discrete,
    discrete_eigenvalues,
    nomoto_KT,
    prime_scale,
    sensor_biases,
)
from companion.ident.model import (
    STRUCTURES,
    SURGE_KINDS,
    IdentifiedModel,
    OutputEstimate,
    Structure,
    _ro,
    step_coefs,
)
from companion.ident.skill import (
    ConvergenceTracker,
    Hindcast,
    PathJudge,
    StepRecord,
    SurgeRecord,
    UsabilityLatch,
    hindcast,
    skill,
)
from companion.ident.terms import LATERAL_TERMS, SURGE_EXTRA, SURGE_THRUST, surge_columns
from companion.ident.windows import IntegratedWindow

# Identification figures in the ship's units (docs/design.md sec. 3b): the containership's
# former absolute figures (T = L/U0 = 25 s, U0 = 7 m/s) made nondimensional, so that ship keeps
# them exactly and every other ship gets the same figure in its own units. name: (value in the
# ship's units, speed power, time power) for ShipScale.to_si.
_T0, _U00 = 25.0, 7.0
SCALED: ScaledTable = {
    "min_speed_mps": (0.5 / _U00, 1, 0),              # 0.071 U0
    "converge_window_s": (20.0 / _T0, 0, -1),         # 0.8 L/U0
    "min_converge_s": (10.0 / _T0, 0, -1),            # 0.4 L/U0
    "diff_window_s": (4.0 / _T0, 0, -1),              # 0.16 L/U0
    "surge_diff_window_s": (5.0 / _T0, 0, -1),        # 0.2 L/U0
    "usable_window_s": (30.0 / _T0, 0, -1),           # 1.2 L/U0
    "usable_check_s": (10.0 / _T0, 0, -1),            # 0.4 L/U0
    "usable_hindcast_s": (120.0 / _T0, 0, -1),        # 4.8 L/U0, the prediction horizon
    "usable_max_growth_1ps": (0.01 * _T0, 0, 1),      # 0.25 per L/U0
}
# Until a shaft speed is seen, the |n|n regressor's scale n_ref (``IdentConfig.n_ref_rpm``) is
# 70 rev/min at L/U0 = 25 s (a propeller turns as U0 / D, i.e. as 1 / (L/U0) on similar hulls)
# forgetting memories T_f = h / (1 - lambda) (docs/design.md sec. 5) in L/U0: the thesis'
# lambda 0.99 (lateral) and 0.995 (surge) at h = 0.2 s are 20 s and 40 s, exactly so again
_FORGET_LU = 0.8
_SURGE_FORGET_LU = 1.6


@dataclass
class IdentConfig:
    """Identification settings. Estimator defaults: thesis tables 5.1-5.3 (lambda 0.99,
    directional forgetting, P0 = 5000 I, vpr ELS nc 5), but the pipeline identifies with no
    ELS noise terms and no lateral covariance reset whatever its sway source (``for_sway``:
    ``nc_logged_sway``, ``reset_cond_logged_sway`` and the slipstream ``terms_logged_sway``
    with a Doppler log; ``nc_observer_sway``, ``reset_cond_observer_sway`` with the observer's
    sway) and no surge reset (``surge_reset_cond``).
    Model defaults go beyond the thesis, each measured over the whole bench/accuracy.py suite
    (module docstring): nonlinear surge (eq. 2.6) with v^2 and u|n|, the nonlinear steering
    terms, the regression integrated over 4 s (5 s surge). The thesis' own linear one-step
    model is ``lateral_terms=(), surge_terms=(), diff_window_s=0, surge_diff_window_s=0``
    (and ``surge="constant"`` for its first verification cases).

    Scale-free settings (docs/design.md sec. 3b): the speed threshold, the convergence,
    integration and usability windows, the growth limit and the forgetting memory are left
    unset (None); ``resolved()`` derives them from ``length_m`` and ``u0_mps`` (``SCALED``):
    speeds in U0, times in L/U0, so the containership (L/U0 = 25 s) keeps exactly its former
    figures (0.5 m/s, 20 s, 4 s, 30 s, ...) and a Froude-scaled model (1:s) gets them times
    sqrt(1/s). The forgetting factors follow from the memory T_f = h / (1 - lambda)
    (docs/design.md sec. 5): ``lam`` from ``forget_LU`` (0.8 L/U0, lambda 0.99 at h = 0.2 s),
    ``surge_lam`` from ``surge_forget_LU`` (1.6 L/U0, 0.995). A value set here wins."""

    model: str = "sway_roll_yaw"     # yaw | sway_yaw | sway_roll_yaw
    surge: str = "nonlinear"         # constant | nonlinear (table 4.4 case 1 / 2) | constant_shaft
    length_m: float = 175.0          # prime-I length L (the lead may copy ship.length_m here)
    u0_mps: float = 7.0              # service speed U0 (eq. 4.13; reporting of F, G at U0)
    h_s: float = 0.2                 # estimator / model step
    lam: float | None = None         # None: 1 - h_s / (forget_LU L/U0); containership 0.99
    forget_LU: float = _FORGET_LU    # lateral forgetting memory T_f (L/U0)
    nc: int = 5                      # ELS noise terms (thesis); the pipeline: nc_logged_sway / nc_observer_sway
    # ELS noise terms when the sway is measured (a Doppler log; the pipeline picks it): none.
    # The integrated regression's residual is a sum over diff_window_s (20 steps on the
    # containership, 32 on the KVLCC2), so successive residuals share all but one of their
    # terms and eps[k-1..k-5] nearly equal eps[k]: the noise model fits c ~ 1 and takes up the
    # structure's slow misfit (an offline fit of the KVLCC2's 10/10 zig-zag on true states:
    # 0.118 L with nc 5, 0.026 L with nc 0). With the observer's sway (no log) the noise
    # terms went too (``nc_observer_sway``, below).
    nc_logged_sway: int = 0
    p0: float = 5000.0
    forgetting: str = "directional"  # exponential | directional (no inverse) | directional_thesis
    conditional: bool = False        # conditional updating, eq. 5.1
    reset_cond: float = 0.5e6
    # With a logged sway (the pipeline picks these with a Doppler log, as nc_logged_sway) no
    # automatic cond reset on the lateral rows (0 = off) and the rudder's slipstream terms:
    # directional forgetting does not wind P up, and cond(P) ~ P0 / P_min hovered at the
    # threshold only through the bias column's size (1 beside delta ~ 0.17 rad: the steady P
    # along a repeated regressor is (1 - lam) / |phi|^2 ~ 0.01 = P0 / 0.5e6), so on the KVLCC2's
    # 10/10 zig-zag it fired every ~1 L/U0 and threw away what the last helm reversal had told
    # apart (the rudder gain from the bias term: delta and 1 are collinear between reversals);
    # right after a reversal the path then missed by up to 0.75 L (bench/fleet.py 1H median
    # 0.101 L, 0.040 L for the same structure fitted on the same states in one batch). The 20/20
    # needed the reset only while the rudder's speed dependence was missing (``delta_U2``,
    # ``v_U``, ``r_U``): 0.063 L with the reset, 0.113 without it, 0.044 with the terms.
    reset_cond_logged_sway: float = 0.0
    terms_logged_sway: tuple[str, ...] = ("delta_U2", "v_U", "r_U")
    # With the observer's sway (no transverse log) no noise terms and no reset either, for the
    # same two reasons, but not the slipstream terms (bench/fleet.py no_doppler rows, 1H median
    # in L, thesis nc 5 + reset -> these: containership 10/10 zig-zag 0.170 -> 0.064, random
    # helm 0.145 -> 0.056, turn 0.052 -> 0.041; KVLCC2 10/10 0.141 -> 0.074, turn 0.085 -> 0.041
    # and published 78 -> 100 %; the KVLCC2's 20/20 0.083 -> 0.134). With the slipstream terms
    # as well young models' paths left the envelope (speed, roll) and were held off: published
    # 68-73 % on the containership's random helm and the KVLCC2's 10/10.
    nc_observer_sway: int = 0
    reset_cond_observer_sway: float = 0.0
    reset_add: float = 10.0
    check_every: int = 10
    bias_v: bool = True
    bias_p: bool = True
    bias_r: bool = True
    surge_lam: float | None = None   # None: from surge_forget_LU; containership 0.995
    surge_forget_LU: float = _SURGE_FORGET_LU  # surge forgetting memory T_f (L/U0)
    surge_nc: int = 0
    # no automatic cond reset on the surge row: its columns u/U0, |u|u/U0^2 and the bias are
    # nearly collinear at a steady speed, so cond(P) passes reset_cond all the time and the
    # reset fired every ~25 updates (KVLCC2 10/10: 242 resets in 6000 updates), each adding
    # reset_add I to P; directional forgetting does not wind P up. 0 = off
    surge_reset_cond: float = 0.0
    # ... but with it in the constant-shaft form (no shaft speed measured): there the thrust
    # is an input the regression does not see, taken up by the bias and u columns, so those
    # parameters change whenever the shaft does (KVLCC2 RPM change without RPM, the shaft to
    # 0.6 n0 at 12 L/U0: without the reset the surge row kept the old thrust's balance, the
    # path 0.15 L short of the held-order truth over 14-24 L/U0, 0.120 L at the full horizon;
    # with it 0.061 L). The reset's P + reset_add I is what lets the row track a parameter
    # that is a random walk.
    surge_reset_cond_no_shaft: float = 0.5e6
    surge_forgetting: str = "directional"
    surge_conditional: bool = False
    # scale of the |n|n regressor (numerics only: |n|n / n_ref^2 near 1 keeps P0 = 5000 I
    # suited to its column); None: the first shaft speed seen (|n|n / n_ref^2 = 1 there, on
    # every ship; a fixed 70 rpm made that column 50x larger on a 1:50 model and 2.3x on the
    # KVLCC2 than on the containership, and the surge row adapted differently)
    n_ref_rpm: float | None = None
    min_speed_mps: float | None = None  # prime-I undefined near U = 0: skip; containership 0.5
    max_gap_factor: float = 3.0      # a step longer than this x h_s restarts the regression chain
    converge_window_s: float | None = None  # containership 20 s; eigenvalues steady over this window ...
    converge_tol: float = 0.05       # ... to this relative change -> converged
    min_converge_s: float | None = None  # containership 10 s
    input_hold: str = "mean"         # zoh: delta[k-1]; mean: (delta[k-1] + delta[k]) / 2 (servo moves in a step)
    roll_row: str = "trapezoid"      # a-priori phi row in the augmented F: euler [0 tau 0 1] | trapezoid
    # nonlinear steering terms (LATERAL_TERMS), thesis ch. VI; () = the thesis' linear model
    # (with a logged sway also ``terms_logged_sway``: ``delta_U2``, the rudder's prime-I gain
    # growing as (n/n_ref)^2 (U0/U)^2 with the propeller slipstream, and ``v_U``, ``r_U``, its
    # share of the damping growing as (n/n_ref)(U0/U); module docstring; a VLCC slows to 0.7 U0
    # in a 20/20 zig-zag)
    lateral_terms: tuple[str, ...] = ("|v|v", "|r|r", "|v|r", "|r|v", "phi_U2")
    surge_terms: tuple[str, ...] = ("vv", "un")   # extra surge terms (SURGE_EXTRA); () = eq. 2.6
    diff_window_s: float | None = None  # lateral regression window (0 = one-step delta form); containership 4 s
    surge_diff_window_s: float | None = None  # surge regression likewise; containership 5 s
    usable_window_s: float | None = None  # simulation-skill window (usability); containership 30 s
    usable_check_s: float | None = None   # ... run every this many seconds; containership 10 s
    # the navigator's check (companion.ident.skill.hindcast): over the last usable_hindcast_s
    # (the record so far while shorter) the model's path from the window's start ends no
    # farther from the sailed track than the arc's + usable_tie_L (good), or farther than that
    # and usable_worse_rel x the arc's (bad); with the skill (``_verdict``)
    usable_hindcast_s: float | None = None  # containership 120 s (4.8 L/U0)
    usable_tie_L: float = 0.03
    usable_worse_rel: float = 1.5
    usable_set_skill: float = 0.5    # model / persistence RMS error below this (twice) sets usable
    usable_clear_skill: float = 1.0  # ... above this (twice: worse than persistence) clears it
    usable_min_change: float = 0.01  # prime-I RMS change (all outputs) a window needs to be judged
    usable_max_growth_1ps: float | None = None  # a mode growing faster than this is not usable; containership 0.01 1/s
    usable_dwell_LU: float = 10.0    # set usable at most once per this many L/U0 (companion.ident.skill.UsabilityLatch)
    structure_switch_LU: float = 4.0  # the sensors support another structure for this long (L/U0) -> switch
    # Roll excitation (``RollExcitation``): the roll rows are identified only while the roll
    # angle's RMS about its slow mean is this many times the roll sensor's noise; below
    # roll_off_snr the model runs without roll (a roll signal at the noise level identifies
    # spurious modes and biases). 10 sigma keeps the errors-in-variables bias of the roll
    # regressors (sigma^2 / var phi, module docstring) near 1 %; 3 sigma is where it is 10 %.
    roll_noise_rad: float = math.radians(0.02)  # the roll sensor's noise (pipeline: prefilter.roll_std_rad)
    roll_on_snr: float = 10.0
    roll_off_snr: float = 3.0
    # Physical bounds kept inside the regression (parameter projection, ``_project``): each
    # bias term explains at most a rudder and a roll sensor bias of this size; 0 = unbounded
    bias_max_deg: float = 5.0
    # memory (L/U0) of the published sensor biases: a sensor bias is constant over a voyage,
    # while each regression's bias term, with the fast terms' memory (forget_LU), also takes up
    # the nonlinear hull's misfit over part of a manoeuvre (``SlowBias``); 0 = the present
    # bias terms' solution unaveraged
    bias_memory_LU: float = 8.0
    # the hull only ever damps its own motion: each output's own linear coefficient (sway
    # Y_v, roll K_p, yaw N_r over their masses; the added-mass coupling is small beside them)
    # and the cross-flow drag terms |v|v (sway) and |r|r (yaw) are <= 0. A course-unstable hull
    # is unstable through the sway-yaw coupling, which stays free.
    dissipative: bool = True

    def __post_init__(self) -> None:
        if self.model not in STRUCTURES:
            raise ValueError(f"identify.model must be one of {sorted(STRUCTURES)}, got {self.model!r}")
        self.lateral_terms = tuple(self.lateral_terms)
        self.surge_terms = tuple(self.surge_terms)
        self.terms_logged_sway = tuple(self.terms_logged_sway)
        bad = [t for t in self.lateral_terms + self.terms_logged_sway if t not in LATERAL_TERMS]
        if bad:
            raise ValueError(f"identify.lateral_terms: unknown {bad}; known: {sorted(LATERAL_TERMS)}")
        bad = [t for t in self.surge_terms if t not in SURGE_EXTRA]
        if bad:
            raise ValueError(f"identify.surge_terms: unknown {bad}; known: {list(SURGE_EXTRA)}")
        if self.surge not in SURGE_KINDS:
            raise ValueError(f"identify.surge must be one of {list(SURGE_KINDS)}, got {self.surge!r}")
        if self.length_m <= 0 or self.u0_mps <= 0 or self.h_s <= 0:
            raise ValueError("identify.length_m, u0_mps and h_s must be positive")
        if not (self.forget_LU > 0 and self.surge_forget_LU > 0):
            raise ValueError("identify.forget_LU and surge_forget_LU must be positive")
        if not (self.bias_memory_LU >= 0 and self.bias_max_deg >= 0):
            raise ValueError("identify.bias_memory_LU and bias_max_deg must be >= 0, e.g. 8 and 5")
        r = self.resolved()
        if not (r.diff_window_s >= 0 and r.surge_diff_window_s >= 0):
            raise ValueError("identify.diff_window_s and surge_diff_window_s must be >= 0")

    def resolved(self, scale: ShipScale | None = None) -> IdentConfig:
        """A copy with every unset figure derived from ``scale`` (default: this config's own
        ``length_m`` and ``u0_mps``); the forgetting factors from their memories in L/U0."""
        sc = scale or ShipScale(self.length_m, self.u0_mps)
        r = resolve_scaled(self, SCALED, sc)
        fill = {}
        if r.lam is None:
            fill["lam"] = 1.0 - r.h_s / sc.to_si(r.forget_LU, 0, -1)
        if r.surge_lam is None:
            fill["surge_lam"] = 1.0 - r.h_s / sc.to_si(r.surge_forget_LU, 0, -1)
        return dataclasses.replace(r, **fill) if fill else r

    @property
    def diff_steps(self) -> int:
        """Steps m of the integrated lateral regression (1 = the one-step delta form)."""
        w = self.resolved().diff_window_s
        assert w is not None
        return max(1, int(round(w / self.h_s)))

    @property
    def surge_diff_steps(self) -> int:
        w = self.resolved().surge_diff_window_s
        assert w is not None
        return max(1, int(round(w / self.h_s)))

    def for_sway(self, logged: bool) -> IdentConfig:
        """The settings for the sway source: with a logged sway (a Doppler log)
        ``nc_logged_sway``, ``reset_cond_logged_sway`` and ``terms_logged_sway`` added to the
        lateral terms; with the observer's sway ``nc_observer_sway`` and
        ``reset_cond_observer_sway``."""
        if not logged:
            return dataclasses.replace(self, nc=self.nc_observer_sway, reset_cond=self.reset_cond_observer_sway)
        extra = tuple(t for t in self.terms_logged_sway if t not in self.lateral_terms)
        return dataclasses.replace(self, nc=self.nc_logged_sway, reset_cond=self.reset_cond_logged_sway,
                                   lateral_terms=self.lateral_terms + extra)

    def lateral_els(self) -> ElsConfig:
        lam = self.resolved().lam
        assert lam is not None
        return ElsConfig(lam=lam, nc=self.nc, p0=self.p0, forgetting=self.forgetting,
                         conditional=self.conditional, reset_cond=self.reset_cond,
                         reset_add=self.reset_add, check_every=self.check_every)

    def surge_els(self) -> ElsConfig:
        lam = self.resolved().surge_lam
        assert lam is not None
        return ElsConfig(lam=lam, nc=self.surge_nc, p0=self.p0,
                         forgetting=self.surge_forgetting, conditional=self.surge_conditional,
                         reset_cond=(self.surge_reset_cond_no_shaft if self.surge == "constant_shaft"
                                     else self.surge_reset_cond), reset_add=self.reset_add,
                         check_every=self.check_every)


    def structure(self) -> Structure:
        """The model structure this configuration identifies (companion.ident.model)."""
        outputs = STRUCTURES[self.model][0]
        n_ref = self.n_ref_rpm if self.n_ref_rpm is not None else _n_ref_default(self.length_m, self.u0_mps)
        bias_on = {"v": self.bias_v, "p": self.bias_p, "r": self.bias_r}
        return Structure(kind=self.model, terms=Structure.usable_terms(self.model, self.lateral_terms),
                         bias=tuple(bias_on[o] for o in outputs), surge=self.surge,
                         surge_terms=_surge_terms(self.surge, tuple(self.surge_terms)),
                         length_m=self.length_m, u0_mps=self.u0_mps, h_s=self.h_s,
                         n_ref_rpm=n_ref, roll_row=self.roll_row)


def _surge_terms(surge: str, terms: tuple[str, ...]) -> tuple[str, ...]:
    """The extra surge terms the surge form ``surge`` takes (none held, no shaft-speed ones
    in the constant-shaft form)."""
    if surge == "nonlinear":
        return terms
    return tuple(t for t in terms if t not in SURGE_THRUST) if surge == "constant_shaft" else ()


def _n_ref_default(length_m: float, u0_mps: float) -> float:
    """The |n|n scale before a shaft speed has been seen: 70 rev/min at L/U0 = 25 s."""
    return ShipScale(length_m, u0_mps).to_si(70.0 * _T0, 0, 1)


class RollExcitation:
    """Is the roll motion excited enough to identify the roll rows? The RMS of the roll angle
    about its slow mean (a list or a sensor bias is no excitation), exponentially weighted
    over ``memory_s`` (the structure switch time), against the sensor noise ``noise_rad``, with
    hysteresis: on above ``on_snr`` x noise, off below ``off_snr`` x noise. The slow mean has
    ``slow_s`` memory (the usability dwell), so a steady turn's heel counts as excitation for
    that long. Scale-free: angles are angles, the memories are in L/U0."""

    def __init__(self, noise_rad: float, on_snr: float, off_snr: float, memory_s: float,
                 slow_s: float) -> None:
        self.noise_rad, self.on_snr, self.off_snr = noise_rad, on_snr, off_snr
        self.memory_s, self.slow_s = memory_s, max(slow_s, memory_s)
        self.mean = math.nan
        self.ms = 0.0
        self.t_s = math.nan
        self.seen_s = 0.0        # how long roll has been measured (the RMS is not known before memory_s)
        self.excited = False

    @property
    def rms_rad(self) -> float:
        return math.sqrt(self.ms)

    def add(self, t_s: float, phi_rad: float) -> bool:
        dt = t_s - self.t_s if math.isfinite(self.t_s) else 0.0
        self.t_s = t_s
        if not math.isfinite(self.mean) or not 0.0 <= dt <= self.memory_s:
            self.mean, self.ms, self.seen_s = phi_rad, 0.0, 0.0   # first sample, or after a long gap
        else:
            self.seen_s += dt
            self.mean += min(1.0, dt / self.slow_s) * (phi_rad - self.mean)
            self.ms += min(1.0, dt / self.memory_s) * ((phi_rad - self.mean) ** 2 - self.ms)
        snr = self.rms_rad / self.noise_rad if self.noise_rad > 0 else math.inf
        if snr > self.on_snr:
            self.excited = True
        elif snr < self.off_snr and self.seen_s >= self.memory_s:
            self.excited = False
        return self.excited

    def why(self) -> str:
        return (f"roll {'excited' if self.excited else 'not excited'} ({math.degrees(self.rms_rad):.2g} deg RMS, "
                f"sensor noise {math.degrees(self.noise_rad):.2g} deg)")


class _Sample(NamedTuple):
    """One valid state as the regression needs it (the previous one starts the next step)."""

    t_s: float
    U_mps: float
    x: tuple             # prime-I model states
    delta_rad: float     # the steering input (ShipState.steer)
    u_mps: float
    v_mps: float         # nan: surge inputs missing (no surge step from this sample)
    r_radps: float
    delta_sq_rad2: float
    n_abs_n_rpm2: float
    terms: tuple         # lateral term values at x


# Prime-I magnitudes beyond these are not a ship's motion but a sensor or number fault: such a
# state is refused (counted as absurd) so it cannot poison the estimates. Scale-free: |v'| = 1
# is drifting sideways at full speed, |r'| = 4 a turning radius of L/4, |phi| 75 deg.
_ABSURD = {"v": 1.0, "p": 50.0, "r": 4.0, "phi": 1.3}
_NUMERIC = (ArithmeticError, ValueError, np.linalg.LinAlgError)
# running straight for the slow bias's sides: a heading change below 2.5 deg per L/U0 (the
# current estimator's straight-running gate, companion.filter.current)
_STRAIGHT_R_PRIME = math.radians(2.5)


class _Pending:
    """A change of form the data ask for, taken once they have asked for it without a break
    for a dwell (structure and surge form: hysteresis against a flickering sensor)."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.kind, self.since_s = "", math.nan

    def due(self, kind: str, current: str, t_s: float, dwell_s: float) -> bool:
        """Is ``kind`` (the form the data support now; ``current`` the one in use) due?"""
        if kind == current:
            self.clear()
            return False
        if kind != self.kind:
            self.kind, self.since_s = kind, t_s
            return False
        return t_s - self.since_s >= dwell_s


class SlowBias:
    """The published rudder and roll sensor biases on a slow time scale (docs/design.md sec. 5;
    Pollard 2003 sec. V.E.2). Each lateral row's bias term ``e0 = -(B delta_b + A_phi phi_b)``
    is identified with the fast terms' memory, so over part of a manoeuvre it also takes up the
    nonlinear hull's misfit, and the ratio e0 / B amplifies that wherever the rudder gain B is
    small or changing. A sensor bias is constant over a voyage: here every regression step's
    rows enter an exponentially weighted least-squares problem with the longer memory
    ``memory_steps`` (normal equations ``N = mu N + M'M``, ``c = mu c + M'e0``, M = -[B A_phi]),
    so an instant counts with its rudder gain squared (a poorly determined small gain counts
    little). The misfit of a symmetric hull turning to port is that of the turn to starboard
    with the sign changed, so it averages out only if both sides weigh alike: the rows go
    into one problem per side of the turn (``side`` +1 / -1; 0, running straight, half into
    each), and the two are added each scaled by its own rudder-gain weight (at least
    ``min_share`` of both), so a helm held to one side for a while does not tip the bias
    toward that side's misfit (the containership's random helm without a roll sensor: the
    heel the sway-yaw model does not see). Rows without roll leave the roll column zero; the
    roll bias is solved for only while the roll column is determined."""

    def __init__(self, memory_steps: float, min_share: float = 0.1) -> None:
        self.mu = 1.0 - 1.0 / memory_steps if memory_steps > 1.0 else 0.0
        self.min_share = min_share
        self.reset()

    def reset(self) -> None:
        """Forget every step (the memory stays)."""
        # per side (port, starboard): [n00, n01, n11, c0, c1]
        self.sums = [[0.0] * 5, [0.0] * 5]
        self.n = 0

    def add(self, B: list[float], A_phi: list[float], e0: list[float], side: int = 0) -> None:
        """One step's rows (rudder gain, roll coefficient or 0, bias term) on ``side`` of the
        turn (+1 starboard, -1 port, 0 straight)."""
        n00 = n01 = n11 = c0 = c1 = 0.0
        for b, a, e in zip(B, A_phi, e0):
            n00 += b * b
            n01 += b * a
            n11 += a * a
            c0 -= b * e
            c1 -= a * e
        if not math.isfinite(n00 + n01 + n11 + c0 + c1):
            return
        row = (n00, n01, n11, c0, c1)
        share = (0.5, 0.5) if side == 0 else ((1.0, 0.0) if side < 0 else (0.0, 1.0))
        mu = self.mu
        self.sums = [[mu * x + w * r for x, r in zip(acc, row)] for acc, w in zip(self.sums, share)]
        self.n += 1

    def solve(self) -> tuple[float, float]:
        """(delta_bias_rad, phi_bias_rad); nan where not determined."""
        (p00, *_), (s00, *_) = self.sums
        tot = p00 + s00
        if not tot > 0.0:
            return math.nan, math.nan
        floor = self.min_share * tot
        n00 = n01 = n11 = c0 = c1 = 0.0
        for acc in self.sums:
            w = 1.0 / max(acc[0], floor)
            n00 += w * acc[0]
            n01 += w * acc[1]
            n11 += w * acc[2]
            c0 += w * acc[3]
            c1 += w * acc[4]
        det = n00 * n11 - n01 * n01
        if n11 > 0.0 and det > 1e-9 * n00 * n11:
            return (n11 * c0 - n01 * c1) / det, (n00 * c1 - n01 * c0) / det
        return c0 / n00, math.nan


class Identifier:
    """Feeds ShipStates to one MISO ELS per lateral output plus the surge estimator.

    Never raises on a number (docs/design.md sec. 5): absurd states are refused and counted
    (``n_absurd``), a numeric failure inside the estimators is counted (``n_numeric``), resets
    them and clears usability; ``reject`` takes a diverging prediction from the predictor. A
    model that ever did either is not saved as a warm start (``not_saveable`` says why), and a
    warm start whose first judged skill check fails is dropped (``warm_start`` says why).
    """

    def __init__(self, cfg: IdentConfig | None = None, vessel: str = "", richest: str = "",
                 richest_surge: str = "") -> None:
        self.cfg = cfg = (cfg if cfg is not None else IdentConfig()).resolved()
        # n_ref from the first shaft speed seen unless configured (``_learn_n_ref``)
        self.n_ref_learned = cfg.n_ref_rpm is not None
        if cfg.n_ref_rpm is None:
            self.cfg = cfg = dataclasses.replace(cfg, n_ref_rpm=_n_ref_default(cfg.length_m, cfg.u0_mps))
        self.vessel = vessel
        # structure by sensors: the configured model is the richest one tried; without its
        # inputs (no roll sensor, no sway) the identifier runs the richest one they support
        self.richest = richest or cfg.model
        self.structure_reason = "configured" if cfg.model == self.richest else ""
        # the surge form likewise: the configured one, or constant-shaft without shaft speed
        self.richest_surge = richest_surge or cfg.surge
        self.surge_reason = "configured" if cfg.surge == self.richest_surge else ""
        self._surge_want = _Pending()
        self._surge_shelf: dict[str, MisoEstimator] = {}
        self._want = _Pending()
        T = cfg.length_m / cfg.u0_mps
        self.roll_excitation = RollExcitation(cfg.roll_noise_rad, cfg.roll_on_snr, cfg.roll_off_snr,
                                              cfg.structure_switch_LU * T, cfg.usable_dwell_LU * T)
        self.structure = st = cfg.structure()
        self.outputs, self.states = st.outputs, st.states
        self.terms = st.terms
        self._term_fns = tuple(LATERAL_TERMS[t] for t in self.terms)
        self.bias_rows = np.array(st.bias)
        ns, nt = len(self.states), len(self.terms)
        ecfg = cfg.lateral_els()
        # regressor [states, delta, terms, 1]: the bias column last so it can be left off
        self.est = [MisoEstimator(ns + 1 + nt + int(b), ecfg) for b in self.bias_rows]
        self._bank = MisoBank()     # the lateral estimators updated as one (same regressor)
        self._cons = self._bounds()
        self._bias_col = [ns + 1 + nt if b else -1 for b in self.bias_rows]
        self._bias_max = math.radians(cfg.bias_max_deg)
        # the published biases' memory in steps; the fast rows join once past their own memory
        self._slow_bias = SlowBias(cfg.bias_memory_LU * T / cfg.h_s) if cfg.bias_memory_LU > 0 else None
        self._bias_from = int(round(cfg.forget_LU * T / cfg.h_s))
        # the side of the turn the slow bias files a step under: r' = r L / U low-passed with
        # the bias terms' own memory (forget_LU), straight within _STRAIGHT_R_PRIME
        self._r_turn = 0.0
        self._r_turn_a = min(1.0, cfg.h_s / (cfg.forget_LU * T))
        self._iphi = self.states.index("phi") if "phi" in self.states else -1
        self._iv = self.states.index("v") if "v" in self.states else -1
        self._shelf: dict[str, tuple[Structure, list[MisoEstimator]]] = {}   # rows of structures left
        self.surge_names = st.surge_columns if st.surge_regressed else ()
        self.surge_est = MisoEstimator(len(self.surge_names), cfg.surge_els()) \
            if st.surge_regressed else None
        self._surge_cons = tuple(self.surge_names.index(c) for c in ("f1", "f2") if c in self.surge_names)
        self._need = {"u_mps", "r_radps"}     # and a steering input (ShipState.steer)
        self.steering = ""                     # what the input column is: rudder | diff_thrust
        if "v" in self.states:
            self._need.add("v_mps")
        if "p" in self.states:
            self._need |= {"p_radps", "phi_rad"}
        self._need_t = tuple(sorted(self._need))
        # surge inputs: missing ones skip the surge update only (a ship without shaft-speed data
        # still identifies its steering, and its surge in the constant-shaft form)
        self._need_surge = (("v_mps", "delta_sq_rad2") + (("n_abs_n_rpm2",) if st.surge_thrust else ())
                            if self.surge_est is not None else ())
        self._prev: _Sample | None = None
        self._x = np.zeros(ns + 2 + nt)
        self._out_idx = [self.states.index(o) for o in self.outputs]
        self.t_s = math.nan
        self.n_states = 0
        self.n_invalid = 0
        self.n_gaps = 0
        self.n_updates = 0
        self.warm_start = ""         # "", "accepted ...", "refused: <reason>" or "dropped: <reason>"
        self.n_absurd = 0
        self.n_numeric = 0
        self.n_rejected = 0          # predictions the predictor refused to publish (diverged)
        self.n_restructures = 0
        self.not_saveable = ""       # why this model must not be saved ("" = it may be)
        self._judged = 0             # skill checks that judged the model
        self._conv = ConvergenceTracker(cfg.converge_window_s, cfg.converge_tol, cfg.min_converge_s)
        # usability: recent regression records for the simulation-skill check
        self._buf: deque[StepRecord] = deque()
        self._keep_s = max(cfg.usable_window_s, cfg.usable_hindcast_s)
        self._judge = PathJudge(cfg.usable_tie_L, cfg.usable_worse_rel)
        self.hindcast: Hindcast | None = None
        self._lw = IntegratedWindow(cfg.diff_steps)
        self._sw = IntegratedWindow(cfg.surge_diff_steps)
        self._next_check = -math.inf
        self._skill: dict[str, float] = {}
        self._latch = UsabilityLatch(cfg.usable_set_skill, cfg.usable_clear_skill,
                                     dwell_s=cfg.usable_dwell_LU * cfg.length_m / cfg.u0_mps)
        self._n_div_seen = 0
        self._max_growth = math.nan
        self._growing_since = math.nan
        self._cache: tuple[int, IdentifiedModel] | None = None

    # -- data ------------------------------------------------------------------------------
    def _clear_windows(self) -> None:
        self._buf.clear()
        self._lw.clear()
        self._sw.clear()

    def update(self, state: ShipState) -> bool:
        """One state at the estimator rate. Returns True when the estimators were updated."""
        try:
            return self._update(state)
        except _NUMERIC as e:
            self.numeric_fault(f"identification: {type(e).__name__}: {e}")
            return False

    def numeric_fault(self, why: str) -> None:
        """A number went wrong inside identification: count it, restart the estimators from
        P0 (the last healthy estimate is kept by each), clear usability, never save."""
        self.n_numeric += 1
        for e in self.est + ([self.surge_est] if self.surge_est is not None else []):
            e._diverged(why)
        self._n_div_seen = sum(e.n_divergences for e in self.est) + \
            (self.surge_est.n_divergences if self.surge_est is not None else 0)
        self._max_growth = self._local_growth()
        self._latch.clear(self.t_s, f"numeric fault ({why})")
        self._prev = None
        self._clear_windows()
        self.not_saveable = self.not_saveable or why
        self._cache = None

    def reject(self, why: str, shown: bool = True) -> None:
        """The predictor refused this model's path (it left the ship's envelope): not usable
        (held off for the dwell time), never saved; a warm start that does this is dropped.
        ``shown`` False: the user was never told this model was usable (the refused path was
        its first publication since the set), so the set is retracted, not cleared
        (companion.ident.skill.UsabilityLatch.retract)."""
        self.n_rejected += 1
        if shown:
            self._latch.clear(self.t_s, why)
        else:
            self._latch.retract(why)
        self.not_saveable = self.not_saveable or why
        if self.warm_start.startswith("accepted") and self._judged == 0:
            self._drop_warm_start(why)
        self._cache = None

    def _drop_warm_start(self, why: str) -> None:
        fresh = type(self)(self.cfg, vessel=self.vessel)
        self.est, self.surge_est = fresh.est, fresh.surge_est
        self.n_updates = 0
        self._n_div_seen = 0
        self._conv = fresh._conv
        self._latch.clear(self.t_s, f"warm start dropped: {why}")
        self.warm_start = f"dropped: {why}"

    def _supported(self, state: ShipState) -> tuple[str, str]:
        """The richest structure (up to ``richest``) the state's valid inputs support, and why."""
        order = list(STRUCTURES)            # yaw, sway_yaw, sway_roll_yaw: poorest first
        top = order.index(self.richest)
        roll = state.ok("p_radps", "phi_rad") and math.isfinite(state.p_radps + state.phi_rad) \
            and abs(state.phi_rad) <= _ABSURD["phi"]
        sway = state.ok("v_mps") and math.isfinite(state.v_mps)
        excited = roll and self.roll_excitation.add(state.t_s, state.phi_rad)
        if top >= 2 and excited and sway:
            return "sway_roll_yaw", f"roll and sway measured, {self.roll_excitation.why()}"
        if top >= 1 and sway:
            if top < 2:
                return "sway_yaw", "configured"
            return "sway_yaw", self.roll_excitation.why() if roll else "no roll sensor"
        return "yaw", "no sway (log or observer)" if top >= 1 else "configured"

    def _select_structure(self, state: ShipState) -> None:
        """Switch structure once the sensors have supported another one for
        ``structure_switch_LU`` (moves down when a sensor goes, up when it comes back)."""
        if not (state.ok("u_mps", "r_radps") and state.steering and math.isfinite(state.t_s)):
            return
        kind, why = self._supported(state)
        cfg = self.cfg
        # a structure that never had its inputs (no roll sensor fitted) is left after 1 L/U0
        wait = cfg.structure_switch_LU if self.n_updates else min(1.0, cfg.structure_switch_LU)
        if self._want.due(kind, cfg.model, state.t_s, wait * cfg.length_m / cfg.u0_mps):
            self.restructure(kind, why)

    def _select_surge(self, state: ShipState) -> None:
        """The surge form the shaft-speed data support (module docstring "Constant-shaft
        surge"): with a configured ``nonlinear`` surge, ``constant_shaft`` once no valid shaft
        speed has come for ``structure_switch_LU`` (1 L/U0 before the first surge update), and
        back once one has come as long."""
        if self.richest_surge != "nonlinear" or self.surge_est is None or not math.isfinite(state.t_s):
            return
        has_n = state.ok("n_abs_n_rpm2") and math.isfinite(state.n_abs_n_rpm2)
        kind = "nonlinear" if has_n else "constant_shaft"
        cfg = self.cfg
        wait = cfg.structure_switch_LU if self.surge_est.n_updates else min(1.0, cfg.structure_switch_LU)
        if self._surge_want.due(kind, cfg.surge, state.t_s, wait * cfg.length_m / cfg.u0_mps):
            self._switch_surge(kind, "shaft speed measured" if has_n else "no shaft speed")

    def _switch_surge(self, kind: str, why: str) -> None:
        """Run the surge form ``kind`` from now on: its own estimator back if it ran before,
        else a new one starting from the hull columns the two forms share (the thrust's
        columns, the bias and the u column mean something else in the other form)."""
        old_names, old = self.surge_names, self.surge_est
        assert old is not None
        self._surge_shelf[self.cfg.surge] = old
        self.cfg = dataclasses.replace(self.cfg, surge=kind)
        self.structure = self.cfg.structure()
        self.surge_names = names = self.structure.surge_columns
        est = self._surge_shelf.pop(kind, None)
        if est is None:
            est = MisoEstimator(len(names), self.cfg.surge_els())
            common = [(j, old_names.index(c)) for j, c in enumerate(names)
                      if c in old_names and c not in ("f1", "e0")]
            if common and old.n_updates:
                new, ko = zip(*common)
                est.theta[list(new)] = old.theta[list(ko)]
                est.P[np.ix_(new, new)] = old.P[np.ix_(ko, ko)]
                est._good_theta[:] = est.theta
        self.surge_est = est
        self._surge_cons = tuple(names.index(c) for c in ("f1", "f2"))
        self._need_surge = ("v_mps", "delta_sq_rad2") + (("n_abs_n_rpm2",) if self.structure.surge_thrust else ())
        self._sw.clear()
        # the buffered surge records were taken with the other form's inputs: not replayed
        for i, rec in enumerate(self._buf):
            if rec.surge is not None:
                self._buf[i] = rec._replace(surge=None)
        self._n_div_seen = sum(e.n_divergences for e in self.est) + est.n_divergences
        self._surge_want.clear()
        self.surge_reason = why
        self.n_restructures += 1
        self._cache = None

    def _learn_n_ref(self, n_rpm: float) -> None:
        """The |n|n regressor's scale from the first shaft speed seen (``IdentConfig.n_ref_rpm``),
        before any surge regression has used it; fixed from then on (it is part of the model)."""
        self.cfg = dataclasses.replace(self.cfg, n_ref_rpm=n_rpm)
        self.structure = dataclasses.replace(self.structure, n_ref_rpm=n_rpm)
        self.n_ref_learned = True
        self._sw.clear()
        self._cache = None

    def restructure(self, kind: str, why: str) -> None:
        """Run structure ``kind`` from now on (the estimates carried over where the structures
        share columns, ``_carry_over``; the counters carry on)."""
        keep = {k: getattr(self, k) for k in ("n_states", "n_invalid", "n_gaps", "n_absurd", "n_numeric",
                                               "n_rejected", "n_restructures", "not_saveable",
                                               "warm_start", "t_s", "roll_excitation", "_latch",
                                               "n_updates", "n_ref_learned", "_slow_bias", "_r_turn",
                                               "richest_surge", "surge_reason", "_surge_want",
                                               "_surge_shelf")}
        old_structure, old_est = self.structure, self.est
        shelf = dict(self._shelf)
        shelf[old_structure.kind] = (old_structure, old_est)
        fresh = type(self)(dataclasses.replace(self.cfg, model=kind), self.vessel, self.richest,
                           self.richest_surge)
        fresh.surge_est = self.surge_est      # the surge equation does not depend on the lateral structure
        self.__dict__.update(fresh.__dict__)
        self.__dict__.update(keep)
        self._shelf = shelf
        if kind in shelf:       # rows the structure had when it was left (the roll row after a straight leg)
            self._carry_over(*shelf[kind])
        self._carry_over(old_structure, old_est)
        self._n_div_seen = sum(e.n_divergences for e in self.est) + \
            (self.surge_est.n_divergences if self.surge_est is not None else 0)
        self._max_growth = self._local_growth()
        self.structure_reason = why
        self.n_restructures += 1

    def _carry_over(self, old: Structure, old_est: list[MisoEstimator]) -> None:
        """Start the new structure's rows from the old one's estimates where they share an
        output and columns (theta and the P block; a new column starts at P0), so a structure
        change does not throw the identified sway and yaw away (a structure taken up again
        gets its own rows back first, then the newer shared ones). The usability latch carries on
        too (no flapping): the next skill check, 0.4 L/U0 on, judges the new model."""
        for i, o in enumerate(self.outputs):
            if o not in old.outputs:
                continue
            e_old = old_est[old.outputs.index(o)]
            e = self.est[i]
            cols_old = list(old.lateral_columns(old.outputs.index(o))) \
                + [f"c{j}" for j in range(e_old.n - e_old.n_base)]
            cols = list(self.structure.lateral_columns(i)) + [f"c{j}" for j in range(e.n - e.n_base)]
            common = [(j, cols_old.index(c)) for j, c in enumerate(cols) if c in cols_old]
            if not common:
                continue
            new, ko = zip(*common)
            e.theta[list(new)] = e_old.theta[list(ko)]
            e.P[np.ix_(new, new)] = e_old.P[np.ix_(ko, ko)]
            e._good_theta[:] = e.theta
            e.eps[:] = e_old.eps

    def _update(self, state: ShipState) -> bool:
        self.n_states += 1
        self._select_structure(state)
        self._select_surge(state)
        cfg = self.cfg
        vals = [getattr(state, n) for n in self._need_t]
        steering, d = state.steering, state.steer
        if steering and steering != self.steering:
            if self.steering:   # another kind of steering input: its estimates mean nothing here
                self.restructure(cfg.model, f"steering input now {steering}")
                cfg = self.cfg
                if self._slow_bias is not None:
                    self._slow_bias.reset()
            self.steering = steering
        if not state.ok(*self._need_t) or not steering or not all(map(math.isfinite, vals)) \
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
        if any(abs(xs[n]) > _ABSURD[n] for n in xs) or not math.isfinite(U) \
                or U > 100.0 * cfg.u0_mps or not math.isfinite(d + 0.0) or abs(d) > math.pi:
            self.n_absurd += 1
            self.n_invalid += 1
            self._prev = None
            self._clear_windows()
            return False
        self._r_turn += self._r_turn_a * (xs["r"] - self._r_turn)
        if not self.n_ref_learned and self.surge_est is not None and state.ok("n_abs_n_rpm2") \
                and math.isfinite(state.n_abs_n_rpm2) and abs(state.n_abs_n_rpm2) > 0.0:
            self._learn_n_ref(math.sqrt(abs(state.n_abs_n_rpm2)))
            cfg = self.cfg
        x_now = tuple(xs[s] for s in self.states)
        if self._term_fns:
            k = (cfg.u0_mps / U) ** 2
            nn = state.n_abs_n_rpm2 if state.ok("n_abs_n_rpm2") else math.nan
            sn = nn / cfg.n_ref_rpm ** 2 if nn > 0.0 else 1.0      # nan > 0 is False
            a = (xs.get("v", 0.0), xs.get("p", 0.0), xs["r"], xs.get("phi", 0.0), k, d, sn)
            t_now = tuple(f(*a) for f in self._term_fns)
        else:
            t_now = ()
        sv = tuple(getattr(state, n) for n in self._need_surge)
        surge_ok = bool(sv) and state.ok(*self._need_surge) and all(map(math.isfinite, sv))
        nan = math.nan
        n_ok = surge_ok and len(sv) == 3    # the constant-shaft form has no shaft-speed input
        cur = _Sample(state.t_s, U, x_now, d, u, sv[0] if surge_ok else nan, r,
                      sv[1] if surge_ok else nan, sv[2] if n_ok else nan, t_now)
        prev = self._prev
        self._prev = cur
        self.t_s = state.t_s
        if prev is None:
            return False
        dt = state.t_s - prev.t_s
        if not (0.0 < dt <= cfg.max_gap_factor * cfg.h_s):
            self.n_gaps += 1
            self._clear_windows()
            return False
        tau = dt * 0.5 * (U + prev.U_mps) / L
        ns, nt = len(self.states), len(self.terms)
        x = self._x
        x[:ns] = prev.x
        x[ns] = prev.delta_rad if cfg.input_hold == "zoh" else 0.5 * (prev.delta_rad + d)
        x[ns + 1: ns + 1 + nt] = prev.terms
        x[ns + 1 + nt] = 1.0
        dx = [x_now[j] - prev.x[j] for j in self._out_idx]
        if self._lw.m > 1:
            # Integrated form over the last m steps (companion.ident.windows): the same
            # parameters as the one-step delta form, but the errors-in-variables bias of
            # differencing noisy rates shrinks about m-fold (thesis sec. V.H: noisy rates).
            xr, ys = self._lw.add(tau * x, tau, np.array(dx))
        else:
            xr, ys = x, [d / tau for d in dx]
        if xr is not None:
            self._bank.update(self.est, xr, ys)
            for i, est in enumerate(self.est):
                self._project(i, est)
            if self._slow_bias is not None and self.est[0].n_updates > self._bias_from:
                self._add_slow_bias()
        srec = None
        st = self.structure
        if surge_ok and math.isfinite(prev.v_mps) and (math.isfinite(prev.n_abs_n_rpm2) or not st.surge_thrust):
            s = np.array(surge_columns(prev.u_mps, prev.v_mps, prev.r_radps, prev.delta_sq_rad2,
                                       prev.n_abs_n_rpm2, cfg.u0_mps, L, cfg.n_ref_rpm,
                                       st.surge_terms, st.surge_thrust))
            ka = L / cfg.u0_mps ** 2
            if self._sw.m > 1:
                sr, sy = self._sw.add(dt * s, dt, np.array([u - prev.u_mps]))
                if sr is not None:
                    self.surge_est.update(sr, float(sy[0]) * ka)
                    self._project_surge()
            else:
                self.surge_est.update(s, (u - prev.u_mps) / dt * ka)
                self._project_surge()
            srec = SurgeRecord(prev.v_mps, prev.r_radps, prev.delta_sq_rad2, prev.n_abs_n_rpm2,
                               dt, prev.u_mps, u)
        else:
            self._sw.clear()
        self.n_updates += 1
        buf = self._buf
        buf.append(StepRecord(state.t_s, prev.x, x_now, float(x[ns]), tau, prev.U_mps, srec))
        while buf and buf[0].t_s < state.t_s - self._keep_s - 1e-9:
            buf.popleft()
        if self.n_updates % max(1, int(round(1.0 / cfg.h_s))) == 0:
            self._track_convergence()
        if state.t_s >= self._next_check and len(buf) > 1 \
                and buf[-1].t_s - buf[0].t_s >= cfg.usable_window_s - 2 * cfg.h_s:
            self._next_check = state.t_s + cfg.usable_check_s
            self._skill_check()
        return True

    # -- parameters ------------------------------------------------------------------------
    def _bounds(self) -> list[tuple[tuple[int, float], ...]]:
        """Per lateral output the sign constraints (column, sign: coefficient x sign <= 0):
        its own state's coefficient and its own cross-flow drag term (``dissipative``)."""
        out = []
        ns = len(self.states)
        for o in self.outputs:
            own = {"v": "|v|v", "r": "|r|r"}.get(o)
            cons = []
            if self.cfg.dissipative:
                cons.append((self.states.index(o), 1.0))
            if self.cfg.dissipative and own in self.terms:
                cons.append((ns + 1 + self.terms.index(own), 1.0))
            out.append(tuple(cons))
        return out

    def _project(self, i: int, est: MisoEstimator) -> None:
        """Keep output ``i``'s estimate physical inside the regression: project theta onto the
        allowed set in the metric of P (the least-squares estimate given the bound, Goodwin &
        Sin's parameter projection), so the other columns take up what the bound removes
        instead of the bound being clipped after the fact. Bounds: the hull damps
        (``_bounds``); the bias term explains at most ``bias_max_deg`` of rudder and roll
        sensor bias, the sway row's also of the log's misalignment (e0 = -(B delta_b + A_phi
        phi_b + A_v v_b), docs/design.md sec. 5;
        Pollard 2003 sec. V.E.2)."""
        th, P = est.theta, est.P
        for j, sign in self._cons[i]:
            excess = sign * th[j]
            if excess > 0.0 and P[j, j] > 0.0:
                th -= P[:, j] * (sign * excess / P[j, j])
        if self._bias_col[i] >= 0 and self._bias_max > 0.0:
            # |e0| <= b (|B| + |A_phi|): a rudder and a roll sensor bias of up to b each, in the
            # sway row also a sway-angle bias (the log's misalignment, v' = sin(angle)): + b |A_v|
            # (the rudder's sway force alone is too small to bound it); the linear constraint
            # a . theta <= 0 with the signs of the present estimate, projected exactly (B, A_phi
            # and A_v move as well)
            j, ns, k = self._bias_col[i], len(self.states), self._bias_max
            a = np.zeros(len(th))
            a[j] = math.copysign(1.0, th[j])
            a[ns] = -k * math.copysign(1.0, th[ns])
            for c in (self._iphi, self._iv if self.outputs[i] == "v" else -1):
                if c >= 0:
                    a[c] = -k * math.copysign(1.0, th[c])
            excess = float(a @ th)
            if excess > 0.0:          # the bound holds mostly: P a only when it does not
                Pa = P @ a
                den = float(a @ Pa)
                if den > 0.0:
                    th -= Pa * (excess / den)

    def _project_surge(self) -> None:
        """The hull's resistance only ever takes speed away (``dissipative``): the surge's u and
        |u|u coefficients are <= 0, projected in the metric of P as ``_project`` does (the
        other columns take up what the bound removes). Without the bound a surge regression
        about one operating point (the speed regained after a turn, no shaft-speed data to
        anchor it) can find a positive slope: the containership's pull-out without RPM then
        accelerated past 9 m/s (U0 = 7) in the prediction."""
        if not self.cfg.dissipative:
            return
        est = self.surge_est
        assert est is not None
        th, P = est.theta, est.P
        for j in self._surge_cons:
            if th[j] > 0.0 and P[j, j] > 0.0:
                th -= P[:, j] * (th[j] / P[j, j])

    def _add_slow_bias(self) -> None:
        ns, ip = len(self.states), self._iphi
        B, A, E = [], [], []
        for est, j in zip(self.est, self._bias_col):
            if j >= 0:
                th = est.theta
                B.append(float(th[ns]))
                A.append(float(th[ip]) if ip >= 0 else 0.0)
                E.append(float(th[j]))
        if B:
            side = 0 if abs(self._r_turn) < _STRAIGHT_R_PRIME else (1 if self._r_turn > 0.0 else -1)
            self._slow_bias.add(B, A, E, side)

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

    def estimates(self) -> tuple[OutputEstimate, ...]:
        """Each output's parameter mean and covariance (P scaled by the residual variance)."""
        out = []
        ests = list(zip(self.outputs, self.est))
        if self.surge_est is not None:
            ests.append(("u", self.surge_est))
        for i, (o, e) in enumerate(ests):
            base = self.structure.lateral_columns(i) if o != "u" else self.surge_names
            cols = tuple(base) + tuple(f"c{j + 1}" for j in range(e.n - e.n_base))
            out.append(OutputEstimate(o, cols, _ro(e.theta), _ro(e.P * e.resid_var),
                                      float(e.resid_var), e.n_base))
        return tuple(out)

    def _eigs(self, A_p: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        if not np.all(np.isfinite(A_p)):
            return np.full(len(self.states), math.nan, dtype=complex)
        tau0 = cfg.h_s * cfg.u0_mps / cfg.length_m
        F = augmented_F(A_p, self.outputs, self.states, tau0, cfg.roll_row)
        return discrete_eigenvalues(F, tau0, cfg.u0_mps, cfg.length_m)

    def _skill_check(self) -> None:
        """Open-loop skill of the present model over the buffered window
        (companion.ident.skill), then the latch."""
        cfg = self.cfg
        A_p, _, _, _, _, N_p = self._lateral_params()
        if not (np.all(np.isfinite(A_p)) and np.all(np.isfinite(N_p))):
            return
        se = self.surge_est
        k = step_coefs(self.structure, [e.theta for e in self.est], [e.eps for e in self.est],
                       se.theta if se is not None else None)
        buf = self._buf
        t0 = buf[-1].t_s - cfg.usable_window_s - 1e-9
        start = next(i for i, rec in enumerate(buf) if rec.t_s >= t0)
        tail = list(itertools.islice(buf, start, None)) if start else buf
        self._skill, P, n = skill(k, tail, cfg.roll_row)
        self.hindcast = hc = hindcast(k, buf, cfg.roll_row)
        # A window whose aggregate change is below usable_min_change (straight running, or
        # sensor noise alone) is not judged.
        if P > n * cfg.usable_min_change ** 2 or hc.moved > cfg.usable_min_change ** 2:
            sk = self._skill["all"]
            self._judged += 1
            if self._judged == 1 and self.warm_start.startswith("accepted") and not sk <= cfg.usable_clear_skill:
                self._drop_warm_start(f"first check skill {sk:.2f} worse than the fall-back")
                return
            v = self._verdict(sk, hc)
            what = f"skill {sk:.2f}, path {hc.model_L:.2f} L, arc {hc.arc_L:.2f} L"
            growing = not self._max_growth <= cfg.usable_max_growth_1ps
            if growing and not self._latch.on:
                # a model with a fast unstable mode about the present state is not set usable
                self._latch.judge_verdict(min(v, 0), self.t_s, what, "", "")
                self._latch.reason = f"not usable: a mode grows at {self._max_growth:.3g}/s"
            else:
                wait = f"needs {self._latch.n_confirm} checks with skill below {cfg.usable_set_skill:g} " \
                       f"or a path within {cfg.usable_tie_L:g} L of the arc"
                self._latch.judge_verdict(v, self.t_s, what, "worse than the fall-back", wait)

    def _verdict(self, sk: float, hc: Hindcast) -> int:
        """Good (+1) when either check says so: the recent rates are better than persistence
        (skill below usable_set_skill), or the path over the hindcast ends no farther from the
        sailed track than the arc's within the tie band. Bad (-1) only when both condemn the
        model: the rate skill fails in a steady turn, where persistence of r is the exact
        answer and the model's path is as good, and the long path may lose to a lucky arc over
        helm reversals while the recent rates are right (bench/fleet.py, all ships)."""
        cfg = self.cfg
        path = self._judge.verdict(hc)
        if path > 0 or sk < cfg.usable_set_skill:
            return 1
        if path < 0 and not sk <= cfg.usable_clear_skill:
            return -1
        return 0

    def _track_convergence(self) -> None:
        cfg = self.cfg
        params = self._lateral_params()
        lam = self._eigs(params[0])
        finite = bool(np.all(np.isfinite(lam)))
        self._conv.add(self.t_s, lam, self.n_updates * cfg.h_s, cfg.h_s)
        self._max_growth = self._local_growth(params) if finite else math.inf
        self._update_usable(finite)
        # A published model whose mode about the present state grows too fast for one skill
        # check interval is cleared through the latch (held off for the dwell), not gated
        # state by state: a growth rate near the limit would otherwise flap usability.
        if self._max_growth > cfg.usable_max_growth_1ps:
            if not math.isfinite(self._growing_since):
                self._growing_since = self.t_s
            if self._latch.on and self.t_s - self._growing_since >= cfg.usable_check_s:
                self._latch.clear(self.t_s, f"a mode grows at {self._max_growth:.3g}/s")
        else:
            self._growing_since = math.nan

    def _local_growth(self, params: tuple | None = None) -> float:
        """Largest real part (1/s) of the model linearised about the present state: A' plus the
        nonlinear terms' Jacobian N' dt/dx' (numerical). Without terms it is the eigenvalue of
        the linear model; with them the linear part alone (the linearisation about straight
        running) may be unstable while the model is stable where the ship is."""
        cfg = self.cfg
        A_p, *_, N_p = params if params is not None else self._lateral_params()
        U = cfg.u0_mps
        if self.terms and self._prev is not None:
            U, x = self._prev.U_mps, dict(zip(self.states, self._prev.x))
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
        check sets and clears it otherwise)."""
        n_div = sum(e.n_divergences for e in self.est)
        if self.surge_est is not None:
            n_div += self.surge_est.n_divergences
        if n_div != self._n_div_seen or not finite:
            self._n_div_seen = n_div
            self._latch.clear(self.t_s, "estimator reset (divergence)" if finite else "non-finite parameters")
            self._buf.clear()

    @property
    def converged(self) -> bool:
        return self._conv.converged

    @property
    def usable(self) -> bool:
        """The latch, gated by stability: no mode growing faster than usable_max_growth_1ps
        for a skill-check interval (``_track_convergence``), and a finite growth."""
        return self._latch.on and math.isfinite(self._max_growth)

    @property
    def reason(self) -> str:
        """Why the model is (not) usable, in a few words (status, STATUSTEXT)."""
        if self._latch.on and not math.isfinite(self._max_growth):
            return "not usable: stability not known yet"
        return self._latch.reason

    def snapshot(self) -> IdentifiedModel:
        """The current model; cached until the next ``update`` (snapshot and params_row are both
        called at 1 Hz by the pipeline)."""
        if self._cache is not None and self._cache[0] == self.n_states:
            return self._cache[1]
        try:
            m = self._snapshot()
        except _NUMERIC as e:
            self.numeric_fault(f"snapshot: {type(e).__name__}: {e}")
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
        if self._slow_bias is not None and self._slow_bias.n:
            db, pb = self._slow_bias.solve()
            if A_phi is None:
                pb = math.nan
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
        conv = self.converged and finite
        usable = self.usable and finite
        n_div = sum(e.n_divergences for e in self.est)
        head = "converged" if conv else ("identifying" if self.n_updates else "no data")
        if usable and not conv:
            head = "usable (adapting)"
        head = f"{cfg.model} ({self.structure_reason}), {head}" if self.structure_reason != "configured" else head
        if cfg.surge != self.richest_surge:
            head += f", surge {cfg.surge} ({self.surge_reason})"
        if self.steering == "diff_thrust":
            head += ", steering: differential thrust"
        status = f"{head} ({self.reason}); updates {self.n_updates}, invalid {self.n_invalid}" \
                 f", gaps {self.n_gaps}, resets {sum(e.n_resets for e in self.est)}, divergences {n_div}"
        for n, what in ((self.n_absurd, "absurd states"), (self.n_numeric, "numeric faults"),
                        (self.n_rejected, "diverged predictions")):
            if n:
                status += f", {what} {n}"
        status += "; " + " ".join(statuses)
        if self.warm_start.startswith(("refused", "dropped")):
            status += f"; warm start {self.warm_start}"
        return IdentifiedModel(
            kind=cfg.model, outputs=self.outputs, states=self.states, h_s=cfg.h_s, length_m=L,
            u0_mps=U0, t_s=self.t_s, A_p=_ro(A_p), B_p=_ro(B_p), e0_p=_ro(e0_p), C=_ro(C),
            eps=_ro(eps), surge_kind=cfg.surge, surge_a=_ro(sa), surge_C=_ro(sC),
            surge_eps=_ro(seps), n_ref_rpm=cfg.n_ref_rpm, A=_ro(A), B=_ro(B), eig=_ro(eig),
            bias_rudder_rad=db, bias_roll_rad=pb, K_nomoto_1ps=K, T_nomoto_s=T, traces=traces,
            conds=conds, converged=conv, usable=usable, status=status, n_updates=self.n_updates,
            terms=self.terms, N_p=_ro(N_p), surge_terms=tuple(self.structure.surge_terms),
            skill=dict(self._skill), structure=self.structure, estimates=self.estimates())

    def params_row(self) -> dict[str, float]:
        return self.snapshot().params_row()

    # -- warm start (companion.ident.persistence) -----------------------------------------------
    def to_dict(self) -> dict:
        """JSON-serialisable state for the next run's warm start."""
        from companion.ident.persistence import identifier_to_dict
        return identifier_to_dict(self)

    @classmethod
    def from_dict(cls, d: dict, cfg: IdentConfig | None = None, vessel: str = "") -> Identifier:
        """Warm start from ``d``; refused (a fresh identifier whose ``warm_start`` says why)
        when the file is for another structure, ship scale or vessel."""
        from companion.ident.persistence import identifier_from_dict
        return identifier_from_dict(cls, d, cfg, vessel)
