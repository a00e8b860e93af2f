"""Pre-filtered state CSV (``--states-csv``): one row per estimator-grid state.

Columns: ShipState's scalar fields (named as the bridge's truth CSV: t_s, lat_deg, lon_deg,
u_mps, ...) plus ``valid`` (';'-joined names of the valid fields). Floats are written with
``repr`` (round-trips), NaN as ``nan``: the same states give the same bytes.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from pathlib import Path
from typing import IO

from companion.core.state import ShipState


def states_csv_columns() -> list[str]:
    return ShipState.csv_columns() + ["valid"]


def _fmt(x) -> str:
    if isinstance(x, float):
        return "nan" if math.isnan(x) else repr(x)
    if isinstance(x, frozenset):
        return ";".join(sorted(x))
    return str(x)


class StatesCsvWriter:
    def __init__(self, fh: IO[str]) -> None:
        self._cols = states_csv_columns()
        self._w = csv.writer(fh, lineterminator="\n")
        self._w.writerow(self._cols)
        self.rows = 0

    def write(self, s: ShipState) -> None:
        self._w.writerow([_fmt(getattr(s, c)) for c in self._cols])
        self.rows += 1


def write_states_csv(states: Iterable[ShipState], path: str | Path) -> int:
    """Write states to a CSV file; returns the number of rows."""
    with open(path, "w", newline="", encoding="ascii") as fh:
        w = StatesCsvWriter(fh)
        for s in states:
            w.write(s)
    return w.rows


__all__ = ["StatesCsvWriter", "states_csv_columns", "write_states_csv"]
