"""Live display under a long fast replay: server RSS and the page's JS heap, DOM size, frames
and render times, once a minute (docs/display.md "Memory and responsiveness").

    nice python bench/bench_display.py --minutes 60 --speed 20     # an hour of replay at 20x

Makes a zig-zag NMEA log of minutes x 60 x speed simulated seconds (sim-bridge --fast), replays it
with ``companion replay --web --speed``, opens the page in headless chromium (selenium +
chromedriver), and prints one row a minute: replay position, server RSS, JS heap used (DevTools
Performance.getMetrics), DOM nodes, frames received, render time (median / max over the
minute) and the worst main-thread lag (a 100 ms timer's lateness).
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchutil import rss_mb

EPOCH = 1700000000.0
PROBE_JS = """
if (!window.__bench) {
  window.__bench = {render: [], lag: 0};
  const r0 = window.render;
  window.render = function () { const a = performance.now(); r0(); window.__bench.render.push(performance.now() - a); };
  let last = performance.now();
  setInterval(() => {
    const now = performance.now();
    window.__bench.lag = Math.max(window.__bench.lag, now - last - 100);
    last = now;
  }, 100);
}
"""
TAKE_JS = """const b = window.__bench, out = {render: b.render.slice(), lag: b.lag, frames: S.frames, t: S.t,
  track: S.track.length, params: S.params.length, errors: S.errors.length};
b.render.length = 0; b.lag = 0; return out;"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]



def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--speed", type=float, default=20.0)
    ap.add_argument("--log", help="an NMEA log to replay instead of making one")
    args = ap.parse_args()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    tmp = Path(tempfile.mkdtemp(prefix="bench_display_"))
    log = Path(args.log) if args.log else tmp / "long.nmea"
    sim_s = args.minutes * 60.0 * args.speed + 120.0
    if not args.log:
        t0 = time.time()
        subprocess.run([sys.executable, "-m", "sim_bridge", "run", "--scenario", "zigzag20",
                        "--duration", f"{sim_s:.0f}", "--fast", "--waves", "--current", "290,1.5",
                        "--start-epoch", f"{EPOCH:.0f}",
                        "--nmea-log", str(log)], check=True, stdout=subprocess.DEVNULL)
        print(f"# log: {sim_s:.0f} simulated s, {log.stat().st_size / 1e6:.0f} MB, made in {time.time() - t0:.0f} s",
              flush=True)
    port = free_port()
    rep = subprocess.Popen([sys.executable, "-m", "companion", "replay", str(log), "--web", f"127.0.0.1:{port}",
                            "--speed", f"{args.speed:g}", "--quiet"], stderr=open(tmp / "replay.err", "w"))
    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              "--disable-dev-shm-usage", f"--user-data-dir={tmp / 'chromium'}", "--window-size=1400,900"):
        opts.add_argument(a)
    t_wait = time.time()
    while time.time() - t_wait < 60.0:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            break
        except OSError:
            time.sleep(0.2)
    driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)
    try:
        driver.get(f"http://127.0.0.1:{port}/")
        time.sleep(2.0)
        driver.execute_script(PROBE_JS)
        driver.execute_cdp_cmd("Performance.enable", {})
        print("min  log_s   lag_s  server_RSS_MB  JS_heap_MB  DOM_nodes  frames/min  render_ms_med/max  "
              "main_lag_ms  track/params/errors", flush=True)
        t_start = time.time()
        last_frames = 0
        minute = 0
        while rep.poll() is None and minute < args.minutes:
            time.sleep(max(0.0, t_start + 60.0 * (minute + 1) - time.time()))
            minute += 1
            if rep.poll() is not None:
                break
            m = {x["name"]: x["value"] for x in driver.execute_cdp_cmd("Performance.getMetrics", {})["metrics"]}
            b = driver.execute_script(TAKE_JS)
            log_s = (b["t"] - EPOCH) if b["t"] else float("nan")
            behind = (time.time() - t_start + 5.0) * args.speed - log_s
            rend = b["render"] or [float("nan")]
            print(f"{minute:3d} {log_s:7.0f} {behind:7.0f} {rss_mb(rep.pid):14.1f} {m['JSHeapUsedSize'] / 1e6:11.1f} "
                  f"{m['Nodes']:10.0f} {b['frames'] - last_frames:11d} {statistics.median(rend):8.1f}/{max(rend):6.1f}"
                  f" {b['lag']:14.0f}  {b['track']}/{b['params']}/{b['errors']}", flush=True)
            last_frames = b["frames"]
    finally:
        driver.quit()
        if rep.poll() is None:
            rep.terminate()
            rep.wait(10)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())
