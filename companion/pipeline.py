"""The companion's processing chain as one sans-I/O object (DESIGN.md sec. 1).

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
from dataclasses import dataclass
from typing import Any

from companion.current import CurrentEstimator
from companion.identify import Identifier
from companion.mavlink_in import MavlinkDecoder
from companion.nmea_in import NmeaParser
from companion.observer import CurrentObserver
from companion.predict import Predictor
from companion.predictions_io import Prediction
from companion.prefilter import PreFilter
from companion.state import ShipState


@dataclass(frozen=True, slots=True)
class Event:
    """Something the chain produced: kind 'state' (ShipState), 'params' (dict of floats),
    'prediction' (Prediction)."""

    kind: str
    t_s: float
    payload: Any


class Pipeline:
    """Feed inputs with ``feed_nmea`` / ``feed_mavlink``; call ``advance(t_now)`` to run the
    estimator grid up to ``t_now`` and collect the events produced."""

    def __init__(self, cfg, ident_state: dict | None = None) -> None:
        self.cfg = cfg
        ship = cfg.ship
        ident_cfg = dataclasses.replace(cfg.identify, length_m=ship.length_m, u0_mps=ship.u0_mps,
                                        h_s=1.0 / cfg.prefilter.rate_hz)
        self.nmea = NmeaParser(cfg.nmea_in)
        self.mavlink = MavlinkDecoder(cfg.mavlink_in)
        self.prefilter = PreFilter(cfg.prefilter)
        self.ident = (Identifier.from_dict(ident_state, ident_cfg) if ident_state
                      else Identifier(ident_cfg))
        self.warm_started = bool(ident_state)
        observer = None if ship.doppler_log else CurrentObserver()
        self.current = CurrentEstimator(cfg.current, observer=observer)
        self.predictor = Predictor(cfg.predict)
        self.model = None
        self.last_state: ShipState | None = None
        self.last_prediction: Prediction | None = None
        self._pred_period = 1.0 / cfg.outputs.predict_rate_hz if cfg.outputs.predict_rate_hz > 0 else math.inf
        self._params_period = cfg.outputs.params_every_s
        self._next_pred = -math.inf
        self._next_params = -math.inf
        self.n_states = 0
        self.n_predictions = 0

    # ------------------------------------------------------------------ inputs
    def feed_nmea(self, line: str | bytes, t_rx_s: float, source: str = "nmea0") -> None:
        for m in self.nmea.parse(line, t_rx_s, source):
            self.prefilter.add(m)

    def feed_mavlink(self, msg, t_rx_s: float) -> None:
        for m in self.mavlink.decode(msg, t_rx_s):
            self.prefilter.add(m)

    # ------------------------------------------------------------------ processing
    def advance(self, t_now_s: float) -> list[Event]:
        events: list[Event] = []
        for s in self.prefilter.poll(t_now_s):
            events.extend(self.process_state(s))
        return events

    def process_state(self, s: ShipState) -> list[Event]:
        """One estimator-grid state through identification, current and prediction."""
        ev = [Event("state", s.t_s, s)]
        self.n_states += 1
        self.last_state = s
        self.ident.update(s)
        self.predictor.observe(s)
        est = self.current.update(s, self.model)
        if s.t_s >= self._next_params:
            self._next_params = s.t_s + self._params_period
            ev.append(Event("params", s.t_s, self.ident.params_row()))
        if s.t_s >= self._next_pred:
            # Snapshot at the publication rate: the predictor and the observer use the
            # model of the last publication (cheap, and identical in live and replay).
            self._next_pred = s.t_s + self._pred_period
            self.model = self.ident.snapshot()
            if s.ok("psi_rad") and s.ok("lat_deg", "lon_deg"):
                p = self.predictor.predict(s, self.model, est)
                self.last_prediction = p
                self.n_predictions += 1
                ev.append(Event("prediction", s.t_s, p))
        return ev

    def status(self) -> dict:
        return {"prefilter": self.prefilter.status(), "nmea": self.nmea.counts(),
                "states": self.n_states, "predictions": self.n_predictions,
                "model": getattr(self.model, "status", "none"),
                "current": self.current.estimate}
