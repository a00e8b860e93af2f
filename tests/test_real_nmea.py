"""Captures written by real devices (tests/fixtures/real-nmea, origin and licence in
tests/fixtures/README.md) and hand-made fixtures of real device behaviour (tests/fixtures/nmea):
values read off the lines by hand."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from companion.core.measurements import Kind
from companion.core.scale import ShipScale
from companion.core.units import DEG, KNOT_MPS
from companion.filter.prefilter import PreFilter, PreFilterConfig
from companion.inputs.nmea import NmeaConfig, NmeaParser
from companion.io.replay import iter_records

REAL = Path(__file__).resolve().parent / "fixtures" / "real-nmea"
FIX = Path(__file__).resolve().parent / "fixtures" / "nmea"


def parse_file(path, cfg=None):
    p = NmeaParser(cfg)
    ms = []
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln and not ln.startswith("# ")]
    for i, line in enumerate(lines):
        ms.extend(p.parse(line, i * 0.1))
    return p, ms, lines


def test_saab_r4_ship():
    p, ms, lines = parse_file(REAL / "gpsd-saab-r4.log")
    hd = [m for m in ms if m.kind == Kind.HEADING]
    assert len(hd) == 12 and hd[0].value == pytest.approx(4.0 * DEG)
    pos = next(m for m in ms if m.kind == Kind.POSITION)
    assert pos.values == pytest.approx((50 + 12.7908 / 60, -(8 + 6.8796 / 60)))
    assert all(m.value == 0.0 for m in ms if m.kind == Kind.YAW_RATE)
    assert p.counts["ok:GGA"] == p.counts["ok:RMC"] == p.counts["ok:VTG"] == 12
    assert p.counts["ignored:VDO"] == 12 and p.counts["ignored:proprietary"] == 12


def test_pypilot_autopilot():
    p, ms, _ = parse_file(REAL / "gpsd-pypilot.log")
    roll = [m.value for m in ms if m.kind == Kind.ROLL]
    assert roll[0] == pytest.approx(3.861 * DEG) and len(roll) == 7
    assert p.counts["no_variation"] == 7  # HDM and nothing to make it true with
    p2, ms2, _ = parse_file(REAL / "gpsd-pypilot.log", NmeaConfig(variation_deg=2.0))
    hd = [m.value for m in ms2 if m.kind == Kind.HEADING]
    assert hd[0] == pytest.approx(220.634 * DEG)
    rot = [m.value for m in ms if m.kind == Kind.YAW_RATE]
    assert rot[3] == pytest.approx(-0.007 * DEG / 60)


def test_bg_zeus_sailing_yacht():
    p, ms, lines = parse_file(REAL / "gpsd-bundg_zeus_9.log")
    c = p.counts
    assert c["ok:HDG"] == sum(ln.startswith("$SDHDG") for ln in lines) == 1457
    assert c.get("bad_checksum", 0) == 0
    hd = next(m for m in ms if m.kind == Kind.HEADING)
    assert hd.value == pytest.approx((229.8 + 1.3) * DEG)  # HDG + variation 1.3 E
    heel = next(m for m in ms if m.kind == Kind.ROLL)
    rud = next(m for m in ms if m.kind == Kind.RUDDER)
    assert heel.value == pytest.approx(-1.0 * DEG) and rud.value == pytest.approx(-3.9 * DEG)
    stw = next(m for m in ms if m.kind == Kind.WATER_SPEED)
    assert stw.value == pytest.approx(6.6 * KNOT_MPS)
    wind = next(m for m in ms if m.kind == Kind.WIND_REL)
    assert wind.values == pytest.approx((13.0 * KNOT_MPS, 57.5 * DEG))
    # replayed on its own RMC/ZDA clock and pre-filtered with the default settings and only
    # the yacht's size given (L 12 m, U0 3 m/s: the motion figures follow L/U0 = 4 s; its
    # magnetic compass gets the compass noise): 2.5 min of states, heading valid. With the
    # containership's [ship] (L/U0 = 25 s) 18 % of the headings are gated out.
    pf = PreFilter(PreFilterConfig(), ShipScale(12.0, 3.0))
    par = NmeaParser()
    states = []
    for r in iter_records([REAL / "gpsd-bundg_zeus_9.log"]):
        for m in par.parse(r.payload, r.t_s, r.source):
            pf.add(m)
        states.extend(pf.poll(r.t_s))
    assert pf.cfg.rate_hz == 125.0 / 4.0          # 125 states per L/U0 = 4 s ...
    # ... for the first 5 s, then about 5 per reading of its slowest sensor (1 Hz heel and speed)
    assert 4.0 <= 1.0 / pf.h_s <= 8.0 and "slowest sensor" in pf.rate_note
    span = states[-1].t_s - states[0].t_s
    assert 140.0 <= span <= 150.0
    assert abs(len(states) - (5.0 * pf.cfg.rate_hz + (span - 5.0) / pf.h_s)) < 5
    ok = [s for s in states if s.ok("psi_rad", "r_radps", "u_mps", "lat_deg")]
    assert len(ok) > 0.95 * len(states)
    assert sum(s.ok("phi_rad") for s in states) > 0.95 * len(states)
    assert pf.rejected.get(Kind.HEADING, 0) < 0.05 * c["ok:HDG"]
    # the yacht sails at ~5.5 kn (VHW 6.6 kn); yaw rates of a yacht stay below 10 deg/s
    assert sorted(abs(s.r_radps) for s in ok)[int(0.99 * len(ok))] < 8 * DEG
    assert 2.0 < sum(s.u_mps for s in ok) / len(ok) < 4.0


def test_hemisphere_no_fix_then_fix():
    p, ms, _ = parse_file(REAL / "gpsd-hemi.log")
    c = p.counts
    assert c["no_fix"] > 100 and c["empty_field"] > 100  # empty HDT / GGA quality 0 at start
    assert c["ok:HDT"] >= 1 and c["ok:GGA"] >= 1
    assert all(math.isfinite(v) for m in ms for v in m.values)


def test_opencpn_public_feed_rudder_and_roll():
    p, ms, lines = parse_file(REAL / "opencpn-stupan.se-10112-tcp.log")
    rsa = [round(m.value / DEG, 6) for m in ms if m.kind == Kind.RUDDER]
    assert rsa[:3] == [-34.0, -36.0, -38.0]
    roll = [m for m in ms if m.kind == Kind.ROLL]
    assert roll[0].value == pytest.approx(-7.1 * DEG)
    assert p.counts["ignored:VDM"] == sum(ln.startswith("!AIVDM") for ln in lines)
    assert p.counts["no_start"] == sum(ln.startswith("#EC") for ln in lines)


def test_fixture_bg_quirks():
    p, ms, lines = parse_file(FIX / "bg_h5000_quirks.nmea")
    roll = [m.value for m in ms if m.kind == Kind.ROLL]
    assert roll[:3] == pytest.approx([-3.4 * DEG] * 3)  # "-3.-4", repeated 3 times
    pitch = [m.value for m in ms if m.kind == Kind.PITCH]
    assert pitch[0] == pytest.approx(-0.5 * DEG)          # "0.-5"
    rud = [m.value for m in ms if m.kind == Kind.RUDDER]
    assert rud[0] == pytest.approx(-12.3 * DEG)
    # the HDG without checksum follows one with: refused under checksum = "auto" (it could be
    # a truncated line), read with checksum = "optional"
    assert p.counts["no_checksum_rejected"] == 1 and p.counts["ok:HDG"] == 1
    lax, _, _ = parse_file(FIX / "bg_h5000_quirks.nmea", NmeaConfig(checksum="optional"))
    assert lax.counts["no_checksum"] == 1 and lax.counts["ok:HDG"] == 2
    hd = [m.value for m in ms if m.kind == Kind.HEADING]
    assert hd[-1] == pytest.approx(274.1 * DEG)           # lower-case hex "*2f"
    wind = [m.values[1] for m in ms if m.kind == Kind.WIND_REL]
    assert wind == pytest.approx([57.5 * DEG, -57.5 * DEG])
    assert p.counts.get("xdr_nothing_used", 0) == 0 and p.counts["ok:XDR"] == 4  # HEEL empty, TRIM used


def test_fixture_ship_bridge():
    p, ms, _ = parse_file(FIX / "ship_bridge.nmea")
    k = [(m.kind, m.index, m.values) for m in ms]
    assert (Kind.HEADING, 0, pytest.approx((123.45 * DEG,))) in k
    assert p.counts["status_invalid"] == 2  # THS mode V, RPM status V
    rud = [m for m in ms if m.kind == Kind.RUDDER]
    assert [m.index for m in rud] == [0, 1, 0]
    assert [m.value for m in rud] == pytest.approx([5.2 * DEG, 4.8 * DEG, -3.0 * DEG])
    rpm = [(m.index, m.value) for m in ms if m.kind == Kind.SHAFT_RPM]
    assert rpm == [(1, 95.5), (2, -94.0), (0, 720.0)]
    vbw = next(m for m in ms if m.kind == Kind.V_WATER_BODY)
    assert vbw.values == pytest.approx((12.34 * KNOT_MPS, -0.56 * KNOT_MPS))
    cur = next(m for m in ms if m.kind == Kind.CURRENT)
    assert math.degrees(math.atan2(cur.values[1], cur.values[0])) % 360 == pytest.approx(290.0)
    assert math.hypot(*cur.values) == pytest.approx(1.5 * KNOT_MPS)
    hrm = [m for m in ms if m.kind == Kind.ROLL]
    assert hrm[0].value == pytest.approx(-2.5 * DEG)
    assert any(m.kind == Kind.POSITION and m.source.endswith("GLL") for m in ms)
