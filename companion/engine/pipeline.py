"""The companion's processing chain as one sans-I/O object (docs/design.md sec. 1).

measurements (NMEA lines, MAVLink messages, with receive times)
  -> pre-filter (ShipState on the estimator grid)
  -> identification (ELS sway-roll-yaw + surge) and current estimation
  -> prediction at the publication rate.

Live (``companion run``), replay and the demo all drive this same object, with the same
receive times, so the same input gives the same predictions bit for bit.
"""

from __future__ import annotations

import dataclasses
import math

from companion.core.events import Event, ParamsEvent, PredictionEvent, StateEvent, StatusEvent, TrialEvent
from companion.core.mav import COMPANION_COMPID
from companion.core.scale import ShipScale
from companion.core.state import ShipState
from companion.engine.clock import ClockGuard
from companion.filter.current import CurrentEstimator
from companion.filter.observer import CurrentObserver
from companion.filter.prefilter import PreFilter
from companion.formats.nmea_log import parse_logged_line
from companion.formats.predictions import Prediction
from companion.ident.identify import Identifier
from companion.inputs.mavlink import MavlinkDecoder
from companion.inputs.nmea import NmeaParser
from companion.predict.predictor import Predictor
from companion.predict.trust import TrustStage, is_trial_request


class Pipeline:
    """Feed inputs with ``feed_nmea`` / ``feed_mavlink``; call ``advance(t_now)`` to run the
    estimator grid up to ``t_now`` and collect the events produced."""

    def __init__(self, cfg, ident_state: dict | None = None) -> None:
        self.cfg = cfg
        ship = cfg.ship
        scale = ShipScale(ship.length_m, ship.u0_mps)  # settings in the ship's units (docs/design.md 3b)
        self.nmea = NmeaParser(cfg.nmea_in)
        self.mavlink = MavlinkDecoder(cfg.mavlink_in)
        self.prefilter = PreFilter(cfg.prefilter, scale)
        self._ident_state = ident_state
        self._rate_known = False     # the pre-filter's step is final (learned or set)
        self._log_sway_seen = False  # a log's transverse speed came before the step was final
        self._make_ident(self.prefilter.h_s)
        # Sway through the water: from a transverse water-speed log (VBW) while one is valid,
        # else from the observer (thesis ch. VI), detected per state; doppler_log = false
        # ignores a log's transverse speed altogether.
        self.use_log_sway = ship.doppler_log is not False
        self.sway_source = "none"      # "log" | "observer" | "none", in the status
        # hysteresis on the sway source (a log's dropouts must not flap it): the log is left
        # after it has been stale for 0.4 L/U0 more (the states in between have no sway), and
        # taken back once it has been valid for 1 L/U0 (scale-free: the ship's own time)
        T = ship.length_m / ship.u0_mps
        self._sway_down_s, self._sway_up_s = 0.4 * T, 1.0 * T
        self._log_change_s = math.nan  # when the log last became valid / stale
        self._log_ok = False
        self.current = CurrentEstimator(cfg.current, observer=CurrentObserver(cfg.observer, scale),
                                        scale=scale)
        # the predictor's envelope, horizon and time constants are in the ship's units too
        pcfg = dataclasses.replace(cfg.predict, length_m=ship.length_m, u0_mps=ship.u0_mps).resolved()
        self.predictor = Predictor(pcfg)
        self._model_said = ""        # the last model reason told as a status event
        self._structure_said = ""    # the last model structure told
        self._surge_said = ""        # the last surge form told
        self.trust = TrustStage(cfg.corridor, pcfg, ship.length_m)   # corridor, advice, trials
        self.model = None
        self.last_state: ShipState | None = None
        self.last_prediction: Prediction | None = None
        rate = cfg.outputs.resolved(scale).predict_rate_hz   # 25 per L/U0 unless set (1 Hz: containership)
        self._pred_period = 1.0 / rate if rate > 0 else math.inf
        self._params_period = cfg.outputs.params_every_s
        self._next_pred = -math.inf
        self._next_params = -math.inf
        self.n_states = 0
        self.n_predictions = 0
        self.source_clock = cfg.links.clock == "source"
        self._mav_offset: float | None = None
        self._mav_t: float | None = None
        self.unclocked = 0
        links = cfg.links
        self.clock = ClockGuard(tolerance_s=links.clock_tolerance_s, max_jump_s=cfg.prefilter.clock_jump_s,
                                max_offset_s=links.clock_max_offset_s)
        self._pending: list[Event] = []          # clock warnings, told with the next events
        self._warned_t: dict[str, float] = {}    # per clock: when its last warning was told
        self._can_predict: bool | None = None  # unknown until the first state
        self.n_unsound = 0                      # predictions with non-finite / impossible numbers
        self.model_poisoned = False             # the identified model made one: never save it

    def _ident_sway_cfg(self):
        """The identification settings for the sway source (``IdentConfig.for_sway``): a logged
        sway's (the slipstream terms ``terms_logged_sway``) while the sway is a log's
        (``ship.doppler_log`` true, or unset and a transverse log speed seen before the
        estimator step was final, the pre-filter's first ``rate_learn_s``), else the
        observer's (docs/design.md sec. 5)."""
        dl, idc = self.cfg.ship.doppler_log, self.cfg.identify
        if dl is None and not self._rate_known:
            # not known yet: a model file's own (it was saved with the sway source it had)
            st = self._ident_state if isinstance(self._ident_state, dict) else {}
            saved = st.get("cfg") if isinstance(st.get("cfg"), dict) else {}
            for logged in (True, False):
                c = idc.for_sway(logged)
                if (saved.get("nc"), saved.get("reset_cond"), list(saved.get("lateral_terms") or ())) \
                        == (c.nc, c.reset_cond, list(c.lateral_terms)):
                    return c
        return idc.for_sway(bool(dl or (dl is None and self._log_sway_seen)))

    def _make_ident(self, h_s: float) -> None:
        """The identifier (warm-started from the model file, if any) at the estimator step
        ``h_s``: 125 steps per L/U0 unless set, slowed to the sensors' rates once the
        pre-filter has learned them (``PreFilter._learn_rate``, docs/design.md sec. 3b; the
        few seconds identified before restart then). A model file saved at another step is
        refused (its discrete model and forgetting are per step); what the warm start says is
        told once the step is final."""
        cfg, ship = self.cfg, self.cfg.ship
        ident_cfg = dataclasses.replace(self._ident_sway_cfg(), length_m=ship.length_m, u0_mps=ship.u0_mps,
                                        h_s=h_s, roll_noise_rad=cfg.prefilter.roll_std_rad)
        d = self._ident_state
        self.ident = (Identifier.from_dict(d, ident_cfg, vessel=ship.name) if d
                      else Identifier(ident_cfg, vessel=ship.name))
        refused = self.ident.warm_start.startswith("refused")
        self.warm_started = bool(d) and not refused
        # told with the first state (a model file for another ship or structure is not used)
        self._notes: list[tuple[str, bool]] = [(f"MODEL: warm start {self.ident.warm_start}", True)] \
            if refused else []

    # ------------------------------------------------------------------ inputs
    def feed_nmea(self, line: str | bytes, t_rx_s: float, source: str = "nmea0",
                  t_is_source: bool = False) -> list[Event]:
        """One NMEA line received at ``t_rx_s``; runs the grid up to that time.

        With ``links.clock = "source"`` a line's TAG-block ``c:`` time is used instead of the
        receive time (a multiplexer or the simulator stamps its lines; replay at any speed);
        lines without one are dropped and counted (``unclocked``), unless ``t_is_source`` says
        the given time already is the sender's (a replayed log's TAG time, split off by the
        log reader). Every time passes the clock guard (companion.engine.clock) first."""
        key, t, rx = "rx", t_rx_s, None
        if self.source_clock:
            text = line.decode("ascii", "replace") if isinstance(line, (bytes, bytearray)) else line
            logged = parse_logged_line(text)
            if logged.unix_s is None and t_is_source:
                key = source
            elif logged.unix_s is None:
                self.unclocked += 1  # no sender time: mixing time bases would corrupt the rates
                return []
            else:
                key, t, line = source, logged.unix_s, logged.sentence
                rx = None if t_is_source else t_rx_s
        t = self._clocked(key, t, rx)
        if t is None:
            return self._take_pending()
        for m in self.nmea.parse(line, t, source):
            self.prefilter.add(m)
        return self._run_grid(t)

    def feed_mavlink(self, msg, t_rx_s: float) -> list[Event]:
        """One MAVLink message received at ``t_rx_s``; runs the grid up to that time.

        With the source clock, the sender's ``time_boot_ms`` mapped to UNIX time by its
        SYSTEM_TIME is used; messages without a boot time take the last such time, and
        messages before the first SYSTEM_TIME are dropped (counted)."""
        if is_trial_request(msg):   # a what-if from a ground station: answered, never forwarded
            ans = self.trust.answer(msg, COMPANION_COMPID, self.last_state, self.model, self.ident,
                                    self.current.estimate, self.predictor)
            t_ans = self.last_state.t_s if self.last_state is not None else t_rx_s
            return [TrialEvent(t_ans, ans)] if ans is not None else []
        key, t, rx = "rx", t_rx_s, None
        if self.source_clock:
            key, t, rx = "mav", self._mav_source_time(msg), t_rx_s
            if t is None:
                self.unclocked += 1
                return []
        t = self._clocked(key, t, rx)
        if t is None:
            return self._take_pending()
        for m in self.mavlink.decode(msg, t):
            self.prefilter.add(m)
        return self._run_grid(t)

    def _mav_source_time(self, msg) -> float | None:
        if msg.get_srcComponent() == COMPANION_COMPID:
            return self._mav_t
        if msg.get_type() == "SYSTEM_TIME" and msg.time_unix_usec > 0:
            self._mav_offset = msg.time_unix_usec * 1e-6 - msg.time_boot_ms * 1e-3
        if self._mav_offset is None:
            return None
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None:
            self._mav_t = self._mav_offset + boot_ms * 1e-3
        return self._mav_t

    # ------------------------------------------------------------------ time
    def _clocked(self, key: str, t_s: float, rx_s: float | None) -> float | None:
        """Pipeline time of a reading of clock ``key`` (None: dropped); a confirmed jump
        restarts the pre-filter's filters on the new data, the identified model is kept."""
        v = self.clock.reading(key, t_s, rx_s)
        if v.restarted:
            self.prefilter.restart_filters()
        if v.warning:
            t_ref = self.clock.t_max if self.clock.t_max is not None else 0.0
            last = self._warned_t.get(key)
            if v.restarted or last is None or not 0.0 <= t_ref - last < 60.0:  # once a minute
                self._warned_t[key] = t_ref
                self._pending.append(StatusEvent(t_ref, v.warning, True))
        return v.t_s

    def _take_pending(self) -> list[Event]:
        out, self._pending = self._pending, []
        return out

    # ------------------------------------------------------------------ processing
    def advance(self, t_now_s: float) -> list[Event]:
        """Run the estimator grid up to ``t_now_s`` (the receive clock: a live tick or a
        replayed one)."""
        t = self._clocked("rx", t_now_s, None)
        return self._take_pending() if t is None else self._run_grid(t)

    def _run_grid(self, t_now_s: float) -> list[Event]:
        events = self._take_pending()
        for s in self.prefilter.poll(t_now_s):
            events.extend(self.process_state(s))
        return events

    def process_state(self, s: ShipState) -> list[Event]:
        """One estimator-grid state through identification, current and prediction."""
        ev: list[Event] = [StateEvent(s.t_s, s)]
        if not self._rate_known:
            self._log_sway_seen = self._log_sway_seen or s.ok("v_mps")
        if not self._rate_known and self.prefilter.sensor_rates is None:
            # the pre-filter has chosen its step from the sensors' rates (once, after its first
            # rate_learn_s of data): the identifier restarts on it if it changed, or if a
            # transverse log came (its settings, ``_ident_sway_cfg``)
            self._rate_known = True
            sw, ic = self._ident_sway_cfg(), self.ident.cfg
            if self.prefilter.h_s != ic.h_s or (sw.nc, sw.reset_cond, sw.lateral_terms) \
                    != (ic.nc, ic.reset_cond, ic.lateral_terms):
                self._make_ident(self.prefilter.h_s)
            if self.prefilter.rate_note:
                ev.append(StatusEvent(s.t_s, f"PRED: {self.prefilter.rate_note}", False))
        while self._notes and self._rate_known:
            text, warning = self._notes.pop(0)
            ev.append(StatusEvent(s.t_s, text, warning))
        self.n_states += 1
        self.last_state = s
        if not self.use_log_sway and "v_mps" in s.valid:
            s = dataclasses.replace(s, valid=s.valid - {"v_mps"})  # ship.doppler_log = false
        s, sway = self._sway_source(s)
        est = self.current.update(s, self.model) if sway != "log-hold" else self.current.hold(s)
        s_id = s
        if sway == "log-hold":
            sway = "log"               # a short dropout: no sway for these states, source kept
        elif sway == "observer" and math.isfinite(est.sway_mps):
            # No transverse log: the observer's sway stands in for it (thesis ch. VI).
            s_id = dataclasses.replace(s, v_mps=est.sway_mps, valid=s.valid | {"v_mps"})
        elif sway == "observer":
            sway = "none"
        if sway != self.sway_source and sway != "none":
            text = ("PRED: sway from the Doppler log" if sway == "log"
                    else "PRED: no transverse log, sway from the observer")
            ev.append(StatusEvent(s.t_s, text, False))
        self.sway_source = sway
        self.ident.update(s_id)
        self.predictor.observe(s)
        self.trust.observe(s)
        if s.t_s >= self._next_params:
            self._next_params = s.t_s + self._params_period
            ev.append(ParamsEvent(s.t_s, self.ident.params_row()))
        # Checked on every state (not only at publication) so a loss is told within the
        # sensors' staleness time.
        can = s.ok("psi_rad") and s.ok("lat_deg", "lon_deg")
        if can != self._can_predict:
            first, self._can_predict = self._can_predict is None, can
            missing = [n for n, ok in (("heading", s.ok("psi_rad")),
                                       ("position", s.ok("lat_deg", "lon_deg"))) if not ok]
            if not can:
                what = "waiting for" if first else "lost:"
                ev.append(StatusEvent(s.t_s, f"PRED: {what} {' and '.join(missing)}", not first))
            elif not first:
                ev.append(StatusEvent(s.t_s, "PRED: heading and position back", False))
                self._next_pred = s.t_s  # publish at once
        if self._next_pred - s.t_s > self._pred_period:
            self._next_pred = s.t_s  # the grid restarted earlier (pre-filter clock restart)
        if self._next_params - s.t_s > self._params_period:
            self._next_params = s.t_s
        if s.t_s >= self._next_pred:
            # Snapshot at the publication rate: the predictor and the observer use the
            # model of the last publication (cheap, and identical in live and replay).
            self._next_pred = s.t_s + self._pred_period
            self.model = self.ident.snapshot()
            if can:
                shown = self._model_said == "usable"
                p = self._checked(self.predictor.predict(s, self.model, est, first_show=not shown), ev)
                if self.predictor.fault and self.model.usable:
                    # the fall-back was published; the model is not usable, nor saved
                    self.ident.reject(self.predictor.fault, shown=shown)
                    self.model = self.ident.snapshot()
                n_withheld = self.trust.n_roll_withheld
                # the roll sensor's learned noise, for the max-roll check (Envelope.roll_credible)
                self.predictor.envelope.roll_noise_rad = self.prefilter.roll_noise_rad
                p = self.trust.publish(p, s, self.model, self.ident, est, self.predictor)
                if self.trust.n_roll_withheld == 1 and n_withheld == 0:
                    ev.append(StatusEvent(s.t_s, "PRED: max roll withheld: the model rolls beyond what "
                                                 "the ship has shown (counted: roll_withheld)", False))
                self.last_prediction = p
                self.n_predictions += 1
                ev.append(PredictionEvent(s.t_s, p))
            if self.model.kind != self._structure_said:
                # the structure the sensors support (companion.ident.identify): told when it changes
                first = not self._structure_said
                self._structure_said = self.model.kind
                if not first or self.ident.structure_reason != "configured":
                    ev.append(StatusEvent(s.t_s, f"MODEL: {self.model.kind} ({self.ident.structure_reason})", False))
            if self.model.surge_kind != self._surge_said:
                # the surge form the shaft-speed data support: told when it changes
                first = not self._surge_said
                self._surge_said = self.model.surge_kind
                if not first or self.ident.surge_reason != "configured":
                    ev.append(StatusEvent(s.t_s, f"MODEL: surge {self.model.surge_kind} ({self.ident.surge_reason})",
                                          False))
            said = "usable" if self.model.usable else "not usable"
            if said != self._model_said and (self.model.usable or self._model_said):
                # told when usability changes (at most once per dwell, companion.ident.skill)
                self._model_said = said
                ev.append(StatusEvent(s.t_s, f"MODEL: {self.ident.reason}", not self.model.usable))
        return ev

    def _sway_source(self, s: ShipState) -> tuple[ShipState, str]:
        """Which sway this state uses, with hysteresis: ("log", the state), ("log-hold", a
        short dropout of a log in use) or ("observer", the state without the log's sway while
        the log is not taken back yet)."""
        ok = s.ok("v_mps")
        if ok != self._log_ok or not math.isfinite(self._log_change_s):
            self._log_ok, self._log_change_s = ok, s.t_s
        since = s.t_s - self._log_change_s
        if ok and (self.sway_source != "observer" or since >= self._sway_up_s):
            return s, "log"
        if not ok and self.sway_source == "log" and since < self._sway_down_s:
            return s, "log-hold"
        if ok:   # the log is back but not yet for long enough: stay with the observer
            s = dataclasses.replace(s, valid=s.valid - {"v_mps"})
        return s, "observer"

    def _checked(self, p: Prediction, ev: list[Event]) -> Prediction:
        """A prediction with a non-finite number, or a roll no upright ship reaches, is
        published as not valid; when it came from the identified model, that model is never
        saved (``model_poisoned``, companion.app.model_store). Told once."""
        if _sound(p):
            return p
        self.n_unsound += 1
        if p.model not in ("ctrv", "dr", "none"):
            self.model_poisoned = True
        if self.n_unsound == 1:
            ev.append(StatusEvent(p.t, "PRED: prediction not finite: invalid", True))
        return dataclasses.replace(p, valid=False)

    def status(self) -> dict:
        return {"prefilter": self.prefilter.status(), "nmea": dict(self.nmea.counts),
                "states": self.n_states, "predictions": self.n_predictions,
                "clock": self.clock.status(), "unclocked": self.unclocked,
                "unsound_predictions": self.n_unsound,
                "roll_withheld": self.trust.n_roll_withheld, "model_poisoned": self.model_poisoned,
                "model": getattr(self.model, "status", "none"), "sway": self.sway_source,
                "current": self.current.estimate}


MAX_ROLL_DEG = 90.0   # beyond this a ship has capsized: a number that large is a diverged model


def _sound(p: Prediction) -> bool:
    nums = [p.lat, p.lon, p.heading_deg, p.max_roll_port_deg, p.max_roll_stbd_deg]
    if not all(math.isfinite(x) for x in nums) or max(p.max_roll_port_deg, p.max_roll_stbd_deg) > MAX_ROLL_DEG:
        return False
    return all(math.isfinite(x) for pt in p.path for x in pt)
