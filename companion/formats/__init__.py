"""File and wire formats, one definition each: NMEA log lines (TAG block, Signal K), tlog records,
the predictions JSON Lines file, the PREDPATH advisory encoding and its decoder, the NMEA WPL
advisory, the parameter and state CSVs, the truth CSVs the simulator writes. Pure functions and
small writers; depends only on core.
"""
