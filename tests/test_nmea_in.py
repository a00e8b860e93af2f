"""NMEA 0183 parser: each sentence against values worked out by hand from the sentence
layouts (docs/protocols.md sec. 1.2), and the framing quirks."""

from __future__ import annotations

import math

import pytest

from companion.core.measurements import Kind
from companion.core.units import DEG, KNOT_MPS
from companion.formats.nmea_log import nmea_checksum
from companion.inputs.nmea import NmeaConfig, NmeaParser


def s(body: str) -> str:
    return f"${body}*{nmea_checksum(body)}"


def one(p, body, kind=None):
    ms = p.parse(s(body), 1.0)
    if kind is not None:
        ms = [m for m in ms if m.kind == kind]
    assert len(ms) == 1, ms
    return ms[0]


def test_headings():
    p = NmeaParser()
    assert one(p, "HEHDT,123.4,T").value == pytest.approx(123.4 * DEG)
    assert one(p, "GPHDT,360.0,T").value == pytest.approx(0.0)
    assert one(p, "HETHS,10.5,A").value == pytest.approx(10.5 * DEG)
    assert p.parse(s("HETHS,10.5,V"), 1.0) == [] and p.counts["status_invalid"] == 1
    # HDG: true = sensor + deviation (E+) + variation (E+)
    assert one(p, "HCHDG,100.0,2.0,W,5.0,E").value == pytest.approx(103.0 * DEG)
    assert one(p, "HCHDG,100.0,,,3.0,W").value == pytest.approx(97.0 * DEG)
    # HDM uses the last variation seen (3 W here) unless one is configured
    assert one(p, "HCHDM,100.0,M").value == pytest.approx(97.0 * DEG)
    q = NmeaParser(NmeaConfig(variation_deg=-1.5))
    assert one(q, "HCHDM,0.5,M").value == pytest.approx(359.0 * DEG)
    r = NmeaParser()
    assert r.parse(s("APHDM,218.6,M"), 0.0) == [] and r.counts["no_variation"] == 1


def test_rates_and_attitude():
    p = NmeaParser()
    assert one(p, "HEROT,-30.0,A").value == pytest.approx(-0.5 * DEG)  # deg/min -> rad/s
    assert p.parse(s("HEROT,-30.0,V"), 1.0) == []
    ms = p.parse(s("WIXDR,C,,C,WCHR,A,-0.2,D,PTCH,A,-7.1,D,ROLL"), 1.0)
    assert {m.kind: m.value for m in ms} == pytest.approx({Kind.PITCH: -0.2 * DEG, Kind.ROLL: -7.1 * DEG})
    assert one(p, "IIHRM,-2.5,14.2,4.1,3.9,A,6.0,5.5,120000,01,06").value == pytest.approx(-2.5 * DEG)
    m = one(p, "IIXDR,A,-3.9,D,RUDDER")
    assert m.kind == Kind.RUDDER and m.value == pytest.approx(-3.9 * DEG)


def test_rudders_orders_rpm():
    p = NmeaParser()
    ms = p.parse(s("AGRSA,5.2,A,4.8,A"), 1.0)
    assert [(m.index, round(m.value / DEG, 6)) for m in ms] == [(0, 5.2), (1, 4.8)]
    ms = p.parse(s("IIRSA,-34,A,,"), 1.0)  # real stupan.se line: single rudder, empty port
    assert [(m.index, round(m.value / DEG, 6)) for m in ms] == [(0, -34.0)]
    assert NmeaParser(NmeaConfig(rsa_scale=0.5)).parse(s("IIRSA,10,A,,"), 0.0)[0].value == pytest.approx(5 * DEG)
    ms = p.parse(s("AGROR,-10.0,A,,V,B"), 1.0)
    assert ms[0].kind == Kind.RUDDER_ORDER and ms[0].value == pytest.approx(-10 * DEG) and len(ms) == 1
    m = one(p, "ERRPM,S,2,-94.0,,A")
    assert (m.kind, m.index, m.value) == (Kind.SHAFT_RPM, 2, -94.0)
    q = NmeaParser(NmeaConfig(engine_to_shaft_ratio=4.0))
    m = one(q, "ERRPM,E,0,720.0,55.0,A")
    assert m.value == pytest.approx(180.0) and m.source.endswith(":E")
    assert p.parse(s("ERRPM,S,1,95.5,,V"), 1.0) == []


def test_gps_sentences():
    p = NmeaParser()
    ms = p.parse(s("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W"), 10.0)
    k = {m.kind: m for m in ms}
    assert k[Kind.POSITION].values == pytest.approx((48 + 7.038 / 60, 11 + 31.0 / 60))
    assert k[Kind.SOG_COG].values == pytest.approx((22.4 * KNOT_MPS, 84.4 * DEG))
    # 1994-03-23 12:35:19 UTC
    assert k[Kind.UTC].value == pytest.approx(764426119.0)
    ms = p.parse(s("GPGGA,123520,4807.038,S,01131.000,W,1,08,0.9,545.4,M,46.9,M,,"), 11.0)
    k = {m.kind: m for m in ms}
    assert k[Kind.POSITION].values == pytest.approx((-(48 + 7.038 / 60), -(11 + 31.0 / 60)))
    assert k[Kind.UTC].value == pytest.approx(764426120.0)  # date from the RMC before it
    assert p.parse(s("GPGGA,123520,4807.038,N,01131.000,E,6,08,0.9,545.4,M,46.9,M,,"), 11.0) == []
    assert p.parse(s("GPGGA,,,,,,0,,,,M,,M,,"), 11.0) == []
    assert one(p, "GPVTG,054.7,T,034.4,M,005.5,N,010.2,K").values == pytest.approx((5.5 * KNOT_MPS, 54.7 * DEG))
    assert one(p, "GPVTG,45.0,T,,M,,N,18.52,K,A").values == pytest.approx((10.0 * KNOT_MPS, 45 * DEG))
    assert p.parse(s("GPVTG,45.0,T,,M,1.0,N,1.85,K,N"), 1.0) == []  # mode N: not valid
    assert one(p, "GPGLL,4916.45,N,12311.12,W,225444,A").values == pytest.approx(
        (49 + 16.45 / 60, -(123 + 11.12 / 60)))
    assert p.parse(s("GPGLL,4916.45,N,12311.12,W,225444,V"), 1.0) == []
    assert one(p, "GPZDA,201530.00,04,07,2002,00,00").value == pytest.approx(1025813730.0)


def test_water_speed_current_wind():
    p = NmeaParser()
    ms = p.parse(s("VDVBW,12.34,-0.56,A,12.50,-0.40,A,-0.10,A,-0.05,A"), 1.0)
    k = {m.kind: m for m in ms}
    assert k[Kind.V_WATER_BODY].values == pytest.approx((12.34 * KNOT_MPS, -0.56 * KNOT_MPS))
    assert k[Kind.V_GROUND_BODY].values == pytest.approx((12.50 * KNOT_MPS, -0.40 * KNOT_MPS))
    ms = p.parse(s("VDVBW,12.34,-0.56,V,12.50,-0.40,A"), 1.0)
    assert [m.kind for m in ms] == [Kind.V_GROUND_BODY]
    assert one(p, "VDVHW,,T,,M,6.6,N,12.2,K").value == pytest.approx(6.6 * KNOT_MPS)
    assert one(p, "VDVHW,,T,,M,,N,36.0,K").value == pytest.approx(10.0)
    c = one(p, "VDVDR,290.0,T,286.0,M,1.50,N")
    d = 1.5 * KNOT_MPS
    assert c.values == pytest.approx((d * math.cos(290 * DEG), d * math.sin(290 * DEG)))
    w = one(p, "WIMWV,302.5,R,10.0,M,A")
    assert w.kind == Kind.WIND_REL and w.values == pytest.approx((10.0, -57.5 * DEG))
    assert one(p, "WIMWV,96.6,T,11.2,N,A").kind == Kind.WIND_TRUE
    assert p.parse(s("WIMWV,96.6,R,11.2,N,V"), 1.0) == []


def test_framing_quirks_and_counters():
    p = NmeaParser()
    assert one(p, "HEHDT,274.1,T").value == pytest.approx(274.1 * DEG)
    lower = "$HEHDT,274.1,T*2f"  # lower-case hex
    assert len(p.parse(lower, 0.0)) == 1
    # checksum = "auto": once this source sent HDT with a checksum, an HDT without is refused
    # (a truncated "$HEHDT,12" is not heading 12 deg); a sensor that never sends one is read
    assert p.parse("$HEHDT,12", 0.0) == [] and p.counts["no_checksum_rejected"] == 1
    assert len(p.parse("$HEHDT,274.1,T", 0.0, "nmea1")) == 1 and p.counts["no_checksum"] == 1
    lax = NmeaParser(NmeaConfig(checksum="optional"))
    assert len(lax.parse(lower, 0.0)) == 1 and len(lax.parse("$HEHDT,274.1,T", 0.0)) == 1
    assert p.parse("$HEHDT,274.1,T*2E", 0.0) == [] and p.counts["bad_checksum"] == 1
    assert len(p.parse(b"\\c:1700000000000*6F\\$HEHDT,10.0,T*1E\r\n", 0.0)) == 1
    heel = p.parse(s("IIXDR,A,-3.-4,D,HEEL,A,0.-5,D,TRIM"), 0.0)
    assert [round(m.value / DEG, 6) for m in heel] == [-3.4, -0.5]
    assert p.parse("!AIVDM,1,1,,B,14WO<J002hPjOjdQ2q3<P9wN0@LI,0*57", 0.0) == []
    assert p.parse(s("GPGSV,2,1,8,13,11,262,37"), 0.0) == [] and p.counts["ignored:GSV"] == 1
    assert p.parse("garbage\x00\xff", 0.0) == [] and p.counts["no_start"] == 1
    assert p.parse(s("HEHDT,inf,T"), 0.0) == [] and p.counts["non_finite"] == 1
    assert p.parse(s("HEHDT,1e400,T"), 0.0) == []
    assert p.parse(s("HEHDT,,T"), 0.0) == [] and p.counts["empty_field"] == 1
    assert p.parse(s("IIXDR,A,120.0,D,ROLL"), 0.0) == [] and p.counts["out_of_range"] == 1
    assert p.parse(b"", 0.0) == [] and p.counts["empty"] == 1
    assert p.parse(s("PFEC,AIcmd,0,35"), 0.0) == [] and p.counts["ignored:proprietary"] == 1
    # short checksum seen in the wild ("*5" for "*05")
    body = "IIXDR,P,1.016,B,BAROMETER,A,-0.200,,ROLL,A,10.400,,PTCH,"
    cs = nmea_checksum(body)
    if cs.startswith("0"):
        assert p.parse(f"${body}*{cs[1]}", 0.0) is not None
    strict = NmeaParser(NmeaConfig(checksum="required"))
    assert strict.parse("$HEHDT,274.1,T", 0.0) == [] and strict.counts["no_checksum_rejected"] == 1


def test_measurements_carry_time_source_and_any_talker():
    p = NmeaParser()
    for talker in ("HE", "GP", "IN", "AP", "II"):
        m = p.parse(s(f"{talker}HDT,45.0,T"), 12.5, source="nmea3")[0]
        assert (m.t_s, m.source) == (12.5, "nmea3:HDT")
