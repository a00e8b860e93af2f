"""Ingest bench: NMEA sentences/s parsed and pre-filtered on one core (goal >= 50,000/s),
and memory over a one-hour replay (should stay flat). Prints figures; asserts nothing.

Stream: the bridge's simulated sensors on the 20/20 zig-zag rendered as NMEA (what a ship's
bridge multiplexer delivers), pre-rendered so only parse + pre-filter is timed.
Run: .venv/bin/python bench/bench_ingest.py [--hours 1]
"""

from __future__ import annotations

import argparse
import gc
import logging
import time
import tracemalloc

from benchutil import rss_mb  # noqa: E402
from companion.filter.prefilter import PreFilter
from companion.inputs.nmea import NmeaParser
from sim_bridge.io.nmea_out import NmeaRenderer
from sim_bridge.io.sensors import SensorSuite
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def lines_for(duration_s: float):
    truth = Simulator(SimConfig(rudder_limit_deg=20.0), get_scenario("zigzag20")).run(duration_s)
    suite, ren = SensorSuite(), NmeaRenderer()
    out = []
    for s in truth:
        for r in suite.sample(s):
            for line in ren.render(r, 1.7e9 + r.t_s):
                out.append((r.t_s, line))
    return out


def parse_prefilter_rate(lines, clock=time.perf_counter) -> tuple[float, int, float]:
    """Parse + add + poll every 0.1 s, as the live loop does: (sentences/s, states out, wall s)."""
    par, pf = NmeaParser(), PreFilter()
    t0 = clock()
    n_states = 0
    next_poll = 0.0
    for t, line in lines:
        for m in par.parse(line, t):
            pf.add(m)
        if t >= next_poll:
            n_states += len(pf.poll(t))
            next_poll = t + 0.1
    dt = clock() - t0
    return len(lines) / dt, n_states, dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0, help="replay length for the memory figure")
    a = ap.parse_args()
    logging.disable(logging.WARNING)
    block_s = 600.0
    lines = lines_for(block_s)
    print(f"stream: {len(lines)} sentences per {block_s:.0f} s ({len(lines) / block_s:.0f}/s of ship time)")
    rate, n_states, dt = parse_prefilter_rate(lines)
    print(f"parse + pre-filter: {rate:,.0f} sentences/s on one core "
          f"({n_states} states, {dt:.2f} s)  goal >= 50,000/s")
    t0 = time.perf_counter()
    p2 = NmeaParser()
    for t, line in lines:
        p2.parse(line, t)
    print(f"parse only: {len(lines) / (time.perf_counter() - t0):,.0f} sentences/s")
    # memory over a long replay: the same 10-min block repeated with shifted times
    n_blocks = max(1, int(round(a.hours * 3600.0 / block_s)))
    gc.collect()
    tracemalloc.start()
    par, pf = NmeaParser(), PreFilter()
    r0, m0 = rss_mb(), None
    for b in range(n_blocks):
        off = b * block_s
        for t, line in lines:
            for m in par.parse(line, t + off):
                pf.add(m)
            pf.poll(t + off)
        cur, peak = tracemalloc.get_traced_memory()
        if m0 is None:
            m0 = cur
        print(f"  after {(b + 1) * block_s / 60:5.0f} min: traced {cur / 1e6:6.2f} MB "
              f"(peak {peak / 1e6:6.2f}), RSS {rss_mb():6.1f} MB")
    cur, _ = tracemalloc.get_traced_memory()
    print(f"memory over {n_blocks * block_s / 3600:.1f} h replay: traced {m0 / 1e6:.2f} -> {cur / 1e6:.2f} MB, "
          f"RSS {r0:.1f} -> {rss_mb():.1f} MB; states {pf.states_out}")


if __name__ == "__main__":
    main()
