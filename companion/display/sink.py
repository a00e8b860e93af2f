"""The display as a consumer of the pipeline's events (docs/display.md): the model and the web
server joined. ``companion run``, ``replay --web`` and ``demo`` hand it every event (``Sinks.add``); it
publishes a frame at most ``display.publish_hz`` times per wall-clock second, so a replay at
20x still updates the page once a second and costs the pipeline one frame per publication."""

from __future__ import annotations

import logging
import time

from companion.core.events import Event
from companion.display.model import DisplayModel
from companion.display.server import WebAddressError, WebServer, is_loopback, parse_web_address

log = logging.getLogger("companion.display")


class WebSink:
    """``handle(event)`` from the pipeline's thread (a sink, companion.engine.sinks);
    ``close()`` stops the server."""

    def __init__(self, cfg, address: str | None = None, clock=time.monotonic) -> None:
        d = cfg.display
        host, port = parse_web_address(address or d.web)
        if not is_loopback(host):
            # Asked for explicitly (a tablet on the bridge network): say what it means once.
            log.warning("display: serving on %s: anyone on that network can see the ship's position "
                        "(no password, plain HTTP); use 127.0.0.1 unless you need it", host)
        self.model = DisplayModel(d, cfg.ship, cfg.predict)
        self.server = WebServer(host, port, d.max_clients)
        self._clock = clock
        self._period = 1.0 / d.publish_hz
        self._next = -float("inf")
        self._pipe = None
        self.published = 0
        log.info("display: open %s", self.server.url)

    @property
    def url(self) -> str:
        return self.server.url

    def bind(self, pipeline) -> None:
        """The pipeline whose identified model the page describes (structure, state words)."""
        self._pipe = pipeline

    def handle(self, e: Event) -> None:
        self.model.handle(e)
        now = self._clock()
        if now >= self._next:
            self._next = now + self._period
            self.publish()

    def publish(self) -> None:
        if self._pipe is not None:
            self.model.bind_model(self._pipe.model)
        delta = self.model.frame(full=False)   # delta first: the full frame then marks the same point
        full = self.model.frame(full=True)
        self.server.hub.publish(full, delta)
        self.published += 1

    def close(self) -> None:
        try:
            self.publish()   # the last state, so a page left open shows how the run ended
        finally:
            self.server.stop()


def open_web(cfg, address: str | None = None, required: bool = True):
    """A WebSink, or None (with one line saying why) when it cannot start and is not
    ``required`` (the demo's default page). Raises WebAddressError otherwise."""
    try:
        return WebSink(cfg, address)
    except WebAddressError as e:
        if required:
            raise
        log.warning("display: %s; going on without the page (give --web HOST:PORT or --no-web)", e)
        return None


__all__ = ["WebSink", "open_web", "WebAddressError"]
