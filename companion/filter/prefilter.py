"""Kalman pre-filter: validated, gated measurements -> ShipState on a fixed time grid
(docs/design.md sec. 1 and 8, thesis sec. V.G and ch. VI).

The thesis differentiated 1 Hz angles for the rates, which made the estimator track noise;
its 0.2 Hz FIR fixed that but delayed the prediction after a rudder order. Here each rate is a
state of a small kinematic Kalman filter, so it is estimated from the angle samples (and a
rate sensor when there is one) with little lag:

- heading: x = [psi, r, r_dot], white jerk; heading innovation wrapped to [-pi, pi);
- roll:    x = [phi, p, p_dot], white jerk;
- surge/sway through the water: x = [u, u_dot], [v, v_dot], white acceleration rate;
- position/velocity: x = [north, vn, east, ve] in a local NED frame, white acceleration.

Every update is gated by its normalised innovation squared against chi2(dof, gate_prob)
(docs/protocols.md sec. 6.1 pattern): a GPS jump or a corrupted heading is rejected and counted;
rejections that persist for ``gate_reset_s`` re-initialise the filter on the measurement
(the sensor really moved, or our state was wrong). Rudders, shaft speeds, orders, wind and
current are held (last value) with staleness checks. Multi-rudder / multi-shaft
superposition per docs/design.md sec. 2 (eq. 2.1, 2.2). A rudder known only by its order (an
autopilot's steering servo) is turned into an angle by a steering-gear model.

Any ship (docs/design.md sec. 3b): the process noise, rate validity, speed thresholds and the
steering-gear figures follow the ship's L and U0 (``SCALED``, ``PreFilterConfig.resolved``);
measurement noise figures are the sensors' own and act as floors, the actual noise being
learned from the innovations (``_Chain.update``). The roll's process noise further follows
the roll the ship shows, and its sensor noise is learned from the readings' scatter
(``_Chain._follow_amplitude``, ``_scatter_var``): a stiff hull rolling a tenth of the
containership's got the containership's roll scaled by T^-5.

Time: ``add(m)`` only validates and buffers; ``poll(t_now_s)`` processes buffered
measurements in time order up to each grid instant k*h and emits the state there, for every
grid instant <= t_now (live, replay and simulation share this one code path; the output is a
pure function of the input sequence). Measurements older than the last emitted instant are
late (counted, dropped); a jump backwards or forwards of more than ``clock_jump_s`` restarts
the filters on the new time base (counted).

The Kalman steps are filterpy 2.0.0's ``KalmanFilter.predict`` / ``update`` written out
(``_kf_predict``, ``_kf_update``, ``_Chain._update_scalar``; tests/test_prefilter_kf.py checks
them against filterpy bit for bit) and the chi2 gate's quantile is in closed form (``_chi2_ppf``,
within a few ulps of scipy.stats' ``chi2.ppf``): importing filterpy pulls in scipy.stats, ~70 MB
of a companion computer's memory and most of the start-up time (scipy.special alone ~18 MB), and
its per-call generality cost more than the arithmetic on these 2- to 4-state filters.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass, field
from statistics import NormalDist

import numpy as np

from companion.core.geo import LocalFrame
from companion.core.health import Health, HealthConfig
from companion.core.measurements import Kind, Measurement
from companion.core.scale import ScaledTable, ShipScale, resolve_scaled
from companion.core.state import ShipState
from companion.core.units import DEG, wrap_2pi, wrap_pi
from companion.inputs.sources import SourceSelector, source_type

NAN = math.nan


# Motion settings in the ship's own units (docs/design.md sec. 3b): L, U0, T = L/U0. Each
# is the containership's former absolute figure (T = 25 s, U0 = 7 m/s) made nondimensional, so
# that ship keeps exactly its tuned values and every other ship gets the same figure in its
# own units. name: (value in the ship's units, speed power, time power) for ShipScale.to_si.
_T0, _U00 = 25.0, 7.0
_COMPASS_TYPES = frozenset(("HDG", "HDM", "VFR_HUD"))
SCALED: ScaledTable = {
    # white jerk of heading / roll, rad^2 / T^5; white acceleration rate of u, v, U0^2 / T^5;
    # white acceleration of the position filter, U0^2 / T^3
    "heading_jerk_psd": ((0.02 * DEG) ** 2 * _T0 ** 5, 0, 5),        # 1.19
    "roll_jerk_psd": ((0.1 * DEG) ** 2 * _T0 ** 5, 0, 5),            # 29.7
    "speed_accdot_psd": (1e-4 * _T0 ** 5 / _U00 ** 2, 2, 5),         # 19.9
    "position_acc_psd": (0.02 * _T0 ** 3 / _U00 ** 2, 2, 3),         # 6.38
    # a rate is valid once its posterior std is below this (rad / T): 0.22 = 12.5 deg per T
    "rate_valid_std_radps": (0.5 * DEG * _T0, 0, 1),
    # ground velocity from positions alone is valid below this std (U0)
    "vel_valid_std_mps": (0.5 / _U00, 1, 0),
    # course over ground is noise below this speed (U0)
    "cog_min_speed_mps": (0.2 / _U00, 1, 0),
    # steering gear, for a rudder known only by its order: rate limit (rad / T) and servo
    # time constant (T); the containership's 5 deg/s and 1 s (docs/containership.md 1.2)
    "rudder_gear_rate_radps": (5.0 * DEG * _T0, 0, 1),
    "rudder_gear_tc_s": (1.0 / _T0, 0, -1),
    # the estimator step itself: 0.008 L/U0 (the thesis' h = 0.2 s at L/U0 = 25 s), i.e. 125
    # steps per L/U0, so every per-step figure downstream (forgetting factors, ELS noise terms,
    # integration windows in steps) has the same memory in L/U0 on every ship
    "rate_hz": (_T0 / 0.2, 0, 1),
    # memory of the roll amplitude the roll process noise follows: 2 L/U0
    "roll_amp_memory_s": (2.0, 0, -1),
}
# the derived estimator rate stays within what a pre-filter on live sensor data can use
RATE_HZ_DERIVED = (1.0, 100.0)

# The measurements the identifier regresses on, per regression variable (docs/design.md sec.
# 3b "The rates too"): each stream is a list of alternatives in the pre-filter's order of
# preference (a rudder angle before an order; a water-speed log before the GPS, which gives
# surge from SOG and, through the observer, sway when there is no log); an alternative is
# any of its kinds (a heading or a rate-of-turn update both update the yaw rate).
RATE_STREAMS: tuple[tuple[str, tuple[tuple[str, ...], ...]], ...] = (
    ("heading", ((Kind.HEADING, Kind.YAW_RATE),)),
    ("roll", ((Kind.ROLL, Kind.ROLL_RATE),)),
    ("rudder", ((Kind.RUDDER,), (Kind.RUDDER_ORDER,))),
    ("shaft", ((Kind.SHAFT_RPM,),)),
    ("speed log", ((Kind.V_WATER_BODY, Kind.WATER_SPEED),)),
    ("GPS", ((Kind.SOG_COG, Kind.V_GROUND_NED, Kind.POSITION),)),
)
_RATE_KINDS = frozenset(k for _, alts in RATE_STREAMS for kinds in alts for k in kinds)
_RATE_SAMPLES = 64        # intervals kept per (kind, index): the median is over these


class SensorRates:
    """The update intervals the identification sensors actually deliver, learned from the
    measurement times over the first ``learn_s`` of data (docs/design.md sec. 3b).

    Per (kind, index) the median interval between distinct measurement times; per stream
    (``RATE_STREAMS``) the fastest kind of its first alternative with data, the slowest index
    (every rudder and shaft is needed); the GPS counts only without a water-speed log (surge and
    sway then come from it). ``slowest()`` is the longest stream interval: the identifier's
    regression variables are known no more often than that, and between two readings the
    pre-filter only extrapolates. A pure function of the measurement sequence (a replay
    learns the same)."""

    def __init__(self) -> None:
        self._last: dict[tuple[str, int], float] = {}
        self._dts: dict[tuple[str, int], list[float]] = {}

    def add(self, m: Measurement) -> None:
        if m.kind not in _RATE_KINDS:
            return
        key = (m.kind, m.index)
        last = self._last.get(key)
        if last is not None and m.t_s <= last:
            return          # the same reading through another sentence, or out of order
        self._last[key] = m.t_s
        if last is not None:
            d = self._dts.setdefault(key, [])
            if len(d) < _RATE_SAMPLES:
                d.append(m.t_s - last)

    def intervals(self) -> dict[str, float]:
        """Stream name -> its update interval (s), for the streams with data."""
        med: dict[str, list[float]] = {}
        for (kind, _), d in self._dts.items():
            med.setdefault(kind, []).append(float(np.median(d)))
        kind_dt = {k: max(v) for k, v in med.items()}     # the slowest rudder / shaft
        out = {}
        for name, alts in RATE_STREAMS:
            for kinds in alts:
                have = [kind_dt[k] for k in kinds if k in kind_dt]
                if have:
                    out[name] = min(have)
                    break
        if "speed log" in out:
            out.pop("GPS", None)
        return out

    def slowest(self) -> tuple[str, float]:
        """(stream, interval s) of the slowest identification stream; ("", 0) without data."""
        iv = self.intervals()
        if not iv:
            return "", 0.0
        name = max(iv, key=lambda n: (iv[n], n))
        return name, iv[name]


@dataclass
class PreFilterConfig:
    """Pre-filter settings; noise figures are 1-sigma in SI units.

    Measurement noise, plausibility limits and staleness are properties of the sensors and are
    absolute. The process noise of the ship's motion, the rate-validity threshold and the
    speed thresholds are left unset (None): ``resolved(scale)`` derives them from the ship's
    L and U0 (``SCALED``; docs/design.md sec. 3b). A figure set here overrides the rule."""

    rate_hz: float | None = None         # estimator rate; None: 125 per L/U0 (5 Hz, thesis h = 0.2 s, for
                                         # the containership), within RATE_HZ_DERIVED, then slowed to
                                         # the sensors (steps_per_reading); a rate set here is kept
    # With rate_hz unset: the estimator takes at most about this many steps per update of the
    # slowest identification sensor (``SensorRates``, learned over the first rate_learn_s of
    # data): the step is the whole multiple of the L/U0 step nearest to that interval / this.
    # 5 = the thesis' h = 0.2 s on the containership's 1 Hz log (a sensor-rate figure, like
    # the noise figures; 0 = the L/U0 step whatever the sensors)
    steps_per_reading: float = 5.0
    rate_learn_s: float = 5.0            # s of data the sensors' rates are learned from (absolute)
    hold_back_s: float = 0.0             # live: emit only up to t_now - this (input latency)
    gate_prob: float = 0.9999            # chi2 gate probability
    gate_reset_s: float = 3.0            # persistent rejection this long -> re-initialise (sensor glitch length)
    reinit_after_s: float = 5.0          # filter not updated this long -> restart on next data
    clock_jump_s: float = 30.0           # time steps larger than this restart the filters
    origin_lat_deg: float | None = None  # local NED origin; None = first accepted fix
    origin_lon_deg: float | None = None
    # staleness (s) after which a state is flagged invalid (and a source loses priority):
    # a sensor property (its output interval), not scaled
    stale_s: dict[str, float] = field(default_factory=lambda: {
        "heading": 1.5, "yaw_rate": 1.5, "roll": 1.5, "roll_rate": 1.5, "rudder": 1.5,
        "rudder_order": 5.0, "shaft_rpm": 3.5, "shaft_order": 5.0, "position": 1.9, "v_ground_ned": 1.9,
        "sog_cog": 1.9, "u": 3.5, "v": 3.5, "wind_rel": 5.0, "current": 5.0})
    # measurement noise: sensor properties (absolute)
    heading_std_rad: float = 0.12 * DEG  # 0.1 deg gyro noise + 0.1 deg quantisation
    # magnetic compass (HDG, HDM) and whole-degree headings (VFR_HUD): a fluxgate's 0.1 deg
    # resolution, deviation swing and, on a small craft, wave yaw the jerk model cannot follow
    compass_heading_std_rad: float = 0.3 * DEG
    yaw_rate_std_radps: float = 0.05 * DEG
    roll_std_rad: float = 0.02 * DEG
    roll_rate_std_radps: float = 0.1 * DEG
    speed_std_mps: float = 0.02
    position_std_m: float = 3.0          # GPS (a sensor property: not scaled with the ship)
    vel_ground_std_mps: float = 0.1
    # the angle / rate / speed noise figures above are floors: each filter learns the actual
    # measurement noise from its innovations over about this many updates (0 = fixed figures)
    noise_adapt_updates: int = 20
    # Roll: its process noise follows the roll the ship shows (``_Chain._follow_amplitude``):
    # the roll PSD below is stated for a roll of this RMS (deg; the containership's zig-zags
    # and turns roll 2-3 deg RMS), and scaled by (roll RMS seen / this)^2, at most 1, over
    # ``roll_amp_memory_s``; the roll sensor's noise is then learned from its readings'
    # scatter. 0 = the PSD as stated and the noise from the innovations.
    roll_psd_amplitude_deg: float = 2.0
    roll_amp_memory_s: float | None = None     # None = from [ship]: 2 L/U0
    # process noise: spectral densities of the white jerk / acceleration driving each filter;
    # None = from [ship] (SCALED)
    heading_jerk_psd: float | None = None      # (rad/s^3)^2 s; containership (0.02 deg)^2
    roll_jerk_psd: float | None = None         # (rad/s^3)^2 s; containership (0.1 deg)^2
    speed_accdot_psd: float | None = None      # (m/s^3)^2 s; containership 1e-4
    position_acc_psd: float | None = None      # (m/s^2)^2 s; containership 0.02
    # validity: a rate is valid only once its posterior std is below this (None = from [ship])
    rate_valid_std_radps: float | None = None  # containership 0.5 deg/s
    vel_valid_std_mps: float | None = None     # velocity from positions only; containership 0.5
    cog_min_speed_mps: float | None = None     # COG valid above this SOG; containership 0.2
    # No rudder angle sensor but a rudder order (an autopilot's steering servo output, ROR):
    # the rudder angle is the order through a steering-gear model (first-order servo inside a
    # rate limit); false = no rudder angle at all then
    rudder_from_order: bool = True
    rudder_gear_rate_radps: float | None = None  # containership 5 deg/s
    rudder_gear_tc_s: float | None = None        # containership 1 s
    # No rudder (angle or order) ever seen but port and stbd shafts (NMEA RPM odd = stbd,
    # even = port; MAVLink skid steer): their differential thrust is the steering input
    # (ShipState.diff_thrust, .steer); false = such a boat has no steering input
    diff_thrust_steering: bool = True
    # plausibility limits (reject beyond): sensor ranges
    max_yaw_rate_radps: float = 6.0
    max_roll_rate_radps: float = 3.0
    max_rudder_rad: float = 60.0 * DEG
    max_rpm: float = 10000.0
    max_speed_mps: float = 40.0
    health: HealthConfig | None = None

    def resolved(self, scale: ShipScale | None = None) -> PreFilterConfig:
        """A copy with every unset ship-motion figure derived from ``scale`` (L, U0)."""
        r = resolve_scaled(self, SCALED, scale)
        if self.rate_hz is None:
            lo, hi = RATE_HZ_DERIVED
            r = dataclasses.replace(r, rate_hz=min(max(r.rate_hz, lo), hi))
        return r


_FQ_CACHE = 64   # distinct steps kept per filter (bounded: irregular timing just rebuilds)


def _jerk_q(dt: float, q: float) -> np.ndarray:
    """Discrete Q of a white-jerk (constant-acceleration) 3-state chain, PSD q."""
    d2, d3 = dt * dt, dt * dt * dt
    return q * np.array([[d3 * d2 / 20.0, d2 * d2 / 8.0, d3 / 6.0],
                         [d2 * d2 / 8.0, d3 / 3.0, d2 / 2.0],
                         [d3 / 6.0, d2 / 2.0, dt]])


def _acc_q(dt: float, q: float) -> np.ndarray:
    """Discrete Q of a white-acceleration (constant-velocity) 2-state chain, PSD q."""
    return q * np.array([[dt ** 3 / 3.0, dt * dt / 2.0], [dt * dt / 2.0, dt]])


class _Chain:
    """A kinematic chain x = [y, y', (y'')] of order 2 or 3 (a Kalman filter), with its own
    clock, chi2 gating and optional angle wrap of state 0."""

    def __init__(self, order: int, psd: float, init_var: tuple[float, ...], gate_prob: float,
                 angle: bool = False, adapt_updates: int = 0, amp_ref: float = 0.0,
                 amp_memory_s: float = 0.0) -> None:
        self.order = order
        self.psd = psd
        # process noise following the motion (``_follow_amplitude``): Q = q_scale x the PSD's
        # Q; the measurement noise then comes from the readings' own scatter (``_scatter_var``)
        self.amp_ref, self.amp_memory_s = amp_ref, amp_memory_s
        self.follows = amp_ref > 0.0 and amp_memory_s > 0.0 and adapt_updates > 0
        self.q_scale = 1.0
        self._ms = 0.0                   # peak-held mean square of state 0's readings
        self._t_init = self._t_ms = math.inf   # when the filter was (re)initialised, _ms updated
        self._q_nis = 1.0                # the scale the innovations ask for (``_adapt_q_nis``)
        self._r_scatter = 0.0            # state 0's noise variance from its readings' scatter
        self._last_z: list[list[tuple[float, float]]] = [[] for _ in range(order)]
        self._n_scatter = [0] * order
        self.angle = angle
        self.init_var = init_var
        self.kf = _KfState(order)
        self.t: float | None = None
        self.t_update = -math.inf           # last accepted update, per observed state
        self.t_obs = [-math.inf] * order
        self.reject_since: list[float | None] = [None] * order  # per measured state
        self._gate = _chi2_ppf(gate_prob, 1)
        self._H = [np.eye(1, order, i) for i in range(order)]
        # measurement-noise adaptation per measured state (see ``update``)
        self._adapt = 1.0 / adapt_updates if adapt_updates > 0 else 0.0
        self._r_seen = [0.0] * order
        self.r_scale = [1.0] * order
        self._fq: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def _F(self, dt: float) -> np.ndarray:
        if self.order == 3:
            return np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        return np.array([[1.0, dt], [0.0, 1.0]])

    def _Q(self, dt: float) -> np.ndarray:
        return _jerk_q(dt, self.psd) if self.order == 3 else _acc_q(dt, self.psd)

    def _FQ(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """F and Q of step ``dt``, cached: sensors at fixed rates give a handful of distinct
        steps (a dozen in a zig-zag replay), and building the matrices cost as much as using
        them. Never written to (the Kalman steps make new arrays), so sharing is safe."""
        fq = self._fq.get(dt)
        if fq is None:
            if len(self._fq) >= _FQ_CACHE:
                self._fq.clear()
            fq = self._fq[dt] = (self._F(dt), self._Q(dt))
        return fq

    def init(self, t: float, i: int, z: float) -> None:
        self.kf.x = np.zeros((self.order, 1))
        self.kf.x[i, 0] = z
        self.kf.P = np.diag(self.init_var).astype(float)
        self.kf.P[i, i] = self._meas_var
        self.t = t
        self.t_update = t
        self.t_obs = [-math.inf] * self.order
        self.t_obs[i] = t
        self.reject_since = [None] * self.order
        self._r_seen = [0.0] * self.order
        self.r_scale = [1.0] * self.order
        self._last_z = [[] for _ in range(self.order)]
        self._n_scatter = [0] * self.order
        self.q_scale, self._ms, self._t_init, self._t_ms, self._q_nis = 1.0, 0.0, t, t, 1.0
        self._r_scatter = 0.0

    def restart_state(self, t: float, i: int, z: float, var: float) -> None:
        """Another sensor took over state i (its own bias): restart that state on it."""
        self.predict_to(t)
        self.kf.x[i, 0] = z
        self.kf.P[i, :] = 0.0
        self.kf.P[:, i] = 0.0
        self.kf.P[i, i] = var
        self.t_update = t
        self.t_obs[i] = t
        self.reject_since[i] = None
        self._r_seen[i] = 0.0
        self.r_scale[i] = 1.0
        self._last_z[i] = []
        self._n_scatter[i] = 0

    def predict_to(self, t: float) -> None:
        dt = t - self.t
        if dt > 0.0:
            F, Q = self._FQ(dt)
            _kf_predict(self.kf, F, Q * self.q_scale if self.q_scale != 1.0 else Q)
            self.t = t

    def _scatter_var(self, i: int, t: float, z: float) -> float:
        """Measurement noise of state i from the measurements alone (a difference-based
        variance estimate, Rice 1984, Gasser et al. 1986): the middle of three samples less
        the straight line through the outer two, e = z1 - (w0 z0 + w2 z2), has variance
        R (1 + w0^2 + w2^2) plus the signal's curvature term (phi'' h1 h2 / 2), which is small
        when the sensor samples the motion finely. NaN until three samples are in."""
        last = self._last_z[i]
        last.append((t, z))
        if len(last) > 3:
            del last[0]
        if len(last) < 3:
            return NAN
        (t0, z0), (t1, z1), (t2, z2) = last
        if not t0 < t1 < t2:
            return NAN
        w0 = (t2 - t1) / (t2 - t0)
        w2 = 1.0 - w0
        e = z1 - (w0 * z0 + w2 * z2)
        if self.angle and i == 0:
            e = wrap_pi(e)
        return e * e / (1.0 + w0 * w0 + w2 * w2)

    def _follow_amplitude(self, t: float, z: float) -> None:
        """The process noise follows the motion the readings show: a white jerk that moves
        an angle by A over the time scale T has a PSD ~ A^2 / T^5, so the PSD (stated for a
        motion of RMS ``amp_ref``, the containership's roll) is scaled by the mean square of
        the readings over ``amp_memory_s`` (peak-held: a rising motion raises it at once)
        over ``amp_ref^2``, at most 1 and at least the sensor's noise over ``amp_ref^2``;
        the PSD as stated until the readings have been seen for that memory (and their noise
        learned), and while a rate sensor measures the rate itself (the filter's rate is then
        not the angles' differences). Never below what the innovations ask for (``_q_nis``): readings the white
        jerk cannot reconcile at that level (a roll rate that is a body rate, not the roll
        angle's derivative, on a pitched hull turning fast) raise it back toward the PSD."""
        dt = t - self._t_ms
        decay = math.exp(-dt / self.amp_memory_s) if math.isfinite(dt) and dt > 0.0 else 1.0
        self._ms, self._t_ms = max(z * z, self._ms * decay), t
        if t - self._t_init < self.amp_memory_s or t - self.t_obs[1] < self.amp_memory_s:
            self.q_scale = 1.0      # not seen long enough, or a rate sensor measures the rate
            return
        floor = self._r_scatter
        self.q_scale = min(1.0, max(self._ms / (self.amp_ref * self.amp_ref), floor / (self.amp_ref * self.amp_ref),
                                    self._q_nis))

    def _adapt_q_nis(self, nis: float) -> None:
        """The process-noise scale the innovations ask for (covariance matching, Mehra 1972):
        E[y^2 / S] = 1 when Q matches what the readings do, below when Q is larger, above
        when the filter cannot follow them; followed in the log domain over ~5 updates, each
        NIS clipped at 5 (one glitch raises it by at most exp(0.8)), within [1e-8, 1]."""
        self._q_nis = min(1.0, max(1e-8, self._q_nis * math.exp((min(nis, 5.0) - 1.0) / 5.0)))

    def update(self, t: float, i: int, z: float, var: float, gate_reset_s: float,
               reinit_after_s: float, switched: bool = False) -> str:
        """Apply measurement of state i; returns 'init', 'ok' or 'rejected'.

        ``var`` is the sensor's noise figure, a floor: the variance used is ``var`` times
        ``r_scale[i]``, learned from the innovations (innovation-based adaptive estimation,
        Mehra 1970): E[y^2] = P_ii + R, so the running mean of y^2 - P_ii over about
        ``adapt_updates`` updates (each y^2 clipped at the gate) estimates the actual R. A
        compass noisier than the figure, or timing jitter on a logged feed, then widens the
        gate and smooths the rate instead of rejecting most headings."""
        var0 = var
        var = var0 * self.r_scale[i]
        self._meas_var = var
        if self.t is None or t - self.t_update > reinit_after_s:
            self.init(t, i, z)
            return "init"
        if switched:
            self.restart_state(t, i, z, var)
            return "init"
        self.predict_to(t)
        x = self.kf.x
        y = z - x[i, 0]
        if self.angle and i == 0:
            y = wrap_pi(y)
        s = self.kf.P[i, i] + var
        if self.follows:
            self._adapt_q_nis(y * y / s)
        # angle readings alone, seen for amp_memory_s (no rate sensor on this chain then)
        scatter = self.follows and i == 0 and t - self._t_init >= self.amp_memory_s \
            and t - self.t_obs[1] >= self.amp_memory_s
        if self.follows and i == 0:
            # the angle's R from its readings' scatter (innovation-free), once they have been
            # seen for amp_memory_s, and Q from the motion they show; before, and with a rate
            # sensor, R is learned from the innovations as on the other chains (below: a body
            # rate's difference from the angle's derivative is taken up there too)
            sv = self._scatter_var(i, t, z)
            if math.isfinite(sv):
                # a plain mean over the first samples, then the running one
                self._n_scatter[i] += 1
                a = max(self._adapt, 1.0 / self._n_scatter[i])
                self._r_scatter += a * (min(sv, self._gate * s) - self._r_scatter)
            if scatter:
                self._r_seen[i] = self._r_scatter
                self.r_scale[i] = max(1.0, self._r_seen[i] / var0)
            self._follow_amplitude(t, z)
        if not scatter and self._adapt > 0.0:
            excess = min(y * y, self._gate * s) - self.kf.P[i, i]
            self._r_seen[i] += self._adapt * (excess - self._r_seen[i])
            self.r_scale[i] = max(1.0, self._r_seen[i] / var0)
        if y * y / s > self._gate:
            since = self.reject_since[i]
            if since is None:
                self.reject_since[i] = t
            elif t - since >= gate_reset_s:
                self.restart_state(t, i, z, var)
                return "init"
            return "rejected"
        self.reject_since[i] = None
        self._update_scalar(i, x[i, 0] + y, var)
        self.t_update = t
        self.t_obs[i] = t
        return "ok"

    def peek(self, t: float, variances: bool = True) -> tuple[list[float], list[float]]:
        """State and variances (``variances``; else []) extrapolated to t, without changing
        the filter."""
        dt = t - self.t
        x = self.kf.x[:, 0]
        if dt <= 0.0:
            return x.tolist(), self.kf.P.diagonal().tolist() if variances else []
        F, Q = self._FQ(dt)
        xs = F @ x
        if not variances:
            return xs.tolist(), []
        P = F @ self.kf.P @ F.T + Q * self.q_scale
        return xs.tolist(), P.diagonal().tolist()

    # filterpy's KalmanFilter.update with H = e_i, one scalar measurement, written out: the same
    # numbers bit for bit (the one-hot products and the 1x1 inverse are exact, the two general
    # products stay numpy's), without its per-call generality (isscalar, eye(R), inv, deepcopy
    # of z, prior/posterior copies), which cost most of the pre-filter's time.
    _EYE = {2: np.eye(2), 3: np.eye(3)}

    def _update_scalar(self, i: int, z: float, var: float) -> None:
        kf = self.kf
        x, P = kf.x, kf.P
        y = z - x[i, 0]
        k = P[:, i] * (1.0 / (P[i, i] + var))        # K = P H' S^-1
        kf.x = x + (k * y)[:, None]
        i_kh = self._EYE[self.order].copy()
        i_kh[:, i] -= k
        kf.P = np.dot(np.dot(i_kh, P), i_kh.T) + (k * var)[:, None] * k  # Joseph form, as filterpy


class _CV2D:
    """Constant-velocity [n, vn, e, ve] filter for position and ground velocity."""

    def __init__(self, cfg: PreFilterConfig) -> None:
        self.cfg = cfg
        self.kf = _KfState(4)
        self.t: float | None = None
        self.t_pos = -math.inf
        self.t_vel = -math.inf
        self.t_update = -math.inf
        self.reject_since: dict[bool, float | None] = {True: None, False: None}  # per pos/vel
        self._gate = _chi2_ppf(cfg.gate_prob, 2)
        self._Hp = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
        self._Hv = np.array([[0, 1.0, 0, 0], [0, 0, 0, 1.0]])
        self._fq: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._R: dict[float, np.ndarray] = {}     # eye(2) * var per noise figure (never written)

    def _FQ(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """F and Q of step ``dt``, cached as in ``_Chain._FQ``."""
        fq = self._fq.get(dt)
        if fq is None:
            if len(self._fq) >= _FQ_CACHE:
                self._fq.clear()
            fq = self._fq[dt] = self._build_FQ(dt)
        return fq

    def _build_FQ(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        F = np.eye(4)
        F[0, 1] = F[2, 3] = dt
        q = _acc_q(dt, self.cfg.position_acc_psd)
        Q = np.zeros((4, 4))
        Q[0:2, 0:2] = q
        Q[2:4, 2:4] = q
        return F, Q

    def _init(self, t: float, z: np.ndarray, pos: bool, var: float) -> None:
        self.kf.x = np.zeros((4, 1))
        self.kf.P = np.diag([1e6, 100.0, 1e6, 100.0])
        idx = (0, 2) if pos else (1, 3)
        for k, j in enumerate(idx):
            self.kf.x[j, 0] = z[k]
            self.kf.P[j, j] = var
        self.t = t
        self.t_update = t
        self.t_pos = t if pos else -math.inf
        self.t_vel = -math.inf if pos else t
        self.reject_since = {True: None, False: None}

    def update(self, t: float, z: tuple[float, float], pos: bool, var: float) -> str:
        cfg = self.cfg
        zz = np.array([[z[0]], [z[1]]])
        if self.t is None or t - self.t_update > cfg.reinit_after_s or (pos and self.t_pos == -math.inf):
            if self.t is None or not pos or t - self.t_update > cfg.reinit_after_s:
                self._init(t, zz[:, 0], pos, var)
                return "init"
            # first position after velocities only: take it as it is
            self.kf.x[0, 0], self.kf.x[2, 0] = z
            self.kf.P[0, 0] = self.kf.P[2, 2] = var
            self.t_pos = t
            return "init"
        dt = t - self.t
        if dt > 0.0:
            F, Q = self._FQ(dt)
            _kf_predict(self.kf, F, Q)
            self.t = t
        H = self._Hp if pos else self._Hv
        R = self._R.get(var)
        if R is None:
            if len(self._R) >= _FQ_CACHE:
                self._R.clear()
            R = self._R[var] = np.eye(2) * var
        y = zz - H @ self.kf.x
        S = H @ self.kf.P @ H.T + R
        d2 = float((y.T @ _solve2(S, y))[0, 0])
        if d2 > self._gate:
            since = self.reject_since[pos]
            if since is None:
                self.reject_since[pos] = t
            elif t - since >= cfg.gate_reset_s:
                if pos:
                    self._init(t, zz[:, 0], pos, var)
                else:  # velocity re-initialised, position kept
                    self.kf.x[1, 0], self.kf.x[3, 0] = z
                    self.kf.P[1, 1] = self.kf.P[3, 3] = var
                    self.reject_since[pos] = None
                return "init"
            return "rejected"
        self.reject_since[pos] = None
        _kf_update(self.kf, zz, R, H)
        self.t_update = t
        if pos:
            self.t_pos = t
        else:
            self.t_vel = t
        return "ok"

    def peek(self, t: float) -> list[float]:
        dt = t - self.t
        x = self.kf.x[:, 0]
        if dt <= 0.0:
            return [float(v) for v in x]
        return [float(x[0] + x[1] * dt), float(x[1]), float(x[2] + x[3] * dt), float(x[3])]


def _chi2_ppf(p: float, dof: int) -> float:
    """scipy.stats.chi2.ppf(p, dof) for the gates' 1 and 2 degrees of freedom, in closed form:
    chi2(1) is the square of a standard normal (its quantile from the stdlib's inverse normal
    CDF), chi2(2) an exponential with mean 2. scipy.special would cost ~18 MB of resident memory
    on a companion computer for these two numbers (tests/test_prefilter.py checks them)."""
    if dof == 1:
        return NormalDist().inv_cdf(0.5 * (1.0 - p)) ** 2   # the upper tail: 1 - p is exact
    if dof == 2:
        return -2.0 * math.log1p(-p)
    raise ValueError(f"chi2 gate with {dof} degrees of freedom: only 1 and 2 are used")


class _KfState:
    """State and covariance of a Kalman filter, named as filterpy's ``KalmanFilter``."""

    def __init__(self, dim_x: int) -> None:
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)
        self._I = np.eye(dim_x)


# filterpy 2.0.0's KalmanFilter.predict / update (alpha = 1, no control input), the same numpy
# calls in the same order (so the same numbers), minus its bookkeeping (prior / posterior copies,
# deepcopy of z, likelihood resets), which cost as much as the arithmetic on these small filters.
def _kf_predict(kf, F: np.ndarray, Q: np.ndarray) -> None:
    kf.x = np.dot(F, kf.x)
    kf.P = np.dot(np.dot(F, kf.P), F.T) + Q


# The position filter's north and east axes are uncoupled (F, Q, H, R and the initial P are
# block diagonal, so P stays so exactly): its 2 x 2 innovation covariance S is diagonal, and
# LAPACK's solve and inverse of a diagonal matrix are the division and the reciprocals (the
# same numbers, signed zeros too; a general S takes numpy's own).
def _solve2(S: np.ndarray, y: np.ndarray) -> np.ndarray:
    if S.shape == (2, 2) and S[0, 1] == 0.0 and S[1, 0] == 0.0:
        return y / S.diagonal()[:, None]
    return np.linalg.solve(S, y)


def _inv2(S: np.ndarray) -> np.ndarray:
    if S.shape == (2, 2) and S[0, 1] == 0.0 and S[1, 0] == 0.0:
        return np.diag(1.0 / S.diagonal())
    return np.linalg.inv(S)


def _kf_update(kf, z: np.ndarray, R: np.ndarray, H: np.ndarray) -> None:
    x, P = kf.x, kf.P
    y = z - np.dot(H, x)
    PHT = np.dot(P, H.T)
    K = np.dot(PHT, _inv2(np.dot(H, PHT) + R))
    kf.x = x + np.dot(K, y)
    I_KH = kf._I - np.dot(K, H)
    kf.P = np.dot(np.dot(I_KH, P), I_KH.T) + np.dot(np.dot(K, R), K.T)


class PreFilter:
    """Measurements in, ShipState at ``rate_hz`` out. See the module docstring."""

    def __init__(self, cfg: PreFilterConfig | None = None, scale: ShipScale | None = None) -> None:
        given = cfg or PreFilterConfig()
        self.cfg = given.resolved(scale)
        self.h_s = 1.0 / self.cfg.rate_hz
        # the step of 125 per L/U0 until the sensors' rates are known (``_learn_rate``)
        self.sensor_rates: SensorRates | None = \
            SensorRates() if given.rate_hz is None and self.cfg.steps_per_reading > 0 else None
        self._t_first = math.nan             # first measurement processed (rate learning)
        self.rate_note = ""                  # how the step was chosen, once it is (status)
        self.health = Health("prefilter", self.cfg.health)
        self.sources = SourceSelector(self.cfg.stale_s)
        self.frame: LocalFrame | None = None
        if self.cfg.origin_lat_deg is not None and self.cfg.origin_lon_deg is not None:
            self.frame = LocalFrame(self.cfg.origin_lat_deg, self.cfg.origin_lon_deg)
        self._buf: list[tuple[float, int, Measurement]] = []
        self._seq = 0
        self._t_max: float | None = None     # newest measurement time seen
        self._k: int | None = None           # next grid index
        self._t_done = -math.inf             # last emitted grid instant
        self.accepted: dict[str, int] = {}
        self.rejected: dict[str, int] = {}
        self.missing: dict[str, int] = {}
        self._ever_valid: set[str] = set()
        self.rudder_seen = False             # a rudder angle or order ever accepted: it steers
        self.states_out = 0
        self._reset_filters()

    # -- set-up ------------------------------------------------------------------------------
    def _reset_filters(self) -> None:
        c = self.cfg
        n = c.noise_adapt_updates
        self.heading = _Chain(3, c.heading_jerk_psd, (10.0, (5 * DEG) ** 2, (1 * DEG) ** 2), c.gate_prob,
                              angle=True, adapt_updates=n)
        self.roll = _Chain(3, c.roll_jerk_psd, (1.0, (5 * DEG) ** 2, (5 * DEG) ** 2), c.gate_prob, adapt_updates=n,
                           amp_ref=c.roll_psd_amplitude_deg * DEG, amp_memory_s=c.roll_amp_memory_s or 0.0)
        self.u = _Chain(2, c.speed_accdot_psd, (100.0, 0.01), c.gate_prob, adapt_updates=n)
        self.v = _Chain(2, c.speed_accdot_psd, (100.0, 0.01), c.gate_prob, adapt_updates=n)
        self.pos = _CV2D(c)
        self.held: dict[tuple[str, int], tuple[float, tuple[float, ...]]] = {}
        self._gear: dict[int, tuple[float, float]] = {}    # rudder index -> (t, angle) from the order
        self.rudder_source = "none"
        self.sources.reset()

    # -- input -------------------------------------------------------------------------------
    def add(self, m: Measurement) -> None:
        """Validate the measurement's time and buffer it for the next ``poll``."""
        t = m.t_s
        if not math.isfinite(t):
            self.health.bad("bad_time", 0.0, m)
            return
        if self._t_max is not None and t < self._t_max - self.cfg.clock_jump_s:
            self.health.bad("clock_backwards", t, m)
            self._restart()
        elif t <= self._t_done:
            self.health.bad("late", t, m)
            return
        if self._t_max is None or t > self._t_max:
            self._t_max = t
        item = (t, self._seq, m)
        self._seq += 1
        if self._buf and t < self._buf[-1][0]:
            bisect.insort(self._buf, item)
        else:
            self._buf.append(item)

    def restart_filters(self) -> None:
        """The data's time base was re-based upstream (a restarted sender): the filters
        restart on the new data, the grid and the buffered measurements are kept."""
        self.health.count("filters_restarted")
        self._reset_filters()

    def _restart(self) -> None:
        """New time base: drop everything time-dependent (counters are kept)."""
        self.health.count("dropped_on_restart", len(self._buf))
        self._buf.clear()
        self._t_max = None
        self._k = None
        self._t_done = -math.inf
        if self.sensor_rates is not None:    # still learning: from the new time base's data
            self.sensor_rates = SensorRates()
            self._t_first = math.nan
        self._reset_filters()

    # -- output ------------------------------------------------------------------------------
    def poll(self, t_now_s: float) -> list[ShipState]:
        """Emit the state at every grid instant k*h <= t_now - hold_back (never twice)."""
        out: list[ShipState] = []
        t_now = t_now_s - self.cfg.hold_back_s
        if not math.isfinite(t_now):
            self.health.bad("bad_time", 0.0, repr(t_now_s))
            return out
        h = self.h_s
        if self._k is None:
            if not self._buf:
                return out
            self._k = math.ceil(self._buf[0][0] / h)
        if self._k * h > t_now:
            return out      # most calls: the next grid instant is not due yet
        buf = self._buf
        i = 0
        # Bounded: a gap longer than clock_jump_s restarts the grid, so one poll emits at most
        # that many instants (plus restarts); a grid that does not advance (times so large
        # that k*h stops changing) ends the loop too.
        budget = 2 * int(self.cfg.clock_jump_s / h) + 16
        g_prev = -math.inf
        while budget > 0:
            budget -= 1
            g = self._k * h
            if g > t_now:
                break
            if g <= g_prev:
                self.health.bad("grid_stalled", 0.0, repr(g))
                self._k = None
                break
            g_prev = g
            nxt = buf[i][0] if i < len(buf) else t_now
            if nxt - g > self.cfg.clock_jump_s:
                # time jumped forward (in the data, or between two polls): restart there
                # instead of emitting every grid instant of the gap
                self.health.bad("clock_jump_forward", nxt, buf[i][2] if i < len(buf) else t_now)
                self._reset_filters()
                self._k = math.ceil(nxt / h)
                g_prev = -math.inf
                continue
            while i < len(buf) and buf[i][0] <= g:
                self._process(buf[i][2])
                i += 1
            if self.sensor_rates is not None and g >= self._t_first + self.cfg.rate_learn_s:
                h = self._learn_rate()
                if h != self.h_s:
                    self.h_s = h      # the grid from here on: k h, the first instant >= g
                    self._k = math.ceil(g / h - 1e-9)
                    g_prev = -math.inf
                    continue
            out.append(self._state(g))
            self._t_done = g
            self._k += 1
        del buf[:i]
        self.states_out += len(out)
        return out

    # -- processing --------------------------------------------------------------------------
    def _count(self, d: dict[str, int], kind: str) -> None:
        d[kind] = d.get(kind, 0) + 1

    def _learn_rate(self) -> float:
        """The estimator step from the sensors' learned update intervals (``SensorRates``):
        the L/U0 step h0 times the whole number nearest to (slowest interval / h0 /
        steps_per_reading), at least 1. Decided once; the status tells it (``rate_note``)."""
        assert self.sensor_rates is not None
        c, h0 = self.cfg, self.h_s
        name, dt = self.sensor_rates.slowest()
        self.sensor_rates = None
        m = max(1, round(dt / (h0 * c.steps_per_reading))) if dt > 0 else 1
        m = max(1, min(m, math.floor(1.0 / (RATE_HZ_DERIVED[0] * h0) + 1e-9)))   # not below 1 Hz
        h = h0 * m
        self.rate_note = (f"estimator {1.0 / h:.3g} Hz"
                          + (f", slowest sensor {name} {1.0 / dt:.3g} Hz" if dt > 0 else "")
                          + (f" (1/{m} of the L/U0 rate)" if m > 1 else ""))
        return h

    def _process(self, m: Measurement) -> None:
        c = self.cfg
        kind, t = m.kind, m.t_s
        if self.sensor_rates is not None:
            if not math.isfinite(self._t_first):
                self._t_first = t
            self.sensor_rates.add(m)
        vals = m.values
        if not all(map(math.isfinite, vals)):
            self._count(self.rejected, kind)
            self.health.bad("non_finite", t, m)
            return
        if kind == Kind.HEADING:
            if self.sources.offer("heading", kind, m.source, t):
                std = (c.compass_heading_std_rad if source_type(m.source) in _COMPASS_TYPES
                       else c.heading_std_rad)
                self._chain(self.heading, t, 0, vals[0], std ** 2, kind, m)
        elif kind == Kind.YAW_RATE:
            if abs(vals[0]) > c.max_yaw_rate_radps:
                return self._range(m)
            if self.sources.offer("yaw_rate", kind, m.source, t):
                self._chain(self.heading, t, 1, vals[0], c.yaw_rate_std_radps ** 2, kind, m)
        elif kind == Kind.ROLL:
            if abs(vals[0]) > math.pi / 2:
                return self._range(m)
            if self.sources.offer("roll", kind, m.source, t):
                self._chain(self.roll, t, 0, vals[0], c.roll_std_rad ** 2, kind, m)
        elif kind == Kind.ROLL_RATE:
            if abs(vals[0]) > c.max_roll_rate_radps:
                return self._range(m)
            if self.sources.offer("roll_rate", kind, m.source, t):
                self._chain(self.roll, t, 1, vals[0], c.roll_rate_std_radps ** 2, kind, m)
        elif kind in (Kind.RUDDER, Kind.RUDDER_ORDER):
            if abs(vals[0]) > c.max_rudder_rad:
                return self._range(m)
            self._hold(m, (kind, m.index))
        elif kind in (Kind.SHAFT_RPM, Kind.SHAFT_ORDER):
            if abs(vals[0]) > c.max_rpm:
                return self._range(m)
            self._hold(m, (kind, m.index))
        elif kind == Kind.POSITION:
            if self.sources.offer("position", kind, m.source, t):
                if self.frame is None:
                    self.frame = LocalFrame(vals[0], vals[1])
                n, e = self.frame.to_ned(vals[0], vals[1])
                self._pos(t, (n, e), True, c.position_std_m ** 2, kind, m)
        elif kind in (Kind.V_GROUND_NED, Kind.SOG_COG):
            if kind == Kind.SOG_COG:
                if not 0.0 <= vals[0] <= c.max_speed_mps:
                    return self._range(m)
                vn, ve = vals[0] * math.cos(vals[1]), vals[0] * math.sin(vals[1])
                rank = 1
            else:
                vn, ve = vals
                if math.hypot(vn, ve) > c.max_speed_mps:
                    return self._range(m)
                rank = 0
            if self.sources.offer("v_ground", kind, m.source, t, kind_rank=rank):
                self._pos(t, (vn, ve), False, c.vel_ground_std_mps ** 2, kind, m)
            if kind == Kind.SOG_COG and self.sources.offer("u", kind, m.source, t, kind_rank=2):
                # surge from SOG: only when no water-speed log is active (fall-back)
                self._chain(self.u, t, 0, vals[0], c.speed_std_mps ** 2 * 25.0, kind, m)
        elif kind == Kind.V_WATER_BODY:
            if abs(vals[0]) > c.max_speed_mps or abs(vals[1]) > c.max_speed_mps:
                return self._range(m)
            if self.sources.offer("u", kind, m.source, t, kind_rank=0):
                self._chain(self.u, t, 0, vals[0], c.speed_std_mps ** 2, kind, m)
            if self.sources.offer("v", kind, m.source, t):
                self._chain(self.v, t, 0, vals[1], c.speed_std_mps ** 2, kind, m)
        elif kind == Kind.WATER_SPEED:
            if abs(vals[0]) > c.max_speed_mps:
                return self._range(m)
            if self.sources.offer("u", kind, m.source, t, kind_rank=1):
                self._chain(self.u, t, 0, vals[0], c.speed_std_mps ** 2, kind, m)
        elif kind in (Kind.WIND_REL, Kind.CURRENT):
            if self.sources.offer(kind, kind, m.source, t):
                self.held[(kind, 0)] = (t, vals)
                self._count(self.accepted, kind)
        else:
            self._count(self.accepted, "unused:" + kind)

    def _range(self, m: Measurement) -> None:
        self._count(self.rejected, m.kind)
        self.health.bad("out_of_range:" + m.kind, m.t_s, m)

    def _hold(self, m: Measurement, key: tuple[str, int]) -> None:
        if key[0] == Kind.RUDDER_ORDER and key[1] in self._gear and key in self.held:
            self._gear_step(key[1], self.held[key][1][0], m.t_s)  # the old order up to now
        if self.sources.offer(key, m.kind, m.source, m.t_s):
            self.held[key] = (m.t_s, m.values)
            self._count(self.accepted, m.kind)
            if key[0] in (Kind.RUDDER, Kind.RUDDER_ORDER):
                self.rudder_seen = True

    def _chain(self, ch: _Chain, t, i, z, var, kind, m) -> None:
        r = ch.update(t, i, z, var, self.cfg.gate_reset_s, self.cfg.reinit_after_s,
                      self.sources.switched)
        if r == "rejected":
            self._count(self.rejected, kind)
            self.health.bad("gate_rejected:" + kind, t, m)
        else:
            self._count(self.accepted, kind)
            if r == "init" and ch.t_update != -math.inf:
                self.health.count("filter_init:" + kind)

    def _pos(self, t, z, pos, var, kind, m) -> None:
        r = self.pos.update(t, z, pos, var)
        if r == "rejected":
            self._count(self.rejected, kind)
            self.health.bad("gate_rejected:" + kind, t, m)
        else:
            self._count(self.accepted, kind)
            if r == "init":
                self.health.count("filter_init:" + kind)

    # -- state at a grid instant -------------------------------------------------------------
    def _fresh(self, t_last: float, t: float, name: str) -> bool:
        return t - t_last <= self.cfg.stale_s.get(name, 2.0)

    def _state(self, g: float) -> ShipState:
        c = self.cfg
        st = self.cfg.stale_s
        f: dict[str, object] = {}
        valid: set[str] = set()
        rstd2 = c.rate_valid_std_radps ** 2
        # heading / yaw rate
        hd = self.heading
        if hd.t is not None:
            x, var = hd.peek(g)
            f["psi_rad"] = wrap_2pi(x[0])
            f["r_radps"] = x[1]
            if g - hd.t_obs[0] <= st["heading"]:
                valid.add("psi_rad")
            if (g - hd.t_obs[1] <= st["yaw_rate"] or g - hd.t_obs[0] <= st["heading"]) and var[1] < rstd2:
                valid.add("r_radps")
        ro = self.roll
        if ro.t is not None:
            x, var = ro.peek(g)
            f["phi_rad"] = x[0]
            f["p_radps"] = x[1]
            if g - ro.t_obs[0] <= st["roll"]:
                valid.add("phi_rad")
            if (g - ro.t_obs[1] <= st["roll_rate"] or g - ro.t_obs[0] <= st["roll"]) and var[1] < rstd2:
                valid.add("p_radps")
        for ch, name in ((self.u, "u_mps"), (self.v, "v_mps")):
            if ch.t is not None:
                x, _ = ch.peek(g, variances=False)
                f[name] = x[0]
                if g - ch.t_obs[0] <= st[name[0]]:
                    valid.add(name)
        # position / ground velocity
        p = self.pos
        if p.t is not None:
            n, vn, e, ve = p.peek(g)
            f["vn_mps"], f["ve_mps"] = vn, ve
            sog = math.hypot(vn, ve)
            f["sog_mps"] = sog
            f["cog_rad"] = wrap_2pi(math.atan2(ve, vn))
            pos_fresh = g - p.t_pos <= st["position"] and p.kf.P[1, 1] < c.vel_valid_std_mps ** 2
            if g - p.t_vel <= st["sog_cog"] or pos_fresh:
                valid.update(("vn_mps", "ve_mps", "sog_mps"))
                if sog > c.cog_min_speed_mps:  # course is noise at rest
                    valid.add("cog_rad")
            if p.t_pos > -math.inf and self.frame is not None:
                f["north_m"], f["east_m"] = n, e
                f["lat_deg"], f["lon_deg"] = self.frame.to_latlon(n, e)
                if g - p.t_pos <= st["position"]:
                    valid.update(("north_m", "east_m", "lat_deg", "lon_deg"))
        # rudders and shafts: superposition (docs/design.md sec. 2, eq. 2.1-2.2)
        rud = sorted((k[1], v) for k, v in self.held.items() if k[0] == Kind.RUDDER)
        if rud:
            ds = tuple(v[1][0] for _, v in rud)
            f["rudders_rad"] = ds
            f["delta_rad"] = sum(ds)
            f["delta_sq_rad2"] = sum(d * d for d in ds)
            if all(g - v[0] <= st["rudder"] for _, v in rud):
                valid.update(("delta_rad", "delta_sq_rad2"))
        rud_idx = {i for i, _ in rud}
        orders = sorted((k[1], v) for k, v in self.held.items() if k[0] == Kind.RUDDER_ORDER
                        and (not rud_idx or k[1] in rud_idx))
        if orders:
            f["delta_order_rad"] = sum(v[1][0] for _, v in orders)
            if all(g - v[0] <= st["rudder_order"] for _, v in orders):
                valid.add("delta_order_rad")
        if "delta_rad" not in valid and "delta_order_rad" in valid and c.rudder_from_order:
            ds = tuple(self._gear_step(i, v[1][0], g) for i, v in orders)
            f["rudders_rad"] = ds
            f["delta_rad"] = sum(ds)
            f["delta_sq_rad2"] = sum(d * d for d in ds)
            valid.update(("delta_rad", "delta_sq_rad2"))
            self.rudder_source = "order"
        else:
            self._gear.clear()
            self.rudder_source = "sensor" if "delta_rad" in valid else "none"
        sh = sorted((k[1], v) for k, v in self.held.items() if k[0] == Kind.SHAFT_RPM)
        if sh:
            ns = tuple(v[1][0] for _, v in sh)
            f["shafts_rpm"] = ns
            f["n_rpm"] = sum(ns) / len(ns)
            f["n_abs_n_rpm2"] = sum(n * abs(n) for n in ns)
            if all(g - v[0] <= st["shaft_rpm"] for _, v in sh):
                valid.update(("n_rpm", "n_abs_n_rpm2"))
                if c.diff_thrust_steering and not self.rudder_seen:
                    dt = diff_thrust(sh)
                    if math.isfinite(dt):
                        # the surge's steering-drag input (eq. 2.6 g1 delta^2) is the steering
                        # input squared: hard differential puts a shaft astern, where a
                        # propeller gives less thrust for its n|n| (a constant 0 would leave
                        # the surge regressor a dead column)
                        f["diff_thrust"], f["delta_sq_rad2"] = dt, dt * dt
                        valid.update(("diff_thrust", "delta_sq_rad2"))
        sho = sorted((k[1], v) for k, v in self.held.items() if k[0] == Kind.SHAFT_ORDER)
        if sho and all(g - v[0] <= st["shaft_order"] for _, v in sho):
            f["n_order_rpm"] = sum(v[1][0] for _, v in sho) / len(sho)
            valid.add("n_order_rpm")
            if "diff_thrust" in valid:
                dto = diff_thrust(sho)
                if math.isfinite(dto):
                    f["diff_thrust_order"] = dto
                    valid.add("diff_thrust_order")
        w = self.held.get((Kind.WIND_REL, 0))
        if w is not None:
            f["wind_rel_speed_mps"], f["wind_rel_angle_rad"] = w[1]
            if g - w[0] <= st["wind_rel"]:
                valid.update(("wind_rel_speed_mps", "wind_rel_angle_rad"))
        cu = self.held.get((Kind.CURRENT, 0))
        if cu is not None:
            f["current_n_mps"], f["current_e_mps"] = cu[1]
            if g - cu[0] <= st["current"]:
                valid.update(("current_n_mps", "current_e_mps"))
        # missing-input accounting: a state seen valid before and not valid now
        self._ever_valid |= valid
        for name in self._ever_valid - valid:
            self.missing[name] = self.missing.get(name, 0) + 1
        return ShipState(t_s=g, valid=frozenset(valid), **f)

    def _gear_step(self, i: int, order: float, g: float) -> float:
        """Rudder ``i`` at grid instant ``g`` from its order: the steering gear as the
        containership's (docs/containership.md 1.2), a first-order servo of time constant
        ``rudder_gear_tc_s`` inside the rate limit ``rudder_gear_rate_radps``, integrated
        exactly over the step (stable for any step)."""
        c = self.cfg
        prev = self._gear.get(i)
        if prev is not None and g == prev[0]:
            return prev[1]
        if prev is None or not 0.0 < g - prev[0] <= c.reinit_after_s:
            d = order
        else:
            dt = g - prev[0]
            step = (order - prev[1]) * (1.0 - math.exp(-dt / c.rudder_gear_tc_s))
            lim = c.rudder_gear_rate_radps * dt
            d = prev[1] + max(-lim, min(lim, step))
        self._gear[i] = (g, d)
        return d

    @property
    def roll_noise_rad(self) -> float:
        """The roll sensor's noise as learned from its readings (>= ``roll_std_rad``, the
        floor; ``status()["roll_noise_deg"]``)."""
        return self.cfg.roll_std_rad * math.sqrt(self.roll.r_scale[0])

    # -- status ------------------------------------------------------------------------------
    def status(self) -> dict:
        return {
            "t_last_state_s": self._t_done if self._t_done > -math.inf else None,
            "states_out": self.states_out,
            "buffered": len(self._buf),
            "accepted": dict(sorted(self.accepted.items())),
            "rejected": dict(sorted(self.rejected.items())),
            "missing": dict(sorted(self.missing.items())),
            "events": self.health.snapshot(),
            "sources": self.sources.status(),
            "rate": self.rate_note or ("learning the sensors' rates" if self.sensor_rates is not None
                                       else f"estimator {1.0 / self.h_s:.3g} Hz"),
            "rudder": self.rudder_source,   # "sensor", "order" (steering-gear model) or "none"
            "roll_noise_deg": round(math.degrees(self.roll_noise_rad), 4),   # as learned
            "steering": ("rudder" if self.rudder_seen else
                         "differential thrust" if "diff_thrust" in self._ever_valid else "none"),
        }


def diff_thrust(shafts: list[tuple[int, tuple[float, tuple[float, ...]]]]) -> float:
    """Differential thrust (ShipState.diff_thrust) of held shaft speeds ``(number, (t, (rpm,)))``
    numbered as NMEA RPM (odd = stbd, even >= 2 = port, 0 = centre line):
    ``(sum_port n|n| - sum_stbd n|n|) / sum n^2`` in [-1, 1], + = port faster = turning moment
    to stbd (thrust ~ n|n|; docs/design.md sec. 2). The normalisation by the shafts' own
    n^2 makes it independent of the rpm unit (shaft rpm over NMEA, a servo map's rpm over
    MAVLink) and, at a steady speed where thrust balances a drag ~ U^2, a prime-I moment like
    a rudder angle; 0 with every shaft stopped; nan without both a port and a stbd shaft."""
    port = [v[1][0] for i, v in shafts if i >= 2 and i % 2 == 0]
    stbd = [v[1][0] for i, v in shafts if i % 2 == 1]
    if not (port and stbd):
        return NAN
    total = sum(v[1][0] * v[1][0] for _, v in shafts)
    if not (math.isfinite(total) and total < 1e300):
        return NAN
    if total == 0.0:
        return 0.0
    return (sum(n * abs(n) for n in port) - sum(n * abs(n) for n in stbd)) / total


__all__ = ["PreFilter", "PreFilterConfig", "diff_thrust"]
