"""The default simulated ship as a new user first meets it: ``sim-bridge run --scenario
zigzag20`` (stock container.m, 10 deg rudder limit, orders of 20 deg: the rudder saturates)
logged to NMEA, ``companion replay`` with the default configuration, scored against the
bridge's held-order truth (the true ship forked and sailed with the orders held,
docs/design.md sec. 7b) by ``companion.eval.scoring``.

Goals: 120 s median end-point error <= 0.1 L, max-roll error median <= 0.5 deg, and the
identified model beating the constant-turn-rate arc on the same instants. A predictor that
steers the rudder toward the 20 deg order the rudder never reaches fails the first two
(134 m median and +50 % max roll were measured with that fault).
"""

from __future__ import annotations

import numpy as np
import pytest

from companion.eval.scoring import score
from e2e_util import Procs, child_env, need

pytestmark = pytest.mark.timeout(240)

L_M = 175.0
EPOCH = 1700000000.0


def test_stock_zigzag20_default_config(tmp_path):
    log, truth, held, pred = (tmp_path / n for n in ("l.nmea", "t.csv", "h.csv", "p.jsonl"))
    procs = Procs(tmp_path, child_env(tmp_path))
    try:
        sim = procs.start("sim", [need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "600",
                                  "--fast", "--nmea-log", log, "--truth-csv", truth, "--held-truth-csv", held])
        assert sim.wait(120) == 0, sim.stderr()[-2000:]
        rep = procs.start("replay", [need("companion"), "replay", log, "--predictions", pred])
        assert rep.wait(150) == 0, rep.stderr()[-2000:]
    finally:
        procs.stop_all()
    sc = score(pred, held, truth, epoch_s=EPOCH, warmup_s=300.0, length_m=L_M)
    m, c = sc.median("model", 120.0), sc.median("ctrv", 120.0)
    roll = np.asarray(sc.roll_err_deg, dtype=float)
    print(f"\nstock zig-zag 20/20, default config: {sc.n} instants, 120 s median model {m:.1f} m "
          f"({m / L_M:.3f} L), ctrv {c:.1f} m; max-roll error median {np.nanmedian(roll):.2f} deg")
    assert sc.n >= 80
    assert m <= 0.1 * L_M
    assert c > 1.5 * m
    assert np.isfinite(roll).mean() > 0.9      # max roll published, not withheld
    assert np.nanmedian(roll) <= 0.5
