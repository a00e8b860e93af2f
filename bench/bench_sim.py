"""Simulator speed: simulated seconds per wall second (goal >= 500x for nonlinear RK4 0.1 s)
and the cost of a fork + 120 s held-order path (the bench's bottleneck).

    .venv/bin/python bench/bench_sim.py
"""

from __future__ import annotations

import time

from sim_bridge.sim.held import held_paths_arrays
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def _rate(cfg: SimConfig, scenario: str, duration_s: float = 600.0, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        sim = Simulator(cfg, get_scenario(scenario))
        t0 = time.perf_counter()
        sim.run(duration_s)
        best = min(best, time.perf_counter() - t0)
    return duration_s / best


def main() -> None:
    print("simulated seconds per wall second (full TruthSample per step, best of 3, 600 s runs)")
    for label, cfg, scen in [
        ("nonlinear RK4 0.1 s zigzag20", SimConfig(), "zigzag20"),
        ("nonlinear RK4 0.1 s thesis + waves + current",
         SimConfig(rudder_limit_deg=20, waves=True, current_drift_kn=1.0, current_set_deg=90), "thesis"),
        ("nonlinear RK4 0.1 s twin", SimConfig(twin=True), "zigzag20"),
        ("nonlinear RK2 0.2 s (thesis setting)", SimConfig(integrator="rk2", step_s=0.2), "zigzag20"),
        ("linear RK4 0.1 s zigzag20", SimConfig(model="linear"), "zigzag20"),
    ]:
        print(f"  {label:48s} {_rate(cfg, scen):8.0f}x real time")

    sim = Simulator(SimConfig(), get_scenario("zigzag20"))
    sim.run(100.0)
    n = 20
    t0 = time.perf_counter()
    for _ in range(n):
        sim.fork().advance_held(1200)
    per = (time.perf_counter() - t0) / n
    print(f"fork + 120 s held path (nonlinear RK4 0.1 s): {per * 1e3:.1f} ms "
          f"({120.0 / per:.0f}x real time)")
    t0 = time.perf_counter()
    hp = held_paths_arrays(Simulator(SimConfig(), get_scenario("zigzag20")), 10.0, 120.0, 600.0)
    dt = time.perf_counter() - t0
    print(f"held_paths_arrays 600 s run, fork every 10 s, 120 s horizon: {dt:.2f} s wall "
          f"for {hp.north_m.shape[0]} paths")


if __name__ == "__main__":
    main()
