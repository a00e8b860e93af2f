"""Reader threads for the live companion: each link (companion.io.links transport) gets one
thread that blocks on its socket (``read`` with a timeout), cuts the bytes into NMEA lines or
MAVLink messages (companion.io.framing) and puts ``Received(t_rx_s, link, payload)`` on a
shared :class:`Inbox`. The live loop sleeps on ``Inbox.get_batch(timeout)``: no polling, idle CPU
near zero. ``t_rx_s`` is taken when the bytes arrive (``clock``, default ``time.time``); on a
UDP link with the default clock it is the kernel's receive time of the datagram, so that
reader takes light traffic in passes (``DATAGRAM_HOLD_S``) without changing the times.

Output-only links (extra MAVLink outputs, NMEA for chart plotters) get a reader too, with
``kind="discard"``: it keeps a TCP client reconnecting and a TCP server accepting, and throws
away what the peers send.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import NamedTuple

from companion.io.framing import LineSplitter, MavlinkFramer
from companion.io.links import LinkUrl, Transport, open_link

log = logging.getLogger("companion.io.readers")

READ_TIMEOUT_S = 0.5  # how long a reader sleeps on its socket (also its stop latency)
# A datagram link whose kernel stamps each datagram's receive time reads light traffic in
# passes at most this often (every thread wake-up costs CPU, the times stay exact); inputs
# then reach the loop up to this much later, well inside the pre-filter's hold-back (0.2 s).
# A pass that finds HOLD_MAX_BURST datagrams or more waiting takes no pause (a flood).
DATAGRAM_HOLD_S = 0.05
HOLD_MAX_BURST = 32


class Received(NamedTuple):
    t_rx_s: float
    link: int       # the link's index (InputLink.index)
    payload: object  # NMEA line (bytes, no CR LF) or a pymavlink message


class Inbox:
    """The bounded inbox all readers share. A reader puts what one read gave in one go (one
    lock, at most one wake-up of the loop, however many lines or messages). A full inbox (the
    loop stalled) drops the newest items and the link that lost them counts them; a file
    reader waits for room instead (a file has no deadline)."""

    def __init__(self, maxsize: int = 100_000) -> None:
        self.maxsize = maxsize
        self._items: deque[Received] = deque()
        self._cond = threading.Condition(threading.Lock())

    def put(self, items: list[Received], wait_s: float = 0.0) -> int:
        """Append ``items``, waiting at most ``wait_s`` for room; how many were taken (the
        first ones: the rest did not fit)."""
        with self._cond:
            if wait_s > 0 and len(self._items) + len(items) > self.maxsize:
                self._cond.wait_for(lambda: not self._items or len(self._items) + len(items) <= self.maxsize,
                                    wait_s)
            room = max(0, self.maxsize - len(self._items)) if self._items else max(self.maxsize, len(items))
            taken = items if len(items) <= room else items[:room]
            if taken:
                self._items.extend(taken)
                self._cond.notify_all()
            return len(taken)

    def get_batch(self, timeout_s: float | None, max_items: int = 100_000) -> list[Received]:
        """Everything available (at most ``max_items``) after waiting at most ``timeout_s``
        for the first item."""
        with self._cond:
            if not self._items and (timeout_s is None or timeout_s > 0):
                self._cond.wait_for(lambda: self._items, timeout_s)
            items = self._items
            if len(items) <= max_items:
                out = list(items)
                items.clear()
            else:
                out = [items.popleft() for _ in range(max_items)]
            if out:
                self._cond.notify_all()   # a file reader waiting for room
            return out


class InputLink:
    """One transport, its framing and its reader thread."""

    def __init__(self, transport: Transport, kind: str, name: str, index: int = 0,
                 inbox: Inbox | None = None, clock: Callable[[], float] = time.time,
                 signing_key: bytes | None = None, allow_unsigned: bool = False) -> None:
        if kind not in ("nmea", "mavlink", "discard"):
            raise ValueError(f"unknown link kind {kind!r}: use 'nmea', 'mavlink' or 'discard'")
        self.transport = transport
        self.kind = kind
        self.name = name
        self.index = index
        self.inbox = inbox or Inbox()
        self.clock = clock
        self.items = 0
        self.dropped = 0           # inbox full
        self.last_rx_s: float | None = None
        self.finished = False
        self._lines = LineSplitter() if kind == "nmea" else None
        self._mav = MavlinkFramer(signing_key=signing_key, allow_unsigned=allow_unsigned) if kind == "mavlink" else None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._blocking_put = transport.__class__.__name__ == "FileSource"

    @property
    def url(self) -> str:
        return self.transport.name

    @property
    def connected(self) -> bool:
        return self.transport.connected

    def start(self) -> InputLink:
        self._thread = threading.Thread(target=self._run_guarded, name=f"link-{self.name}", daemon=True)
        self._thread.start()
        return self

    def request_stop(self) -> None:
        self._stop.set()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self.transport.close()

    def send(self, data: bytes) -> None:
        """Best effort, never blocking (see the transport)."""
        self.transport.send(data)

    def status(self) -> dict:
        st = self.transport.status()
        st.update(name=self.name, url=self.url, items=self.items, dropped_queue_full=self.dropped,
                  finished=self.finished,
                  bad_bytes=self._mav.bad_bytes if self._mav is not None else 0,
                  signing_rejected=self._mav.signing_rejected if self._mav is not None else 0)
        return st

    def drain(self, max_items: int = 100_000) -> list[tuple[float, object]]:
        """(t_rx_s, payload) items waiting in a private inbox (tests, simple tools)."""
        return [(r.t_rx_s, r.payload) for r in self.inbox.get_batch(0.0, max_items)]

    # -- the thread --------------------------------------------------------------------------
    def _put(self, items: list[Received]) -> None:
        if not items:
            return
        if self._blocking_put:
            while items and not self._stop.is_set():
                n = self.inbox.put(items, wait_s=0.2)
                self.items += n
                items = items[n:]
            return
        n = self.inbox.put(items)
        self.items += n
        if n < len(items):  # the loop stalled: the newest dropped, counted
            if self.dropped == 0:
                log.warning("link %s: input queue full, dropping input", self.name)
            self.dropped += len(items) - n

    def _frame(self, data: bytes, t: float) -> list[Received]:
        k = self.index
        if self._lines is not None:
            return [Received(t, k, line) for line in self._lines.feed(data, datagram=self.transport.datagrams)]
        if self._mav is not None:
            return [Received(t, k, m) for m in self._mav.feed(data)]
        return []

    def _take(self, data: bytes, kernel_stamps: bool) -> list[Received]:
        stamp = getattr(self.transport, "rx_stamp_s", None) if kernel_stamps else None
        t = self.clock() if stamp is None else stamp
        self.last_rx_s = t
        return self._frame(data, t)

    def _run(self) -> None:
        tr = self.transport
        # kernel receive times replace the reader's clock only when that is the real one
        kernel = bool(getattr(tr, "kernel_stamps", False)) and self.clock is time.time
        while not self._stop.is_set():
            data = tr.read(READ_TIMEOUT_S)
            if data:
                items = self._take(data, kernel)
                if kernel:   # what queued meanwhile, handed on every HOLD_MAX_BURST datagrams
                    n = 1
                    while (data := tr.read(0.0)):
                        items += self._take(data, kernel)
                        n += 1
                        if n % HOLD_MAX_BURST == 0:
                            self._put(items)
                            items = []
                    self._put(items)
                    if n < HOLD_MAX_BURST:
                        self._stop.wait(DATAGRAM_HOLD_S)
                else:
                    self._put(items)
            elif tr.finished:
                if self._lines is not None:
                    t = self.clock()
                    self._put([Received(t, self.index, line) for line in self._lines.flush()])
                self.finished = True
                return

    def _run_guarded(self) -> None:
        _name_os_thread(f"link-{self.name}")
        try:
            self._run()
        except Exception as e:  # noqa: BLE001 - a reader must never die silently
            self.transport._fail("reader stopped", e)
            self.finished = True


def _name_os_thread(name: str) -> None:
    """Give the calling thread ``name`` in the OS too (``top -H``, /proc/PID/task/TID/comm, the
    budget bench's CPU per thread); Python < 3.14 leaves every thread named after the process."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(15, name.encode("ascii", "replace")[:15], 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass


def open_input(url: str | LinkUrl, kind: str = "nmea", name: str | None = None, index: int = 0,
               inbox: Inbox | None = None, clock: Callable[[], float] = time.time,
               start: bool = True, default_port: int | None = None,
               default_baud: int | None = None, signing_key: bytes | None = None,
               allow_unsigned: bool = False) -> InputLink:
    """Open a link and its reader. Raises LinkUrlError (bad URL, one line) or OSError (the
    local end cannot be had); never for a peer that is not there yet."""
    if kind not in ("nmea", "mavlink", "discard"):
        raise ValueError(f"unknown link kind {kind!r}: use 'nmea', 'mavlink' or 'discard'")
    hello = b"\r\n" if kind == "nmea" else b""  # an NMEA udpout source learns where to send
    tr = open_link(url, default_port, default_baud, hello=hello)
    link = InputLink(tr, kind, name or f"{kind}{index}", index, inbox, clock, signing_key, allow_unsigned)
    return link.start() if start else link


__all__ = ["Inbox", "InputLink", "READ_TIMEOUT_S", "Received", "open_input"]
