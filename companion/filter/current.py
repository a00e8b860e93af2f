"""Current estimation from GPS and a two-axis speed log (thesis sec. IV.B.4, eq. 4.14; V.E.1).

    V_current(NED) = V_ground(NED, GPS) - R_body->NED(psi, phi) V_water(body, speed log)

averaged over the last ``window`` accepted samples (the thesis' five-sample moving average) and
updated only while the turn rate and the rudder are small, because sideslip is measured poorly
in turns (sec. IV.B.4). The rotation keeps the roll angle (the body y axis of a heeled ship is
tilted, so the horizontal sway is v cos phi; docs/containership.md 1.5 kinematics); with phi = 0 it
is the thesis' heading-only rotation.

A first-order low-pass after the moving average (``lowpass_tau_s``, default 20 s; 0 = the
thesis' moving average alone) smooths sensor noise: with default sensor noise the five-sample
average alone wanders about 5 deg in set (tests/test_current.py), the low-passed one < 3 deg. A
constant current is unchanged by it; a change shows after a few time constants.

A ship that manoeuvres continuously (a zig-zag) never passes the gate; after
``gate_timeout_s`` without a quiet sample the gate opens (turning samples are used, which is
exact with a good two-axis log) until a quiet sample comes again.

When the ship has no transverse water speed (no Doppler log) the estimator hands over to an
observer (``companion.filter.observer.CurrentObserver``) if one is given; ``estimate.mode`` says which
is in use: ``"doppler"`` (eq. 4.14), ``"observer"``, ``"sensor"`` (a VDR current reported by the
ship, used only when neither of the others can run) or ``"none"``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from companion.core.scale import ScaledTable, ShipScale, resolve_scaled
from companion.core.state import ShipState
from companion.core.units import DEG, mps_to_kn

NAN = math.nan


@dataclass(frozen=True, slots=True)
class CurrentEstimate:
    t_s: float
    vn_mps: float           # current velocity, NED (the direction it flows toward)
    ve_mps: float
    set_deg: float          # direction the current flows toward, deg true
    drift_kn: float         # speed, knots
    valid: bool
    mode: str               # "doppler" | "observer" | "sensor" | "none"
    sway_mps: float = NAN   # observer's sway estimate (no-Doppler mode), else nan
    surge_mps: float = NAN  # observer's surge estimate (no log at all), else nan
    sway_gps_mps: float = NAN  # observer mode: GPS ground velocity minus the current, body y

    @staticmethod
    def from_ne(t_s: float, vn: float, ve: float, valid: bool, mode: str,
                sway_mps: float = NAN, surge_mps: float = NAN,
                sway_gps_mps: float = NAN) -> CurrentEstimate:
        return CurrentEstimate(t_s, vn, ve, math.degrees(math.atan2(ve, vn)) % 360.0,
                               mps_to_kn(math.hypot(vn, ve)), valid, mode, sway_mps, surge_mps,
                               sway_gps_mps)


NO_CURRENT = CurrentEstimate(NAN, 0.0, 0.0, NAN, NAN, False, "none")


# Ship-motion figures in the ship's units (docs/design.md sec. 3b), the containership's tuned
# values (T = L/U0 = 25 s) made nondimensional: name -> (value, speed power, time power).
_T0 = 25.0
SCALED: ScaledTable = {
    "max_turn_rate_degps": (0.1 * _T0, 0, 1),    # 2.5 deg per L/U0
    "lowpass_tau_s": (20.0 / _T0, 0, -1),        # 0.8 L/U0
    "gate_timeout_s": (120.0 / _T0, 0, -1),      # 4.8 L/U0
    "max_age_s": (600.0 / _T0, 0, -1),           # 24 L/U0
}


@dataclass
class CurrentConfig:
    """Doppler-log current (eq. 4.14). Times and the turn-rate gate left unset (None) follow
    the ship's L and U0 (``SCALED``, docs/design.md sec. 3b)."""

    window: int = 5                   # moving-average length, accepted samples (thesis: 5)
    max_turn_rate_degps: float | None = None  # update only below this |r|; containership 0.1
    max_rudder_deg: float = 2.0       # ... and below this |delta_R| (an angle: scale free)
    lowpass_tau_s: float | None = None   # extra first-order smoothing after the average (0 = thesis); containership 20
    gate_timeout_s: float | None = None  # no quiet sample for this long: accept turning ones too; containership 120
    max_age_s: float | None = None       # estimate invalid when no update for this long; containership 600
    use_roll: bool = True             # rotate with roll as well as heading

    def resolved(self, scale: ShipScale | None = None) -> CurrentConfig:
        """A copy with every unset figure derived from ``scale`` (L, U0)."""
        return resolve_scaled(self, SCALED, scale)


class CurrentEstimator:
    """Feed every ``ShipState``; read ``estimate``."""

    def __init__(self, cfg: CurrentConfig | None = None, observer=None,
                 scale: ShipScale | None = None) -> None:
        self.cfg = (cfg or CurrentConfig()).resolved(scale)
        self.observer = observer
        self._buf: deque[tuple[float, float]] = deque(maxlen=max(1, self.cfg.window))
        self._lp: tuple[float, float] | None = None
        self._t_last_update = NAN
        self._t_last_quiet = NAN
        self._t_last_state = NAN
        self._t_first = NAN
        self.estimate: CurrentEstimate = NO_CURRENT
        self.samples_used = 0

    def _doppler_ok(self, s: ShipState) -> bool:
        return s.ok("vn_mps", "ve_mps", "u_mps", "v_mps", "psi_rad")

    def _quiet(self, s: ShipState) -> bool:
        c = self.cfg
        r_ok = s.ok("r_radps") and abs(s.r_radps) <= c.max_turn_rate_degps * DEG
        d_ok = (not s.ok("delta_rad")) or abs(s.delta_rad) <= c.max_rudder_deg * DEG
        return r_ok and d_ok

    def update(self, state: ShipState, model=None) -> CurrentEstimate:
        """One state in; returns the (possibly unchanged) estimate. ``model`` is passed to the
        observer in no-Doppler mode."""
        s = state
        c = self.cfg
        dt = s.t_s - self._t_last_state if math.isfinite(self._t_last_state) else 0.0
        if not math.isfinite(self._t_first):
            self._t_first = s.t_s
        self._t_last_state = s.t_s
        if self._doppler_ok(s):
            self._warm_observer(s, model)
            # the gate opens after gate_timeout_s without a quiet sample and stays open until
            # a quiet sample comes again (timed from the last quiet sample, not the last update:
            # else a zig-zag let one sample in per timeout and the estimate stayed what the
            # first straight leg gave, with its GPS velocity error)
            quiet = self._quiet(s)
            if quiet:
                self._t_last_quiet = s.t_s
            stale = (not math.isfinite(self._t_last_quiet)
                     or s.t_s - self._t_last_quiet > c.gate_timeout_s)
            if quiet or (stale and s.t_s - self._t_first >= c.gate_timeout_s):
                cphi = math.cos(s.phi_rad) if (c.use_roll and s.ok("phi_rad")) else 1.0
                cp, sp = math.cos(s.psi_rad), math.sin(s.psi_rad)
                wn = s.u_mps * cp - s.v_mps * cphi * sp  # eq. 4.14: R_b->i V_Wb
                we = s.u_mps * sp + s.v_mps * cphi * cp
                self._buf.append((s.vn_mps - wn, s.ve_mps - we))
                self.samples_used += 1
                n = len(self._buf)
                mn = sum(b[0] for b in self._buf) / n
                me = sum(b[1] for b in self._buf) / n
                if c.lowpass_tau_s > 0 and self._lp is not None and dt > 0:
                    a = 1.0 - math.exp(-dt / c.lowpass_tau_s)
                    mn = self._lp[0] + a * (mn - self._lp[0])
                    me = self._lp[1] + a * (me - self._lp[1])
                self._lp = (mn, me)
                self._t_last_update = s.t_s
                self.estimate = CurrentEstimate.from_ne(s.t_s, mn, me, n >= self._buf.maxlen, "doppler")
            else:
                self._age(s.t_s, "doppler")
            return self.estimate
        if self.observer is not None and s.ok("vn_mps", "ve_mps", "psi_rad"):
            self.estimate = self.observer.update(s, model)
            return self.estimate
        if s.ok("current_n_mps", "current_e_mps"):
            self.estimate = CurrentEstimate.from_ne(s.t_s, s.current_n_mps, s.current_e_mps, True, "sensor")
            return self.estimate
        self._age(s.t_s, self.estimate.mode)
        return self.estimate

    def hold(self, state: ShipState) -> CurrentEstimate:
        """A state during a short dropout of the log in use: the estimate is held (aged), the
        observer kept warm."""
        self._t_last_state = state.t_s
        self._warm_observer(state)
        self._age(state.t_s, self.estimate.mode)
        return self.estimate

    def _warm_observer(self, s: ShipState, model=None) -> None:
        # the observer runs while the log is in use too, so its sway and current are settled
        # when the log goes (its estimate is not published meanwhile)
        if self.observer is not None and s.ok("vn_mps", "ve_mps", "psi_rad"):
            self.observer.update(s, model)

    def _age(self, t_s: float, mode: str) -> None:
        """Hold the last estimate; invalidate it when too old."""
        e = self.estimate
        if e.valid and math.isfinite(self._t_last_update) and t_s - self._t_last_update > self.cfg.max_age_s:
            self.estimate = CurrentEstimate(e.t_s, e.vn_mps, e.ve_mps, e.set_deg, e.drift_kn, False, mode)
