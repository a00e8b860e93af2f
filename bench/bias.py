"""Sensor-bias bench: the identified rudder-bias estimate against the simulator's truth
(docs/design.md sec. 5, Pollard 2003 sec. V.E.2).

Each row: one ship through one manoeuvre with one sensor suite (noise-free or the default
noise) and a rudder-angle sensor bias (0 or 3 deg), fed as NMEA through
``companion.engine.pipeline.Pipeline`` with only ``[ship]`` filled in (as bench/fleet.py).
After a warm-up of 12 L/U0 the model's ``bias_rudder_rad`` is sampled every 0.1 L/U0;
the row prints the median and the largest |estimate - truth| (deg).

    nice .venv/bin/python bench/bias.py [--ships ...] [--manoeuvres ...] [--jobs 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import logging
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.fleet import EPOCH, MANOEUVRES, SHIPS, WARMUP_UNITS, companion_config  # noqa: E402
from companion.engine.pipeline import Pipeline  # noqa: E402
from sim_bridge.io.bridge import Bridge  # noqa: E402
from sim_bridge.io.nmea_out import NmeaRenderer  # noqa: E402
from sim_bridge.io.sensors import SensorConfig, SensorSuite  # noqa: E402
from sim_bridge.sim.manoeuvres import get_scenario  # noqa: E402
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402


def bias_errors(ship_key: str, manoeuvre: str, roll: bool, noise: bool, bias_deg: float,
                memory_LU: float | None = None, duration_units: float = 30.0, seed: int = 0) -> np.ndarray:
    """|rudder-bias estimate - truth| (deg), sampled every 0.1 L/U0 after the warm-up
    (nan where the model has no estimate)."""
    ship, scale = SHIPS[ship_key]
    sim = Simulator(SimConfig(ship=ship, scale=scale, seed=seed), None)
    spec = sim.ship
    T = spec.time_s
    base = SensorConfig.for_ship(spec, seed=seed, noise=noise)
    sensors = base if roll else base.without("roll")
    sensors = dataclasses.replace(sensors, rudder_bias_deg=bias_deg)
    sim = Simulator(SimConfig(ship=ship, scale=scale, seed=seed),
                    get_scenario(MANOEUVRES.get(manoeuvre, manoeuvre), T))
    bridge = Bridge(sim, SensorSuite(sensors), NmeaRenderer(), start_epoch_s=EPOCH)
    cfg = companion_config(spec, sensors)
    if memory_LU is not None:
        cfg = dataclasses.replace(cfg, identify=dataclasses.replace(cfg.identify, bias_memory_LU=memory_LU))
    pipe = Pipeline(cfg)
    errs = []
    next_t = WARMUP_UNITS * T
    for _ in range(int(round(duration_units * T / sim.h))):
        for o in bridge.step():
            pipe.feed_nmea(o.data.decode("ascii").strip(), EPOCH + o.t_s)
        if sim.truth.t_s >= next_t:
            next_t += 0.1 * T
            m = pipe.model
            b = m.bias_rudder_rad if m is not None else math.nan
            errs.append(abs(math.degrees(b) - bias_deg) if math.isfinite(b) else math.nan)
    return np.array(errs)


def _job(a):
    logging.disable(logging.WARNING)
    e = bias_errors(*a)
    f = e[np.isfinite(e)]
    return a, (float(np.median(f)) if len(f) else math.nan, float(f.max()) if len(f) else math.nan,
               int(np.isnan(e).sum()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ships", nargs="*", default=["containership", "kvlcc2"], choices=list(SHIPS))
    ap.add_argument("--manoeuvres", nargs="*", default=["zigzag20", "zigzag10", "random_helm"])
    ap.add_argument("--roll", nargs="*", default=["roll", "no_roll"])
    ap.add_argument("--noise", nargs="*", default=["noise", "clean"])
    ap.add_argument("--bias", nargs="*", type=float, default=[0.0, 3.0])
    ap.add_argument("--memory-LU", type=float, default=None,
                    help="identify.bias_memory_LU (0: the present bias terms unaveraged)")
    ap.add_argument("--jobs", type=int, default=1)
    a = ap.parse_args(argv)
    jobs = [(s, m, r == "roll", n == "noise", b, a.memory_LU) for s, m, r, n, b in
            itertools.product(a.ships, a.manoeuvres, a.roll, a.noise, a.bias)]
    print(f"{'ship':14s} {'manoeuvre':12s} {'roll':7s} {'noise':6s} {'bias':>4s} | {'med':>5s} {'max':>5s} nan")
    with ProcessPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        for (s, m, r, n, b, _), (med, mx, nn) in ex.map(_job, jobs):
            print(f"{s:14s} {m:12s} {'roll' if r else 'no_roll':7s} {'noise' if n else 'clean':6s} {b:4.1f} | "
                  f"{med:5.2f} {mx:5.2f} {nn}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
