"""The fleet: every ship the simulator can play, with its particulars and state layout, and
Froude scaling of any of them (docs/simulator.md "Fleet").

All models share one state order ``[u v r north east psi p phi delta n]`` (+ ``delta2 n2``
for two shafts/rudders, + ship-specific extras) and one derivative signature
``xdot(x, delta_c, n_c_rpm, dmax, ddmax, cur_n, cur_e, tau_K, tau_N)``, so the simulator,
held-order truth, sensors and outputs work for all of them.

Froude scaling at length ratio s (model / ship, e.g. 1/50): lengths x s, times, speeds x
sqrt(s), rates and shaft speeds / sqrt(s), angles and accelerations unchanged. It is applied
to the equations themselves (:func:`froude_scaled`), so the scaled trajectory in units of L
and L/U0 is the full-scale one to rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from sim_bridge.ships import containership as cs
from sim_bridge.ships import kvlcc2 as kv
from sim_bridge.ships import lcontainer as lc
from sim_bridge.ships import otter as ot

# per-state kinds for Froude scaling: model = full * factor(kind)
_VEL, _RATE, _POS, _ANG, _RPM = "vel", "rate", "pos", "ang", "rpm"
_COMMON = (_VEL, _VEL, _RATE, _POS, _POS, _ANG, _RATE, _ANG, _ANG, _RPM)
_TWIN = _COMMON + (_ANG, _RPM)
_OTTER = _TWIN + (_VEL, _RATE, _POS, _ANG)


@dataclass(frozen=True)
class ShipSpec:
    """One ship: particulars, defaults and its model. ``rudders`` 0 = steered by
    differential thrust (the steering order is then a rudder-equivalent angle, full
    differential at ``rudder_limit_deg``). ``roll`` False = no roll equation (phi = 0)."""

    name: str
    title: str
    length_m: float
    u0_mps: float
    n0_rpm: float
    n_max_rpm: float
    n_min_rpm: float              # lowest shaft order the model accepts
    rudder_limit_deg: float       # default limit (stock)
    rudder_rate_dps: float
    rudders: int
    shafts: int
    roll: bool
    step_s: float                 # default integration step
    xdot: Callable
    kinds: tuple[str, ...]
    extra0: tuple[float, ...] = ()   # initial values of states beyond the common/twin ones
    linear_u0: bool = False       # the model takes U0 as an extra argument (Lcontainer.m)
    scale: float = 1.0            # Froude length ratio model/ship (1 = full scale)
    source: str = ""

    @property
    def time_s(self) -> float:
        """L / U0, the ship's time unit."""
        return self.length_m / self.u0_mps

    def scaled(self, s: float) -> ShipSpec:
        """This ship Froude-scaled by length ratio ``s`` (model/ship, e.g. 1/50)."""
        if not (math.isfinite(s) and 0.0 < s <= 1.0):
            raise ValueError(f"scale {s} out of range; give a model/ship length ratio in (0, 1], e.g. 1:50")
        if s == 1.0:
            return self
        q = math.sqrt(s)
        tag = f"{self.name}@1:{1.0 / s:g}"
        return replace(self, name=tag, title=f"{self.title}, Froude scale 1:{1.0 / s:g}",
                       length_m=self.length_m * s, u0_mps=self.u0_mps * q,
                       n0_rpm=self.n0_rpm / q, n_max_rpm=self.n_max_rpm / q,
                       n_min_rpm=self.n_min_rpm / q, rudder_rate_dps=self.rudder_rate_dps / q,
                       step_s=self.step_s * q,
                       extra0=tuple(v * _factor(k, s) for v, k in zip(self.extra0, self.kinds[-len(self.extra0):]))
                       if self.extra0 else (),
                       xdot=froude_scaled(self.xdot, self.kinds, s, self.linear_u0),
                       scale=self.scale * s)


def _factor(kind: str, s: float) -> float:
    q = math.sqrt(s)
    return {_VEL: q, _RATE: 1.0 / q, _POS: s, _ANG: 1.0, _RPM: 1.0 / q}[kind]


def froude_scaled(f: Callable, kinds: tuple[str, ...], s: float, linear_u0: bool = False) -> Callable:
    """The derivative of the Froude-scaled ship from the full-scale one ``f``: the model state
    x_m = c x_f (c per state kind) and model time t_m = sqrt(s) t_f, so
    dx_m/dt_m = (c / sqrt(s)) dx_f/dt_f. Inputs: rpm orders x sqrt(s) back to full scale,
    the rudder rate limit x sqrt(s), the current / sqrt(s); angles and the nondimensional
    disturbances pass unchanged."""
    q = math.sqrt(s)
    c = [_factor(k, s) for k in kinds]
    inv = [1.0 / ci for ci in c]
    out = [ci / q for ci in c]

    def xdot(x, delta_c, n_c_rpm, dmax, ddmax, cur_n=0.0, cur_e=0.0, tau_K=0.0, tau_N=0.0, *extra):
        xf = [xi * k for xi, k in zip(x, inv)]
        ex = tuple(e / q for e in extra) if linear_u0 else extra   # Lcontainer U0 is a speed
        d = f(xf, delta_c, n_c_rpm * q, dmax, ddmax * q, cur_n / q, cur_e / q, tau_K, tau_N, *ex)
        return [di * k for di, k in zip(d, out)]

    return xdot


def _containership(twin: bool = False) -> ShipSpec:
    return ShipSpec(
        name="containership", title="Fossen containership (MSS container.m, Son & Nomoto 1982)",
        length_m=cs.L, u0_mps=7.0, n0_rpm=cs.steady_n_rpm(7.0), n_max_rpm=cs.N_MAX_RPM, n_min_rpm=1.0,
        rudder_limit_deg=cs.RUDDER_LIMIT_DEG, rudder_rate_dps=cs.RUDDER_RATE_DPS,
        rudders=2 if twin else 1, shafts=2 if twin else 1, roll=True, step_s=0.1,
        xdot=cs.xdot_twin if twin else cs.xdot, kinds=_TWIN if twin else _COMMON,
        source="MSS container.m; checked against MSS runs (tests/test_sim_reference.py)")


def _lcontainer() -> ShipSpec:
    return replace(_containership(), name="lcontainer", title="linear containership (MSS Lcontainer.m)",
                   xdot=lc.xdot, kinds=_COMMON[:9], linear_u0=True,
                   source="MSS Lcontainer.m; checked against MSS runs (tests/test_sim_reference.py)")


def _kvlcc2() -> ShipSpec:
    n0 = kv.steady_n_rpm(kv.U0_MPS)
    return ShipSpec(
        name="kvlcc2", title="KVLCC2 VLCC, MMG standard method (Yasukawa & Yoshimura 2015)",
        length_m=kv.L, u0_mps=kv.U0_MPS, n0_rpm=n0, n_max_rpm=1.3 * n0, n_min_rpm=1.0,
        rudder_limit_deg=kv.RUDDER_LIMIT_DEG, rudder_rate_dps=kv.RUDDER_RATE_DPS,
        rudders=1, shafts=1, roll=False, step_s=0.2, xdot=kv.xdot, kinds=_COMMON,
        source="Yasukawa & Yoshimura 2015 tables 1-5; checked in tests/test_fleet_ships.py")


def _otter() -> ShipSpec:
    u0 = 1.5
    return ShipSpec(
        name="otter", title="Otter USV, 2 m catamaran, differential thrust (MSS otter.m)",
        length_m=ot.L, u0_mps=u0, n0_rpm=ot.steady_n_rpm(u0), n_max_rpm=ot.N_MAX_RPM,
        n_min_rpm=ot.N_MIN_RPM, rudder_limit_deg=35.0, rudder_rate_dps=1e3,
        rudders=0, shafts=2, roll=True, step_s=0.05, xdot=ot.xdot, kinds=_OTTER,
        extra0=tuple(ot.initial_extra()),
        source="MSS otter.m / Python Vehicle Simulator otter.py; checked in tests/test_fleet_ships.py")


SHIPS: dict[str, Callable[[], ShipSpec]] = {
    "containership": _containership,
    "lcontainer": _lcontainer,
    "kvlcc2": _kvlcc2,
    "otter": _otter,
}


def get_ship(name: str, scale: float = 1.0, twin: bool = False) -> ShipSpec:
    """The ship ``name`` (see SHIPS), Froude-scaled by ``scale`` (model/ship)."""
    if name not in SHIPS:
        raise ValueError(f"unknown ship {name!r}; choose one of: {', '.join(SHIPS)}")
    if twin and name != "containership":
        raise ValueError(f"--twin is for the containership only ({name} has its own layout)")
    spec = _containership(True) if twin else SHIPS[name]()
    return spec.scaled(scale)


def parse_scale(text: str) -> float:
    """'1:50' or '0.02' -> 0.02 (ValueError with a usable message)."""
    t = text.strip()
    try:
        if ":" in t:
            a, b = (float(p) for p in t.split(":"))
            s = a / b
        else:
            s = float(t)
    except (ValueError, ZeroDivisionError):
        raise ValueError(f"scale {text!r}: give a model:ship ratio, e.g. 1:50") from None
    if not (math.isfinite(s) and 0.0 < s <= 1.0):
        raise ValueError(f"scale {text!r}: the ratio must be in (0, 1], e.g. 1:50")
    return s
