"""The MAVProxy module (companion.display.mavproxy_companion; docs/display.md "MAVProxy").

1. Its drawing calls, against a stand-in map: the PREDPATH of a constructed prediction becomes
   a slipmap polygon through the prediction's own points, labels at 30 s and a circle at the
   end; the console gets the roll figures.
2. Headless in a real MAVProxy (no wx here, so no map window): loaded with ``module load
   companion.display.mavproxy_companion`` into MAVProxy on a sim-bridge + companion loopback,
   it receives and decodes the companion's paths (checked against the companion's predictions
   file) and holds the map objects it would draw.
"""

from __future__ import annotations

import json
import math
import re
import types

import pytest

from companion.core.geo import LocalFrame
from companion.formats.advisory import AdvisoryConfig, AdvisoryEncoder
from companion.formats.predictions import Prediction
from companion.formats.predpath_decode import decode_predpath
from e2e_util import (
    MavListener,
    Procs,
    child_env,
    free_port,
    metres_between,
    need,
    start_mavproxy,
    wait_for,
    wait_tcp_listening,
)

mc = pytest.importorskip("companion.display.mavproxy_companion")


class _Console:
    def __init__(self) -> None:
        self.status: dict[str, str] = {}

    def set_status(self, name, text="", row=0, fg="black", bg="white") -> None:
        self.status[name] = text


class _Map:
    def __init__(self) -> None:
        self.added: list = []

    def add_object(self, obj) -> None:
        self.added.append(obj)


def _fake_mpstate(with_map: bool):
    mp_map = types.SimpleNamespace(map=_Map()) if with_map else None
    st = types.SimpleNamespace(command_map={}, completions={}, public_modules={}, console=_Console(),
                               settings=types.SimpleNamespace(target_system=1))
    st.module = lambda name: mp_map if name == "map" else None
    return st, mp_map


def _turning_prediction(t: float) -> Prediction:
    frame = LocalFrame(36.6, -121.9)
    path = []
    for k in range(61):   # a 600 m radius turn to starboard, 5 m/s, points every 2 s
        a = 5.0 * 2 * k / 600.0
        la, lo = frame.to_latlon(600.0 * math.sin(a), 600.0 * (1 - math.cos(a)))
        path.append((2.0 * k, la, lo, math.degrees(a), 1.5))
    return Prediction(t=t, lat=path[0][1], lon=path[0][2], heading_deg=0.0, model="model", valid=True,
                      path=path, max_roll_port_deg=0.75, max_roll_stbd_deg=3.25, horizon_s=120.0,
                      end_heading_deg=path[-1][3], model_usable=True, inputs_valid=True)


def test_module_draws_the_decoded_path_on_the_map_and_roll_on_the_console():
    from companion.core.mav import mavlink
    st, mp_map = _fake_mpstate(with_map=True)
    mod = mc.init(st)
    assert "companion" in st.command_map
    enc = AdvisoryEncoder(AdvisoryConfig(sysid=1))
    p = _turning_prediction(1700000100.0)
    mav = mavlink.MAVLink(None, 1, 191)
    for msg in enc.prediction_messages(p, 1000):
        mod.mavlink_packet(mav.decode(bytearray(msg.pack(mav))))   # as received off the wire
    decoded = decode_predpath(next(m for m in enc.prediction_messages(p, 1000) if m.get_type() == "DEBUG_FLOAT_ARRAY"))
    ticks = [t for t, *_ in decoded.points[1:] if abs(t / 30.0 - round(t / 30.0)) < 1e-6]
    kinds = [type(o).__name__ for o in mp_map.map.added]
    assert kinds.count("SlipCircle") == 1 and kinds.count("SlipLabel") == len(ticks) >= 2
    poly = next(o for o in mp_map.map.added if o.key == "companion_path")
    by_t = {pt[0]: pt for pt in p.path}
    assert len(poly.points) == len(decoded.points) >= 7   # the start and the PREDPATH points
    for (la, lo), (t, *_) in zip(poly.points, decoded.points):
        ref = by_t[t]   # the prediction's own point at that time
        assert metres_between(la, lo, ref[1], ref[2]) < 0.5
    labels = sorted(o.label for o in mp_map.map.added if type(o).__name__ == "SlipLabel")
    assert labels == sorted(f"{t:.0f}s" for t in ticks)
    circle = next(o for o in mp_map.map.added if type(o).__name__ == "SlipCircle")
    assert metres_between(*circle.latlon, p.path[-1][1], p.path[-1][2]) < 0.5
    assert st.console.status["CompRoll"] == "Roll max P 0.8 S 3.2 deg"   # float32 0.75 -> "0.8"
    assert st.console.status["CompPred"] == "Pred identified model"
    assert mod.drawn == 1


def test_module_without_a_map_keeps_what_it_would_draw():
    st, _ = _fake_mpstate(with_map=False)
    mod = mc.init(st)
    enc = AdvisoryEncoder(AdvisoryConfig(sysid=1))
    mod.mavlink_packet(enc.predpath(_turning_prediction(5.0)))
    assert mod.drawn == 0 and len(mod.objects) >= 4
    assert f"{len(mod.path.points)} points" in mod.status_text() and "SlipCircle x1" in mod.status_text()


def _decoded_stand_in(**kw):
    """A decoded path as PREDPATH layout 2 gives it: straight north 600 m, corridor 10 m wide."""
    frame = LocalFrame(36.6, -121.9)
    ne = [(100.0 * k, 0.0) for k in range(7)]
    pts = [(20.0 * k, *frame.to_latlon(n, e), 0.0) for k, (n, e) in enumerate(ne)]
    base = dict(lat_deg=36.6, lon_deg=-121.9, valid=True, points=pts, ne_m=ne, cross_hw_m=[0.0] + [10.0] * 6,
                trial=False, trial_id=-1, trial_orders=(math.nan, math.nan, math.nan), model="model",
                max_roll_port_deg=1.0, max_roll_stbd_deg=2.0, seq=1, t_start_s=0.0)
    base.update(kw)
    return types.SimpleNamespace(**base)


def test_corridor_edges_and_trial_paths_are_drawn_apart():
    st, mp_map = _fake_mpstate(with_map=True)
    mod = mc.init(st)
    mod.draw(_decoded_stand_in())
    frame = LocalFrame(36.6, -121.9)
    edges = {o.key: o for o in mp_map.map.added if "corridor" in o.key}
    assert set(edges) == {"companion_corridor_port", "companion_corridor_stbd"}
    for key, east in (("companion_corridor_port", -10.0), ("companion_corridor_stbd", 10.0)):
        for k, (la, lo) in enumerate(edges[key].points):   # heading north: port is west
            n, e = frame.to_ned(la, lo)
            assert n == pytest.approx(100.0 * k, abs=0.01)
            assert e == pytest.approx(0.0 if k == 0 else east, abs=0.01)
    main = list(mod.objects)
    mod.draw(_decoded_stand_in(trial=True, trial_id=2, trial_orders=(20.0, 50.0, 0.0)))
    assert mod.objects == main   # a trial path does not replace the prediction
    keys = [o.key for o in mod.trials["companion_trial2_path"]]
    assert "companion_trial2_label" in keys and all(k.startswith("companion_trial2_") for k in keys)
    label = next(o for o in mod.trials["companion_trial2_path"] if o.key == "companion_trial2_label")
    assert label.label == "trial rudder +20 rpm 50"


_STATUS = re.compile(r"companion: (\d+) PREDPATH, seq (\d+), t ([\d.]+), (\d+) points, end (-?[\d.]+) (-?[\d.]+), "
                     r"model (\w+), valid (\d); Roll max P ([\d.]+) S ([\d.]+) deg; .*map objects (.*) "
                     r"\(polygon (\d+) points\)")


@pytest.mark.timeout(120)
def test_module_in_a_real_mavproxy_decodes_the_companions_paths(tmp_path):
    mavproxy = need("mavproxy.py")
    (tmp_path / "home").mkdir()
    env = child_env(tmp_path, HOME=tmp_path / "home")
    procs = Procs(tmp_path, env)
    listener = MavListener()
    try:
        mav_port, q_port, s_port = free_port("tcp"), free_port("udp"), free_port("udp")
        procs.start("bridge", [need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "600",
                               "--realtime", "--mavlink-out", f"tcpin:127.0.0.1:{mav_port}"])
        wait_tcp_listening(mav_port)
        mp, _ = start_mavproxy(procs, mavproxy, tmp_path, mav_port, s_port, (q_port, listener.port),
                                    "module load companion.display.mavproxy_companion; repeat add 1 companion status")
        listener.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 1, 60.0,
                      "vehicle HEARTBEAT through MAVProxy")
        pred = tmp_path / "p.jsonl"
        procs.start("companion", [
            need("companion"), "run", "--no-nmea", "--mavlink", f"udpin:127.0.0.1:{q_port}",
            "--out", f"udpout:127.0.0.1:{s_port}", "--predictions", pred, "--fresh", "--quiet"])
        wait_for(lambda: len(_STATUS.findall(mp.stdout())) >= 3, 60.0, interval_s=0.5,
                 what="the module's status with decoded paths")
        out = mp.stdout()
        assert "Loaded module companion.display.mavproxy_companion" in out, out[-2000:]
    finally:
        listener.close()
        procs.stop_all()
    records = {round(d["t"], 3): d for d in (json.loads(x) for x in pred.read_text().splitlines() if x.strip())}
    matched = 0
    for (_n, _seq, t, pts, lat, lon, model, valid, port, stbd, kinds, poly) in _STATUS.findall(out):
        rec = records.get(round(float(t), 3))
        assert rec is not None, f"MAVProxy decoded a path at t={t} the companion did not write"
        end = min(rec["path"], key=lambda q: abs(q[0] - 120.0))
        assert metres_between(float(lat), float(lon), end[1], end[2]) < 1.0
        assert float(port) == pytest.approx(rec["max_roll_port_deg"], abs=0.051)
        assert float(stbd) == pytest.approx(rec["max_roll_stbd_deg"], abs=0.051)
        assert int(pts) == int(poly) >= 7
        n_ticks = sum(1 for k in range(1, int(pts)) if (120 * k / (int(pts) - 1)) % 30 == 0)
        assert "SlipCircle x1" in kinds and f"SlipLabel x{n_ticks}" in kinds
        assert model in ("model", "ctrv", "dr") and valid in ("0", "1")
        matched += 1
    assert matched >= 3
