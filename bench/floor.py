"""The floor of the fleet bench's 1H error: the TRUE model (the simulator itself, orders held)
started from the companion's FILTERED state, against the held-order truth.

Rows as bench/fleet.py (same ship, manoeuvre, sensor suite, pipeline, scored instants). At
every scored instant the simulator's fork is copied, its kinematic state (position, heading,
surge, sway, yaw rate; roll rate and angle where the pipeline has them) replaced by the
pipeline's filtered state, and sailed with the held orders; the distance of its path from the
held-order truth at 0.25, 0.5 and 1 x the horizon is what no model can beat with that start
state. Propeller, heave and pitch states stay true (the ESC rpm is measured; the filter has
no heave / pitch). The same with only one part of the state taken from the filter says which
state error dominates:

- ``all``: everything above from the filter (the floor)
- ``pos``: only the position (lat / lon) from the filter
- ``psi``: only the heading
- ``uv``: only surge and sway
- ``r``: only the yaw rate

Printed per row: the medians (m and in L) of those at 1H over all scored instants and over the
turning ones (held path turns > 10 deg, the T goal's set), the fleet's model and arc for
comparison, and the filtered state's median absolute errors (position m, heading deg, u / v
m/s, r deg/s). No timed figures.

    nice .venv/bin/python bench/floor.py --ships otter --manoeuvres zigzag20 --suites full
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.fleet import EPOCH, FRACTIONS, MANOEUVRES, SHIPS, SUITES, run_row  # noqa: E402

VARIANTS = {"all": ("pos", "psi", "uv", "r", "roll"), "pos": ("pos",), "psi": ("psi",),
            "uv": ("uv",), "r": ("r",)}


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def floor_extra(fk, st, cur, sim, h_steps, horizon, held) -> dict:
    """Per scored instant: the true model's errors from (parts of) the filtered state, and the
    filtered state's errors (fleet.run_row's ``extra``)."""
    n_h, e_h = held
    x = fk.state
    # surge and sway as the predictor takes them (no log: the observer's, companion.filter.observer)
    u_f = st.u_mps if st.ok("u_mps") else getattr(cur, "surge_mps", math.nan)
    v_f = st.v_mps if st.ok("v_mps") else getattr(cur, "sway_mps", math.nan)
    nf, ef = sim.frame.to_ned(st.lat_deg, st.lon_deg)
    psi_f = x[5] + _wrap(st.psi_rad - x[5])
    dn, de = nf - x[3], ef - x[4]
    out = {"st_pos": math.hypot(dn, de), "st_along": dn * math.cos(x[5]) + de * math.sin(x[5]),
           "st_dt": st.t_s - EPOCH - fk.t_s, "st_psi": math.degrees(abs(psi_f - x[5])),
           "st_u": abs(u_f - x[0]), "st_v": abs(v_f - x[1]),
           "st_r": math.degrees(abs(st.r_radps - x[2]))}
    for name, parts in VARIANTS.items():
        c = fk.fork()
        y = c._x
        if "pos" in parts:
            y[3], y[4] = nf, ef
        if "psi" in parts:
            y[5] = psi_f
        if "uv" in parts:
            y[0], y[1] = u_f, v_f
        if "r" in parts:
            y[2] = st.r_radps
        if "roll" in parts and st.ok("p_radps", "phi_rad"):
            y[6], y[7] = st.p_radps, st.phi_rad
        try:
            nn, ee, _, _ = c.advance_held(h_steps)
        except Exception:  # noqa: BLE001 - a start state the true model cannot sail: not scored
            out["floor_" + name] = [math.nan] * len(FRACTIONS)
            continue
        errs = []
        for fr in FRACTIONS:
            j = int(round(fr * horizon / sim.h))
            errs.append(math.hypot(nn[j] - n_h[j], ee[j] - e_h[j]))
        out["floor_" + name] = errs
    return out


def _med(v):
    v = [a for a in v if math.isfinite(a)]
    return float(np.median(v)) if v else math.nan


def report(r) -> list[str]:
    rs, L = r["recs"], r["L"]
    turn = [x for x in rs if x["dpsi"] > 10.0]
    lines = [f"{r['ship']} {r['manoeuvre']} {r['suite']}: n {len(rs)} (turning {len(turn)}), L {L:g} m, "
             f"horizon 4.8 L/U0"]
    for label, sel in (("all instants", rs), ("turning", turn)):
        if not sel:
            continue
        cells = [f"{k} {_med([x[k][2] for x in sel]) / L:.3f}" for k in ("model", "ctrv")]
        cells += [f"{v} {_med([x['floor_' + v][2] for x in sel]) / L:.3f}" for v in VARIANTS]
        lines.append(f"  1H median / L, {label:12s}: " + "  ".join(cells))
    fl = [_med([x["floor_all"][i] for x in rs]) / L for i in range(len(FRACTIONS))]
    lines.append("  floor (all from filter) at " + ", ".join(f"{f:g}H {e:.3f} L" for f, e in zip(FRACTIONS, fl)))
    lines.append(f"  filtered-state median |error|: position {_med([x['st_pos'] for x in rs]):.2f} m, heading "
                 f"{_med([x['st_psi'] for x in rs]):.2f} deg, u {_med([x['st_u'] for x in rs]):.3f} m/s, "
                 f"v {_med([x['st_v'] for x in rs]):.3f} m/s, r {_med([x['st_r'] for x in rs]):.2f} deg/s; "
                 f"mean along-track position error {float(np.mean([x['st_along'] for x in rs])):+.2f} m "
                 f"(a lag shows as < 0), state time - instant {_med([x['st_dt'] for x in rs]):+.3f} s")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ships", nargs="*", default=["otter"], choices=list(SHIPS))
    ap.add_argument("--manoeuvres", nargs="*", default=list(MANOEUVRES), choices=list(MANOEUVRES))
    ap.add_argument("--suites", nargs="*", default=["full"], choices=list(SUITES))
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    for s in a.ships:
        for m in a.manoeuvres:
            for u in a.suites:
                r = run_row(s, m, u, seed=a.seed, extra=floor_extra)
                if r.get("skipped"):
                    print(f"{s} {m} {u}: skipped (sensor not fitted)")
                    continue
                print("\n".join(report(r)), flush=True)
    print("model / ctrv: the fleet bench's identified model and constant-turn-rate arc; all / pos / psi / uv / r: "
          "the true model (held orders) from the filtered state, or from the true state with only that part "
          "filtered")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
