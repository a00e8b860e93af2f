"""Two-minute path and max-roll prediction (thesis sec. IV.C, eq. 4.15-4.19; docs/design.md sec. 7).

``Predictor.predict(state, model, current)`` integrates a ``PredictionModel`` open loop from the
present state with the present orders held:

- first step with the ELS noise terms (``first=True``, eq. 4.15-4.17), later steps without them
  but with the bias terms (eq. 4.18-4.19);
- kinematics (sec. IV.C): north' = u cos psi - v cos phi sin psi + Vc_n,
  east' = u sin psi + v cos phi cos psi + Vc_e, psi' = r cos phi, phi' = p. The cos phi factors
  are the containership's own kinematics (docs/containership.md 1.5); they turn the thesis' form
  (phi = 0) into the exact horizontal projection and cost < 1 % in a 4 deg heel. Switch them off
  with ``roll_kinematics=False``. Heading, roll and position are integrated with the trapezoid
  rule between the model's discrete states (the model itself is ZOH-discrete at ``h_s``);
- rudder: where the rudder order is known (``ShipState.delta_order_rad`` finite) the rudder is
  moved toward the order, rate limited at the rate the rudder has been seen to move (estimated
  from recent rudder samples by ``RudderRateEstimator``; 5 deg/s until it has seen a move) with a
  first-order servo lag of ``rudder_servo_tc_s`` inside the rate limit. The thesis' worst
  predictions came just after a helm order (sec. V.G.2) because the rudder was frozen where it
  was. Shaft speed likewise moves toward ``n_order_rpm`` with a first-order lag;
- the maximum port and starboard roll over the horizon and the end heading are recorded;
- rudder limit: a configured ``rudder_limit_deg`` (> 0) wins; otherwise the limit the rudder
  has been seen to saturate at (``RudderLimitEstimator``: ordered beyond it, the rudder parked),
  ``rudder_limit_default_deg`` until a saturation is seen. A predictor steering toward an order
  the rudder never reaches turns far too hard (zig-zag 20/20 on a 10 deg rudder);
- numeric totality: every step of the model path is checked against the ship's envelope
  (``Envelope``: roll beyond both ``roll_bound_factor`` x and ``roll_bound_margin_deg`` over the
  largest roll seen, surge or sway beyond
  ``speed_bound_factor`` x the fastest seen (or U0), yaw rate beyond a turning radius of L/2 at
  that speed, anything non-finite). A path that leaves it is not published: the fall-back is,
  the event is counted (``n_diverged``) and ``fault`` says why in one line;
- prime-I models (``prime_I``, the identifier's snapshot): the surge step runs first and the
  new prime state is converted back at the new speed (``prime_speed_update``): the regression
  estimated x' = (v/U, pL/U, rL/U), so a held r' is a held turning radius L/r' while the ship
  slows in a turn (converting at the old speed inflated v and r by U[k]/U[k+1] every step;
  bench: 5.7 -> 5.3 m median at 120 s);
- the published roll is the true roll: the model runs in the roll sensor's frame (its bias
  terms absorb a sensor offset), so the identified roll bias (sec. V.E.2) is removed from the
  track and the max-roll figures (``correct_roll_bias``; bench "biases": 2.0 -> 0.5 deg);
- without a valid thrust input n|n| the surge of a model with one is held (eq. 2.6 without it
  would stop the ship); the constant-shaft surge (no RPM data, companion.ident.identify) has
  none and runs.

Baselines, selectable and used as the fall-back while the model is not usable (docs/design.md sec. 7b):
``dr`` (dead reckoning on the instantaneous ground velocity vector, what chart plotters draw) and
``ctrv`` (constant turn rate and speed: the ground velocity vector rotating at the present yaw
rate, today's ECDIS curved predictor). Both are closed form.

The inner loop is scalar float math (no numpy), one text (``_PATH_SRC``) with two instances:
any ``PredictionModel``'s steps called, or the identified model's float step (the one
definition of companion.ident.model) inlined with its coefficients as locals
(``inline_step``: the same float operations, bit for bit, without two calls per step), so a
120 s prediction at h = 0.2 s (600 steps) takes about 1.0 ms (bench/budget.py, a loaded 2-core
machine; 1.14 ms with the steps called).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import deque
from dataclasses import dataclass

from companion.core.geo import LocalFrame
from companion.core.scale import ScaledTable, ShipScale, resolve_scaled
from companion.core.state import PredictionModel, ShipState
from companion.core.units import DEG, mps_to_kn
from companion.filter.current import CurrentEstimate
from companion.formats.predictions import Prediction

PREDICTORS = ("model", "dr", "ctrv")


# Prediction figures in the ship's units (docs/design.md sec. 3b), the containership's former
# absolute figures (T = L/U0 = 25 s) made nondimensional: name -> (value, speed power, time
# power) for ShipScale.to_si. Rudder rates in deg per L/U0, times in L/U0.
_T0 = 25.0
SCALED: ScaledTable = {
    "horizon_s": (120.0 / _T0, 0, -1),                 # 4.8 L/U0
    "track_every_s": (2.0 / _T0, 0, -1),               # 0.08 L/U0
    "rudder_rate_default_degps": (5.0 * _T0, 0, 1),    # 125 deg per L/U0
    "rudder_rate_baseline_s": (1.0 / _T0, 0, -1),      # 0.04 L/U0
    "rudder_rate_moving_degps": (1.0 * _T0, 0, 1),     # 25 deg per L/U0
    "rudder_servo_tc_s": (1.0 / _T0, 0, -1),           # 0.04 L/U0
    "rudder_park_s": (2.0 / _T0, 0, -1),               # 0.08 L/U0
    "shaft_tc_s": (5.0 / _T0, 0, -1),                  # 0.2 L/U0
}
_RUDDER_RATE_BOUNDS_LU = (1.0 * _T0, 20.0 * _T0)       # 25 .. 500 deg per L/U0


@dataclass
class PredictConfig:
    horizon_s: float | None = None     # None: 4.8 L/U0 (120 s for the containership)
    track_every_s: float | None = None  # spacing of published track points; None: 0.08 L/U0 (2 s)
    predictor: str = "model"           # "model" | "dr" | "ctrv"
    fallback: str = "ctrv"             # used while the model is not usable
    follow_rudder_order: bool = True
    rudder_rate_default_degps: float | None = None  # until a rudder move has been seen; containership 5
    rudder_rate_moves: int = 5               # estimate = fastest of the last N moves
    rudder_rate_min_move_deg: float = 4.0    # moves smaller than this do not count
    rudder_rate_baseline_s: float | None = None     # rate measured over this baseline (noise); containership 1
    rudder_rate_moving_degps: float | None = None   # slower is "not moving"; containership 1
    rudder_rate_bounds_degps: tuple[float, float] | None = None   # containership (1, 20)
    rudder_servo_tc_s: float | None = None  # first-order lag inside the rate limit; containership 1
    rudder_limit_deg: float = 0.0      # per rudder; > 0: this limit wins; 0: learned (saturation seen)
    rudder_limit_default_deg: float = 35.0   # ... until a saturation is seen: a typical hard-over
    rudder_park_s: float | None = None      # a rudder still for this long short of its order is at its
                                            # limit; containership 2
    rudder_park_margin_deg: float = 2.0      # ... when the order is beyond it by more than this
    follow_rpm_order: bool = True
    shaft_tc_s: float | None = None    # first-order shaft lag toward the RPM order; containership 5
    roll_kinematics: bool = True
    first_step_noise: bool = True      # first step with the ELS noise terms (eq. 4.15-4.17)
    prime_speed_update: bool = True    # prime-I model: v = v' U[k+1], not v' U[k] (speed loss in turns)
    correct_roll_bias: bool = True     # publish true roll: predicted measured roll - identified bias
    # published-path options (companion.predict.trust; docs/outputs.md)
    null_zone_L: float = 0.0           # > 0: the straight heading line unless the path leaves it by this x L
    roll_limit_deg: float = 0.0        # > 0: roll-limited rudder advice (RUDADV_P / RUDADV_S)
    roll_bias_max_deg: float = 5.0     # ... when the bias is physical (a larger one is not applied)
    # the ship's envelope (numeric totality, physical bounds of a published path)
    length_m: float = 175.0            # ship length L (the pipeline copies ship.length_m here)
    u0_mps: float = 7.0                # service speed U0 (likewise)
    roll_bound_factor: float = 2.0     # a path rolling beyond this x the largest roll seen ...
    roll_bound_margin_deg: float = 15.0   # ... and beyond it + this is not published (held orders
                                          # may roll a ship further than it has yet gone)
    roll_bound_unseen_deg: float = 45.0   # ... before any roll has been seen
    roll_settle_LU: float = 4.0        # roll states of the first 4 L/U0 are the pre-filter settling
                                       # (its roll noise is learned after 2 L/U0): not "seen"
    roll_publish_factor: float = 2.0   # a model's max roll beyond this x the largest roll seen ...
    roll_publish_margin_deg: float = 0.25  # ... + this is withheld (nan; TrustStage.publish)
    roll_publish_noise_sigmas: float = 3.0  # "seen" there: less this x the roll sensor's learned
                                            # noise (the filtered roll's noise peaks are not roll)
    speed_bound_factor: float = 1.5    # ... nor one faster than this x max(fastest seen, U0)
    first_show_r_factor: float = 0.5   # a model's first path after it turns usable stays within
                                       # this x the yaw-rate bound (probation, Predictor.predict)

    def __post_init__(self) -> None:
        r = self.resolved() if self.length_m > 0 and self.u0_mps > 0 else self
        if not (r.horizon_s is not None and r.horizon_s > 0 and r.track_every_s is not None
                and r.track_every_s > 0 and self.length_m > 0 and self.u0_mps > 0):
            raise ValueError("predict.horizon_s, track_every_s, length_m and u0_mps must be positive")
        if not (self.rudder_limit_deg >= 0 and self.rudder_limit_default_deg > 0):
            raise ValueError("predict.rudder_limit_deg must be >= 0 (0 = learn) and rudder_limit_default_deg > 0")
        if not (self.roll_bound_factor >= 1 and self.speed_bound_factor >= 1):
            raise ValueError("predict.roll_bound_factor and speed_bound_factor must be >= 1")


    def resolved(self, scale: ShipScale | None = None) -> PredictConfig:
        """A copy with every unset figure derived from ``scale`` (default: this config's own
        ``length_m`` and ``u0_mps``; ``SCALED``, docs/design.md sec. 3b): the horizon, the
        track spacing and the steering-gear and shaft time constants in L/U0, so a
        Froude-scaled model predicts the same nondimensional path as its ship. Idempotent."""
        sc = scale or ShipScale(self.length_m, self.u0_mps)
        r = resolve_scaled(self, SCALED, sc)
        if r.rudder_rate_bounds_degps is None:
            lo, hi = _RUDDER_RATE_BOUNDS_LU
            r = dataclasses.replace(r, rudder_rate_bounds_degps=(sc.to_si(lo, 0, 1), sc.to_si(hi, 0, 1)))
        return r

class RudderRateEstimator:
    """Rudder slew rate seen in recent rudder moves (steering-gear rate limit).

    The rate is measured over a ``rudder_rate_baseline_s`` baseline (filters sensor noise); a
    *move* is a run of samples faster than ``rudder_rate_moving_degps``. A move's peak rate
    counts once its excursion exceeds ``rudder_rate_min_move_deg`` (small trims never reach
    the rate limit); the estimate is the largest peak of the last ``rudder_rate_moves`` moves,
    raised at once while a faster move is under way. Until a move has been seen it is
    ``rudder_rate_default_degps`` (5 deg/s, the containership's gear and a typical IMO-class
    figure: 35-to-30 deg in 28 s is about 2.3 deg/s minimum). Bounded to
    ``rudder_rate_bounds_degps``."""

    def __init__(self, cfg: PredictConfig) -> None:
        self.cfg = cfg = cfg.resolved()
        self._hist: deque[tuple[float, float]] = deque()   # (t, delta) over the baseline
        self._peaks: deque[float] = deque(maxlen=max(1, cfg.rudder_rate_moves))
        self._move_peak = 0.0
        self._move_start = math.nan
        self._move_delta = math.nan
        self.rate_radps = cfg.rudder_rate_default_degps * DEG
        self.seen_move = False

    def _estimate(self) -> None:
        lo, hi = self.cfg.rudder_rate_bounds_degps
        if self._peaks:
            self.rate_radps = min(max(max(self._peaks), lo * DEG), hi * DEG)
            self.seen_move = True

    def update(self, t_s: float, delta_rad: float) -> None:
        if not (math.isfinite(t_s) and math.isfinite(delta_rad)):
            return
        c = self.cfg
        h = self._hist
        h.append((t_s, delta_rad))
        while len(h) > 2 and t_s - h[1][0] >= c.rudder_rate_baseline_s:
            h.popleft()
        t0, d0 = h[0]
        if t_s - t0 < 0.5 * c.rudder_rate_baseline_s:
            return
        rate = abs(delta_rad - d0) / (t_s - t0)
        big = c.rudder_rate_min_move_deg * DEG
        if rate >= c.rudder_rate_moving_degps * DEG:
            if not math.isfinite(self._move_start):
                self._move_start, self._move_delta, self._move_peak = t_s, d0, 0.0
            self._move_peak = max(self._move_peak, rate)
            if abs(delta_rad - self._move_delta) >= big and self._move_peak > self.rate_radps:
                self.rate_radps = min(self._move_peak, c.rudder_rate_bounds_degps[1] * DEG)
        elif math.isfinite(self._move_start):
            if abs(delta_rad - self._move_delta) >= big:
                self._peaks.append(self._move_peak)
                self._estimate()
            self._move_start = math.nan


class RudderLimitEstimator:
    """The rudder angle the steering gear saturates at, seen in the data: the order beyond the
    rudder by more than ``rudder_park_margin_deg`` while the rudder stays within 0.2 deg for
    ``rudder_park_s`` (parked at its stop, not slewing). The limit is the largest such parked
    angle, raised whenever the rudder is seen beyond it. Per rudder (effective / n rudders)."""

    def __init__(self, cfg: PredictConfig) -> None:
        self.cfg = cfg = cfg.resolved()
        self.limit_rad = math.nan          # nan until a saturation has been seen
        self._park_t = math.nan
        self._park_delta = math.nan

    def update(self, t_s: float, delta_rad: float, order_rad: float) -> None:
        if not (math.isfinite(t_s) and math.isfinite(delta_rad)):
            return
        a = abs(delta_rad)
        if math.isfinite(self.limit_rad) and a > self.limit_rad + 0.5 * DEG:
            self.limit_rad = a
        short = math.isfinite(order_rad) and order_rad * delta_rad > 0 \
            and abs(order_rad) > a + self.cfg.rudder_park_margin_deg * DEG
        if not short or not math.isfinite(self._park_delta) or abs(delta_rad - self._park_delta) > 0.2 * DEG:
            self._park_t, self._park_delta = (t_s, delta_rad) if short else (math.nan, math.nan)
            return
        if t_s - self._park_t >= self.cfg.rudder_park_s:
            self.limit_rad = a if not math.isfinite(self.limit_rad) else max(self.limit_rad, a)


class Envelope:
    """What the ship has shown (largest roll, fastest speed) and the bounds a published path
    must stay within (module docstring, numeric totality)."""

    def __init__(self, cfg: PredictConfig) -> None:
        self.cfg = cfg = cfg.resolved()
        self.max_roll_rad = 0.0
        self.max_speed_mps = 0.0
        self.n_roll = 0              # roll samples seen
        self.roll_noise_rad = 0.0    # the roll sensor's noise as learned (the pipeline sets it)
        self._roll_from_s = math.nan   # roll counts from here (first roll state + the settling)
        self._settle_s = cfg.roll_settle_LU * cfg.length_m / cfg.u0_mps

    def observe(self, state: ShipState) -> None:
        if state.ok("phi_rad") and math.isfinite(state.phi_rad) and abs(state.phi_rad) < 1.5 \
                and math.isfinite(state.t_s):
            # the pre-filter's first roll estimates are its start transient, not the ship's
            # roll (a 2 m boat's were 0.3-0.8 deg off for 3.3 L/U0, rolling 0.4 deg at most)
            if not math.isfinite(self._roll_from_s):
                self._roll_from_s = state.t_s + self._settle_s
            if state.t_s >= self._roll_from_s:
                self.max_roll_rad = max(self.max_roll_rad, abs(state.phi_rad))
                self.n_roll += 1
        for name in ("u_mps", "sog_mps"):
            x = getattr(state, name)
            if state.ok(name) and math.isfinite(x) and abs(x) < 100.0 * self.cfg.u0_mps:
                self.max_speed_mps = max(self.max_speed_mps, abs(x))

    def bounds(self, phi0: float, U0_now: float) -> tuple[float, float, float]:
        """(roll rad, speed m/s, yaw rate rad/s) bounds for a path from roll ``phi0`` at speed
        ``U0_now``."""
        c = self.cfg
        seen = max(self.max_roll_rad, abs(phi0))
        roll = max(c.roll_bound_factor * seen, seen + c.roll_bound_margin_deg * DEG) \
            if self.n_roll else c.roll_bound_unseen_deg * DEG
        speed = c.speed_bound_factor * max(self.max_speed_mps, U0_now, c.u0_mps)
        return roll, speed, 2.0 * speed / c.length_m

    def roll_credible(self, max_roll_deg: float) -> bool:
        """May a model's predicted max roll be published? Not beyond ``roll_publish_factor`` x
        the largest roll seen (+ ``roll_publish_margin_deg``), nor before any roll has been
        seen: held orders roll a ship about as far as the turns it has made, and a larger
        figure is a young or unexcited roll model's (a VLCC rolling 0.04 deg had 1.5 deg
        predicted; the containership in its first random-helm minutes 15 deg for 4.5). The
        largest roll seen counts less ``roll_publish_noise_sigmas`` x the sensor's learned noise:
        the filtered roll of a 2 m boat with a 0.1 deg AHRS peaked at 0.66 deg while it rolled
        0.40 deg at most."""
        c = self.cfg
        seen_deg = math.degrees(max(0.0, self.max_roll_rad - c.roll_publish_noise_sigmas * self.roll_noise_rad))
        return bool(self.n_roll) and max_roll_deg <= c.roll_publish_factor * seen_deg + c.roll_publish_margin_deg


class Predictor:
    """Path / max-roll predictor. Feed every state to ``observe`` (rudder-rate estimate) and
    call ``predict`` at the publication rate."""

    def __init__(self, cfg: PredictConfig | None = None) -> None:
        self.cfg = (cfg or PredictConfig()).resolved()   # unset figures from its length_m, u0_mps
        if self.cfg.predictor not in PREDICTORS or self.cfg.fallback not in ("dr", "ctrv"):
            raise ValueError(f"unknown predictor {self.cfg.predictor!r} / fallback {self.cfg.fallback!r}")
        self.rudder_rate = RudderRateEstimator(self.cfg)
        self.rudder_limit = RudderLimitEstimator(self.cfg)
        self.envelope = Envelope(self.cfg)
        self.n_diverged = 0          # model paths not published (left the envelope)
        self.n_bad_input = 0         # predictions from states with absurd values
        self.fault = ""              # why the last model path was not published ("" = it was)

    def observe(self, state: ShipState) -> None:
        if state.ok("delta_rad"):
            self.rudder_rate.update(state.t_s, state.delta_rad)
            n_rud = max(1, len(state.rudders_rad))
            self.rudder_limit.update(state.t_s, state.delta_rad / n_rud, state.delta_order_rad / n_rud)
        self.envelope.observe(state)

    def rudder_limit_rad(self) -> float:
        """Per-rudder limit the prediction clips the order to: configured, else learned, else
        the default hard-over."""
        c = self.cfg
        if c.rudder_limit_deg > 0:
            return c.rudder_limit_deg * DEG
        lim = self.rudder_limit.limit_rad
        return lim if math.isfinite(lim) else c.rudder_limit_default_deg * DEG

    # ------------------------------------------------------------------ public
    def predict(self, state: ShipState, model: PredictionModel | None = None,
                current: CurrentEstimate | None = None, predictor: str | None = None,
                first_show: bool = False) -> Prediction:
        """One prediction from ``state``. ``predictor`` overrides the configured one; the
        model predictor falls back to ``cfg.fallback`` while ``model`` is missing or unusable.
        ``first_show``: the model's first path since it turned usable must stay within
        ``first_show_r_factor`` x the yaw-rate bound (a young model whose path nears the
        envelope is refused before the user sees it, not one publication later: the set is then
        retracted instead of holding the next model off for a whole dwell)."""
        kind = predictor or self.cfg.predictor
        if kind not in PREDICTORS:
            raise ValueError(f"unknown predictor {kind!r}")
        usable = model is not None and bool(model.usable)
        if kind == "model" and not usable:
            kind = self.cfg.fallback
        if kind == "model":
            self.fault = ""
            try:
                p = self._predict_model(state, model, current, first_show)
            except (ArithmeticError, ValueError) as e:   # a model's own step may raise on any number
                p, self.fault = None, f"model step failed ({type(e).__name__}: {e})"
            if p is not None:
                return p
            self.n_diverged += 1
            fb = self._predict_baseline(state, self.cfg.fallback, current)
            return dataclasses.replace(fb, model_usable=False)
        return self._predict_baseline(state, kind, current)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _current(current: CurrentEstimate | None) -> tuple[float, float, float, float, str]:
        if current is None or not current.valid:
            mode = current.mode if current is not None else "none"
            return 0.0, 0.0, math.nan, math.nan, mode
        return current.vn_mps, current.ve_mps, current.set_deg, current.drift_kn, current.mode

    def _finish(self, state: ShipState, model_name: str, usable: bool, inputs_valid: bool,
                pts: list[tuple[float, float, float, float, float]],
                phi_min: float, phi_max: float, cur: tuple) -> Prediction:
        """pts: (t_offset, north_m, east_m, psi_rad, phi_rad) offsets from the start."""
        lat0, lon0 = state.lat_deg, state.lon_deg
        have_ll = math.isfinite(lat0) and math.isfinite(lon0)
        frame = LocalFrame(lat0, lon0) if have_ll else None
        path = []
        ne = []
        for (t, n, e, psi, phi) in pts:
            if frame is not None:
                la, lo = frame.to_latlon(n, e)
            else:
                la = lo = math.nan
            path.append((t, la, lo, math.degrees(psi) % 360.0, math.degrees(phi)))
            ne.append((n, e))
        _, _, set_deg, drift_kn, mode = cur
        return Prediction(
            t=state.t_s, lat=lat0, lon=lon0, heading_deg=path[0][3], model=model_name,
            valid=bool(inputs_valid and usable and have_ll), path=path,
            max_roll_port_deg=max(0.0, -math.degrees(phi_min)),
            max_roll_stbd_deg=max(0.0, math.degrees(phi_max)),
            current_set_deg=set_deg, current_drift_kn=drift_kn,
            end_heading_deg=path[-1][3], horizon_s=pts[-1][0], roll_deg=path[0][4],
            model_usable=usable, inputs_valid=bool(inputs_valid), current_mode=mode, ne_m=ne)

    # ------------------------------------------------------------------ baselines
    def _predict_baseline(self, state: ShipState, kind: str, current: CurrentEstimate | None) -> Prediction:
        """Closed-form DR / CTRV on the GPS ground velocity (current is in it already)."""
        c = self.cfg
        cur = self._current(current)
        vn, ve = state.vn_mps, state.ve_mps
        ok = state.ok("vn_mps", "ve_mps") and state.ok("psi_rad")
        vmax = self.envelope.bounds(0.0, 0.0)[1] * 10.0
        if not (math.isfinite(vn) and math.isfinite(ve)) or math.hypot(vn, ve) > vmax:
            if math.isfinite(vn) and math.isfinite(ve):
                self.n_bad_input += 1
            vn = ve = 0.0
            ok = False
        psi = _angle(state.psi_rad, math.atan2(ve, vn))
        phi = state.phi_rad if _finite_within(state.phi_rad, 0.5 * math.pi) else 0.0
        r = state.r_radps if (kind == "ctrv" and _finite_within(state.r_radps, 10.0)) else 0.0
        if kind == "ctrv" and not (state.ok("r_radps") and r == state.r_radps):
            ok = False
        sog = math.hypot(vn, ve)
        chi = math.atan2(ve, vn)
        n_pts = max(1, int(round(c.horizon_s / c.track_every_s)))
        dt = c.horizon_s / n_pts
        pts = []
        for k in range(n_pts + 1):
            t = k * dt
            if abs(r) < 1e-9:
                n, e = vn * t, ve * t
            else:  # arc of a circle of radius sog/r (analytic CTRV)
                n = sog / r * (math.sin(chi + r * t) - math.sin(chi))
                e = sog / r * (math.cos(chi) - math.cos(chi + r * t))
            pts.append((t, n, e, psi + r * t, phi))
        return self._finish(state, kind, True, ok, pts, min(phi, 0.0), max(phi, 0.0), cur)

    # ------------------------------------------------------------------ model
    def _predict_model(self, state: ShipState, model: PredictionModel,
                       current: CurrentEstimate | None, first_show: bool = False) -> Prediction | None:
        """The model path, or None (``fault`` says why) when it leaves the envelope."""
        c = self.cfg
        cur = self._current(current)
        cn, ce = cur[0], cur[1]
        h = float(model.h_s)
        n_steps = max(1, int(round(c.horizon_s / h)))
        every = max(1, int(round(c.track_every_s / h)))

        ok = state.ok("psi_rad", "r_radps") and bool(state.steering)
        u = state.u_mps
        if not math.isfinite(u) or not state.ok("u_mps"):
            u = current.surge_mps if (current is not None and math.isfinite(current.surge_mps)) else math.nan
        if not math.isfinite(u):   # no water speed at all: ground speed along the heading
            u = state.sog_mps if math.isfinite(state.sog_mps) else 0.0
            ok = False
        v = state.v_mps
        if not (math.isfinite(v) and state.ok("v_mps")):
            v = current.sway_mps if (current is not None and math.isfinite(current.sway_mps)) else math.nan
            if not math.isfinite(v):
                v = 0.0
                ok = False
        p = state.p_radps if _finite_within(state.p_radps, 10.0) else 0.0
        phi = state.phi_rad if _finite_within(state.phi_rad, 0.5 * math.pi) else 0.0
        r = state.r_radps if _finite_within(state.r_radps, 10.0) else 0.0
        psi = _angle(state.psi_rad, 0.0)
        # the steering input held (a rudder moved toward its order below; differential thrust
        # as it is now, the shafts' own lag being short)
        steer, steer_sq = state.steer, state.delta_sq_rad2
        if state.steering == "diff_thrust" and state.ok("diff_thrust_order"):
            steer = state.diff_thrust_order   # the shafts reach their order within ~1 s: hold it
            steer_sq = steer * steer
        delta = steer if _finite_within(steer, math.pi) else 0.0
        n_rud = max(1, len(state.rudders_rad))
        dsq = steer_sq if _finite_within(steer_sq, 40.0) else delta * delta / n_rud
        nabs = state.n_abs_n_rpm2 if math.isfinite(state.n_abs_n_rpm2) else 0.0
        roll_lim, speed_lim, r_lim = self.envelope.bounds(phi, math.hypot(u, v))
        if first_show:
            r_lim *= c.first_show_r_factor
        if not (abs(u) <= speed_lim and abs(v) <= speed_lim):
            self.n_bad_input += 1
            raise ValueError(f"start speed {math.hypot(u, v):.3g} m/s beyond the ship's envelope")

        # rudder toward the order (effective rudder = sum of rudders, eq. 2.1)
        order = state.delta_order_rad
        follow = c.follow_rudder_order and math.isfinite(order)
        if follow:
            lim = self.rudder_limit_rad() * n_rud
            order = min(max(order, -lim), lim)
            max_step = self.rudder_rate.rate_radps * n_rud * h
            lag = 1.0 - math.exp(-h / c.rudder_servo_tc_s) if c.rudder_servo_tc_s > 0 else 1.0
        # shaft toward the order: scale the thrust input n|n| by the mean shaft's n|n|
        n_now = state.n_rpm
        n_ord = state.n_order_rpm
        follow_n = (c.follow_rpm_order and math.isfinite(n_ord) and math.isfinite(n_now)
                    and abs(n_now) > 1e-6 and n_ord != n_now)
        if follow_n:
            nabs_per = nabs / (n_now * abs(n_now))
            a_n = math.exp(-h / c.shaft_tc_s) if c.shaft_tc_s > 0 else 0.0
            n_cur = n_now

        rk = c.roll_kinematics
        cphi = math.cos(phi) if rk else 1.0
        cpsi, spsi = math.cos(psi), math.sin(psi)
        vn0 = u * cpsi - v * cphi * spsi + cn
        ve0 = u * spsi + v * cphi * cpsi + ce
        rdot0 = r * cphi
        # prime-I models: convert the new prime state back at the new speed (see PredictConfig)
        prime = c.prime_speed_update and model.prime_I
        # eq. 2.6 without the thrust input would stop the ship: the surge held
        hold_u = not state.ok("n_abs_n_rpm2") and model.needs_thrust
        k = getattr(model, "step_coefs", None)
        if k is not None:    # an identified model: its float step inlined in the loop
            path, head = _path_fn(k.structure), (k.c, k.ce, k.sa, k.sce)
        else:
            path, head = _path_fn(None), (_hold_surge if hold_u else model.surge_step, model.lateral_step)
        if not follow:
            order = lag = max_step = 0.0
        if not follow_n:
            n_ord = n_cur = a_n = nabs_per = 0.0
        pts, phi_min, phi_max, out = path(
            *head, u, v, p, r, phi, psi, delta, dsq, nabs, cn, ce, vn0, ve0, rdot0, h, n_steps, every,
            roll_lim, speed_lim, r_lim, rk, prime, c.first_step_noise, hold_u, follow, order, lag,
            max_step, n_rud, follow_n, n_ord, n_cur, a_n, nabs_per)
        if out is not None:   # left the envelope at (t, phi, u, v, r)
            self.fault = _diverged_why(*out, roll_lim, speed_lim, r_lim)
            return None
        name = model.name
        # The model runs in the sensors' frame (its bias terms absorb a roll-sensor offset);
        # publish the true roll: measured minus the identified roll bias (sec. V.E.2).
        pb = model.bias_roll_rad if c.correct_roll_bias else 0.0
        if math.isfinite(pb) and pb != 0.0 and abs(pb) <= c.roll_bias_max_deg * DEG:
            pts = [(t, n, e, ps, ph - pb) for (t, n, e, ps, ph) in pts]
            phi_min -= pb
            phi_max -= pb
        return self._finish(state, name, True, ok, pts, phi_min, phi_max, cur)


def _hold_surge(u, v, r, dsq, nn, first):
    return u


# The model path's loop (``Predictor._predict_model``; module docstring), one text with two
# instances (``_path_fn``): the model's steps called (any ``PredictionModel``), or an identified
# model's float step inlined (companion.ident.model.inline_step: the same float operations
# without two calls and their argument tuples per step; bench/budget.py). Envelope exit:
# (None, 0, 0, (t, phi, u, v, r)).
_PATH_SRC = """
def path({head}, u, v, p, r, phi, psi, delta, dsq, nabs, cur_n, cur_e, vn0, ve0, rdot0, h, n_steps,
         every, roll_lim, speed_lim, r_lim, rk, prime, first, hold_u, follow, order, lag, max_step,
         n_rud, follow_n, n_ord, n_cur, a_n, nabs_per):
    {unpack}
    sqrt, cos, sin = _sqrt, _cos, _sin
    hh = 0.5 * h             # the trapezoid's h/2 (0.5 * h * x evaluates as hh * x)
    N = E = 0.0
    phi_min = phi_max = phi
    pts = [(0.0, 0.0, 0.0, psi, phi)]
    to_track = every         # steps to the next published point
    roll_lo, speed_lo, r_lo = -roll_lim, -speed_lim, -r_lim
    for k1 in range(1, n_steps + 1):
        U = sqrt(u * u + v * v)
        {step}
        first = False
        phi1 = phi + hh * (p + p1)
        # inside the envelope (also false for nan): else the path is not published
        if not (roll_lo <= phi1 <= roll_lim and speed_lo <= u1 <= speed_lim
                and speed_lo <= v1 <= speed_lim and r_lo <= r1 <= r_lim):
            return None, 0.0, 0.0, (k1 * h, phi1, u1, v1, r1)
        if rk:
            cphi1 = cos(phi1)
            rdot1 = r1 * cphi1
            vc1 = v1 * cphi1
        else:                # cos phi taken as 1 (x * 1.0 is x)
            rdot1, vc1 = r1, v1
        psi1 = psi + hh * (rdot0 + rdot1)
        cpsi, spsi = cos(psi1), sin(psi1)
        vn1 = u1 * cpsi - vc1 * spsi + cur_n
        ve1 = u1 * spsi + vc1 * cpsi + cur_e
        N += hh * (vn0 + vn1)
        E += hh * (ve0 + ve1)
        u, v, p, r = u1, v1, p1, r1
        phi, psi = phi1, psi1
        vn0, ve0, rdot0 = vn1, ve1, rdot1
        if phi < phi_min:
            phi_min = phi
        elif phi > phi_max:
            phi_max = phi
        if follow:
            d = (order - delta) * lag
            if d > max_step:
                d = max_step
            elif d < -max_step:
                d = -max_step
            delta += d
            dsq = delta * delta / n_rud  # equal rudders
        if follow_n:
            n_cur = n_ord + (n_cur - n_ord) * a_n
            nabs = nabs_per * n_cur * abs(n_cur)
        to_track -= 1
        if to_track == 0 or k1 == n_steps:
            pts.append((k1 * h, N, E, psi, phi))
            to_track = every
    return pts, phi_min, phi_max, None
"""
_CALLED_STEP = ("u1 = surge(u, v, r, dsq, nabs, first)",
                "v1, p1, r1 = lateral(v, p, r, phi, delta, U, first, sqrt(u1 * u1 + v * v) if prime else None)")


@functools.lru_cache(maxsize=32)
def _path_fn(structure):
    """The path loop (``_PATH_SRC``) calling ``surge, lateral`` (``structure`` None), or with
    the float step of ``structure`` (companion.ident.model.Structure) inlined, its
    coefficients taken as ``c, ce, sa, sce`` (``StepCoefs``)."""
    ns = {"_sqrt": math.sqrt, "_cos": math.cos, "_sin": math.sin}
    if structure is None:
        head, unpack, step = "surge, lateral", "pass", list(_CALLED_STEP)
    else:
        from companion.ident.model import inline_step

        names = {"u": "u", "v": "v", "p": "p", "r": "r", "phi": "phi", "delta": "delta", "dsq": "dsq",
                 "nn": "nabs", "U": "U", "U1": "U1", "U1_expr": "sqrt(u1 * u1 + v * v) if prime else None",
                 "first": "first", "hold_u": "hold_u", "u1": "u1", "v1": "v1", "p1": "p1", "r1": "r1"}
        unpack, step, consts = inline_step(structure, names)
        # the step's constants and functions bound to locals once per path (fast lookups)
        unpack += f"\n    {', '.join(consts)}, = _consts"
        ns["_consts"] = tuple(consts.values())
        head = "c, ce, sa, sce"
    src = _PATH_SRC.format(head=head, unpack=unpack, step="\n        ".join(step))
    exec(compile(src, f"<prediction path {getattr(structure, 'kind', 'called')}>", "exec"), ns)  # noqa: S102
    return ns["path"]


def _finite_within(x: float, bound: float) -> bool:
    return math.isfinite(x) and abs(x) <= bound


def _angle(x: float, default: float) -> float:
    """An angle used as is if finite and not absurd (beyond +-1000 turns loses all precision)."""
    return x if _finite_within(x, 6283.0) else default


def _diverged_why(t: float, phi, u, v, r, roll_lim, speed_lim, r_lim) -> str:
    if not all(map(math.isfinite, (phi, u, v, r))):
        what = "non-finite state"
    elif abs(phi) > roll_lim:
        what = f"roll {math.degrees(phi):.0f} deg beyond {math.degrees(roll_lim):.1f}"
    elif abs(r) > r_lim:
        what = f"yaw rate {math.degrees(r):.1f} deg/s beyond {math.degrees(r_lim):.1f}"
    else:
        what = f"speed {math.hypot(u, v):.1f} m/s beyond {speed_lim:.1f}"
    return f"model path diverged at +{t:.0f} s: {what}"


class DiscreteLinearModel:
    """A ``PredictionModel`` from a continuous linear lateral model, discretised exactly with a
    zero-order hold at ``h_s`` (x' = A x + B delta_R, state order v, p, r, phi as in docs/design.md
    sec. 4), constant surge. For tests and benches: the true linear containership of
    docs/containership.md sec. 2 (reordered from its v, r, p, phi) is one of these. ``bias`` is a
    constant [v p r] term per step (eq. 4.18-4.19 keep it); there are no noise terms.

    ``U0_mps`` set: A and B are taken as valid at U0 and rescaled to the step's speed U the way
    the prime-system equation of docs/containership.md sec. 2 scales: the v, p, r columns of A by
    U/U0, the phi column and B by (U/U0)^2 (the Lcontainer.m scaling speed is sqrt(U0^2+v^2)).
    Discretisations are cached per 1 mm/s of speed."""

    name = "linear"
    prime_I = False
    needs_thrust = False
    bias_roll_rad = math.nan

    def __init__(self, A, B, h_s: float, bias=(0.0, 0.0, 0.0), U0_mps: float | None = None) -> None:
        import numpy as np

        self._A = np.asarray(A, dtype=float).reshape(4, 4)
        self._B = np.asarray(B, dtype=float).reshape(4)
        self.h_s = float(h_s)
        self.bias = tuple(float(b) for b in bias)
        self.U0_mps = U0_mps
        self.usable = self.converged = True   # a given model: known, not being identified
        self._cache: dict[int, tuple] = {}
        self.F, self.G = self._discretise(1.0)

    def _discretise(self, k: float):
        import numpy as np
        from scipy.linalg import expm

        A = self._A.copy()
        B = self._B.copy()
        if k != 1.0:
            A[:3, :3] *= k
            A[:3, 3] *= k * k
            B[:3] *= k * k
        M = np.zeros((5, 5))
        M[:4, :4] = A
        M[:4, 4] = B
        Md = expm(M * self.h_s)
        return ([[float(x) for x in Md[i, :4]] for i in range(3)], [float(Md[i, 4]) for i in range(3)])

    def lateral_step(self, v, p, r, phi, delta_R_rad, U_mps, first, U1_mps=None):
        if self.U0_mps is None:
            F, G = self.F, self.G
        else:
            key = int(round(U_mps * 1000.0))
            fg = self._cache.get(key)
            if fg is None:
                fg = self._cache[key] = self._discretise(key / 1000.0 / self.U0_mps)
            F, G = fg
        b = self.bias
        f0, f1, f2 = F
        return (f0[0] * v + f0[1] * p + f0[2] * r + f0[3] * phi + G[0] * delta_R_rad + b[0],
                f1[0] * v + f1[1] * p + f1[2] * r + f1[3] * phi + G[1] * delta_R_rad + b[1],
                f2[0] * v + f2[1] * p + f2[2] * r + f2[3] * phi + G[2] * delta_R_rad + b[2])

    def surge_step(self, u, v, r, delta_sq_rad2, n_abs_n_rpm2, first):
        return u


def current_from(vn_mps: float, ve_mps: float, mode: str = "given") -> CurrentEstimate:
    """A fixed, valid current (tests, benches, a current typed in by the navigator)."""
    return CurrentEstimate(t_s=math.nan, vn_mps=vn_mps, ve_mps=ve_mps,
                           set_deg=math.degrees(math.atan2(ve_mps, vn_mps)) % 360.0,
                           drift_kn=mps_to_kn(math.hypot(vn_mps, ve_mps)), valid=True, mode=mode)
