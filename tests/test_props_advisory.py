"""Property tests, advisory encoding and the pipeline level: no number can stop the output.

- any Prediction (finite, non-finite, beyond float32, empty or ragged track, unknown names)
  encodes to MAVLink 2 wire bytes that pymavlink parses back; finite in-range ones decode to
  the same start position and roll maxima (companion.formats.predpath_decode is the truth);
- the sinks turn any such prediction event into packets and lines without raising;
- the pipeline fed any sequence of NMEA lines with any TAG times (NaN, inf, 1e300, backwards,
  jumps) never raises, and every prediction it publishes encodes.
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.app.config import Config, OutputsConfig
from companion.core.events import PredictionEvent
from companion.core.mav import make_mav
from companion.engine.pipeline import Pipeline
from companion.engine.sinks import Sinks
from companion.formats.advisory import AdvisoryEncoder
from companion.formats.nmea_log import nmea_checksum
from companion.formats.predictions import Prediction
from companion.formats.predpath_decode import decode_named_float, decode_predpath

wild = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e308, -1e308, 3.5e38, 1e-320]))
finite_lat = st.floats(-80, 80)
finite_lon = st.floats(-179, 179)


@st.composite
def predictions(draw, finite: bool = False):
    num = (lambda lo, hi: st.floats(lo, hi)) if finite else (lambda lo, hi: st.one_of(st.floats(lo, hi), wild))
    n = draw(st.integers(0 if not finite else 2, 25))
    t0 = 0.0
    path = []
    for k in range(n):
        t0 = t0 + (draw(st.floats(0.1, 5.0)) if finite else draw(st.one_of(st.floats(0.0, 5.0), wild)))
        path.append((0.0 if k == 0 else t0, draw(num(-80, 80)), draw(num(-179, 179)), draw(num(0, 360)),
                     draw(num(-60, 60))))
    return Prediction(
        t=draw(st.floats(0, 4e9) if finite else st.one_of(st.floats(0, 4e9), wild)),
        lat=path[0][1] if finite else draw(num(-90, 90)), lon=path[0][2] if finite else draw(num(-180, 180)),
        heading_deg=draw(num(0, 360)), model=draw(st.sampled_from(["model", "ctrv", "dr", "none", "weird"])),
        valid=draw(st.booleans()), path=path,
        max_roll_port_deg=draw(num(0, 90)), max_roll_stbd_deg=draw(num(0, 90)),
        current_set_deg=draw(num(0, 360)), current_drift_kn=draw(num(0, 10)),
        end_heading_deg=draw(num(0, 360)), horizon_s=draw(num(0, 3600)), roll_deg=draw(num(-60, 60)),
        model_usable=draw(st.booleans()), inputs_valid=draw(st.booleans()),
        current_mode=draw(st.sampled_from(["none", "doppler", "observer", "sensor", "?"])))


def _parse(packets: list[bytes]) -> list:
    rx = make_mav(255, 190)
    out = []
    for b in packets:
        out += rx.parse_buffer(b) or []
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(predictions(), st.integers(-2**40, 2**40))
def test_any_prediction_encodes_to_parseable_mavlink(p, boot_ms):
    enc = AdvisoryEncoder()
    msgs = enc.transitions(p) + enc.prediction_messages(p, boot_ms)
    packets = [enc.pack(m) for m in msgs]
    got = _parse(packets)
    assert [m.get_type() for m in got] == [m.get_type() for m in msgs]
    pp = [decode_predpath(m) for m in got if m.get_type() == "DEBUG_FLOAT_ARRAY"]
    assert len(pp) == 1 and pp[0] is not None


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(predictions(finite=True))
def test_finite_predictions_decode_to_what_was_sent(p):
    enc = AdvisoryEncoder()
    got = _parse([enc.pack(m) for m in enc.prediction_messages(p, 0)])
    d = decode_predpath(got[0])
    assert abs(d.lat_deg - p.lat) < 1e-9 and abs(d.lon_deg - p.lon) < 1e-9
    named = dict(decode_named_float(m) for m in got[1:])
    assert math.isclose(named["ROLLMAX_P"], p.max_roll_port_deg, rel_tol=1e-6, abs_tol=1e-30)
    assert math.isclose(named["ROLLMAX_S"], p.max_roll_stbd_deg, rel_tol=1e-6, abs_tol=1e-30)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(predictions(), min_size=1, max_size=4))
def test_sinks_never_raise_on_any_prediction_event(ps):
    sinks = Sinks(OutputsConfig(nmea_out=["udpout:127.0.0.1:9"]))
    events = [PredictionEvent(float(k), p) for k, p in enumerate(ps)]
    packets = sinks.handle(events)
    assert len(_parse(packets)) == len(packets)
    for line in sinks.take_nmea():
        line.encode("ascii")


def _cs(body: str) -> str:
    return f"${body}*{nmea_checksum(body)}"


SENTENCES = [
    lambda v: _cs(f"HEHDT,{v},T"), lambda v: _cs(f"HEROT,{v},A"), lambda v: _cs(f"IIXDR,A,{v},D,ROLL"),
    lambda v: _cs(f"AGRSA,{v},A,,V"), lambda v: _cs(f"ERRPM,S,0,{v},100,A"),
    lambda v: _cs(f"GPRMC,120000,A,5400.{len(v) * 937 % 10000:04d},N,00800.0000,E,{v},{v},151226,{v},E,A"),
    lambda v: _cs(f"VWVBW,{v},{v},A,,,V"), lambda v: _cs(f"HCHDM,{v},M"), lambda v: _cs(f"HCHDG,{v},,,{v},E"),
]
values = st.one_of(st.floats(-400, 400).map(lambda x: f"{x:.2f}"), st.sampled_from(["nan", "inf", "1e308", "", "-0"]))
times = st.one_of(st.floats(-0.5, 3.0), st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -3600.0, 3600.0, 1e14]))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(SENTENCES) - 1), values, times), min_size=1, max_size=120),
       st.booleans())
def test_the_pipeline_never_raises_and_what_it_publishes_encodes(feed, source_clock):
    cfg = Config()
    if source_clock:
        cfg.links.clock = "source"
    pipe = Pipeline(cfg)
    sinks = Sinks(OutputsConfig())
    t = 1.7e9
    for i, v, dt in feed:
        line = SENTENCES[i](v)
        t_line = t + dt if math.isfinite(dt) and abs(dt) < 1e4 else dt
        t += 0.1
        if source_clock:
            tag = f"c:{t_line}"
            ev = pipe.feed_nmea(f"\\{tag}*{nmea_checksum(tag)}\\{line}", t, "nmea0")
        else:
            ev = pipe.feed_nmea(line, t_line, "nmea0")
        packets = sinks.handle(ev)
        assert len(_parse(packets)) == len(packets)
    ev = pipe.advance(t + 10.0)
    sinks.handle(ev)
    assert pipe.status()["states"] >= 0
