"""Companion-computer budget: every figure of the budget table measured in one run on this
machine, each with its ratio to the budget (ratio <= 1 meets it for "<=" rows, >= 1 for ">=").

    .venv/bin/python bench/budget.py                # live figures over 60 s
    .venv/bin/python bench/budget.py --minutes 10   # the full live measure
    .venv/bin/python bench/budget.py --only predict,els --profile-replay

Rows: live CPU of ``companion run`` at 1x with NMEA (UDP) + MAVLink (TCP) from ``sim-bridge`` (the
companion process alone, all its threads, user + system: utime + stime of /proc/<pid>/stat over the
window, after a warm-up; the bridge runs niced and is reported beside it; the note splits the
companion's CPU by thread from /proc/<pid>/task/*/schedstat, with their wake-ups per second); its
peak resident memory (VmHWM); ``companion
--help`` start-up (best of 5); ``companion replay`` of a bridge-made tlog in x real time; full
identifier updates/s and one MISO update against padasip in the same run; ms per 120 s prediction
with the identified model; NMEA parse + pre-filter sentences/s; and the highest rate of one
sentence per UDP datagram that ``companion run`` receives without loss (counted in its
``--nmea-capture``). In-process figures use this process's CPU time (``time.process_time``), so
other load on the machine inflates them less than wall time would; the load average is printed.
With a corridor in the configuration (``[corridor] enabled``) the live CPU, RSS and replay rows
are measured with it off and on. Reuses the functions of bench_els, bench_predict, bench_ingest
and bench_pipeline. Asserts nothing: figures only.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import logging
import os
import pstats
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench_els  # noqa: E402
import bench_ingest  # noqa: E402
import bench_pipeline  # noqa: E402
import bench_predict  # noqa: E402
from companion.app.config import Config  # noqa: E402
from companion.formats.nmea_log import nmea_checksum  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")
CPU = time.process_time  # in-process figures: this process's CPU time
SECTIONS = ("live", "help", "replay", "els", "predict", "ingest", "udp")


class Row(NamedTuple):
    figure: str
    value: float
    unit: str
    budget: float
    sense: str           # "<=" or ">="
    note: str = ""

    @property
    def ratio(self) -> float:
        return self.value / self.budget

    @property
    def meets(self) -> bool:
        return self.value <= self.budget if self.sense == "<=" else self.value >= self.budget


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _companion_cmd() -> list[str]:
    exe = Path(sys.executable).parent / "companion"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "companion"]


def _proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (fields 14, 15)


def _proc_status_kb(pid: int, key: str) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return float(line.split()[1])
    return float("nan")


def has_corridor() -> bool:
    return hasattr(Config(), "corridor") and hasattr(Config().corridor, "enabled")


def _config_toml(path: Path, model_file: Path, corridor: bool | None) -> Path:
    text = f'[outputs]\nmodel_file = "{model_file}"\n'
    if corridor is not None:
        text += f"\n[corridor]\nenabled = {'true' if corridor else 'false'}\n"
    path.write_text(text)
    return path


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


class LiveFigures(NamedTuple):
    cpu_pct: float
    bridge_cpu_pct: float
    hwm_mb: float
    predictions: int
    threads: str = ""    # CPU % and wake-ups/s per thread of the companion


def _threads(pid: int) -> dict[int, tuple[str, float, int]]:
    """Per thread of ``pid``: (name, CPU s from schedstat (ns, exact), context switches)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        base = f"/proc/{pid}/task/{tid}"
        try:
            with open(f"{base}/comm") as fh:
                name = fh.read().strip()
            with open(f"{base}/schedstat") as fh:
                run_s = int(fh.read().split()[0]) / 1e9
            with open(f"{base}/status") as fh:
                switches = sum(int(ln.split()[1]) for ln in fh if "ctxt_switches" in ln)
        except (OSError, ValueError, IndexError):
            continue  # a thread that ended meanwhile
        out[int(tid)] = ("main" if int(tid) == pid else name, run_s, switches)
    return out


def _thread_note(before: dict, after: dict, wall_s: float) -> str:
    parts = []
    for tid, (name, run_s, sw) in sorted(after.items()):
        if tid in before:
            _, run0, sw0 = before[tid]
            parts.append(f"{name} {100.0 * (run_s - run0) / wall_s:.2f} % {(sw - sw0) / wall_s:.0f}/s")
    return ", ".join(parts)


def measure_live(window_s: float, warmup_s: float, corridor: bool | None, tmp: Path) -> LiveFigures:
    """``sim-bridge run`` at 1x (thesis excitation) into ``companion run`` over UDP NMEA and TCP
    MAVLink; the companion's CPU share of one core over ``window_s`` after ``warmup_s``."""
    nmea_port, mav_port = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    tag = {None: "", True: "_corr", False: "_nocorr"}[corridor]
    pred = tmp / f"live{tag}.jsonl"
    cfg = _config_toml(tmp / f"live{tag}.toml", tmp / f"model{tag}.json", corridor)
    total_s = warmup_s + window_s
    bridge = subprocess.Popen(
        ["nice", "-n", "10", sys.executable, "-m", "sim_bridge", "run", "--scenario", "thesis", "--rudder-limit", "20",
         "--duration", f"{total_s + 60:g}", "--realtime", "--nmea-out", f"udpout:127.0.0.1:{nmea_port}",
         "--mavlink-out", f"tcpin:127.0.0.1:{mav_port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    comp = None
    try:
        time.sleep(0.5)
        comp = subprocess.Popen(
            _companion_cmd() + ["run", "--nmea", f"udpin:127.0.0.1:{nmea_port}", "--mavlink",
                                f"tcp:127.0.0.1:{mav_port}", "--quiet", "--fresh", "--config", str(cfg),
                                "--predictions", str(pred), "--duration", f"{total_s + 30:g}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(warmup_s)
        if comp.poll() is not None or bridge.poll() is not None:
            raise RuntimeError("companion or bridge exited during the warm-up")
        w0, c0, b0, t0 = time.monotonic(), _proc_cpu_s(comp.pid), _proc_cpu_s(bridge.pid), _threads(comp.pid)
        time.sleep(window_s)
        w1, c1, b1, t1 = time.monotonic(), _proc_cpu_s(comp.pid), _proc_cpu_s(bridge.pid), _threads(comp.pid)
        hwm_kb = _proc_status_kb(comp.pid, "VmHWM")
    finally:
        if comp is not None:
            _stop(comp)
        _stop(bridge)
    n_pred = sum(1 for _ in open(pred)) if pred.exists() else 0
    wall = w1 - w0
    return LiveFigures(100.0 * (c1 - c0) / wall, 100.0 * (b1 - b0) / wall, hwm_kb / 1024.0, n_pred,
                       _thread_note(t0, t1, wall))


def _wait_udp_bound(port: int, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Until a socket is bound to 127.0.0.1:``port`` (/proc/net/udp): datagrams sent before are
    refused by the kernel, not lost by the companion."""
    want = f"0100007F:{port:04X}"
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            raise RuntimeError("companion exited before its UDP socket was bound")
        with open("/proc/net/udp") as fh:
            if any(line.split()[1] == want for line in fh.readlines()[1:]):
                return
        time.sleep(0.05)
    raise RuntimeError(f"no socket bound to UDP {port} after {timeout_s:g} s")


def measure_help(n: int = 5) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run(_companion_cmd() + ["--help"], stdout=subprocess.DEVNULL, check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def make_tlog(path: Path, minutes: float) -> None:
    """A companion tlog (NMEA as TUNNEL + MAVLink in and out) of the zig-zag, as live writes it."""
    bench_pipeline.run(minutes / 60.0, "zigzag20", tlog_path=path)


def measure_replay(tlog: Path, corridor: bool | None, profile: bool = False) -> tuple[float, str]:
    """``companion replay`` of ``tlog`` (predictions written): log seconds per CPU second."""
    from companion.app.replay_run import replay

    cfg = Config()
    if corridor is not None:
        cfg.corridor.enabled = corridor
    with tempfile.TemporaryDirectory(prefix="budget_replay_") as td:
        cfg.outputs.predictions = str(Path(td) / "replay.jsonl")
        prof = cProfile.Profile() if profile else None
        c0 = CPU()
        if prof:
            prof.enable()
        out = replay(cfg, [tlog], progress=False)
        if prof:
            prof.disable()
        cpu = CPU() - c0
    text = ""
    if prof:
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(20)
        text = buf.getvalue()
    return out["log_s"] / cpu, text


# (label, class path, method): disjoint stages of a replay (none calls another), CPU time
# inclusive of what each calls; the rest is the log reading and the pipeline's own dispatch
_STAGES = (
    ("parse: NMEA sentences, MAVLink messages -> measurements", "companion.inputs.nmea.NmeaParser", "parse"),
    ("", "companion.inputs.mavlink.MavlinkDecoder", "decode"),
    ("pre-filter: gating, Kalman chains, states on the grid", "companion.filter.prefilter.PreFilter", "add"),
    ("", "companion.filter.prefilter.PreFilter", "poll"),
    ("identification (5 Hz ELS, convergence, skill)", "companion.ident.identify.Identifier", "update"),
    ("current estimate / observer", "companion.filter.current.CurrentEstimator", "update"),
    ("model snapshot (1 Hz)", "companion.ident.identify.Identifier", "snapshot"),
    ("prediction, 120 s (1 Hz)", "companion.predict.predictor.Predictor", "predict"),
    ("corridor, advice (trust stage)", "companion.predict.trust.TrustStage", "publish"),
    ("outputs (predictions JSON, sinks)", "companion.engine.sinks.Sinks", "handle"),
)


def replay_stages(tlog: Path, corridor: bool | None) -> list[tuple[str, float]]:
    """CPU ms per simulated second of each replay stage (``_STAGES``; the methods wrapped with
    ``time.process_time`` for one replay, about 1 us of timer per call counted in them), and
    the rest: reading and decoding the log, the clock guard and the pipeline's dispatch."""
    import importlib

    from companion.app.replay_run import replay
    from companion.io.replay import iter_records

    acc: dict[str, float] = {}
    saved = []
    label = ""
    for name, path, meth in _STAGES:
        label = name or label
        mod, cls_name = path.rsplit(".", 1)
        cls = getattr(importlib.import_module(mod), cls_name)
        fn = getattr(cls, meth)
        saved.append((cls, meth, fn))

        def timed(*a, _fn=fn, _label=label, **k):
            t0 = CPU()
            try:
                return _fn(*a, **k)
            finally:
                acc[_label] = acc.get(_label, 0.0) + CPU() - t0
        setattr(cls, meth, timed)
    cfg = Config()
    if corridor is not None:
        cfg.corridor.enabled = corridor
    try:
        with tempfile.TemporaryDirectory(prefix="budget_stages_") as td:
            cfg.outputs.predictions = str(Path(td) / "replay.jsonl")
            c0 = CPU()
            out = replay(cfg, [tlog], progress=False)
            total = CPU() - c0
    finally:
        for cls, meth, fn in saved:
            setattr(cls, meth, fn)
    c0 = CPU()
    for _ in iter_records([tlog]):   # the log alone, read and decoded as the replay does
        pass
    read = CPU() - c0
    per_s = 1e3 / out["log_s"]
    rows = [(k, v * per_s) for k, v in acc.items()]
    rows.append(("log reading + MAVLink decoding (pymavlink), alone", read * per_s))
    rows.append(("the rest: clock guard, events, the pipeline's dispatch",
                 (total - read - sum(acc.values())) * per_s))
    rows.append(("total", total * per_s))
    return rows


def _wait_stable(path: Path, quiet_s: float = 1.5, timeout_s: float = 30.0) -> None:
    """Until ``path`` has not grown for ``quiet_s`` (data still queued in the companion is not lost)."""
    last, t_last = -1, time.monotonic()
    t_end = t_last + timeout_s
    while time.monotonic() < t_end:
        size = path.stat().st_size if path.exists() else 0
        if size != last:
            last, t_last = size, time.monotonic()
        elif time.monotonic() - t_last >= quiet_s:
            return
        time.sleep(0.1)


class UdpFigure(NamedTuple):
    rate_hz: float       # as achieved by the sender
    sent: int
    received: int

    @property
    def lost_pct(self) -> float:
        return 100.0 * (self.sent - self.received) / self.sent


def measure_udp(rates_hz: tuple[float, ...], seconds: float, tmp: Path) -> list[UdpFigure]:
    """``companion run --nmea udpin:`` fed one HDT sentence per datagram at each rate for
    ``seconds``; received = lines in its raw NMEA capture (every line the live loop took in)."""
    out = []
    for rate in rates_hz:
        port = _free_port(socket.SOCK_DGRAM)
        cap = tmp / f"udp_{rate:.0f}.nmea"
        cfg = _config_toml(tmp / f"udp_{rate:.0f}.toml", tmp / f"udp_model_{rate:.0f}.json", None)
        comp = subprocess.Popen(
            _companion_cmd() + ["run", "--nmea", f"udpin:127.0.0.1:{port}", "--mavlink", "", "--quiet",
                                "--fresh", "--config", str(cfg), "--nmea-capture", str(cap),
                                "--duration", f"{seconds + 30:g}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        n = int(rate * seconds)
        bodies = (f"HEHDT,{(k * 0.01) % 360.0:.2f},T" for k in range(n))
        lines = [f"${b}*{nmea_checksum(b)}\r\n".encode() for b in bodies]
        try:
            _wait_udp_bound(port, comp)
            time.sleep(0.5)
            burst = max(1, int(rate / 1000.0))  # datagrams per millisecond tick
            t0 = time.perf_counter()
            for k in range(0, n, burst):
                for line in lines[k:k + burst]:
                    tx.sendto(line, ("127.0.0.1", port))
                t_last = time.perf_counter()
                due = t0 + (k + burst) / rate
                while time.perf_counter() < due:
                    pass
            # the rate achieved: n - burst datagrams after the first burst, over the time to
            # the last one (not counting the idle tick after it, which made 20,000/s read 19,980)
            send_s = (t_last - t0) * n / max(1, n - burst)
            _wait_stable(cap)  # the last datagrams through the loop and into the capture
        finally:
            tx.close()
            _stop(comp)
        got = sum(1 for ln in cap.read_text(errors="replace").splitlines() if "HEHDT" in ln) if cap.exists() else 0
        out.append(UdpFigure(n / send_s, n, got))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=1.0, help="live CPU window (default 1; the full measure: 10)")
    ap.add_argument("--warmup-s", type=float, default=15.0, help="live warm-up before the window (default 15)")
    ap.add_argument("--replay-minutes", type=float, default=30.0, help="simulated minutes of the replayed tlog")
    ap.add_argument("--udp-rates", default="5000,10000,20000,30000", help="UDP sentence rates to try (per s)")
    ap.add_argument("--udp-seconds", type=float, default=3.0, help="seconds of sending per UDP rate")
    ap.add_argument("--only", default=",".join(SECTIONS), help=f"sections, comma-separated: {','.join(SECTIONS)}")
    ap.add_argument("--profile-replay", action="store_true",
                    help="print the replay's CPU per stage and its top cProfile entries")
    a = ap.parse_args(argv)
    only = {s.strip() for s in a.only.split(",") if s.strip()}
    bad = only - set(SECTIONS)
    if bad:
        ap.error(f"unknown section(s) {', '.join(sorted(bad))}; choose from {','.join(SECTIONS)}")
    if not a.minutes > 0:
        ap.error("--minutes must be > 0")
    logging.disable(logging.WARNING)
    corridors: list[bool | None] = [False, True] if has_corridor() else [None]
    ctag = {None: "", False: ", corridor off", True: ", corridor on"}
    rows: list[Row] = []
    profile_text = stage_text = ""
    print(f"budget: {os.cpu_count()} CPUs, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
          f"{'' if has_corridor() else '; no corridor in this build'}", flush=True)
    with tempfile.TemporaryDirectory(prefix="budget_") as td:
        tmp = Path(td)
        if "live" in only:
            for corr in corridors:
                lf = measure_live(60.0 * a.minutes, a.warmup_s, corr, tmp)
                note = (f"{a.minutes:g} min window; bridge (niced) {lf.bridge_cpu_pct:.1f} %; "
                        f"{lf.predictions} predictions; by thread: {lf.threads}")
                rows.append(Row(f"live CPU at 1x, NMEA + MAVLink{ctag[corr]}", lf.cpu_pct, "% of a core", 1.0,
                                "<=", note))
                rows.append(Row(f"resident memory (VmHWM), companion run{ctag[corr]}", lf.hwm_mb, "MB", 80.0,
                                "<="))
        if "help" in only:
            rows.append(Row("companion --help (start-up), best of 5", measure_help(), "s", 0.3, "<="))
        if "replay" in only:
            tlog = tmp / "replay.tlog"
            make_tlog(tlog, a.replay_minutes)
            for corr in corridors:
                x, _ = measure_replay(tlog, corr)
                rows.append(Row(f"replay, whole pipeline{ctag[corr]}", x, "x real time",
                                300.0 if corr else 1000.0, ">=", f"{a.replay_minutes:g} min tlog, per CPU s"))
            if a.profile_replay:
                for corr in corridors:
                    stage_text += f"\nreplay{ctag[corr]}: CPU ms per simulated second by stage\n"
                    stage_text += "".join(f"  {ms:7.3f}  {name}\n" for name, ms in replay_stages(tlog, corr))
                _, profile_text = measure_replay(tlog, corridors[-1], profile=True)
        if "els" in only:
            rate = bench_els.identifier_updates_per_s(clock=CPU)
            rows.append(Row("ELS, full identifier update (3 MISO nc = 5 + surge)", rate, "updates/s", 20000.0, ">="))
            m = bench_els.miso_vs_padasip(clock=CPU)
            rows.append(Row(f"ELS, one MISO update (n = {m.n_regressors})", m.ours_us, "us", m.padasip_us, "<=",
                            f"padasip FilterRLS.adapt {m.padasip_us:.1f} us in this run (budget = padasip)"))
        if "predict" in only:
            ms = bench_predict.prediction_ms(clock=CPU)[bench_predict.IDENTIFIED]
            rows.append(Row("120 s prediction, identified model", ms, "ms", 1.0, "<="))
            if has_corridor():
                import calibration

                usable, p0, c_ms, _ = calibration.timing_ms(clock_fn=CPU)
                rows.append(Row("120 s prediction with its uncertainty corridor", p0 + c_ms, "ms", 10.0, "<=",
                                f"prediction {p0:.2f} + corridor {c_ms:.2f} ms (bench/calibration.py; "
                                f"model usable: {usable})"))
        if "ingest" in only:
            rate, _, _ = bench_ingest.parse_prefilter_rate(bench_ingest.lines_for(600.0), clock=CPU)
            rows.append(Row("parse + pre-filter", rate, "sentences/s", 50000.0, ">="))
        if "udp" in only:
            rates = tuple(float(r) for r in a.udp_rates.split(","))
            figs = measure_udp(rates, a.udp_seconds, tmp)
            lossless = max([f.rate_hz for f in figs if f.received >= f.sent], default=0.0)
            detail = "; ".join(f"{f.rate_hz:.0f}/s: {f.lost_pct:.2f} % lost" for f in figs)
            rows.append(Row("live, one UDP socket, one sentence per datagram, lossless up to", lossless,
                            "sentences/s", 20000.0, ">=", detail))
    print()
    print("| figure | measured | budget | ratio | meets | note |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        v = f"{r.value:,.3g}" if r.value < 100 else f"{r.value:,.0f}"
        b = f"{r.budget:,.3g}" if r.budget < 100 else f"{r.budget:,.0f}"
        print(f"| {r.figure} | {v} {r.unit} | {r.sense} {b} | {r.ratio:.2f} | {'yes' if r.meets else 'NO'} "
              f"| {r.note} |")
    if stage_text:
        print(stage_text)
    if profile_text:
        print("\nreplay, top cProfile entries by own time:")
        print(profile_text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
