"""companion.eval.scoring against constructed truths: a prediction that *is* the true held-order
path scores ~0, one shifted by a known distance scores that distance, and a prediction made
between two forks is scored only when the helm did not move in between."""

import math

import numpy as np
import pytest

from companion.eval.scoring import read_held, score
from companion.formats.predictions import Prediction, PredictionWriter
from sim_bridge.io.truth_out import TruthFiles
from sim_bridge.sim.manoeuvres import Schedule
from sim_bridge.sim.simulator import SimConfig, Simulator

N0 = 66.8523219694


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("score")
    # straight, then 10 deg rudder at 62 s (between two forks) (held to the end): forks before 62 s see the
    # helm move later, but they are held-order forks, so they stay straight.
    sim = Simulator(SimConfig(rudder_limit_deg=20.0), Schedule([(0.0, 0.0, N0), (62.0, 10.0, N0)]))
    files = TruthFiles(sim, str(d / "truth.csv"), str(d / "held.csv"), every_s=5.0, horizon_s=125.0)
    samples = []
    for k in range(int(300 / sim.h) + 1):
        samples.append(files.record(sim))
        if k < int(300 / sim.h):
            sim.step()
    files.close()
    return d, samples, sim.frame


def _write(path, preds):
    with PredictionWriter(path) as w:
        for p in preds:
            w.write(p)


def _from_held(held, tf, t_pred, frame, shift_n=0.0, step_s=2.0):
    """A prediction at t_pred whose path is the held path from fork tf, re-based at t_pred,
    with a point every step_s up to 120 s (or the first step beyond)."""
    hp = held[tf]
    pts = []
    for off in step_s * np.arange(int(math.ceil(120.0 / step_s - 1e-9)) + 1):
        th = off + (t_pred - tf)
        lat = float(np.interp(th, hp[:, 0], hp[:, 1]))
        lon = float(np.interp(th, hp[:, 0], hp[:, 2]))
        n, e = frame.to_ned(lat, lon)
        lat, lon = frame.to_latlon(n + shift_n, e)
        pts.append((float(off), lat, lon, 0.0, 0.0))
    return Prediction(t=t_pred, lat=pts[0][1], lon=pts[0][2], heading_deg=0.0, model="model", valid=True,
                      path=pts, max_roll_port_deg=0.0, max_roll_stbd_deg=0.0)


@pytest.mark.parametrize("step_s", [2.0, 3.212])   # 3.212 s: the KVLCC2's track step (4.8 L/U0 / 60)
def test_exact_and_shifted_predictions_score_their_error(run, tmp_path, step_s):
    """The score is read at 30, 60 and 120 s whether or not those are points of the path
    (its step follows the ship's L/U0, not whole seconds)."""
    d, samples, frame = run
    held = read_held(d / "held.csv")
    exact = [_from_held(held, tf, tf + 2.0, frame, step_s=step_s) for tf in (100.0, 150.0, 170.0)]
    shifted = [_from_held(held, tf, tf + 2.0, frame, shift_n=25.0, step_s=step_s) for tf in (100.0, 150.0, 170.0)]
    _write(tmp_path / "exact.jsonl", exact)
    _write(tmp_path / "shift.jsonl", shifted)
    s0 = score(tmp_path / "exact.jsonl", d / "held.csv", d / "truth.csv", warmup_s=0.0)
    s1 = score(tmp_path / "shift.jsonl", d / "held.csv", d / "truth.csv", warmup_s=0.0)
    assert s0.n == s1.n == 3
    # off the path's points the turning path is read on its chord: a few cm at 3.2 s steps
    tol_m = 0.05 if step_s == 2.0 else 0.1
    assert s0.median("model", 120.0) < tol_m
    assert s1.median("model", 120.0) == pytest.approx(25.0, abs=tol_m)
    # the baselines are scored on the same instants: in a steady turn (rudder since 62 s)
    # dead reckoning misses the curve by hundreds of metres, the constant-turn arc far less
    assert s0.median("dr", 120.0) > 200.0
    assert s0.median("ctrv", 120.0) < s0.median("dr", 120.0) / 3


def test_prediction_across_a_helm_order_is_not_scored(run, tmp_path):
    d, samples, frame = run
    held = read_held(d / "held.csv")
    # fork at 55 s, prediction at 58 s: same orders -> scored. Prediction at 63 s: its latest
    # fork (60 s) still held the old order, the helm moved at 62 s -> not scored.
    p_ok = _from_held(held, 55.0, 58.0, frame)
    p_bad = _from_held(held, 60.0, 63.0, frame)
    _write(tmp_path / "p.jsonl", [p_ok, p_bad])
    sc = score(tmp_path / "p.jsonl", d / "held.csv", d / "truth.csv", warmup_s=0.0)
    assert sc.n == 1 and sc.times_s == [pytest.approx(58.0)]


def test_withheld_max_roll_is_not_a_nan_median():
    """A max roll withheld as NaN (unbounded interval) is left out of the roll statistics and
    counted, instead of turning the median into NaN."""
    from companion.eval.scoring import Score, format_score

    sc = Score(n=4, roll_err_deg=[0.5, math.nan, 1.5, math.nan])
    text = format_score(sc)
    assert "median 1.00 deg" in text and "2 of 4 instants" in text
    assert "no max roll published on 2 instants" in format_score(Score(n=2, roll_err_deg=[math.nan] * 2))
