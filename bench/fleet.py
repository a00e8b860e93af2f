"""Fleet bench: every ship x manoeuvre x sensor suite through the companion's pipeline,
scored against the held-order truth (docs/simulator.md "Fleet bench").

Each row: the simulator plays one ship (containership, the same at Froude scale 1:50, the
KVLCC2 VLCC, the Otter USV) through one manoeuvre (times in L/U0), the bridge's sensors with
their default noise give NMEA 0183 sentences, and ``companion.engine.pipeline.Pipeline`` with
the default configuration and only ``[ship]`` filled in (name, L, U0, shafts, Doppler log
fitted or not) turns them into states, an identified model and published predictions.

At every published prediction after a warm-up of 12 L/U0 the simulator state at that very
instant is forked and sailed with the orders of that instant held (held-order truth), and
three predictions from the *same filtered state* (the pipeline's state at that instant) are
compared with it at 0.25, 0.5 and 1 of the horizon 4.8 L/U0 (120 s for the containership):
``model`` = the identified model the pipeline holds (its snapshot, predicted even while it
is not flagged usable, as bench/accuracy.py does), ``ctrv`` = constant turn rate, ``dr`` =
dead reckoning. ``pub`` = share of scored instants at which the pipeline published its
model (the rest got the constant-turn-rate fall-back). Positions are the published
lat/lon (so the filtered start position's error is included). The companion is not tuned
here: this is a harness.

    nice .venv/bin/python bench/fleet.py [--ships ...] [--manoeuvres ...] [--suites ...] [--seeds N] [--jobs 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import sys
import time
from collections import deque
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.app.config import Config, ShipConfig  # noqa: E402
from companion.core.events import PredictionEvent, StateEvent  # noqa: E402
from companion.engine.pipeline import Pipeline  # noqa: E402
from companion.predict.predictor import Predictor  # noqa: E402
from sim_bridge.io.bridge import Bridge  # noqa: E402
from sim_bridge.io.nmea_out import NmeaConfig, NmeaRenderer  # noqa: E402
from sim_bridge.io.sensors import SensorConfig, SensorSuite  # noqa: E402
from sim_bridge.sim.manoeuvres import get_scenario  # noqa: E402
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402

EPOCH = 1700000000.0
WARMUP_UNITS = 12.0
HORIZON_UNITS = 4.8
DURATION_UNITS = 30.0
FRACTIONS = (0.25, 0.5, 1.0)
PREDICTORS = ("model", "ctrv", "dr")

# name: (ship, Froude scale)
SHIPS = {"containership": ("containership", 1.0), "containership_1to50": ("containership", 1.0 / 50.0),
         "kvlcc2": ("kvlcc2", 1.0), "otter": ("otter", 1.0)}
MANOEUVRES = {"zigzag10": "zigzag10", "zigzag20": "zigzag20", "turn35_pullout": "turn35_pullout",
              "random_helm": "random_helm", "rpm_change": "rpm_change"}
# suite: sensors left out (sim_bridge.io.sensors.OMITTABLE names)
SUITES = {"full": (), "no_roll": ("roll",), "no_doppler": ("doppler",), "no_rpm": ("rpm",),
          "rudder_order": ("rudder",)}


def suite_config(spec, suite: str, seed: int = 0, noise: bool = True,
                 froude_sensors: bool = False) -> SensorConfig | None:
    """The ship's default instruments less the suite's; None when the suite does not apply
    (it would equal another, or the ship lacks what it changes)."""
    base = SensorConfig.for_ship(spec, seed=seed, noise=noise)
    omit = SUITES[suite]
    fitted = {"roll": "roll", "doppler": "log", "rpm": "rpm", "rudder": "rudder"}
    if any(fitted[o] not in base.specs for o in omit):
        return None
    cfg = base.without(*omit) if omit else base
    return cfg.froude_scaled(spec.scale) if froude_sensors and spec.scale != 1.0 else cfg


def companion_config(spec, sensors: SensorConfig) -> Config:
    """Default companion configuration with only [ship] filled in."""
    return Config(ship=ShipConfig(name=spec.name.replace("@", "_").replace(":", "-"),
                                  length_m=spec.length_m, u0_mps=spec.u0_mps,
                                  rudders=max(1, spec.rudders), shafts=spec.shafts,
                                  doppler_log="log" in sensors.specs))


def _interp_point(path, t_off: float):
    """(lat, lon) of the published track at offset ``t_off`` (linear between points)."""
    offs = [p[0] for p in path]
    if not path or t_off > offs[-1] + 1e-9:
        return None
    return float(np.interp(t_off, offs, [p[1] for p in path])), float(np.interp(t_off, offs, [p[2] for p in path]))


def run_row(ship_key: str, manoeuvre: str, suite: str, seed: int = 0,
            duration_units: float = DURATION_UNITS, noise: bool = True,
            froude_sensors: bool = False, extra=None) -> dict:
    """One bench row (see the module docstring); returns per-instant records and counts.
    ``manoeuvre`` may be any built-in scenario name (sim_bridge.sim.manoeuvres). ``extra``
    (optional) is called at every scored instant as ``extra(fork, state, current, sim,
    h_steps, horizon, (n_held, e_held))`` with the simulator's fork at that instant, the
    pipeline's filtered state and current estimate, and the held-order truth; its dict is added to the instant's record
    (bench/floor.py)."""
    ship, scale = SHIPS[ship_key]
    sim = Simulator(SimConfig(ship=ship, scale=scale, seed=seed), None)
    spec = sim.ship
    T = spec.time_s
    sensors = suite_config(spec, suite, seed, noise, froude_sensors)
    if sensors is None:
        return {"ship": ship_key, "manoeuvre": manoeuvre, "suite": suite, "skipped": True}
    sim = Simulator(SimConfig(ship=ship, scale=scale, seed=seed),
                    get_scenario(MANOEUVRES.get(manoeuvre, manoeuvre), T))
    # Froude-scaled instruments keep their resolution in the ship's units (NMEA field decimals)
    renderer = NmeaRenderer(NmeaConfig.for_scale(spec.scale) if froude_sensors else None)
    bridge = Bridge(sim, SensorSuite(sensors), renderer, start_epoch_s=EPOCH)
    cfg = companion_config(spec, sensors)
    pipe = Pipeline(cfg)
    # a whole number of estimator steps: the model's path ends on its step grid (the KVLCC2's
    # 4.8 L/U0 = 192.63 s would end at 192.6 s, short of the scoring point); the step is the
    # pre-filter's final one (slowed to the sensors' rates within its first seconds of data)
    def horizon_for(h_est):
        horizon = math.ceil(HORIZON_UNITS * T / h_est - 1e-9) * h_est
        return horizon, int(math.ceil(horizon / sim.h))

    h_est = pipe.prefilter.h_s
    horizon, h_steps = horizon_for(h_est)
    # the ship's envelope (L, U0) as the pipeline's own predictor has it
    bench_pred = Predictor(dataclasses.replace(cfg.predict, horizon_s=horizon, track_every_s=horizon / 48.0,
                                               length_m=spec.length_m, u0_mps=spec.u0_mps))
    keep = max(10.0, 2.0 * T)
    forks: deque = deque()
    recs = []
    max_roll_true = 0.0
    max_roll_pub = 0.0
    bad = 0
    model_fail = 0
    died = ""
    n_steps = int(round(duration_units * T / sim.h))
    last_state = None
    t_wall = time.perf_counter()
    forks.append((0, sim.fork()))
    for k in range(1, n_steps + 1):
        outs = bridge.step()
        forks.append((k, sim.fork()))
        while forks and (k - forks[0][0]) * sim.h > keep:
            forks.popleft()
        max_roll_true = max(max_roll_true, abs(math.degrees(sim.truth.phi_rad)))
        try:
            events = [ev for o in outs for ev in pipe.feed_nmea(o.data.decode("ascii").strip(), EPOCH + o.t_s)]
        except Exception as e:  # noqa: BLE001 - the companion died: say so, keep what was scored
            died = f"{type(e).__name__}: {e} at t = {sim.truth.t_s:.1f} s ({sim.truth.t_s / T:.1f} L/U0)"
            break
        for ev in events:
            if isinstance(ev, StateEvent):
                last_state = ev.state
                bench_pred.observe(ev.state)
            elif isinstance(ev, PredictionEvent):
                p = ev.prediction
                if p.valid:
                    max_roll_pub = max(max_roll_pub, p.max_roll_port_deg, p.max_roll_stbd_deg)
                t = p.t - EPOCH
                if t < WARMUP_UNITS * T - 1e-9 or not p.valid or last_state is None:
                    continue
                if pipe.prefilter.h_s != h_est:
                    h_est = pipe.prefilter.h_s
                    horizon, h_steps = horizon_for(h_est)
                    bench_pred.cfg = dataclasses.replace(bench_pred.cfg, horizon_s=horizon,
                                                         track_every_s=horizon / 48.0)
                kf = int(round(t / sim.h))
                fk = next((f for kk, f in forks if kk == kf), None)
                if fk is None:
                    bad += 1
                    continue
                n_h, e_h, psi_h, _ = fk.fork().advance_held(h_steps)
                model = pipe.model
                # published = the identified model's path (a fall-back is flagged model_usable too)
                rec = {"t": t, "pub": bool(p.model_usable) and p.model not in ("ctrv", "dr"),
                       "dpsi": abs(math.degrees(psi_h[-1] - psi_h[0]))}
                for kind in PREDICTORS:
                    if kind == "model":
                        try:   # forced even while unusable: may diverge (counted, NaN)
                            q = (bench_pred.predict(last_state, dataclasses.replace(model, usable=True),
                                                    pipe.current.estimate, predictor="model")
                                 if model is not None else None)
                        except (ValueError, OverflowError, ZeroDivisionError):
                            q = None
                            model_fail += 1
                    else:
                        q = bench_pred.predict(last_state, None, pipe.current.estimate, predictor=kind)
                    errs = []
                    for fr in FRACTIONS:
                        pt = _interp_point(q.path, fr * horizon) if q is not None else None
                        j = int(round(fr * horizon / sim.h))
                        if pt is None or not all(map(math.isfinite, pt)):
                            errs.append(math.nan)
                            continue
                        nn, ee = sim.frame.to_ned(*pt)
                        errs.append(math.hypot(nn - n_h[j], ee - e_h[j]))
                    rec[kind] = errs
                if extra is not None:
                    rec.update(extra(fk, last_state, pipe.current.estimate, sim, h_steps, horizon, (n_h, e_h)))
                recs.append(rec)
    return {"ship": ship_key, "manoeuvre": manoeuvre, "suite": suite, "skipped": False,
            "L": spec.length_m, "T": T, "n_units": duration_units, "recs": recs, "missed_forks": bad,
            "model_failed": model_fail, "died": died, "max_roll_true": max_roll_true,
            "max_roll_pub": max_roll_pub, "model_status": getattr(pipe.model, "status", "none"),
            "wall_s": time.perf_counter() - t_wall, "predictions": pipe.n_predictions,
            "h_s": pipe.prefilter.h_s}


def _med(rs, kind, i, sel=lambda r: True):
    v = [r[kind][i] for r in rs if sel(r) and math.isfinite(r[kind][i])]
    return float(np.median(v)) if v else math.nan


def goals(r) -> dict[str, bool]:
    """The fleet goals per row (docs/simulator.md "Fleet bench")."""
    rs, L = r["recs"], r["L"]
    turn = [x for x in rs if x["dpsi"] > 10.0]
    mt, ct = _med(turn, "model", 2), _med(turn, "ctrv", 2)
    return {"P": bool(rs) and float(np.mean([x["pub"] for x in rs])) >= 0.8,
            "T": bool(turn) and math.isfinite(mt) and mt <= ct / 3.0,
            "L": bool(rs) and _med(rs, "model", 2) <= 0.1 * L,
            "R": r.get("roll_ok", r["max_roll_pub"] <= 2.0 * r["max_roll_true"] + 0.5),
            "A": not r["died"]}


def format_table(rows) -> str:
    hdr = (f"{'ship':20s} {'manoeuvre':15s} {'suite':12s} {'n':>4s} {'pub':>5s} | "
           + " | ".join(f"{k:>5s} {'.25H':>7s} {'.5H':>7s} {'1H':>7s} {'1H/L':>6s}" for k in PREDICTORS)
           + f" | {'turn>10':>7s} {'m/c':>5s} | {'roll':>9s} {'goals':>5s}")
    out = [hdr, "-" * len(hdr)]
    for r in rows:
        if r.get("skipped"):
            out.append(f"{r['ship']:20s} {r['manoeuvre']:15s} {r['suite']:12s}  "
                       "(same as another suite / sensor not fitted)")
            continue
        rs, L = r["recs"], r["L"]
        pub = np.mean([x["pub"] for x in rs]) if rs else math.nan
        cells = []
        for k in PREDICTORS:
            m = [_med(rs, k, i) for i in range(3)]
            cells.append(f"{'':5s} {m[0]:7.1f} {m[1]:7.1f} {m[2]:7.1f} {m[2] / L:6.3f}")
        turn = lambda x: x["dpsi"] > 10.0  # noqa: E731
        mt, ct = _med(rs, "model", 2, turn), _med(rs, "ctrv", 2, turn)
        nturn = sum(1 for x in rs if turn(x))
        g = goals(r)
        out.append(f"{r['ship']:20s} {r['manoeuvre']:15s} {r['suite']:12s} {len(rs):4d} {pub:5.2f} | "
                   + " | ".join(cells) + f" | {nturn:7d} {mt / ct if ct else math.nan:5.2f} | "
                   f"{r['max_roll_pub']:4.1f}/{r['max_roll_true']:4.1f} "
                   + "".join(k if ok else "-" for k, ok in g.items())
                   + (f"  COMPANION DIED: {r['died']}" if r["died"] else "")
                   + (f"  forced model diverged {r['model_failed']}x" if r["model_failed"] else ""))
    out.append("columns: n scored instants; pub = share with the identified model published; per predictor the "
               "median end-point error (m) at 0.25, 0.5, 1 x horizon (4.8 L/U0) and at 1 x in L; turn>10 = "
               "instants whose held path turns > 10 deg, m/c = model/ctrv median 1H error on them; roll = largest "
               "published max roll / largest true roll (deg); goals met (letter) or not (-): P published >= 80 %, "
               "T m/c <= 1/3, L model 1H <= 0.1 L, R published max roll <= 2 x true + 0.5 deg, A alive (no exception)")
    done = [r for r in rows if not r.get("skipped")]
    for k in "PTLRA":
        out.append(f"goal {k}: {sum(goals(r)[k] for r in done)}/{len(done)} rows")
    return "\n".join(out)


def format_nondim(rows) -> str:
    """Containership full scale vs 1:50 in units of L (same config apart from [ship])."""
    by = {(r["ship"], r["manoeuvre"], r["suite"]): r for r in rows if not r.get("skipped")}
    lines = ["nondimensional: containership vs containership_1to50, median 1H error / L (model, ctrv, dr) "
             "and published share"]
    for (ship, man, suite), r in sorted(by.items()):
        if ship != "containership" or ("containership_1to50", man, suite) not in by:
            continue
        s = by[("containership_1to50", man, suite)]
        a = [_med(r["recs"], k, 2) / r["L"] for k in PREDICTORS]
        b = [_med(s["recs"], k, 2) / s["L"] for k in PREDICTORS]
        pa = np.mean([x["pub"] for x in r["recs"]]) if r["recs"] else math.nan
        pb = np.mean([x["pub"] for x in s["recs"]]) if s["recs"] else math.nan
        ratio = b[0] / a[0] if a[0] else math.nan
        lines.append(f"  {man:15s} {suite:12s} full {a[0]:.3f} {a[1]:.3f} {a[2]:.3f} pub {pa:.2f} | "
                     f"1:50 {b[0]:.3f} {b[1]:.3f} {b[2]:.3f} pub {pb:.2f} | model 1:50/full {ratio:.2f}")
    return "\n".join(lines)


def _job(args):
    logging.disable(logging.WARNING)   # the companion's rate-limited input warnings: not bench output
    try:
        return run_row(*args[:3], froude_sensors=args[3], seed=args[4])
    except Exception as e:  # noqa: BLE001 - a row that dies is reported, the bench goes on
        return {"ship": args[0], "manoeuvre": args[1], "suite": args[2], "skipped": False, "error": repr(e)}


def merge_seeds(rows: list[dict]) -> dict:
    """One row from the same row run with several sensor-noise seeds: the scored instants of
    all runs pooled (medians and shares over all of them), the largest rolls over the runs, and
    the roll goal met only if it is met in every run. A single run's median moves by up to
    ~25 % from seed to seed (containership 10/10 zig-zag: 0.072 L with seed 0, 0.055 L with 1)."""
    if len(rows) == 1 or rows[0].get("skipped"):
        return rows[0]
    out = dict(rows[0])
    out["recs"] = [x for r in rows for x in r["recs"]]
    for k in ("missed_forks", "model_failed", "predictions"):
        out[k] = sum(r[k] for r in rows)
    out["wall_s"] = sum(r["wall_s"] for r in rows)
    out["died"] = "; ".join(r["died"] for r in rows if r["died"])
    out["max_roll_pub"] = max(r["max_roll_pub"] for r in rows)
    out["max_roll_true"] = max(r["max_roll_true"] for r in rows)
    out["roll_ok"] = all(r["max_roll_pub"] <= 2.0 * r["max_roll_true"] + 0.5 for r in rows)
    out["seeds"] = len(rows)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ships", nargs="*", default=list(SHIPS), choices=list(SHIPS))
    ap.add_argument("--manoeuvres", nargs="*", default=list(MANOEUVRES), choices=list(MANOEUVRES))
    ap.add_argument("--suites", nargs="*", default=list(SUITES), choices=list(SUITES))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--froude-sensors", action="store_true",
                    help="scaled ships get Froude-scaled instruments (default: the same absolute sensor "
                         "noise and rates as full scale)")
    ap.add_argument("--seeds", type=int, default=1,
                    help="run every row with sensor-noise seeds 0..N-1 and pool their scored instants")
    a = ap.parse_args(argv)
    jobs = [(s, m, u, a.froude_sensors, seed) for s in a.ships for m in a.manoeuvres for u in a.suites
            for seed in range(max(1, a.seeds))]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        futs = [ex.submit(_job, j) for j in jobs]
        for i, f in enumerate(as_completed(futs), 1):
            r = f.result()
            print(f"\r{i}/{len(jobs)} rows ({r['ship']} {r['manoeuvre']} {r['suite']}), "
                  f"{time.perf_counter() - t0:.0f} s", end="", file=sys.stderr, flush=True)
        runs = [f.result() for f in futs]
        print(file=sys.stderr)
    errors = [r for r in runs if "error" in r]
    by_row: dict[tuple, list] = {}
    for r in runs:
        if "error" not in r:
            by_row.setdefault((r["ship"], r["manoeuvre"], r["suite"]), []).append(r)
    rows = [merge_seeds(rs) for rs in by_row.values()]
    print(format_table(rows))
    print(format_nondim(rows))
    for r in errors:
        print(f"ERROR {r['ship']} {r['manoeuvre']} {r['suite']}: {r['error']}")
    print(f"{len(jobs)} runs ({max(1, a.seeds)} seed(s) per row), wall {time.perf_counter() - t0:.0f} s; "
          "sensors of scaled ships: "
          + ("Froude-scaled" if a.froude_sensors else "full-scale absolute figures"))
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
