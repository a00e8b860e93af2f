"""Soak: 24 simulated hours through the companion's replay path (Pipeline + Sinks, files
written) with a fault every 10 simulated minutes; prints memory and counts, asserts nothing.

Input: one simulated hour of the bridge's NMEA (Fossen's containership, zig-zag), TAG-stamped,
repeated with its sender times running on (each repeat starts the ship where it started: a
position / heading jump the filters must re-initialise on), read on the sender's clock
(``links.clock = "source"``) with receive times 50 ms after the sender's. Faults, in turn:
garbage lines, TAG c:nan / c:inf / c:1e14 / c:-1, a sender restart (clock 10 min back for the
rest of the run), 30 s of silence, truncated sentences without
checksum, RMC magnetic variation 1e308, values nan / inf / 1e308 in every sentence type, a
burst of 5,000 duplicated lines, the predictions file on a full disk for a minute (/dev/full).

Prints, every simulated hour: resident memory (VmRSS), states, predictions, faults so far,
exceptions (crashes) so far; at the end the RSS growth after the first hour, predictions per
simulated hour, the clock guard's counts and the wall time.

    nice .venv/bin/python bench/soak.py [--hours 24] [--fault-every-s 600]
"""

from __future__ import annotations

import argparse
import gc
import logging
import math
import os
import random
import sys
import tempfile
import time
import traceback
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from benchutil import rss_mb  # noqa: E402
from companion.app.config import Config  # noqa: E402
from companion.core.recordfile import RecordFile  # noqa: E402
from companion.engine.pipeline import Pipeline  # noqa: E402
from companion.engine.sinks import Sinks  # noqa: E402
from companion.formats.nmea_log import format_tag_block, nmea_checksum  # noqa: E402
from sim_bridge.io.bridge import nmea_sentences
from sim_bridge.sim.manoeuvres import get_scenario  # noqa: E402
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402

EPOCH = 1700000000.0
HOUR_S = 3600.0



def one_hour(scenario: str) -> list[tuple[float, str]]:
    return nmea_sentences(Simulator(SimConfig(), get_scenario(scenario)), HOUR_S, EPOCH)


def cs(body: str) -> str:
    return f"${body}*{nmea_checksum(body)}"


class Soak:
    def __init__(self, out_dir: Path) -> None:
        cfg = Config()
        cfg.links.clock = "source"
        cfg.outputs.predictions = str(out_dir / "soak.jsonl")
        self.pipe = Pipeline(cfg)
        self.sinks = Sinks(cfg.outputs)
        self.pred_file = self.sinks.predictions._f
        self.crashes = 0
        self.faults: dict[str, int] = {}
        self.shift_s = 0.0
        self.silent_until = -math.inf
        self.rng = random.Random(11)

    def feed(self, line: str, t_src: float, tagged: bool = True) -> None:
        text = format_tag_block(line, t_src + self.shift_s) if tagged else line
        try:
            self.sinks.handle(self.pipe.feed_nmea(text, t_src + 0.05, "nmea0"))
        except Exception:  # noqa: BLE001 - a crash is what this bench counts
            self.crashes += 1
            if self.crashes <= 3:
                traceback.print_exc()

    # -- faults --------------------------------------------------------------------------------
    def fault(self, k: int, t: float, recent: list[str]) -> str:
        rng = self.rng
        kinds = ["garbage", "bad_tags", "restart", "silence", "truncated", "variation", "non_finite",
                 "duplicates", "disk_full"]
        kind = kinds[k % len(kinds)]
        self.faults[kind] = self.faults.get(kind, 0) + 1
        if kind == "garbage":
            for _ in range(500):
                self.feed("".join(chr(rng.randrange(32, 127)) for _ in range(rng.randrange(1, 90))), t, tagged=False)
                self.feed("$" + "".join(rng.choice("ABCDEFGHIJKLMNOPQRSTUVWXYZ,.0123456789*") for _ in range(40)), t)
        elif kind == "bad_tags":
            for tag in ("c:nan", "c:inf", "c:-inf", "c:100000000000000", "c:-1", "c:1e300"):
                for s in recent[:5]:
                    self.feed(f"\\{tag}*00\\{s}", t, tagged=False)
        elif kind == "restart":
            self.shift_s -= 600.0
        elif kind == "silence":
            self.silent_until = t + 30.0
        elif kind == "truncated":
            for s in recent[:50]:
                self.feed(s.split("*")[0][: max(7, len(s) // 2)], t)
        elif kind == "variation":
            self.feed(cs("GPRMC,120000,A,5400.0000,N,00800.0000,E,14.0,0.0,151226,1e308,E,A"), t)
            self.feed(cs("HCHDM,10.0,M"), t)
        elif kind == "non_finite":
            for s in recent[:30]:
                body = s[1:].split("*")[0].split(",")
                for v in ("nan", "inf", "1e308", "-1e308"):
                    self.feed(cs(",".join([body[0]] + [v if f and f[0].isdigit() else f for f in body[1:]])), t)
        elif kind == "duplicates":
            for i in range(5000):
                self.feed(recent[i % len(recent)], t)
        elif kind == "disk_full":
            # the predictions file on a full disk for one minute, then back
            self.sinks.predictions._f = RecordFile("/dev/full")
            self.disk_back_at = t + 60.0
        return kind

    def disk_back(self, t: float) -> None:
        if getattr(self, "disk_back_at", math.inf) <= t:
            self.sinks.predictions._f.close()
            self.sinks.predictions._f = self.pred_file
            self.disk_back_at = math.inf


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--fault-every-s", type=float, default=600.0)
    ap.add_argument("--scenario", default="zigzag20")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)   # the faults are logged by design: not here
    t_wall = time.perf_counter()
    hour = one_hour(args.scenario)
    print(f"one simulated hour: {len(hour)} NMEA lines generated in {time.perf_counter() - t_wall:.0f} s",
          flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        soak = Soak(Path(tmp))
        gc.collect()
        rss0 = rss_mb()
        rss_hour1 = None
        next_fault = args.fault_every_s
        n_fault = 0
        recent: list[str] = []
        t_wall = time.perf_counter()
        print(f"{'hour':>4} {'rss MB':>7} {'states':>8} {'preds':>7} {'faults':>6} {'crashes':>7} {'wall s':>7}")
        print(f"{0:4d} {rss0:7.1f} {0:8d} {0:7d} {0:6d} {0:7d} {0.0:7.0f}", flush=True)
        n_hours = int(math.ceil(args.hours))
        preds_per_hour = []
        for h in range(n_hours):
            base = h * HOUR_S
            p0 = soak.pipe.n_predictions
            for t_rel, s in hour:
                t = EPOCH + base + t_rel
                if t - EPOCH >= args.hours * HOUR_S:
                    break
                if t - EPOCH >= next_fault:
                    soak.fault(n_fault, t, recent)
                    n_fault += 1
                    next_fault += args.fault_every_s
                soak.disk_back(t)
                if t < soak.silent_until:
                    continue   # on the sender's clock the live loop does not tick: nothing at all
                recent.append(s)
                if len(recent) > 200:
                    del recent[:100]
                soak.feed(s, t)
            preds_per_hour.append(soak.pipe.n_predictions - p0)
            gc.collect()
            rss = rss_mb()
            if h == 0:
                rss_hour1 = rss
            print(f"{h + 1:4d} {rss:7.1f} {soak.pipe.n_states:8d} {soak.pipe.n_predictions:7d} {n_fault:6d} "
                  f"{soak.crashes:7d} {time.perf_counter() - t_wall:7.0f}", flush=True)
        soak.sinks.close()
        rss_end = rss_mb()
        st = soak.pipe.status()
        print(f"\nRSS: start {rss0:.1f} MB, after hour 1 {rss_hour1:.1f} MB, end {rss_end:.1f} MB: "
              f"growth after the first hour {rss_end - rss_hour1:+.1f} MB")
        print(f"crashes (exceptions out of the pipeline or sinks): {soak.crashes}")
        print(f"faults injected: {n_fault} ({', '.join(f'{k} {v}' for k, v in sorted(soak.faults.items()))})")
        print(f"predictions per simulated hour: min {min(preds_per_hour)}, max {max(preds_per_hour)} "
              f"(3600 at 1 Hz)")
        print(f"clock guard: {st['clock']['counts']}; unsound predictions {st['unsound_predictions']}")
        print(f"predictions file: {soak.sinks.guards['predictions'].status()}")
        print(f"wall {time.perf_counter() - t_wall:.0f} s for {args.hours:g} simulated hours")
    return 0


if __name__ == "__main__":
    sys.exit(main())
