"""What keeps the companion lean (bench/budget.py), each against an independent reference: the
tlog reader (companion.formats.tlog.TlogReader, companion.io.replay.iter_tlog) against
pymavlink's own mavlogfile (the same messages, stamps and links on MAVLink 1, MAVLink 2 and
signed packets; corrupt bytes and a cut-off tail skipped and counted); the imports a run leaves
out (pymavlink's "all" dialects, scipy); the pre-filter's chi2 gates and the snapshot's matrix
logarithm against scipy (docs/protocols.md sec. 3, docs/design.md sec. 5)."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.core.mav import make_mav, mavlink, mavutil, setup_signing
from companion.formats.tlog import TlogReader, TlogWriter
from companion.io.replay import iter_tlog

T0 = 1_700_000_000.0


def _write(path: Path, n: int = 300) -> list[bytes]:
    """n records: MAVLink 2 ATTITUDE and HEARTBEAT, MAVLink 1 and signed SYSTEM_TIME, links 0-3."""
    v2 = make_mav(1, 1)
    v1 = make_mav(1, 1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    signed = make_mav(1, 1)
    setup_signing(signed, bytes(range(32)))
    pkts = []
    with TlogWriter(path) as w:
        for k in range(n):
            kind = k % 4
            if kind == 0:
                buf = mavlink.MAVLink_attitude_message(k, 0.01 * k, -0.02, 1.5, 0.0, 0.0, 0.001 * k).pack(v2)
            elif kind == 1:
                buf = mavlink.MAVLink_heartbeat_message(11, 3, 0, 0, 4, 3).pack(v2)
            elif kind == 2:
                buf = mavlink.MAVLink_system_time_message(k, k * 100).pack(v1, force_mavlink1=True)
            else:
                buf = mavlink.MAVLink_system_time_message(k, k * 100).pack(signed)
            w.write_packet(T0 + 0.1 * k, buf, link=k % 4)
            pkts.append(bytes(buf))
    return pkts


def _mavlogfile(path: Path) -> list[tuple[float, int, bytes]]:
    m = mavutil.mavlogfile(str(path), robust_parsing=True)
    out = []
    while (msg := m.recv_msg()) is not None:
        if msg.get_type() != "BAD_DATA":
            out.append((msg._timestamp, msg._link, bytes(msg.get_msgbuf())))
    m.close()
    return out


def test_reader_gives_what_mavlogfile_gives(tmp_path):
    tl = tmp_path / "a.tlog"
    pkts = _write(tl)
    with open(tl, "rb") as fh:
        reader = TlogReader(fh, make_mav(255, 0).decode, chunk=1000)   # records across chunk ends
        ours = [(usec * 1e-6, usec & 3, bytes(m.get_msgbuf())) for usec, m in reader]
    assert reader.bad_bytes == 0
    assert ours == _mavlogfile(tl)
    assert [p for _, _, p in ours] == pkts
    stats: dict = {}
    recs = list(iter_tlog(tl, stats))
    assert stats["tlog_bad"] == 0 and len(recs) == len(pkts)
    assert [r.payload._link for r in recs] == [k % 4 for k in range(len(pkts))]
    assert recs[5].t_s == (int(round((T0 + 0.5) * 1e6)) & ~3) / 1e6
    assert abs(recs[5].payload._timestamp - recs[5].t_s - 1e-6) < 1e-7   # link 1 in the low bits


def test_corrupt_bytes_and_a_cut_tail_are_skipped_and_counted(tmp_path):
    tl = tmp_path / "c.tlog"
    pkts = _write(tl)
    data = bytearray(tl.read_bytes())
    data[5000:5080] = b"\xFD" * 80          # magic bytes that decode to nothing
    data[9000] ^= 0xFF                      # one flipped bit of a record: its CRC fails
    data = data[:-7]                        # the last record cut off
    tl.write_bytes(bytes(data))
    reader = TlogReader(io.BytesIO(bytes(data)), make_mav(255, 0).decode)
    got = [bytes(m.get_msgbuf()) for _, m in reader]
    assert len(pkts) - 6 <= len(got) < len(pkts) - 1
    it = iter(pkts)
    assert all(any(g == p for p in it) for g in got)    # a subsequence: in order, nothing invented
    assert reader.bad_bytes == len(data) - reader.good_bytes >= 80 + 7
    stats: dict = {}
    assert len(list(iter_tlog(tl, stats))) == len(got) and stats["tlog_bad"] == reader.bad_bytes


def test_companion_imports_leave_out_the_all_dialects_and_scipy():
    code = ("import sys, companion.app.cli, companion.app.live, companion.app.replay_run;"
            "bad = [m for m in sys.modules if m.startswith(('scipy', 'pymavlink.dialects.v10.all',"
            " 'pymavlink.dialects.v20.all'))]; print(bad);"
            "import pymavlink.dialects.v10.all as a; print(hasattr(a, 'MAVLink'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["[]", "True"], out.stdout   # left out, yet importable on request


def test_chi2_gate_quantiles_are_scipys():
    """The pre-filter's chi2 gates in closed form (no scipy.special at run time) against
    scipy.stats.chi2.ppf."""
    from scipy.stats import chi2

    from companion.filter.prefilter import _chi2_ppf

    for p in (0.5, 0.9, 0.99, 0.999, 0.9999, 0.99999, 0.999999):
        for dof in (1, 2):
            assert abs(_chi2_ppf(p, dof) / chi2.ppf(p, dof) - 1.0) < 1e-13, (p, dof)


def test_real_logm_is_scipys_logm_defective_or_not():
    """The snapshot's fallback matrix logarithm (numpy only) against scipy.linalg.logm: nearly
    identity, large, rotating and defective (a young model's Jordan block) matrices; no real
    logarithm (a negative real eigenvalue) raises."""
    from scipy.linalg import logm

    from companion.ident.linear import continuous_from_discrete, real_logm

    rng = np.random.default_rng(0)
    for _ in range(40):
        n = int(rng.integers(2, 7))
        rot = np.eye(n)
        th = rng.uniform(0.0, 3.0)
        rot[:2, :2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
        a = rng.normal(size=(n, n))
        for m in (np.eye(n) + 0.01 * rng.normal(size=(n, n)), a @ a.T + 0.1 * np.eye(n), 1.1 * rot,
                  np.eye(n) + np.diag(0.01 * rng.normal(size=n - 1), 1)):
            want = np.real(logm(m))
            np.testing.assert_allclose(real_logm(m), want, rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()))
    with pytest.raises(ValueError):
        real_logm(np.diag([-1.0, 2.0]))
    F = np.array([[1.0, 0.008], [0.0, 1.0]])          # defective: eig cannot, the logarithm can
    A, B, _ = continuous_from_discrete(F, np.array([0.0, 0.004]), np.zeros(2), 0.008)
    np.testing.assert_allclose(A, [[0.0, 1.0], [0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(B, [-0.002, 0.5], atol=1e-12)   # (I - A tau / 2) G / tau, A tau nilpotent
