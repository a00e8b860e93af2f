"""``companion trial``: what-if manoeuvres (companion.predict.trial) from a state of a recorded
log, with the model identified from the log up to that state (docs/outputs.md)."""

from __future__ import annotations

import json
import math
import sys

from companion.formats.predictions import PredictionWriter
from companion.predict.trial import TrialRequest, standard_trials


def run_trial(cfg, args) -> int:
    from companion.app.replay_run import replay
    from companion.io.replay import ReplayError
    prog = "companion trial"
    if args.rudder is None and args.rpm is None and not args.standard:
        print(f"{prog}: give --rudder DEG and/or --rpm RPM, or --standard", file=sys.stderr)
        return 2
    if not (args.after >= 0 and math.isfinite(args.after)):
        print(f"{prog}: --after must be >= 0 s", file=sys.stderr)
        return 2
    ident_state = None
    if args.model_file:
        with open(args.model_file, encoding="utf-8") as f:
            ident_state = json.load(f)
    for k in ("predictions", "params_csv", "states_csv", "tlog", "nmea_capture"):
        setattr(cfg.outputs, k, "")          # a trial writes only its own paths
    try:
        r = replay(cfg, args.logs, progress=False, ident_state=ident_state, until_offset_s=args.at)
    except ReplayError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    pipe = r["pipeline"]
    s = pipe.last_state
    if r["records"] == 0 or s is None:
        print(f"{prog}: no states in {', '.join(args.logs)} (before --at {args.at})", file=sys.stderr)
        return 2
    model = pipe.ident.snapshot()
    if not model.usable:
        print(f"{prog}: the identified model is not usable at t = {s.t_s:.1f} s ({model.status.split(';')[0]}); "
              "try a later --at or a longer log", file=sys.stderr)
        return 2
    if s.steering == "diff_thrust" and args.rudder is not None:
        print(f"{prog}: this vessel steers by differential thrust, it has no rudder to order; give --rpm "
              "(a differential-thrust trial order is not offered yet)", file=sys.stderr)
        return 2
    reqs = []
    if args.rudder is not None or args.rpm is not None:
        reqs.append(TrialRequest.single(args.rudder if args.rudder is not None else math.nan,
                                        args.rpm if args.rpm is not None else math.nan, args.after))
    if args.standard:
        reqs += standard_trials(math.degrees(pipe.predictor.rudder_limit_rad()), args.after)
    preds = pipe.trust.trials(s, model, pipe.ident, pipe.current.estimate, pipe.predictor, reqs)
    if not preds:
        print(f"{prog}: no trial path at t = {s.t_s:.1f} s (heading or position not valid)", file=sys.stderr)
        return 2
    print(f"trial from t = {s.t_s:.1f} s: heading {math.degrees(s.psi_rad) % 360:.1f} deg, "
          f"speed {s.u_mps:.2f} m/s, " + (f"differential thrust {s.diff_thrust:+.2f}" if s.steering == "diff_thrust"
                                            else f"rudder {math.degrees(s.delta_rad):.1f} deg"))
    print(f"{'trial':24s} {'end N m':>9s} {'end E m':>9s} {'end hdg':>8s} {'roll P':>7s} {'roll S':>7s} "
          f"{'along +-m':>9s} {'cross +-m':>9s}")
    for p in preds:
        n, e = p.ne_m[-1]
        a = p.along_hw_m[-1] if p.along_hw_m else math.nan
        c = p.cross_hw_m[-1] if p.cross_hw_m else math.nan
        print(f"{p.trial:24s} {n:9.1f} {e:9.1f} {p.end_heading_deg:8.1f} {p.max_roll_port_deg:7.2f} "
              f"{p.max_roll_stbd_deg:7.2f} {a:9.1f} {c:9.1f}")
    if preds[0].corridor_p == preds[0].corridor_p:
        print(f"corridor: {100 * preds[0].corridor_p:.0f} % ellipse half-widths at {preds[0].horizon_s:.0f} s")
    if args.out:
        with PredictionWriter(args.out) as w:
            for p in preds:
                w.write(p)
        print(args.out)
    if args.plot:
        from companion.eval.plots import plot_trials
        print(plot_trials(preds, args.plot))
    return 0
