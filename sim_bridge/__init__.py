"""Software bridge that plays Fossen's containership (MSS container.m / Lcontainer.m) in place
of a ship's hardware: truth simulation, simulated sensors, NMEA 0183 and MAVLink streams,
ArduPilot SITL JSON physics."""
