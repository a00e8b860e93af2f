"""The display's web server: the page, its static files and a Server-Sent Events stream
(docs/display.md). Standard library only (``http.server`` in a thread); nothing is fetched
from elsewhere at run time.

Routes: ``/`` the page, ``/static/NAME`` its files (package data), ``/events`` the SSE
stream (a full frame first, then one delta per publication; a client that fell behind gets
a full frame again), ``/frame.json`` the latest full frame, ``/health`` a liveness probe.

Bounded: at most ``max_clients`` open streams (others get 503), each waits on one shared
condition (no per-client queue can grow), and the server keeps only the latest frames.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import socket
import sys
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

log = logging.getLogger("companion.display")

STATIC_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                ".css": "text/css; charset=utf-8", ".svg": "image/svg+xml", ".png": "image/png",
                ".txt": "text/plain; charset=utf-8"}
KEEPALIVE_S = 15.0


class WebAddressError(ValueError):
    """A --web address that cannot be served (one line for the user)."""


def parse_web_address(text: str) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` -> (host, port); the host defaults to loopback."""
    t = text.strip()
    host, sep, port_s = t.rpartition(":")
    if not sep:
        host, port_s = "", t
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_s)
    except ValueError:
        raise WebAddressError(f"bad --web {text!r}: give HOST:PORT, e.g. 127.0.0.1:8080") from None
    if not 0 <= port <= 65535:
        raise WebAddressError(f"bad --web {text!r}: the port must be 0..65535")
    return host, port


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def free_to_serve(address: str) -> str | None:
    """None when ``address`` parses and can be bound now, else why not (one line)."""
    try:
        host, port = parse_web_address(address)
    except WebAddressError as e:
        return str(e)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((host, port))
    except OSError as e:
        return f"cannot serve on {host}:{port}: {e.strerror or e}"
    return None


class FrameHub:
    """The latest frames, shared by every stream. ``publish`` is called by the producer (the
    pipeline's thread); streams wait on the condition and read under it."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.seq = 0
        self.full_json = ""     # full frame at ``seq``
        self.delta_json = ""    # delta from seq - 1 to seq
        self.closed = False

    def publish(self, full: dict, delta: dict) -> None:
        full_j = json.dumps(full, separators=(",", ":"), allow_nan=False)
        delta_j = json.dumps(delta, separators=(",", ":"), allow_nan=False)
        with self.cond:
            self.seq += 1
            self.full_json, self.delta_json = full_j, delta_j
            self.cond.notify_all()

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()


class _Handler(BaseHTTPRequestHandler):
    server_version = "companion-display"
    protocol_version = "HTTP/1.1"

    def log_message(self, fmt, *args):  # noqa: D401 - quiet: one line per request would flood
        log.debug("web %s: " + fmt, self.client_address[0], *args)

    def do_GET(self):  # noqa: N802 - http.server's naming
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            return self._static("index.html")
        if path.startswith("/static/"):
            return self._static(path[len("/static/"):])
        if path == "/events":
            return self._events()
        if path == "/frame.json":
            hub = self.server.hub
            with hub.cond:
                body = hub.full_json or "{}"
            return self._send(HTTPStatus.OK, "application/json", body.encode("utf-8"))
        if path == "/health":
            return self._send(HTTPStatus.OK, "text/plain; charset=utf-8", b"ok\n")
        self._send(HTTPStatus.NOT_FOUND, "text/plain; charset=utf-8", b"not found\n")

    def _send(self, status, ctype: str, body: bytes) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-cache")
        self.end_headers()
        self.wfile.write(body)

    def _static(self, name: str) -> None:
        ext = "." + name.rsplit(".", 1)[-1] if "." in name else ""
        if "/" in name or "\\" in name or name.startswith(".") or ext not in STATIC_TYPES:
            return self._send(HTTPStatus.NOT_FOUND, "text/plain; charset=utf-8", b"not found\n")
        try:
            body = resources.files("companion.display").joinpath("static", name).read_bytes()
        except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
            return self._send(HTTPStatus.NOT_FOUND, "text/plain; charset=utf-8", b"not found\n")
        self._send(HTTPStatus.OK, STATIC_TYPES[ext], body)

    def _events(self) -> None:
        srv = self.server
        with srv.clients_lock:
            if srv.clients >= srv.max_clients:
                return self._send(HTTPStatus.SERVICE_UNAVAILABLE, "text/plain; charset=utf-8",
                                  b"too many open pages\n")
            srv.clients += 1
        try:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-cache")
            self.send_header("Connection", "close")
            self.end_headers()
            self.close_connection = True
            self._stream(srv.hub)
        except (TimeoutError, BrokenPipeError, ConnectionResetError, OSError):
            pass   # the page went away: normal
        finally:
            with srv.clients_lock:
                srv.clients -= 1

    def _stream(self, hub: FrameHub) -> None:
        sent = 0
        last_write = time.monotonic()
        self.wfile.write(b"retry: 2000\n\n")
        while True:
            with hub.cond:
                if not hub.closed and hub.seq == sent:
                    hub.cond.wait(timeout=KEEPALIVE_S)
                if hub.closed:
                    return
                seq = hub.seq
                body = None
                if seq != sent and hub.full_json:
                    body = hub.delta_json if (sent and seq == sent + 1) else hub.full_json
            if body is not None:
                self.wfile.write(b"data: " + body.encode("utf-8") + b"\n\n")
                self.wfile.flush()
                sent = seq
                last_write = time.monotonic()
            elif time.monotonic() - last_write >= KEEPALIVE_S:
                self.wfile.write(b": keepalive\n\n")   # an idle stream is dropped by proxies
                self.wfile.flush()
                last_write = time.monotonic()


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, addr, hub: FrameHub, max_clients: int) -> None:
        self.address_family = socket.AF_INET6 if ":" in addr[0] else socket.AF_INET
        super().__init__(addr, _Handler)
        self.hub = hub
        self.max_clients = max_clients
        self.clients = 0
        self.clients_lock = threading.Lock()
        self.request_errors = 0
        self._told: set[str] = set()

    def handle_error(self, request, client_address) -> None:
        """A failed request is that client's problem: counted, told once per kind of error in
        the log, never socketserver's traceback on stderr (a browser that goes away mid-write
        is the usual one)."""
        exc = sys.exc_info()[1]
        self.request_errors += 1
        kind = type(exc).__name__
        if isinstance(exc, ConnectionError) or kind in self._told:
            return
        self._told.add(kind)
        log.warning("display: a request from %s failed (%s: %s); further ones of this kind not told",
                    client_address[0] if client_address else "?", kind, exc)


class WebServer:
    """Serve the display on ``host:port`` from a background thread."""

    def __init__(self, host: str, port: int, max_clients: int = 8) -> None:
        self.hub = FrameHub()
        try:
            self._srv = _Server((host, port), self.hub, max_clients)
        except OSError as e:
            raise WebAddressError(f"cannot serve the display on {host}:{port}: {e.strerror or e}") from None
        self.host, self.port = self._srv.server_address[:2]
        self._t = threading.Thread(target=self._srv.serve_forever, kwargs={"poll_interval": 0.2},
                                   name="display-web", daemon=True)
        self._t.start()

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def clients(self) -> int:
        return self._srv.clients

    def stop(self) -> None:
        self.hub.close()
        self._srv.shutdown()
        self._srv.server_close()
        self._t.join(2.0)
