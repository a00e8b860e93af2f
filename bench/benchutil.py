"""Measurement helpers shared by the bench scripts (run as ``python bench/NAME.py``, so this
folder is on sys.path)."""

from __future__ import annotations

import math
from pathlib import Path


def rss_mb(pid: int | str = "self") -> float:
    """Resident memory (VmRSS, /proc/PID/status) in MB; nan where /proc has no such entry."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan
