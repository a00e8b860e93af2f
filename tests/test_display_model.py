"""The live display's frames (companion.display.model) and its web server, without a browser:
bounded histories, deltas that rebuild the full frame, the prediction error against a
constructed track, input health, trust fields (corridor, trial paths), SSE and static files."""

from __future__ import annotations

import http.client
import json
import logging
import math
import types
from dataclasses import dataclass, field

import pytest

from companion.app.config import Config
from companion.core.events import ParamsEvent, PredictionEvent, StateEvent, StatusEvent, TrialEvent
from companion.core.geo import LocalFrame
from companion.core.state import ShipState
from companion.display.config import DisplayConfig
from companion.display.model import DisplayModel
from companion.display.server import WebAddressError, WebServer, free_to_serve, parse_web_address
from companion.display.sink import WebSink
from companion.formats.predictions import Prediction

LAT0, LON0 = 36.6, -121.9
FRAME = LocalFrame(LAT0, LON0)
ALL_VALID = frozenset({"lat_deg", "lon_deg", "psi_rad", "r_radps", "phi_rad", "delta_rad", "n_rpm",
                       "vn_mps", "ve_mps", "u_mps", "v_mps", "sog_mps", "cog_rad"})


def feed(consumer, events) -> None:
    """Events one at a time, as companion.engine.sinks.Sinks hands them."""
    for e in events:
        consumer.handle(e)


def state(t: float, north_m: float, east_m: float = 0.0, valid=ALL_VALID) -> ShipState:
    la, lo = FRAME.to_latlon(north_m, east_m)
    return ShipState(t_s=t, lat_deg=la, lon_deg=lo, psi_rad=0.0, r_radps=0.0, phi_rad=0.0, delta_rad=0.0,
                     n_rpm=60.0, vn_mps=5.0, ve_mps=0.0, u_mps=5.0, v_mps=0.0, sog_mps=5.0, cog_rad=0.0,
                     valid=valid)


def prediction(t: float, north_m: float, east_offset_m: float = 0.0, cls=Prediction, **kw) -> Prediction:
    """Straight north at 5 m/s from (north_m, east_offset_m), points every 2 s to 120 s."""
    path = []
    for k in range(61):
        la, lo = FRAME.to_latlon(north_m + 5.0 * 2 * k, east_offset_m)
        path.append((2.0 * k, la, lo, 0.0, 0.0))
    return cls(t=t, lat=path[0][1], lon=path[0][2], heading_deg=0.0, model="model", valid=True, path=path,
               max_roll_port_deg=1.25, max_roll_stbd_deg=2.5, horizon_s=120.0, end_heading_deg=0.0,
               model_usable=True, inputs_valid=True, **kw)


def straight_run(model: DisplayModel, seconds: float, offset_m: float = 0.0, rate_hz: float = 5.0):
    """The ship sails north at 5 m/s; a prediction once a second, ``offset_m`` east of it."""
    n = int(seconds * rate_hz)
    for k in range(n):
        t = k / rate_hz
        ev = [StateEvent(t, state(t, 5.0 * t))]
        if k % int(rate_hz) == 0:
            ev.append(PredictionEvent(t, prediction(t, 5.0 * t, offset_m)))
            ev.append(ParamsEvent(t, {"converged": 1.0, "usable": 1.0, "eig1_re": 0.9, "K_nomoto_1ps": 0.05}))
        feed(model, ev)


def new_model(**kw) -> DisplayModel:
    cfg = Config()
    return DisplayModel(DisplayConfig(**kw), cfg.ship, cfg.predict)


def test_prediction_error_is_the_constructed_offset():
    # Every prediction is 12 m east of where the ship then sails: the error at 30/60/120 s is 12 m.
    m = new_model()
    straight_run(m, 200.0, offset_m=12.0)
    errs = m.frame(full=True)["errors"]
    by_offset = {off: [e[2] for e in errs if e[1] == off] for off in (30.0, 60.0, 120.0)}
    assert all(len(v) >= 70 for v in by_offset.values()), {k: len(v) for k, v in by_offset.items()}
    for v in by_offset.values():
        assert max(abs(x - 12.0) for x in v) < 0.05


def test_histories_are_bounded_and_deltas_rebuild_the_full_frame():
    m = new_model(track_keep_s=300.0, plot_keep_s=300.0, track_every_s=2.0)
    page = m.frame(full=True)   # what a page holds: full once, then deltas appended
    sizes = []
    for chunk in range(12):   # 1200 s, five times the kept history
        straight_run_from(m, 100.0 * chunk, 100.0)
        d = m.frame(full=False)
        for k in ("track", "params", "errors", "status"):
            page[k] = page[k] + d[k]
        sizes.append(len(json.dumps(m.frame(full=True))))
    full = m.frame(full=True)
    assert len(full["track"]) == 151                       # 300 s / 2 s + 1
    assert page["track"][-len(full["track"]):] == full["track"]
    assert page["params"][-len(full["params"]):] == full["params"]
    assert page["errors"][-len(full["errors"]):] == full["errors"]
    assert max(sizes[4:]) < 1.05 * min(sizes[4:])           # flat once the rings are full


def straight_run_from(m: DisplayModel, t0: float, seconds: float) -> None:
    for k in range(int(seconds * 5)):
        t = t0 + k / 5.0
        ev = [StateEvent(t, state(t, 5.0 * t))]
        if k % 5 == 0:
            ev += [PredictionEvent(t, prediction(t, 5.0 * t)),
                   ParamsEvent(t, {"converged": 0.0, "usable": 1.0, "eig1_re": 0.9})]
        feed(m, ev)


def test_health_marks_a_lost_sensor_and_its_age():
    m = new_model()
    feed(m, [StateEvent(0.0, state(0.0, 0.0))])
    no_heading = ALL_VALID - {"psi_rad"}
    for k in range(1, 51):
        feed(m, [StateEvent(k * 0.2, state(k * 0.2, k, valid=no_heading))])
    feed(m, [StatusEvent(10.0, "PRED: lost: heading", True)])
    f = m.frame(full=True)
    health = {name: (ok, age) for name, ok, age in f["health"]}
    assert health["heading"][0] is False and health["heading"][1] == pytest.approx(9.8, abs=0.01)
    assert all(ok for name, (ok, _) in health.items() if name != "heading")
    assert f["status"][-1] == [10.0, "PRED: lost: heading", True]
    feed(m, [StateEvent(10.2, state(10.2, 51.0))])
    assert all(ok for _, ok, _ in m.frame(full=False)["health"])


@dataclass(slots=True)
class _WithCorridor(Prediction):
    """A prediction with the uncertainty fields of docs/outputs.md "Corridor"."""

    cross_hw_m: list = field(default_factory=list)
    along_hw_m: list = field(default_factory=list)
    corridor_p: float = math.nan
    max_roll_port_iv_deg: tuple = (math.nan, math.nan)
    trial: str = ""


def test_corridor_interval_and_trial_paths_are_carried():
    m = new_model()
    feed(m, [StateEvent(0.0, state(0.0, 0.0))])
    p = prediction(0.0, 0.0, cls=_WithCorridor, cross_hw_m=[0.5 * k for k in range(61)],
                   along_hw_m=[1.0 * k for k in range(61)], corridor_p=0.95, max_roll_port_iv_deg=(0.5, 3.0))
    port = prediction(0.0, 0.0, 30.0, cls=_WithCorridor, trial="port 35")
    stbd = prediction(0.0, 0.0, -30.0, cls=_WithCorridor, trial="stbd 35")
    feed(m, [PredictionEvent(0.0, p), PredictionEvent(0.0, port), PredictionEvent(0.0, stbd)])
    f = m.frame(full=True)
    assert f["pred"]["corridor"][60] == [30.0, 60.0] and f["pred"]["corridor_p"] == 0.95
    assert f["pred"]["max_roll_port_iv_deg"] == [0.5, 3.0]
    assert [t["label"] for t in f["trials"]] == ["port 35", "stbd 35"]
    assert f["pred"]["path"][-1][2] == pytest.approx(LON0, abs=1e-7)   # the main path is not a trial's
    # a later prediction with the same label replaces the trial, one a horizon later drops it
    feed(m, [PredictionEvent(1.0, prediction(1.0, 5.0, 40.0, cls=_WithCorridor, trial="port 35"))])
    assert [t["label"] for t in m.frame(full=True)["trials"]] == ["stbd 35", "port 35"]
    # the answer to a what-if request over MAVLink comes as a 'trial' event with its paths
    answer = types.SimpleNamespace(predictions=[prediction(2.0, 10.0, -50.0, cls=_WithCorridor, trial="stop engine")])
    feed(m, [TrialEvent(2.0, answer)])
    assert [t["label"] for t in m.frame(full=True)["trials"]] == ["stbd 35", "port 35", "stop engine"]
    feed(m, [PredictionEvent(200.0, prediction(200.0, 1000.0))])
    assert m.frame(full=True)["trials"] == []


def test_ctrv_arc_comes_with_the_prediction():
    m = new_model()
    s = ShipState(t_s=5.0, lat_deg=LAT0, lon_deg=LON0, psi_rad=0.0, r_radps=math.radians(0.5), vn_mps=5.0,
                  ve_mps=0.0, phi_rad=0.0, valid=ALL_VALID)
    feed(m, [StateEvent(5.0, s), PredictionEvent(5.0, prediction(5.0, 0.0))])
    arc = m.frame(full=True)["pred"]["ctrv"]
    # a constant-turn arc: radius sog / r from the centre 573 m to starboard
    radius = 5.0 / math.radians(0.5)
    for la, lo in arc:
        n, e = FRAME.to_ned(la, lo)
        assert math.hypot(n, e - radius) == pytest.approx(radius, abs=0.5)


# ------------------------------------------------------------------------------ server
def test_parse_web_address():
    assert parse_web_address("8080") == ("127.0.0.1", 8080)
    assert parse_web_address(":8080") == ("127.0.0.1", 8080)
    assert parse_web_address("0.0.0.0:80") == ("0.0.0.0", 80)
    assert parse_web_address("[::1]:8080") == ("::1", 8080)
    for bad in ("host:port", "127.0.0.1:70000", ""):
        with pytest.raises(WebAddressError):
            parse_web_address(bad)


def _sse_messages(resp, n: int) -> list[dict]:
    out, data = [], b""
    while len(out) < n:
        line = resp.fp.readline()
        assert line, "stream ended"
        if line.startswith(b"data: "):
            data = line[6:]
        elif line == b"\n" and data:
            out.append(json.loads(data))
            data = b""
    return out


def test_server_streams_full_then_delta_and_serves_its_files():
    srv = WebServer("127.0.0.1", 0, max_clients=1)
    try:
        assert free_to_serve(f"127.0.0.1:{srv.port}") is not None   # in use: the demo says so
        srv.hub.publish({"full": True, "n": 1}, {"full": False, "n": 1})
        c = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
        c.request("GET", "/events")
        r = c.getresponse()
        assert r.status == 200 and r.getheader("Content-Type") == "text/event-stream"
        first = _sse_messages(r, 1)
        srv.hub.publish({"full": True, "n": 2}, {"full": False, "n": 2})
        second = _sse_messages(r, 1)
        assert first == [{"full": True, "n": 1}] and second == [{"full": False, "n": 2}]
        # a second page while the one allowed is open: refused, not queued
        c2 = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
        c2.request("GET", "/events")
        assert c2.getresponse().status == 503
        for path, status, ctype in (("/", 200, "text/html"), ("/static/display.js", 200, "text/javascript"),
                                    ("/static/display.css", 200, "text/css"), ("/static/../config.py", 404, None),
                                    ("/static/nothere.js", 404, None), ("/frame.json", 200, "application/json")):
            c3 = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
            c3.request("GET", path)
            r3 = c3.getresponse()
            body = r3.read()
            assert r3.status == status, path
            if ctype:
                assert r3.getheader("Content-Type").startswith(ctype) and body
        c.close()
    finally:
        srv.stop()


def test_sink_publishes_at_its_rate_not_per_event(caplog):
    cfg = Config()
    cfg.display.web = "0.0.0.0:0"
    now = [0.0]
    with caplog.at_level(logging.WARNING, logger="companion.display"):
        sink = WebSink(cfg, clock=lambda: now[0])
    try:
        assert "anyone on that network" in caplog.text
        for k in range(50):   # 10 s of input in 0.5 s of wall time: one publication
            now[0] = k * 0.01
            feed(sink, [StateEvent(k * 0.2, state(k * 0.2, k))])
        assert sink.published == 1
        now[0] = 1.01
        feed(sink, [StateEvent(10.0, state(10.0, 50.0))])
        assert sink.published == 2
    finally:
        sink.close()
