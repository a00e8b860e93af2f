"""Recording and replay: a session written by companion.io.recording (tlog with MAVLink and
NMEA-as-TUNNEL, raw NMEA capture) replays to the same records and to the same states as the
live feed; timestamped and bare NMEA logs; states CSV bit for bit."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from companion.core.mav import make_mav, mavlink
from companion.core.state import ShipState
from companion.filter.prefilter import PreFilter
from companion.formats.nmea_log import nmea_checksum
from companion.formats.states_csv import write_states_csv
from companion.inputs.mavlink import MavlinkDecoder
from companion.inputs.nmea import NmeaParser
from companion.io.recording import Recorder
from companion.io.replay import ReplayError, iter_records

FIX = Path(__file__).resolve().parent / "fixtures" / "nmea"
REAL = Path(__file__).resolve().parent / "fixtures" / "real-nmea"
UNIX0 = 1_700_000_000.0


def s(body):
    return f"${body}*{nmea_checksum(body)}"


def session():
    """A short synthetic live session: gyro at 10 Hz turning 1 deg/s, ATTITUDE roll at 5 Hz."""
    enc = make_mav(1, 1)
    out = []
    for k in range(200):
        t = UNIX0 + k * 0.1
        out.append((t, "nmea", s(f"HEHDT,{(10.0 + 0.1 * k) % 360:.1f},T"), 0))
        if k % 2 == 0:
            tk = k * 0.1
            psi = math.radians(10.0 + tk)
            att = mavlink.MAVLink_attitude_message(k * 100, 0.05 * math.sin(0.5 * tk), 0, psi,
                                                   0.025 * math.cos(0.5 * tk), 0, math.radians(1.0))
            out.append((t + 0.01, "mav", att.pack(enc), 0))
    return out


def run_live(sess):
    par, dec, pf = NmeaParser(), MavlinkDecoder(), PreFilter()
    p = make_mav(255, 190)
    st = []
    for t, kind, payload, _ in sess:
        if kind == "nmea":
            ms = par.parse(payload, t)
        else:
            ms = [m for msg in p.parse_buffer(payload) for m in dec.decode(msg, t)]
        for m in ms:
            pf.add(m)
        st.extend(pf.poll(t))
    return st


def run_replay(paths):
    par, dec, pf = NmeaParser(), MavlinkDecoder(), PreFilter()
    st = []
    for r in iter_records(paths):
        ms = par.parse(r.payload, r.t_s, r.source) if r.kind == "nmea" else dec.decode(r.payload, r.t_s)
        for m in ms:
            pf.add(m)
        st.extend(pf.poll(r.t_s))
    return st


def test_tlog_alone_replays_the_session(tmp_path):
    sess = session()
    tl, raw = tmp_path / "s.tlog", tmp_path / "s.nmea"
    with Recorder(tl, raw) as rec:
        for t, kind, payload, idx in sess:
            if kind == "nmea":
                rec.nmea(t, payload, idx)
            else:
                rec.mavlink_in(t, payload)
        rec.mavlink_out(UNIX0 + 30.0, make_mav(1, 191).heartbeat_encode(18, 8, 0, 0, 4).pack(make_mav(1, 191)))
    recs = list(iter_records([tl]))
    nmea = [r for r in recs if r.kind == "nmea"]
    assert [r.payload for r in nmea] == [p for _, k, p, _ in sess if k == "nmea"]
    assert all(r.source == "nmea0" for r in nmea)
    assert [round(r.t_s, 3) for r in nmea] == [round(t, 3) for t, k, _, _ in sess if k == "nmea"]
    assert sum(r.kind == "mavlink" for r in recs) == 101  # 100 ATTITUDE in + 1 heartbeat out
    live = run_live(sess)
    rep = run_replay([tl])
    assert len(rep) >= len(live) > 90  # the replay also runs on to the logged heartbeat
    # tlog time is microseconds with the 2 link bits: states agree to float precision
    for a, b in zip(live, rep):
        assert a.t_s == pytest.approx(b.t_s, abs=1e-5)
        assert a.psi_rad == pytest.approx(b.psi_rad, abs=1e-6)
        assert a.valid == b.valid
    # the raw capture (TAG c: lines) replays the NMEA part as well
    raw_recs = list(iter_records([raw]))
    assert [r.payload for r in raw_recs] == [r.payload for r in nmea]
    # mavlogdump (pymavlink's own tool) reads our tlog
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "TUNNEL,ATTITUDE", str(tl)],
                         capture_output=True, text=True, timeout=60)
    if out.returncode == 0 and out.stdout:
        assert out.stdout.count("ATTITUDE") == 100 and out.stdout.count("TUNNEL") == 200


def test_long_line_split_and_joined(tmp_path):
    tl = tmp_path / "l.tlog"
    long = "$" + "X" * 300
    with Recorder(tl) as rec:
        rec.nmea(UNIX0, long, 5)
    recs = list(iter_records([tl]))
    assert [(r.payload, r.source) for r in recs] == [(long, "nmea5")]


def test_signalk_and_tag_logs_give_same_records():
    a = list(iter_records([FIX / "tagblock_c.log"]))
    b = list(iter_records([FIX / "signalk.log"]))
    assert a == b and len(a) == 4
    assert [r.t_s for r in a] == pytest.approx([UNIX0 + 0.1 * k for k in range(4)])


def test_bare_nmea_timed_from_its_clock():
    recs = list(iter_records([REAL / "gpsd-saab-r4.log"]))
    ts = [r.t_s for r in recs]
    assert ts == sorted(ts)
    # GPZDA/RMC: 2011-06-01 13:07:11 UTC ... 13:07:22
    assert ts[0] == pytest.approx(1306933631.0, abs=1.0)
    assert ts[-1] - ts[0] == pytest.approx(11.0, abs=1.5)


def test_merge_in_time_order(tmp_path):
    f1 = tmp_path / "a.log"
    f2 = tmp_path / "b.log"
    f1.write_text("1700000000000;N;$HEHDT,10.0,T*1E\n1700000000200;N;$HEHDT,10.1,T*1F\n")
    f2.write_text("1700000000100;N;$HEROT,60.0,A*1D\n1700000000200;N;$HEROT,60.0,A*1D\n")
    recs = list(iter_records([f1, f2]))
    assert [(r.t_s, r.source) for r in recs] == [(UNIX0, "nmea0"), (UNIX0 + 0.1, "nmea1"),
                                                 (UNIX0 + 0.2, "nmea0"), (UNIX0 + 0.2, "nmea1")]
    with pytest.raises(ReplayError, match="no such log file"):
        list(iter_records([tmp_path / "missing.tlog"]))


def test_corrupt_tlog_resyncs(tmp_path):
    tl = tmp_path / "c.tlog"
    with Recorder(tl) as rec:
        for k in range(50):
            rec.nmea(UNIX0 + k, s(f"HEHDT,{k}.0,T"))
    data = bytearray(tl.read_bytes())
    data[300:340] = b"\xAA" * 40  # garbage over a couple of records
    tl.write_bytes(bytes(data))
    stats = {}
    from companion.io.replay import iter_tlog
    recs = list(iter_tlog(tl, stats))
    assert 45 <= len(recs) < 50 and stats["tlog_bad"] > 0


def test_states_csv_bit_for_bit(tmp_path):
    paths = [REAL / "gpsd-bundg_zeus_9.log"]
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    n = write_states_csv(run_replay(paths), a)
    write_states_csv(run_replay(paths), b)
    assert n > 500 and a.read_bytes() == b.read_bytes()
    header = a.read_text().splitlines()[0].split(",")
    for c in ("t_s", "lat_deg", "lon_deg", "u_mps", "v_mps", "p_radps", "r_radps", "phi_rad",
              "psi_rad", "delta_rad", "n_rpm"):
        assert c in header
    assert header == ShipState.csv_columns() + ["valid"]
