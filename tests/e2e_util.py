"""Helpers for the end-to-end tests: free loopback ports, processes started in their own
process group and always stopped, bounded waits, a pymavlink listener thread, socat pty
pairs, tolerant readers for the companion's files.

Nothing here waits without a bound; every process started through :class:`Procs` is killed
(its whole process group) at teardown, whatever the test did.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

VENV_BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]


def tool(name: str) -> str | None:
    """Path of an executable: the venv's bin first (console scripts), then PATH."""
    p = VENV_BIN / name
    if p.is_file() and os.access(p, os.X_OK):
        return str(p)
    return shutil.which(name)


def need(name: str) -> str:
    """The tool's path, or skip the test saying which peer binary is absent."""
    p = tool(name)
    if p is None:
        pytest.skip(f"peer binary '{name}' not installed (CI installs it: see .ci/run)")
    return p


def free_port(kind: str = "tcp") -> int:
    """A loopback port free right now (bind to 0, read it, release it)."""
    st = socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM
    with socket.socket(socket.AF_INET, st) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout_s: float, interval_s: float = 0.05, what: str = "condition"):
    """Poll ``pred()`` until truthy (returned) or ``timeout_s`` (AssertionError)."""
    t_end = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() >= t_end:
            raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(interval_s)


def child_env(tmp: Path, **extra) -> dict:
    """Environment for children: model files under ``tmp`` (XDG_STATE_HOME), one BLAS
    thread, unbuffered output, MAVLink 2; ``extra`` on top (e.g. HOME for MAVProxy)."""
    env = dict(os.environ)
    env.update(XDG_STATE_HOME=str(tmp / "state"), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               PYTHONUNBUFFERED="1", MAVLINK20="1")
    env.update({k: str(v) for k, v in extra.items()})
    return env


class Proc:
    """One child in its own session (process group); stdout/stderr to files."""

    def __init__(self, name: str, cmd: list[str], log_dir: Path, env: dict | None = None,
                 cwd: Path | None = None) -> None:
        self.name = name
        self.cmd = [str(c) for c in cmd]
        self.out_path = log_dir / f"{name}.out"
        self.err_path = log_dir / f"{name}.err"
        self._out = open(self.out_path, "wb")
        self._err = open(self.err_path, "wb")
        self.p = subprocess.Popen(self.cmd, stdout=self._out, stderr=self._err, stdin=subprocess.DEVNULL,
                                  env=env, cwd=cwd, start_new_session=True)
        self.pid = self.p.pid

    def alive(self) -> bool:
        return self.p.poll() is None

    def _signal_group(self, sig) -> None:
        try:
            os.killpg(self.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def terminate(self, timeout_s: float = 10.0) -> int:
        """SIGTERM the group, wait (bounded), SIGKILL if needed; the exit code."""
        if self.alive():
            self._signal_group(signal.SIGTERM)
            try:
                self.p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self._signal_group(signal.SIGKILL)
                self.p.wait(5)
        self._signal_group(signal.SIGKILL)  # stragglers of the group
        return self.p.returncode

    def kill9(self) -> int:
        self._signal_group(signal.SIGKILL)
        self.p.wait(5)
        return self.p.returncode

    def wait(self, timeout_s: float) -> int:
        """Wait for a normal exit (bounded); kill the group and fail on timeout."""
        try:
            return self.p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill9()
            raise AssertionError(f"{self.name} did not exit within {timeout_s:.0f} s; "
                                 f"stderr tail:\n{self.stderr()[-2000:]}") from None

    def close_files(self) -> None:
        for f in (self._out, self._err):
            try:
                f.close()
            except OSError:
                pass

    def stderr(self) -> str:
        self._err.flush()
        return self.err_path.read_text(errors="replace")

    def stdout(self) -> str:
        self._out.flush()
        return self.out_path.read_text(errors="replace")


class Procs:
    """Starts processes and stops every one of them at teardown (fixture ``procs``)."""

    def __init__(self, log_dir: Path, env: dict) -> None:
        self.log_dir = log_dir
        self.env = env
        self.all: list[Proc] = []

    def start(self, name: str, cmd: list[str], env: dict | None = None, cwd: Path | None = None) -> Proc:
        p = Proc(name, cmd, self.log_dir, env or self.env, cwd)
        self.all.append(p)
        return p

    def stop_all(self) -> None:
        for p in reversed(self.all):
            try:
                p.terminate(timeout_s=5.0)
            finally:
                p.close_files()


# -- peers -------------------------------------------------------------------------------
def start_mavproxy(procs: Procs, mavproxy: str, tmp: Path, vehicle_tcp_port: int, second_master_udp_port: int,
                   out_udp_ports: tuple[int, ...], cmd: str) -> tuple[Proc, Path]:
    """MAVProxy as users run it: the vehicle on TCP, a second ``--master`` on UDP (where the
    companion can send), one ``--out`` per port, daemon mode, its tlog and state in
    ``tmp/mavproxy``; ``cmd`` run at start. (process, its directory)"""
    mp_dir = tmp / "mavproxy"
    mp_dir.mkdir()
    outs = [a for port in out_udp_ports for a in ("--out", f"udp:127.0.0.1:{port}")]
    p = procs.start("mavproxy", [
        mavproxy, "--master", f"tcp:127.0.0.1:{vehicle_tcp_port}",
        "--master", f"udpin:127.0.0.1:{second_master_udp_port}", *outs,
        "--daemon", "--non-interactive", "--state-basedir", str(mp_dir), "--logfile", "mav.tlog",
        "--cmd", cmd], cwd=mp_dir)
    return p, mp_dir


_PTY_RE = re.compile(rb"PTY is (\S+)")


def socat_pty_pair(procs: Procs, name: str = "socat", timeout_s: float = 10.0) -> tuple[Proc, str, str]:
    """``socat -d -d pty,raw,echo=0 pty,raw,echo=0``: a virtual null-modem cable; returns
    (process, end A, end B) parsed from socat's log."""
    p = procs.start(name, [need("socat"), "-d", "-d", "pty,raw,echo=0", "pty,raw,echo=0"])

    def names():
        found = _PTY_RE.findall(p.err_path.read_bytes())
        return found if len(found) >= 2 else None

    a, b = wait_for(names, timeout_s, what="socat to report its two ptys")[:2]
    return p, a.decode(), b.decode()


def mavlink_msg_module():
    """pymavlink through companion.core.mav (MAVLink 2 + ardupilotmega set before use)."""
    from companion.core.mav import mavutil  # noqa: WPS433 - sets MAVLINK20 and the dialect first
    return mavutil


class MavListener:
    """A pymavlink client (default udpin on a free port) collecting ``(wall_t, msg)`` in a
    thread. ``count(pred)`` / ``wait(pred, n, timeout)`` look at what arrived."""

    def __init__(self, url: str | None = None, port: int | None = None) -> None:
        mavutil = mavlink_msg_module()
        self.port = port or free_port("udp")
        self.url = url or f"udpin:127.0.0.1:{self.port}"
        self.conn = mavutil.mavlink_connection(self.url, source_system=255, source_component=190)
        self.msgs: list[tuple[float, object]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True, name="mav-listener")
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.2)
            except Exception:  # noqa: BLE001 - socket closed at stop
                if self._stop.is_set():
                    return
                time.sleep(0.05)
                continue
            if m is not None and m.get_type() != "BAD_DATA":
                with self._lock:
                    self.msgs.append((time.monotonic(), m))

    def snapshot(self) -> list[tuple[float, object]]:
        with self._lock:
            return list(self.msgs)

    def select(self, pred) -> list[tuple[float, object]]:
        return [(t, m) for t, m in self.snapshot() if pred(m)]

    def wait(self, pred, n: int, timeout_s: float, what: str = "messages"):
        return wait_for(lambda: len(self.select(pred)) >= n, timeout_s, what=f"{n} {what}")

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        try:
            self.conn.close()
        except Exception:  # noqa: BLE001
            pass


def is_type(name: str):
    return lambda m: m.get_type() == name


def companion_heartbeat(m) -> bool:
    return m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191


def named(name: str):
    def pred(m):
        if m.get_type() not in ("NAMED_VALUE_FLOAT", "DEBUG_FLOAT_ARRAY"):
            return False
        n = m.name.decode("ascii", "replace") if isinstance(m.name, bytes) else m.name
        return n.rstrip("\x00") == name
    return pred


# -- files ---------------------------------------------------------------------------------
def read_jsonl(path: Path, allow_partial_last: bool = False) -> list[dict]:
    """Every line of a JSON Lines file parsed; the last line may be cut short (a crash) only
    when ``allow_partial_last``: then it is dropped."""
    lines = Path(path).read_bytes().split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    out = []
    for i, ln in enumerate(lines):
        try:
            out.append(json.loads(ln))
        except ValueError as e:
            if allow_partial_last and i == len(lines) - 1:
                break
            raise AssertionError(f"{path}: line {i + 1} of {len(lines)} is not valid JSON: {ln[:120]!r}") from e
    return out


def tlog_records(data: bytes) -> tuple[int, int]:
    """(complete records, trailing bytes) of a tlog, by walking its framing (8-byte big-endian
    time, then one MAVLink 1 or 2 packet, signature included): independent of any reader."""
    i = n = 0
    while i + 10 <= len(data):
        magic = data[i + 8]
        if magic == 0xFD:
            plen = 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        elif magic == 0xFE:
            plen = 8 + data[i + 9]
        else:
            raise AssertionError(f"no MAVLink packet at byte {i + 8} (record {n})")
        if i + 8 + plen > len(data):
            break
        i += 8 + plen
        n += 1
    return n, len(data) - i


def mavlogdump_types(tlog: Path, timeout_s: float = 60.0, extra: tuple = ()) -> tuple[int, dict[str, int], str]:
    """Run ``mavlogdump.py`` on ``tlog``: (exit code, messages per type, stderr). Each output
    line is ``<date> <time>: TYPE {...}``."""
    exe = need("mavlogdump.py")
    r = subprocess.run([exe, *extra, str(tlog)], capture_output=True, timeout=timeout_s,
                       env=dict(os.environ, MAVLINK20="1"))
    counts: dict[str, int] = {}
    for line in r.stdout.decode(errors="replace").splitlines():
        parts = line.split(": ", 1)
        if len(parts) == 2 and parts[1]:
            typ = parts[1].split(" ", 1)[0]
            counts[typ] = counts.get(typ, 0) + 1
    return r.returncode, counts, r.stderr.decode(errors="replace")


def metres_between(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Haversine distance (spherical earth, R = 6371008.8 m): an independent yardstick for
    the companion's flat-earth offsets over a few km."""
    r = 6371008.8
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r * math.asin(min(1.0, math.sqrt(a)))


def angle_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def read_truth_csv(path: Path) -> list[dict]:
    import csv
    with open(path, newline="") as fh:
        return [{k: float(v) for k, v in row.items() if _is_float(v)} for row in csv.DictReader(fh)]


def _is_float(v) -> bool:
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False


def wait_tcp_listening(port: int, timeout_s: float = 20.0) -> None:
    """Until a TCP server accepts on 127.0.0.1:port (bounded)."""
    def ok():
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return True
        except OSError:
            return False
    wait_for(ok, timeout_s, interval_s=0.1, what=f"a TCP server on port {port}")
