"""Does the corridor mean what it says? Coverage of the 50 / 90 / 95 % corridors at 1.2 / 2.4 /
4.8 L/U0 (30 / 60 / 120 s on the containership) against the simulator's held-order truth
(docs/outputs.md "Corridor"), and the trial manoeuvres against the true ship given the same
orders.

Every scenario of the accuracy suite (bench/accuracy.py: nonlinear containership, 20 deg
rudder) and, for the fleet, the containership Froude-scaled 1:50, the KVLCC2 and the Otter
(zig-zag 20/20 and the seeded random helm, times in L/U0): the companion's identifier, current
estimator, predictor and corridor stage (companion.predict.trust) fed perfect-sensor states at
125 per L/U0, publishing 25 per L/U0 as the pipeline does (5 Hz and 1 Hz on the containership),
horizon 4.8 L/U0; every ``--every-lu`` L/U0 the
true ship is forked with the present orders held and the published path's points at 1/4, 1/2
and all of the horizon are tested against the ellipse of their half-widths. For the 50 and 90
% rows the same ensemble spread is calibrated at that probability (what ``[corridor]
probability`` would publish). Split at 10 L/U0 after the start (the young model) and after.
An unbounded corridor (a young model's diverging draws) counts as covering and is counted.
After 10 L/U0, every L/U0, the five rudder trials (hard over and half each way, midships) are
run and their end points compared with forks given the same rudder order, and the rudder
advice for a roll limit of ADVICE_FRACTION x the largest true roll of the first 10 L/U0 is held
on forks (is the true max roll under the limit?). A rudderless boat (the Otter) gets the
pre-filter's differential-thrust states (``ship_state``).

    .venv/bin/python bench/calibration.py [--only thesis zigzag20] [--jobs 2] [--every-lu 0.24]
    .venv/bin/python bench/calibration.py --timing     # ms per corridor, per 8 trial paths
"""

from __future__ import annotations

import argparse
import dataclasses
import json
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
from companion.core.units import DEG  # noqa: E402
from companion.filter.current import CurrentEstimator  # noqa: E402
from companion.formats.truth import to_ship_state  # noqa: E402
from companion.ident.identify import IdentConfig, Identifier  # noqa: E402
from companion.predict.corridor import Calibrator, CorridorConfig, ellipse_k, half_width  # noqa: E402
from companion.predict.predictor import PredictConfig, Predictor  # noqa: E402
from companion.predict.trust import TrustStage  # noqa: E402
from sim_bridge.io.sensors import SensorConfig  # noqa: E402
from sim_bridge.sim.manoeuvres import get_scenario  # noqa: E402
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402

PROBS = (0.5, 0.9, 0.95)
HORIZON_LU = 4.8                     # 120 s on the containership (L/U0 = 25 s)
FRACTIONS = (0.25, 0.5, 1.0)         # 30 / 60 / 120 s on the containership
YOUNG_LU = 10.0
TRIAL_EVERY_LU = 1.0                 # rudder trials scored this often after YOUNG_LU
ADVICE_FRACTION = 0.8             # roll limit for the advice check: this share of the largest
ADVICE_MIN_ROLL_DEG = 0.5         # true roll in the first YOUNG_LU (a ship that rolls less: none)
RUDDER_TRIALS = ("port hard over", "stbd hard over", "port half", "stbd half", "midships")

# fleet: (ship, Froude scale, scenario name in L/U0 (sim_bridge.sim.manoeuvres), rudder limit
# deg or None = the ship's own, run length in L/U0)
FLEET = {
    "container_1:50_zigzag20": ("containership", 1 / 50, "zigzag20", 20.0, 60.0),
    "container_1:50_random_helm": ("containership", 1 / 50, "random_helm", 20.0, 60.0),
    "kvlcc2_zigzag20": ("kvlcc2", 1.0, "zigzag20", None, 24.0),
    "kvlcc2_random_helm": ("kvlcc2", 1.0, "random_helm", None, 30.0),
    "otter_zigzag20": ("otter", 1.0, "zigzag20", None, 60.0),
    "otter_random_helm": ("otter", 1.0, "random_helm", None, 60.0),
}


def rates(L: float, U0: float) -> tuple[float, float]:
    """(estimator step, publication interval) in s as the pipeline derives them from L and U0
    (companion.filter.prefilter: 125 states per L/U0; companion.app.config: 25 predictions per
    L/U0; 0.2 s and 1 s for the containership)."""
    from companion.app.config import OutputsConfig
    from companion.filter.prefilter import PreFilter, PreFilterConfig
    scale = ShipScale(L, U0)
    return PreFilter(PreFilterConfig(), scale).h_s, 1.0 / float(OutputsConfig().resolved(scale).predict_rate_hz or 1.0)


def _sim(name: str) -> tuple[Simulator, float]:
    """The scenario's simulator, its step a whole fraction of the ship's estimator step."""
    if name in SCENARIOS:
        make, over, _ = SCENARIOS[name]
        return Simulator(SimConfig(model="nonlinear", rudder_limit_deg=20.0, step_s=0.1, seed=1, **over), make()), 20.0
    ship, scale, scen, lim, _ = FLEET[name]
    probe = Simulator(SimConfig(ship=ship, scale=scale, seed=1), None)
    T = probe.ship.time_s
    h_est, _ = rates(probe.ship.length_m, probe.ship.u0_mps)
    step = h_est / math.ceil(h_est / probe.h - 1e-9)
    sim = Simulator(SimConfig(ship=ship, scale=scale, rudder_limit_deg=lim, seed=1, step_s=step),
                    get_scenario(scen, T))
    return sim, float(sim.cfg.rudder_limit_deg)


def ship_state(sim: Simulator, tr):
    """The perfect-sensor state of ``tr``; for a rudderless twin-screw boat (the Otter) as the
    pre-filter makes it (companion.filter.prefilter): both shafts, the differential thrust of
    their speeds as the steering input and of their orders (the skid-steer mix of the
    simulator's rudder-equivalent order, as the autopilot's servo outputs give it)."""
    s = to_ship_state(tr)
    if not (sim.rudderless and sim.twin):
        return s
    from companion.filter.prefilter import diff_thrust
    from sim_bridge.ships.otter import mix
    shafts = (tr.n_rpm, tr.n2_rpm)                       # shaft 1 = stbd, 2 = port (NMEA RPM)
    dt = diff_thrust([(1, (tr.t_s, (tr.n_rpm,))), (2, (tr.t_s, (tr.n2_rpm,)))])
    lim = math.radians(sim.cfg.rudder_limit_deg)
    port_c, stbd_c = mix(tr.delta_c_rad / lim if lim > 0 else 0.0, tr.n_c_rpm)
    dto = diff_thrust([(1, (tr.t_s, (stbd_c,))), (2, (tr.t_s, (port_c,)))])
    valid = (s.valid - {"delta_rad", "delta_order_rad", "delta_sq_rad2"}) | {
        "diff_thrust", "diff_thrust_order", "delta_sq_rad2", "n_rpm", "n_abs_n_rpm2"}
    return dataclasses.replace(
        s, shafts_rpm=shafts, n_rpm=0.5 * (tr.n_rpm + tr.n2_rpm), n_abs_n_rpm2=sum(n * abs(n) for n in shafts),
        rudders_rad=(), delta_rad=math.nan, delta_order_rad=math.nan, diff_thrust=dt, diff_thrust_order=dto,
        delta_sq_rad2=dt * dt, valid=frozenset(valid))


def run(name: str, every_lu: float, duration_lu: float, corridor: dict | None = None) -> dict:
    """One scenario: states and publication at the pipeline's rates (``rates``), a held-order
    fork every ``every_lu`` L/U0 scored at the FRACTIONS of the 4.8 L/U0 horizon, and after
    YOUNG_LU the rudder trials every TRIAL_EVERY_LU against forks given the same orders."""
    from companion.predict.trial import standard_trials
    sim, lim = _sim(name)
    if name in FLEET:
        duration_lu = FLEET[name][4]
    spec = sim.ship
    L, U0 = spec.length_m, spec.u0_mps
    LU = L / U0
    h = sim.h
    h_est, pub_s = rates(L, U0)
    H = math.ceil(HORIZON_LU * LU / h_est - 1e-9) * h_est     # on the model's step grid
    # the pipeline's settings for the ship's own sway source (IdentConfig.for_sway): a ship
    # with a Doppler log the logged sway's (no ELS noise terms, no lateral reset, the
    # slipstream terms), one without (the Otter) the observer's, though the true states give
    # both the sway
    logged = "log" in SensorConfig.for_ship(sim.ship).specs
    ident = Identifier(IdentConfig(length_m=L, u0_mps=U0, h_s=h_est).for_sway(logged=logged))
    cur = CurrentEstimator(scale=ShipScale(L, U0))
    pcfg = PredictConfig(rudder_limit_deg=lim, horizon_s=H, track_every_s=H / 60.0, length_m=L, u0_mps=U0)
    pred = Predictor(pcfg)
    stage = TrustStage(CorridorConfig(**(corridor or {})), pcfg, L)
    cor = stage.corridor
    reqs = [r for r in standard_trials(lim) if r.label in RUDDER_TRIALS]
    recs, trials, advice = [], [], []
    roll_seen = 0.0                 # the largest true roll in the first YOUNG_LU (deg)
    n_steps = int(round(duration_lu * LU / h))
    st_every = max(1, int(round(h_est / h)))
    pub_every = st_every * max(1, int(round(pub_s / h_est)))
    fork_every = max(pub_every, int(round(every_lu * LU / h / pub_every)) * pub_every)
    trial_every = max(pub_every, int(round(TRIAL_EVERY_LU * LU / h / pub_every)) * pub_every)
    h_steps = int(round(H / h))
    t_cost = []
    for k in range(n_steps + 1):
        tr = sim.truth
        if tr.t_s < YOUNG_LU * LU:
            roll_seen = max(roll_seen, abs(math.degrees(tr.phi_rad)))
        if k % st_every == 0:
            s = ship_state(sim, tr)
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
                    n, e, _, _ = sim.fork().advance_held(h_steps)
                    offs = np.array([q[0] for q in p.path])
                    raw_a, raw_c = cor.last.along_std_raw_m, cor.last.cross_std_raw_m
                    cur_m = np.broadcast_to(cor.last.current_std_m, raw_a.shape)
                    rec = {"t_lu": tr.t_s / LU, "hw120": (p.along_hw_m[-1] / L, p.cross_hw_m[-1] / L)}
                    for fr in FRACTIONS:
                        i = int(np.argmin(np.abs(offs - fr * H)))
                        j = min(len(n) - 1, int(round(offs[i] / h)))
                        dn = n[j] - tr.north_m - p.ne_m[i][0]
                        de = e[j] - tr.east_m - p.ne_m[i][1]
                        al, cx = _along_cross(p, i, dn, de)
                        for pr in PROBS:
                            f = max(float(cor.calib.factor_at(np.array([offs[i]]), pr)[0]), cor.last_factor_floor)
                            ka = half_width(ellipse_k(pr), f, raw_a[i], cur_m[i])
                            kc = half_width(ellipse_k(pr), f, raw_c[i], cur_m[i])
                            unb = not (math.isfinite(ka) and math.isfinite(kc))
                            rec[(pr, fr)] = True if unb else bool((al / ka) ** 2 + (cx / kc) ** 2 <= 1.0)
                            rec[("unb", fr)] = bool(unb)
                        rec[("err", fr)] = math.hypot(dn, de) / L
                        # the factor this point needed at 95 % and the one it got (diagnosis)
                        with np.errstate(all="ignore"):
                            pt = np.square(np.array([[al, cx, raw_a[i], raw_c[i], cur_m[i]]]))
                        rec[("need", fr)] = math.sqrt(float(Calibrator.needed_factor2(pt, ellipse_k(0.95) ** 2)[0]))
                        rec[("f", fr)] = max(float(cor.calib.factor_at(np.array([offs[i]]), 0.95)[0]),
                                            cor.last_factor_floor)
                        rec[("raw", fr)] = (float(raw_a[i]) / L, float(raw_c[i]) / L, float(cur_m[i]) / L)
                        rec[("alcx", fr)] = (al / L, cx / L)
                    recs.append(rec)
                if k % trial_every == 0 and tr.t_s >= YOUNG_LU * LU and p.model_usable:
                    t0 = time.perf_counter()
                    tps = stage.trials(s, m, ident, ce, pred, reqs)
                    dt = time.perf_counter() - t0
                    by = {r.label: r for r in reqs}
                    for tp in tps:
                        _, rud, _ = by[tp.trial].steps[0]
                        f = sim.fork()
                        f.set_helm(rud * DEG)
                        n, e, _, _ = f.advance_held(h_steps)
                        dn = n[-1] - tr.north_m - tp.ne_m[-1][0]
                        de = e[-1] - tr.east_m - tp.ne_m[-1][1]
                        al, cx = _along_cross(tp, len(tp.path) - 1, dn, de)
                        inside = (al / tp.along_hw_m[-1]) ** 2 + (cx / tp.cross_hw_m[-1]) ** 2 <= 1.0 \
                            if tp.along_hw_m and math.isfinite(tp.along_hw_m[-1]) else True
                        ratio = math.hypot(al / tp.along_hw_m[-1], cx / tp.cross_hw_m[-1]) \
                            if tp.along_hw_m and math.isfinite(tp.along_hw_m[-1]) else 0.0
                        trials.append({"err": math.hypot(dn, de) / L, "inside": bool(inside), "label": tp.trial,
                                       "ratio": ratio, "al": al / L, "cx": cx / L, "dpsi": _dpsi(tp),
                                       "hwa": tp.along_hw_m[-1] / L, "hwc": tp.cross_hw_m[-1] / L,
                                       "t_lu": tr.t_s / LU, "hw": max(tp.along_hw_m[-1], tp.cross_hw_m[-1]) / L,
                                       "ms": 1e3 * dt / max(1, len(tps))})
                    if roll_seen >= ADVICE_MIN_ROLL_DEG:
                        advice.extend(_advice_cases(sim, stage, s, m, ident, ce, pred, ADVICE_FRACTION * roll_seen,
                                                    h_steps, tr.t_s / LU))
        sim.step()
    return {"name": name, "recs": recs, "trials": trials, "advice": advice,
            "ms": 1e3 * float(np.median(t_cost)) if t_cost else math.nan,
            "hindcasts": cor.n_hindcasts, "L": L, "LU": LU}


def _advice_cases(sim, stage, s, m, ident, ce, pred, limit_deg: float, h_steps: int, t_lu: float) -> list[dict]:
    """Roll-limited rudder advice for ``limit_deg`` from now, each side's advised rudder held
    on a fork of the true ship over the horizon: is its true max roll under the limit?"""
    from companion.predict.roll_advice import NONE_SAFE, advise
    a = advise(stage.corridor, s, m, ident, ce, pred.rudder_rate.rate_radps, limit_deg)
    out = []
    for sign, mag in ((-1.0, a.port_deg), (1.0, a.stbd_deg)):
        if not math.isfinite(mag):
            continue
        case = {"t_lu": t_lu, "limit": limit_deg, "mag": mag, "none_safe": mag == NONE_SAFE}
        if mag != NONE_SAFE:
            f = sim.fork()
            f.set_helm(sign * mag * DEG)
            _, _, _, phi = f.advance_held(h_steps)
            case["true_max"] = max(abs(math.degrees(x)) for x in phi)
            case["ok"] = case["true_max"] < limit_deg
        out.append(case)
    return out


def _dpsi(p) -> float:
    """Heading change over the path (deg, + to starboard)."""
    return (p.path[-1][3] - p.path[0][3] + 180.0) % 360.0 - 180.0


def _along_cross(p, i: int, dn: float, de: float) -> tuple[float, float]:
    """(dn, de) in the axes of the predicted course at path point i."""
    a0, a1 = p.ne_m[max(i - 1, 0)], p.ne_m[min(i + 1, len(p.ne_m) - 1)]
    cr = math.atan2(a1[1] - a0[1], a1[0] - a0[0])
    return dn * math.cos(cr) + de * math.sin(cr), -dn * math.sin(cr) + de * math.cos(cr)


def ship_of(name: str) -> str:
    return FLEET[name][0] + ("" if FLEET[name][1] == 1.0 else f" 1:{round(1 / FLEET[name][1])}") \
        if name in FLEET else "containership"


def table(results) -> str:
    lines = []
    hdr = (f"{'scenario':26s} {'phase':6s} {'n':>4s} | " + " ".join(f"{int(p * 100):>2d}%@{fr:<4g}"
                                                            for p in PROBS for fr in FRACTIONS)
           + f" | {'hw@H med/L':>10s} {'err@H/L':>7s} {'unb':>4s}")
    lines.append("horizon H = 4.8 L/U0 (120 s containership); columns: coverage at 0.25 / 0.5 / 1 H")
    lines.append(hdr)
    lines.append("-" * len(hdr))
    pools: dict = {}
    for r in results:
        for phase, sel in (("young", lambda x: x["t_lu"] < YOUNG_LU), ("after", lambda x: x["t_lu"] >= YOUNG_LU)):
            rs = [x for x in r["recs"] if sel(x)]
            pools.setdefault((ship_of(r["name"]), phase), []).extend(rs)
            pools.setdefault(("ALL", phase), []).extend(rs)
            lines.append(_row(r["name"], phase, rs))
    lines.append("-" * len(hdr))
    for (ship, phase), rs in pools.items():
        lines.append(_row(ship, phase, rs))
    lines.append("-" * len(hdr))
    a, y = pools.get(("ALL", "after"), []), pools.get(("ALL", "young"), [])
    if a:
        c95 = " / ".join(f"{np.mean([x[(0.95, fr)] for x in a]):.2f}" for fr in FRACTIONS)
        c95y = " / ".join(f"{np.mean([x[(0.95, fr)] for x in y]):.2f}" for fr in FRACTIONS) if y else "-"
        hw = [max(x["hw120"]) for x in a if math.isfinite(max(x["hw120"]))]
        lines.append(f"goals: 95 % at 0.25/0.5/1 H after warm-up {c95} (0.90-0.98), first {YOUNG_LU:.0f} L/U0 "
                     f"{c95y} (>= 0.85); median larger half-width at H {np.median(hw) if hw else math.nan:.3f} L "
                     "(<= 0.1)")
    tri: dict = {}
    for r in results:
        tri.setdefault(ship_of(r["name"]), []).extend(r["trials"])
    for ship, ts in tri.items():
        if ts:
            lines.append(f"trials {ship:24s}: {len(ts):4d} rudder trial paths after {YOUNG_LU:.0f} L/U0, end-point "
                         f"error median {np.median([t['err'] for t in ts]):.3f} L (goal <= 0.1), "
                         f"inside corridor {np.mean([t['inside'] for t in ts]):.2f}, "
                         f"{np.median([t['ms'] for t in ts]):.1f} ms per trial path")
        else:
            lines.append(f"trials {ship:24s}: none (no usable model after {YOUNG_LU:.0f} L/U0, or no rudder: "
                         "differential-thrust trial orders are not offered)")
    adv: dict = {}
    for r in results:
        adv.setdefault(ship_of(r["name"]), []).extend(r.get("advice", []))
    for ship, cs in adv.items():
        held = [c for c in cs if not c["none_safe"]]
        if held:
            lim = np.median([c['limit'] for c in cs])
            lines.append(f"roll advice {ship:19s}: {len(cs):4d} cases after {YOUNG_LU:.0f} L/U0 (limit "
                         f"{ADVICE_FRACTION:g} x the largest roll seen, median {lim:.1f} "
                         f"deg), advised rudder held: true max roll under the limit in "
                         f"{np.mean([c['ok'] for c in held]):.2f} of {len(held)} (goal >= 0.95), advice median "
                         f"{np.median([c['mag'] for c in held]):.1f} deg, none safe {sum(c['none_safe'] for c in cs)}")
        elif cs:
            lines.append(f"roll advice {ship:19s}: {len(cs)} cases, none safe in all")
    ms = [r["ms"] for r in results if math.isfinite(r["ms"])]
    lines.append(f"corridor cost per prediction (this machine, median over runs): "
                 f"{np.median(ms) if ms else math.nan:.1f} ms")
    return "\n".join(lines)


def _row(name, phase, rs) -> str:
    if not rs:
        return f"{name:26s} {phase:6s} {0:4d} | no corridor published (no usable model)"
    cov = " ".join(f"{np.mean([x[(p, fr)] for x in rs]):7.2f}" for p in PROBS for fr in FRACTIONS)
    hw = [max(x["hw120"]) for x in rs]
    fin = [v for v in hw if math.isfinite(v)]
    unb = np.mean([x[("unb", 1.0)] for x in rs])
    return (f"{name:26s} {phase:6s} {len(rs):4d} | {cov} | {np.median(fin) if fin else math.nan:10.3f} "
            f"{np.median([x[('err', 1.0)] for x in rs]):7.3f} {unb:4.2f}")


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
    c = clock(lambda: stage.corridor.run(s, m, ident, None, [OrderSchedule.held()], rate, spread_only=True))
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
    ap.add_argument("--every-lu", type=float, default=0.16,
                    help="held-order fork every this many L/U0 (default 0.16: 4 s on the containership)")
    ap.add_argument("--duration-lu", type=float, default=24.0,
                    help="run length of the containership suite in L/U0 (default 24: 600 s; the fleet's: FLEET)")
    ap.add_argument("--corridor", nargs="*", default=[], metavar="KEY=VALUE",
                    help="CorridorConfig settings to try (numbers), e.g. turn_rel=0.02")
    ap.add_argument("--json", help="also write the per-scenario records here (before/after comparisons)")
    ap.add_argument("--timing", action="store_true", help="only the cost of a corridor and of 8 trial paths")
    a = ap.parse_args(argv)
    if a.timing:
        print(timing())
        return 0
    names = a.only or (list(SCENARIOS) + list(FLEET))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        defaults = CorridorConfig()
        over = {k: type(getattr(defaults, k))(float(v)) for k, v in (x.split("=", 1) for x in a.corridor)}
        results = list(ex.map(run, names, [a.every_lu] * len(names), [a.duration_lu] * len(names),
                              [over] * len(names)))
    print(table(results))
    print(f"wall {time.perf_counter() - t0:.0f} s; perfect sensors; forks every {a.every_lu:g} L/U0")
    if a.json:
        Path(a.json).write_text(json.dumps([{**r, "recs": [{str(k): v for k, v in x.items()} for x in r["recs"]]}
                                            for r in results]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
