"""Running sums of the integrated regression (docs/design.md sec. 5; companion.ident.identify):
summing the one-step delta-form equations over the last m steps,
``x'[k] - x'[k-m] = sum_j tau_j theta . phi_j``, keeps the parameters but weights a state's
sensor noise by 1/(m tau) in the output and 1/m in the regressor."""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np


class _Step(NamedTuple):
    wx: np.ndarray     # tau-weighted regressor
    wt: float          # weight (tau, or dt for surge)
    dy: np.ndarray     # output change over the step


class IntegratedWindow:
    """``add`` one step's weighted regressor, its weight and output change; returns
    (sum wx / sum wt, sum dy / sum wt) once m steps are in, else (None, None). Sums are
    updated incrementally and recomputed exactly every 1000 steps (rounding drift)."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.steps: deque[_Step] = deque()
        self.n = 0
        self.sx: np.ndarray | None = None
        self.sy: np.ndarray | None = None
        self.st = 0.0

    def clear(self) -> None:
        self.steps.clear()
        self.sx = self.sy = None
        self.st = 0.0

    def add(self, wx: np.ndarray, wt: float, dy: np.ndarray):
        st = self.steps
        if self.sx is None or self.sy is None:
            self.sx, self.sy, self.st = np.zeros_like(wx), np.zeros_like(dy), 0.0
        st.append(_Step(wx, wt, dy))
        self.sx += wx
        self.st += wt
        self.sy += dy
        if len(st) > self.m:
            old = st.popleft()
            self.sx -= old.wx
            self.st -= old.wt
            self.sy -= old.dy
        self.n += 1
        if self.n % 1000 == 0:
            self.sx = sum(a.wx for a in st)
            self.st = sum(a.wt for a in st)
            self.sy = sum(a.dy for a in st)
        if len(st) < self.m:
            return None, None
        return self.sx / self.st, self.sy / self.st
