"""Software bridge that plays Fossen's containership (MSS container.m / Lcontainer.m) in place
of a ship's hardware: truth simulation, simulated sensors, NMEA 0183 and MAVLink streams,
ArduPilot SITL JSON physics."""

import os as _os

# The core does many tiny matrix operations: OpenBLAS threads only add contention there
# (measured: logm of a 4x4 went from 3.8 ms to 22 ms on a loaded 2-core machine).
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
