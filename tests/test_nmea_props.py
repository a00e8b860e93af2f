"""Property tests on the NMEA parser: it never raises, every line has exactly one counted
outcome, and every measurement it returns is finite and in range."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.measurements import Kind
from companion.formats.nmea_log import nmea_checksum
from companion.inputs.nmea import ANNOTATIONS, NmeaParser

TYPES = ["HDT", "THS", "HDG", "HDM", "ROT", "XDR", "HRM", "RSA", "ROR", "RPM", "GGA", "RMC",
         "VTG", "GLL", "VBW", "VHW", "VDR", "MWV", "ZDA", "GSV", "XYZ"]
field = st.one_of(
    st.sampled_from(["", "A", "V", "N", "S", "E", "W", "T", "M", "R", "K", "D", "ROLL", "HEEL",
                     "RUDDER", "PTCH", "-3.-4", "0.-5", "nan", "inf", "-inf", "1e999", "360.0",
                     "4807.038", "01131.000", "230394", "123519", "1", "2", "6", "0"]),
    st.floats(allow_nan=True, allow_infinity=True).map(lambda x: f"{x:.3f}" if math.isfinite(x) else str(x)),
    st.integers(-100000, 100000).map(str),
    st.text(max_size=8),
)


@st.composite
def sentences(draw):
    typ = draw(st.sampled_from(TYPES))
    talker = draw(st.sampled_from(["GP", "HE", "II", "AP", "IN", "SD", "xx"]))
    body = talker + typ + "," + ",".join(draw(st.lists(field, max_size=14)))
    mode = draw(st.integers(0, 3))
    if mode == 0:
        return f"${body}*{nmea_checksum(body)}"
    if mode == 1:
        return f"${body}"
    if mode == 2:
        return f"${body}*{nmea_checksum(body).lower()}"
    return f"\\c:1700000000000*6F\\${body}*{nmea_checksum(body)}"


def _check(p: NmeaParser, lines, ms):
    c = p.counts
    outcomes = sum(v for k, v in c.items() if k not in ANNOTATIONS)
    assert outcomes == c.get("lines", 0) == lines
    assert c.get("measurements", 0) == len(ms)
    for m in ms:
        assert all(math.isfinite(v) for v in m.values)
        if m.kind == Kind.HEADING:
            assert 0.0 <= m.value < 2 * math.pi
        if m.kind in (Kind.ROLL, Kind.PITCH, Kind.RUDDER, Kind.RUDDER_ORDER):
            assert abs(m.value) <= math.pi / 2
        if m.kind == Kind.POSITION:
            assert abs(m.values[0]) <= 90 and abs(m.values[1]) <= 180


@settings(max_examples=250, deadline=None)
@given(st.lists(sentences(), min_size=1, max_size=20))
def test_structured_sentences_never_raise_and_counts_add_up(lines):
    p = NmeaParser()
    ms = []
    for i, line in enumerate(lines):
        ms.extend(p.parse(line, float(i)))
    _check(p, len(lines), ms)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=120), st.text(max_size=120)), min_size=1, max_size=10))
def test_arbitrary_bytes_never_raise(lines):
    p = NmeaParser()
    ms = []
    for line in lines:
        ms.extend(p.parse(line, 0.0))
    _check(p, len(lines), ms)
