"""Held-order truth: what a prediction is scored against (docs/design.md sec. 7b).

Runs the main simulation and every ``every_s`` forks the true state, holds the present rudder
and RPM orders for ``horizon_s`` and records the path the ship would really sail. A prediction
made at t_start is scored against this path, not against the recorded future (in a zig-zag the
helm is reversed within the horizon). Forks continue the wave sequence of the main run.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from sim_bridge.sim.simulator import Simulator

HELD_COLUMNS = ("t_start_s", "t_offset_s", "north_m", "east_m", "lat_deg", "lon_deg",
                "psi_rad", "phi_rad")


@dataclass
class HeldPaths:
    """Paths as arrays: ``t_start_s`` (m,), ``t_offset_s`` (k,), the rest (m, k)."""

    t_start_s: np.ndarray
    t_offset_s: np.ndarray
    north_m: np.ndarray
    east_m: np.ndarray
    psi_rad: np.ndarray
    phi_rad: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray


def _steps(sim: Simulator, seconds: float, what: str) -> int:
    n = int(round(seconds / sim.h))
    if n <= 0 or abs(n * sim.h - seconds) > 1e-6 * max(1.0, seconds):
        raise ValueError(f"{what} {seconds} s must be a positive multiple of the step {sim.h} s")
    return n


def _held_iter(sim: Simulator, every_s: float, horizon_s: float, duration_s: float):
    every = _steps(sim, every_s, "held-truth interval")
    horizon = _steps(sim, horizon_s, "held-truth horizon")
    total = int(round(duration_s / sim.h))
    for k in range(total + 1):
        if k % every == 0:
            fork = sim.fork()
            yield sim.t_s, fork.advance_held(horizon)
        if k < total:
            sim.step()


def held_paths(sim: Simulator, every_s: float, horizon_s: float,
               duration_s: float) -> Iterator[tuple[float, ...]]:
    """Advance ``sim`` by ``duration_s``; yield rows (t_start_s, t_offset_s, north_m, east_m,
    lat_deg, lon_deg, psi_rad, phi_rad) for each fork step (offset 0 .. horizon)."""
    h = sim.h
    to_ll = sim.frame.to_latlon
    for t0, (nn, ee, pp, ff) in _held_iter(sim, every_s, horizon_s, duration_s):
        for j, (n, e, p, f) in enumerate(zip(nn, ee, pp, ff)):
            lat, lon = to_ll(n, e)
            yield (t0, j * h, n, e, lat, lon, p, f)


def held_paths_arrays(sim: Simulator, every_s: float, horizon_s: float,
                      duration_s: float) -> HeldPaths:
    """As :func:`held_paths` but returns numpy arrays (for benches and scoring)."""
    starts, N, E, P, F = [], [], [], [], []
    for t0, (nn, ee, pp, ff) in _held_iter(sim, every_s, horizon_s, duration_s):
        starts.append(t0)
        N.append(nn)
        E.append(ee)
        P.append(pp)
        F.append(ff)
    north, east = np.array(N), np.array(E)
    fr = sim.frame
    lat0, lon0 = fr.to_latlon(0.0, 0.0)
    # LocalFrame.to_latlon is linear in (north, east): evaluate via unit offsets
    dlat = fr.to_latlon(1.0, 0.0)[0] - lat0
    dlon = fr.to_latlon(0.0, 1.0)[1] - lon0
    k = north.shape[1] if north.size else 0
    return HeldPaths(np.array(starts), np.arange(k) * sim.h, north, east, np.array(P),
                     np.array(F), lat0 + north * dlat, lon0 + east * dlon)
