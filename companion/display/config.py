"""Settings of the live display (docs/display.md): the ``[display]`` section."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class DisplayConfig:
    """Live web display: address, chart tiles, roll limit, history bounds."""

    web: str = ""                  # HOST:PORT to serve the page on ("" = off); loopback unless asked
    tiles: str = ""                # chart tile URL template {z}/{x}/{y} ("" = metric grid, offline)
    roll_limit_deg: float = 20.0   # drawn against the predicted max roll (cargo / passengers)
    publish_hz: float = 1.0        # page updates per wall-clock second (replay at speed too)
    track_every_s: float = 2.0     # own-ship track decimation (input time)
    track_keep_s: float = 1800.0   # track kept on the server and the page (input time)
    plot_keep_s: float = 1800.0    # parameter / error plot history (input time)
    max_clients: int = 8           # open pages at once (each holds one server thread)

    def __post_init__(self) -> None:
        if not (0.05 <= self.publish_hz <= 20.0):
            raise ValueError("display.publish_hz must be within 0.05..20 (e.g. 1.0)")
        if self.track_every_s <= 0 or self.track_keep_s <= 0 or self.plot_keep_s <= 0:
            raise ValueError("display.track_every_s, track_keep_s and plot_keep_s must be positive")
        if not (1 <= self.max_clients <= 64):
            raise ValueError("display.max_clients must be within 1..64")
        if not (0.0 < self.roll_limit_deg < 90.0):
            raise ValueError("display.roll_limit_deg must be within 0..90 deg (e.g. 20.0)")
        if self.tiles and not ("{z}" in self.tiles and "{x}" in self.tiles and "{y}" in self.tiles):
            raise ValueError("display.tiles must be a URL template with {z}, {x} and {y}, "
                             "e.g. http://127.0.0.1:8081/tiles/{z}/{x}/{y}.png")
