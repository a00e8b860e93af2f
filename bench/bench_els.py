"""Full identifier updates per second (3 ELS MISO nc=5 + nonlinear surge) on one core, and
padasip FilterRLS per-update time on a regressor of the same size (docs/design.md sec. 5).
Prints figures; ``bench/budget.py`` calls the functions.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from companion.formats.truth import to_ship_state
from companion.ident.els import ElsConfig, MisoEstimator
from companion.ident.identify import IdentConfig, Identifier
from sim_bridge.sim.manoeuvres import thesis_excitation
from sim_bridge.sim.simulator import SimConfig, Simulator


class MisoTiming(NamedTuple):
    n_regressors: int
    ours_us: float       # one MisoEstimator.update
    padasip_us: float    # one padasip FilterRLS.adapt on a regressor of the same size


def identifier_updates_per_s(duration_s: float = 600.0, clock=time.perf_counter, rounds: int = 3) -> float:
    """Identifier.update calls per second on the thesis excitation (nonlinear ship, 5 Hz): the
    fastest of ``rounds`` fresh identifiers over the same states (load on the machine only slows)."""
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20, step_s=0.2), thesis_excitation())
    states = [to_ship_state(s) for s in sim.run(duration_s)]
    best = float("inf")
    for _ in range(rounds):
        ident = Identifier(IdentConfig(surge="nonlinear"))
        t0 = clock()
        for s in states:
            ident.update(s)
        best = min(best, clock() - t0)
    return len(states) / best


def miso_vs_padasip(n_updates: int = 20000, clock=time.perf_counter, rounds: int = 5) -> MisoTiming:
    """One sway-roll-yaw MISO (6 base + 5 noise terms) against padasip's RLS, same data. The two
    run in alternating rounds of ``n_updates / rounds`` and each figure is its fastest round, so
    other load on the machine affects both alike."""
    import padasip as pa

    n = 11
    rng = np.random.default_rng(0)
    X = rng.normal(size=(n_updates, n))
    Y = X @ rng.normal(size=n)
    est = MisoEstimator(n - 5, ElsConfig(nc=5))
    f = pa.filters.FilterRLS(n=n, mu=0.99, w="zeros")
    ours = pad = float("inf")
    for chunk in np.array_split(np.arange(n_updates), rounds):
        Xc, Yc = X[chunk], Y[chunk]
        t0 = clock()
        for x, y in zip(Xc, Yc):
            est.update(x[: n - 5], y)
        ours = min(ours, (clock() - t0) / len(chunk))
        t0 = clock()
        for x, y in zip(Xc, Yc):
            f.adapt(y, x)
        pad = min(pad, (clock() - t0) / len(chunk))
    return MisoTiming(n, 1e6 * ours, 1e6 * pad)


def main() -> None:
    rate = identifier_updates_per_s()
    print(f"Identifier.update (3 ELS nc=5 + surge): {rate:,.0f} updates/s "
          f"({1e6 / rate:.1f} us/update; goal >= 20,000/s)")
    m = miso_vs_padasip()
    print(f"one MisoEstimator update (n = {m.n_regressors}): {m.ours_us:.1f} us; padasip FilterRLS.adapt: "
          f"{m.padasip_us:.1f} us; ratio ours/padasip = {m.ours_us / m.padasip_us:.2f}")


if __name__ == "__main__":
    main()
