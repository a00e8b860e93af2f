"""The published prediction record and its JSON Lines file format (docs/outputs.md).

One ``Prediction`` per published prediction (thesis sec. IV.C: track points, end heading for
the ship outline, max left/right roll). The JSONL writer renders floats with fixed decimals so
the same input gives byte-identical files on every run and platform; non-finite numbers are
written as ``null``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from companion.core.recordfile import RecordFile

# decimals per kind of number: lat/lon 1e-8 deg (~1 mm), angles 1e-3 deg, times 1e-3 s
_DEC_LATLON = 8
_DEC_ANGLE = 3
_DEC_TIME = 3
_DEC_SPEED = 3


@dataclass(slots=True)
class Prediction:
    """One path / max-roll prediction.

    ``path`` points are ``(t_offset_s, lat_deg, lon_deg, heading_deg, roll_deg)``, the first at
    offset 0 (the start state). Roll maxima are magnitudes in degrees (both >= 0): port =
    largest heel to port (phi < 0), stbd = largest heel to starboard (phi > 0); they include the
    start state. ``ne_m`` (not serialised) holds the same points as north/east offsets in metres
    from the start position, for scoring.
    """

    t: float
    lat: float
    lon: float
    heading_deg: float
    model: str
    valid: bool
    path: list[tuple[float, float, float, float, float]]
    max_roll_port_deg: float
    max_roll_stbd_deg: float
    current_set_deg: float = math.nan
    current_drift_kn: float = math.nan
    end_heading_deg: float = math.nan
    horizon_s: float = math.nan
    roll_deg: float = math.nan
    model_usable: bool = False
    inputs_valid: bool = False
    current_mode: str = "none"
    # uncertainty corridor (companion.predict.corridor; docs/outputs.md "Corridor"): per path
    # point the along- and cross-track half-widths (m) of the ellipse holding the true point
    # with probability corridor_p; max-roll intervals (deg, lo/hi; nan = max roll unknown)
    corridor_p: float = math.nan
    along_hw_m: list[float] = field(default_factory=list)
    cross_hw_m: list[float] = field(default_factory=list)
    corridor_inflation: float = math.nan
    max_roll_port_iv_deg: tuple[float, float] = (math.nan, math.nan)
    max_roll_stbd_iv_deg: tuple[float, float] = (math.nan, math.nan)
    null_zone: bool = False         # path within the null zone: the straight heading line is shown
    rudder_adv_port_deg: float = math.nan   # roll-limited rudder advice (deg, >= 0; nan = off)
    rudder_adv_stbd_deg: float = math.nan
    trial: str = ""                 # a trial manoeuvre's label ("" = the prediction with present orders)
    ne_m: list[tuple[float, float]] = field(default_factory=list, compare=False, repr=False)

    def end_point(self) -> tuple[float, float, float, float, float]:
        return self.path[-1]

    def point_at(self, t_offset_s: float) -> tuple[float, float, float, float, float] | None:
        """The track point whose offset is nearest ``t_offset_s`` (None if path empty)."""
        if not self.path:
            return None
        return min(self.path, key=lambda p: abs(p[0] - t_offset_s))


def _r(x: float, dec: int) -> float | None:
    if x is None:
        return None
    v = round(float(x), dec)
    if v - v != 0.0:    # nan or +-inf (a finite number stays finite when rounded)
        return None
    return v + 0.0      # no "-0.0" (-0.0 + 0.0 is 0.0; any other v + 0.0 is v)


def to_json_obj(p: Prediction) -> dict:
    """Fixed key order, fixed decimals (deterministic rendering)."""
    return {
        "t": _r(p.t, _DEC_TIME),
        "lat": _r(p.lat, _DEC_LATLON),
        "lon": _r(p.lon, _DEC_LATLON),
        "heading_deg": _r(p.heading_deg, _DEC_ANGLE),
        "roll_deg": _r(p.roll_deg, _DEC_ANGLE),
        "model": p.model,
        "valid": bool(p.valid),
        "model_usable": bool(p.model_usable),
        "inputs_valid": bool(p.inputs_valid),
        "horizon_s": _r(p.horizon_s, _DEC_TIME),
        "end_heading_deg": _r(p.end_heading_deg, _DEC_ANGLE),
        "max_roll_port_deg": _r(p.max_roll_port_deg, _DEC_ANGLE),
        "max_roll_stbd_deg": _r(p.max_roll_stbd_deg, _DEC_ANGLE),
        "current_set_deg": _r(p.current_set_deg, _DEC_ANGLE),
        "current_drift_kn": _r(p.current_drift_kn, _DEC_SPEED),
        "current_mode": p.current_mode,
        "path": [[_r(t, _DEC_TIME), _r(la, _DEC_LATLON), _r(lo, _DEC_LATLON),
                  _r(h, _DEC_ANGLE), _r(ro, _DEC_ANGLE)] for (t, la, lo, h, ro) in p.path],
        "corridor_p": _r(p.corridor_p, _DEC_TIME),
        "corridor_inflation": _r(p.corridor_inflation, _DEC_TIME),
        "along_hw_m": [_r(x, _DEC_SPEED) for x in p.along_hw_m],
        "cross_hw_m": [_r(x, _DEC_SPEED) for x in p.cross_hw_m],
        "max_roll_port_iv_deg": [_r(x, _DEC_ANGLE) for x in p.max_roll_port_iv_deg],
        "max_roll_stbd_iv_deg": [_r(x, _DEC_ANGLE) for x in p.max_roll_stbd_iv_deg],
        "null_zone": bool(p.null_zone),
        "rudder_adv_port_deg": _r(p.rudder_adv_port_deg, _DEC_ANGLE),
        "rudder_adv_stbd_deg": _r(p.rudder_adv_stbd_deg, _DEC_ANGLE),
        "trial": p.trial,
    }


def dumps(p: Prediction) -> str:
    """One JSON line (no newline)."""
    return json.dumps(to_json_obj(p), separators=(",", ":"), allow_nan=False)


def _f(x) -> float:
    return math.nan if x is None else float(x)


def _point(pt) -> tuple[float, float, float, float, float]:
    t, lat, lon, heading, roll = (_f(x) for x in pt)
    return t, lat, lon, heading, roll


def loads(line: str) -> Prediction:
    d = json.loads(line)
    return Prediction(
        t=_f(d["t"]), lat=_f(d["lat"]), lon=_f(d["lon"]), heading_deg=_f(d["heading_deg"]),
        model=str(d["model"]), valid=bool(d["valid"]),
        path=[_point(pt) for pt in d["path"]],
        max_roll_port_deg=_f(d["max_roll_port_deg"]), max_roll_stbd_deg=_f(d["max_roll_stbd_deg"]),
        current_set_deg=_f(d.get("current_set_deg")), current_drift_kn=_f(d.get("current_drift_kn")),
        end_heading_deg=_f(d.get("end_heading_deg")), horizon_s=_f(d.get("horizon_s")),
        roll_deg=_f(d.get("roll_deg")), model_usable=bool(d.get("model_usable", False)),
        inputs_valid=bool(d.get("inputs_valid", False)), current_mode=str(d.get("current_mode", "none")),
        corridor_p=_f(d.get("corridor_p")), corridor_inflation=_f(d.get("corridor_inflation")),
        along_hw_m=[_f(x) for x in d.get("along_hw_m", [])],
        cross_hw_m=[_f(x) for x in d.get("cross_hw_m", [])],
        max_roll_port_iv_deg=_pair(d.get("max_roll_port_iv_deg")),
        max_roll_stbd_iv_deg=_pair(d.get("max_roll_stbd_iv_deg")),
        null_zone=bool(d.get("null_zone", False)), trial=str(d.get("trial", "")),
        rudder_adv_port_deg=_f(d.get("rudder_adv_port_deg")), rudder_adv_stbd_deg=_f(d.get("rudder_adv_stbd_deg")),
    )


def _pair(v) -> tuple[float, float]:
    if not v or len(v) != 2:
        return (math.nan, math.nan)
    return (_f(v[0]), _f(v[1]))


class PredictionWriter:
    """Append predictions to a JSON Lines file (one object per line, flushed per line so a
    crash leaves every earlier record readable)."""

    def __init__(self, path: str | Path, append: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: RecordFile | None = RecordFile(self.path, append=append)  # whole lines only
        self.records = 0

    def write(self, p: Prediction) -> None:
        if self._f is None:
            raise ValueError("predictions file is closed")
        self._f.write(dumps(p) + "\n")
        self._f.flush()
        self.records += 1

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> PredictionWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_predictions(path: str | Path) -> Iterator[Prediction]:
    """Iterate the predictions of a JSONL file (blank lines skipped)."""
    with open(path, encoding="ascii") as f:
        for line in f:
            if line.strip():
                yield loads(line)
