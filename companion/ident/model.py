"""The identified ship model: one definition of each structure's step (Pollard 2003 eq.
4.15-4.19; docs/design.md sec. 4), used by identification (the skill check), the predictor, the
current observer and the uncertainty corridor.

Structures (``STRUCTURES``), prime-I states ``x' = (v/U, pL/U, rL/U, phi)``:

- ``yaw``: r only (first-order Nomoto); ``sway_yaw``: v, r; ``sway_roll_yaw``: v, p, r with phi
  as a regressor (its integration is known a priori, not estimated).
- Each output's regressor is ``[states', delta_R, terms', 1]`` (the bias column switchable),
  then the ELS noise terms ``eps[k-1..k-nc]`` (companion.ident.els). The rate form (delta
  operator, docs/design.md sec. 3) is ``x'_o += tau (A'_o x' + B'_o delta + e0'_o + N'_o t(x')
  [+ C_o eps on the first step])`` with ``tau = h U / L``.
- Surge (table 4.4): ``constant`` or ``nonlinear`` (eq. 2.6 on the scaled columns of
  companion.ident.terms): ``u += h acc U0^2 / L``; ``constant_shaft`` is eq. 2.6 without the
  shaft-speed columns (a ship without RPM data: the constant thrust is in the bias column).

``lateral_step`` and ``surge_step`` below are plain arithmetic on Python floats or numpy arrays
(``StepCoefs`` holds per-output coefficients as floats for one model, as arrays of shape (N,)
for an ensemble of N parameter draws), so one ensemble prediction is one array integration.
``IdentifiedModel`` (the identifier's snapshot) binds them to float coefficients;
``IdentifiedModel.ensemble`` binds them to draws. ``IdentifiedModel.estimates`` gives each
output's parameter mean and covariance (P scaled by the residual variance) as named records.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import ClassVar, NamedTuple

import numpy as np

from companion.ident.terms import (
    LATERAL_TERM_EXPR,
    SURGE_COLUMN_EXPR,
    SURGE_SCALE,
    TERM_STATES,
    sgnsqrt,
    surge_names,
)

# kind: (outputs, model states), in the order v, p, r, phi
STRUCTURES = {
    "yaw": (("r",), ("r",)),
    "sway_yaw": (("v", "r"), ("v", "r")),
    "sway_roll_yaw": (("v", "p", "r"), ("v", "p", "r", "phi")),
}
# surge forms: u held (table 4.4 case 1); eq. 2.6 with the shaft speed (case 2); eq. 2.6 with
# the shaft held at an unmeasured constant speed (no RPM data: its thrust in the bias column)
SURGE_KINDS = ("constant", "nonlinear", "constant_shaft")


@dataclass(frozen=True)
class Structure:
    """What a model is, independent of its parameter values: the lateral structure, its terms,
    the surge form and the prime-I scales. Recorded in the model file (a warm start into a
    different structure is refused, companion.ident.persistence)."""

    kind: str
    terms: tuple[str, ...]
    bias: tuple[bool, ...]          # per output: the regressor has a bias column
    surge: str                      # SURGE_KINDS: constant | nonlinear | constant_shaft
    surge_terms: tuple[str, ...]
    length_m: float
    u0_mps: float
    h_s: float
    n_ref_rpm: float
    roll_row: str                   # a-priori phi row: euler | trapezoid

    @property
    def outputs(self) -> tuple[str, ...]:
        return STRUCTURES[self.kind][0]

    @property
    def states(self) -> tuple[str, ...]:
        return STRUCTURES[self.kind][1]

    def lateral_columns(self, i: int) -> tuple[str, ...]:
        """Names of output ``i``'s base regressor columns."""
        return self.states + ("delta",) + self.terms + (("1",) if self.bias[i] else ())

    @property
    def surge_regressed(self) -> bool:
        """The surge is an identified equation (not held)."""
        return self.surge != "constant"

    @property
    def surge_thrust(self) -> bool:
        """The surge equation has the shaft-speed input n|n|."""
        return self.surge == "nonlinear"

    @property
    def surge_columns(self) -> tuple[str, ...]:
        return surge_names(self.surge_terms, self.surge_thrust)

    @staticmethod
    def usable_terms(kind: str, terms: tuple[str, ...]) -> tuple[str, ...]:
        """The terms whose states the structure has (v terms leave the yaw model, phi terms
        leave the models without roll)."""
        have = set(STRUCTURES[kind][1])
        return tuple(t for t in terms if TERM_STATES[t] <= have)


def _lateral_rate_exprs(s: Structure) -> list[str]:
    """Output i's prime-I rate A'_i x' + B'_i delta + e0'_i + N'_i t as text (coefficient
    names ``a{i}_{j}``, ``b{i}``, ``e{i}``, ``n{i}_{j}``; terms ``t{j}``; states v, p, r, f)."""
    var = {"v": "v", "p": "p", "r": "r", "phi": "f"}
    out = []
    for i in range(len(s.outputs)):
        parts = [f"a{i}_{j} * {var[x]}" for j, x in enumerate(s.states)] + [f"b{i} * d"]
        if s.bias[i]:
            parts.append(f"e{i}")
        parts += [f"n{i}_{j} * t{j}" for j in range(len(s.terms))]
        out.append(" + ".join(parts))
    return out


def _coef_names(s: Structure) -> list[str]:
    """The flat coefficient order: per output [A', B', (e0'), N'] (``StepCoefs.c``)."""
    names = []
    for i in range(len(s.outputs)):
        names += [f"a{i}_{j}" for j in range(len(s.states))] + [f"b{i}"]
        names += [f"e{i}"] if s.bias[i] else []
        names += [f"n{i}_{j}" for j in range(len(s.terms))]
    return names


class _StepText(NamedTuple):
    """The generated text of one structure's step (``_step_text``): the lateral step's
    statements (``lateral``, ending in the ``lat_ret`` expression), the term and rate
    expressions, the surge acceleration, and the constants the text uses."""

    lateral: list[str]
    lat_ret: str
    terms: list[str]
    rates: list[str]
    acc: str
    consts: dict


def _step_text(s: Structure, array: bool) -> _StepText:
    """The step of structure ``s`` as text (Pollard 2003 eq. 4.15-4.19, 2.6): one definition
    for the step functions of ``_compile`` and the predictor's inlined path (``inline_step``)."""
    no = len(s.outputs)
    q = _lateral_rate_exprs(s)
    terms = [f"t{j} = {LATERAL_TERM_EXPR[t]}" for j, t in enumerate(s.terms)]
    # |v|, |r|, |phi| computed once per step when several terms use them (the same values)
    for x, name in (("abs(v)", "av"), ("abs(r)", "ar"), ("abs(f)", "af")):
        if sum(t.count(x) for t in terms) > 1:
            terms = [f"{name} = {x}"] + [t.replace(x, name) for t in terms]
    sn = s.surge_columns
    acc = " + ".join([f"s{j} * {SURGE_COLUMN_EXPR[n]}" for j, n in enumerate(sn[:-1])]
                     + [f"s{len(sn) - 1}"])
    # constant products computed once (the same doubles), sgnsqrt inlined on floats
    for prod, name in (("(U0 * U0)", "U0U0"), ("(U0 * n_ref)", "U0nref"), ("(n_ref * n_ref)", "nref2")):
        acc = acc.replace(prod, name)
    if not array:
        acc = acc.replace("sgnsqrt(nn)", "_copysign(_sqrt(abs(nn)), nn)")
    floor = "U = _max(U_mps, 1e-3)" if array else "U = U_mps if U_mps > 1e-3 else 1e-3"
    floor1 = (["if U1_mps is not None:", "    U = _max(U1_mps, 1e-3)"] if array else
              ["if U1_mps is not None and U1_mps > 1e-3:", "    U = U1_mps"])
    # a state the structure does not output is held (v) or zero (p)
    back = {"v": "v_mps", "p": "0.0", "r": "r_radps"}
    for i, o in enumerate(s.outputs):
        back[o] = f"({o} + tau * q{i}) * {'U' if o == 'v' else 'kU'}"
    # the shaft-speed ratio n|n| / n_ref^2 of the slipstream term (1 without a thrust input)
    sn_line = ([("sn = 1.0 if nn is None else _where(nn > 0.0, nn / nref2, 1.0)" if array else
                 "sn = nn / nref2 if nn is not None and nn > 0.0 else 1.0")]
               if any("sn" in x for x in terms) else [])
    lateral = [floor, "tau = h * U / L", "v = v_mps / U", "p = p_radps * L / U", "r = r_radps * L / U",
               "f = phi_rad", "k = u0sq / (U * U)", *sn_line, *terms, *(f"q{i} = {e}" for i, e in enumerate(q)),
               "if first:", "    " + "; ".join(f"q{i} = q{i} + ce{i}" for i in range(no)), *floor1,
               "kU = U / L"]
    consts = {"h": s.h_s, "L": s.length_m, "U0": s.u0_mps, "u0sq": s.u0_mps ** 2,
              "U0U0": s.u0_mps * s.u0_mps, "U0nref": s.u0_mps * s.n_ref_rpm, "nref2": s.n_ref_rpm * s.n_ref_rpm,
              "n_ref": s.n_ref_rpm}
    return _StepText(lateral, ", ".join(back[o] for o in ("v", "p", "r")), terms, q, acc, consts)


@lru_cache(maxsize=64)
def _compile(s: Structure, array: bool):
    """The step functions of structure ``s`` (Pollard 2003 eq. 4.15-4.19, 2.6), generated once
    from the rate and term expressions so the same arithmetic runs on floats (the predictor's
    inner loop, ~1.5 us a step) and on arrays over an ensemble (``array``: numpy floors and
    sign functions). Returns ``make(c, ce, sa, sce)`` -> (lateral, rates, surge, surge_acc)."""
    t = _step_text(s, array)
    ind = "\n        "
    src = f"""
def make(c, ce, sa, sce):
    {_unpack(s)}

    def lateral(v_mps, p_radps, r_radps, phi_rad, d, U_mps, first, U1_mps=None, nn=None):
        {ind.join(t.lateral)}
        return {t.lat_ret}

    def rates(v, p, r, f, d, k, sn=1.0):
        {ind.join(t.terms) or "pass"}
        return {", ".join(t.rates)},

    def surge_acc(u, v, r, dsq, nn):
        return {t.acc}

    def surge(u, v, r, dsq, nn, first):
        if not has_surge:
            return u
        acc = {t.acc}
        if first:
            acc = acc + sce
        return u + h * acc * u0sq / L

    return lateral, rates, surge, surge_acc
"""
    ns = {**t.consts, "_copysign": math.copysign, "_sqrt": math.sqrt, "has_surge": s.surge_regressed,
          "_max": np.maximum, "_where": np.where, "abs": np.abs if array else abs,
          "sgnsqrt": (lambda x: np.sign(x) * np.sqrt(np.abs(x))) if array else sgnsqrt}
    exec(compile(src, f"<model step {s.kind}>", "exec"), ns)  # noqa: S102 (generated above)
    return ns["make"]


def _unpack(s: Structure) -> str:
    """The statement binding ``c, ce, sa`` (``StepCoefs``) to the coefficient names of the text."""
    names = _coef_names(s)
    no, nsurge = len(s.outputs), len(s.surge_columns)
    return (f"{', '.join(names)}{',' if len(names) == 1 else ''} = c\n    "
            f"{', '.join(f'ce{i}' for i in range(no))}, = ce\n    "
            f"{', '.join(f's{j}' for j in range(nsurge))}, = sa")


_IDENT = re.compile(r"\b[A-Za-z_][A-Za-z0-9_]*\b")


def inline_step(s: Structure, names: dict[str, str]) -> tuple[str, list[str], dict]:
    """One float step of ``s`` as statements for a caller's loop (the predictor's path,
    companion.predict.predictor): the surge then the lateral step of ``_compile``, the same
    text and so the same float operations, with no call between. ``names`` maps the steps'
    inputs and outputs to the caller's variables: ``u v p r phi delta dsq nn U U1 first`` in,
    ``u1 v1 p1 r1`` out (``hold_u`` true: the surge held, as without a thrust input). The
    steps' own locals and constants get an ``m_`` prefix. Returns (the coefficients' unpacking
    from ``c, ce, sa, sce``, the step's lines, the constants' namespace)."""
    t = _step_text(s, False)
    consts = {"m_" + k: v for k, v in t.consts.items()}
    coefs = set(_coef_names(s)) | {f"ce{i}" for i in range(len(s.outputs))} \
        | {f"s{j}" for j in range(len(s.surge_columns))} | {"sce"}
    keep = coefs | {"abs", "if", "else", "and", "not", "is", "None", "_copysign", "_sqrt"}

    def renamer(params: dict[str, str]):
        def sub(m: re.Match) -> str:
            w = m.group(0)
            if w in params:
                return params[w]
            return w if w in keep else "m_" + w
        return lambda text: _IDENT.sub(sub, text)

    lat = renamer({"v_mps": names["v"], "p_radps": names["p"], "r_radps": names["r"], "phi_rad": names["phi"],
                   "d": names["delta"], "U_mps": names["U"], "U1_mps": names["U1"], "first": names["first"],
                   "nn": names["nn"]})
    sur = renamer({"u": names["u"], "v": names["v"], "r": names["r"], "dsq": names["dsq"], "nn": names["nn"],
                   "first": names["first"]})
    u1 = names["u1"]
    lines = [f"if {names['hold_u']}:", f"    {u1} = {names['u']}"]
    if s.surge_regressed:
        lines += ["else:", f"    {sur('acc')} = {sur(t.acc)}", f"    if {names['first']}:",
                  f"        {sur('acc')} = {sur('acc')} + sce",
                  f"    {u1} = {sur('u + h * acc * u0sq / L')}"]
    else:
        lines = [f"{u1} = {names['u']}"]
    lines += [f"{names['U1']} = {names['U1_expr']}"]
    lines += [lat(x) for x in t.lateral]
    lines += [f"{names['v1']}, {names['p1']}, {names['r1']} = {lat(t.lat_ret)}"]
    consts.update({"_copysign": math.copysign, "_sqrt": math.sqrt, "abs": abs})
    return _unpack(s), lines, consts


class StepCoefs(NamedTuple):
    """One model's (or one ensemble's) bound step functions and the coefficients they use."""

    c: tuple                 # flat lateral coefficients (_coef_names): floats or arrays (N,)
    ce: tuple                # per output C . eps (first step)
    sa: tuple                # surge coefficients (surge_names), zeros for constant surge
    sce: object              # surge C . eps
    lateral: Callable        # (v, p, r, phi, delta, U, first, U1=None) -> (v, p, r)
    rates: Callable          # (v', p', r', phi, delta, k) -> prime-I rates of the outputs
    surge: Callable          # (u, v, r, dsq, nn, first) -> u[k+1]
    surge_acc: Callable      # (u, v, r, dsq, nn) -> scaled surge acceleration
    structure: Structure


def step_coefs(s: Structure, thetas, eps, surge_theta=None, surge_eps=None) -> StepCoefs:
    """Bind the step of ``s`` to per-output parameter vectors in the estimators' layout
    ``[states, delta, terms, (1), c_1..c_nc]``. ``thetas[i]`` of shape (n,) gives floats;
    of shape (N, n) an ensemble of N draws (column j is ``theta[..., j]``)."""
    ns, nt = len(s.states), len(s.terms)
    ths = [np.asarray(th, dtype=float) for th in thetas]
    st = np.asarray(surge_theta, dtype=float) if surge_theta is not None else None
    array = any(th.ndim > 1 for th in ths) or (st is not None and st.ndim > 1)

    def cols(th):   # columns as floats (one model) or arrays (ensemble)
        return th.tolist() if th.ndim == 1 else list(np.moveaxis(th, -1, 0))

    def scalar(x):
        return float(x) if np.ndim(x) == 0 else x

    c: list = []
    ce: list = []
    for i, th in enumerate(ths):
        nb = ns + 1 + nt + int(s.bias[i])
        t = cols(th)
        c += t[:ns + 1]
        c += [t[ns + 1 + nt]] if s.bias[i] else []
        c += t[ns + 1: ns + 1 + nt]
        C = th[..., nb:]
        ce.append(scalar(C @ np.asarray(eps[i], dtype=float)) if C.shape[-1] else 0.0)
    nsurge = len(s.surge_columns)
    sa: tuple = (0.0,) * nsurge
    sce: object = 0.0
    if s.surge_regressed and st is not None:
        sa = tuple(cols(st)[:nsurge])
        sC = st[..., nsurge:]
        if sC.shape[-1] and surge_eps is not None:
            sce = scalar(sC @ np.asarray(surge_eps, dtype=float))
    fns = _compile(s, array)(tuple(c), tuple(ce), sa, sce)
    return StepCoefs(tuple(c), tuple(ce), sa, sce, *fns, structure=s)


class OutputEstimate(NamedTuple):
    """One output's parameter estimate (thesis III.B.6: each output its own MISO ELS).

    ``theta`` in the layout of ``columns`` (base columns, then the ELS noise terms c_1..c_nc);
    ``cov`` = P sigma2, the parameter covariance under the least-squares model, with
    ``sigma2`` the residual variance of the regression output (exponentially weighted over
    the forgetting memory)."""

    output: str
    columns: tuple[str, ...]
    theta: np.ndarray
    cov: np.ndarray
    sigma2: float
    n_base: int


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float if not np.iscomplexobj(a) else complex)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class IdentifiedModel:
    """An immutable identified model (``companion.core.state.PredictionModel``).

    ``A_p`` (n_out x n_states), ``B_p``, ``e0_p``: prime-I continuous-rate parameters (delta
    form); ``C``/``eps``: ELS noise coefficients and latest posterior residuals per output;
    ``A``/``B``: dimensional continuous matrices (matrix log, eq. 4.10) in state order
    ``states``; ``eig``: their eigenvalues (1/s); biases in rad (measured = true + bias);
    ``terms``/``N_p``: nonlinear steering terms and their prime-I rate coefficients
    (n_out x n_terms); ``surge_terms``: extra surge columns; ``skill``: per-output open-loop
    simulation error relative to persistence over the last usability window;
    ``estimates``: per-output mean and covariance (``OutputEstimate``), for the corridor.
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
    structure: Structure | None = None
    estimates: tuple[OutputEstimate, ...] = ()

    # -- PredictionModel -------------------------------------------------------------------
    name: ClassVar[str] = "model"
    prime_I: ClassVar[bool] = True   # lateral_step takes the next step's speed (U1_mps)

    def __post_init__(self) -> None:
        s = self.structure or Structure(
            kind=self.kind, terms=tuple(self.terms), bias=(True,) * len(self.outputs),
            surge=self.surge_kind, surge_terms=tuple(self.surge_terms), length_m=self.length_m,
            u0_mps=self.u0_mps, h_s=self.h_s, n_ref_rpm=self.n_ref_rpm, roll_row="trapezoid")
        object.__setattr__(self, "structure", s)
        k = step_coefs(s, self._thetas(), self.eps, self._surge_theta(), self.surge_eps)
        object.__setattr__(self, "_k", k)
        # the bound step functions themselves as this model's steps (no call in between; the
        # methods below document them)
        object.__setattr__(self, "lateral_step", k.lateral)
        object.__setattr__(self, "surge_step", k.surge)

    def _thetas(self) -> list[np.ndarray]:
        """Per-output parameter vectors in the estimators' layout (structure ``bias`` decides
        whether the e0 column is there)."""
        s = self.structure
        out = []
        for i in range(len(self.outputs)):
            parts = [self.A_p[i], [self.B_p[i]], self.N_p[i] if self.N_p.size else []]
            if s.bias[i]:
                parts.append([self.e0_p[i]])
            parts.append(self.C[i] if self.C.size else [])
            out.append(np.concatenate([np.asarray(p, dtype=float) for p in parts]))
        return out

    def _surge_theta(self) -> np.ndarray:
        return np.concatenate([np.asarray(self.surge_a, float), np.asarray(self.surge_C, float)])

    @property
    def step_coefs(self) -> StepCoefs:
        """The bound step (float coefficients) that ``lateral_step`` and ``surge_step`` run;
        the predictor's path inlines it (companion.predict.predictor, ``inline_step``)."""
        return self._k  # type: ignore[attr-defined]

    @property
    def needs_thrust(self) -> bool:
        """The surge step uses the thrust input n|n| (without it the predictor holds u; the
        constant-shaft surge does not use it)."""
        assert self.structure is not None
        return self.structure.surge_thrust

    def lateral_step(self, v: float, p: float, r: float, phi: float, delta_R_rad: float,
                     U_mps: float, first: bool, U1_mps: float | None = None,
                     n_abs_n_rpm2: float | None = None) -> tuple[float, float, float]:
        """[v p r][k+1] (``lateral_step`` of this module with this model's coefficients);
        ``n_abs_n_rpm2`` the shaft speed for the slipstream term (None: n_ref)."""
        return self._k.lateral(v, p, r, phi, delta_R_rad, U_mps, first, U1_mps, n_abs_n_rpm2)

    def surge_step(self, u: float, v: float, r: float, delta_sq_rad2: float,
                   n_abs_n_rpm2: float, first: bool) -> float:
        return self._k.surge(u, v, r, delta_sq_rad2, n_abs_n_rpm2, first)

    # -- ensembles (uncertainty corridor) -----------------------------------------------------
    def ensemble(self, thetas, surge_theta=None) -> EnsembleModel:
        """The same model with parameter draws: ``thetas[i]`` of shape (N, n_i) per lateral
        output in the layout of ``estimates[i].columns``, ``surge_theta`` (N, n_u) or None (the
        mean surge)."""
        n = len(thetas[0])
        st = np.tile(self._surge_theta(), (n, 1)) if surge_theta is None else surge_theta
        draws = dict(zip(self.outputs, thetas))
        draws["u"] = st
        return EnsembleModel(self, step_coefs(self.structure, thetas, self.eps, st, self.surge_eps), draws)

    def draw(self, n: int, rng: np.random.Generator) -> EnsembleModel:
        """``n`` parameter draws from N(theta, P sigma2) of every output (base columns; the
        ELS noise coefficients stay at their mean); member 0 is the mean model."""
        lat = []
        sur = None
        for est in self.estimates:
            th = np.tile(est.theta, (n, 1))
            nb = est.n_base
            cov = est.cov[:nb, :nb]
            if n > 1 and np.all(np.isfinite(cov)) and est.sigma2 > 0:
                th[1:, :nb] = rng.multivariate_normal(est.theta[:nb], 0.5 * (cov + cov.T),
                                                      size=n - 1, method="eigh")
            if est.output == "u":
                sur = th
            else:
                lat.append(th)
        return self.ensemble(lat, sur)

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
        assert self.structure is not None
        if self.structure.surge_regressed:
            L, U0, h, nr = self.length_m, self.u0_mps, self.h_s, self.n_ref_rpm
            k = h * U0 * U0 / L                     # du per step per unit scaled acceleration
            for name, ai in zip(self.structure.surge_columns, self.surge_a):
                si = SURGE_SCALE[name](U0, L, nr)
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
        for k in list(self.outputs) + (["u"] if self.surge_kind != "constant" else []) + ["all"]:
            row[f"skill_{k}"] = float(self.skill.get(k, math.nan))
        return row


class EnsembleModel:
    """N parameter draws of one identified model, stepped together: the ``PredictionModel``
    steps with arrays of shape (N,) for the states (inputs may be scalars)."""

    prime_I = True

    def __init__(self, base: IdentifiedModel, coefs: StepCoefs, draws: dict[str, np.ndarray]) -> None:
        self.base = base
        self.coefs = coefs
        self.draws = draws            # output -> (N, n) parameter vectors (estimates' layout)
        self.h_s = base.h_s
        self.usable = base.usable
        self.name = base.name
        self.bias_roll_rad = base.bias_roll_rad
        self.needs_thrust = base.needs_thrust
        self.n = len(draws["u"])

    def lateral_step(self, v, p, r, phi, delta_R_rad, U_mps, first, U1_mps=None, n_abs_n_rpm2=None):
        return self.coefs.lateral(v, p, r, phi, delta_R_rad, U_mps, first, U1_mps, n_abs_n_rpm2)

    def surge_step(self, u, v, r, delta_sq_rad2, n_abs_n_rpm2, first):
        return self.coefs.surge(u, v, r, delta_sq_rad2, n_abs_n_rpm2, first)
