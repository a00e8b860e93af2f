"""Identified-parameter CSV (``--params-csv``): one row per update or at a set rate,
named columns from ``IdentifiedModel.params_row()`` (parameters, eigenvalues, biases, trace, cond)."""

from __future__ import annotations

import csv
import math
from typing import IO


class ParamsCsvWriter:
    """Writes ``params_row()`` dicts; the columns are fixed by the first row (a model's columns
    do not change during a run); missing values are written empty, extra keys are ignored."""

    def __init__(self, fh: IO[str], every_s: float = 0.0) -> None:
        self._fh = fh
        self.every_s = every_s
        self._w: csv.DictWriter | None = None
        self._last_t = -math.inf
        self.rows = 0

    def write(self, row: dict[str, float], force: bool = False) -> bool:
        """Write ``row`` if ``every_s`` has elapsed since the last one (by its ``t_s``)."""
        t = row.get("t_s", math.nan)
        if not force and self.every_s > 0 and math.isfinite(t) and t < self._last_t + self.every_s - 1e-9:
            return False
        if self._w is None:
            w = csv.DictWriter(self._fh, fieldnames=list(row), extrasaction="ignore", restval="")
            w.writeheader()   # kept only once written (a failed header is written again)
            self._w = w
        self._w.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else repr(float(v)))
                          for k, v in row.items()})
        if math.isfinite(t):
            self._last_t = t
        self.rows += 1
        return True

    def flush(self) -> None:
        self._fh.flush()
