"""``sim-bridge`` command line (thin I/O edge around the sans-I/O simulator).

    sim-bridge scenarios
    sim-bridge run --scenario NAME [--model nonlinear|linear] [--duration S] [--rudder-limit DEG]
                   [--integrator rk4|rk2|euler] [--step S] [--current SET,DRIFT] [--waves]
                   [--seed N] [--twin] [--schedule CSV] [--truth-csv PATH]
                   [--held-truth-csv PATH --held-truth-every S --held-truth-horizon H] [--fast]
                   [bridge outputs: see sim_bridge.io.bridge]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from companion.formats.truth import TruthSample
from sim_bridge.io.truth_out import TruthFiles
from sim_bridge.ships.registry import SHIPS, get_ship, parse_scale
from sim_bridge.sim.manoeuvres import (
    Schedule,
    ZigZag,
    default_duration_s,
    describe_scenario,
    get_scenario,
    list_scenarios,
)
from sim_bridge.sim.simulator import STOPPED_ERRORS, SimConfig, SimulationError, Simulator

PROG = "sim-bridge"
# Scenarios written for the thesis' 20 deg rudder; the others default to the stock 10 deg.
_LIMIT20 = {"thesis"}


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump)."""

    def error(self, message: str):  # noqa: D401 - argparse hook
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


class UsageError(ValueError):
    pass


def _parse_current(text: str) -> tuple[float, float]:
    try:
        s, d = (float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--current {text!r}: give SET,DRIFT as two numbers, e.g. --current 90,2 "
            "(flowing toward 090 deg at 2 kn)") from None
    if not (math.isfinite(s) and math.isfinite(d)) or d < 0:
        raise argparse.ArgumentTypeError(f"--current {text!r}: drift must be >= 0 kn, e.g. --current 90,2")
    return s, d


def _positive(name: str):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} {text!r} is not a number") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{name} {text!r} must be a positive number")
        return v
    return conv


def _scale(text: str) -> float:
    try:
        return parse_scale(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_sim_arguments(p: argparse.ArgumentParser) -> None:
    """The simulator options shared by ``run`` (and usable by other commands)."""
    p.add_argument("--scenario", metavar="NAME",
                   help=f"built-in manoeuvre: {', '.join(list_scenarios())}")
    p.add_argument("--schedule", metavar="CSV", help="rudder/RPM schedule file: rows t_s,rudder_deg[,rpm]")
    p.add_argument("--ship", default="containership", metavar="NAME",
                   help=f"ship to simulate: {', '.join(SHIPS)} (default containership)")
    p.add_argument("--scale", type=_scale, default=1.0, metavar="1:N",
                   help="Froude-scaled model of the ship, e.g. 1:50 (lengths x 1/50, times and "
                        "speeds x 1/sqrt(50), rpm x sqrt(50))")
    p.add_argument("--model", choices=("nonlinear", "linear"), default="nonlinear",
                   help="containership: nonlinear container.m or linear Lcontainer.m")
    p.add_argument("--duration", type=_positive("--duration"), metavar="S",
                   help="simulated seconds (default: the scenario's)")
    p.add_argument("--rudder-limit", type=_positive("--rudder-limit"), metavar="DEG",
                   help="rudder angle limit (default 10 = stock container.m; 20 for 'thesis')")
    p.add_argument("--integrator", choices=("rk4", "rk2", "euler"), default="rk4")
    p.add_argument("--step", type=_positive("--step"), metavar="S",
                   help="integration step (default: the ship's, 0.1 s for the containership, x sqrt(scale))")
    p.add_argument("--current", type=_parse_current, metavar="SET,DRIFT",
                   help="constant current: set (deg true, toward) and drift (kn)")
    p.add_argument("--waves", action="store_true", help="first-order random roll/yaw wave moments")
    p.add_argument("--seed", type=int, default=0, help="wave RNG seed (default 0)")
    p.add_argument("--twin", action="store_true", help="twin rudder / twin shaft")


def build_simulator(args: argparse.Namespace) -> Simulator:
    """Simulator from parsed options (also used by ``ardupilot-json``). Raises UsageError
    with a one-line message on bad options."""
    ship_name = getattr(args, "ship", "containership") or "containership"
    try:
        spec = get_ship("lcontainer" if getattr(args, "model", "nonlinear") == "linear" and
                        ship_name == "containership" else ship_name,
                        getattr(args, "scale", 1.0) or 1.0, bool(getattr(args, "twin", False)))
    except ValueError as e:
        raise UsageError(str(e)) from None
    scen_name = getattr(args, "scenario", None)
    sched = getattr(args, "schedule", None)
    if sched:
        try:
            scenario = Schedule.from_csv(sched)
        except FileNotFoundError:
            raise UsageError(f"--schedule {sched}: no such file") from None
        except ValueError as e:
            raise UsageError(str(e)) from None
    else:
        if not scen_name:
            raise UsageError(f"give --scenario NAME (one of: {', '.join(list_scenarios())}) "
                             "or --schedule CSV")
        try:
            scenario = get_scenario(scen_name, spec.time_s)
        except ValueError as e:
            raise UsageError(str(e)) from None
    limit = getattr(args, "rudder_limit", None)
    if limit is None and ship_name == "containership":
        limit = 20.0 if scen_name in _LIMIT20 and not sched else None
    cur = getattr(args, "current", None) or (0.0, 0.0)
    cfg = SimConfig(model=getattr(args, "model", "nonlinear"), ship=ship_name,
                    scale=getattr(args, "scale", 1.0) or 1.0, rudder_limit_deg=limit,
                    integrator=getattr(args, "integrator", "rk4"), step_s=getattr(args, "step", None),
                    current_set_deg=cur[0], current_drift_kn=cur[1],
                    waves=bool(getattr(args, "waves", False)), seed=getattr(args, "seed", 0),
                    twin=bool(getattr(args, "twin", False)))
    try:
        return Simulator(cfg, scenario)
    except ValueError as e:
        raise UsageError(str(e)) from None


def _duration(args, sim: Simulator | None = None) -> float:
    if args.duration is not None:
        return args.duration
    unit = sim.ship.time_s if sim is not None else 25.0
    if args.schedule:
        return 24.0 * unit
    return default_duration_s(args.scenario, unit)


def _fmt(x: float) -> str:
    return repr(x)   # shortest round-trip: bit-exact CSV


def _zigzag_overshoots(samples: list[TruthSample], heading_deg: float, psi0: float):
    """(time, overshoot deg) per reversal: largest |heading change| between reversals minus S."""
    out = []
    cur = None
    best = (0.0, -1.0)
    for s in samples:
        sign = math.copysign(1.0, s.delta_c_rad) if s.delta_c_rad != 0 else 0.0
        if cur is not None and sign != cur and sign != 0.0:
            if best[1] >= 0:
                out.append(best)
            best = (s.t_s, 0.0)
        if cur is not None and sign != cur:
            cur = sign
        elif cur is None:
            cur = sign
        elif best[1] >= 0:
            d = abs(math.degrees(s.psi_rad - psi0))
            if d > best[1]:
                best = (s.t_s, d)
    if best[1] >= 0:
        out.append(best)
    return [(t, d - heading_deg) for t, d in out]


def _summary(sim: Simulator, samples: list[TruthSample], label: str, scenario) -> str:
    s0, s1 = samples[0], samples[-1]
    phis = [math.degrees(s.phi_rad) for s in samples]
    lines = [
        f"ship {sim.ship.name} (L {sim.ship.length_m:g} m, U0 {sim.ship.u0_mps:.3g} m/s, "
        f"L/U0 {sim.ship.time_s:.3g} s)",
        f"scenario {label}  model {sim.cfg.model}  {sim.cfg.integrator} h={sim.h:g} s  "
        f"rudder limit {sim.cfg.rudder_limit_deg:g} deg  duration {s1.t_s - s0.t_s:.1f} s",
        f"final position N {s1.north_m:.1f} m  E {s1.east_m:.1f} m  "
        f"(lat {s1.lat_deg:.6f}, lon {s1.lon_deg:.6f}; flat-earth NED from origin)",
        f"final speed U {s1.U_mps:.3f} m/s (u {s1.u_mps:.3f}, v {s1.v_mps:.3f})  "
        f"SOG {math.hypot(s1.vn_mps, s1.ve_mps):.3f} m/s  shaft {s1.n_rpm:.2f} rpm"
        + ("" if math.isnan(s1.n2_rpm) else f" / {s1.n2_rpm:.2f} rpm"),
        f"heading change {math.degrees(s1.psi_rad - s0.psi_rad):.2f} deg  "
        f"roll max {max(phis):.2f} deg  min {min(phis):.2f} deg",
    ]
    if isinstance(scenario, ZigZag):
        ov = _zigzag_overshoots(samples, scenario.heading_deg, s0.psi_rad)
        if ov:
            lines.append("zig-zag overshoots: " + ", ".join(f"{o:.2f} deg (peak {t:.1f} s)" for t, o in ov))
    return "\n".join(lines)


def _cmd_scenarios(args) -> int:
    for name in list_scenarios():
        print(f"{name:15s} {default_duration_s(name, 1.0):5.1f} L/U0  {describe_scenario(name)}")
    print("ships (--ship): " + ", ".join(SHIPS) + "; any of them Froude-scaled with --scale 1:N")
    return 0


def _cmd_run(args) -> int:
    if args.held_truth_csv is None and (args.held_truth_every is not None or args.held_truth_horizon is not None):
        raise UsageError("--held-truth-every/--held-truth-horizon need --held-truth-csv PATH")
    sim = build_simulator(args)
    try:
        from sim_bridge.io.bridge import bridge_requested, run_bridge
    except ImportError:
        bridge_requested = None
    if bridge_requested is not None and bridge_requested(args):
        return run_bridge(sim, args)
    duration = _duration(args, sim)
    total = int(round(duration / sim.h))
    if args.held_truth_csv and any(x is not None and int(round(x / sim.h)) <= 0
                                   for x in (args.held_truth_every, args.held_truth_horizon)):
        raise UsageError(f"--held-truth-every and --held-truth-horizon must be at least the step {sim.h:g} s")
    try:
        files = TruthFiles(sim, args.truth_csv, args.held_truth_csv, args.held_truth_every,
                           args.held_truth_horizon)
    except OSError as e:
        raise UsageError(f"cannot write {e.filename}: {e.strerror}") from None
    samples = []
    try:
        for k in range(total + 1):
            samples.append(files.record(sim))
            if k < total:
                sim.step()
    finally:
        files.close()
    label = args.scenario if not args.schedule else f"schedule {Path(args.schedule).name}"
    print(_summary(sim, samples, label, sim._scenario))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Ship truth simulator (a fleet) and sensor bridge")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    ps = sub.add_parser("scenarios", help="list the built-in scenarios")
    ps.set_defaults(func=_cmd_scenarios)
    pr = sub.add_parser("run", help="run a scenario and print a summary")
    add_sim_arguments(pr)
    pr.add_argument("--truth-csv", metavar="PATH", help="write the ground truth, one row per step")
    pr.add_argument("--held-truth-csv", metavar="PATH",
                    help="write held-order truth paths (forks holding the orders)")
    pr.add_argument("--held-truth-every", type=_positive("--held-truth-every"), metavar="S",
                    help="fork interval (default 10 s)")
    pr.add_argument("--held-truth-horizon", type=_positive("--held-truth-horizon"), metavar="H",
                    help="held horizon (default 120 s + the fork interval)")
    try:
        from sim_bridge.io.bridge import add_bridge_arguments
        add_bridge_arguments(pr)
    except ImportError:
        pass
    if "--fast" not in pr._option_string_actions:
        pr.add_argument("--fast", action="store_true", help="as fast as possible (default without outputs)")
    pr.set_defaults(func=_cmd_run)
    try:
        from sim_bridge.io.sitl_json import add_parser as add_sitl_parser
        add_sitl_parser(sub)
    except ImportError:
        pass
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.error("choose a command: scenarios, run" + (
            ", ardupilot-json" if "ardupilot-json" in sys.argv else ""))
    try:
        return int(args.func(args) or 0)
    except UsageError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except (*STOPPED_ERRORS, SimulationError) as e:
        print(f"{PROG}: simulation stopped: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
