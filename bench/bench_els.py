"""Full identifier updates per second (3 ELS MISO nc=5 + nonlinear surge) on one core, and
padasip FilterRLS per-update time on a regressor of the same size (docs/design.md sec. 5). Prints figures."""

from __future__ import annotations

import time

import numpy as np

from companion.formats.truth import to_ship_state
from companion.ident.els import ElsConfig, MisoEstimator
from companion.ident.identify import IdentConfig, Identifier
from sim_bridge.sim.manoeuvres import thesis_excitation
from sim_bridge.sim.simulator import SimConfig, Simulator


def main() -> None:
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20, step_s=0.2), thesis_excitation())
    states = [to_ship_state(s) for s in sim.run(600.0)]
    ident = Identifier(IdentConfig(surge="nonlinear"))
    t0 = time.perf_counter()
    for s in states:
        ident.update(s)
    dt = time.perf_counter() - t0
    print(f"Identifier.update (3 ELS nc=5 + surge): {len(states) / dt:,.0f} updates/s "
          f"({1e6 * dt / len(states):.1f} us/update; goal >= 5,000/s)")

    n = 11                      # one sway-roll-yaw MISO: 6 base + 5 noise terms
    rng = np.random.default_rng(0)
    X = rng.normal(size=(20000, n))
    Y = X @ rng.normal(size=n)
    est = MisoEstimator(n - 5, ElsConfig(nc=5))
    t0 = time.perf_counter()
    for x, y in zip(X, Y):
        est.update(x[: n - 5], y)
    ours = (time.perf_counter() - t0) / len(X)
    import padasip as pa
    f = pa.filters.FilterRLS(n=n, mu=0.99, w="zeros")
    t0 = time.perf_counter()
    for x, y in zip(X, Y):
        f.adapt(y, x)
    pad = (time.perf_counter() - t0) / len(X)
    print(f"one MisoEstimator update (n = {n}): {1e6 * ours:.1f} us; padasip FilterRLS.adapt: "
          f"{1e6 * pad:.1f} us; ratio ours/padasip = {ours / pad:.2f}")


if __name__ == "__main__":
    main()
