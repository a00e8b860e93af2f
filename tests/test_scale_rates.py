"""The pipeline's rates follow the ship (docs/design.md sec. 3b): the estimator step, the
publication rate, the prediction horizon and the steering-gear and shaft time constants are
stated in L/U0, so a Froude-scaled model gets the same number of steps and the same memories
per L/U0 as its ship, and the containership keeps its figures exactly (5 Hz, 1 Hz, 120 s)."""

from __future__ import annotations

import math

from companion.app.config import Config, OutputsConfig, ShipConfig
from companion.core.scale import ShipScale
from companion.engine.pipeline import Pipeline
from companion.filter.prefilter import RATE_HZ_DERIVED, PreFilterConfig
from companion.ident.identify import IdentConfig, Identifier
from companion.predict.predictor import PredictConfig
from sim_bridge.io.nmea_out import NmeaConfig, NmeaRenderer
from sim_bridge.io.sensors import SensorReading

S = 1.0 / 50.0
FULL = ShipConfig(name="containership", length_m=175.0, u0_mps=7.0)
MODEL = ShipConfig(name="model", length_m=175.0 * S, u0_mps=7.0 * math.sqrt(S))


def test_containership_keeps_its_rates_exactly():
    assert Identifier(IdentConfig()).cfg.n_ref_rpm == 70.0     # until a shaft speed is seen
    assert PreFilterConfig().resolved().rate_hz == 5.0
    assert OutputsConfig().resolved().predict_rate_hz == 1.0
    p = PredictConfig().resolved()
    got = (p.horizon_s, p.track_every_s, p.rudder_servo_tc_s, p.shaft_tc_s, p.rudder_park_s)
    assert got == (120.0, 2.0, 1.0, 5.0, 2.0)
    assert p.rudder_rate_default_degps == 5.0 and p.rudder_rate_bounds_degps == (1.0, 20.0)


def _per_step(ship: ShipConfig) -> dict:
    pipe = Pipeline(Config(ship=ship))
    T = ship.length_m / ship.u0_mps
    ic = pipe.ident.cfg.resolved()
    pc = pipe.predictor.cfg
    return {"steps_per_T": T / pipe.prefilter.h_s, "ident_h_over_T": ic.h_s / T, "lam": ic.lam,
            "surge_lam": ic.surge_lam, "n_ref_T": pipe.ident.cfg.n_ref_rpm * T,
            "diff_steps": ic.diff_steps, "surge_diff_steps": ic.surge_diff_steps,
            "pubs_per_T": T / pipe._pred_period, "horizon_T": pc.horizon_s / T, "track_T": pc.track_every_s / T,
            "servo_T": pc.rudder_servo_tc_s / T, "shaft_T": pc.shaft_tc_s / T,
            "rudder_rate_T": pc.rudder_rate_default_degps * T, "corridor_horizon_T": pipe.trust.pcfg.horizon_s / T}


def test_froude_model_gets_the_same_steps_and_memories_per_LU():
    full, model = _per_step(FULL), _per_step(MODEL)
    assert full["steps_per_T"] == 125.0 and full["pubs_per_T"] == 25.0 and full["horizon_T"] == 4.8
    for k, v in full.items():
        assert math.isclose(model[k], v, rel_tol=1e-9), (k, model[k], v)


def test_derived_rate_bounded_and_a_set_rate_wins():
    tiny = ShipScale(0.5, 3.0)              # L/U0 = 0.17 s: 750 Hz would be asked for
    assert PreFilterConfig().resolved(tiny).rate_hz == RATE_HZ_DERIVED[1]
    assert PreFilterConfig(rate_hz=10.0).resolved(tiny).rate_hz == 10.0
    assert OutputsConfig(predict_rate_hz=2.0).resolved(tiny).predict_rate_hz == 2.0
    assert PredictConfig(horizon_s=60.0, length_m=3.5, u0_mps=1.0).resolved().horizon_s == 60.0


def test_froude_instruments_keep_their_resolution_in_nmea():
    # a 1:50 model's log at 1.234 kn with a quantum of 0.0014 kn: two decimals would make the
    # field format, not the sensor, its resolution (7x coarser in U0 than the ship's log)
    r = SensorReading(0.0, "log", {"water_long_kn": 1.2345, "water_trans_kn": -0.0123,
                                   "ground_long_kn": 1.2345, "ground_trans_kn": -0.0123}, True)
    coarse = NmeaRenderer().render(r, 1.7e9)[0]
    fine = NmeaRenderer(NmeaConfig.for_scale(S)).render(r, 1.7e9)[0]
    assert coarse.split(",")[1] == "1.23" and fine.split(",")[1] == "1.234"
    assert NmeaConfig.for_scale(1.0) == NmeaConfig()
    assert NmeaConfig.for_scale(S).position_decimals == 7
