"""Times from outside are data (companion.engine.clock): the bridge's own NMEA, TAG-stamped,
through the pipeline on the sender's clock, with bad times injected. Truth is the fault-free
run: predictions go on at the publication rate through every fault, the grid never stalls,
and no loop runs away (each case is timed)."""

import math
import time

import pytest

from companion.app.config import Config
from companion.core.events import PredictionEvent, StatusEvent
from companion.engine.pipeline import Pipeline
from companion.formats.nmea_log import format_tag_block
from companion.io.replay import iter_nmea_log
from sim_bridge.io.bridge import nmea_sentences
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

EPOCH = 1700000000.0
T_FEED_S = 40.0


def _lines(duration_s=T_FEED_S):
    """(sim time, bare sentence) of the bridge's NMEA for ``duration_s``."""
    return nmea_sentences(Simulator(SimConfig(), get_scenario("zigzag20")), duration_s, EPOCH)


@pytest.fixture(scope="module")
def lines():
    return _lines()


def _source_cfg():
    cfg = Config()
    cfg.links.clock = "source"
    return cfg


def _run(lines, bad_at_s=None, bad_tags=(), shift_after_s=None, shift_s=0.0):
    """Feed TAG lines (receive time = sender time + 0.05 s); at ``bad_at_s`` inject the
    ``bad_tags`` lines; from ``shift_after_s`` on the sender's clock is off by ``shift_s``."""
    pipe = Pipeline(_source_cfg())
    events = []
    injected = False
    for t, s in lines:
        t_rx = EPOCH + t + 0.05
        if bad_at_s is not None and not injected and t >= bad_at_s:
            injected = True
            for tag in bad_tags:
                events += pipe.feed_nmea(f"\\{tag}\\{s}", t_rx, "nmea0")
        t_src = EPOCH + t + (shift_s if shift_after_s is not None and t >= shift_after_s else 0.0)
        events += pipe.feed_nmea(format_tag_block(s, t_src), t_rx, "nmea0")
    return pipe, events


def _preds(events):
    return [e.prediction for e in events if isinstance(e, PredictionEvent)]


def _pred_times(events):
    return [e.t_s for e in events if isinstance(e, PredictionEvent)]


def test_fault_free_run_predicts_at_1_hz(lines):
    pipe, ev = _run(lines)
    ts = _pred_times(ev)
    assert len(ts) >= T_FEED_S - 8
    assert max(b - a for a, b in zip(ts, ts[1:])) <= 1.01
    assert not [e for e in ev if isinstance(e, StatusEvent) and e.text.startswith("TIME")]


@pytest.mark.parametrize("tag", ["c:inf", "c:nan", "c:-inf", "c:99999999999999", "c:1e300",
                                 "c:3439756800000", "c:0"])
def test_one_bad_sender_time_changes_no_prediction(lines, tag):
    ref_pipe, ref = _run(lines)
    t0 = time.perf_counter()
    pipe, ev = _run(lines, bad_at_s=20.0, bad_tags=[tag])
    assert time.perf_counter() - t0 < 30.0  # bounded (c:nan used to loop for ever)
    # the bad time is dropped and counted, told once; the predictions are the fault-free ones
    assert sum(pipe.clock.counts.values()) >= 1
    assert _pred_times(ev) == _pred_times(ref)
    assert _preds(ev) == _preds(ref)
    assert [e for e in ev if isinstance(e, StatusEvent) and e.text.startswith("TIME")]


@pytest.mark.parametrize("shift_s", [-3600.0, -10.0, 86400.0 * 365 * 50, 3600.0])
def test_a_restarted_sender_clock_is_rebased_and_predictions_continue(lines, shift_s):
    pipe, ev = _run(lines, shift_after_s=20.0, shift_s=shift_s)
    ts = _pred_times(ev)
    n_ref = len(_pred_times(_run(lines)[1]))
    # predictions stop for no longer than the jump's confirmation plus the filters' restart
    assert len(ts) >= n_ref - 8
    after = [t for t in ts if t > ts[0] + 21.0]
    assert len(after) >= T_FEED_S - 21.0 - 10.0
    if shift_s < 0 or shift_s > 1e9:   # re-based: the pipeline time continues without a gap
        gaps = [b - a for a, b in zip(ts, ts[1:])]
        assert max(gaps) < 8.0, gaps
    assert all(math.isfinite(t) for t in ts)
    warn = [e.text for e in ev if isinstance(e, StatusEvent) and e.text.startswith("TIME")]
    assert warn, "the jump is told"
    # the pipeline's time base never went backwards
    assert all(b > a for a, b in zip(ts, ts[1:]))


def test_concatenated_logs_replayed_on_the_receive_clock_keep_predicting(lines):
    """cat a.log b.log: the second half's times start again from the beginning."""
    pipe = Pipeline(Config())
    half = [(t, s) for t, s in lines if t < 20.0]
    ev = []
    for _ in range(2):
        for t, s in half:
            ev += pipe.feed_nmea(s, EPOCH + t, "nmea0", t_is_source=True)
    ts = _pred_times(ev)
    assert len(ts) >= 2 * (20.0 - 8.0) - 6
    assert pipe.clock.counts.get("rebased") == 1


def test_a_bare_log_with_one_rmc_from_2079_keeps_its_predictions(tmp_path, lines):
    good = tmp_path / "good.nmea"
    bad = tmp_path / "bad.nmea"
    bare = [s for _, s in lines]
    good.write_text("\n".join(bare) + "\n")
    i_rmc = [i for i, s in enumerate(bare) if "RMC," in s][len(bare) // 40]
    f = bare[i_rmc].split("*")[0].split(",")
    f[9] = f[9][:4] + "79"                       # the year 2079
    body = ",".join(f)[1:]
    c = 0
    for ch in body.encode():
        c ^= ch
    bad.write_text("\n".join(bare[:i_rmc] + [f"${body}*{c:02X}"] + bare[i_rmc + 1:]) + "\n")

    def preds(path):
        pipe = Pipeline(Config())
        n = 0
        for r in iter_nmea_log(path):
            n += len(_preds(pipe.feed_nmea(r.payload, r.t_s, r.source, t_is_source=True)))
        return n

    n_good, n_bad = preds(good), preds(bad)
    assert n_good >= T_FEED_S - 10
    assert n_bad >= n_good - 3
