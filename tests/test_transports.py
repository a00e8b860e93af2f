"""Input links on loopback with free ports chosen at run time and bounded waits."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest

from companion.core.mav import make_mav, mavlink
from companion.io.links import LinkUrlError, parse_url
from companion.io.readers import open_input as open_link

FIX = Path(__file__).resolve().parent / "fixtures" / "nmea"


def free_port(kind=socket.SOCK_STREAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def wait_items(link, n, timeout_s=5.0):
    out = []
    t_end = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < t_end:
        out.extend(link.drain())
        time.sleep(0.01)
    return out


def test_parse_url():
    assert parse_url("udp:0.0.0.0:10110").scheme == "udpin"
    assert parse_url("udpout:10.0.0.2:10110").host == "10.0.0.2"
    assert parse_url("tcp:127.0.0.1:5762").port == 5762
    u = parse_url("serial:/dev/ttyUSB0:4800")
    assert (u.path, u.baud) == ("/dev/ttyUSB0", 4800)
    assert parse_url("/dev/ttyS1:38400").scheme == "serial"
    for bad, hint in (("tcp:127.0.0.1", "port"), ("udpx:1:2", "unknown kind"), ("serial:/dev/ttyUSB0", "baud"),
                      ("tcp::5760", "needs a host")):
        with pytest.raises(LinkUrlError, match=hint):
            parse_url(bad)


def test_udpin_lines_with_receive_times():
    port = free_port(socket.SOCK_DGRAM)
    link = open_link(f"udpin:127.0.0.1:{port}")
    try:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.time()
        tx.sendto(b"$HEHDT,10.0,T*1E\r\n$HEROT,60.0,A*1D\r\n", ("127.0.0.1", port))
        tx.sendto(b"$HEHDT,10.1,T*1F", ("127.0.0.1", port))  # no newline at datagram end
        items = wait_items(link, 3)
        assert [p for _, p in items] == [b"$HEHDT,10.0,T*1E", b"$HEROT,60.0,A*1D", b"$HEHDT,10.1,T*1F"]
        assert all(t0 - 0.01 <= t <= time.time() for t, _ in items)
        assert link.status()["connected"]
    finally:
        link.stop()


def test_tcp_client_reconnects_with_backoff():
    port = free_port()
    link = open_link(f"tcp:127.0.0.1:{port}", name="nmea1")
    try:
        time.sleep(0.3)  # nobody listening yet: reported, retried, no crash
        st = link.status()
        assert not st["connected"] and st["errors"] >= 1 and "tcp" in st["last_error"]
        srv = socket.socket()
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", port))
        srv.listen(1)
        srv.settimeout(8.0)
        for k in range(2):  # serve, drop the client, serve again
            c, _ = srv.accept()
            c.sendall(f"$HEHDT,1{k}.0,T\r\n".encode())
            got = wait_items(link, 1)
            assert got and got[0][1] == f"$HEHDT,1{k}.0,T".encode()
            c.close()
        assert link.status()["reconnects"] >= 2
        srv.close()
    finally:
        link.stop()


def test_tcpin_server_takes_next_client():
    port = free_port()
    link = open_link(f"tcpin:127.0.0.1:{port}")
    try:
        for _ in range(2):
            c = socket.create_connection(("127.0.0.1", port), timeout=2.0)
            c.sendall(b"$HEHDT,5.0,T\n$HEHDT,5.1")
            c.sendall(b",T\n")  # a line split across two segments
            got = wait_items(link, 2)
            assert [p for _, p in got] == [b"$HEHDT,5.0,T", b"$HEHDT,5.1,T"]
            c.close()
            time.sleep(0.1)
    finally:
        link.stop()


def test_file_link_and_missing_serial_device():
    link = open_link(f"file:{FIX / 'ship_bridge.nmea'}")
    items = wait_items(link, 18)  # the comment line too: the parser judges it, not the link
    assert len(items) == 18 and items[1][1].startswith(b"$HETHS")
    link.stop()
    ser = open_link("serial:/dev/ttyNOPE_companion:4800")
    time.sleep(0.3)
    st = ser.status()
    assert not st["connected"] and st["errors"] >= 1  # reported and retried, not raised
    ser.stop()


def test_mavlink_udpin_link_receives_messages():
    port = free_port(socket.SOCK_DGRAM)
    link = open_link(f"udpin:127.0.0.1:{port}", kind="mavlink")
    try:
        enc = make_mav(1, 1)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        got = []
        t_end = time.monotonic() + 5.0
        while not got and time.monotonic() < t_end:
            tx.sendto(mavlink.MAVLink_heartbeat_message(11, 3, 0, 0, 4, 3).pack(enc), ("127.0.0.1", port))
            time.sleep(0.05)
            got = [m for _, m in link.drain() if m.get_type() == "HEARTBEAT"]
        assert got and got[0].type == 11 and got[0].get_srcSystem() == 1
    finally:
        link.stop()
