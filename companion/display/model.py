"""What the live display shows, built from the pipeline's events (sans-I/O; docs/display.md).

``DisplayModel.handle(event)`` (one typed event, companion.core.events) keeps the latest
own-ship state, prediction, model state, input health and STATUSTEXT, plus bounded histories
(track, identified parameters, recent prediction error); ``frame(full)`` renders them as one
JSON-ready dict. A *full* frame holds every history; a *delta* frame only the history items
added since the previous frame, so a page that missed nothing stays in step by appending, and
one that joins late or lags gets a full frame. Every history is a ring
(``collections.deque(maxlen=...)``), decimated in input time, so memory is flat however long
the run (thesis ch. IV.D: own ship, track and predicted path on the chart; figs. 5.8-5.13: the
parameters settling).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from companion.core.events import Event, ParamsEvent, PredictionEvent, StateEvent, StatusEvent, TrialEvent
from companion.core.geo import LocalFrame
from companion.predict.predictor import Predictor

# Sensors as the page lists them: (label, the ShipState fields that say it is alive).
SENSORS = (("heading", ("psi_rad",)), ("rate of turn", ("r_radps",)), ("roll", ("phi_rad",)),
           ("rudder", ("delta_rad",)), ("shaft rpm", ("n_rpm",)), ("GPS position", ("lat_deg", "lon_deg")),
           ("GPS velocity", ("vn_mps", "ve_mps")), ("speed log", ("u_mps",)))
ERROR_OFFSETS_S = (30.0, 60.0, 120.0)
PARAM_SERIES = ("eig1_re", "eig2_re", "eig3_re", "eig4_re", "K_nomoto_1ps", "T_nomoto_s")
STATUS_KEEP = 30
TRIALS_MAX = 8
PATH_POINTS_MAX = 400          # a longer published path is cut (a bad record must not flood pages)
_MS_PER_KN = 0.514444


def _r(x, dec: int):
    """Rounded finite float, else None (JSON null): frames stay small and valid JSON."""
    if x is None:
        return None
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(x):
        return None
    v = round(x, dec)
    return 0.0 if v == 0.0 else v


@dataclass(slots=True)
class _Pending:
    """A published prediction point waiting for the ship to get there (error plot)."""

    t_target_s: float
    lat_deg: float
    lon_deg: float


class _Ring:
    """A bounded history whose items carry a sequence number (delta frames)."""

    def __init__(self, maxlen: int) -> None:
        self.items: deque = deque(maxlen=maxlen)
        self.seq = 0          # sequence number of the newest item

    def add(self, item) -> None:
        self.seq += 1
        self.items.append((self.seq, item))

    def since(self, seq: int) -> list:
        if seq >= self.seq:
            return []
        out = []
        for s, it in reversed(self.items):
            if s <= seq:
                break
            out.append(it)
        out.reverse()
        return out

    def all(self) -> list:
        return [it for _, it in self.items]


def _ll(lat, lon) -> list:
    return [_r(lat, 7), _r(lon, 7)]


def _path_rows(path) -> list:
    """(t, lat, lon, heading, roll) points -> rounded lists (capped length)."""
    return [[_r(pt[0], 2), _r(pt[1], 7), _r(pt[2], 7), _r(pt[3], 2), _r(pt[4], 2) if len(pt) > 4 else None]
            for pt in list(path)[:PATH_POINTS_MAX]]


def _corridor(p) -> list | None:
    """Per path point [cross_m, along_m] half-widths of the uncertainty corridor, where the
    prediction carries one (``cross_hw_m`` / ``along_hw_m``, docs/outputs.md); else None."""
    cross = list(getattr(p, "cross_hw_m", None) or [])[:PATH_POINTS_MAX]
    if not cross:
        return None
    along = list(getattr(p, "along_hw_m", None) or [])
    along += [math.nan] * (len(cross) - len(along))
    out = [[_r(c, 2), _r(a, 2)] for c, a in zip(cross, along)]
    return out if any(c is not None for c, _ in out) else None


class DisplayModel:
    """Consumes pipeline events (companion.core.events) one at a time and renders frames."""

    def __init__(self, display_cfg, ship_cfg, predict_cfg=None) -> None:
        self.cfg = display_cfg
        self.ship = ship_cfg
        self.ctrv = Predictor(predict_cfg) if predict_cfg is not None else Predictor()
        self.track = _Ring(int(display_cfg.track_keep_s / display_cfg.track_every_s) + 1)
        self._plot_every_s = max(1.0, display_cfg.plot_keep_s / 900.0)
        n_plot = int(display_cfg.plot_keep_s / self._plot_every_s) + 1
        self.params = _Ring(n_plot)
        self.errors = _Ring(n_plot * len(ERROR_OFFSETS_S))
        self.status = _Ring(STATUS_KEEP)
        self._pending = {off: deque(maxlen=4 * int(off + 10)) for off in ERROR_OFFSETS_S}
        self._next_track_t = -math.inf
        self._next_param_t = -math.inf
        self.state = None             # latest ShipState
        self.prediction = None        # latest Prediction
        self.ctrv_path = None         # constant-turn-rate arc at the latest prediction
        self.trials: list = []        # trial-manoeuvre paths, when published
        self.params_row: dict = {}
        self.lost_since: dict[str, float] = {}
        self.model_info: dict = {"status": "waiting", "structure": "", "converged": False, "usable": False}
        self.t_s = math.nan
        self._sent = {"track": 0, "params": 0, "errors": 0, "status": 0}
        self.frames = 0

    # ------------------------------------------------------------------ events
    def handle(self, e: Event) -> None:
        """One pipeline event; kinds the page does not show are ignored."""
        self.t_s = e.t_s
        if isinstance(e, StateEvent):
            self._on_state(e.state)
        elif isinstance(e, PredictionEvent):
            self._on_prediction(e.prediction)
        elif isinstance(e, ParamsEvent):
            self._on_params(e.t_s, e.params)
        elif isinstance(e, StatusEvent):
            self.status.add([_r(e.t_s, 2), str(e.text)[:120], bool(e.warning)])
        elif isinstance(e, TrialEvent):   # the answer to a what-if request: one path per order set
            for p in list(getattr(e.answer, "predictions", ()) or ())[:TRIALS_MAX]:
                self._on_trial(p, getattr(p, "trial", "") or "trial")

    def _on_state(self, s) -> None:
        self.state = s
        for name, fields in SENSORS:
            if s.ok(*fields):
                self.lost_since.pop(name, None)
            else:
                self.lost_since.setdefault(name, s.t_s)
        if not s.ok("lat_deg", "lon_deg"):
            return
        if s.t_s >= self._next_track_t:
            self._next_track_t = s.t_s + self.cfg.track_every_s
            self.track.add([_r(s.t_s, 2), _r(s.lat_deg, 7), _r(s.lon_deg, 7)])
        for off, dq in self._pending.items():
            while dq and dq[0].t_target_s <= s.t_s:
                p = dq.popleft()
                if s.t_s - p.t_target_s <= 1.0:   # else the position was lost meanwhile
                    n, e = LocalFrame(p.lat_deg, p.lon_deg).to_ned(s.lat_deg, s.lon_deg)
                    self.errors.add([_r(s.t_s, 2), off, _r(math.hypot(n, e), 2)])

    def _on_prediction(self, p) -> None:
        label = getattr(p, "trial", "")
        if label:   # a trial manoeuvre ("what if"): drawn beside the prediction
            self._on_trial(p, label)
            return
        self.prediction = p
        self.ctrv_path = None
        s = self.state
        if s is not None and abs(s.t_s - p.t) < 1e-6:
            try:
                self.ctrv_path = self.ctrv.predict(s, None, None, predictor="ctrv").path
            except (ValueError, ArithmeticError):
                self.ctrv_path = None
        # trials older than one horizon describe a state long gone
        horizon = p.horizon_s if math.isfinite(p.horizon_s) else 120.0
        self.trials = [t for t in self.trials if t["t"] is None or p.t - t["t"] <= horizon]
        if p.valid:
            for off, dq in self._pending.items():
                pt = p.point_at(off)
                if pt is not None and abs(pt[0] - off) < 1.0 and math.isfinite(pt[1]):
                    dq.append(_Pending(p.t + pt[0], pt[1], pt[2]))

    def _on_trial(self, p, label: str) -> None:
        """Latest trial path per label, at most TRIALS_MAX."""
        row = self._trial_row(p, label)
        self.trials = [t for t in self.trials if t["label"] != row["label"]][-(TRIALS_MAX - 1):] + [row]

    @staticmethod
    def _trial_row(p, label: str) -> dict:
        return {"label": str(label)[:40], "t": _r(p.t, 2), "valid": bool(p.valid),
                "path": _path_rows(p.path), "corridor": _corridor(p),
                "max_roll_port_deg": _r(p.max_roll_port_deg, 3), "max_roll_stbd_deg": _r(p.max_roll_stbd_deg, 3)}

    def _on_params(self, t_s: float, row: dict) -> None:
        self.params_row = row
        if t_s >= self._next_param_t:
            self._next_param_t = t_s + self._plot_every_s
            self.params.add([_r(t_s, 2)] + [_r(row.get(k), 6) for k in PARAM_SERIES])

    def bind_model(self, model) -> None:
        """The identifier's latest snapshot (structure and state words), when the app has it."""
        if model is None:
            return
        states = getattr(model, "states", ())
        terms = getattr(model, "terms", ())
        self.model_info = {
            "status": str(getattr(model, "status", "")).split(";")[0],
            "structure": f"{getattr(model, 'kind', '?')} ({len(states)} states, {len(terms)} "
                         f"nonlinear terms), surge {getattr(model, 'surge_kind', '?')}",
            "converged": bool(getattr(model, "converged", False)),
            "usable": bool(getattr(model, "usable", False)),
        }

    # ------------------------------------------------------------------ frames
    def frame(self, full: bool) -> dict:
        """One frame (JSON-ready). Delta frames carry the history added since the last
        frame (full or delta); call once per publication."""
        hist = {}
        for name in ("track", "params", "errors", "status"):
            ring = getattr(self, name)
            hist[name] = ring.all() if full else ring.since(self._sent[name])
            self._sent[name] = ring.seq
        self.frames += 1
        f = {"full": full, "t": _r(self.t_s, 2), **hist, "own": self._own(), "pred": self._pred(),
             "trials": self.trials, "model": self._model(), "health": self._health()}
        if full:
            f["ship"] = {"name": self.ship.name, "length_m": self.ship.length_m,
                         "beam_m": getattr(self.ship, "beam_m", 0.0) or self.ship.length_m / 6.9,
                         "u0_mps": self.ship.u0_mps}
            f["roll_limit_deg"] = self.cfg.roll_limit_deg
            f["tiles"] = self.cfg.tiles
            f["param_series"] = list(PARAM_SERIES)
            f["error_offsets_s"] = list(ERROR_OFFSETS_S)
            f["keep_s"] = {"track": self.cfg.track_keep_s, "plot": self.cfg.plot_keep_s}
        return f

    def _own(self) -> dict | None:
        s = self.state
        if s is None:
            return None
        return {"t": _r(s.t_s, 2), "lat": _r(s.lat_deg, 7), "lon": _r(s.lon_deg, 7),
                "heading_deg": _r(math.degrees(s.psi_rad) % 360.0 if math.isfinite(s.psi_rad) else None, 2),
                "roll_deg": _r(math.degrees(s.phi_rad), 2), "rudder_deg": _r(math.degrees(s.delta_rad), 2),
                "rpm": _r(s.n_rpm, 1), "sog_kn": _r(s.sog_mps / _MS_PER_KN, 2),
                "cog_deg": _r(math.degrees(s.cog_rad) % 360.0 if math.isfinite(s.cog_rad) else None, 2),
                "rot_dpm": _r(math.degrees(s.r_radps) * 60.0, 1)}

    def _pred(self) -> dict | None:
        p = self.prediction
        if p is None:
            return None
        out = {"t": _r(p.t, 2), "lat": _r(p.lat, 7), "lon": _r(p.lon, 7), "model": p.model,
               "valid": bool(p.valid), "usable": bool(p.model_usable), "inputs_valid": bool(p.inputs_valid),
               "horizon_s": _r(p.horizon_s, 1), "end_heading_deg": _r(p.end_heading_deg, 2),
               "max_roll_port_deg": _r(p.max_roll_port_deg, 3), "max_roll_stbd_deg": _r(p.max_roll_stbd_deg, 3),
               "current_set_deg": _r(p.current_set_deg, 1), "current_drift_kn": _r(p.current_drift_kn, 2),
               "current_mode": p.current_mode, "path": _path_rows(p.path), "corridor": _corridor(p),
               "ctrv": [_ll(pt[1], pt[2]) for pt in self.ctrv_path[:PATH_POINTS_MAX]] if self.ctrv_path else None}
        for side in ("port", "stbd"):   # a max-roll interval, where the prediction has one
            iv = getattr(p, f"max_roll_{side}_iv_deg", None)
            if iv is not None and len(iv) == 2:
                out[f"max_roll_{side}_iv_deg"] = [_r(iv[0], 2), _r(iv[1], 2)]
        out["corridor_p"] = _r(getattr(p, "corridor_p", None), 3)
        out["null_zone"] = bool(getattr(p, "null_zone", False))
        return out

    def _model(self) -> dict:
        info = dict(self.model_info)
        row = self.params_row
        if row:
            info["converged"] = bool(row.get("converged", 0.0) > 0.5)
            info["usable"] = bool(row.get("usable", 0.0) > 0.5)
        p = self.prediction
        info["fallback"] = p is not None and p.model != "model"
        info["predictor"] = p.model if p is not None else "none"
        return info

    def _health(self) -> list:
        t = self.t_s
        return [[name, name not in self.lost_since,
                 _r(t - self.lost_since[name], 1) if name in self.lost_since else None]
                for name, _ in SENSORS]
