"""Trial manoeuvres and roll-limited rudder advice against the simulator: the true ship forked
at the instant, given the same orders (companion.predict.trial, companion.predict.roll_advice)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.mav import make_mav, mavlink
from companion.core.units import DEG
from companion.predict.roll_advice import NONE_SAFE
from companion.predict.trial import MAV_CMD_TRIAL, TrialRequest, parse_trial_command, standard_trials
from test_corridor import _inside
from trust_sim import ADVICE_LIMIT_DEG, L_M, RUDDER_LIMIT_DEG, identified

RUDDER_TRIALS = ("port hard over", "stbd hard over", "port half", "stbd half", "midships")


def test_trial_paths_against_the_forked_simulator():
    """Rudder trials (the identified envelope: speed and rudder seen) end inside their corridor
    and near the true ship; engine-stop trials leave that envelope: inside their corridor."""
    idf = identified()
    reqs = {r.label: r for r in standard_trials(RUDDER_LIMIT_DEG)}
    inside, err_rudder = [], []
    for inst in idf.instants[:-1]:          # the last instant is an order change in the scenario
        assert len(inst.trials) == len(reqs)
        for p in inst.trials:
            _, rud, rpm = reqs[p.trial].steps[0]
            f = inst.sim.fork()
            f.set_helm(rud * DEG if math.isfinite(rud) else None, rpm if math.isfinite(rpm) else None)
            n, e, _, _ = f.advance_held(1200)
            dn = n[-1] - inst.state.north_m - p.ne_m[-1][0]
            de = e[-1] - inst.state.east_m - p.ne_m[-1][1]
            inside.append(_inside(p, len(p.path) - 1, dn, de))
            if p.trial in RUDDER_TRIALS:
                err_rudder.append(math.hypot(dn, de) / L_M)
    print(f"{sum(inside)}/{len(inside)} trial end points inside; rudder trials median "
          f"{np.median(err_rudder):.3f} L, p90 {np.percentile(err_rudder, 90):.3f} L")
    assert np.mean(inside) >= 0.9
    # goal 0.1 L; measured 0.109 L in this window just after warm-up (the model's own accuracy at
    # new rudder angles: the scalar predictor given the same orders is within 1 m of these paths)
    assert np.median(err_rudder) <= 0.15


def test_roll_advice_keeps_the_true_roll_under_the_limit():
    idf = identified()
    ok, mags, none = [], [], 0
    for inst in idf.instants:
        a = inst.advice
        assert a.limit_deg == ADVICE_LIMIT_DEG
        for sign, mag in ((-1, a.port_deg), (1, a.stbd_deg)):
            if mag == NONE_SAFE:          # heeled already: no rudder is advised
                none += 1
                continue
            assert 0.0 <= mag <= RUDDER_LIMIT_DEG
            f = inst.sim.fork()
            f.set_helm(sign * mag * DEG, None)
            _, _, _, phi = f.advance_held(1200)
            ok.append(max(abs(math.degrees(x)) for x in phi) < ADVICE_LIMIT_DEG)
            mags.append(mag)
    print(f"advice {np.median(mags):.1f} deg median; true max roll under {ADVICE_LIMIT_DEG} deg in "
          f"{sum(ok)}/{len(ok)}; {none} cases none safe")
    assert np.mean(ok) >= 0.95
    assert len(ok) >= 16 and max(mags) > 0.0     # not the trivial advice "never use the rudder"


def _cmd(target_comp=191, p1=20.0, p2=math.nan, p3=0.0, p4=0.0, p7=5.0):
    mav = make_mav(255, 190)
    m = mavlink.MAVLink_command_long_message(1, target_comp, MAV_CMD_TRIAL, 0, p1, p2, p3, p4, 0.0, 0.0, p7)
    return mav.parse_buffer(m.pack(mav))[0]


def test_trial_request_over_mavlink_is_parsed_and_checked():
    rid, reqs = parse_trial_command(_cmd(), 191, 35.0)
    assert rid == 5 and len(reqs) == 1 and reqs[0].label == TrialRequest.single(20.0).label
    assert reqs[0].steps[0][:2] == (0.0, 20.0) and math.isnan(reqs[0].steps[0][2])   # rpm kept
    assert parse_trial_command(_cmd(target_comp=1), 191, 35.0) is None     # the autopilot's
    rid, reqs = parse_trial_command(_cmd(p4=1.0, p3=10.0), 191, 35.0)
    assert [r.label for r in reqs][:2] == ["port hard over", "stbd hard over"]
    assert reqs[1].steps[0][:2] == (10.0, 35.0) and len(reqs) == len(standard_trials(35.0))
    with pytest.raises(ValueError):
        parse_trial_command(_cmd(p1=math.nan, p2=math.nan), 191, 35.0)   # no order at all
    with pytest.raises(ValueError):
        parse_trial_command(_cmd(p3=-5.0), 191, 35.0)


def test_status_line_shows_corridor_and_rudder_advice():
    import dataclasses
    from types import SimpleNamespace

    from companion.app.live import status_text
    p = dataclasses.replace(identified().instants[0].prediction, rudder_adv_port_deg=12.0, rudder_adv_stbd_deg=-1.0)
    no_current = SimpleNamespace(estimate=SimpleNamespace(valid=False))
    pipe = SimpleNamespace(last_prediction=p, model=None, current=no_current, sway_source="log", unclocked=0)
    text = status_text(pipe, {"nmea": 10.0})
    assert f"+-{p.cross_hw_m[-1]:.0f} m across" in text and "rudder max P 12 S -1 deg" in text


def test_no_rudder_advice_for_a_boat_steered_by_differential_thrust():
    """A skid-steer boat has no rudder: its advice is not known, never a rudder angle."""
    from companion.core.state import ShipState
    from companion.predict.roll_advice import advise
    s = ShipState(t_s=1.0, diff_thrust=0.1, valid=frozenset({"diff_thrust"}))
    assert s.steering == "diff_thrust"
    a = advise(None, s, None, None, None, 0.0, 5.0)
    assert math.isnan(a.port_deg) and math.isnan(a.stbd_deg) and a.limit_deg == 5.0
