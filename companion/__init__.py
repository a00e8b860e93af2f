"""Marine autopilot companion (after Pollard, NPS 2003).

Sans-I/O core (parsers, pre-filter, identification, current, prediction) plus thin I/O
adapters (transports, tlog, MAVLink/NMEA out) and the ``companion`` command line.
"""

__version__ = "0.1.0"
