"""Time per 120 s prediction (goal < 5 ms) and state-to-MAVLink-bytes latency (docs/outputs.md).

    .venv/bin/python bench/bench_predict.py
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from companion.formats.advisory import AdvisoryEncoder  # noqa: E402
from companion.formats.truth import to_ship_state  # noqa: E402
from companion.ident.identify import IdentConfig, Identifier  # noqa: E402
from companion.predict.predictor import DiscreteLinearModel, Predictor, current_from  # noqa: E402
from sim_bridge.sim.manoeuvres import thesis_excitation  # noqa: E402
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402

A = np.array([[-0.0229832, -2.77905, -0.0920590, -0.116933], [-0.000951134, -0.104688, 0.00994907, 7.51062e-07],
              [0.00203869, -0.298553, -0.0198093, -0.0448522], [0, 0, 1, 0]])
B = np.array([-0.0489579, 0.00241670, 0.00357681, 0])
P = [0, 2, 1, 3]


def timeit(fn, n=200, clock=time.perf_counter):
    fn()
    t = clock()
    for _ in range(n):
        fn()
    return (clock() - t) / n * 1e3


def _setup():
    """The thesis excitation for 600 s with current; the truth state, the true linear model, the
    identifier's snapshot forced usable (timing the identified-model path even if not yet usable)."""
    sim = Simulator(SimConfig(rudder_limit_deg=20, current_set_deg=290, current_drift_kn=1.5), thesis_excitation())
    ident = Identifier(IdentConfig(surge="nonlinear"))
    for k in range(3000):
        tr = sim.step()
        if k % 2 == 0:
            ident.update(to_ship_state(tr))
    st = to_ship_state(sim.truth)
    cur = current_from(0.26, -0.72)
    lin = DiscreteLinearModel(A[np.ix_(P, P)], B[P], 0.2)
    forced = dataclasses.replace(ident.snapshot(), usable=True)
    return ident, st, cur, lin, forced


IDENTIFIED = "identified model (companion.ident.identify), h 0.2 s"


def prediction_ms(n: int = 200, clock=time.perf_counter) -> dict[str, float]:
    """ms per 120 s prediction for each model and baseline."""
    _, st, cur, lin, forced = _setup()
    pr = Predictor()
    rows = [
        ("true linear model (scalar), h 0.2 s", lambda: pr.predict(st, lin, cur)),
        (IDENTIFIED, lambda: pr.predict(st, forced, cur)),
        ("CTRV baseline", lambda: pr.predict(st, None, cur, predictor="ctrv")),
        ("DR baseline", lambda: pr.predict(st, None, cur, predictor="dr")),
    ]
    return {name: timeit(fn, n, clock) for name, fn in rows}


def main() -> int:
    ident, st, cur, lin, _ = _setup()
    print(f"{'120 s prediction':50s} {'ms':>8s}")
    for name, ms in prediction_ms().items():
        print(f"{name:50s} {ms:8.3f}")

    def fresh_snapshot():
        ident._cache = None  # measure the work, not the per-update cache
        return ident.snapshot()

    snap_ms = timeit(fresh_snapshot, 10)
    print(f"{'identifier snapshot, uncached (not this module)':50s} {snap_ms:8.3f}")
    pr = Predictor()
    enc = AdvisoryEncoder()

    def end_to_end():
        pr.observe(st)
        p = pr.predict(st, lin, cur)
        return [enc.pack(m) for m in enc.prediction_messages(p, 0)]

    print(f"{'state -> prediction -> MAVLink bytes (linear)':50s} {timeit(end_to_end):8.3f}")
    p = pr.predict(st, lin, cur)
    t_pack = timeit(lambda: [enc.pack(m) for m in enc.prediction_messages(p, 0)])
    print(f"{'encode + pack 7 messages only':50s} {t_pack:8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
