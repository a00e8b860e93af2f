"""Truth CSV and held-order truth CSV writers, shared by ``sim-bridge run`` with and without
the sensor bridge, so a streamed run leaves the same truth files as a plain one."""

from __future__ import annotations

from companion.formats.truth import TruthSample
from sim_bridge.sim.held import HELD_COLUMNS


def _fmt(x: float) -> str:
    return repr(x)   # shortest round-trip: bit-exact CSV


HELD_EVERY_S = 10.0
HELD_HORIZON_S = 120.0


class TruthFiles:
    """Call ``record(sim)`` once per simulator step, before stepping: writes the truth row and,
    every ``every_s``, the held-order fork (orders held for ``horizon_s``, docs/design.md sec. 7b).

    Defaults: a fork every 10 s, held for 120 s plus the fork interval, so a 120 s prediction
    made at any instant until the next fork still has its held-order end point (``companion
    report`` scores a prediction at t against the fork before it, at t + 120 s)."""

    def __init__(self, sim, truth_csv: str | None, held_csv: str | None,
                 every_s: float | None = None, horizon_s: float | None = None) -> None:
        self.sim = sim
        every_s = HELD_EVERY_S if every_s is None else every_s
        horizon_s = HELD_HORIZON_S + every_s if horizon_s is None else horizon_s
        self.every = max(1, int(round(every_s / sim.h)))
        self.horizon = max(1, int(round(horizon_s / sim.h)))
        self.k = 0
        self._truth = self._held = None
        try:
            if truth_csv:
                self._truth = open(truth_csv, "w", newline="")
                self._truth.write(",".join(TruthSample.columns()) + "\n")
            if held_csv:
                self._held = open(held_csv, "w", newline="")
                self._held.write(",".join(HELD_COLUMNS) + "\n")
        except OSError:
            self.close()
            raise

    def record(self, sim=None) -> TruthSample:
        sim = sim or self.sim
        s = sim.truth
        if self._truth is not None:
            self._truth.write(",".join(map(_fmt, s.row())) + "\n")
        if self._held is not None and self.k % self.every == 0:
            nn, ee, pp, ff = sim.fork().advance_held(self.horizon)
            to_ll = sim.frame.to_latlon
            t0, h = _fmt(s.t_s), sim.h
            for j in range(self.horizon + 1):
                lat, lon = to_ll(nn[j], ee[j])
                self._held.write(",".join((t0, _fmt(j * h), _fmt(nn[j]), _fmt(ee[j]), _fmt(lat),
                                           _fmt(lon), _fmt(pp[j]), _fmt(ff[j]))) + "\n")
        self.k += 1
        return s

    def close(self) -> None:
        for fh in (self._truth, self._held):
            if fh is not None:
                fh.close()
        self._truth = self._held = None
