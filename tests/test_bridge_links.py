"""Transports: UDP out, TCP server with clients that come, stall and go, serial via a socat
pty pair, and bad URLs giving one-line errors."""

import argparse
import re
import shutil
import socket
import subprocess
import time

import pynmea2
import pytest

import companion.formats.nmea_types  # noqa: F401  (THS, HRM, ROR)
from companion.io.links import TcpServer, UdpOut, UrlError, open_link, parse_url
from sim_bridge.io.bridge import Bridge, add_bridge_arguments, run_bridge
from sim_bridge.io.nmea_out import NmeaRenderer
from sim_bridge.io.sensors import SensorConfig, SensorSuite
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def _nmea_bridge():
    sim = Simulator(SimConfig(step_s=0.1), get_scenario("zigzag20"))
    return Bridge(sim, SensorSuite(SensorConfig(noise=False)), NmeaRenderer())


def test_parse_url_defaults_and_errors():
    assert parse_url("udpout:10.0.0.2", default_port=10110).port == 10110
    assert parse_url("udpout:127.0.0.1:14550", default_port=1).port == 14550
    u = parse_url("serial:/dev/ttyUSB0:4800")
    assert (u.scheme, u.path, u.baud) == ("serial", "/dev/ttyUSB0", 4800)
    for bad in ("10110", "tcp-in:1:2", "udpout:host:notaport"):
        with pytest.raises(UrlError, match="type udpout:HOST:PORT"):
            parse_url(bad)


def test_udp_out_reaches_a_listener():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    link = UdpOut("127.0.0.1", rx.getsockname()[1])
    b = _nmea_bridge()
    sent = 0
    for _ in range(20):
        for o in b.step():
            link.send(o.data)
            sent += 1
    got = 0
    while got < sent:
        d = rx.recv(2048)
        pynmea2.parse(d.decode().strip(), check=True)
        got += 1
    assert got == sent > 50
    link.close()
    rx.close()


def test_udp_out_with_nobody_listening_never_raises():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    link = UdpOut("127.0.0.1", port)
    for _ in range(50):
        link.send(b"$HEHDT,1.0,T*00\r\n")
        link.read()
    link.close()


def test_tcp_server_survives_stalled_and_vanished_clients():
    srv = TcpServer("127.0.0.1", 0, max_backlog=4096)
    good = socket.create_connection(("127.0.0.1", srv.port), timeout=2.0)
    stall = socket.socket()
    stall.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stall.connect(("127.0.0.1", srv.port))  # never reads
    gone = socket.create_connection(("127.0.0.1", srv.port), timeout=2.0)
    b = _nmea_bridge()
    srv.poll()
    assert len(srv.clients) == 3
    gone.close()
    buf = b""
    t0 = time.monotonic()
    n_out = 0
    for _ in range(3000):  # 300 s of sentences, ~10 MB to the stalled client
        srv.poll()
        for o in b.step():
            srv.send(o.data)
            n_out += 1
        srv.read()
        good.setblocking(False)
        try:
            while True:
                d = good.recv(65536)
                if not d:
                    break
                buf += d
        except BlockingIOError:
            pass
    elapsed = time.monotonic() - t0
    assert elapsed < 20.0  # no stall: it would block forever on the stalled socket
    assert srv.disconnected >= 1
    good.settimeout(2.0)
    deadline = time.monotonic() + 5
    while buf.count(b"\n") < n_out and time.monotonic() < deadline:
        srv.poll()
        try:
            buf += good.recv(65536)
        except TimeoutError:
            break
    lines = buf.decode().splitlines()
    assert len(lines) == n_out  # the reading client lost nothing
    for ln in lines[::50]:
        pynmea2.parse(ln, check=True)
    # the stalled client's backlog is capped, not grown, and sending never blocks
    t1 = time.monotonic()
    for _ in range(400):  # 26 MB, far beyond any kernel socket buffer
        srv.send(b"$" + b"x" * 65535)
        srv.poll()
    assert time.monotonic() - t1 < 10.0
    assert srv.dropped_bytes > 0
    assert all(len(c.backlog) <= 4096 for c in srv.clients)
    stall.close()
    # a client can join later
    late = socket.create_connection(("127.0.0.1", srv.port), timeout=2.0)
    srv.poll()
    srv.send(b"$HEHDT,1.0,T*00\r\n")
    assert late.recv(100).startswith(b"$HEHDT")
    late.close()
    good.close()
    srv.close()


@pytest.mark.skipif(shutil.which("socat") is None, reason="socat not installed")
def test_serial_through_socat_pty_pair():
    p = subprocess.Popen(["socat", "-d", "-d", "pty,raw,echo=0", "pty,raw,echo=0"],
                         stderr=subprocess.PIPE, text=True)
    try:
        names = []
        deadline = time.monotonic() + 5.0
        while len(names) < 2 and time.monotonic() < deadline:
            line = p.stderr.readline()
            m = re.search(r"PTY is (/dev/pts/\d+)", line)
            if m:
                names.append(m.group(1))
        assert len(names) == 2
        import serial
        rx = serial.Serial(names[1], 4800, timeout=2.0)
        link = open_link(f"serial:{names[0]}:4800")
        b = _nmea_bridge()
        sent = []
        for _ in range(10):
            for o in b.step():
                link.send(o.data)
                sent.append(o.data)
        got = b""
        want = b"".join(sent)
        deadline = time.monotonic() + 5.0
        while len(got) < len(want) and time.monotonic() < deadline:
            got += rx.read(max(1, rx.in_waiting))
        assert got == want
        for ln in got.decode().splitlines():
            pynmea2.parse(ln, check=True)
        link.close()
        rx.close()
    finally:
        p.terminate()
        p.wait(timeout=5)


def test_bad_user_input_gives_one_line_error(capsys):
    p = argparse.ArgumentParser()
    add_bridge_arguments(p)
    for argv, needle in ((["--nmea-out", "10110"], "type udpout:HOST:PORT"),
                         (["--nmea-log", "/tmp/x.log", "--fault-drop", "compass:1:2"], "SENSOR one of"),
                         (["--nmea-log", "/tmp/x.log", "--sensor-rate", "gps"], "NAME=VALUE"),
                         (["--nmea-out", "serial:/dev/does-not-exist:4800"], "cannot open")):
        args = p.parse_args(argv)
        args.duration_s = 1.0
        assert run_bridge(Simulator(SimConfig()), args) == 2
        err = capsys.readouterr().err.strip()
        assert needle in err and "\n" not in err and "Traceback" not in err
