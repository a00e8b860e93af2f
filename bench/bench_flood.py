"""UDP flood on one socket: NMEA sentences (one per datagram) at RATE/s for S seconds into a
companion udpin link; prints how many arrived and how many the kernel dropped (SO_RXQ_OVFL),
or at the link's full input queue, which together must equal what was sent.
Usage: bench_flood.py [RATE ...] (default 10k..100k).
"""

from __future__ import annotations

import socket
import sys
import time

from companion.io.readers import open_input


def flood(rate: int, dur_s: float = 2.0) -> tuple[int, int, int]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    link = open_input(f"udpin:127.0.0.1:{port}")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    n = int(rate * dur_s)
    line = b"$HEHDT,123.4,T*2B\r\n"
    t0 = time.perf_counter()
    k = 0
    while k < n:
        due = int((time.perf_counter() - t0) * rate) + 1
        while k < min(due, n):
            tx.sendto(line, ("127.0.0.1", port))
            k += 1
        time.sleep(0.001)
    got = 0
    t_end = time.monotonic() + 3.0
    def dropped_now() -> int:  # by the kernel (SO_RXQ_OVFL) and at the full input queue
        st = link.status()
        return st["rx_dropped"] + st["dropped_queue_full"]

    while time.monotonic() < t_end and got + dropped_now() < n:
        got += len(link.drain())
        time.sleep(0.05)
    got += len(link.drain())
    dropped = dropped_now()
    link.stop()
    tx.close()
    return n, got, dropped


def main() -> None:
    rates = [int(a) for a in sys.argv[1:]] or [10_000, 20_000, 50_000, 100_000]
    print(f"{'rate/s':>8} {'sent':>8} {'received':>9} {'dropped':>8} {'loss %':>7} {'accounted':>9}")
    for r in rates:
        n, got, dropped = flood(r)
        print(f"{r:>8} {n:>8} {got:>9} {dropped:>8} {100.0 * (n - got) / n:>7.2f} {str(got + dropped == n):>9}")


if __name__ == "__main__":
    main()
