"""Does the corridor mean what it says? Coverage of the 50 / 90 / 95 % corridors at 30 / 60 /
120 s against the simulator's held-order truth (docs/outputs.md "Corridor").

Every scenario of the accuracy suite (bench/accuracy.py: nonlinear containership, 20 deg
rudder) and, for the fleet, the containership Froude-scaled 1:50 and the KVLCC2: the companion's
identifier, current estimator, predictor and corridor stage (companion.predict.trust) fed
perfect-sensor states at 5 Hz, publishing at 1 Hz as the pipeline does; every ``--every`` s the
true ship is forked with the present orders held for the horizon and the published path's
points at 30 / 60 / 120 s are tested against the ellipse of their half-widths. For the 50 and 90
% rows the same ensemble spread is calibrated at that probability (what ``[corridor]
probability`` would publish). Split at 10 L/U0 after the start (the young model) and after.
An unbounded corridor (a young model's diverging draws) counts as covering and is counted.

    .venv/bin/python bench/calibration.py [--only thesis zigzag20] [--jobs 2] [--every 4]
    .venv/bin/python bench/calibration.py --timing     # ms per corridor, per 8 trial paths
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from accuracy import SCENARIOS  # noqa: E402
from companion.core.scale import ShipScale  # noqa: E402
from companion.filter.current import CurrentEstimator  # noqa: E402
from companion.formats.truth import to_ship_state  # noqa: E402
from companion.ident.identify import IdentConfig, Identifier  # noqa: E402
from companion.predict.corridor import CorridorConfig, ellipse_k  # noqa: E402
from companion.predict.predictor import PredictConfig, Predictor  # noqa: E402
from companion.predict.trust import TrustStage  # noqa: E402
from sim_bridge.sim.manoeuvres import ZigZag  # noqa: E402
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402

PROBS = (0.5, 0.9, 0.95)
HORIZONS = (30.0, 60.0, 120.0)
YOUNG_LU = 10.0

# fleet: (ship, scale, scenario factory, rudder limit deg)
FLEET = {
    "container_1:50_zigzag20": ("containership", 1 / 50, lambda: ZigZag(20.0, 20.0), 20.0),
    "kvlcc2_zigzag20": ("kvlcc2", 1.0, lambda: ZigZag(20.0, 20.0), 20.0),
}


def _sim(name: str) -> tuple[Simulator, float]:
    if name in SCENARIOS:
        make, over, _ = SCENARIOS[name]
        return Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20.0, step_s=0.1, seed=1, **over), make()), 20.0
    ship, scale, make, lim = FLEET[name]
    return Simulator(SimConfig(ship=ship, scale=scale, rudder_limit_deg=lim, seed=1), make()), lim


def run(name: str, every_s: float, duration_lu: float) -> dict:
    sim, lim = _sim(name)
    spec = sim.cfg.spec() if hasattr(sim.cfg, "spec") else None
    L = spec.length_m if spec is not None else 175.0
    U0 = spec.u0_mps if spec is not None else 7.0
    LU = L / U0
    h = sim.h
    ident = Identifier(IdentConfig(length_m=L, u0_mps=U0))
    cur = CurrentEstimator(scale=ShipScale(L, U0))
    pcfg = PredictConfig(rudder_limit_deg=lim)
    pred = Predictor(pcfg)
    stage = TrustStage(CorridorConfig(), pcfg, L)
    cor = stage.corridor
    recs = []
    n_steps = int(round(duration_lu * LU / h))
    st_every = max(1, int(round(0.2 / h)))
    pub_every = max(1, int(round(1.0 / h)))
    fork_every = max(1, int(round(every_s / h)))
    t_cost = []
    for k in range(n_steps + 1):
        tr = sim.truth
        if k % st_every == 0:
            s = to_ship_state(tr)
            ce = cur.update(s, None)
            ident.update(s)
            pred.observe(s)
            stage.observe(s)
            if k % pub_every == 0:
                m = ident.snapshot()
                t0 = time.perf_counter()
                p = stage.publish(pred.predict(s, m, ce), s, m, ident, ce, pred)
                if p.cross_hw_m:
                    t_cost.append(time.perf_counter() - t0)
                if k % fork_every == 0 and p.cross_hw_m and cor.last is not None:
                    n, e, _, _ = sim.fork().advance_held(int(round(120.0 / h)))
                    offs = [q[0] for q in p.path]
                    raw_a, raw_c = cor.last.along_std_raw_m, cor.last.cross_std_raw_m
                    rec = {"t_lu": tr.t_s / LU, "hw120": (p.along_hw_m[-1] / L, p.cross_hw_m[-1] / L)}
                    for hz in HORIZONS:
                        i = offs.index(hz)
                        j = int(round(hz / h))
                        dn = n[j] - tr.north_m - p.ne_m[i][0]
                        de = e[j] - tr.east_m - p.ne_m[i][1]
                        a0, a1 = p.ne_m[i - 1], p.ne_m[min(i + 1, len(p.ne_m) - 1)]
                        cr = math.atan2(a1[1] - a0[1], a1[0] - a0[0])
                        al = dn * math.cos(cr) + de * math.sin(cr)
                        cx = -dn * math.sin(cr) + de * math.cos(cr)
                        for pr in PROBS:
                            f = float(cor.calib.factor_at(np.array([hz]), pr)[0])
                            ka = ellipse_k(pr) * f * raw_a[i]
                            kc = ellipse_k(pr) * f * raw_c[i]
                            unb = not (math.isfinite(ka) and math.isfinite(kc))
                            rec[(pr, hz)] = True if unb else (al / ka) ** 2 + (cx / kc) ** 2 <= 1.0
                            rec[("unb", hz)] = unb
                        rec[("err", hz)] = math.hypot(dn, de) / L
                    recs.append(rec)
        sim.step()
    return {"name": name, "recs": recs, "ms": 1e3 * float(np.median(t_cost)) if t_cost else math.nan,
            "hindcasts": cor.n_hindcasts, "L": L, "LU": LU}


def table(results) -> str:
    lines = []
    hdr = (f"{'scenario':26s} {'phase':6s} {'n':>4s} | " + " ".join(f"{int(p * 100):>2d}%@{int(h):<3d}"
                                                            for p in PROBS for h in HORIZONS)
           + f" | {'hw120 med/L':>11s} {'err120/L':>8s} {'unb':>4s}")
    lines.append(hdr)
    lines.append("-" * len(hdr))
    pools = {"young": [], "after": []}
    for r in results:
        for phase, sel in (("young", lambda x: x["t_lu"] < YOUNG_LU), ("after", lambda x: x["t_lu"] >= YOUNG_LU)):
            rs = [x for x in r["recs"] if sel(x)]
            pools[phase] += rs
            if rs:
                lines.append(_row(r["name"], phase, rs))
    lines.append("-" * len(hdr))
    for phase, rs in pools.items():
        if rs:
            lines.append(_row("ALL", phase, rs))
    a = pools["after"]
    y = pools["young"]
    if a:
        c95 = np.mean([x[(0.95, 120.0)] for x in a])
        c95y = np.mean([x[(0.95, 120.0)] for x in y]) if y else math.nan
        hw = np.median([max(x["hw120"]) for x in a if math.isfinite(max(x["hw120"]))])
        lines.append(f"goals: 95 % at 120 s after warm-up {c95:.2f} (0.90-0.98), first {YOUNG_LU:.0f} L/U0 "
                     f"{c95y:.2f} (>= 0.85); median larger half-width at 120 s {hw:.3f} L (<= 0.1)")
    ms = [r["ms"] for r in results if math.isfinite(r["ms"])]
    lines.append(f"corridor cost per prediction (this machine, median over runs): {np.median(ms):.1f} ms")
    return "\n".join(lines)


def _row(name, phase, rs) -> str:
    cov = " ".join(f"{np.mean([x[(p, h)] for x in rs]):6.2f}" for p in PROBS for h in HORIZONS)
    hw = [max(x["hw120"]) for x in rs]
    fin = [v for v in hw if math.isfinite(v)]
    unb = np.mean([x[("unb", 120.0)] for x in rs])
    return (f"{name:26s} {phase:6s} {len(rs):4d} | {cov} | {np.median(fin) if fin else math.nan:11.3f} "
            f"{np.median([x[('err', 120.0)] for x in rs]):8.3f} {unb:4.2f}")


def timing_ms(n: int = 30, clock_fn=time.perf_counter) -> tuple[bool, float, float, float]:
    """(model usable, ms per prediction, per corridor (one held-order path), per batch of the 8
    standard trial paths), on the containership identified over 400 s of the thesis excitation."""
    from companion.predict.corridor import OrderSchedule
    from companion.predict.trial import standard_trials
    sim, lim = _sim("thesis")
    ident = Identifier(IdentConfig())
    pcfg = PredictConfig(rudder_limit_deg=lim)
    pred = Predictor(pcfg)
    stage = TrustStage(CorridorConfig(), pcfg, 175.0)
    for k in range(4001):
        if k % 2 == 0:
            s = to_ship_state(sim.truth)
            ident.update(s)
            pred.observe(s)
        sim.step()
    s = to_ship_state(sim.truth)
    m = ident.snapshot()
    rate = pred.rudder_rate.rate_radps
    reqs = standard_trials(lim)

    def clock(fn):
        fn()
        t = clock_fn()
        for _ in range(n):
            fn()
        return (clock_fn() - t) / n * 1e3
    c = clock(lambda: stage.corridor.run(s, m, ident, None, [OrderSchedule.held()], rate))
    t8 = clock(lambda: stage.trials(s, m, ident, None, pred, reqs))
    p0 = clock(lambda: pred.predict(s, m, None))
    return m.usable, p0, c, t8


def timing(n: int = 30) -> str:
    usable, p0, c, t8 = timing_ms(n)
    return (f"timing (usable {usable}): prediction {p0:.2f} ms, corridor {c:.2f} ms (goal <= 10), "
            f"8 trial paths with corridors {t8:.2f} ms (goal < 50)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="scenario names (default: the suite and the fleet)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--every", type=float, default=4.0, help="held-order fork every S s (default 4)")
    ap.add_argument("--duration-lu", type=float, default=24.0, help="run length in L/U0 (default 24: 600 s)")
    ap.add_argument("--timing", action="store_true", help="only the cost of a corridor and of 8 trial paths")
    a = ap.parse_args(argv)
    if a.timing:
        print(timing())
        return 0
    names = a.only or (list(SCENARIOS) + list(FLEET))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        results = list(ex.map(run, names, [a.every] * len(names), [a.duration_lu] * len(names)))
    print(table(results))
    print(f"wall {time.perf_counter() - t0:.0f} s; perfect sensors; forks every {a.every:g} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
