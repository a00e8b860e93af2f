"""Score predictions as a navigator would (docs/design.md sec. 7b): against the path the true ship sails
with the present orders held (the simulator's held-order truth CSV), beside the baselines a
bridge already has (velocity vector = dead reckoning, constant turn rate = ECDIS curved
predictor) computed on the same instants from the true state.

Used by ``companion demo`` and ``companion report``; independent of the pipeline that made
the predictions (it reads only the files).
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.core.geo import LocalFrame
from companion.formats.predictions import read_predictions
from companion.predict.predictor import PredictConfig, Predictor

HORIZONS_S = (30.0, 60.0, 120.0)


def read_held(path: str | Path) -> dict[float, np.ndarray]:
    """Held-order paths by fork time: array rows (t_offset, lat, lon, phi_rad)."""
    paths: dict[float, list] = defaultdict(list)
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        for row in r:
            paths[float(row["t_start_s"])].append((float(row["t_offset_s"]), float(row["lat_deg"]),
                                                   float(row["lon_deg"]), float(row["phi_rad"])))
    return {t: np.asarray(v) for t, v in paths.items()}


def read_truth(path: str | Path):
    from companion.formats.truth import TruthSample
    cols = TruthSample.columns()
    out = []
    with open(path, newline="") as f:
        r = csv.reader(f)
        head = next(r)
        if head != cols:
            raise ValueError(f"{path} is not a sim-bridge truth CSV (columns differ)")
        for row in r:
            out.append(TruthSample(*map(float, row)))
    return out


@dataclass
class Score:
    n: int = 0
    errors_m: dict = field(default_factory=lambda: defaultdict(list))   # (predictor, horizon) -> [m]
    roll_err_deg: list = field(default_factory=list)
    times_s: list = field(default_factory=list)

    def median(self, pred: str, horizon: float) -> float:
        v = self.errors_m.get((pred, horizon), [])
        return float(np.median(v)) if v else math.nan

    def p95(self, pred: str, horizon: float) -> float:
        v = self.errors_m.get((pred, horizon), [])
        return float(np.percentile(v, 95)) if v else math.nan


def score(predictions: str | Path, held_csv: str | Path, truth_csv: str | Path,
          epoch_s: float = 0.0, warmup_s: float = 300.0, tol_s: float = 5.0,
          length_m: float = 175.0, u0_mps: float = 7.0) -> Score:
    """Errors of the published (valid) predictions after ``warmup_s``, with baselines on the
    same instants.

    A prediction made at t is scored against the latest held-order fork tf <= t (at most
    ``tol_s`` earlier) when the orders did not change between tf and t: the fork then is the
    path the ship sails from t with the orders held, and its point at t + h is compared with
    the prediction's point at offset h (the held horizon must reach t - tf + 120 s)."""
    held = read_held(held_csv)
    truth = read_truth(truth_csv)
    dt_truth = truth[1].t_s - truth[0].t_s
    from companion.formats.truth import to_ship_state
    forks = np.array(sorted(held))
    frame = LocalFrame(truth[0].lat_deg, truth[0].lon_deg)
    base = Predictor(PredictConfig(track_every_s=2.0, length_m=length_m, u0_mps=u0_mps))  # the ship's envelope
    sc = Score()
    for p in read_predictions(predictions):
        t = p.t - epoch_s
        if t < warmup_s or not p.valid or not forks.size:
            continue
        i = int(np.searchsorted(forks, t + 1e-6)) - 1
        if i < 0:
            continue
        tf = float(forks[i])
        hp = held[tf]
        k_truth = int(round(t / dt_truth))
        k_fork = int(round(tf / dt_truth))
        if t - tf > tol_s or k_truth >= len(truth) or hp[-1, 0] < (t - tf) + max(HORIZONS_S) - 1e-6:
            continue
        orders = {(truth[k].delta_c_rad, truth[k].n_c_rpm) for k in range(k_fork, k_truth + 1)}
        if len(orders) != 1:
            continue  # the helm moved between the fork and the prediction
        tr = truth[k_truth]
        st = to_ship_state(tr)
        cands = {"model": p,
                 "ctrv": base.predict(st, None, None, predictor="ctrv"),
                 "dr": base.predict(st, None, None, predictor="dr")}
        ok = True
        for name, q in cands.items():
            offs = np.array([pt[0] for pt in q.path])
            lats, lons = [pt[1] for pt in q.path], [pt[2] for pt in q.path]
            for hz in HORIZONS_S:
                # the path's point at offset hz: its track step follows the ship (L/U0), so
                # 30/60/120 s need not be points of it (between two points: linear)
                if not offs.size or hz > offs[-1] + 1e-6:
                    ok = False
                    continue
                # held point at the same absolute time (start times may differ by < tol_s)
                th = hz + (t - tf) if name == "model" else hz + (tr.t_s - tf)
                lat_h = float(np.interp(th, hp[:, 0], hp[:, 1]))
                lon_h = float(np.interp(th, hp[:, 0], hp[:, 2]))
                n1, e1 = frame.to_ned(float(np.interp(hz, offs, lats)), float(np.interp(hz, offs, lons)))
                n2, e2 = frame.to_ned(lat_h, lon_h)
                sc.errors_m[(name, hz)].append(math.hypot(n1 - n2, e1 - e2))
        if ok:
            phi = np.degrees(hp[:, 3])
            sc.roll_err_deg.append(max(abs(p.max_roll_port_deg - max(0.0, -phi.min())),
                                       abs(p.max_roll_stbd_deg - max(0.0, phi.max()))))
            sc.times_s.append(t)
            sc.n += 1
    return sc


def format_score(sc: Score, length_m: float = 175.0) -> str:
    lines = [f"{sc.n} scored instants (valid predictions after warm-up, orders unchanged since the held-order fork)",
             f"{'predictor':10s} " + " ".join(f"{int(h):>4d}s med" for h in HORIZONS_S)
             + f" {'120s p95':>9s} {'med/L':>6s}"]
    for name in ("model", "ctrv", "dr"):
        meds = [sc.median(name, h) for h in HORIZONS_S]
        lines.append(f"{name:10s} " + " ".join(f"{m:8.1f}" for m in meds)
                     + f" {sc.p95(name, 120.0):9.1f} {meds[-1] / length_m:6.3f}")
    roll_err = np.asarray(sc.roll_err_deg, dtype=float)
    published = roll_err[np.isfinite(roll_err)]  # max roll is withheld (NaN) when its interval is unbounded
    if published.size:
        lines.append(f"max-roll error (model): median {np.median(published):.2f} deg, "
                     f"p95 {np.percentile(published, 95):.2f} deg "
                     f"({published.size} of {roll_err.size} instants with a published max roll)")
    elif roll_err.size:
        lines.append(f"max-roll error (model): no max roll published on {roll_err.size} instants")
    m, c = sc.median("model", 120.0), sc.median("ctrv", 120.0)
    if m > 0 and math.isfinite(c):
        lines.append(f"constant-turn-rate / model median 120 s error: {c / m:.1f}x")
    return "\n".join(lines)
