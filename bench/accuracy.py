"""Prediction accuracy suite on the nonlinear containership (docs/design.md sec. 7b).

For every published prediction (1 Hz) after the warm-up, the 30/60/120 s point errors of the
identified model, CTRV and DR against the simulator's held-order truth (``Simulator.fork()``
holds the present orders), on the same instants, and the max-roll error. The identified model
(companion.ident.identify) is fed perfect-sensor states (``to_ship_state``) by default, ``--noisy``
adds sensor noise like sim_bridge/sensors.py defaults.

    .venv/bin/python bench/accuracy.py [--out bench_out] [--noisy] [--only NAME ...] [--jobs 2]

The "model" rows use the identified model's snapshot at every instant (forced, so the rows
show the model itself); ``usable`` is the fraction of those instants at which the identifier
flagged it usable; the "pub" rows are what the pipeline publishes (the model while usable,
else the CTRV fall-back). The last line checks the issue-6 goals.

Experiments (measure a change across the whole suite, not one scenario):

    --ident lateral_terms='()' diff_window_s=0   # the thesis' linear one-step model
    --pred first_step_noise=False                # PredictConfig overrides
    --obs q_sway_model_mps_per_sqrt_s=0.02       # ObserverConfig overrides (no-Doppler)
    --noisy --noise-fields r_radps u_mps         # noise on some sensors only
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from companion.filter.current import CurrentEstimator  # noqa: E402
from companion.filter.observer import CurrentObserver, ObserverConfig  # noqa: E402
from companion.formats.truth import to_ship_state, with_sensor_noise  # noqa: E402
from companion.ident.identify import IdentConfig, Identifier  # noqa: E402
from companion.predict.predictor import PredictConfig, Predictor  # noqa: E402
from sim_bridge.sim.manoeuvres import (  # noqa: E402
    ShaftStep,
    Then,  # noqa: E402
    TurningCircle,
    ZigZag,
    thesis_excitation,
)
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402

L_M = 175.0
HORIZONS = (30.0, 60.0, 120.0)
PREDICTORS = ("model", "ctrv", "dr")




CUR = dict(current_set_deg=290.0, current_drift_kn=1.5)
# name: (scenario factory, sim overrides, options)
SCENARIOS = {
    "thesis": (thesis_excitation, {}, {}),
    "thesis_cur_waves": (thesis_excitation, {**CUR, "waves": True}, {}),
    "zigzag10_cur": (lambda: ZigZag(10.0, 10.0), CUR, {}),
    "zigzag20": (lambda: ZigZag(20.0, 20.0), {}, {}),
    "zigzag20_cur_waves": (lambda: ZigZag(20.0, 20.0), {**CUR, "waves": True}, {}),
    "steady_turn": (lambda: Then(ZigZag(10.0, 10.0), TurningCircle(15.0), 300.0), CUR, {}),
    "rpm_change": (lambda: Then(ZigZag(10.0, 10.0), ShaftStep(0.0, 0.6, rudder_deg=5.0), 330.0), {}, {}),
    "biases": (thesis_excitation, CUR, {"rudder_bias_deg": 1.5, "roll_bias_deg": -2.0}),
    "no_doppler": (thesis_excitation, CUR, {"no_doppler": True}),
}


NOISE_FIELDS: set | None = None   # --noise-fields: perturb only these (None = all)


def _noisy(rng, s):
    n = with_sensor_noise(s, rng)
    if NOISE_FIELDS is None:
        return n
    return dataclasses.replace(s, **{f: getattr(n, f) for f in NOISE_FIELDS})


def run_scenario(name: str, noisy: bool = False, duration_s: float = 600.0, warmup_s: float = 300.0,
                 every_s: float = 1.0, plot_at=(320.0, 420.0, 520.0), ident_over=None, pred_over=None, obs_over=None):
    global NOISE_FIELDS
    make, over, opt = SCENARIOS[name]
    if noisy not in (True, False):      # a set of field names (--noise-fields)
        NOISE_FIELDS, noisy = set(noisy), True
    sim = Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20.0, step_s=0.1, seed=1, **over), make())
    ident = Identifier(IdentConfig(**{"surge": "nonlinear", **(ident_over or {})}))
    nod = opt.get("no_doppler", False)
    cur_est = CurrentEstimator(observer=CurrentObserver(ObserverConfig(**(obs_over or {}))) if nod else None)
    pcfg = PredictConfig(**{"rudder_limit_deg": 20.0, **(pred_over or {})})
    pred = Predictor(pcfg)
    rng = np.random.default_rng(7)
    rb, pb = math.radians(opt.get("rudder_bias_deg", 0.0)), math.radians(opt.get("roll_bias_deg", 0.0))
    recs, plots = [], []
    n_steps = int(round(duration_s / 0.1))
    order_since = 0.0
    last_order = None
    model = None
    every_k = int(round(every_s / 0.1))
    for k in range(n_steps + 1):
        tr = sim.truth
        if k % 2 == 0:  # 5 Hz states
            s = to_ship_state(tr)
            if rb or pb:
                s = dataclasses.replace(s, delta_rad=s.delta_rad + rb, delta_sq_rad2=(s.delta_rad + rb) ** 2,
                                        delta_order_rad=s.delta_order_rad + rb, phi_rad=s.phi_rad + pb)
            if noisy:
                s = _noisy(rng, s)
            if nod:
                s = dataclasses.replace(s, valid=s.valid - {"v_mps"})
            ce = cur_est.update(s, model)
            s_id = s
            if nod and math.isfinite(ce.sway_mps):  # the observer's sway stands in for the log
                s_id = dataclasses.replace(s, v_mps=ce.sway_mps, valid=s.valid | {"v_mps"})
            ident.update(s_id)
            pred.observe(s)
            order = (tr.delta_c_rad, tr.n_c_rpm)
            if order != last_order:
                order_since, last_order = tr.t_s, order
            at_pub = k % every_k == 0 and tr.t_s >= warmup_s - 1e-9
            if at_pub or (k % 300 == 0 and tr.t_s >= 30.0):  # snapshots: 1 Hz scored, else 30 s
                model = ident.snapshot()
            if at_pub and model is not None:
                n, e, psi, phi = sim.fork().advance_held(1200)
                out = {"t": tr.t_s, "usable": bool(model.usable),
                       "steady_turn": (tr.t_s - order_since >= 90.0 and abs(tr.r_radps) > math.radians(0.1)),
                       "dpsi_deg": abs(math.degrees(psi[-1] - psi[0])),
                       "roll_port": max(0.0, -math.degrees(min(phi))), "roll_stbd": max(0.0, math.degrees(max(phi)))}
                paths = {}
                for kind in PREDICTORS:
                    p = pred.predict(s, dataclasses.replace(model, usable=True) if kind == "model" else None,
                                     ce, predictor=kind)
                    errs = {}
                    for hz in HORIZONS:
                        i = [q[0] for q in p.path].index(hz)
                        j = int(round(hz / 0.1))
                        errs[hz] = math.hypot(tr.north_m + p.ne_m[i][0] - n[j], tr.east_m + p.ne_m[i][1] - e[j])
                    out[kind] = errs
                    out[kind + "_roll"] = max(abs(p.max_roll_port_deg - out["roll_port"]),
                                              abs(p.max_roll_stbd_deg - out["roll_stbd"]))
                    paths[kind] = [(tr.north_m + a, tr.east_m + b) for a, b in p.ne_m]
                # what the pipeline publishes: the model while usable, else the CTRV fall-back
                pub = "model" if out["usable"] else "ctrv"
                out["pub"], out["pub_roll"] = out[pub], out[pub + "_roll"]
                recs.append(out)
                if any(abs(tr.t_s - ta) < 1e-6 for ta in plot_at):
                    plots.append((tr.t_s, paths, list(zip(n[::20], e[::20]))))
        sim.step()
    return name, recs, plots, cur_est.estimate


def _stats(x):
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    return float(np.median(x)), float(np.percentile(x, 95))


ROWS = ("model", "pub", "ctrv", "dr")


def summarise(results, brief: bool = False) -> str:
    lines = []
    hdr = (f"{'scenario':20s} {'subset':8s} {'pred':5s} {'n':>4s} {'use':>4s} | {'30s med':>7s} {'60s med':>7s} "
           f"{'120s med':>8s} {'p95':>7s} {'med/L':>6s} {'p95/L':>6s} | {'roll med':>8s} {'p95':>5s}")
    lines.append(hdr)
    lines.append("-" * len(hdr))
    pools = {"all": [], "manoeuv": [], "steady": []}
    for name, recs, _, est in results:
        for subset, sel in (("all", lambda r: True), ("manoeuv", lambda r: r["dpsi_deg"] > 10.0),
                            ("steady", lambda r: r["steady_turn"])):
            rs = [r for r in recs if sel(r)]
            pools[subset] += rs
            if not rs or (subset != "all" and len(rs) < 5):
                continue
            for kind in (("model",) if brief else ROWS):
                lines.append(_row(name, subset, kind, rs))
        lines.append(f"{'':20s} current estimate: {est.set_deg:.2f} deg / {est.drift_kn:.3f} kn ({est.mode}, "
                     f"valid {est.valid})")
    lines.append("-" * len(hdr))
    for subset, rs in pools.items():
        if rs:
            for kind in ROWS:
                lines.append(_row("ALL", subset, kind, rs))
    m = _stats([r["model"][120.0] for r in pools["manoeuv"]])[0]
    c = _stats([r["ctrv"][120.0] for r in pools["manoeuv"]])[0]
    lines.append(f"manoeuvring instants: CTRV / model median 120 s error = {c / m:.1f}x (goal >= 5x)")
    a = _stats([r["model"][120.0] for r in pools["all"]])[0]
    st = _stats([r["model"][120.0] for r in pools["steady"]])[0]
    ro = _stats([r["model_roll"] for r in pools["all"]])[0]
    pu = _stats([r["pub"][120.0] for r in pools["all"]])[0]
    use = np.mean([r["usable"] for r in pools["all"]])
    lines.append(f"goals: all {a / L_M:.3f} L (< 0.1), steady {st / L_M:.3f} L (< 0.05), max-roll "
                 f"{ro:.2f} deg (< 1), manoeuv {c / m:.1f}x (>= 5); usable {use:.2f}, published "
                 f"{pu / L_M:.3f} L")
    return "\n".join(lines)


def _row(name, subset, kind, rs):
    e30 = _stats([r[kind][30.0] for r in rs])[0]
    e60 = _stats([r[kind][60.0] for r in rs])[0]
    med, p95 = _stats([r[kind][120.0] for r in rs])
    rmed, rp95 = _stats([r[kind + "_roll"] for r in rs])
    use = np.mean([r["usable"] for r in rs]) if kind in ("model", "pub") else 1.0
    return (f"{name:20s} {subset:8s} {kind:5s} {len(rs):4d} {use:4.2f} | {e30:7.1f} {e60:7.1f} {med:8.1f} "
            f"{p95:7.1f} {med / L_M:6.3f} {p95 / L_M:6.3f} | {rmed:8.2f} {rp95:5.2f}")


def save_plots(results, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    for name, _, plots, _ in results:
        if not plots:
            continue
        fig, axs = plt.subplots(1, len(plots), figsize=(5 * len(plots), 5), squeeze=False)
        for ax, (t, paths, truth) in zip(axs[0], plots):
            tn, te = zip(*truth)
            ax.plot(te, tn, "k-", lw=2.5, label="held-order truth")
            for kind, style in (("model", "r--"), ("ctrv", "b:"), ("dr", "g-.")):
                pn, pe = zip(*[(a, b) for a, b in paths[kind]])
                ax.plot(pe, pn, style, label=kind)
            ax.set_title(f"{name} t = {t:.0f} s (120 s)")
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.axis("equal")
            ax.grid(True)
        axs[0][0].legend()
        fig.tight_layout()
        fig.savefig(out / f"pred_{name}.png", dpi=80)
        plt.close(fig)


def _overrides(items) -> dict:
    import ast
    out = {}
    for it in items:
        k, _, v = it.partition("=")
        try:
            out[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            out[k] = v
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_out", help="directory for PNG plots")
    ap.add_argument("--noisy", action="store_true", help="add sensor noise to the states")
    ap.add_argument("--only", nargs="*", help="scenario names (default: all)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--ident", nargs="*", default=[], metavar="KEY=VALUE",
                    help="IdentConfig overrides (Python literals), e.g. lam=0.995")
    ap.add_argument("--pred", nargs="*", default=[], metavar="KEY=VALUE", help="PredictConfig overrides")
    ap.add_argument("--obs", nargs="*", default=[], metavar="KEY=VALUE", help="ObserverConfig overrides")
    ap.add_argument("--brief", action="store_true", help="per scenario only the model rows")
    ap.add_argument("--noise-fields", nargs="*", help="with --noisy: perturb only these ShipState fields")
    a = ap.parse_args(argv)
    names = a.only or list(SCENARIOS)
    io, po, oo = _overrides(a.ident), _overrides(a.pred), _overrides(a.obs)
    t0 = time.perf_counter()
    n = len(names)
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        noisy = frozenset(a.noise_fields) if (a.noisy and a.noise_fields) else a.noisy
        results = list(ex.map(run_scenario, names, [noisy] * n, [600.0] * n, [300.0] * n, [1.0] * n,
                              [(320.0, 420.0, 520.0)] * n, [io] * n, [po] * n, [oo] * n))
    print(summarise(results, a.brief))
    save_plots(results, Path(a.out))
    print(f"plots in {a.out}/; wall {time.perf_counter() - t0:.0f} s; sensors {'noisy' if a.noisy else 'perfect'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
