"""The estimator step follows the rates the sensors deliver as well as L/U0 (docs/design.md
sec. 3b "The rates too"): a 3.5 m Froude model of the containership carrying the ship's own
instruments (1 Hz Doppler log and shaft speed, 2 Hz GPS) asked for 35 estimator steps per log
reading at 125 steps per L/U0, and its identifier regressed on the pre-filter's extrapolations
between readings (bench/fleet.py: published on 0-5 % of the instants, 0.40-0.70 L). The step is
now learned from the measurement times: about 5 steps per reading of the slowest
identification sensor, a whole multiple of the L/U0 step."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from companion.app.config import Config, ShipConfig
from companion.core.events import StatusEvent
from companion.core.measurements import Kind, Measurement
from companion.core.scale import ShipScale
from companion.engine.pipeline import Pipeline
from companion.filter.prefilter import PreFilter, PreFilterConfig, SensorRates

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import fleet  # noqa: E402

S = 1.0 / 50.0
MODEL = ShipScale(175.0 * S, 7.0 * math.sqrt(S))      # L/U0 = 3.54 s: 35 Hz at 125 per L/U0


def _feed(pf: PreFilter, rates_hz: dict[str, float], t_end: float, t0: float = 100.0) -> int:
    """Heading, roll, rudder, shaft, log and GPS at the given rates; returns the states out."""
    kinds = {"heading": (Kind.HEADING, (0.1,)), "roll": (Kind.ROLL, (0.0,)), "rudder": (Kind.RUDDER, (0.0,)),
             "rpm": (Kind.SHAFT_RPM, (80.0,)), "log": (Kind.V_WATER_BODY, (1.0, 0.0)),
             "gps": (Kind.POSITION, (57.0, 11.0))}
    ms = []
    for name, f in rates_hz.items():
        kind, vals = kinds[name]
        ms += [Measurement(t0 + k / f, kind, vals, "nmea0") for k in range(int((t_end - t0) * f) + 1)]
    ms.sort(key=lambda m: m.t_s)
    n = 0
    for m in ms:
        pf.add(m)
        n += len(pf.poll(m.t_s))
    return n


SHIP_SENSORS = {"heading": 10.0, "roll": 10.0, "rudder": 5.0, "rpm": 1.0, "log": 1.0, "gps": 2.0}


def test_slowest_identification_sensor_sets_the_step():
    sr = SensorRates()
    for k in range(20):
        for kind, f in ((Kind.HEADING, 10.0), (Kind.SHAFT_RPM, 1.0), (Kind.POSITION, 2.0)):
            if k % int(10 / f) == 0:
                sr.add(Measurement(k * 0.1, kind, (0.0,) if kind != Kind.POSITION else (0.0, 0.0)))
        sr.add(Measurement(k * 0.1, Kind.WIND_REL, (0.0, 0.0)))        # not an identification input
    iv = sr.intervals()
    assert iv.keys() == {"heading", "shaft", "GPS"} and np.isclose(iv["shaft"], 1.0)
    assert sr.slowest()[0] == "shaft"
    sr.add(Measurement(3.0, Kind.WATER_SPEED, (1.0,)))
    sr.add(Measurement(3.5, Kind.WATER_SPEED, (1.0,)))
    assert "GPS" not in sr.intervals()        # with a log, surge and sway do not come from the GPS


def test_model_with_ship_instruments_steps_per_log_reading():
    pf = PreFilter(PreFilterConfig(), MODEL)
    h0 = pf.h_s
    assert math.isclose(h0, MODEL.time_s / 125.0)
    n = _feed(pf, SHIP_SENSORS, 130.0)
    # 1 Hz log: 35 steps per reading at the L/U0 step; now the multiple of it nearest 0.2 s
    m = round(pf.h_s / h0)
    assert m == 7 and pf.h_s == h0 * 7 and 4.0 <= 1.0 / pf.h_s <= 6.0
    assert "speed log" in pf.rate_note and pf.sensor_rates is None
    # the grid: 5 s at the L/U0 step, then the learned one; no instant twice, none skipped
    assert abs(n - (5.0 / h0 + 25.0 / pf.h_s)) < 3


def test_full_scale_and_froude_instruments_keep_the_LU_step():
    for scale, rates in ((ShipScale(), SHIP_SENSORS),
                         (MODEL, {k: f / math.sqrt(S) for k, f in SHIP_SENSORS.items()})):
        pf = PreFilter(PreFilterConfig(), scale)
        h0 = pf.h_s
        _feed(pf, rates, 120.0)
        assert pf.h_s == h0 and pf.sensor_rates is None
    pf = PreFilter(PreFilterConfig(rate_hz=35.0), MODEL)        # a rate set in the file wins
    _feed(pf, SHIP_SENSORS, 120.0)
    assert pf.h_s == 1.0 / 35.0 and pf.sensor_rates is None and pf.rate_note == ""


def test_pipeline_identifier_and_status_follow_the_learned_step():
    cfg = Config(ship=ShipConfig(name="model", length_m=MODEL.length_m, u0_mps=MODEL.u0_mps))
    pipe = Pipeline(cfg)
    h0 = pipe.prefilter.h_s
    said = []
    t = 0.0
    for k in range(80):       # 8 s of 10 Hz heading and 1 Hz log over NMEA
        t = 1000.0 + 0.1 * k
        lines = ["$HEHDT,10.0,T*"]
        if k % 10 == 0:
            lines.append("$VDVBW,1.90,0.00,A,1.90,0.00,A*")
        for ln in lines:
            body = ln[1:-1]
            cs = 0
            for ch in body:
                cs ^= ord(ch)
            said += [e.text for e in pipe.feed_nmea(f"{ln}{cs:02X}", t) if isinstance(e, StatusEvent)]
    assert pipe.prefilter.h_s > 3.0 * h0 and pipe.ident.cfg.h_s == pipe.prefilter.h_s
    assert sum("estimator" in s for s in said) == 1


def test_model_with_ship_instruments_identifies_against_truth():
    """The 1:50 model with the ship's instruments, 20/20 zig-zag, scored against the simulator's
    held-order truth after 12 L/U0: the identified model is published and beats the arc.
    Before the step followed the sensors: published on 0 % of the instants, 0.40 L (arc 0.37 L)."""
    row = fleet.run_row("containership_1to50", "zigzag20", "full", duration_units=20.0)
    rs, L = row["recs"], row["L"]
    assert not row["died"] and len(rs) > 30
    pub = float(np.mean([r["pub"] for r in rs]))
    model = float(np.median([r["model"][2] for r in rs]))
    ctrv = float(np.median([r["ctrv"][2] for r in rs]))
    print(f"published {pub:.2f}, model {model / L:.3f} L, arc {ctrv / L:.3f} L")
    assert pub >= 0.8
    assert model < 0.85 * ctrv and model < 0.3 * L
