"""From raw input to measurements: the NMEA 0183 parser, the MAVLink decoder, the selection
between several sources of the same quantity. Sans-I/O: fed bytes or messages with receive
times; depends on core and formats.
"""
