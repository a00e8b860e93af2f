"""``--web`` on the command line (docs/display.md): a bad address is one line and exit 2;
``replay --web --speed X`` paces the log at X and serves frames of it while it runs."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import urllib.request

from e2e_util import child_env, free_port, need


def test_bad_web_address_is_one_line(tmp_path):
    r = subprocess.run([need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{free_port('udp')}", "--mavlink", "",
                        "--web", "somewhere:http", "--quiet"], capture_output=True, text=True, timeout=60,
                       env=child_env(tmp_path))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "companion run: bad --web 'somewhere:http': give HOST:PORT, e.g. 127.0.0.1:8080"]


def test_replay_with_web_runs_at_the_chosen_speed_and_serves_frames(tmp_path):
    log = tmp_path / "z.nmea"
    subprocess.run([need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "100", "--fast",
                    "--nmea-log", str(log)], check=True, capture_output=True, timeout=60)
    port = free_port("tcp")
    t0 = time.monotonic()
    p = subprocess.Popen([sys.executable, "-m", "companion", "replay", str(log), "--web", f"127.0.0.1:{port}",
                          "--speed", "25", "--quiet"], stderr=subprocess.PIPE, text=True, env=child_env(tmp_path))
    try:
        def frame():
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/frame.json", timeout=2) as r:
                    return json.loads(r.read())
            except OSError:
                return None
        seen = set()
        while p.poll() is None and time.monotonic() - t0 < 30:
            f = frame()
            if f and f.get("t"):
                seen.add(round(f["t"]))
            time.sleep(0.3)
        assert p.wait(30) == 0, p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
    wall = time.monotonic() - t0
    assert wall >= 100 / 25 * 0.9          # paced, not as fast as possible (~0.5 s)
    assert len(seen) >= 3 and max(seen) - min(seen) >= 40   # frames followed the log while it ran
