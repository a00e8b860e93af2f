"""Manoeuvre scenarios: helm and engine orders as a function of time and the true state.

A scenario is any object with ``commands(t_s, truth, psi0_rad) -> (delta_c_rad, n_c_rpm)``;
the simulator calls it at every sample *before* the step (docs/containership.md sec. 5.1 rule) and holds
the result over the step. ``n_c_rpm = None`` means "the simulator's nominal shaft speed n0".
An optional ``bind(n0_rpm)`` is called once by the simulator (on its own copy of the
scenario) so ratio-based orders know n0. Stateful scenarios (zig-zag) are deep-copied by the
simulator, so one instance may be reused.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

_EPS_T = 1e-6   # time tolerance: t = k*h may land a hair below a schedule time


class Scenario(Protocol):
    def commands(self, t_s: float, truth, psi0_rad: float) -> tuple[float, float | None]: ...


@dataclass
class ZigZag:
    """Zig-zag ``rudder_deg``/``heading_deg`` (docs/containership.md sec. 5.1 rule): command +A (stbd first)
    from ``start_s``; when the command is positive and the heading change from the heading at
    execute reaches +S, command -A; when negative and it reaches -S, command +A."""

    rudder_deg: float = 20.0
    heading_deg: float = 20.0
    first: str = "stbd"
    start_s: float = 0.0
    rpm: float | None = None
    rpm_ratio: float | None = None      # shaft order as a fraction of n0 (bound by the simulator)
    _sign: float = field(default=0.0, init=False, repr=False)
    _psi_ref: float | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.first not in ("stbd", "port"):
            raise ValueError(f"zig-zag first={self.first!r}; use 'stbd' or 'port'")

    def bind(self, n0_rpm: float) -> None:
        if self.rpm_ratio is not None:
            self.rpm = self.rpm_ratio * n0_rpm

    def commands(self, t_s, truth, psi0_rad):
        if t_s < self.start_s - _EPS_T:
            return 0.0, self.rpm
        if self._sign == 0.0:
            self._sign = 1.0 if self.first == "stbd" else -1.0
            self._psi_ref = psi0_rad if self.start_s <= _EPS_T else truth.psi_rad
        dpsi = truth.psi_rad - self._psi_ref
        s = math.radians(self.heading_deg)
        if self._sign > 0 and dpsi >= s:
            self._sign = -1.0
        elif self._sign < 0 and dpsi <= -s:
            self._sign = 1.0
        return self._sign * math.radians(self.rudder_deg), self.rpm


@dataclass
class TurningCircle:
    """Constant rudder ``rudder_deg`` (+ starboard) from ``start_s``."""

    rudder_deg: float = 35.0
    start_s: float = 0.0
    rpm: float | None = None

    def commands(self, t_s, truth, psi0_rad):
        if t_s < self.start_s - _EPS_T:
            return 0.0, self.rpm
        return math.radians(self.rudder_deg), self.rpm


@dataclass
class ShaftStep:
    """Rudder ``rudder_deg``; shaft n0 before ``at_s``, then ``to_rpm`` (or ``ratio`` * n0)."""

    at_s: float = 50.0
    ratio: float = 0.6
    to_rpm: float | None = None
    rudder_deg: float = 0.0
    n0_rpm: float | None = None

    def bind(self, n0_rpm: float) -> None:
        if self.n0_rpm is None:
            self.n0_rpm = n0_rpm

    def commands(self, t_s, truth, psi0_rad):
        d = math.radians(self.rudder_deg)
        if t_s < self.at_s - _EPS_T:
            return d, self.n0_rpm
        if self.to_rpm is not None:
            return d, self.to_rpm
        n0 = self.n0_rpm if self.n0_rpm is not None else truth.n_rpm
        return d, self.ratio * n0


class Schedule:
    """Piecewise-constant orders: rows ``(t_s, rudder_deg, rpm)``, each holding from its time
    until the next row's. ``rpm`` None / empty / nan = n0. Before the first row: 0 deg, n0.

    >>> Schedule([(0, 0, None), (30, 10, None), (60, -10, 60.0)])
    """

    def __init__(self, rows: Iterable[Sequence], name: str = "schedule") -> None:
        clean: list[tuple[float, float, float | None]] = []
        for i, row in enumerate(rows):
            if len(row) not in (2, 3):
                raise ValueError(f"schedule row {i + 1}: expected (t_s, rudder_deg[, rpm]), got {row!r}")
            t, d = float(row[0]), float(row[1])
            n = row[2] if len(row) == 3 else None
            n = None if n is None or (isinstance(n, float) and math.isnan(n)) else float(n)
            if clean and t < clean[-1][0]:
                raise ValueError(f"schedule row {i + 1}: time {t} s is before the previous row's "
                                 f"{clean[-1][0]} s; list rows in time order")
            if not (math.isfinite(t) and math.isfinite(d)):
                raise ValueError(f"schedule row {i + 1}: time and rudder must be finite numbers")
            clean.append((t, d, n))
        self.rows = clean
        self.name = name
        self._times = [r[0] for r in clean]
        self._i = -1
        self.n0_rpm: float | None = None

    def bind(self, n0_rpm: float) -> None:
        self.n0_rpm = n0_rpm

    @property
    def end_s(self) -> float:
        return self._times[-1] if self._times else 0.0

    def commands(self, t_s, truth, psi0_rad):
        # Times only move forward in a run: advance a cursor (restart if t went back).
        i = self._i
        if i >= 0 and t_s < self._times[i] - _EPS_T:
            i = -1
        while i + 1 < len(self._times) and self._times[i + 1] <= t_s + _EPS_T:
            i += 1
        self._i = i
        if i < 0:
            return 0.0, None
        _, d, n = self.rows[i]
        return math.radians(d), n

    @classmethod
    def from_csv(cls, path: str | Path) -> Schedule:
        """Read ``t_s,rudder_deg[,rpm]`` rows (a header line and ``#`` comments allowed)."""
        rows = []
        with open(path, newline="") as fh:
            for lineno, rec in enumerate(csv.reader(fh), start=1):
                if not rec or rec[0].strip().startswith("#"):
                    continue
                try:
                    t = float(rec[0])
                except ValueError:
                    if lineno == 1:
                        continue  # header
                    raise ValueError(f"{path}:{lineno}: time {rec[0]!r} is not a number; "
                                     "rows are t_s,rudder_deg[,rpm]") from None
                try:
                    d = float(rec[1])
                    n = float(rec[2]) if len(rec) > 2 and rec[2].strip() else None
                except (ValueError, IndexError):
                    raise ValueError(f"{path}:{lineno}: expected t_s,rudder_deg[,rpm], got "
                                     f"{','.join(rec)!r}") from None
                rows.append((t, d, n))
        if not rows:
            raise ValueError(f"{path}: no schedule rows; write lines t_s,rudder_deg[,rpm]")
        return cls(rows, name=Path(path).stem)


# Thesis-style excitation (fig. 5.14 / 5.22 spirit): (t_s, rudder_deg, rpm as fraction of n0).
THESIS_ROWS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 1.0),      # straight leg 0-30 s
    (30.0, 5.0, 1.0),     # +5 deg, 10 s pulse
    (40.0, 0.0, 1.0),
    (60.0, -5.0, 1.0),    # -5 deg, 3 s pulse (roll-mode excitation)
    (63.0, 0.0, 1.0),
    (80.0, 10.0, 1.0),    # +10 deg, 4 s
    (84.0, 0.0, 1.0),
    (110.0, -10.0, 1.0),  # -10 deg, 15 s
    (125.0, 0.0, 1.0),
    (150.0, 3.0, 1.0),    # +3 / -3 deg, 30 s each (sway-yaw, low frequency)
    (180.0, -3.0, 1.0),
    (210.0, 0.0, 1.0),
    (240.0, 20.0, 1.0),   # steady 20 deg starboard turn, 90 s
    (330.0, 0.0, 1.0),
    (360.0, 10.0, 1.0),   # rapid reversals +/-10 deg every 5 s
    (365.0, -10.0, 1.0),
    (370.0, 10.0, 1.0),
    (375.0, -10.0, 1.0),
    (380.0, 10.0, 1.0),
    (385.0, -10.0, 1.0),
    (390.0, 0.0, 1.0),
    (420.0, 0.0, 0.8),    # RPM change to 0.8 n0
    (440.0, -5.0, 0.8),   # pulses at reduced speed
    (448.0, 0.0, 0.8),
    (470.0, 8.0, 0.8),
    (476.0, 0.0, 0.8),
    (500.0, 0.0, 1.0),    # back to n0
    (520.0, -20.0, 1.0),  # -20 deg, 10 s
    (530.0, 0.0, 1.0),
    (550.0, 15.0, 1.0),   # short +/-15 deg pulses, 2 s
    (552.0, 0.0, 1.0),
    (570.0, -15.0, 1.0),
    (572.0, 0.0, 1.0),
)
THESIS_DURATION_S = 600.0


class _ThesisSchedule(Schedule):
    """Schedule whose rpm column is a fraction of n0, resolved at bind time."""

    def __init__(self, n0_rpm: float | None) -> None:
        super().__init__([(t, d, None) for t, d, _ in THESIS_ROWS], name="thesis")
        self._frac = [f for _, _, f in THESIS_ROWS]
        if n0_rpm is not None:
            self.bind(n0_rpm)

    def bind(self, n0_rpm: float) -> None:
        self.n0_rpm = n0_rpm
        self.rows = [(t, d, f * n0_rpm) for (t, d, _), f in zip(self.rows, self._frac)]


def thesis_excitation(n0_rpm: float | None = None) -> Schedule:
    """About 600 s of excitation in the spirit of thesis fig. 5.14/5.22 (see THESIS_ROWS and
    docs/simulator.md): straight leg 0-30 s; rudder pulses +5 (10 s), -5 (3 s), +10 (4 s),
    -10 (15 s); +3/-3 deg 30 s each; a steady 20 deg starboard turn 240-330 s; +/-10 deg
    reversals every 5 s 360-390 s; shaft to 0.8 n0 at 420 s with -5 (8 s) and +8 (6 s) pulses;
    back to n0 at 500 s; -20 deg 10 s at 520 s; +/-15 deg 2 s pulses at 550 and 570 s.
    Needs the 20 deg rudder limit to act as written (stock 10 deg clips the larger orders).
    ``n0_rpm`` None = the simulator's n0."""
    return _ThesisSchedule(n0_rpm)


class Then:
    """Scenario ``a`` until ``at_s``, then ``b`` (both bound to n0)."""

    def __init__(self, a, b, at_s: float) -> None:
        self.a, self.b, self.at_s = a, b, at_s

    def bind(self, n0_rpm: float) -> None:
        for x in (self.a, self.b):
            if hasattr(x, "bind"):
                x.bind(n0_rpm)

    def commands(self, t_s, truth, psi0_rad):
        return (self.a if t_s < self.at_s - _EPS_T else self.b).commands(t_s, truth, psi0_rad)


def random_helm(time_unit_s: float, seed: int = 0, duration_units: float = 30.0,
                max_rudder_deg: float = 20.0) -> Schedule:
    """A seeded random helm: rudder orders uniform in +-``max_rudder_deg`` held 1-4 L/U0 each
    (a helmsman's corrections and course changes), shaft at n0."""
    import numpy as np
    rng = np.random.default_rng(seed)
    rows, t = [(0.0, 0.0, None)], 2.0 * time_unit_s
    while t < duration_units * time_unit_s:
        rows.append((t, float(rng.uniform(-max_rudder_deg, max_rudder_deg)), None))
        t += float(rng.uniform(1.0, 4.0)) * time_unit_s
    return Schedule(rows, name=f"random_helm_seed{seed}")


# name: (factory(time_unit_s L/U0), duration in L/U0, description). Times scale with the
# ship: the containership's L/U0 = 25 s gives the reference runs' 600 s / 50 s.
_BUILTINS: dict[str, tuple[Callable[[float], object], float, str]] = {
    "zigzag10": (lambda T: ZigZag(10.0, 10.0), 24.0, "10/10 zig-zag, starboard first"),
    "zigzag20": (lambda T: ZigZag(20.0, 20.0), 24.0, "20/20 zig-zag, starboard first"),
    "zigzag20_port": (lambda T: ZigZag(20.0, 20.0, first="port"), 24.0, "20/20 zig-zag, port first"),
    "turn35": (lambda T: TurningCircle(35.0), 24.0, "+35 deg rudder turning circle (stbd)"),
    "turn35_pullout": (lambda T: Then(TurningCircle(35.0), Schedule([(0.0, 0.0, None)]), 15.0 * T), 30.0,
                       "+35 deg turn for 15 L/U0, then rudder amidships (pull-out)"),
    "turn_port20": (lambda T: TurningCircle(-20.0), 24.0, "-20 deg (port) steady turn"),
    "turn20": (lambda T: TurningCircle(20.0), 24.0, "+20 deg (starboard) steady turn"),
    "rpm_step": (lambda T: ShaftStep(2.0 * T, 0.6), 16.0, "straight, shaft to 0.6 n0 at 2 L/U0"),
    "rpm_change": (lambda T: Then(ZigZag(10.0, 10.0), ZigZag(10.0, 10.0, start_s=12.0 * T, rpm_ratio=0.6),
                                  12.0 * T), 30.0,
                   "10/10 zig-zag; shaft to 0.6 n0 at 12 L/U0 (zig-zag restarts there)"),
    "random_helm": (lambda T: random_helm(T), 30.0, "seeded random rudder orders held 1-4 L/U0"),
    "thesis": (lambda T: thesis_excitation(), THESIS_DURATION_S / 25.0,
               "thesis-style excitation (fig. 5.14/5.22), containership seconds"),
    "straight": (lambda T: Schedule([(0.0, 0.0, None)], name="straight"), 24.0, "straight, rudder 0"),
}
CONTAINERSHIP_TIME_S = 25.0   # 175 m / 7 m/s


def list_scenarios() -> list[str]:
    return list(_BUILTINS)


def describe_scenario(name: str) -> str:
    return _lookup(name)[2]


def default_duration_s(name: str, time_unit_s: float = CONTAINERSHIP_TIME_S) -> float:
    """The scenario's length in seconds for a ship whose L/U0 is ``time_unit_s``."""
    return _lookup(name)[1] * time_unit_s


def _lookup(name: str):
    try:
        return _BUILTINS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; choose one of: {', '.join(_BUILTINS)}") from None


def get_scenario(name: str, time_unit_s: float = CONTAINERSHIP_TIME_S):
    """A fresh instance of the built-in scenario ``name`` (see :func:`list_scenarios`), its
    times scaled to a ship whose L/U0 is ``time_unit_s``."""
    return _lookup(name)[0](time_unit_s)
