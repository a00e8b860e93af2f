"""Diagnostic (helper kvzz): the online identifier vs the same structure fitted
offline over the whole run (no forgetting, no cond reset: batch least squares), both fed the
TRUE states (sway_yaw, no sensors, no pre-filter), each predicted 4.8 L/U0 from the true state
with the orders held, against the held-order truth at 1H (every 2 s after 12 L/U0).

    .venv/bin/python bench/offline_fit.py kvlcc2 zigzag10 "{'nc': 0}" "{}"

argv: ship, manoeuvre, IdentConfig overrides for both fits, overrides for the batch fit only.
KVLCC2 10/10 (main f6246be defaults, nc 5): online 0.086 L, batch 0.118 L (nc 5), batch nc 0 0.026 L;
online nc 0 + no cond reset 0.066 L."""
import ast
import dataclasses
import logging
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
logging.disable(logging.WARNING)
from companion.formats.truth import to_ship_state  # noqa: E402
from companion.ident.identify import IdentConfig, Identifier  # noqa: E402
from companion.predict.predictor import PredictConfig, Predictor  # noqa: E402
from sim_bridge.sim.manoeuvres import get_scenario  # noqa: E402
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402

SHIP = sys.argv[1] if len(sys.argv) > 1 else "kvlcc2"
MAN = sys.argv[2] if len(sys.argv) > 2 else "zigzag10"
extra_cfg = ast.literal_eval(sys.argv[3]) if len(sys.argv) > 3 else {}
batch_cfg = ast.literal_eval(sys.argv[4]) if len(sys.argv) > 4 else {}
sim0 = Simulator(SimConfig(ship=SHIP), None)
T, L, U0 = sim0.ship.time_s, sim0.ship.length_m, sim0.ship.u0_mps
sim = Simulator(SimConfig(ship=SHIP), get_scenario(MAN, T))
h = 0.2
every = int(round(h / sim.h))
H = math.ceil(4.8 * T / h - 1e-9) * h
hs = int(round(H / sim.h))
drop = frozenset(("p_radps", "phi_rad"))
def state(tr):
    st = to_ship_state(tr)
    return dataclasses.replace(st, valid=st.valid - drop)
base = dict(model="sway_yaw", length_m=L, u0_mps=U0, h_s=h)
base.update(extra_cfg)
online = Identifier(IdentConfig(**base))
bb = dict(base, forget_LU=1e7, reset_cond=1e30)
bb.update(batch_cfg)
batch = Identifier(IdentConfig(**bb))
pc = PredictConfig(horizon_s=H, track_every_s=H / 48, length_m=L, u0_mps=U0)
pred = Predictor(pc)
n = int(round(30 * T / sim.h))
recs = []
states = []
for k in range(n + 1):
    if k:
        sim.step()
    if k % every:
        continue
    tr = sim.truth
    st = state(tr)
    states.append(st)
    online.update(st)
    batch.update(st)
    pred.observe(st)
    t = tr.t_s
    if t >= 12 * T and (k // every) % 10 == 0:
        fk = sim.fork()
        nn, ee, psi, _ = fk.advance_held(hs)
        recs.append(dict(t=t, st=st, held=(nn[-1], ee[-1], psi[-1], nn[0], ee[0], psi[0]),
                         online=online.snapshot(), rstate=dict(pred.__dict__)))
bm = batch.snapshot()
def run(model, st):
    q = pred.predict(st, dataclasses.replace(model, usable=True), None, predictor="model")
    t, lat, lon = q.path[-1][:3]
    return sim.frame.to_ned(lat, lon), q
errs = {"online": [], "batch": [], "ctrv": []}
parts = {"online": [], "batch": []}
for r in recs:
    nh, eh, ph, n0, e0, p0 = r["held"]
    for kind in ("online", "batch"):
        m = r["online"] if kind == "online" else bm
        (nq, eq), q = run(m, r["st"])
        d = math.hypot(nq - nh, eq - eh)
        errs[kind].append(d / L)
        # along/cross relative to held end heading
        dn, de = nq - nh, eq - eh
        al = dn * math.cos(ph) + de * math.sin(ph)
        cr = -dn * math.sin(ph) + de * math.cos(ph)
        parts[kind].append((al / L, cr / L))
    q = pred.predict(r["st"], None, None, predictor="ctrv")
    t, lat, lon = q.path[-1][:3]
    nq, eq = sim.frame.to_ned(lat, lon)
    errs["ctrv"].append(math.hypot(nq - nh, eq - eh) / L)
for k, v in errs.items():
    print(f"{SHIP} {MAN} {k:7s} 1H median {np.median(v):.3f} L  mean {np.mean(v):.3f}  "
          f"p90 {np.percentile(v, 90):.3f}  n {len(v)}")
for k, v in parts.items():
    a = np.array(v)
    print(f"  {k}: along median|.| {np.median(abs(a[:, 0])):.3f} mean {a[:, 0].mean():+.3f}; "
          f"cross median|.| {np.median(abs(a[:, 1])):.3f}")
print("batch params:")
print(batch.params_row() if hasattr(batch, "params_row") else "")
