"""The truth simulator: a ship of the fleet + integrator + environment + scenario
(docs/simulator.md).

Sans-I/O: a plain object advanced one fixed step at a time. At every sample the scenario's
orders are decided from the state at t_k *before* the step and held over [t_k, t_k + h)
(docs/containership.md sec. 5.1), unless an external helm override (RC override, SITL servos) is set.
Positions are flat-earth NED from the configured origin (companion.core.geo.LocalFrame).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field

from companion.core.geo import LocalFrame
from companion.formats.truth import NAN, TruthSample
from sim_bridge.ships import containership as cs
from sim_bridge.ships import kvlcc2 as kv
from sim_bridge.ships.registry import SHIPS, ShipSpec, get_ship
from sim_bridge.sim.environment import WaveConfig, WaveDisturbance, current_ned, relative_wind
from sim_bridge.sim.integrators import INTEGRATORS

MODELS = ("nonlinear", "linear")
N0_RPM = 66.8523219694  # container.m straight-line equilibrium at 7.0 m/s (docs/containership.md 5.1)
STOPPED_ERRORS = (cs.ShipStoppedError, kv.ShipStoppedError)


class SimulationError(RuntimeError):
    """The simulation cannot continue (non-finite state)."""


@dataclass
class SimConfig:
    """Simulator settings. ``None`` = the ship's own default (docs/simulator.md "Fleet");
    for the containership these are the reference truth runs (stock 10 deg rudder)."""

    model: str = "nonlinear"            # containership only: "nonlinear" | "linear" (Lcontainer.m)
    ship: str = "containership"         # one of sim_bridge.ships.registry.SHIPS
    scale: float = 1.0                  # Froude length ratio model/ship (1/50 for 1:50)
    rudder_limit_deg: float | None = None
    rudder_rate_dps: float | None = None
    integrator: str = "rk4"             # "rk4" | "rk2" | "euler"
    step_s: float | None = None
    current_set_deg: float = 0.0        # direction the current flows toward (deg true)
    current_drift_kn: float = 0.0
    waves: bool = False
    seed: int = 0
    twin: bool = False                  # twin rudder / twin shaft containership (USCGC Healy-like)
    origin_lat_deg: float = 36.6
    origin_lon_deg: float = -121.9
    u0_mps: float | None = None         # initial surge (and U0 of the linear model)
    n0_rpm: float | None = None         # initial / nominal shaft speed
    wind_speed_mps: float = 0.0
    wind_dir_deg: float = 0.0           # direction the true wind comes from (deg true)
    psi0_deg: float = 0.0               # initial heading
    min_rpm: float | None = None        # shaft orders below this are raised to it (container.m
                                        # is undefined at n <= 0: no astern, no stopped shaft)
    wave: WaveConfig = field(default_factory=WaveConfig)

    def spec(self) -> ShipSpec:
        """The ship played (ValueError with a fix for an unknown name or bad scale)."""
        name = self.ship
        if self.model not in MODELS:
            raise ValueError(f"unknown model {self.model!r}; use one of: {', '.join(MODELS)}")
        if self.model == "linear":
            if name not in ("containership", "lcontainer"):
                raise ValueError(f"--model linear is the containership's Lcontainer.m; not for {name}")
            name = "lcontainer"
        if name not in SHIPS:
            raise ValueError(f"unknown ship {name!r}; choose one of: {', '.join(SHIPS)}")
        return get_ship(name, self.scale, self.twin)

    def resolved(self) -> SimConfig:
        """A copy with every ``None`` replaced by the ship's default."""
        sp = self.spec()
        fill = {"rudder_limit_deg": sp.rudder_limit_deg, "rudder_rate_dps": sp.rudder_rate_dps,
                "step_s": sp.step_s, "u0_mps": sp.u0_mps, "min_rpm": sp.n_min_rpm}
        ch = {k: v for k, v in fill.items() if getattr(self, k) is None}
        if self.n0_rpm is None:
            u0 = self.u0_mps if self.u0_mps is not None else sp.u0_mps
            ch["n0_rpm"] = sp.n0_rpm if u0 == sp.u0_mps else _steady_rpm(sp, u0)
        return dataclasses.replace(self, **ch)

    def validate(self) -> None:
        """Raise ValueError with a one-line fix for an impossible setting."""
        sp = self.spec()
        c = self.resolved()
        if c.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {c.integrator!r}; use one of: {', '.join(INTEGRATORS)}")
        if not (math.isfinite(c.step_s) and 0.0 < c.step_s <= 1.0):
            raise ValueError(f"step {c.step_s} s out of range; use a step in (0, 1] s, e.g. {sp.step_s:g}")
        if not (math.isfinite(c.rudder_limit_deg) and 0.0 < c.rudder_limit_deg <= 90.0):
            raise ValueError(f"rudder limit {c.rudder_limit_deg} deg out of range; use (0, 90], e.g. 10 or 20")
        if not (math.isfinite(c.rudder_rate_dps) and c.rudder_rate_dps > 0.0):
            raise ValueError(f"rudder rate {c.rudder_rate_dps} deg/s must be > 0, e.g. 5")
        if not (math.isfinite(c.u0_mps) and c.u0_mps > 0.0):
            raise ValueError(f"initial speed {c.u0_mps} m/s must be > 0 (the model needs way on)")
        if not (math.isfinite(c.n0_rpm) and 0.0 < c.n0_rpm <= sp.n_max_rpm):
            raise ValueError(f"shaft speed {c.n0_rpm} rpm out of range; use (0, {sp.n_max_rpm:g}]")
        if not (math.isfinite(c.min_rpm) and c.min_rpm <= c.n0_rpm):
            raise ValueError(f"min_rpm {c.min_rpm} must be <= n0_rpm")
        if not (math.isfinite(self.current_drift_kn) and self.current_drift_kn >= 0.0):
            raise ValueError(f"current drift {self.current_drift_kn} kn must be >= 0 (give the direction as set)")
        if not (math.isfinite(self.wind_speed_mps) and self.wind_speed_mps >= 0.0):
            raise ValueError(f"wind speed {self.wind_speed_mps} m/s must be >= 0")


def _steady_rpm(sp: ShipSpec, u_mps: float) -> float:
    """Straight-line shaft speed for surge ``u_mps`` (Froude-scaled like the ship)."""
    from sim_bridge.ships import otter as ot
    q = math.sqrt(sp.scale)
    base = sp.name.split("@")[0]
    fn = {"containership": cs.steady_n_rpm, "lcontainer": cs.steady_n_rpm,
          "kvlcc2": kv.steady_n_rpm, "otter": ot.steady_n_rpm}[base]
    return fn(u_mps / q) / q


class _Hold:
    """Scenario holding fixed orders (used by forks)."""

    __slots__ = ("delta_c_rad", "n_c_rpm")

    def __init__(self, delta_c_rad: float, n_c_rpm: float) -> None:
        self.delta_c_rad = delta_c_rad
        self.n_c_rpm = n_c_rpm

    def commands(self, t_s, truth, psi0_rad):
        return self.delta_c_rad, self.n_c_rpm


class Simulator:
    """Containership truth simulation.

    ``truth`` is the sample at the current time (its delta_c/n_c are the orders held over the
    coming step); ``step()`` advances one ``step_s``; ``run(d)`` returns samples from now to
    now + d inclusive. ``set_helm``/``clear_helm`` override the scenario's orders (sticky);
    ``fork()`` gives an independent copy that holds the present orders.
    """

    def __init__(self, cfg: SimConfig | None = None, scenario=None) -> None:
        cfg = SimConfig() if cfg is None else cfg
        cfg.validate()
        cfg = cfg.resolved()
        self.cfg = cfg
        self.ship = sp = cfg.spec()
        self.h = float(cfg.step_s)
        self._integrate = INTEGRATORS[cfg.integrator]
        self.linear = sp.linear_u0
        self.twin = sp.shafts == 2
        self.rudderless = sp.rudders == 0
        self._f = sp.xdot
        self._dmax = math.radians(cfg.rudder_limit_deg)
        self._ddmax = math.radians(cfg.rudder_rate_dps)
        self.current_n_mps, self.current_e_mps = current_ned(cfg.current_set_deg, cfg.current_drift_kn)
        self.frame = LocalFrame(cfg.origin_lat_deg, cfg.origin_lon_deg)
        self.n0_rpm = float(cfg.n0_rpm)
        self.psi0_rad = math.radians(cfg.psi0_deg)
        self._wind_from = math.radians(cfg.wind_dir_deg)
        self._waves = WaveDisturbance(cfg.wave, self.h, cfg.seed, cfg.waves)
        x = [cfg.u0_mps, 0.0, 0.0, 0.0, 0.0, self.psi0_rad, 0.0, 0.0, 0.0]
        if not self.linear:
            x.append(self.n0_rpm)
            if self.twin:
                x += [0.0, self.n0_rpm]
            x += list(sp.extra0)
        self._x = x
        self._k = 0
        if scenario is None:
            from sim_bridge.sim.manoeuvres import get_scenario
            scenario = get_scenario("straight")
        self._scenario = copy.deepcopy(scenario)
        bind = getattr(self._scenario, "bind", None)
        if bind is not None:
            bind(self.n0_rpm)
        self._ov_delta: float | None = None
        self._ov_n: float | None = None
        self._prev_cmd = (0.0, self.n0_rpm)
        self._cmd: tuple[float, float] | None = None
        self._truth: TruthSample | None = None

    # ------------------------------------------------------------------ state access
    @property
    def t_s(self) -> float:
        return self._k * self.h

    @property
    def state(self) -> list[float]:
        """Copy of the model state vector (container.m order)."""
        return list(self._x)

    @property
    def truth(self) -> TruthSample:
        if self._truth is None:
            self._decide()
        return self._truth  # type: ignore[return-value]

    @property
    def commands(self) -> tuple[float, float]:
        """(delta_c_rad, n_c_rpm) held over the coming step."""
        if self._cmd is None:
            self._decide()
        return self._cmd  # type: ignore[return-value]

    # ------------------------------------------------------------------ helm
    def set_helm(self, delta_c_rad: float | None = None, n_c_rpm: float | None = None) -> None:
        """Override the scenario's rudder and/or shaft order from now on (sticky). A channel
        given as None keeps its present override state."""
        if delta_c_rad is not None:
            if not math.isfinite(delta_c_rad):
                raise ValueError(f"rudder order {delta_c_rad} is not a finite angle in rad")
            self._ov_delta = float(delta_c_rad)
        if n_c_rpm is not None:
            if not math.isfinite(n_c_rpm):
                raise ValueError(f"shaft order {n_c_rpm} is not a finite rpm")
            self._ov_n = float(n_c_rpm)
        self._cmd = None
        self._truth = None

    def clear_helm(self, rudder: bool = True, shaft: bool = True) -> None:
        """Give the orders back to the scenario."""
        if rudder:
            self._ov_delta = None
        if shaft:
            self._ov_n = None
        self._cmd = None
        self._truth = None

    # ------------------------------------------------------------------ stepping
    def _sample(self, dc: float, nc: float) -> TruthSample:
        x = self._x
        u, v, r, north, east, psi, p, phi, delta = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8]
        U = math.sqrt(u * u + v * v)
        if self.linear:
            n = self.n0_rpm
            delta2 = n2 = NAN
        else:
            n = x[9]
            delta2 = x[10] if self.twin else NAN
            n2 = x[11] if self.twin else NAN
        if self.rudderless:
            delta = delta2 = NAN
        cn, ce = self.current_n_mps, self.current_e_mps
        cps, sps, cph = math.cos(psi), math.sin(psi), math.cos(phi)
        vn = u * cps - v * cph * sps + cn
        ve = u * sps + v * cph * cps + ce
        lat, lon = self.frame.to_latlon(north, east)
        if self.cfg.wind_speed_mps > 0.0:
            ws, wa = relative_wind(self.cfg.wind_speed_mps, self._wind_from, vn, ve, psi)
        else:
            ws = wa = NAN
        try:
            xd = self._f(x, *self._args(dc, nc))
            udot, vdot = xd[0], xd[1]
        except STOPPED_ERRORS:
            udot = vdot = NAN
        return TruthSample(self._k * self.h, north, east, lat, lon, u, v, p, r, phi, psi, delta,
                           dc, n, nc, U, cn, ce, vn, ve, delta2, n2, ws, wa, udot, vdot)

    def _args(self, dc: float, nc: float) -> tuple:
        w = self._waves
        a = (dc, nc, self._dmax, self._ddmax, self.current_n_mps, self.current_e_mps, w.tau_K, w.tau_N)
        return a + (self.cfg.u0_mps,) if self.linear else a

    def _decide(self) -> None:
        """Orders for the coming step from the state now (scenario, then overrides)."""
        dc, nc = self._ov_delta, self._ov_n
        pdc, pnc = self._prev_cmd
        truth = self._sample(pdc, pnc)
        if dc is None or nc is None:
            sdc, snc = self._scenario.commands(self._k * self.h, truth, self.psi0_rad)
            if dc is None:
                dc = float(sdc)
            if nc is None:
                nc = self.n0_rpm if snc is None else float(snc)
        if nc < self.cfg.min_rpm:
            nc = self.cfg.min_rpm
        if dc != pdc or nc != pnc:
            truth = self._sample(dc, nc)
        self._cmd = (dc, nc)
        self._truth = truth

    def step(self) -> TruthSample:
        """Advance one step with the orders decided at the present sample; return the new
        sample. Raises ShipStoppedError (model undefined at U <= 0 or n <= 0) or
        SimulationError (non-finite state) without changing the state."""
        if self._cmd is None:
            self._decide()
        dc, nc = self._cmd  # type: ignore[misc]
        x = self._integrate(self._f, self._x, self.h, self._args(dc, nc))
        if not all(map(math.isfinite, x)):
            raise SimulationError(f"non-finite state at t={self.t_s:.1f} s; reduce --step or the orders")
        self._x = x
        self._waves.advance()
        self._k += 1
        self._prev_cmd = (dc, nc)
        self._cmd = None
        self._truth = None
        return self.truth

    def run(self, duration_s: float) -> list[TruthSample]:
        """Samples from now to now + duration_s inclusive (one per step)."""
        n = int(round(duration_s / self.h))
        out = [self.truth]
        step = self.step
        for _ in range(n):
            out.append(step())
        return out

    # ------------------------------------------------------------------ forks
    def fork(self) -> Simulator:
        """Independent copy from the present state whose orders stay at their present values
        (the held-order truth, docs/design.md sec. 7b). Waves continue the same random sequence."""
        dc, nc = self.commands
        c = copy.copy(self)
        c._x = list(self._x)
        c._waves = self._waves.copy()
        c._scenario = _Hold(dc, nc)
        c._ov_delta, c._ov_n = dc, nc
        return c

    def advance_held(self, n_steps: int):
        """Integrate ``n_steps`` with the present orders held, without building samples
        (cheap path for held-order truth). Returns lists (north_m, east_m, psi_rad, phi_rad)
        of length n_steps + 1 starting with the present state. Mutates this simulator: use
        it on a fork."""
        dc, nc = self.commands
        f, h, integ = self._f, self.h, self._integrate
        x = self._x
        north, east, psi, phi = [x[3]], [x[4]], [x[5]], [x[7]]
        w = self._waves
        base = self._args(dc, nc)
        for _ in range(n_steps):
            args = base if not w.enabled else self._args(dc, nc)
            x = integ(f, x, h, args)
            w.advance()
            north.append(x[3])
            east.append(x[4])
            psi.append(x[5])
            phi.append(x[7])
        if not all(map(math.isfinite, x)):
            raise SimulationError("non-finite state in held-order run")
        self._x = x
        self._k += n_steps
        self._prev_cmd = (dc, nc)
        self._cmd = None
        self._truth = None
        return north, east, psi, phi


def with_overrides(cfg: SimConfig, **changes) -> SimConfig:
    """Copy of ``cfg`` with some fields changed (convenience for callers composing configs)."""
    return dataclasses.replace(cfg, **changes)
