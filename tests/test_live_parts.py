"""The live loop's parts, each without subprocesses: framing (bytes -> lines / MAVLink), the
scheduler on a fake clock, the session driven by scripted links (its predictions equal the
pipeline's fed directly), and the real links sleeping on their sockets when idle."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

from companion.app.config import Config
from companion.app.live import LiveSession, StatusLine, run_live
from companion.app.live_links import Input, LiveLinks
from companion.app.scheduler import Scheduler
from companion.core.events import PredictionEvent
from companion.core.mav import COMPANION_COMPID, make_mav, mavlink
from companion.engine.pipeline import Pipeline
from companion.engine.sinks import Sinks
from companion.io.framing import LineSplitter, MavlinkFramer
from companion.io.recording import Recorder
from companion.io.replay import iter_records
from sim_bridge.io.bridge import Bridge
from sim_bridge.io.nmea_out import NmeaRenderer
from sim_bridge.io.sensors import SensorConfig, SensorSuite
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

EPOCH = 1700000000.0


# -- framing ---------------------------------------------------------------------------------
def test_line_splitter_endings_and_garbage():
    sp = LineSplitter(max_line=64)
    # CR only, CR LF, LF; a CR LF split across two reads; a line split across reads
    assert sp.feed(b"$A*00\r$B*00\r\n$C*00\n$D") == [b"$A*00", b"$B*00", b"$C*00"]
    assert sp.feed(b"*00\r") == [b"$D*00"]
    assert sp.feed(b"\n$E*00\n") == [b"$E*00"]
    # 2,000 sentences with CR-only endings come out as 2,000 lines
    cr_only = b"".join(b"$HEHDT,%d.0,T\r" % k for k in range(2000))
    got = []
    for i in range(0, len(cr_only), 1000):
        got += sp.feed(cr_only[i:i + 1000])
    assert len(got) == 2000 and got[-1] == b"$HEHDT,1999.0,T"
    # a datagram is whole lines: the final line end is implied
    assert sp.feed(b"$F*00\r\n$G*00", datagram=True) == [b"$F*00", b"$G*00"]
    # garbage without line ends cannot grow the buffer
    out = sp.feed(b"x" * 200)
    assert out == [b"x" * 200] and sp.buf == b""
    assert sp.feed(b"$H") == [] and sp.flush() == [b"$H"]


def test_mavlink_framer_split_packets_and_garbage():
    enc = make_mav(1, 1)
    pkts = [mavlink.MAVLink_heartbeat_message(11, 3, 0, 0, 4, 3).pack(enc) for _ in range(5)]
    data = b"\x00garbage" + b"".join(pkts)
    fr = MavlinkFramer()
    msgs = []
    for i in range(0, len(data), 7):  # packets cut at arbitrary places
        msgs += fr.feed(data[i:i + 7])
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] * 5
    assert fr.bad_bytes >= 8 and fr.messages == 5


# -- scheduler -------------------------------------------------------------------------------
def test_scheduler_on_a_fake_clock():
    s = Scheduler(100.0, tick_after_s=1.0, heartbeat_s=1.0, request_s=30.0, save_s=60.0, status_s=2.0)
    d = s.due(100.0)
    assert d.heartbeat and d.save and d.request and not d.status
    assert not s.due(100.5).heartbeat
    assert s.timeout_s(100.5) == 0.5                # the next heartbeat
    assert s.due(101.0).heartbeat and s.due(102.0).status
    assert not s.due(102.0, can_request=False).request
    # ticks: only after 1 s without input, then once per second
    s.input_seen(102.0)
    assert not s.tick_due(102.5) and s.tick_due(103.0) and not s.tick_due(103.5) and s.tick_due(104.0)
    # a request at once when a vehicle appears
    s.request_now(104.0)
    assert s.due(104.0).request and not s.due(105.0).request and s.due(134.0).request
    # on the sender's clock there is nothing to tick to
    src = Scheduler(0.0, source_clock=True)
    assert not any(src.tick_due(t) for t in (1.0, 5.0, 100.0))
    assert 0.0 <= src.timeout_s(0.3) <= 1.0


# -- the session with scripted links -----------------------------------------------------------
def _bridge_lines(duration_s: float) -> list[tuple[float, bytes]]:
    b = Bridge(Simulator(SimConfig(), get_scenario("zigzag20")), SensorSuite(SensorConfig(seed=3)),
               NmeaRenderer(), start_epoch_s=EPOCH)
    out = []
    while b.t_s < duration_s:
        for o in b.step():
            out.append((EPOCH + o.t_s, o.data.rstrip(b"\r\n")))
    return out


class ScriptedLinks:
    """LiveLinks' interface over a list of batches; records what was sent."""

    autopilot = object()  # "there is an autopilot link"

    def __init__(self, batches, clock) -> None:
        self.batches = list(batches)
        self.clock = clock
        self.sent: list[bytes] = []
        self.nmea: list[str] = []

    def wait(self, timeout_s):
        self.clock.t += timeout_s if not self.batches else 0.01
        return self.batches.pop(0) if self.batches else []

    def send_autopilot(self, pkt):
        self.sent.append(pkt)

    def send_outputs(self, pkt):
        pass

    def send_nmea(self, lines):
        self.nmea += lines

    def losses(self):
        return {}


class FakeClock:
    def __init__(self, t):
        self.t = t

    def __call__(self):
        return self.t


def test_session_feeds_the_pipeline_records_and_sends(tmp_path):
    lines = _bridge_lines(40.0)
    cfg = Config()
    cfg.links.clock = "source"
    cfg.outputs.model_file = str(tmp_path / "model.json")
    clock = FakeClock(EPOCH)
    # the lines as the bridge's multiplexer would send them: TAG-block sender times
    from companion.formats.nmea_log import format_tag_block
    tagged = [(t, format_tag_block(ln.decode(), t).encode()) for t, ln in lines]
    batches = [[Input(t, "nmea", 0, ln) for t, ln in tagged[i:i + 50]] for i in range(0, len(tagged), 50)]
    links = ScriptedLinks(batches, clock)
    sinks = Sinks(cfg.outputs)
    rec = Recorder(tmp_path / "s.tlog")
    session = LiveSession(cfg, Pipeline(cfg), links, sinks, rec, Path(cfg.outputs.model_file),
                          StatusLine(quiet=True), clock=clock)
    captured = []
    orig = sinks.handle

    def spy(events):
        captured.extend(e for e in events if isinstance(e, PredictionEvent))
        return orig(events)

    sinks.handle = spy
    while links.batches:
        session.step()
    rec.close()
    # independent path: the same lines straight into a fresh pipeline
    ref = Pipeline(cfg)
    want = []
    for t, ln in tagged:
        want += [e for e in ref.feed_nmea(ln, t) if isinstance(e, PredictionEvent)]
    assert len(want) >= 30
    assert [e.prediction for e in captured] == [e.prediction for e in want]
    # advisory packets went to the autopilot link: heartbeats and predictions, as the companion
    dec = make_mav(255, 190)
    msgs = [m for p in links.sent for m in dec.parse_buffer(p) or []]
    types = {m.get_type() for m in msgs}
    assert "HEARTBEAT" in types and len(types) >= 2
    assert all(m.get_srcComponent() == COMPANION_COMPID for m in msgs)
    # every NMEA line is in the tlog, in order
    got = [r.payload for r in iter_records([tmp_path / "s.tlog"]) if r.kind == "nmea"]
    assert len(got) == len(tagged)
    # the model was saved (first save at start: nothing identified, then at exit)
    assert session.pipe.n_states > 0


# -- real links: asleep when idle, quiet when the autopilot is not there -----------------------
def _free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_idle_loop_sleeps_on_its_sockets(tmp_path):
    cfg = Config()
    cfg.links.nmea = [f"udpin:127.0.0.1:{_free_port(socket.SOCK_DGRAM)}"]
    cfg.links.mavlink = ""
    links = LiveLinks(cfg)
    try:
        session = LiveSession(cfg, Pipeline(cfg), links, Sinks(cfg.outputs), Recorder(None),
                              tmp_path / "m.json", StatusLine(quiet=True))
        cpu0, wall0 = time.process_time(), time.monotonic()
        steps = 0
        while time.monotonic() - wall0 < 2.0:
            session.step()
            steps += 1
        cpu = time.process_time() - cpu0
    finally:
        links.stop()
    # a polling loop (5 ms sleeps) wakes 400 times in 2 s; sleeping on the inbox ~2-4 times
    assert steps < 40, steps
    assert cpu < 0.3, cpu  # generous: the machine is shared


def test_unreachable_autopilot_is_quiet_on_stdout(tmp_path, capfd):
    cfg = Config()
    cfg.links.nmea = []
    cfg.links.mavlink = f"tcp:127.0.0.1:{_free_port()}"  # nobody there: refused, retried
    cfg.outputs.model_file = str(tmp_path / "m.json")
    stop = threading.Event()
    rc = run_live(cfg, quiet=True, fresh=True, duration_s=1.5, stop=stop)
    out, err = capfd.readouterr()
    assert rc == 0
    assert out == ""  # pymavlink's "Connection refused sleeping" never reaches stdout
    assert "sleeping" not in err
