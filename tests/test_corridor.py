"""Uncertainty corridor and max-roll interval (companion.predict.corridor; docs/outputs.md),
judged against the simulator's held-order truth: the true ship forked at the prediction's
instant with the present orders held."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from companion.eval.scoring import read_held, read_truth
from companion.formats.predictions import Prediction
from companion.predict.corridor import Calibrator, CorridorConfig
from companion.predict.trust import null_zone
from e2e_util import child_env, need
from trust_sim import identified

EPOCH = 1700000000.0


def test_calibrator_factor_recovers_the_scale_of_gaussian_errors():
    """Errors 3x the raw spread (2-D Gaussian): d^2 / 9 is chi2(2); the factor must be 3."""
    cfg = CorridorConfig()
    cal = Calibrator(cfg, 120.0)
    rng = np.random.default_rng(0)
    for _ in range(cfg.calib_window):
        a, c = rng.standard_normal(2) * 3.0
        cal.add(np.array([5.0, 115.0]), a, c, 1.0, 1.0)
    f = cal.factors()
    assert f[0] == pytest.approx(3.0, rel=0.15) and f[-1] == pytest.approx(3.0, rel=0.15)
    assert np.all(f[1:-1] >= cfg.young_inflation)   # buckets without data: young, wide
    assert cal.factors(0.5)[0] == pytest.approx(3.0, rel=0.2)


def _inside(p: Prediction, i: int, dn: float, de: float) -> bool:
    """(dn, de) = truth - prediction at path point i, in the ellipse of its half-widths (axes:
    the predicted course there)."""
    a0, a1 = p.ne_m[i - 1], p.ne_m[min(i + 1, len(p.ne_m) - 1)]
    cr = math.atan2(a1[1] - a0[1], a1[0] - a0[0])
    al = dn * math.cos(cr) + de * math.sin(cr)
    cx = -dn * math.sin(cr) + de * math.cos(cr)
    return (al / p.along_hw_m[i]) ** 2 + (cx / p.cross_hw_m[i]) ** 2 <= 1.0


def test_held_order_end_points_fall_inside_the_95_percent_corridor():
    idf = identified()
    inside, widths = [], []
    for inst in idf.instants:
        p = inst.prediction
        assert p.corridor_p == 0.95 and len(p.cross_hw_m) == len(p.path)
        n, e, _, phi = inst.sim.fork().advance_held(1200)
        dn = n[-1] - inst.state.north_m - p.ne_m[-1][0]
        de = e[-1] - inst.state.east_m - p.ne_m[-1][1]
        inside.append(_inside(p, len(p.path) - 1, dn, de))
        widths.append(max(p.along_hw_m[-1], p.cross_hw_m[-1]))
        # half-widths grow with the offset (uncertainty accumulates)
        assert p.cross_hw_m[-1] > p.cross_hw_m[5] > 0.0
    print(f"{sum(inside)}/{len(inside)} end points inside; median larger half-width {np.median(widths):.1f} m")
    # 13 instants of one run (bench/calibration.py measures the share over whole suites): the
    # misses are the first minute of 20 deg orders after 10 deg ones, where errors are largest
    assert np.mean(inside) >= 0.8


def test_null_zone_shows_the_heading_line_only_when_the_path_stays_near_it():
    def pred(curve_m):
        ts = np.arange(0.0, 122.0, 2.0)
        ne = [(7.0 * t, curve_m * (t / 120.0) ** 2) for t in ts]
        return Prediction(t=0.0, lat=10.0, lon=20.0, heading_deg=0.0, model="model", valid=True,
                          path=[(t, 10.0, 20.0, 0.0, 0.0) for t in ts], max_roll_port_deg=0.0,
                          max_roll_stbd_deg=0.0, ne_m=ne)
    straight = pred(5.0)
    assert null_zone(straight, 0.1 * 175.0) and straight.null_zone
    assert max(abs(e) for _, e in straight.ne_m) < 1e-9 and straight.ne_m[-1][0] == pytest.approx(840.0)
    turning = pred(60.0)
    assert not null_zone(turning, 0.1 * 175.0) and not turning.null_zone
    assert turning.ne_m[-1][1] == pytest.approx(60.0)


@pytest.mark.timeout(120)
def test_zigzag_max_roll_interval_contains_the_truth_or_is_not_published(tmp_path):
    """The early over-confident roll (a young model predicting 31-33 deg at t = 49 s of a 20 deg
    zig-zag, truth < 5 deg) must be a wide interval holding the truth or not be published;
    continued to 200 s so that published intervals are checked too."""
    env = child_env(tmp_path)
    log, held, truth, pred = (tmp_path / n for n in ("l.nmea", "held.csv", "truth.csv", "p.jsonl"))
    subprocess.run([need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "200", "--fast",
                    "--nmea-log", log, "--held-truth-csv", held, "--held-truth-every", "4",
                    "--held-truth-horizon", "125", "--truth-csv", truth],
                   check=True, env=env, capture_output=True, timeout=100)
    subprocess.run([need("companion"), "replay", str(log), "--predictions", str(pred), "--quiet"],
                   check=True, env=env, capture_output=True, timeout=100)
    forks = read_held(held)
    tr = read_truth(truth)
    ft = np.array(sorted(forks))
    n_model = n_pub = 0
    for line in pred.read_text().splitlines():
        d = json.loads(line)
        if d["model"] in ("ctrv", "dr") or not d["valid"]:
            continue
        n_model += 1
        t = d["t"] - EPOCH
        tf = float(ft[np.searchsorted(ft, t + 1e-6) - 1])
        k0, k1 = int(round(tf / 0.1)), int(round(t / 0.1))
        if len({(tr[k].delta_c_rad, tr[k].n_c_rpm) for k in range(k0, k1 + 1)}) != 1:
            continue                          # the helm moved between the fork and the prediction
        hp = forks[tf]
        sel = (hp[:, 0] >= t - tf) & (hp[:, 0] <= t - tf + d["horizon_s"] + 1e-6)
        phi = np.degrees(hp[sel, 3])
        true_port, true_stbd = max(0.0, -phi.min()), max(0.0, phi.max())
        for key, true in (("max_roll_port", true_port), ("max_roll_stbd", true_stbd)):
            lo, hi = d[key + "_iv_deg"]
            if lo is None:
                assert d[key + "_deg"] is None    # no interval, no max roll published
                continue
            n_pub += 1
            assert lo - 0.05 <= true <= hi + 0.05, (t, key, lo, hi, true)
    print(f"{n_model} model predictions, {n_pub} max-roll intervals published and checked")
    assert n_model > 50 and n_pub >= 10


def test_spread_only_scheme_matches_a_fine_step_reference():
    """The held-order corridor's cheaper two-step Adams-Bashforth spread (one rate evaluation
    per step) against Heun's method at a tenth of the step: the same 1-sigma widths within 3 %;
    a step beyond its stability region falls back to Heun."""
    from companion.predict.corridor import OrderSchedule, ab2_ok, input_track, integrate, spread
    idf = identified()
    inst = idf.instants[-2]
    cor = idf.stage.corridor
    ep = cor.params(idf.ident, inst.model)
    t = cor.nodes(inst.model)
    fine = np.linspace(0.0, t[-1], 10 * (len(t) - 1) + 1)
    st = cor.start(inst.state, inst.current, ep.n_members)
    rate = idf.predictor.rudder_rate.rate_radps
    sched = [OrderSchedule(((0.0, 20.0 * math.pi / 180.0, math.nan),))]    # a hard-over turn
    ref = spread(integrate(ep, st, input_track(inst.state, sched, fine, cor.pcfg, rate), fine))
    assert ab2_ok(ep, t[1] - t[0]) and cor._scheme(ep, t) == "ab2"
    sp = spread(integrate(ep, st, input_track(inst.state, sched, t, cor.pcfg, rate), t, scheme="ab2"))
    for a, b in ((sp.along_std_m, ref.along_std_m[:, ::10]), (sp.cross_std_m, ref.cross_std_m[:, ::10])):
        assert np.all(np.abs(a[0, 5:] - b[0, 5:]) <= 0.03 * b[0, 5:] + 0.05)
    assert not ab2_ok(ep, 100.0 * (t[1] - t[0]))


def test_turn_error_is_the_derivative_of_a_circle_by_its_turn():
    """A steady turn at rate r and speed U: the path with the heading change (1 + eps) times as
    large differs by eps x U r (integral of tau (-sin r tau, cos r tau)), analytically."""
    from companion.predict.corridor import EnsembleRun, turn_error
    U, r = 7.0, math.radians(0.5)
    t = np.linspace(0.0, 120.0, 61)
    psi = r * t
    run = EnsembleRun(t, *(x[None, None, :] for x in ((U / r) * np.sin(psi), (U / r) * (1 - np.cos(psi)),
                                                       psi, 0 * t, U * np.cos(psi), U * np.sin(psi))))
    sa, sc = turn_error(run)
    dn = U * r * (t * np.cos(psi) / r - np.sin(psi) / r ** 2)
    de = U * r * (t * np.sin(psi) / r + (np.cos(psi) - 1) / r ** 2)
    along, cross = dn * np.cos(psi) + de * np.sin(psi), -dn * np.sin(psi) + de * np.cos(psi)
    assert np.allclose(sa[0], along, atol=0.01 * np.max(np.abs(cross)))
    assert np.allclose(sc[0], cross, rtol=0.01, atol=0.05)
    assert np.max(np.abs(turn_error(EnsembleRun(t, *(x[None, None, :] for x in (
        U * t, 0 * t, 0 * t, 0 * t, U + 0 * t, 0 * t))))[1])) == 0.0   # straight: no term


def test_unknown_current_widens_by_the_gps_minus_log_speed():
    """While there is no current estimate the path ignores the current: the corridor adds the
    GPS-minus-log speed (here exactly the current, 0.8 m/s) x t per axis, not a fixed prior."""
    import dataclasses

    from companion.core.state import ShipState
    from companion.filter.current import NO_CURRENT
    from companion.predict.corridor import Corridor, gps_minus_log_mps, half_width
    from companion.predict.predictor import PredictConfig
    psi, u, v, cn, ce = math.radians(30.0), 7.0, 0.2, 0.8 * math.cos(1.0), 0.8 * math.sin(1.0)
    vn = u * math.cos(psi) - v * math.sin(psi) + cn
    ve = u * math.sin(psi) + v * math.cos(psi) + ce
    s = ShipState(t_s=0.0, u_mps=u, v_mps=v, psi_rad=psi, vn_mps=vn, ve_mps=ve,
                  valid=frozenset({"u_mps", "v_mps", "psi_rad", "vn_mps", "ve_mps"}))
    assert gps_minus_log_mps(s) == pytest.approx(0.8, abs=1e-9)
    cfg = CorridorConfig()
    cor = Corridor(cfg, PredictConfig())
    assert cor.current_std(s, NO_CURRENT) == pytest.approx(0.8)
    assert cor.current_std(dataclasses.replace(s, valid=frozenset()), NO_CURRENT) == cfg.current_unknown_std_mps
    assert cor.current_std(s, dataclasses.replace(NO_CURRENT, valid=True)) == cfg.current_std_mps
    assert half_width(2.0, 1.5, 3.0, 4.0) == pytest.approx(2.0 * math.hypot(4.5, 4.0))


def test_calibrator_counts_hindcasts_not_their_nodes():
    """Five nodes of one hindcast in one bucket are one point (the bucket's last)."""
    cal = Calibrator(CorridorConfig(), 120.0)
    cal.add(np.array([1.0, 3.0, 5.0, 7.0, 9.0, 15.0]), np.array([1.0, 4.0, 2.0, 0.5, 3.0, 7.0]), 0.0, 1.0, 1.0)
    assert [p[0] for p in cal.pts[0]] == [9.0] and [p[0] for p in cal.pts[1]] == [49.0] and cal.n_scored == 2


def test_calibration_scales_the_model_spread_not_the_current_and_counts_divergence_as_a_miss():
    """Errors of a model spread of 1 m and a current spread of 2 m per axis (2-D Gaussian of
    variance 1 f^2 + 4 per axis, f = 3): the factor solved for the model spread alone is 3
    (a factor of the combined spread would be sqrt(13 / 5) = 1.6, widening the corridor where
    the current dominates and narrowing it where the model does). A hindcast whose nominal
    member diverged (nan error) is a miss: a few of them raise the factor to the maximum."""
    cfg = CorridorConfig()
    cal = Calibrator(cfg, 120.0)
    rng = np.random.default_rng(3)
    for _ in range(cfg.calib_window):
        a, c = rng.standard_normal(2) * math.sqrt(9.0 + 4.0)
        cal.add(np.array([115.0]), a, c, 1.0, 1.0, 2.0)
    assert cal.factors()[-1] == pytest.approx(3.0, rel=0.2)
    for _ in range(cfg.calib_window // 10):
        cal.add(np.array([115.0]), math.nan, math.nan, 1.0, 1.0, 2.0)
    assert cal.factors()[-1] == cfg.inflation_max
    assert cal.factors(0.5)[-1] == pytest.approx(3.0, rel=0.35)   # misses beyond the median


def test_a_new_orders_response_is_uncertain_and_the_held_orders_are_not():
    """Trials run beside the held-order path (companion.predict.corridor.order_error): their
    extra spread is nil for the held orders and grows with the departure of a hard-over path
    from it; the held-order path is not returned."""
    from companion.predict.corridor import OrderSchedule
    idf = identified()
    inst = idf.instants[0]
    cor = idf.stage.corridor
    hard = OrderSchedule(((0.0, math.radians(20.0), math.nan),))
    sp, run = cor.run(inst.state, inst.model, idf.ident, inst.current, [OrderSchedule.held(), hard],
                      idf.predictor.rudder_rate.rate_radps)
    assert sp.along_std_m.shape[0] == 2 and run.north_m.shape[0] == 2 and sp.extra_cross_m.shape[0] == 2
    assert np.max(sp.extra_along_m[0]) < 1e-6 and np.max(sp.extra_cross_m[0]) < 1e-6
    gap = math.hypot(run.north_m[1, 0, -1] - run.north_m[0, 0, -1], run.east_m[1, 0, -1] - run.east_m[0, 0, -1])
    assert math.hypot(sp.extra_along_m[1, -1], sp.extra_cross_m[1, -1]) == pytest.approx(
        cor.cfg.order_rel * gap, rel=1e-6)


def test_calibration_takes_the_held_order_hindcast_points_once_there_are_enough():
    """Points whose orders were held (errors of 1x the raw spread) and points after new orders
    (5x: the model's response to them, which a held-order corridor does not claim): the
    factor is the held ones' (the 95 % ellipse of a 2-D Gaussian at f = 1); with fewer than
    calib_min held points every point counts (nothing was held long enough to say)."""
    cfg = CorridorConfig()
    rng = np.random.default_rng(5)

    def fill(cal, n_held, n_new):
        for held, n, s in ((True, n_held, 1.0), (False, n_new, 5.0)):
            for _ in range(n):
                a, c = rng.standard_normal(2) * s
                cal.add(np.array([115.0]), a, c, 1.0, 1.0, 0.0, held)
    cal = Calibrator(cfg, 120.0)
    fill(cal, cfg.calib_window // 2, cfg.calib_window // 2)
    assert cal.factors()[-1] == pytest.approx(1.0, rel=0.25)
    cal = Calibrator(cfg, 120.0)
    fill(cal, cfg.calib_min - 1, cfg.calib_window - cfg.calib_min)
    assert cal.factors()[-1] > 3.0


def test_held_departure_takes_the_currents_change_out():
    """A hindcast that sailed the held orders departs from the published held-order path only by
    the current's change between the two (exactly (c_now - c_then) t): departure 0; a turn
    away from the held straight path departs by its distance."""
    import dataclasses

    from companion.filter.current import NO_CURRENT
    from companion.predict.corridor import Corridor, EnsembleRun, HeldPath, _Pub
    from companion.predict.predictor import PredictConfig
    t = np.linspace(0.0, 120.0, 61)
    U, c_then, c_now = 7.0, (0.1, 0.0), (0.3, -0.2)
    held = HeldPath(t, (U + c_then[0]) * t, c_then[1] * t, *c_then)
    pub = _Pub(0.0, None, None, None, held)
    now = dataclasses.replace(NO_CURRENT, vn_mps=c_now[0], ve_mps=c_now[1], valid=True)

    def run(n, e):
        return EnsembleRun(t, n[None, None], e[None, None], 0 * t[None, None], 0 * t[None, None],
                           np.full((1, 1, len(t)), U + c_now[0]), np.full((1, 1, len(t)), c_now[1]))
    assert np.max(Corridor.held_departure(pub, now, t, run((U + c_now[0]) * t, c_now[1] * t))) < 1e-9
    away = Corridor.held_departure(pub, now, t, run((U + c_now[0]) * t, c_now[1] * t + 0.01 * t ** 2))
    assert away[-1] == pytest.approx(0.01 * 120.0 ** 2)
    assert np.all(np.isinf(Corridor.held_departure(_Pub(0.0, None, None, None), now, t, run(t, t))))
    assert Corridor(CorridorConfig(), PredictConfig()).cfg.calib_held_gate == 2.0


def test_held_orders_beyond_the_inputs_the_hindcasts_saw_are_not_calibrated():
    """Hindcasts of a 10 deg zig-zag at one shaft speed calibrate the corridor for those inputs
    only: a held 15 deg rudder (a turning circle after the zig-zags) or a new shaft order is
    beyond them by more than ``calib_input_margin`` and gets the ensemble's own spread (factor
    >= 1); 10 deg at the same thrust does not."""
    from companion.predict.corridor import Corridor, InputTrack
    from companion.predict.predictor import PredictConfig

    cfg = CorridorConfig()
    cor = Corridor(cfg, PredictConfig())
    deg = math.pi / 180.0
    for _ in range(cfg.calib_min):
        cor._seen_inputs.append((10.0 * deg, 0.9e4, 1.0e4))   # max |rudder|, thrust n|n| range

    def held(rudder_deg, nn):
        k = 8
        return InputTrack(np.full((1, k), rudder_deg * deg), np.full((1, k), (rudder_deg * deg) ** 2),
                          np.full((1, k), nn), True)
    assert not cor.unseen_input(held(10.0, 0.95e4))
    assert not cor.unseen_input(held(-11.5, 1.1e4))        # within the margin
    assert cor.unseen_input(held(15.0, 0.95e4))
    assert cor.unseen_input(held(-15.0, 0.95e4))
    assert cor.unseen_input(held(5.0, 1.5e4))               # a new shaft order
    assert cor.unseen_input(held(5.0, 0.5e4))
    cor._seen_inputs.clear()                                # no hindcasts: young, inflated anyway
    assert not cor.unseen_input(held(30.0, 0.95e4))
