"""Edges of the links: a stray HEARTBEAT cannot take the companion away from its autopilot,
MAVLink 2 signing, UDP receive losses counted exactly (and none at 10k sentences/s), a silent
autopilot told about, replay of a non-log and of a damaged tlog."""

from __future__ import annotations

import logging
import socket
import time
from pathlib import Path

import pytest

from companion.app.cli import main
from companion.app.config import Config
from companion.app.live import LiveSession, StatusLine
from companion.core.mav import load_signing_key, make_mav, mavlink, setup_signing
from companion.engine.pipeline import Pipeline
from companion.engine.sinks import Sinks
from companion.inputs.mavlink import MavlinkDecoder
from companion.io.framing import MavlinkFramer
from companion.io.readers import open_input
from companion.io.recording import Recorder
from companion.io.replay import iter_tlog

KEY = bytes(range(32))


def _hb(enc):
    return mavlink.MAVLink_heartbeat_message(11, 3, 0, 0, 4, 3).pack(enc)  # surface boat, ArduPilot


def _att(enc, k):
    return mavlink.MAVLink_attitude_message(k * 100, 0.01, 0.0, 0.5, 0.0, 0.0, 0.01).pack(enc)


def _decode(dec, packets, t0=0.0):
    rx = make_mav(255, 190)
    out = []
    for k, p in enumerate(packets):
        for m in rx.parse_buffer(p) or []:
            out += dec.decode(m, t0 + 0.1 * k)
    return out


def test_stray_heartbeat_cannot_hijack_the_vehicle(caplog):
    stray, ap = make_mav(42, 1), make_mav(1, 1)
    dec = MavlinkDecoder()
    pkts = [_hb(stray) for _ in range(5)]                      # sysid 42 speaks first
    pkts += [_hb(ap)] + [_att(ap, k) for k in range(40)]       # the real autopilot streams
    with caplog.at_level(logging.WARNING, logger="companion.mavlink_in"):
        ms = _decode(dec, pkts)
    assert dec.vehicle["sysid"] == 1
    assert len(ms) >= 5 * 25  # its attitude is used (all but the first few)
    text = caplog.text
    assert "several vehicles" in text and "following vehicle sysid 1" in text
    # mavlink_in.vehicle_sysid pins the vehicle: no switching away from it
    cfg = Config()
    cfg.mavlink_in.vehicle_sysid = 42
    pipe = Pipeline(cfg)
    _decode(pipe.mavlink, pkts)
    assert pipe.mavlink.vehicle["sysid"] == 42


def test_signing_accepts_good_and_refuses_bad_or_missing_signatures():
    # (pymavlink records a stream's timestamp before checking its signature, so the forger
    # here is another component: a same-stream forgery would also block the real sender)
    signed, wrong, plain = make_mav(1, 1), make_mav(1, 2), make_mav(1, 1)
    setup_signing(signed, KEY)
    setup_signing(wrong, bytes(32))
    data = _hb(signed) + _hb(wrong) + _hb(plain) + _att(signed, 1)
    fr = MavlinkFramer(signing_key=KEY)
    assert [m.get_type() for m in fr.feed(data)] == ["HEARTBEAT", "ATTITUDE"]
    assert fr.signing_rejected == 2
    lenient = MavlinkFramer(signing_key=KEY, allow_unsigned=True)
    assert len(lenient.feed(_hb(plain))) == 1
    # what the companion sends is signed with the key (incompat flag bit 0, 13-byte signature)
    cfg = Config()
    sinks = Sinks(cfg.outputs, sysid=1, signing_key=KEY)
    hb = sinks.heartbeat()
    assert hb[0] == 0xFD and hb[2] & 1 and len(hb) == 12 + hb[1] + 13
    assert len(MavlinkFramer(signing_key=KEY).feed(hb)) == 1
    assert MavlinkFramer(signing_key=bytes(32)).feed(hb) == []


def test_signing_key_file(tmp_path):
    hexf = tmp_path / "k.hex"
    hexf.write_text(KEY.hex() + "\n")
    assert load_signing_key(str(hexf)) == KEY
    pas = tmp_path / "k.txt"
    pas.write_text("correct horse\n")
    import hashlib
    assert load_signing_key(str(pas)) == hashlib.sha256(b"correct horse").digest()
    with pytest.raises(ValueError, match="cannot read the signing key file"):
        load_signing_key(str(tmp_path / "missing"))


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _flood(link, port, n, rate_hz=None):
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    line = b"$HEHDT,123.4,T*2B\r\n"
    t0 = time.perf_counter()
    k = 0
    while k < n:
        due = n if rate_hz is None else int((time.perf_counter() - t0) * rate_hz) + 1
        while k < min(due, n):
            tx.sendto(line, ("127.0.0.1", port))
            k += 1
        if rate_hz is not None:
            time.sleep(0.001)
    time.sleep(0.2)
    # the kernel stamps its drop count on the next datagram it queues: one more, after the burst
    tx.sendto(line, ("127.0.0.1", port))
    n += 1
    got = 0
    t_end = time.monotonic() + 5.0
    while time.monotonic() < t_end and got + link.transport.rx_dropped < n:
        got += len(link.drain())
        time.sleep(0.05)
    tx.close()
    return got + len(link.drain())


def test_udp_losses_are_counted_and_10k_per_s_is_lossless():
    port = _udp_port()
    link = open_input(f"udpin:127.0.0.1:{port}")
    try:
        got = _flood(link, port, 10_000, rate_hz=10_000)     # one second at 10k sentences/s
        assert (got, link.transport.rx_dropped) == (10_001, 0)
        if link.transport._ovfl:  # Linux: the kernel's drop counter
            n = 40_000
            got2 = _flood(link, port, n)                     # a burst far over what fits
            assert got2 + link.transport.rx_dropped == n + 1  # every datagram accounted for
    finally:
        link.stop()


class _SilentLink:
    name, url, connected, last_rx_s = "mav", "tcp:127.0.0.1:5762", True, None


class _Links:
    autopilot = object()

    def __init__(self):
        self.inputs = [_SilentLink()]
        self.sent = []

    def wait(self, timeout_s):
        return []

    def send_autopilot(self, pkt):
        self.sent.append(pkt)

    def send_outputs(self, pkt):
        pass

    def send_nmea(self, lines):
        pass

    def losses(self):
        return {"rx_dropped": 7}


def test_an_autopilot_that_connects_and_never_sends_is_told_once(tmp_path, caplog):
    cfg = Config()
    clock = [1000.0]
    links = _Links()
    rec = Recorder(tmp_path / "s.tlog")
    session = LiveSession(cfg, Pipeline(cfg), links, Sinks(cfg.outputs), rec, tmp_path / "m.json",
                          StatusLine(quiet=True), clock=lambda: clock[0])
    with caplog.at_level(logging.WARNING, logger="companion"):
        for _ in range(30):
            clock[0] += 1.0
            session.step()
    rec.close()
    rx = make_mav(255, 190)
    texts = [m.text for p in links.sent for m in rx.parse_buffer(p) or [] if m.get_type() == "STATUSTEXT"]
    assert sum("silent" in t for t in texts) == 1 and "connected but silent" in caplog.text
    assert any("rx_dropped 7" in t for t in texts)  # losses told too
    logged = [r.payload for r in iter_tlog(tmp_path / "s.tlog") if r.kind == "mavlink"
              and r.payload.get_type() == "STATUSTEXT"]
    assert len(logged) == len(texts)  # ... and kept in the tlog


def test_replay_of_a_non_log_and_of_a_damaged_tlog(tmp_path, capsys):
    junk = tmp_path / "photo.bin"
    junk.write_bytes(bytes((k * 37 + 11) % 256 for k in range(5000)))
    assert main(["replay", str(junk)]) == 2
    err = capsys.readouterr().err.strip()
    assert "is not a log" in err and "\n" not in err
    tl = tmp_path / "d.tlog"
    with Recorder(tl) as rec:
        for k in range(2000):
            rec.nmea(1.7e9 + 0.1 * k, f"$HEHDT,{k % 360}.0,T")
    data = bytearray(tl.read_bytes())
    data[20_000:20_100] = b"\xAA" * 100
    tl.write_bytes(bytes(data))
    stats: dict = {}
    n = sum(1 for _ in iter_tlog(tl, stats))
    assert 1990 <= n < 2000 and stats["tlog_bad"] >= 100
    assert main(["replay", str(tl), "--quiet"]) == 0
    assert "corrupt tlog bytes skipped" in capsys.readouterr().err


def test_tlog_replay_streams(tmp_path):
    import tracemalloc
    tl = tmp_path / "big.tlog"
    with Recorder(tl) as rec:
        for k in range(6000):
            rec.nmea(1.7e9 + 0.1 * k, f"$HEHDT,{k % 360}.0,T")
    size = Path(tl).stat().st_size
    tracemalloc.start()
    n = sum(1 for _ in iter_tlog(tl))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert n == 6000
    assert peak < size / 3, (peak, size)  # not read whole


class _OneBatch(_Links):
    def __init__(self, batch):
        super().__init__()
        self.inputs = []
        self.batch = batch

    def wait(self, timeout_s):
        out, self.batch = self.batch, []
        return out


def test_rate_requests_go_to_the_vehicle_whatever_links_sysid_is(tmp_path):
    from companion.app.live_links import Input
    for sysid_cfg in (0, 7):
        cfg = Config()
        cfg.links.sysid = sysid_cfg
        ap = make_mav(7, 1)
        rx = make_mav(255, 190)
        msgs = [m for p in (_hb(ap), _att(ap, 1)) for m in rx.parse_buffer(p)]
        links = _OneBatch([Input(1000.0 + k, "mavlink", 0, m) for k, m in enumerate(msgs)])
        session = LiveSession(cfg, Pipeline(cfg), links, Sinks(cfg.outputs, sysid=sysid_cfg or 1),
                              Recorder(None), tmp_path / "m.json", StatusLine(quiet=True), clock=lambda: 1000.0)
        session.step()
        session.step()
        sent = [m for p in links.sent for m in rx.parse_buffer(p) or []]
        req = [m for m in sent if m.get_type() == "COMMAND_LONG"
               and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
        assert len(req) >= 5 and all(m.target_system == 7 for m in req)
        assert all(m.get_srcSystem() == 7 for m in sent)  # spoken as the vehicle's onboard computer
