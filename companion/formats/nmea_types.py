"""NMEA 0183 sentence types pynmea2 1.19 lacks (docs/protocols.md sec. 1.2), registered with
pynmea2 by subclassing ``TalkerSentence`` (its metaclass registers a type by class name).

Import this module before parsing or rendering THS, HRM or ROR. Defined once here so the
bridge (which renders them) and the companion (which parses them) share one definition.
"""

from __future__ import annotations

from decimal import Decimal

import pynmea2


class THS(pynmea2.TalkerSentence):
    """True heading and status (IEC 61162-1 ed. 5): heading deg T, mode A/E/M/S/V."""

    fields = (
        ("Heading", "heading", Decimal),
        ("Mode indicator", "mode"),  # A autonomous, E estimated, M manual, S simulator, V invalid
    )


class HRM(pynmea2.TalkerSentence):
    """Heel angle, roll period and roll amplitude (NMEA 4.10): heel + stbd."""

    fields = (
        ("Actual heel angle", "heel", Decimal),
        ("Roll period", "roll_period", Decimal),
        ("Roll amplitude port", "roll_amp_port", Decimal),
        ("Roll amplitude starboard", "roll_amp_stbd", Decimal),
        ("Status", "status"),
        ("Roll peak hold port", "peak_port", Decimal),
        ("Roll peak hold starboard", "peak_stbd", Decimal),
        ("Peak hold reset time", "reset_time"),
        ("Peak hold reset day", "reset_day"),
        ("Peak hold reset month", "reset_month"),
    )


class ROR(pynmea2.TalkerSentence):
    """Rudder order status: stbd (or single) rudder order deg ('-' = bow to port), status,
    port rudder order, status, command source location (B bridge, P port wing, ...)."""

    fields = (
        ("Starboard rudder order", "ror_starboard", Decimal),
        ("Starboard status", "ror_starboard_status"),
        ("Port rudder order", "ror_port", Decimal),
        ("Port status", "ror_port_status"),
        ("Command source", "source"),
    )


__all__ = ["THS", "HRM", "ROR"]
