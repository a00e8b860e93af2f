"""``companion demo``: the containership bridge and the companion as two processes over
loopback, a few simulated minutes at speed-up, then accuracy against truth and plots.

The bridge streams NMEA (UDP, TAG-block times) and MAVLink as an ArduPilot Rover (TCP server,
like SITL); the companion connects to both on the sender's clock (so the speed-up does not
distort the identified dynamics), writes a tlog, predictions and parameters, and the demo
scores every prediction made at a held-order fork instant against the path the true ship
sails with the orders held, beside the velocity-vector and constant-turn-rate baselines.
"""

from __future__ import annotations

import logging
import socket
import subprocess
import sys
import time
from pathlib import Path

from companion.app.config import Config

log = logging.getLogger("companion")
EPOCH = 1700000000.0


def _free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_demo(out_dir: Path, duration_s: float = 720.0, speedup: float = 25.0,
             scenario: str = "thesis", quiet: bool = False, web: str = "") -> int:
    from companion.app.live import run_live
    from companion.eval import PlotsUnavailable
    from companion.eval.plots import plot_params
    from companion.eval.report import plot_predictions
    from companion.eval.scoring import format_score, score

    out_dir.mkdir(parents=True, exist_ok=True)
    nmea_port, mav_port = _free_port(socket.SOCK_DGRAM), _free_port()
    files = {k: out_dir / v for k, v in dict(truth="truth.csv", held="held_truth.csv", tlog="companion.tlog",
                                             pred="predictions.jsonl", params="params.csv",
                                             bridge_log="bridge.log", model="model.json").items()}
    cmd = [sys.executable, "-m", "sim_bridge", "run", "--scenario", scenario, "--rudder-limit", "20",
           "--duration", f"{duration_s:g}", "--speedup", f"{speedup:g}", "--current", "290,1.5", "--waves",
           "--nmea-out", f"udpout:127.0.0.1:{nmea_port}", "--nmea-out-tags",
           "--mavlink-out", f"tcpin:127.0.0.1:{mav_port}", "--start-epoch", f"{EPOCH:.0f}",
           "--truth-csv", str(files["truth"]), "--held-truth-csv", str(files["held"]),
           "--held-truth-every", "5", "--held-truth-horizon", "125"]
    cfg = Config()
    cfg.links.nmea = [f"udpin:127.0.0.1:{nmea_port}"]
    cfg.links.mavlink = f"tcp:127.0.0.1:{mav_port}"
    cfg.links.clock = "source"
    # On the sender's clock at speed-up, the TCP MAVLink and UDP NMEA streams drift apart by
    # more (in simulated seconds) than live; hold the estimator grid further back.
    cfg.prefilter.hold_back_s = 2.0
    cfg.outputs.tlog = str(files["tlog"])
    cfg.outputs.predictions = str(files["pred"])
    cfg.outputs.params_csv = str(files["params"])
    cfg.outputs.model_file = str(files["model"])
    if web:
        from companion.display.server import free_to_serve
        why = free_to_serve(web)
        if why:
            print(f"demo: no live page ({why}); give --web HOST:PORT or --no-web", file=sys.stderr)
        else:
            cfg.display.web = web
            cfg.display.publish_hz = 2.0   # the demo runs at speed-up: keep the page lively
    print(f"demo: containership '{scenario}' for {duration_s:.0f} simulated s at {speedup:g}x "
          f"(~{duration_s / speedup:.0f} s), outputs in {out_dir}/", file=sys.stderr)
    with open(files["bridge_log"], "w") as blog:
        proc = subprocess.Popen(cmd, stdout=blog, stderr=subprocess.STDOUT)
        try:
            time.sleep(0.3)
            rc = run_live(cfg, quiet=quiet, fresh=True, stop_when=lambda: proc.poll() is not None,
                          duration_s=duration_s / speedup + 60.0)
        finally:
            if proc.poll() is None:
                proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
    if proc.returncode not in (0, None, -15):
        print(f"demo: the bridge failed (exit {proc.returncode}); see {files['bridge_log']}", file=sys.stderr)
        return 1
    if rc != 0:
        return rc
    sc = score(files["pred"], files["held"], files["truth"], epoch_s=EPOCH, warmup_s=min(300.0, duration_s / 2))
    text = format_score(sc)
    (out_dir / "accuracy.txt").write_text(text + "\n")
    try:
        pngs = plot_params(files["params"], out_dir / "plots")
        pngs += plot_predictions(files["pred"], out_dir / "plots", held_csv=files["held"], epoch_s=EPOCH)
    except PlotsUnavailable as e:
        print(f"demo: no plots ({e})", file=sys.stderr)
        pngs = []
    print("\nPrediction accuracy against the held-order truth (end-point error, m):")
    print(text)
    print("\nFiles:")
    for k in ("tlog", "pred", "params", "truth", "held"):
        print(f"  {files[k]}")
    for p in pngs:
        print(f"  {p}")
    return 0
