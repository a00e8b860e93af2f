"""The sway source (Doppler log or observer, companion.engine.pipeline) with hysteresis: a
log's dropouts do not flap it (docs/design.md sec. 3b: detected, in the ship's time L/U0)."""

from __future__ import annotations

from companion.app.config import Config
from companion.core.events import StateEvent, StatusEvent
from companion.engine.pipeline import Pipeline
from sim_bridge.io.nmea_out import NmeaRenderer
from sim_bridge.io.sensors import SensorSuite
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def _run(drop):
    """The containership's NMEA sensors through the pipeline; VBW left out where drop(t)."""
    sim = Simulator(SimConfig(step_s=0.1), get_scenario("zigzag10"))
    suite, ren = SensorSuite(), NmeaRenderer()
    pipe = Pipeline(Config())
    said, sources = [], []
    for tr in sim.run(150.0):
        for r in suite.sample(tr):
            for line in ren.render(r, 1.7e9 + r.t_s):
                if line[3:6] == "VBW" and drop(r.t_s):
                    continue
                for e in pipe.feed_nmea(line, r.t_s):
                    if isinstance(e, StatusEvent) and "sway" in e.text:
                        said.append((e.t_s, e.text))
                    if isinstance(e, StateEvent):
                        sources.append((e.t_s, pipe.sway_source, pipe.current.estimate.mode))
    return said, sources


def test_log_dropouts_do_not_flap_the_sway_source():
    """VBW missing for 6 s every 20 s (beyond its 3.5 s staleness): the log stays the source,
    said once, and the current stays the Doppler one."""
    said, sources = _run(lambda t: t > 20.0 and t % 20.0 < 6.0)
    assert [text for _, text in said] == ["PRED: sway from the Doppler log"]
    assert all(src == "log" and mode == "doppler" for t, src, mode in sources if t > 5.0)


def test_log_back_is_taken_after_one_ship_time():
    """The log gone for 40 s (observer after staleness + 0.4 L/U0), back at 80 s: taken back
    after 1 L/U0 (25 s) of valid data, each change said once."""
    said, _ = _run(lambda t: 40.0 <= t < 80.0)
    texts = [text for _, text in said]
    assert texts == ["PRED: sway from the Doppler log", "PRED: no transverse log, sway from the observer",
                     "PRED: sway from the Doppler log"]
    assert 39.0 + 3.5 + 10.0 - 0.5 < said[1][0] < 40.0 + 3.5 + 10.0 + 1.0
    assert 80.0 + 25.0 - 1.0 < said[2][0] < 80.0 + 25.0 + 2.0


def _ident_after(drop_vbw: bool, seconds: float = 30.0):
    sim = Simulator(SimConfig(step_s=0.1), get_scenario("zigzag10"))
    suite, ren = SensorSuite(), NmeaRenderer()
    pipe = Pipeline(Config())            # ship.doppler_log unset: detected
    for tr in sim.run(seconds):
        for r in suite.sample(tr):
            for line in ren.render(r, 1.7e9 + r.t_s):
                if not (drop_vbw and line[3:6] == "VBW"):
                    pipe.feed_nmea(line, r.t_s)
    assert pipe._rate_known
    return pipe.ident


def test_the_identification_settings_follow_the_detected_sway_source():
    """With ship.doppler_log unset the identifier runs the logged sway's settings
    (IdentConfig.for_sway) when a transverse log came in the pre-filter's first seconds: no
    ELS noise terms, no lateral cond reset and the rudder's slipstream terms in every lateral
    row's regressor; on the observer's sway no noise terms and no reset either, but not the
    slipstream terms; both unlike the thesis' settings the bare IdentConfig keeps."""
    cfg = Config().identify
    assert (cfg.nc, cfg.reset_cond) == (5, 0.5e6)   # thesis tables 5.1-5.3
    logged, observer = _ident_after(drop_vbw=False), _ident_after(drop_vbw=True)
    assert (logged.cfg.nc, logged.cfg.reset_cond) == (cfg.nc_logged_sway, cfg.reset_cond_logged_sway) == (0, 0.0)
    assert all(e.cfg.reset_cond == 0.0 and e.cfg.nc == 0 for e in logged.est)
    assert {"delta_U2", "v_U", "r_U"} <= set(logged.terms) \
        and "delta_U2" in logged.structure.lateral_columns(0)
    assert (observer.cfg.nc, observer.cfg.reset_cond) == (cfg.nc_observer_sway, cfg.reset_cond_observer_sway) \
        == (0, 0.0)
    assert all(e.cfg.reset_cond == 0.0 and e.cfg.nc == 0 for e in observer.est)
    assert not {"delta_U2", "v_U", "r_U"} & set(observer.terms)
