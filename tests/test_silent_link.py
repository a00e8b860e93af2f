"""An autopilot that accepts the connection and never sends, and an NMEA port nobody
writes to: ``companion run`` tells each once ("LINK: <name> connected but silent for 10 s"),
in its log and as STATUSTEXT in the tlog, keeps running and exits 0 at ``--duration``.

Independent evidence: the tlog is read back with pymavlink's mavutil (not the companion's
reader), and the TCP peer here is a plain socket server that only accepts.
"""

from __future__ import annotations

import socket
import threading

import pytest

from e2e_util import Procs, child_env, free_port, need

pytestmark = pytest.mark.timeout(90)


def test_silent_autopilot_and_nmea_port_are_told_once(tmp_path):
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    mav_port = srv.getsockname()[1]
    accepted: list[socket.socket] = []
    done = threading.Event()

    def accept() -> None:
        srv.settimeout(1.0)
        while not done.is_set():
            try:
                c, _ = srv.accept()
            except (TimeoutError, OSError):
                continue
            accepted.append(c)       # held open, never written to

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    procs = Procs(tmp_path, child_env(tmp_path))
    tlog = tmp_path / "silent.tlog"
    try:
        p = procs.start("companion", [
            need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{free_port('udp')}",
            "--mavlink", f"tcp:127.0.0.1:{mav_port}", "--duration", "14", "--tlog", tlog, "--quiet"])
        rc = p.wait(60)
        err = p.stderr()
    finally:
        procs.stop_all()
        done.set()
        th.join(5)
        for c in accepted:
            c.close()
        srv.close()
    assert rc == 0, err[-2000:]
    assert accepted, "the companion never connected to the autopilot's TCP port"
    assert err.count("LINK: mav connected but silent for 10 s") == 1, err[-2000:]
    assert err.count("LINK: nmea0 connected but silent for 10 s") == 1, err[-2000:]
    assert "Traceback" not in err

    from pymavlink import mavutil
    m = mavutil.mavlink_connection(str(tlog))
    texts = []
    while (msg := m.recv_match(type="STATUSTEXT")) is not None:
        texts.append(msg.text)
    assert sum(t.startswith("LINK: mav connected but silent") for t in texts) == 1, texts
    assert sum(t.startswith("LINK: nmea0 connected but silent") for t in texts) == 1, texts
