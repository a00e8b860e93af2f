"""Whole-pipeline bench: simulated hours through everything the live
companion runs, at full speed, in one process and without sockets.

    sim_bridge.io.bridge.Bridge (containership + sensors -> NMEA lines, ArduPilot Rover MAVLink 2
    packets, rates raised to 10 Hz by the SET_MESSAGE_INTERVAL requests the companion sends)
      -> bytes decoded as a link would (NMEA line bytes; pymavlink parse of each packet)
      -> companion.engine.pipeline.Pipeline (parse, pre-filter, ELS identification, current, prediction)
      -> companion.engine.sinks.Sinks (predictions file, PREDPATH / NAMED_VALUE_FLOAT encoding)
      [-> companion.io.recording.Recorder tlog with --tlog]

Prints: wall time (total, and the companion's share without the simulator), input records/s,
latency from the input that completes a state to the prediction output (mean, p99, max: the
wall time of the feed + sink calls that produced the prediction), the same for every state,
and resident memory (VmRSS) at the start, every simulated hour and at the end: it rises by a
few MB in the first hour (windows and buffers filling, first-use allocations), then stays
flat. ``--growth`` names any container in the pipeline, bridge or sinks that kept growing.
Asserts nothing. Run: .venv/bin/python bench/bench_pipeline.py [--hours 6] [--tlog] [--growth]
"""

from __future__ import annotations

import argparse
import gc
import logging
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from benchutil import rss_mb  # noqa: E402
from companion.app.config import Config  # noqa: E402
from companion.core.events import PredictionEvent, StateEvent  # noqa: E402
from companion.core.mav import make_mav, mavlink  # noqa: E402
from companion.engine.pipeline import Pipeline  # noqa: E402
from companion.engine.sinks import Sinks  # noqa: E402
from companion.io.recording import Recorder  # noqa: E402
from sim_bridge.io.bridge import Bridge  # noqa: E402
from sim_bridge.io.faults import Faults  # noqa: E402
from sim_bridge.io.nmea_out import NmeaRenderer  # noqa: E402
from sim_bridge.io.rover_mavlink import RoverConfig, RoverEmulator  # noqa: E402
from sim_bridge.io.sensors import SensorSuite  # noqa: E402
from sim_bridge.sim.manoeuvres import get_scenario  # noqa: E402
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402

EPOCH = 1700000000.0
# what companion.app.live requests from an ArduPilot (REQUESTED_MESSAGES), at links.request_rate_hz
REQUESTED = ("ATTITUDE", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "VFR_HUD", "SERVO_OUTPUT_RAW", "RPM",
             "SYSTEM_TIME")



def rss_trimmed_mb() -> float:
    """VmRSS after glibc's malloc_trim(0): what is left once freed heap pages go back to the
    system. RSS growing while this stays flat is allocator fragmentation, not a leak."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        return math.nan
    return rss_mb()


class Samples:
    """Fixed-capacity float store (numpy, allocated once); ``values()`` -> the filled part."""

    def __init__(self, capacity: int) -> None:
        import numpy as np
        self._a = np.full(capacity, np.nan)  # written now: resident before the start figure
        self.n = 0
        self.overflow = 0

    def append(self, x: float) -> None:
        if self.n < len(self._a):
            self._a[self.n] = x
            self.n += 1
        else:
            self.overflow += 1

    def __len__(self) -> int:
        return self.n

    def values(self):
        return self._a[: self.n]


def pct(xs, q: float) -> float:
    if len(xs) == 0:
        return math.nan
    s = sorted(xs)
    return float(s[min(len(s) - 1, int(math.ceil(q * len(s))) - 1)])


def container_sizes(roots: dict, depth: int = 4) -> dict[str, int]:
    """len() of every list / dict / deque / set reachable through attributes from ``roots``."""
    out: dict[str, int] = {}
    seen: set[int] = set()

    def walk(obj, path, d):
        if id(obj) in seen or d < 0:
            return
        seen.add(id(obj))
        if isinstance(obj, (list, dict, set, frozenset)) or type(obj).__name__ == "deque":
            out[path] = len(obj)
            if isinstance(obj, dict):
                for k, v in list(obj.items())[:50]:
                    walk(v, f"{path}[{k!r}]", d - 1)
            return
        attrs = getattr(obj, "__dict__", None)
        if attrs is None and hasattr(obj, "__slots__"):
            attrs = {k: getattr(obj, k, None) for k in obj.__slots__}
        if not attrs or isinstance(obj, (str, bytes, int, float)):
            return
        for k, v in attrs.items():
            walk(v, f"{path}.{k}", d - 1)

    for name, root in roots.items():
        walk(root, name, depth)
    return out


def type_counts() -> dict[str, int]:
    c: dict[str, int] = {}
    for o in gc.get_objects():
        n = type(o).__name__
        c[n] = c.get(n, 0) + 1
    return c


@dataclass
class PipelineRun:
    """Figures of one :func:`run`."""

    hours: float
    scenario: str
    sim_step_s: float
    rate_hz: float
    tlog: bool
    n_nmea: int
    n_mav: int
    n_states: int
    n_pred: int
    pred_bytes: int
    wall_s: float
    pipe_s: float                   # the companion's share (pipeline + sinks + recorder)
    lat_pred: object                # numpy arrays of per-call latencies (s)
    lat_state: object
    rss0_mb: float
    rss1_mb: float
    rss0_trim_mb: float
    rss1_trim_mb: float
    rss_hourly: list = field(default_factory=list)
    growth: list = field(default_factory=list)

    @property
    def pipeline_x_realtime(self) -> float:
        return self.hours * 3600.0 / self.pipe_s


def run(hours: float, scenario: str = "zigzag20", tlog_path: Path | None = None, rate_hz: float = 10.0,
        growth: bool = False, cfg: Config | None = None) -> PipelineRun:
    """``hours`` simulated through bridge -> pipeline -> sinks (and a tlog at ``tlog_path``)."""
    cfg = cfg or Config()
    tmp = tempfile.TemporaryDirectory(prefix="bench_pipeline_")
    out_dir = Path(tmp.name)
    cfg.outputs.predictions = str(out_dir / "predictions.jsonl")
    sim = Simulator(SimConfig(rudder_limit_deg=20.0), get_scenario(scenario))
    rover = RoverEmulator(RoverConfig(start_epoch_s=EPOCH))
    bridge = Bridge(sim, SensorSuite(), NmeaRenderer(), rover, Faults(), start_epoch_s=EPOCH)
    pipe = Pipeline(cfg, None)
    sinks = Sinks(cfg.outputs, sysid=1)
    recorder = Recorder(tlog_path, sysid=1)
    rx = make_mav(255, 190)  # the companion link's decoder
    gcs = make_mav(1, 191)
    # the companion's rate requests, as companion.app.live sends them once the vehicle is seen
    for name in REQUESTED:
        msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
        req = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                                   1e6 / rate_hz, 0, 0, 0, 0, 0).pack(gcs)
        bridge.feed_mavlink(req)

    t_end = hours * 3600.0
    # latencies in arrays allocated up front: growing lists here would be the bench's own
    # memory growth (130,000 floats in 6 h), not the companion's
    n_state_max = int(t_end / Pipeline(cfg).prefilter.h_s * 1.2) + 1000
    lat_state = Samples(n_state_max)
    lat_pred = Samples(int(t_end * max(cfg.outputs.resolved().predict_rate_hz or 0.0, 0.0) * 1.2) + 1000)
    gc.collect()
    rss0 = rss_mb()
    rss0_t = rss_trimmed_mb()
    snap0 = None
    roots = dict(pipe=pipe, bridge=bridge, sinks=sinks, recorder=recorder)
    n_nmea = n_mav = n_pred = n_states = 0
    rss_hourly: list[tuple[float, float, float]] = []
    next_hour = 3600.0
    t_pipe = 0.0
    clock = time.perf_counter
    w0 = clock()
    last_print = w0
    while bridge.t_s < t_end - 1e-9:
        outs = bridge.step()
        for o in outs:
            t = EPOCH + o.t_s
            c0 = clock()
            if o.channel == "nmea":
                line = o.data.rstrip(b"\r\n")
                n_nmea += 1
                recorder.nmea(t, line, 0)
                ev = pipe.feed_nmea(line, t, "nmea0")
            else:
                msgs = rx.parse_buffer(o.data) or []
                ev = []
                for m in msgs:
                    n_mav += 1
                    recorder.mavlink_in(t, m)
                    ev += pipe.feed_mavlink(m, t)
            if ev:
                for pkt in sinks.handle(ev):
                    recorder.mavlink_out(t, pkt)
            c1 = clock()
            t_pipe += c1 - c0
            if ev:
                k_states = sum(isinstance(e, StateEvent) for e in ev)
                k_pred = sum(isinstance(e, PredictionEvent) for e in ev)
                if k_states:
                    n_states += k_states
                    lat_state.append(c1 - c0)
                if k_pred:
                    n_pred += k_pred
                    lat_pred.append(c1 - c0)
        if growth and snap0 is None and bridge.t_s >= t_end / 6.0:
            gc.collect()
            snap0 = (container_sizes(roots), type_counts())
        if bridge.t_s >= next_hour - 1e-9:
            gc.collect()
            rss_hourly.append((bridge.t_s / 3600.0, rss_mb(), rss_trimmed_mb()))
            next_hour += 3600.0
        now = clock()
        if now - last_print > 5.0 and sys.stderr.isatty():
            last_print = now
            print(f"\r{bridge.t_s / 3600.0:6.2f} h simulated, {now - w0:7.0f} s wall", end="",
                  file=sys.stderr, flush=True)
    wall = clock() - w0
    sinks.close()
    recorder.close()
    gc.collect()
    rss1 = rss_mb()
    rss1_t = rss_trimmed_mb()
    grew = []
    if growth and snap0 is not None:
        sizes1, types1 = container_sizes(roots), type_counts()
        grew = [f"{k}: {snap0[0].get(k, 0)} -> {n}" for k, n in sizes1.items() if n > snap0[0].get(k, 0) + 10]
        grew += [f"objects {k}: {snap0[1].get(k, 0)} -> {n}" for k, n in
                 sorted(types1.items(), key=lambda kv: snap0[1].get(kv[0], 0) - kv[1])[:6]
                 if n > snap0[1].get(k, 0) + 100]
    pred_bytes = Path(cfg.outputs.predictions).stat().st_size
    tmp.cleanup()
    if sys.stderr.isatty():
        print(file=sys.stderr)
    return PipelineRun(hours, scenario, sim.h, rate_hz, tlog_path is not None, n_nmea, n_mav, n_states, n_pred,
                       pred_bytes, wall, t_pipe, lat_pred.values(), lat_state.values(), rss0, rss1, rss0_t,
                       rss1_t, rss_hourly, grew)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=6.0, help="simulated hours (default 6)")
    ap.add_argument("--scenario", default="zigzag20", help="sim-bridge scenario (default zigzag20, repeats)")
    ap.add_argument("--tlog", action="store_true", help="also write the companion's tlog (in + out)")
    ap.add_argument("--rate-hz", type=float, default=10.0, help="MAVLink rates requested (default 10)")
    ap.add_argument("--growth", action="store_true",
                    help="name the containers inside the pipeline that grew between the first simulated "
                         "sixth and the end, and the object types that multiplied")
    a = ap.parse_args(argv)
    if not a.hours > 0:
        ap.error("--hours must be > 0")
    logging.disable(logging.WARNING)  # 'late' reports etc.: the figures are the point here
    with tempfile.TemporaryDirectory(prefix="bench_pipeline_tlog_") as td:
        r = run(a.hours, a.scenario, Path(td) / "companion.tlog" if a.tlog else None, a.rate_hz, a.growth)
    n_in = r.n_nmea + r.n_mav
    ms = 1e3
    print(f"bench_pipeline: {r.hours:g} simulated h of '{r.scenario}' (sim step {r.sim_step_s:g} s, MAVLink at "
          f"{r.rate_hz:g} Hz{', tlog on' if r.tlog else ''})")
    print(f"  inputs       {n_in} records ({r.n_nmea} NMEA lines, {r.n_mav} MAVLink messages) -> "
          f"{r.n_states} states, {r.n_pred} predictions ({r.pred_bytes / 1e6:.1f} MB JSONL)")
    print(f"  wall time    {r.wall_s:.1f} s total ({r.hours * 3600.0 / r.wall_s:.0f}x real time); companion "
          f"pipeline {r.pipe_s:.1f} s ({r.pipeline_x_realtime:.0f}x real time), simulator + sensors + "
          f"encoding {r.wall_s - r.pipe_s:.1f} s")
    print(f"  throughput   {n_in / r.wall_s:.0f} records/s overall, {n_in / r.pipe_s:.0f} records/s in the "
          f"companion pipeline")
    lp, ls = r.lat_pred, r.lat_state
    print(f"  latency      input completing a state -> prediction out: mean {float(lp.mean()) * ms:.2f} ms, "
          f"p99 {pct(lp, 0.99) * ms:.2f} ms, max {float(lp.max()) * ms:.2f} ms (n={len(lp)})")
    print(f"               input completing a state -> state out: mean {float(ls.mean()) * ms:.3f} ms, "
          f"p99 {pct(ls, 0.99) * ms:.3f} ms (n={len(ls)})")
    hourly = ", ".join(f"{h:.0f} h {rr:.1f}/{rt:.1f}" for h, rr, rt in r.rss_hourly)
    print(f"  memory RSS   start {r.rss0_mb:.1f} MB, end {r.rss1_mb:.1f} MB (change {r.rss1_mb - r.rss0_mb:+.1f} MB); "
          f"after malloc_trim: start {r.rss0_trim_mb:.1f}, end {r.rss1_trim_mb:.1f} MB "
          f"(change {r.rss1_trim_mb - r.rss0_trim_mb:+.1f} MB)")
    if hourly:
        print(f"               hourly RSS / after trim (MB): {hourly}")
    for g in r.growth:
        print(f"  grew         {g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
