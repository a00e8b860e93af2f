"""Marine autopilot companion (after Pollard, NPS 2003).

Sans-I/O core (parsers, pre-filter, identification, current, prediction) plus thin I/O
adapters (transports, tlog, MAVLink/NMEA out) and the ``companion`` command line.
"""

import os as _os

# The core does many tiny matrix operations: OpenBLAS threads only add contention there
# (measured: logm of a 4x4 went from 3.8 ms to 22 ms on a loaded 2-core machine).
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
