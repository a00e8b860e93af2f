"""The pipeline as one object, fed the bridge's own NMEA (in-process, no sockets): lost
inputs are told within 2 s even when nothing more arrives, and the clock ticks that let it
say so are recorded in the tlog so its replay gives the same events."""

from companion.app.config import Config
from companion.core.events import PredictionEvent, StatusEvent
from companion.engine.pipeline import Pipeline
from companion.io.recording import Recorder
from companion.io.replay import iter_records
from sim_bridge.io.bridge import Bridge
from sim_bridge.io.faults import Faults
from sim_bridge.io.nmea_out import NmeaRenderer
from sim_bridge.io.sensors import SensorSuite
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

EPOCH = 1700000000.0


def _run_then_silence(tlog_path, feed_s=20.0, silence_s=4.0):
    cfg = Config()
    pipe = Pipeline(cfg)
    rec = Recorder(tlog_path)
    bridge = Bridge(Simulator(SimConfig(), get_scenario("zigzag20")), SensorSuite(), NmeaRenderer(), None,
                    Faults(), start_epoch_s=EPOCH)
    events = []
    while bridge.t_s < feed_s:
        for o in bridge.step():
            t = EPOCH + o.t_s
            line = o.data.rstrip(b"\r\n")
            rec.nmea(t, line, 0)
            events += pipe.feed_nmea(line, t, "nmea0")
    t_last = EPOCH + bridge.t_s
    t = t_last
    while t < t_last + silence_s:  # what companion.app.live does when nothing arrives: tick
        t += 0.5
        rec.tick(t)
        events += pipe.advance(t)
    rec.close()
    return events, t_last


def test_silence_is_reported_within_2_s_and_replays_identically(tmp_path):
    events, t_last = _run_then_silence(tmp_path / "s.tlog")
    preds = [e for e in events if isinstance(e, PredictionEvent)]
    lost = [e for e in events if isinstance(e, StatusEvent) and "lost" in e.text]
    assert len(preds) >= 15                       # it was predicting while fed
    assert lost and lost[0].warning is True       # a warning ...
    assert "heading" in lost[0].text
    assert 0.0 < lost[0].t_s - t_last <= 2.0      # ... within 2 s of the last input
    assert not [e for e in events if isinstance(e, PredictionEvent) and e.t_s > lost[0].t_s]

    # replay of the tlog, ticks included, gives the same events
    pipe = Pipeline(Config())
    kinds = set()
    again = []
    for r in iter_records([tmp_path / "s.tlog"]):
        kinds.add(r.kind)
        again += pipe.advance(r.t_s) if r.kind == "tick" else pipe.feed_nmea(r.payload, r.t_s, r.source,
                                                                            t_is_source=True)
    assert kinds == {"nmea", "tick"}
    assert [(type(e), e.t_s) for e in again] == [(type(e), e.t_s) for e in events]
    assert [e for e in again if isinstance(e, StatusEvent)] == [e for e in events if isinstance(e, StatusEvent)]
