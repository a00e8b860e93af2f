"""Byte transports for the bridge's outputs (and the MAVLink replies coming back).

URL syntax as pymavlink's: ``udpout:HOST:PORT`` (send datagrams; replies to our port are
read back), ``udpin:HOST:PORT`` (listen; send to whoever spoke last), ``tcpin:HOST:PORT``
(server: many clients, clients come and go), ``serial:/dev/ttyX:BAUD`` (pyserial; a
``/dev/...`` path alone also works, baud then 115200 for MAVLink / 4800 for NMEA).

Nothing here blocks: sockets are non-blocking, a slow TCP client gets a bounded backlog
(beyond it its oldest data are dropped and counted), a vanished receiver is counted and
logged rate-limited. ``send`` never raises for I/O trouble.
"""

from __future__ import annotations

import logging
import socket
import time
from dataclasses import dataclass

log = logging.getLogger(__name__)

MAX_BACKLOG_BYTES = 65536  # per TCP client: ~2 s of a busy NMEA stream; then drop, never stall


class UrlError(ValueError):
    """A link URL the user typed is malformed (message says what to type instead)."""


@dataclass(frozen=True)
class LinkUrl:
    kind: str          # udpout | udpin | tcpin | serial
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0


def parse_url(url: str, default_port: int = 10110, default_host: str = "127.0.0.1",
              default_baud: int = 115200) -> LinkUrl:
    """Parse a link URL; raise UrlError with a one-line hint when it is wrong."""
    hint = ("type udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT or serial:/dev/ttyX:BAUD "
            "(e.g. udpout:127.0.0.1:10110)")
    if url.startswith("/dev/"):
        url = "serial:" + url
    kind, sep, rest = url.partition(":")
    if not sep:
        raise UrlError(f"bad link {url!r}: {hint}")
    if kind in ("udpout", "udpin", "tcpin", "udp"):
        kind = "udpin" if kind == "udp" else kind
        host, sep2, port_s = rest.rpartition(":")
        if not sep2:
            host, port_s = rest, ""
        host = host or (default_host if kind == "udpout" else "0.0.0.0")
        try:
            port = int(port_s) if port_s else default_port
        except ValueError:
            raise UrlError(f"bad port in {url!r}: {hint}") from None
        if not 0 <= port <= 65535:
            raise UrlError(f"port out of range in {url!r}: {hint}")
        return LinkUrl(kind, host=host, port=port)
    if kind == "serial":
        dev, sep2, baud_s = rest.rpartition(":")
        if not sep2 or not baud_s.isdigit():
            dev, baud_s = rest, ""
        if not dev:
            raise UrlError(f"bad serial link {url!r}: {hint}")
        return LinkUrl("serial", device=dev, baud=int(baud_s) if baud_s else default_baud)
    raise UrlError(f"unknown link type {kind!r} in {url!r}: {hint}")


class _RateLimitedLog:
    def __init__(self, every_s: float = 10.0) -> None:
        self.every_s = every_s
        self._last: dict[str, float] = {}

    def __call__(self, key: str, msg: str, *args) -> None:
        now = time.monotonic()
        if now - self._last.get(key, -1e9) >= self.every_s:
            self._last[key] = now
            log.warning(msg, *args)


class Link:
    """Common interface: ``send(bytes)``, ``recv() -> bytes`` (may be empty), ``close()``."""

    name = "link"

    def __init__(self) -> None:
        self.sent_bytes = 0
        self.dropped_bytes = 0
        self.errors = 0
        self._warn = _RateLimitedLog()

    def send(self, data: bytes) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def recv(self) -> bytes:
        return b""

    def poll(self) -> None:
        """Housekeeping (accept clients, flush backlogs); called once per bridge step."""

    def close(self) -> None:  # pragma: no cover - interface
        pass


class UdpOutLink(Link):
    def __init__(self, host: str, port: int) -> None:
        super().__init__()
        self.name = f"udpout:{host}:{port}"
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        self.sock.setblocking(False)

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.addr)
            self.sent_bytes += len(data)
        except OSError as e:
            # ECONNREFUSED: nobody listening (ICMP port unreachable) - normal for UDP
            self.errors += 1
            self.dropped_bytes += len(data)
            self._warn("send", "%s: send failed (%s); %d errors so far", self.name, e, self.errors)

    def recv(self) -> bytes:
        chunks = []
        while True:
            try:
                chunks.append(self.sock.recv(65536))
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # e.g. ECONNREFUSED reported on recv
        return b"".join(chunks)

    def close(self) -> None:
        self.sock.close()


class UdpInLink(Link):
    """Listen on HOST:PORT; send to every peer that has sent us something (like udpin)."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.name = f"udpin:{host}:{self.port}"
        self.peers: list[tuple[str, int]] = []

    def send(self, data: bytes) -> None:
        for p in list(self.peers):
            try:
                self.sock.sendto(data, p)
                self.sent_bytes += len(data)
            except OSError:
                self.errors += 1
                self.dropped_bytes += len(data)

    def recv(self) -> bytes:
        chunks = []
        while True:
            try:
                data, peer = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if peer not in self.peers:
                self.peers.append(peer)
            chunks.append(data)
        return b"".join(chunks)

    def close(self) -> None:
        self.sock.close()


class _Client:
    __slots__ = ("sock", "addr", "backlog")

    def __init__(self, sock: socket.socket, addr) -> None:
        self.sock = sock
        self.addr = addr
        self.backlog = bytearray()


class TcpServerLink(Link):
    """TCP server: every connected client gets the whole stream; a client that does not
    read has its backlog capped at ``max_backlog`` bytes (oldest dropped), a client that
    goes away is removed. Never blocks."""

    def __init__(self, host: str, port: int, max_backlog: int = MAX_BACKLOG_BYTES) -> None:
        super().__init__()
        self.srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind((host, port))
        self.srv.listen(8)
        self.srv.setblocking(False)
        self.port = self.srv.getsockname()[1]
        self.name = f"tcpin:{host}:{self.port}"
        self.max_backlog = max_backlog
        self.clients: list[_Client] = []
        self.accepted = 0
        self.disconnected = 0

    def poll(self) -> None:
        while True:
            try:
                sock, addr = self.srv.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError as e:
                self._warn("accept", "%s: accept failed: %s", self.name, e)
                break
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients.append(_Client(sock, addr))
            self.accepted += 1
            log.info("%s: client %s connected", self.name, addr)
        for c in list(self.clients):
            self._flush(c)

    def _drop_client(self, c: _Client, why: str) -> None:
        try:
            c.sock.close()
        except OSError:
            pass
        if c in self.clients:
            self.clients.remove(c)
            self.disconnected += 1
            log.info("%s: client %s gone (%s)", self.name, c.addr, why)

    def _flush(self, c: _Client) -> None:
        while c.backlog:
            try:
                n = c.sock.send(c.backlog)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:
                self._drop_client(c, str(e))
                return
            self.sent_bytes += n
            del c.backlog[:n]

    def send(self, data: bytes) -> None:
        for c in list(self.clients):
            c.backlog += data
            if len(c.backlog) > self.max_backlog:
                over = len(c.backlog) - self.max_backlog
                del c.backlog[:over]
                self.dropped_bytes += over
                self._warn(f"slow{c.addr}", "%s: client %s is slow; dropped %d bytes so far",
                           self.name, c.addr, self.dropped_bytes)
            self._flush(c)

    def recv(self) -> bytes:
        chunks = []
        for c in list(self.clients):
            while True:
                try:
                    data = c.sock.recv(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as e:
                    self._drop_client(c, str(e))
                    break
                if not data:
                    self._drop_client(c, "closed")
                    break
                chunks.append(data)
        return b"".join(chunks)

    def close(self) -> None:
        for c in list(self.clients):
            self._drop_client(c, "bridge closing")
        self.srv.close()


class SerialLink(Link):
    """pyserial port, non-blocking both ways (write_timeout 0: a full buffer drops)."""

    def __init__(self, device: str, baud: int) -> None:
        super().__init__()
        import serial  # pyserial

        self.name = f"serial:{device}:{baud}"
        self._timeout_exc = serial.SerialTimeoutException
        self.port = serial.Serial(device, baud, timeout=0, write_timeout=0)

    def send(self, data: bytes) -> None:
        try:
            n = self.port.write(data)
            self.sent_bytes += n or 0
            if n is not None and n < len(data):
                self.dropped_bytes += len(data) - n
        except self._timeout_exc:
            self.dropped_bytes += len(data)
            self._warn("full", "%s: output buffer full; dropped %d bytes so far", self.name,
                       self.dropped_bytes)
        except OSError as e:
            self.errors += 1
            self._warn("err", "%s: write failed: %s", self.name, e)

    def recv(self) -> bytes:
        try:
            n = self.port.in_waiting
            return self.port.read(n) if n else b""
        except OSError as e:
            self.errors += 1
            self._warn("rerr", "%s: read failed: %s", self.name, e)
            return b""

    def close(self) -> None:
        self.port.close()


def open_link(url: str, default_port: int = 10110, default_baud: int = 115200) -> Link:
    """Open a link from its URL. Raises UrlError for a bad URL, OSError if it cannot open."""
    u = parse_url(url, default_port=default_port, default_baud=default_baud)
    if u.kind == "udpout":
        return UdpOutLink(u.host, u.port)
    if u.kind == "udpin":
        return UdpInLink(u.host, u.port)
    if u.kind == "tcpin":
        return TcpServerLink(u.host, u.port)
    return SerialLink(u.device, u.baud)


__all__ = ["Link", "LinkUrl", "UrlError", "parse_url", "open_link", "UdpOutLink", "UdpInLink",
           "TcpServerLink", "SerialLink"]
