"""The fleet bench's scoring harness against analytic truth (bench/fleet.py): on a straight
course the held-order path is a straight line, so dead reckoning from the filtered state is
nearly exact; in a settled steady turn it is a circle, so constant turn rate is nearly exact
while dead reckoning is far off. A time or frame misalignment in the harness breaks both."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import fleet  # noqa: E402


def _med(row, kind, i=2):
    return float(np.median([r[kind][i] for r in row["recs"] if math.isfinite(r[kind][i])]))


def test_harness_straight_and_steady_turn():
    st = fleet.run_row("containership_1to50", "straight", "full", duration_units=16.0, noise=False)
    tu = fleet.run_row("containership_1to50", "turn20", "full", duration_units=24.0, noise=False)
    for row in (st, tu):
        assert not row["died"] and row["missed_forks"] == 0
        # one scored instant per publication from the 12 L/U0 warm-up to the end: 25 per L/U0
        # (outputs.predict_rate_hz from [ship]), at most one per estimator step (here slowed to
        # the ship's 1 Hz log carried by the 1:50 model: 0.198 s, 17.9 per L/U0)
        expect = (row["n_units"] - 12.0) * min(25.0, row["T"] / row["h_s"])
        assert abs(len(row["recs"]) - expect) <= 2
    L = st["L"]
    dr_straight, ctrv_turn, dr_turn = _med(st, "dr"), _med(tu, "ctrv"), _med(tu, "dr")
    print(f"straight: DR {dr_straight / L:.4f} L; steady turn: CTRV {ctrv_turn / L:.4f} L, DR {dr_turn / L:.3f} L")
    # sensor resolution, not noise: SOG 0.01 kn = 5 mm/s over the 17 s horizon of the 3.5 m model
    assert dr_straight < 0.03 * L
    # the turn is still settling at 12 L/U0 (true-state CTRV is 0.03 L off there); the filtered
    # state's CTRV (companion.predict) adds its own share, growing with the horizon
    assert ctrv_turn < 0.2 * L and ctrv_turn < 0.1 * dr_turn and dr_turn > 1.0 * L
    assert all(r["dpsi"] > 10.0 for r in tu["recs"])
