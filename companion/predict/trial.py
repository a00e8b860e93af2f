"""Trial manoeuvres: "what if I put the helm over now" with the identified model
(docs/outputs.md "Trial manoeuvre"; Pollard 2003 sec. VI).

A ``TrialRequest`` is a rudder order (effective rudder, deg, + starboard) and/or an engine order
(rpm) from a chosen offset, or a whole schedule, from the present state. Every trial of a
request runs in one ensemble batch (companion.predict.corridor: the nominal member is the trial
path, the others its corridor), so several paths side by side (port / starboard hard over, stop
engine: ``standard_trials``) cost about one corridor.

Requests come from the CLI (``companion trial``) and over MAVLink: a COMMAND_LONG with
``command = MAV_CMD_USER_1`` (31010) addressed to the companion (target_component 191),
param1 rudder deg (NaN = keep), param2 rpm (NaN = keep), param3 start offset s (0 = now),
param4 set (0 = this one trial, 1 = the standard set), param7 request id (0..32767; the answer's
PREDPATH array_id is 32768 + id). Answered with COMMAND_ACK and one PREDPATH per trial; the
companion never forwards it to the autopilot (advisory only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.geo import LocalFrame
from companion.core.units import DEG
from companion.formats.predictions import Prediction
from companion.predict.corridor import OrderSchedule, apply, roll_bias

MAV_CMD_TRIAL = 31010          # MAV_CMD_USER_1
TRIAL_ARRAY_ID_BASE = 32768    # PREDPATH array_id of a trial answer = base + request id


@dataclass(frozen=True)
class TrialRequest:
    """One what-if: ``steps`` ((t_offset_s, rudder_deg, rpm), ...), nan = keep that order."""

    label: str
    steps: tuple[tuple[float, float, float], ...]

    @staticmethod
    def single(rudder_deg: float = math.nan, rpm: float = math.nan, at_s: float = 0.0,
               label: str = "") -> TrialRequest:
        if not (math.isfinite(at_s) and at_s >= 0):
            raise ValueError(f"trial start offset must be >= 0 s, got {at_s}")
        if not (math.isfinite(rudder_deg) or math.isfinite(rpm)):
            raise ValueError("a trial needs a rudder order and/or an rpm order")
        name = label or " ".join(x for x in (
            f"rudder {rudder_deg:+.0f}" if math.isfinite(rudder_deg) else "",
            f"rpm {rpm:.0f}" if math.isfinite(rpm) else "",
            f"at {at_s:.0f}s" if at_s > 0 else "") if x)
        return TrialRequest(name, ((float(at_s), float(rudder_deg), float(rpm)),))


def standard_trials(rudder_limit_deg: float, at_s: float = 0.0) -> list[TrialRequest]:
    """The classic trial-manoeuvre view: hard over to port and starboard, half rudder both
    ways, stop engine, and stop engine with the helm hard over each way."""
    h = rudder_limit_deg
    s = TrialRequest.single
    return [s(-h, at_s=at_s, label="port hard over"), s(h, at_s=at_s, label="stbd hard over"),
            s(-h / 2, at_s=at_s, label="port half"), s(h / 2, at_s=at_s, label="stbd half"),
            s(rpm=0.0, at_s=at_s, label="stop engine"),
            s(-h, 0.0, at_s=at_s, label="stop, port hard over"),
            s(h, 0.0, at_s=at_s, label="stop, stbd hard over"),
            s(0.0, at_s=at_s, label="midships")]


def run_trials(stage, state, model, ident, current, rudder_rate_radps: float,
               requests: list[TrialRequest]) -> list[Prediction]:
    """One Prediction per request (``trial`` = its label), with corridor; [] when there is
    no usable model or the start state lacks heading/position. A boat steered by differential
    thrust (``state.steering``) has no rudder to order: its trials with a rudder order are
    left out (engine orders only; a differential-thrust order is not offered yet)."""
    if state.steering == "diff_thrust":
        requests = [r for r in requests if not any(math.isfinite(s[1]) for s in r.steps)]
    if not requests or model is None or not getattr(model, "usable", False) \
            or not state.ok("psi_rad", "lat_deg", "lon_deg"):
        return []
    n_rud = max(1, len(state.rudders_rad))
    scheds = [OrderSchedule(tuple((t, r * DEG * n_rud if math.isfinite(r) else math.nan, n)
                                  for t, r, n in req.steps)) for req in requests]
    res = stage.run(state, model, ident, current, scheds, rudder_rate_radps)
    if res is None:
        return []
    sp, run = res
    pcfg = stage.pcfg
    pb = roll_bias(model, pcfg)
    frame = LocalFrame(state.lat_deg, state.lon_deg)
    t = run.t_s
    every = pcfg.track_every_s
    idx = [k for k in range(len(t)) if k == 0 or k == len(t) - 1
           or abs(t[k] / every - round(t[k] / every)) < 1e-6] if every > 0 else list(range(len(t)))
    cur = current if (current is not None and current.valid) else None
    out = []
    for j, req in enumerate(requests):
        N, E = run.north_m[j, 0], run.east_m[j, 0]
        psi, phi = run.psi_rad[j, 0], run.phi_rad[j, 0] - pb
        if not (np.all(np.isfinite(N[idx])) and np.all(np.isfinite(E[idx]))):
            continue
        path, ne = [], []
        for k in idx:
            la, lo = frame.to_latlon(float(N[k]), float(E[k]))
            path.append((float(t[k]), la, lo, math.degrees(float(psi[k])) % 360.0, math.degrees(float(phi[k]))))
            ne.append((float(N[k]), float(E[k])))
        ph = np.degrees(phi)
        p = Prediction(
            t=state.t_s, lat=state.lat_deg, lon=state.lon_deg, heading_deg=path[0][3],
            model=str(getattr(model, "name", "model")), valid=True, path=path,
            max_roll_port_deg=max(0.0, -float(np.min(ph))), max_roll_stbd_deg=max(0.0, float(np.max(ph))),
            current_set_deg=cur.set_deg if cur else math.nan,
            current_drift_kn=cur.drift_kn if cur else math.nan,
            end_heading_deg=path[-1][3], horizon_s=path[-1][0], roll_deg=path[0][4],
            model_usable=True, inputs_valid=True, current_mode=current.mode if current is not None else "none",
            trial=req.label, ne_m=ne)
        t_off = np.array([q[0] for q in path])
        apply(p, stage.calibrate(sp, j, t_off, (p.max_roll_port_deg, p.max_roll_stbd_deg), p.roll_deg))
        out.append(p)
    return out


def parse_trial_command(msg, own_compid: int, rudder_limit_deg: float) -> tuple[int, list[TrialRequest]] | None:
    """(request id, trials) of a COMMAND_LONG trial request addressed to ``own_compid``, else
    None. Raises ValueError for a malformed request (answered with MAV_RESULT_DENIED)."""
    if msg.get_type() != "COMMAND_LONG" or msg.command != MAV_CMD_TRIAL \
            or msg.target_component != own_compid:
        return None
    rid = int(msg.param7) if math.isfinite(msg.param7) else 0
    if not 0 <= rid < TRIAL_ARRAY_ID_BASE:
        raise ValueError(f"trial request id (param7) must be 0..{TRIAL_ARRAY_ID_BASE - 1}")
    at = float(msg.param3) if math.isfinite(msg.param3) else 0.0
    if not 0.0 <= at <= 3600.0:
        raise ValueError("trial start offset (param3) must be 0..3600 s")
    if int(msg.param4) == 1:
        return rid, standard_trials(rudder_limit_deg, at)
    rud, rpm = float(msg.param1), float(msg.param2)
    if math.isfinite(rud) and abs(rud) > 90.0 or math.isfinite(rpm) and abs(rpm) > 1e5:
        raise ValueError("trial rudder (param1) must be within +-90 deg and rpm (param2) sensible")
    return rid, [TrialRequest.single(rud, rpm, at)]


@dataclass(frozen=True)
class TrialAnswer:
    """The answer to a MAVLink trial request: COMMAND_ACK ``result`` (MAV_RESULT) to
    ``requester`` (sysid, compid) and one PREDPATH per prediction (array_id 32768 + id)."""

    request_id: int
    requester: tuple[int, int]
    result: int
    requests: tuple[TrialRequest, ...]
    predictions: tuple[Prediction, ...]
    reason: str = ""


def trial_orders(req: TrialRequest) -> tuple[float, float, float]:
    """(rudder deg, rpm, start offset s) of a single-step request (PREDPATH v2 floats 25-27)."""
    if len(req.steps) != 1:
        return (math.nan, math.nan, math.nan)
    t, r, n = req.steps[0]
    return (r, n, t)
