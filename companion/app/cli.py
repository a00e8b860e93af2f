"""``companion`` command line: run (live), replay, trial, demo, plot, report, config.

Every user mistake ends in one line saying what is wrong and what to type instead (exit 2);
tracebacks are for bugs only.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from companion.app.configload import ConfigError
from companion.eval import PlotsUnavailable

PROG = "companion"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump)."""

    def error(self, message: str):  # noqa: D401 - argparse hook
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _load(args):
    """The configuration a command will use: file, CLI overrides, then checked (the same
    check as ``config --check``)."""
    from companion.app.config import check_config, load_config
    cfg = load_config(getattr(args, "config", None))
    out = cfg.outputs
    for name in ("tlog", "predictions", "params_csv", "states_csv", "nmea_capture"):
        v = getattr(args, name, None)
        if v:
            setattr(out, name, v)
    if getattr(args, "clock", None):
        cfg.links.clock = args.clock
    if getattr(args, "web", None):
        cfg.display.web = args.web
    return check_config(cfg)


def _add_output_args(p):
    p.add_argument("--config", metavar="FILE.toml", help="configuration file (companion config --example)")
    p.add_argument("--predictions", metavar="PATH", help="write predictions as JSON Lines")
    p.add_argument("--params-csv", dest="params_csv", metavar="PATH", help="identified parameters, one row per second")
    p.add_argument("--states-csv", dest="states_csv", metavar="PATH",
                   help="pre-filtered state vector at the estimator rate")
    p.add_argument("--clock", choices=("receive", "source"),
                   help="time base: receive time (live ship) or the sender's clock (TAG c:, SYSTEM_TIME)")
    p.add_argument("--quiet", action="store_true", help="no status line (for services)")
    p.add_argument("--web", metavar="HOST:PORT",
                   help="serve the live page (docs/display.md), e.g. 127.0.0.1:8080; "
                        "0.0.0.0:8080 shows it to the whole network")


def cmd_config(args) -> int:
    from companion.app.config import check_config, example_toml, load_config
    if args.example:
        print(example_toml())
        return 0
    if args.check:
        check_config(load_config(args.check))
        print(f"{args.check}: OK")
        return 0
    print("companion config: give --example (print a commented default file) or --check FILE.toml",
          file=sys.stderr)
    return 2


def cmd_replay(args) -> int:
    from companion.app.replay_run import replay
    from companion.io.replay import ReplayError
    cfg = _load(args)
    ident_state = None
    if args.model_file:
        ident_state = json.loads(Path(args.model_file).read_text())
    if args.speed is not None and not args.speed > 0:
        print(f"{PROG} replay: --speed must be positive (e.g. 20 for 20x real time)", file=sys.stderr)
        return 2
    speed = args.speed if args.speed is not None else (1.0 if cfg.display.web else 0.0)
    try:
        r = replay(cfg, args.logs, progress=not args.quiet, ident_state=ident_state, speed=speed)
    except ReplayError as e:
        print(f"{PROG} replay: {e}", file=sys.stderr)
        return 2
    skipped = f" ({r['tlog_bad']} corrupt tlog bytes skipped)" if r["tlog_bad"] else ""
    if r["records"] == 0:
        print(f"{PROG} replay: no records in {', '.join(args.logs)}{skipped}: give a .tlog or an NMEA log "
              "(TAG-block, Signal K or bare NMEA)", file=sys.stderr)
        return 2
    if skipped:
        print(f"{PROG} replay: {skipped.strip(' ()')}", file=sys.stderr)
    if not args.quiet:
        st = r["status"]
        print(f"replayed {r['records']} records ({r['log_s']:.0f} s of log) in {r['wall_s']:.1f} s: "
              f"{r['states']} states, {r['predictions']} predictions; model: {st['model']}")
    return 0


def cmd_plot(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.what == "params":
        from companion.eval.plots import plot_params
        files = plot_params(args.file, out)
    else:
        from companion.eval.report import plot_predictions
        files = plot_predictions(args.file, out, held_csv=args.held, epoch_s=args.epoch)
    for f in files:
        print(f)
    return 0


def cmd_report(args) -> int:
    from companion.eval.scoring import format_score, score
    ship = _load(args).ship
    # warm-up default: 12 L/U0 (300 s for the containership), as the fleet bench scores
    warmup_s = args.warmup if args.warmup is not None else 12.0 * ship.length_m / ship.u0_mps
    sc = score(args.predictions, args.held, args.truth, epoch_s=args.epoch, warmup_s=warmup_s,
               length_m=ship.length_m, u0_mps=ship.u0_mps)
    print(format_score(sc, ship.length_m))
    return 0


def cmd_run(args) -> int:
    from companion.app.live import run_live
    cfg = _load(args)
    if args.nmea:
        cfg.links.nmea = list(args.nmea)
    if args.no_nmea:
        cfg.links.nmea = []
    if args.mavlink is not None:
        cfg.links.mavlink = args.mavlink
    if args.out:
        cfg.links.out = list(args.out)
    if args.nmea_out:
        cfg.outputs.nmea_out = list(args.nmea_out)
    return run_live(cfg, quiet=args.quiet, fresh=args.fresh, duration_s=args.duration)


def cmd_trial(args) -> int:
    from companion.app.trial_run import run_trial
    return run_trial(_load(args), args)


def cmd_demo(args) -> int:
    from companion.app.demo import run_demo
    return run_demo(out_dir=Path(args.out), duration_s=args.duration, speedup=args.speedup,
                    scenario=args.scenario, quiet=args.quiet, web="" if args.no_web else args.web)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Marine autopilot companion: online ship-model identification "
                "and two-minute path / max-roll prediction (advisory only).")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")

    pr = sub.add_parser("run", help="run live on a ship's NMEA feed and/or an autopilot's MAVLink link")
    pr.add_argument("--nmea", action="append", metavar="URL",
                    help="NMEA source, repeatable (default udpin:0.0.0.0:10110)")
    pr.add_argument("--no-nmea", action="store_true", help="no NMEA source")
    pr.add_argument("--mavlink", metavar="URL",
                    help="autopilot link (default tcp:127.0.0.1:5762, SITL SERIAL1; '' for none)")
    pr.add_argument("--out", action="append", metavar="URL", help="extra MAVLink output, e.g. udpout:127.0.0.1:14550")
    pr.add_argument("--nmea-out", dest="nmea_out", action="append", metavar="URL",
                    help="NMEA for chart plotters (own ship + predicted end point as WPL)")
    pr.add_argument("--tlog", metavar="PATH", help="tlog of everything in and out (replayable)")
    pr.add_argument("--nmea-capture", dest="nmea_capture", metavar="PATH", help="raw NMEA with receive times (TAG c:)")
    pr.add_argument("--fresh", action="store_true", help="ignore the saved model (no warm start)")
    pr.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    _add_output_args(pr)
    pr.set_defaults(func=cmd_run)

    pp = sub.add_parser("replay", help="replay tlogs / NMEA logs through the same pipeline, as fast as possible")
    pp.add_argument("logs", nargs="+", metavar="LOG", help=".tlog, TAG-block / Signal K / bare NMEA log")
    pp.add_argument("--model-file", metavar="JSON", help="start from a saved model (default: fresh)")
    pp.add_argument("--speed", type=float, metavar="X",
                    help="log seconds per wall second (default: as fast as possible; 1 with --web)")
    _add_output_args(pp)
    pp.set_defaults(func=cmd_replay)

    pt = sub.add_parser("trial", help="what if: rudder / engine orders through the identified model of a log")
    pt.add_argument("--from-tlog", dest="logs", action="append", required=True, metavar="LOG",
                    help="tlog or NMEA log to identify the model from (repeatable)")
    pt.add_argument("--at", type=float, metavar="T", help="from the state T s after the log's start (default: its end)")
    pt.add_argument("--rudder", type=float, metavar="DEG", help="rudder order, deg (+ stbd)")
    pt.add_argument("--rpm", type=float, metavar="RPM", help="engine order, rpm")
    pt.add_argument("--after", type=float, default=0.0, metavar="S", help="give the orders S s after T (default 0)")
    pt.add_argument("--standard", action="store_true",
                    help="the classic set: hard over / half to port and stbd, stop engine, midships")
    pt.add_argument("--model-file", metavar="JSON", help="start from a saved model (default: fresh)")
    pt.add_argument("--out", metavar="PATH.jsonl", help="write the trial paths as predictions JSON Lines")
    pt.add_argument("--plot", metavar="PATH.png", help="draw the trial paths with their corridors")
    pt.add_argument("--config", metavar="FILE.toml", help="configuration file (companion config --example)")
    pt.set_defaults(func=cmd_trial)

    pd = sub.add_parser("demo", help="simulated containership + companion over loopback; accuracy and plots")
    pd.add_argument("--out", default="demo_out", metavar="DIR", help="output folder (default demo_out)")
    pd.add_argument("--duration", type=float, default=720.0, metavar="S", help="simulated seconds (default 720)")
    pd.add_argument("--speedup", type=float, default=25.0, metavar="X", help="simulation speed-up (default 25)")
    pd.add_argument("--scenario", default="thesis", help="sim-bridge scenario (default thesis)")
    pd.add_argument("--quiet", action="store_true")
    pd.add_argument("--web", default="127.0.0.1:8080", metavar="HOST:PORT",
                    help="where to serve the live page (default 127.0.0.1:8080)")
    pd.add_argument("--no-web", dest="no_web", action="store_true", help="no live page")
    pd.set_defaults(func=cmd_demo)

    pl = sub.add_parser("plot", help="PNG plots: params CSV (thesis fig. 5.8-5.13) or predictions")
    pl.add_argument("what", choices=("params", "predictions"))
    pl.add_argument("file", help="params CSV or predictions JSONL")
    pl.add_argument("--out", default="plots", metavar="DIR")
    pl.add_argument("--held", metavar="CSV", help="held-order truth to draw beside predictions")
    pl.add_argument("--epoch", type=float, default=0.0, help="UNIX time of simulation t = 0")
    pl.set_defaults(func=cmd_plot)

    rp = sub.add_parser("report", help="score predictions against held-order truth and baselines")
    rp.add_argument("predictions")
    rp.add_argument("--held", required=True, metavar="CSV", help="sim-bridge --held-truth-csv output")
    rp.add_argument("--truth", required=True, metavar="CSV", help="sim-bridge --truth-csv output")
    rp.add_argument("--epoch", type=float, default=1700000000.0, help="UNIX time of simulation t = 0")
    rp.add_argument("--warmup", type=float, default=None, metavar="S",
                    help="seconds not scored at the start (default 12 L/U0 of [ship]: 300 s for the containership)")
    rp.add_argument("--config", metavar="FILE.toml", help="configuration file: its [ship] gives L and U0")
    rp.set_defaults(func=cmd_report)

    pc = sub.add_parser("config", help="print an example configuration or check one")
    pc.add_argument("--example", action="store_true", help="print a commented TOML with every default")
    pc.add_argument("--check", metavar="FILE.toml", help="load FILE and report errors")
    pc.set_defaults(func=cmd_config)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # Our own loggers at INFO; libraries (matplotlib's font cache...) only when they warn.
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s: %(message)s",
                        stream=sys.stderr)
    logging.getLogger("companion").setLevel(logging.DEBUG if args.verbose else logging.INFO)
    if not getattr(args, "func", None):
        print(f"{PROG}: choose a command: run, replay, trial, demo, plot, report or config "
              f"(see '{PROG} --help')", file=sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except ConfigError as e:
        for line in str(e).splitlines():
            print(f"{PROG}: config error: {line}", file=sys.stderr)
        return 2
    except PlotsUnavailable as e:  # matplotlib missing: the extra to install, in one line
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2
    except json.JSONDecodeError as e:
        print(f"{PROG}: not a valid JSON file ({e})", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `companion config --example | head`: the reader left
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no 2nd error at exit
        except OSError:
            pass
        return 0
    except OSError as e:  # missing file, a folder where a file should be, no permission...
        where = f" {e.filename}" if e.filename else ""
        print(f"{PROG}: cannot open{where}: {e.strerror or e}", file=sys.stderr)
        return 2
    except ValueError as e:  # bad file contents (a CSV of the wrong kind, an empty log...)
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
