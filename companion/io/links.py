"""Links: the one byte-transport stack of the companion and the simulator bridge.

URL syntax as pymavlink's ``mavlink_connection`` (docs/architecture.md "I/O edge"):

- ``udpin:HOST:PORT`` / ``udp:HOST:PORT``  listen for datagrams; replies go to every peer heard
- ``udpout:HOST:PORT``                   send datagrams to HOST:PORT, read what comes back
- ``tcp:HOST:PORT``                      client; reconnects by itself with backoff
- ``tcpin:HOST:PORT``                    server; clients come and go, each gets the whole stream
- ``serial:/dev/ttyX:BAUD`` (or ``/dev/ttyX:BAUD``, ``COM3:BAUD``)  reopened when re-plugged
- ``file:PATH`` or a plain path           read once, as fast as possible

A transport moves bytes only (the pyais ``stream`` pattern): ``read(timeout_s)`` returns what
arrived (``b""`` when nothing did within the timeout; one datagram per call on UDP, see
``datagrams``), ``send(data)`` never blocks and never raises for I/O trouble (a full peer or a
link that is down drops and counts), ``close()``. Cutting bytes into NMEA lines or MAVLink
messages is companion.io.framing's job; reader threads for the live companion are in
companion.io.readers; the bridge calls ``read(0)`` from its step loop.

A peer that goes away is counted (``status()``), logged once per new kind of failure, and
retried with backoff; nothing here raises into the caller after ``open_link`` accepted the URL
and the local end (a bound port, a file) could be opened.
"""

from __future__ import annotations

import errno
import logging
import os
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("companion.io.links")

MAX_BACKLOG_BYTES = 65536  # per TCP peer: ~2 s of a busy NMEA stream; beyond it drop, never stall
RCVBUF_BYTES = 4 << 20     # asked for each UDP socket: a 10k sentences/s burst fits (kernel may cap)
_LINUX = os.uname().sysname == "Linux"
_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40 if _LINUX else None)
# the kernel's receive time of each datagram (Linux SO_TIMESTAMPNS = SCM_TIMESTAMPNS, a timespec)
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if _LINUX else None)
_TIMESPEC = struct.Struct("@ll")
STAMP_SANITY_S = 5.0       # a kernel stamp further than this from time.time() is not used


class LinkUrlError(ValueError):
    """A URL that cannot be a link; the message says what to type instead."""


UrlError = LinkUrlError  # the bridge's older name


@dataclass(frozen=True)
class LinkUrl:
    scheme: str   # udpin | udpout | tcp | tcpin | serial | file
    host: str = ""
    port: int = 0
    path: str = ""  # serial device or file path
    baud: int = 0


_HELP = ("type udpout:HOST:PORT, udpin:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
         "serial:/dev/ttyUSB0:4800 or file:PATH (e.g. udpout:127.0.0.1:10110)")


def parse_url(url: str, default_port: int | None = None, default_baud: int | None = None,
              default_host: str = "127.0.0.1") -> LinkUrl:
    """Parse a link URL; raise LinkUrlError with a one-line fix. A missing port (baud) is an
    error unless ``default_port`` (``default_baud``) is given."""
    u = url.strip()
    scheme, sep, rest = u.partition(":")
    scheme = scheme.lower()
    if scheme in ("udp", "udpin", "udpout", "tcp", "tcpin"):
        host, sep2, port_s = rest.rpartition(":")
        if not sep2:
            host, port_s = rest, ""
        if not port_s and default_port is not None:
            port = default_port
        elif port_s.isdigit() and 0 <= int(port_s) <= 65535:
            port = int(port_s)
        else:
            raise LinkUrlError(f"bad link {url!r}: the port is missing or not a number; {_HELP}")
        if not host and scheme in ("udpout", "tcp"):
            if default_port is None:
                raise LinkUrlError(f"bad link {url!r}: {scheme} needs a host, e.g. {scheme}:127.0.0.1:{port}")
            host = default_host
        return LinkUrl("udpin" if scheme == "udp" else scheme, host or "0.0.0.0", port)
    if scheme == "file" and sep:
        return LinkUrl("file", path=rest)
    if scheme == "serial" or u.startswith("/dev/") or (u[:3].upper() == "COM" and u[3:4].isdigit()):
        body = rest if scheme == "serial" else u
        dev, sep2, baud_s = body.rpartition(":")
        if not sep2 or not baud_s.isdigit():
            dev, baud_s = body, ""
        if not dev:
            raise LinkUrlError(f"bad serial link {url!r}: {_HELP}")
        if not baud_s and default_baud is None:
            raise LinkUrlError(f"bad link {url!r}: give the baud rate, e.g. serial:/dev/ttyUSB0:4800")
        return LinkUrl("serial", path=dev, baud=int(baud_s) if baud_s else int(default_baud or 0))
    if u and Path(u).is_file():
        return LinkUrl("file", path=u)
    raise LinkUrlError(f"bad link {url!r}: unknown kind; {_HELP}")


class Transport:
    """Common state: counters, failure logging, reconnect backoff. See the module docstring."""

    datagrams = False  # True: each read() is one datagram (whole lines, final newline optional)

    def __init__(self, name: str) -> None:
        self.name = name
        self.connected = False
        self.finished = False     # a file read to its end
        self.rx_bytes = 0
        self.sent_bytes = 0
        self.dropped_bytes = 0    # send side: peer slow, link down
        self.rx_dropped = 0       # receive side: datagrams the kernel dropped (SO_RXQ_OVFL)
        self.errors = 0
        self.reconnects = 0
        self.last_error = ""
        self._lock = threading.Lock()
        self._closed = False
        self._attempt = 0
        self._next_try = 0.0

    # -- interface ---------------------------------------------------------------------------
    def read(self, timeout_s: float = 0.0) -> bytes:  # pragma: no cover - overridden
        raise NotImplementedError

    def send(self, data: bytes) -> None:
        self.dropped_bytes += len(data)

    def close(self) -> None:
        self._closed = True

    def status(self) -> dict:
        return {"name": self.name, "connected": self.connected, "finished": self.finished,
                "rx_bytes": self.rx_bytes, "sent_bytes": self.sent_bytes,
                "dropped_bytes": self.dropped_bytes, "rx_dropped": self.rx_dropped,
                "errors": self.errors, "reconnects": self.reconnects, "last_error": self.last_error}

    # -- for subclasses ----------------------------------------------------------------------
    def _fail(self, what: str, exc: BaseException | str) -> None:
        self.errors += 1
        self.connected = False
        msg = f"{what}: {exc}"
        if msg != self.last_error:  # each new kind of failure once, not every retry
            log.warning("link %s %s", self.name, msg)
        self.last_error = msg

    def _schedule_retry(self) -> None:
        self._attempt += 1
        self._next_try = time.monotonic() + min(5.0, 0.1 * 2 ** min(self._attempt, 6))

    def _wait_retry(self, timeout_s: float) -> bool:
        """True when a (re)connect attempt is due now; else sleep at most ``timeout_s``."""
        dt = self._next_try - time.monotonic()
        if dt <= 0:
            return True
        if timeout_s > 0:
            time.sleep(min(dt, timeout_s))
        return self._next_try <= time.monotonic()


def _readable(sock: socket.socket, timeout_s: float) -> bool:
    try:
        r, _, _ = select.select([sock], [], [], max(0.0, timeout_s))
    except (OSError, ValueError):  # closed under us by close()
        return False
    return bool(r)


class _Udp(Transport):
    """UDP socket with a large receive buffer, the kernel's drop counter (SO_RXQ_OVFL) and
    its receive time of each datagram (SO_TIMESTAMPNS, ``rx_stamp_s`` after each ``read``:
    a reader may then read late without changing the times)."""

    datagrams = True

    def __init__(self, name: str, bind: tuple[str, int], reuse: bool) -> None:
        super().__init__(name)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if reuse:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        except OSError:
            pass
        self.rcvbuf_bytes = s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self._ovfl = self._option(s, _SO_RXQ_OVFL)
        self.kernel_stamps = self._option(s, _SO_TIMESTAMPNS)
        self.rx_stamp_s: float | None = None   # kernel receive time of the last datagram read
        self._anc_bytes = socket.CMSG_SPACE(4) + socket.CMSG_SPACE(_TIMESPEC.size)
        s.bind(bind)
        s.setblocking(False)
        self.sock = s
        self.port = s.getsockname()[1]
        self.connected = True
        self.peers: list[tuple[str, int]] = []

    @staticmethod
    def _option(s: socket.socket, opt: int | None) -> bool:
        if opt is None:
            return False
        try:
            s.setsockopt(socket.SOL_SOCKET, opt, 1)
        except OSError:
            return False
        return True

    def _recv(self) -> tuple[bytes, tuple | None]:
        if not (self._ovfl or self.kernel_stamps):
            data, peer = self.sock.recvfrom(65536)
            return data, peer
        data, anc, _flags, peer = self.sock.recvmsg(65536, self._anc_bytes)
        stamp = None
        for level, typ, cdata in anc:
            if level != socket.SOL_SOCKET:
                continue
            if typ == _SO_RXQ_OVFL and len(cdata) >= 4:
                # the kernel's running count of datagrams dropped on this socket
                self.rx_dropped = struct.unpack("I", cdata[:4])[0]
            elif typ == _SO_TIMESTAMPNS and len(cdata) >= _TIMESPEC.size:
                sec, nsec = _TIMESPEC.unpack_from(cdata)
                stamp = sec + nsec * 1e-9
        if stamp is not None and not abs(stamp - time.time()) <= STAMP_SANITY_S:
            stamp = None   # not the realtime clock (an unknown platform's option numbers)
        self.rx_stamp_s = stamp
        return data, peer

    def read(self, timeout_s: float = 0.0) -> bytes:
        if self._closed:
            return b""
        if timeout_s > 0 and not _readable(self.sock, timeout_s):
            return b""
        self.rx_stamp_s = None
        try:
            data, peer = self._recv()
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as e:
            if e.errno != errno.ECONNREFUSED:  # ICMP port unreachable from our last send: normal
                self._fail("udp recv", e)
            return b""
        if peer is not None and peer not in self.peers and len(self.peers) < 16:
            self.peers.append(peer)
        self.rx_bytes += len(data)
        return data

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, addr)
            self.sent_bytes += len(data)
        except OSError as e:
            # ECONNREFUSED (nobody listening), ENOBUFS: normal for UDP, counted
            self.dropped_bytes += len(data)
            if e.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS):
                self._fail("udp send", e)

    def close(self) -> None:
        super().close()
        self.sock.close()


class UdpOut(_Udp):
    """Send datagrams to HOST:PORT from an ephemeral port; replies to it are read back.
    ``hello`` (e.g. CR LF) is sent once so that a peer answering its senders learns us."""

    def __init__(self, host: str, port: int, hello: bytes = b"") -> None:
        super().__init__(f"udpout:{host}:{port}", ("0.0.0.0", 0), reuse=False)
        self.addr = (host, port)
        if hello:
            self._sendto(hello, self.addr)

    def send(self, data: bytes) -> None:
        self._sendto(data, self.addr)


class UdpIn(_Udp):
    """Listen on HOST:PORT; ``send`` goes to every peer heard so far (as pymavlink's udpin)."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__(f"udpin:{host}:{port}", (host, port), reuse=True)
        self.name = f"udpin:{host}:{self.port}"

    def send(self, data: bytes) -> None:
        if not self.peers:
            self.dropped_bytes += len(data)
        for p in list(self.peers):
            self._sendto(data, p)


class _Peer:
    """One TCP connection with a bounded send backlog (oldest bytes dropped beyond it)."""

    __slots__ = ("sock", "addr", "backlog")

    def __init__(self, sock: socket.socket, addr) -> None:
        sock.setblocking(False)
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass
        self.sock = sock
        self.addr = addr
        self.backlog = bytearray()


class _TcpBase(Transport):
    def __init__(self, name: str, max_backlog: int) -> None:
        super().__init__(name)
        self.max_backlog = max_backlog

    def _queue(self, p: _Peer, data: bytes) -> None:
        p.backlog += data
        if len(p.backlog) > self.max_backlog:
            over = len(p.backlog) - self.max_backlog
            del p.backlog[:over]
            if self.dropped_bytes == 0:
                log.warning("link %s: peer %s is slow; dropping its oldest data", self.name, p.addr)
            self.dropped_bytes += over

    def _flush(self, p: _Peer) -> bool:
        """Write what the peer's socket takes now; False when the peer is gone."""
        while p.backlog:
            try:
                n = p.sock.send(p.backlog)
            except (BlockingIOError, InterruptedError):
                return True
            except OSError:
                return False
            self.sent_bytes += n
            del p.backlog[:n]
        return True

    @staticmethod
    def _recv(p: _Peer) -> bytes | None:
        """Bytes from the peer (b"" none now), None when it closed or failed."""
        try:
            data = p.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            return None
        return data or None


class TcpClient(_TcpBase):
    """TCP client; connects (and reconnects, with backoff) from ``read``. ``send`` while the
    connection is down drops and counts; it never reconnects in the caller's thread."""

    def __init__(self, host: str, port: int, max_backlog: int = MAX_BACKLOG_BYTES,
                 connect_timeout_s: float = 2.0) -> None:
        super().__init__(f"tcp:{host}:{port}", max_backlog)
        self.addr = (host, port)
        self.connect_timeout_s = connect_timeout_s
        self.peer: _Peer | None = None

    def _connect(self) -> None:
        try:
            s = socket.create_connection(self.addr, timeout=self.connect_timeout_s)
        except OSError as e:
            self._fail("tcp connect", e)
            self._schedule_retry()
            return
        with self._lock:
            self.peer = _Peer(s, self.addr)
            if self._attempt or self.reconnects:
                self.reconnects += 1
            self._attempt = 0
            self.connected = True

    def _drop(self, why: str) -> None:
        with self._lock:
            p, self.peer = self.peer, None
        if p is not None:
            try:
                p.sock.close()
            except OSError:
                pass
        self._fail("tcp", why)
        self._schedule_retry()

    def read(self, timeout_s: float = 0.0) -> bytes:
        if self._closed:
            return b""
        p = self.peer
        if p is None:
            if self._wait_retry(timeout_s) and not self._closed:
                self._connect()
            return b""
        if timeout_s > 0 and not _readable(p.sock, timeout_s):
            return b""
        data = self._recv(p)
        if data is None:
            self._drop("peer closed the connection")
            return b""
        with self._lock:
            if p.backlog and not self._flush(p):
                pass  # the next recv reports it
        self.rx_bytes += len(data)
        return data

    def send(self, data: bytes) -> None:
        with self._lock:
            p = self.peer
            if p is None:
                self.dropped_bytes += len(data)
                return
            self._queue(p, data)
            self._flush(p)

    def close(self) -> None:
        super().close()
        with self._lock:
            p, self.peer = self.peer, None
        if p is not None:
            p.sock.close()


class TcpServer(_TcpBase):
    """TCP server: every connected client gets the whole stream (backlog capped, oldest
    dropped); clients come and go; ``read`` returns what any client sent. Never blocks."""

    def __init__(self, host: str, port: int, max_backlog: int = MAX_BACKLOG_BYTES) -> None:
        super().__init__(f"tcpin:{host}:{port}", max_backlog)
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((host, port))
        srv.listen(8)
        srv.setblocking(False)
        self.srv = srv
        self.port = srv.getsockname()[1]
        self.name = f"tcpin:{host}:{self.port}"
        self.clients: list[_Peer] = []
        self.accepted = 0
        self.disconnected = 0

    def _accept(self) -> None:
        while True:
            try:
                sock, addr = self.srv.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:
                self._fail("accept", e)
                return
            with self._lock:
                self.clients.append(_Peer(sock, addr))
                self.accepted += 1
                self.connected = True
            log.info("link %s: client %s connected", self.name, addr)

    def _drop_client(self, c: _Peer, why: str) -> None:
        try:
            c.sock.close()
        except OSError:
            pass
        with self._lock:
            if c in self.clients:
                self.clients.remove(c)
                self.disconnected += 1
                self.reconnects += 1
                self.connected = bool(self.clients)
        log.info("link %s: client %s gone (%s)", self.name, c.addr, why)

    def poll(self) -> None:
        """Accept new clients, flush backlogs (``read`` does this too)."""
        if self._closed:
            return
        self._accept()
        for c in list(self.clients):
            with self._lock:
                ok = self._flush(c)
            if not ok:
                self._drop_client(c, "send failed")

    def read(self, timeout_s: float = 0.0) -> bytes:
        if self._closed:
            return b""
        if timeout_s > 0:
            try:
                select.select([self.srv] + [c.sock for c in self.clients], [], [], timeout_s)
            except (OSError, ValueError):
                return b""
        self.poll()
        chunks = []
        for c in list(self.clients):
            while True:
                data = self._recv(c)
                if data is None:
                    self._drop_client(c, "closed")
                    break
                if not data:
                    break
                chunks.append(data)
        out = b"".join(chunks)
        self.rx_bytes += len(out)
        return out

    def send(self, data: bytes) -> None:
        if not self.clients:
            self.dropped_bytes += len(data)
        for c in list(self.clients):
            with self._lock:
                self._queue(c, data)
                ok = self._flush(c)
            if not ok:
                self._drop_client(c, "send failed")

    def close(self) -> None:
        super().close()
        for c in list(self.clients):
            self._drop_client(c, "closing")
        self.srv.close()


class SerialPort(Transport):
    """pyserial port, reopened (with backoff) when it fails or is unplugged; writes never
    block (write_timeout 0: a full output buffer drops and counts)."""

    def __init__(self, device: str, baud: int, must_open: bool = False) -> None:
        super().__init__(f"serial:{device}:{baud}")
        import serial  # pyserial, only for serial links

        self._serial = serial
        self.device, self.baud = device, baud
        self.port = None
        if must_open:
            self.port = serial.Serial(device, baud, timeout=0, write_timeout=0)
            self.connected = True
        else:
            self._open()

    def _open(self) -> None:
        try:
            self.port = self._serial.Serial(self.device, self.baud, timeout=0, write_timeout=0)
        except (OSError, self._serial.SerialException) as e:
            self._fail("serial open", e)  # unplugged: retried until it comes back
            self._schedule_retry()
            return
        if self.errors:
            self.reconnects += 1
        self._attempt = 0
        self.connected = True

    def _lost(self, e) -> None:
        self._fail("serial", e)
        try:
            self.port.close()
        except Exception:  # noqa: BLE001 - already broken
            pass
        self.port = None
        self._schedule_retry()

    def read(self, timeout_s: float = 0.0) -> bytes:
        if self._closed:
            return b""
        if self.port is None:
            if self._wait_retry(timeout_s) and not self._closed:
                self._open()
            return b""
        try:
            n = self.port.in_waiting
            if not n and timeout_s > 0:
                self.port.timeout = timeout_s
                data = self.port.read(1)
                self.port.timeout = 0
                n = self.port.in_waiting
                data += self.port.read(n) if n else b""
            else:
                data = self.port.read(n) if n else b""
        except (OSError, self._serial.SerialException) as e:
            self._lost(e)
            return b""
        self.rx_bytes += len(data)
        return data

    def send(self, data: bytes) -> None:
        port = self.port
        if port is None:
            self.dropped_bytes += len(data)
            return
        try:
            n = port.write(data)
            self.sent_bytes += n or 0
            if n is not None and n < len(data):
                self.dropped_bytes += len(data) - n
        except self._serial.SerialTimeoutException:
            self.dropped_bytes += len(data)
        except (OSError, self._serial.SerialException) as e:
            self.dropped_bytes += len(data)
            self._lost(e)

    def close(self) -> None:
        super().close()
        if self.port is not None:
            try:
                self.port.close()
            except Exception:  # noqa: BLE001 - closing must not hide the real error
                pass


class FileSource(Transport):
    """A file read once, in chunks, as fast as the reader asks; then ``finished``."""

    def __init__(self, path: str) -> None:
        super().__init__(f"file:{path}")
        self.path = path
        self._fh = None
        try:
            self._fh = open(path, "rb")
            self.connected = True
        except OSError as e:
            self._fail("open", e)
            self.finished = True

    def read(self, timeout_s: float = 0.0) -> bytes:
        if self._fh is None:
            if timeout_s > 0:
                time.sleep(timeout_s)
            return b""
        data = self._fh.read(65536)
        if not data:
            self._fh.close()
            self._fh = None
            self.finished = True
            self.connected = False
        self.rx_bytes += len(data)
        return data

    def close(self) -> None:
        super().close()
        if self._fh is not None:
            self._fh.close()
            self._fh = None


def open_link(url: str | LinkUrl, default_port: int | None = None, default_baud: int | None = None,
              hello: bytes = b"", serial_must_open: bool = False) -> Transport:
    """Open a transport from its URL. Raises LinkUrlError for a bad URL and OSError when the
    local end cannot be had (a port in use); a remote peer that is not there yet, or a
    serial device not plugged in (unless ``serial_must_open``), is retried instead."""
    u = url if isinstance(url, LinkUrl) else parse_url(url, default_port, default_baud)
    if u.scheme == "udpout":
        return UdpOut(u.host, u.port, hello=hello)
    if u.scheme == "udpin":
        return UdpIn(u.host, u.port)
    if u.scheme == "tcp":
        return TcpClient(u.host, u.port)
    if u.scheme == "tcpin":
        return TcpServer(u.host, u.port)
    if u.scheme == "serial":
        return SerialPort(u.path, u.baud, must_open=serial_must_open)
    return FileSource(u.path)


__all__ = ["FileSource", "LinkUrl", "LinkUrlError", "SerialPort", "TcpClient", "TcpServer",
           "Transport", "UdpIn", "UdpOut", "UrlError", "open_link", "parse_url"]
