"""Input links: the thin I/O edge, and the only module with threads.

URL syntax as pymavlink's ``mavlink_connection``:

- ``udpin:HOST:PORT`` / ``udp:HOST:PORT``  listen for datagrams (``udp`` = ``udpin``, as pymavlink)
- ``udpout:HOST:PORT``                   send to HOST:PORT, read what comes back
- ``tcp:HOST:PORT``                      client; reconnects by itself with backoff
- ``tcpin:HOST:PORT``                    server; takes the next client when one drops
- ``serial:/dev/ttyX:BAUD`` (or ``/dev/ttyX:BAUD``, ``COM3:BAUD``)  reopened when re-plugged
- ``file:PATH`` or a plain path           read once, line by line, as fast as possible

Each link runs one reader thread that puts ``(t_rx_s, payload)`` on ``link.queue``
(``payload`` = one NMEA line as bytes without CR LF, or one pymavlink message). ``t_rx_s`` is
taken when the bytes arrive (``clock``, default ``time.time``). A link that goes away is
reported (``status()``, log) and retried; nothing here raises into the caller after
``open_link`` has accepted the URL.
"""

from __future__ import annotations

import logging
import queue
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

_log = logging.getLogger("companion.io.transports")


class LinkUrlError(ValueError):
    """A URL that cannot be a link; the message says what to type instead."""


@dataclass(frozen=True)
class LinkUrl:
    scheme: str   # udpin | udpout | tcp | tcpin | serial | file
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = 0


_HELP = ("use udpin:HOST:PORT, udp:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
         "serial:/dev/ttyUSB0:4800 or file:PATH")


def parse_url(url: str) -> LinkUrl:
    """Parse a link URL (raises LinkUrlError with a one-line fix)."""
    u = url.strip()
    scheme, sep, rest = u.partition(":")
    scheme = scheme.lower()
    if scheme in ("udp", "udpin", "udpout", "tcp", "tcpin"):
        host, sep2, port = rest.rpartition(":")
        if not sep2 or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise LinkUrlError(f"bad link {url!r}: the port is missing or not a number; {_HELP}")
        if not host and scheme in ("udpout", "tcp"):
            raise LinkUrlError(f"bad link {url!r}: {scheme} needs a host, e.g. {scheme}:127.0.0.1:{port}")
        return LinkUrl("udpin" if scheme == "udp" else scheme, host or "0.0.0.0", int(port))
    if scheme == "file":
        return LinkUrl("file", path=rest)
    if scheme == "serial" or u.startswith("/dev/") or u.upper().startswith("COM"):
        body = rest if scheme == "serial" else u
        dev, sep2, baud = body.rpartition(":")
        if not sep2 or not baud.isdigit():
            raise LinkUrlError(f"bad link {url!r}: give the baud rate, e.g. serial:/dev/ttyUSB0:4800")
        return LinkUrl("serial", path=dev, baud=int(baud))
    if Path(u).is_file():
        return LinkUrl("file", path=u)
    raise LinkUrlError(f"bad link {url!r}: unknown kind; {_HELP}")


class Link:
    """Base: one reader thread, a queue, a status dict."""

    def __init__(self, url: str, name: str, clock: Callable[[], float] = time.time,
                 maxsize: int = 100_000) -> None:
        self.url = url
        self.name = name
        self.clock = clock
        self.queue: queue.Queue = queue.Queue(maxsize=maxsize)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.connected = False
        self.reconnects = 0
        self.errors = 0
        self.dropped = 0
        self.items = 0
        self.last_error = ""
        self.finished = False

    def start(self) -> Link:
        self._thread = threading.Thread(target=self._run_guarded, name=f"link-{self.name}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        self._close()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def status(self) -> dict:
        return {"url": self.url, "name": self.name, "connected": self.connected,
                "reconnects": self.reconnects, "errors": self.errors, "items": self.items,
                "dropped_queue_full": self.dropped, "last_error": self.last_error,
                "finished": self.finished}

    def drain(self, max_items: int = 100_000) -> list:
        out = []
        try:
            while len(out) < max_items:
                out.append(self.queue.get_nowait())
        except queue.Empty:
            pass
        return out

    # -- for subclasses ------------------------------------------------------------------------
    def _put(self, item) -> None:
        try:
            self.queue.put_nowait(item)
            self.items += 1
        except queue.Full:  # consumer stalled: drop the newest, count it
            self.dropped += 1

    def _fail(self, what: str, exc: BaseException | str) -> None:
        self.errors += 1
        self.connected = False
        msg = f"{what}: {exc}"
        if msg != self.last_error:  # log each new kind of failure once, not every retry
            _log.warning("link %s (%s) %s", self.name, self.url, msg)
        self.last_error = msg

    def _run_guarded(self) -> None:
        try:
            self._run()
        except Exception as e:  # noqa: BLE001 - a reader must never die silently
            self._fail("reader stopped", e)
        finally:
            self.connected = False

    def _run(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _close(self) -> None:
        pass

    def _backoff(self, attempt: int) -> None:
        self._stop.wait(min(5.0, 0.1 * 2 ** min(attempt, 6)))


class _LineSplitter:
    """Bytes -> lines (CR LF or LF), each put with the receive time of its last chunk."""

    def __init__(self, link: Link, max_line: int = 1024) -> None:
        self.link = link
        self.buf = b""
        self.max_line = max_line

    def feed(self, data: bytes, t: float) -> None:
        self.buf += data
        while True:
            i = self.buf.find(b"\n")
            if i < 0:
                break
            line, self.buf = self.buf[:i].rstrip(b"\r"), self.buf[i + 1:]
            if line:
                self.link._put((t, line))
        if len(self.buf) > self.max_line:  # no newline in sight: garbage, keep the tail
            self.link._put((t, self.buf))
            self.buf = b""


class NmeaLink(Link):
    """NMEA 0183 over UDP, TCP, serial or a file."""

    def __init__(self, url: str, name: str = "nmea0", clock: Callable[[], float] = time.time) -> None:
        super().__init__(url, name, clock)
        self.u = parse_url(url)
        self._sock: socket.socket | None = None
        self._srv: socket.socket | None = None
        self._ser = None
        self.local_port: int | None = None
        self._ready = threading.Event()

    def wait_ready(self, timeout_s: float = 2.0) -> bool:
        return self._ready.wait(timeout_s)

    def send(self, data: bytes) -> None:
        """Write to the link (udpout / tcp peers), best effort."""
        try:
            if self._sock is not None:
                if self.u.scheme == "udpout":
                    self._sock.sendto(data, (self.u.host, self.u.port))
                else:
                    self._sock.sendall(data)
        except OSError as e:
            self._fail("send", e)

    def _close(self) -> None:
        for s in (self._sock, self._srv):
            try:
                if s is not None:
                    s.close()
            except OSError:
                pass
        if self._ser is not None:
            try:
                self._ser.close()
            except Exception:  # noqa: BLE001
                pass

    def _run(self) -> None:
        getattr(self, "_run_" + self.u.scheme)()

    def _run_file(self) -> None:
        sp = _LineSplitter(self)
        try:
            with open(self.u.path, "rb") as fh:
                self.connected = True
                self._ready.set()
                for chunk in iter(lambda: fh.read(65536), b""):
                    if self._stop.is_set():
                        return
                    sp.feed(chunk, self.clock())
                sp.feed(b"\n", self.clock())
        except OSError as e:
            self._fail("open", e)
        self.finished = True

    def _run_udpin(self) -> None:
        self._udp(bind=(self.u.host, self.u.port))

    def _run_udpout(self) -> None:
        self._udp(bind=("0.0.0.0", 0))

    def _udp(self, bind) -> None:
        attempt = 0
        while not self._stop.is_set():
            try:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind(bind)
                s.settimeout(0.2)
                self._sock = s
                self.local_port = s.getsockname()[1]
                if self.u.scheme == "udpout":
                    s.sendto(b"\r\n", (self.u.host, self.u.port))  # let the peer learn us
                self.connected = True
                self._ready.set()
                attempt = 0
                sp = _LineSplitter(self)
                while not self._stop.is_set():
                    try:
                        data = s.recv(65536)
                    except TimeoutError:
                        continue
                    # a datagram is a set of whole lines; a missing final newline is implied
                    sp.feed(data if data.endswith(b"\n") else data + b"\n", self.clock())
            except OSError as e:
                if self._stop.is_set():
                    return
                self._fail("udp", e)
                self.reconnects += 1
                attempt += 1
                self._backoff(attempt)

    def _stream(self, s: socket.socket) -> None:
        s.settimeout(0.2)
        sp = _LineSplitter(self)
        while not self._stop.is_set():
            try:
                data = s.recv(65536)
            except TimeoutError:
                continue
            if not data:
                raise ConnectionError("peer closed the connection")
            sp.feed(data, self.clock())

    def _run_tcp(self) -> None:
        attempt = 0
        while not self._stop.is_set():
            try:
                s = socket.create_connection((self.u.host, self.u.port), timeout=2.0)
                self._sock = s
                self.connected = True
                self._ready.set()
                attempt = 0
                self._stream(s)
            except OSError as e:
                if self._stop.is_set():
                    return
                self._fail("tcp", e)
                attempt += 1
                self.reconnects += 1
                self._backoff(attempt)

    def _run_tcpin(self) -> None:
        attempt = 0
        while not self._stop.is_set():
            try:
                srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                srv.bind((self.u.host, self.u.port))
                srv.listen(1)
                srv.settimeout(0.2)
                self._srv = srv
                self.local_port = srv.getsockname()[1]
                self._ready.set()
                while not self._stop.is_set():
                    try:
                        c, _ = srv.accept()
                    except TimeoutError:
                        continue
                    self._sock = c
                    self.connected = True
                    try:
                        self._stream(c)
                    except OSError as e:
                        self._fail("tcpin client", e)
                        self.reconnects += 1
                    finally:
                        c.close()
            except OSError as e:
                if self._stop.is_set():
                    return
                self._fail("tcpin", e)
                attempt += 1
                self._backoff(attempt)

    def _run_serial(self) -> None:
        import serial  # pyserial; imported here so the core never needs it

        attempt = 0
        while not self._stop.is_set():
            try:
                self._ser = serial.Serial(self.u.path, self.u.baud, timeout=0.2)
                self.connected = True
                self._ready.set()
                attempt = 0
                sp = _LineSplitter(self)
                while not self._stop.is_set():
                    data = self._ser.read(4096)
                    if data:
                        sp.feed(data, self.clock())
            except (OSError, serial.SerialException) as e:
                if self._stop.is_set():
                    return
                self._fail("serial", e)  # unplugged: retry until it comes back
                attempt += 1
                self.reconnects += 1
                self._backoff(attempt)


class MavlinkLink(Link):
    """One MAVLink link through pymavlink (``companion.core.mav.mavutil``)."""

    def __init__(self, url: str, name: str = "mav", source_system: int = 1,
                 source_component: int = 191, clock: Callable[[], float] = time.time) -> None:
        super().__init__(url, name, clock)
        self.u = parse_url(url)
        self.source_system = source_system
        self.source_component = source_component
        self.conn = None
        self.send_dropped = 0
        self._lock = threading.Lock()

    def _connect(self):
        from companion.core.mav import mavutil

        u = self.u
        if u.scheme == "file":
            dev = u.path
        elif u.scheme == "serial":
            dev = f"{u.path}:{u.baud}"
        else:
            dev = f"{u.scheme}:{u.host}:{u.port}"
        kw = {"source_system": self.source_system, "source_component": self.source_component}
        if u.scheme == "tcp":
            kw["autoreconnect"] = True
        return mavutil.mavlink_connection(dev, **kw)

    def send(self, packet: bytes) -> None:
        """Best effort and never blocking: while the link is down the packet is dropped and
        counted. (pymavlink's own tcp write would reconnect, with sleeps, in the caller's
        thread; reconnecting is the reader thread's job.)"""
        conn = self.conn
        if conn is None or not self.connected:
            self.send_dropped += 1
            return
        with self._lock:
            try:
                if self.u.scheme == "tcp":
                    conn.port.send(packet)
                else:
                    conn.write(packet)
            except BlockingIOError:
                self.send_dropped += 1  # peer not reading: drop rather than stall
            except Exception as e:  # noqa: BLE001
                self._fail("send", e)

    def _close(self) -> None:
        try:
            if self.conn is not None:
                self.conn.close()
        except Exception:  # noqa: BLE001
            pass

    def _run(self) -> None:
        attempt = 0
        while not self._stop.is_set():
            try:
                self.conn = self._connect()
                self.connected = True
                attempt = 0
                while not self._stop.is_set():
                    m = self.conn.recv_match(blocking=True, timeout=0.2)
                    if m is None:
                        if self.u.scheme == "file":
                            self.finished = True
                            return
                        continue
                    self._put((self.clock(), m))
            except Exception as e:  # noqa: BLE001 - pymavlink raises many kinds
                if self._stop.is_set():
                    return
                self._fail("mavlink", e)
                attempt += 1
                self.reconnects += 1
                self._close()
                self._backoff(attempt)


def open_link(url: str, kind: str = "nmea", name: str | None = None, start: bool = True,
              source_system: int = 1, source_component: int = 191,
              clock: Callable[[], float] = time.time) -> Link:
    """Open (and start) an input link; ``kind`` 'nmea' or 'mavlink'. Raises LinkUrlError
    (one-line message) for a bad URL; never for a peer that is not there yet."""
    if kind == "nmea":
        link: Link = NmeaLink(url, name or "nmea0", clock)
    elif kind == "mavlink":
        link = MavlinkLink(url, name or "mav", source_system, source_component, clock)
    else:
        raise LinkUrlError(f"unknown link kind {kind!r}: use 'nmea' or 'mavlink'")
    return link.start() if start else link


__all__ = ["Link", "LinkUrl", "LinkUrlError", "MavlinkLink", "NmeaLink", "open_link", "parse_url"]
