"""The bridge's I/O: sensor models, NMEA and MAVLink output, the ArduPilot Rover emulation and
SITL JSON physics, fault injection, truth files.
"""
