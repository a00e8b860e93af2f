"""The live page in a real browser (docs/display.md): Debian's chromium, headless, driven by
selenium through chromedriver, on the page of a running ``companion run --web`` fed by the
simulated containership over UDP NMEA (sender's clock, 8x). Checks the DOM against the
predictions file the same companion writes: the drawn path has the record's number of points,
the roll figures are the record's; a dropped heading sensor (bridge ``--fault-drop``) shows
as lost in the input health and as STATUSTEXT, then comes back. Screenshots at 60 s of
simulated time and at the end go to the test's tmp folder (``DISPLAY_SHOTS=DIR`` keeps copies).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import time
from pathlib import Path

import pytest

from e2e_util import Procs, child_env, free_port, need, wait_for

CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"
SPEEDUP = 8.0
DURATION_S = 320.0
DROP = (150.0, 190.0)      # heading sensor silent (simulated s)
EPOCH = 1700000000.0

pytestmark = [pytest.mark.timeout(180),
              pytest.mark.skipif(not (os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)),
                                 reason="needs Debian's chromium and chromium-driver (.ci/run installs them)")]


def make_driver(user_dir: Path, width: int = 1400, height: int = 1080):
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              "--disable-dev-shm-usage", f"--user-data-dir={user_dir}", f"--window-size={width},{height}"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)


def predictions_by_t(path: Path) -> dict[float, dict]:
    out = {}
    for line in path.read_text().splitlines():
        try:
            d = json.loads(line)
        except ValueError:
            continue   # the line being written
        out[round(d["t"], 2)] = d
    return out


def test_page_shows_the_companions_predictions_live(tmp_path):
    env = child_env(tmp_path)
    procs = Procs(tmp_path, env)
    shots = tmp_path / "shots"
    shots.mkdir()
    driver = None
    nmea_port, web_port = free_port("udp"), free_port("tcp")
    pred = tmp_path / "p.jsonl"
    comp = None
    try:
        comp = procs.start("companion", [
            need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{nmea_port}", "--mavlink", "",
            "--clock", "source", "--web", f"127.0.0.1:{web_port}", "--predictions", pred, "--fresh", "--quiet"])
        wait_for(lambda: f"127.0.0.1:{web_port}" in comp.stderr(), 20.0, what="the display's URL on stderr")
        procs.start("bridge", [
            need("sim-bridge"), "run", "--scenario", "thesis", "--rudder-limit", "20", "--duration", f"{DURATION_S:g}",
            "--speedup", f"{SPEEDUP:g}", "--waves", "--current", "290,1.5", "--start-epoch", f"{EPOCH:.0f}",
            "--nmea-out", f"udpout:127.0.0.1:{nmea_port}", "--nmea-out-tags",
            "--fault-drop", f"heading:{DROP[0]:g}:{DROP[1]:g}"])
        driver = make_driver(tmp_path / "chromium")
        driver.get(f"http://127.0.0.1:{web_port}/")
        js = driver.execute_script

        def sim_t() -> float:
            t = js("return S.t")
            return (t - EPOCH) if t is not None else -1.0

        wait_for(lambda: int(js("return Number(document.getElementById('path').dataset.points)")) > 0, 30.0,
                 what="a predicted path drawn")
        # ---- the drawn prediction is the companion's record (same t), point for point
        # a max roll the corridor cannot bound is withheld (JSON null): the page then shows '-'.
        # Check records until three agree and at least one of them carried a number.
        checked = with_roll = 0
        while (checked < 3 or with_roll < 1) and sim_t() < DROP[0] - 30.0:
            got = js("""const p = document.getElementById('path');
                return [Number(p.dataset.t), Number(p.dataset.points),
                        document.getElementById('roll-port').dataset.value,
                        document.getElementById('roll-stbd').dataset.value,
                        document.getElementById('roll-port').textContent,
                        Number(document.getElementById('ticks').dataset.count)]""")
            t, n_pts, port, stbd, port_text, ticks = got
            # the page may show the line the companion is still writing: wait for it whole
            rec = wait_for(lambda t=t: predictions_by_t(pred).get(round(t, 2)), 5.0,
                           what=f"the prediction at t={t} the page shows, in the file")
            assert n_pts == len(rec["path"]) and n_pts > 10
            if rec["max_roll_port_deg"] is None or rec["max_roll_stbd_deg"] is None:
                assert rec["max_roll_port_deg"] is None and rec["max_roll_stbd_deg"] is None
                assert port == "" and stbd == "" and port_text.startswith("P -")
            else:
                assert float(port) == pytest.approx(rec["max_roll_port_deg"], abs=1e-3)
                assert float(stbd) == pytest.approx(rec["max_roll_stbd_deg"], abs=1e-3)
                assert f"{rec['max_roll_port_deg']:.1f}" in port_text
                with_roll += 1
            assert ticks == int(rec["horizon_s"] // 30)
            checked += 1
            time.sleep(1.2)
        assert checked >= 3 and with_roll >= 1, f"{checked} records checked, {with_roll} with a max roll"
        wait_for(lambda: sim_t() >= 60.0, 30.0, what="60 s of simulated time on the page")
        driver.save_screenshot(str(shots / "display_60s.png"))
        assert int(js("return Number(document.getElementById('track').dataset.points)")) > 10
        # ---- the heading sensor drops out, then comes back
        lost = "return document.querySelector('#health li[data-sensor=\"heading\"]').className"
        msgs = "return document.getElementById('status-log').textContent"
        wait_for(lambda: js(lost) == "lost" and "lost: heading" in js(msgs), 45.0, interval_s=0.2,
                 what="heading shown as lost")
        t_lost = sim_t()
        assert DROP[0] <= t_lost <= DROP[1] + 5.0
        assert all(c == "ok" for c in js("return Array.from(document.querySelectorAll('#health li'))"
                                         ".filter(li => li.dataset.sensor !== 'heading').map(li => li.className)"))
        wait_for(lambda: js(lost) == "ok" and "back" in js(msgs), 40.0, interval_s=0.2, what="heading back")
        # ---- controls: head-up rotates the chart by the heading, zoom scales it
        tf0 = js("return document.getElementById('world').getAttribute('transform')")
        assert tf0.startswith("rotate(0.00)")
        driver.find_element("id", "orient").click()
        hdg = js("return S.own.heading_deg")
        tf1 = js("return document.getElementById('world').getAttribute('transform')")
        assert abs(float(tf1.split("rotate(")[1].split(")")[0]) + hdg) < 5.0
        k8 = float(tf1.split("scale(")[1].split(")")[0])
        js("const z = document.getElementById('zoom'); z.value = '2'; z.dispatchEvent(new Event('change'))")
        tf2 = js("return document.getElementById('world').getAttribute('transform')")
        k2 = float(tf2.split("scale(")[1].split(")")[0])
        assert k2 / k8 == pytest.approx(4.0, rel=1e-3)
        js("const z = document.getElementById('zoom'); z.value = '8'; z.dispatchEvent(new Event('change'))")
        driver.find_element("id", "orient").click()
        # ---- chart tiles when a tile URL is set: the tile holding own ship is drawn under it
        assert int(js("return document.querySelectorAll('#grid line').length")) > 4   # metric grid
        tiles = js(f"""S.tiles = 'http://127.0.0.1:{web_port}/tiles/{{z}}/{{x}}/{{y}}.png'; render();
            const c = xy(S.own.lat, S.own.lon);
            return [S.own.lat, S.own.lon, document.querySelectorAll('#grid line').length,
                    Array.from(document.querySelectorAll('#tiles image')).map(i => [i.getAttribute('href'),
                        +i.getAttribute('x') <= c[0] && c[0] <= +i.getAttribute('x') + +i.getAttribute('width') &&
                        +i.getAttribute('y') <= c[1] && c[1] <= +i.getAttribute('y') + +i.getAttribute('height')])]""")
        lat, lon, n_grid, images = tiles
        assert n_grid == 0 and 1 <= len(images) <= 64
        under = [href for href, holds in images if holds]
        assert len(under) == 1
        z, x, y = (int(v) for v in re.fullmatch(r".*/tiles/(\d+)/(\d+)/(\d+)\.png", under[0]).groups())
        assert 14 <= z <= 18
        n = 2 ** z   # the standard slippy-map tile index of own ship's position
        assert x == int((lon + 180.0) / 360.0 * n)
        assert y == int((1.0 - math.asinh(math.tan(math.radians(lat))) / math.pi) / 2.0 * n)
        js("S.tiles = ''; render()")
        plots = js("return ['plot-eig', 'plot-nomoto', 'plot-error'].map(id => "
                   "Number(document.getElementById(id).dataset.points || 0))")
        assert all(n > 0 for n in plots), plots
        wait_for(lambda: sim_t() >= DURATION_S - 15.0, 40.0, what="the end of the run")
        driver.save_screenshot(str(shots / "display_end.png"))
        assert js("return document.getElementById('model-state').textContent").startswith("model:")
        assert comp.alive(), comp.stderr()[-2000:]
    except Exception:
        if comp is not None:
            print("companion stderr:\n", comp.stderr()[-3000:])
        raise
    finally:
        if driver is not None:
            driver.quit()
        procs.stop_all()
    for name in ("display_60s.png", "display_end.png"):
        assert (shots / name).stat().st_size > 10000
    keep = os.environ.get("DISPLAY_SHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        for f in shots.iterdir():
            shutil.copy(f, Path(keep) / f.name)
