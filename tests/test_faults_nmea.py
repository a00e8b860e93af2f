"""Lenient only where it is safe: checksums become required per source and sentence type once
seen (a truncated "$HEHDT,12" is not heading 12 deg), and no stored field (magnetic
variation, date) can take a value that poisons every later sentence."""

import pytest

from companion.core.measurements import Kind
from companion.core.units import DEG
from companion.formats.nmea_log import nmea_checksum
from companion.inputs.nmea import NmeaConfig, NmeaParser


def cs(body: str) -> str:
    return f"${body}*{nmea_checksum(body)}"


def headings(p, lines, source="nmea0"):
    out = []
    for ln in lines:
        out += [m.value / DEG for m in p.parse(ln, 0.0, source) if m.kind == Kind.HEADING]
    return out


def test_a_truncated_heading_from_a_checksumming_gyro_is_refused():
    p = NmeaParser()
    assert headings(p, [cs("HEHDT,123.4,T"), "$HEHDT,12"]) == pytest.approx([123.4])
    assert p.counts["no_checksum_rejected"] == 1
    # another source that never sends checksums is still read (old sensors)
    assert headings(p, ["$HEHDT,45.0,T"], "nmea1") == pytest.approx([45.0])
    # required: every line needs one; optional: the old lenient behaviour
    assert headings(NmeaParser(NmeaConfig(checksum="required")), ["$HEHDT,45.0,T"]) == []
    assert headings(NmeaParser(NmeaConfig(checksum="optional")), [cs("HEHDT,1.0,T"), "$HEHDT,12"]) == \
        pytest.approx([1.0, 12.0])


def test_an_absurd_magnetic_variation_is_refused_and_does_not_poison_later_hdm():
    p = NmeaParser()
    rmc_ok = cs("GPRMC,094736,A,5251.0094,N,00518.8172,E,5.6,228.9,200818,1.3,E,A")
    rmc_bad = cs("GPRMC,094737,A,5251.0094,N,00518.8172,E,5.6,228.9,200818,1e308,E,A")
    hdm = cs("HCHDM,100.0,M")
    hdg_bad = cs("HCHDG,100.0,0.0,E,1e308,E")
    got = headings(p, [rmc_ok, hdm, rmc_bad, hdm, hdg_bad, hdm])
    assert got == pytest.approx([101.3, 101.3, 101.3])
    assert p.counts["out_of_range"] == 2


def test_a_garbage_date_is_not_stored():
    p = NmeaParser()
    p.parse(cs("GPZDA,120000.00,15,12,2026,00,00"), 0.0)
    good = p._date_unix_s
    assert p.parse(cs("GPZDA,120000.00,15,12,99999,00,00"), 0.0) == []
    p.parse(cs("GPRMC,094736,A,5251.0094,N,00518.8172,E,5.6,228.9,451318,1.3,E,A"), 0.0)
    assert p._date_unix_s == good


def test_the_checksum_setting_is_validated():
    with pytest.raises(ValueError, match="nmea_in.checksum"):
        NmeaConfig(checksum="sometimes")
