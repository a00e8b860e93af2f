"""UDP flood: how many NMEA sentences per second one ``udpin`` socket of a real ``companion run``
takes without loss, and whether the loss beyond that is reported. Prints figures, asserts
nothing.

One companion (``--nmea udpin:127.0.0.1:PORT --mavlink '' --tlog``) is sent bursts of
``--seconds`` at each rate (one sentence per datagram: an ``$IITST`` sentence carrying its
burst number and sequence, which the parser counts and ignores, so the cost is the framing,
the tlog record and the parse), 2 s apart. Afterwards (once the backlog has drained) the
tlog, where the loop records every line it takes, tells how many of each burst arrived; the
companion's own log says what it counted as lost.

    nice .venv/bin/python bench/flood.py [--rates 1000,5000,10000,20000,50000,100000] [--seconds 2]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from companion.formats.nmea_log import nmea_checksum
from companion.io.replay import iter_tlog

VENV_BIN = Path(sys.executable).parent


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def burst(sock, addr, burst_id: int, rate: float, seconds: float) -> tuple[int, float]:
    """Send ``rate`` x ``seconds`` datagrams paced in 1 ms slices; (sent, achieved rate)."""
    n_total = int(rate * seconds)
    t0 = time.perf_counter()
    n = 0
    while n < n_total:
        due = min(n_total, int((time.perf_counter() - t0) * rate) + 1)
        while n < due:
            body = f"IITST,{burst_id},{n}"
            sock.sendto(f"${body}*{nmea_checksum(body)}\r\n".encode(), addr)
            n += 1
        if n < n_total:
            time.sleep(0.0005)
    dt = time.perf_counter() - t0
    return n, n / dt if dt > 0 else float("inf")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="1000,5000,10000,20000,50000,100000")
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        port = free_udp_port()
        tlog = Path(tmp) / "flood.tlog"
        env = dict(os.environ, XDG_STATE_HOME=str(Path(tmp) / "state"), OPENBLAS_NUM_THREADS="1")
        err = open(Path(tmp) / "companion.err", "wb")
        comp = subprocess.Popen([str(VENV_BIN / "companion"), "run", "--nmea", f"udpin:127.0.0.1:{port}",
                                 "--mavlink", "", "--tlog", str(tlog), "--quiet", "--fresh"],
                                stdout=subprocess.DEVNULL, stderr=err, env=env, start_new_session=True)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        addr = ("127.0.0.1", port)
        try:
            # wait until the companion records what it receives
            t_end = time.monotonic() + 60
            while time.monotonic() < t_end and not (tlog.exists() and tlog.stat().st_size > 0):
                sock.sendto(b"$IITST,-1,0*00\r\n", addr)
                time.sleep(0.2)
            sent = {}
            for k, rate in enumerate(rates):
                sent[k] = burst(sock, addr, k, rate, args.seconds)
                time.sleep(2.0)
            # lines are recorded when the loop takes them: wait for the backlog to drain
            t_end, last = time.monotonic() + 90, -1
            while time.monotonic() < t_end and tlog.stat().st_size != last:
                last = tlog.stat().st_size
                time.sleep(2.0)
        finally:
            comp.send_signal(signal.SIGTERM)
            try:
                comp.wait(30)
            except subprocess.TimeoutExpired:
                comp.kill()
            err.close()
        got = {k: 0 for k in sent}
        pat = re.compile(r"\$IITST,(\d+),")
        for rec in iter_tlog(tlog):
            if rec.kind == "nmea":
                m = pat.match(rec.payload)
                if m and int(m.group(1)) in got:
                    got[int(m.group(1))] += 1
        log = (Path(tmp) / "companion.err").read_text(errors="replace")
    print(f"{'rate/s asked':>12} {'achieved':>9} {'sent':>8} {'received':>9} {'lost':>7} {'loss %':>7}")
    lossless = 0.0
    for k, rate in enumerate(rates):
        n, achieved = sent[k]
        lost = n - got[k]
        print(f"{rate:12.0f} {achieved:9.0f} {n:8d} {got[k]:9d} {lost:7d} {100.0 * lost / n:7.2f}")
        if lost == 0:
            lossless = max(lossless, achieved)
    print(f"\nlossless up to {lossless:.0f} sentences/s on one UDP socket (one sentence per datagram)")
    said = [ln for ln in log.splitlines() if re.search(r"drop|lost|overflow", ln, re.I)]
    print("what the companion reported about losses:" if said else
          "the companion reported no loss at all (no drop / lost / overflow line in its log)")
    for ln in said[:10]:
        print("  " + ln[:200])
    return 0


if __name__ == "__main__":
    sys.exit(main())
