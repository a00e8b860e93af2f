"""MAVLink advisory output and its decoder (docs/protocols.md sec. 2.2-2.4), NMEA advisory out."""

from __future__ import annotations

import math

import pynmea2
import pytest

from companion.core.geo import LocalFrame
from companion.core.mav import make_mav, mavlink
from companion.core.state import ShipState
from companion.formats.advisory import N_FLOATS, AdvisoryConfig, AdvisoryEncoder, f32, predpath_floats, split_f32
from companion.formats.nmea_advisory import NmeaAdvisory
from companion.formats.predpath_decode import _to_latlon, decode_named_float, decode_predpath, is_companion_heartbeat
from companion.predict.predictor import Predictor, current_from


class _Turn:
    h_s, usable, name = 0.2, True, "model"
    prime_I = needs_thrust = False
    bias_roll_rad = float("nan")

    def lateral_step(self, v, p, r, phi, d, U, first, U1=None):
        return v, p * 0.99 - 1e-5, r   # heels to port, ~6 deg over 120 s

    def surge_step(self, u, v, r, dsq, nn, first):
        return u


def _pred(lat=54.123456789, lon=179.87654321):
    names = ("lat_deg", "lon_deg", "u_mps", "v_mps", "p_radps", "r_radps", "phi_rad", "psi_rad",
             "delta_rad", "vn_mps", "ve_mps")
    s = ShipState(t_s=1234.5, lat_deg=lat, lon_deg=lon, u_mps=7.0, v_mps=-0.2, p_radps=0.0,
                  r_radps=math.radians(0.4), phi_rad=math.radians(1.0), psi_rad=math.radians(350.0),
                  delta_rad=0.1, vn_mps=7.0, ve_mps=0.0, valid=frozenset(names))
    return Predictor().predict(s, _Turn(), current_from(0.3, -0.4, "doppler"))


def _roundtrip(enc, msg):
    buf = enc.pack(msg)
    assert buf[0] == 0xFD  # MAVLink 2
    rx = make_mav(255, 190)
    out = rx.parse_buffer(buf)
    assert out and len(out) == 1
    return out[0]


def test_refuses_autopilot_address():
    with pytest.raises(ValueError, match=r"\(1, 1\)"):
        AdvisoryEncoder(AdvisoryConfig(sysid=1, compid=1))
    AdvisoryEncoder(AdvisoryConfig(sysid=1, compid=191))


def test_heartbeat_identity():
    enc = AdvisoryEncoder(AdvisoryConfig(sysid=7))
    m = _roundtrip(enc, enc.heartbeat())
    assert m.type == 18 and m.autopilot == 8 and is_companion_heartbeat(m)
    assert m.get_srcSystem() == 7 and m.get_srcComponent() == 191


def test_float32_split_is_lossless_where_plain_float32_is_not():
    lat = 54.123456789
    hi, lo = split_f32(lat)
    assert abs((hi + lo) - lat) < 1e-11
    assert abs(f32(lat) - lat) > 1e-7  # plain float32 would lose ~decimetres


@pytest.mark.parametrize("version", [1, 2])
def test_predpath_roundtrip_matches_prediction(version):
    """Layout 2 is what the encoder sends; the decoder still reads layout 1 (older companions)."""
    p = _pred()
    p.along_hw_m = [0.1 * q[0] for q in p.path]     # a corridor growing 0.1 m/s along, 0.2 across
    p.cross_hw_m = [0.2 * q[0] for q in p.path]
    p.corridor_p, p.max_roll_port_iv_deg, p.max_roll_stbd_iv_deg = 0.95, (1.0, 2.5), (0.0, 0.5)
    enc = AdvisoryEncoder()
    d = predpath_floats(p, version=version)
    assert len(d) == N_FLOATS == 58
    msg = enc.predpath(p) if version == 2 else mavlink.MAVLink_debug_float_array_message(
        1234500000, b"PREDPATH", 0, d)
    m = _roundtrip(enc, msg)
    assert m.get_type() == "DEBUG_FLOAT_ARRAY" and m.time_usec == 1234500000
    dp = decode_predpath(m)
    assert dp is not None and dp.version == version and dp.valid and dp.model == "model"
    assert abs(dp.lat_deg - p.lat) < 1e-10 and abs(dp.lon_deg - p.lon) < 1e-10
    n_pts = 12 if version == 1 else 6
    assert dp.step_s == pytest.approx(120.0 / n_pts) and len(dp.points) == n_pts + 1
    assert dp.end_heading_deg == pytest.approx(p.end_heading_deg, abs=1e-3)
    assert dp.max_roll_port_deg == pytest.approx(p.max_roll_port_deg, abs=1e-4)
    assert dp.max_roll_stbd_deg == pytest.approx(p.max_roll_stbd_deg, abs=1e-4)
    assert dp.current_set_deg == pytest.approx(p.current_set_deg, abs=1e-3)
    assert dp.current_mode == "doppler"
    fr = LocalFrame(p.lat, p.lon)
    by_t = {round(q[0], 6): q for q in p.path}
    for t, la, lo, hdg in dp.points:
        q = by_t[round(t, 6)]  # track every 2 s contains every 10 s / 20 s point
        n1, e1 = fr.to_ned(la, lo)
        n2, e2 = fr.to_ned(q[1], q[2])
        assert math.hypot(n1 - n2, e1 - e2) < 0.01
        assert abs((hdg - q[3] + 180) % 360 - 180) < 1e-3
    # the path really turns (heading 350 -> past north), so wrap handling is exercised
    assert dp.points[-1][3] < 90.0
    if version == 1:
        assert dp.cross_hw_m == [] and math.isnan(dp.corridor_p)
        return
    for (t, *_), a, c in zip(dp.points, dp.along_hw_m, dp.cross_hw_m):
        assert a == pytest.approx(0.1 * t, abs=1e-4) and c == pytest.approx(0.2 * t, abs=1e-4)
    assert dp.corridor_p == pytest.approx(0.95) and dp.max_roll_port_iv_deg == (1.0, 2.5)
    assert dp.max_roll_stbd_iv_deg == (0.0, 0.5) and not dp.trial and dp.trial_id == -1


def test_trial_answer_predpath_has_its_own_array_id_and_orders():
    p = _pred()
    p.trial = "stbd hard over"
    enc = AdvisoryEncoder()
    enc.predpath(_pred())                        # a 1 Hz prediction: array_id 0, seq goes on
    m = _roundtrip(enc, enc.predpath(p, array_id=32768 + 7, trial_orders=(35.0, math.nan, 0.0)))
    dp = decode_predpath(m)
    assert dp.trial and dp.trial_id == 7 and dp.seq == 32775
    assert dp.trial_orders[0] == 35.0 and math.isnan(dp.trial_orders[1])
    assert _roundtrip(enc, enc.predpath(_pred())).array_id == 1    # the trial did not use a seq


def test_decoder_flat_earth_equals_geo():
    fr = LocalFrame(-33.9, 18.4)
    for n, e in [(1000.0, -500.0), (-20.0, 3000.0)]:
        a = fr.to_latlon(n, e)
        b = _to_latlon(-33.9, 18.4, n, e)
        assert a[0] == pytest.approx(b[0], abs=1e-12) and a[1] == pytest.approx(b[1], abs=1e-12)


def test_named_values_and_status_transitions():
    enc = AdvisoryEncoder()
    p = _pred()
    msgs = [_roundtrip(enc, m) for m in enc.prediction_messages(p, 5000)]
    vals = dict(decode_named_float(m) for m in msgs[1:])
    assert set(vals) == {"ROLLMAX_P", "ROLLMAX_S", "CUR_SET", "CUR_DRIFT", "CUR_MODE", "MODEL_ST"}
    assert vals["ROLLMAX_P"] == pytest.approx(p.max_roll_port_deg, abs=1e-4)
    assert vals["ROLLMAX_P"] > 1.0  # the roll bias drives the heel to port
    assert vals["CUR_DRIFT"] == pytest.approx(0.5 / 0.514444, rel=1e-4)
    assert vals["MODEL_ST"] == 1.0
    with pytest.raises(ValueError):
        enc.named_float("TOO_LONG_NAME", 1.0, 0)
    first = enc.transitions(p)
    assert any("converged" in m.text for m in first)
    assert enc.transitions(p) == []  # nothing changed
    fb = Predictor().predict(ShipState(t_s=1.0, lat_deg=1.0, lon_deg=1.0), None)
    txt = [_roundtrip(enc, m).text for m in enc.transitions(fb)]
    assert any("fallback ctrv" in t for t in txt) and any("sensor lost" in t for t in txt)


def test_nmea_wpl_end_point():
    p = _pred(lat=36.6, lon=-121.9)
    out = NmeaAdvisory().sentences(p, None)
    wpl = pynmea2.parse(out[-1])
    assert wpl.waypoint_id == "PRED"
    lat = (int(wpl.lat[:2]) + float(wpl.lat[2:]) / 60.0) * (1 if wpl.lat_dir == "N" else -1)
    lon = (int(wpl.lon[:3]) + float(wpl.lon[3:]) / 60.0) * (1 if wpl.lon_dir == "E" else -1)
    assert lat == pytest.approx(p.path[-1][1], abs=2e-6) and lon == pytest.approx(p.path[-1][2], abs=2e-6)
    vdr = pynmea2.parse(out[0])
    assert vdr.deg_t == pytest.approx(p.current_set_deg, abs=0.05)
