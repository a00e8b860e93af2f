"""The fault matrix: each fault against a real ``companion run`` on loopback, one shared
process for the faults it should survive, and the table printed (``pytest -s`` shows it).

The feed is the bridge's own NMEA (Fossen's containership, zig-zag), TAG-stamped and paced at
real time by this test, on two sources at once: UDP (nmea0) and a TCP server (nmea1) the
companion connects to; MAVLink comes in on a UDP port the test also writes to. The companion
runs on the sender's clock (``--clock source``), writes a tlog, a predictions file and a
model, and sends its advisory messages to a pymavlink listener; its ``--nmea-out`` peers are
dead from the start.

Every row is judged on independent evidence: the listener's receive times of PREDPATH (how
many arrived during the fault, how long after it ended the next one came), the process
being alive, and the files: every byte written before a fault is still there after it, every
tlog record and JSON line whole. Disk full is made by lowering the running process's file-size
limit (prlimit, EFBIG: the same failure path as ENOSPC) and with ``/dev/full`` outputs in a
second process; user mistakes must end in one line (exit 2).
"""

from __future__ import annotations

import json
import os
import random
import re
import resource
import signal
import socket
import threading
import time
from pathlib import Path

import pytest

from companion.app.config import Config, vessel_identity
from companion.formats.nmea_log import format_tag_block
from e2e_util import MavListener, Procs, child_env, free_port, mavlink_msg_module, named, need, tlog_records, wait_for
from sim_bridge.io.bridge import nmea_sentences
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

pytestmark = pytest.mark.timeout(240)

EPOCH = 1700000000.0
FEED_S = 150.0           # sim seconds generated (more than the run needs)
RESUME_S = 2.0           # advisory output must be back this soon after a fault ends


def _lines():
    return nmea_sentences(Simulator(SimConfig(), get_scenario("zigzag20")), FEED_S, EPOCH)


class Feed:
    """Sends the lines at real time on UDP and TCP with TAG times; faults are switches."""

    def __init__(self, lines, udp_port: int, tcp_port: int) -> None:
        self.lines = lines
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp_addr = ("127.0.0.1", udp_port)
        self.tcp_port = tcp_port
        self.shift_s = 0.0          # sender clock offset (a restarted sender)
        self.udp_on = True
        self.tcp_on = True
        self.last_heading_deg = None
        self.accepted_at: list[float] = []
        self._srv = None
        self._cli = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._listen()
        self.t0 = time.monotonic()
        self._th = threading.Thread(target=self._run, daemon=True, name="feed")
        self._th.start()

    def _listen(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", self.tcp_port))
        s.listen(1)
        s.setblocking(False)
        self._srv = s

    def tcp_down(self) -> None:
        with self._lock:
            self.tcp_on = False
            for s in (self._cli, self._srv):
                if s is not None:
                    s.close()
            self._cli = self._srv = None

    def tcp_up(self) -> None:
        with self._lock:
            self._listen()
            self.tcp_on = True

    def sim_now(self) -> float:
        return time.monotonic() - self.t0

    def tag(self, sentence: str, t_sim: float) -> str:
        return format_tag_block(sentence, EPOCH + t_sim + self.shift_s)

    def send_udp(self, data: bytes) -> None:
        try:
            self.udp.sendto(data, self.udp_addr)
        except OSError:
            pass

    def _run(self) -> None:
        i = 0
        while not self._stop.is_set() and i < len(self.lines):
            now = self.sim_now()
            with self._lock:
                if self._srv is not None and self._cli is None:
                    try:
                        self._cli, _ = self._srv.accept()
                        self.accepted_at.append(time.monotonic())
                    except (BlockingIOError, OSError):
                        pass
                while i < len(self.lines) and self.lines[i][0] <= now:
                    t, s = self.lines[i]
                    i += 1
                    if s.startswith("$HEHDT,"):
                        self.last_heading_deg = float(s.split(",")[1])
                    line = (self.tag(s, t) + "\r\n").encode()
                    if self.udp_on:
                        self.send_udp(line)
                    if self.tcp_on and self._cli is not None:
                        try:
                            self._cli.sendall(line)
                        except OSError:
                            self._cli.close()
                            self._cli = None
            time.sleep(0.01)

    def close(self) -> None:
        self._stop.set()
        self._th.join(2.0)
        self.tcp_down()
        self.udp.close()


def _jsonl_whole(data: bytes) -> int:
    lines = data.split(b"\n")
    assert lines[-1] == b"", "the predictions file does not end on a line boundary"
    for ln in lines[:-1]:
        json.loads(ln)
    return len(lines) - 1


class Matrix:
    def __init__(self, listener: MavListener, comp, files: dict[str, Path]) -> None:
        self.listener = listener
        self.comp = comp
        self.files = files
        self.rows: list[dict] = []

    def preds(self, t_a: float, t_b: float | None = None) -> list[float]:
        return [t for t, _ in self.listener.select(named("PREDPATH")) if t >= t_a and (t_b is None or t <= t_b)]

    def case(self, name: str, fault, duration_s: float = 0.0, after=None) -> dict:
        """Run ``fault()`` (returns a short outcome text or None), wait ``duration_s``, call
        ``after()`` (the fault ends), then wait for the next PREDPATH."""
        sizes = {k: p.stat().st_size for k, p in self.files.items() if p.is_file()}
        heads = {k: self.files[k].read_bytes() for k in sizes}
        t_a = time.monotonic()
        outcome = fault() or ""
        if duration_s:
            time.sleep(duration_s)
        if after is not None:
            outcome = (after() or outcome) or ""
        t_end = time.monotonic()
        n_during = len(self.preds(t_a, t_end))
        try:
            t_next = wait_for(lambda: (self.preds(t_end) or [None])[0], 6.0, what=f"PREDPATH after {name}")
            resumed_s = t_next - t_end
        except AssertionError:
            resumed_s = float("inf")
        lost = 0
        for k, head in heads.items():
            now = self.files[k].read_bytes()
            if now[:len(head)] != head:
                lost += 1
        row = dict(case=name, outcome=outcome, alive=self.comp.alive(), during=n_during,
                   resumed_s=resumed_s, lost_before=lost)
        self.rows.append(row)
        return row

    def table(self) -> str:
        out = [f"{'case':44s} {'alive':5s} {'preds':>5s} {'resumed':>8s} {'lost':>4s}  outcome"]
        for r in self.rows:
            res = r["resumed_s"]
            res_s = "-" if res is None else ("never" if res == float("inf") else f"{res:.2f}s")
            out.append(f"{r['case']:44s} {('yes' if r['alive'] else 'NO'):5s} {r['during']:5d} {res_s:>8s} "
                       f"{r['lost_before']:4d}  {r['outcome']}")
        return "\n".join(out)


def test_fault_matrix(tmp_path):
    need("companion")
    env = child_env(tmp_path)
    procs = Procs(tmp_path, env)
    lines = _lines()
    udp_port, tcp_port, mav_port = free_port("udp"), free_port("tcp"), free_port("udp")
    dead_udp, dead_tcp = free_port("udp"), free_port("tcp")
    udp_b = free_port("udp")
    listener = MavListener()
    listener_b = MavListener()
    files = dict(tlog=tmp_path / "a.tlog", pred=tmp_path / "a.jsonl")
    cfg = Config()
    model = tmp_path / "state" / "companion" / f"model-{vessel_identity(cfg, cfg.mavlink_in.vehicle_sysid)}.json"
    feed = None
    try:
        # user mistakes first (they only need to start and stop): one line, exit 2
        bad = tmp_path / "rate0.toml"
        bad.write_text("[prefilter]\nrate_hz = 0\n")
        user = {
            "config [prefilter] rate_hz = 0": procs.start("user_cfg", [
                need("companion"), "run", "--config", bad, "--nmea", "udpin:127.0.0.1:0", "--mavlink", ""]),
            "unwritable --predictions path": procs.start("user_pred", [
                need("companion"), "run", "--predictions", "/proc/no/such/p.jsonl", "--nmea",
                "udpin:127.0.0.1:0", "--mavlink", ""]),
        }
        comp = procs.start("companion", [
            need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{udp_port}", "--nmea", f"tcp:127.0.0.1:{tcp_port}",
            "--mavlink", f"udpin:127.0.0.1:{mav_port}", "--out", f"udpout:127.0.0.1:{listener.port}",
            "--clock", "source", "--tlog", files["tlog"], "--predictions", files["pred"],
            "--nmea-out", f"udpout:127.0.0.1:{dead_udp}", "--nmea-out", f"tcp:127.0.0.1:{dead_tcp}", "--quiet"])
        comp_b = procs.start("companion_devfull", [
            need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{udp_b}", "--mavlink", "",
            "--out", f"udpout:127.0.0.1:{listener_b.port}", "--clock", "source",
            "--tlog", "/dev/full", "--predictions", "/dev/full", "--states-csv", "/dev/full", "--quiet"],
            env=child_env(tmp_path / "b"))
        feed = Feed(lines, udp_port, tcp_port)
        # the /dev/full companion gets a copy of every UDP datagram
        orig_send = feed.send_udp

        def send_both(data: bytes) -> None:
            orig_send(data)
            try:
                feed.udp.sendto(data, ("127.0.0.1", udp_b))
            except OSError:
                pass
        feed.send_udp = send_both
        listener.wait(named("PREDPATH"), 2, 60.0, "PREDPATH from the companion")
        m = Matrix(listener, comp, files)
        mavutil = mavlink_msg_module()
        mav_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = random.Random(11)

        def send_mav(pkts):
            for p in pkts:
                mav_sock.sendto(p, ("127.0.0.1", mav_port))

        m.case("baseline (dead --nmea-out udp + tcp peers)", lambda: None, 1.0)

        def garbage_nmea():
            for _ in range(300):
                feed.send_udp(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120))))
            feed.send_udp(b"$" + b"9" * 5000 + b"\r\n")
            return "300 random datagrams + a 5 kB line"
        m.case("garbage NMEA datagrams", garbage_nmea, 0.5)

        def garbage_mav():
            send_mav(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280))) for _ in range(300))
            send_mav([b"\xfd" + bytes(rng.randrange(256) for _ in range(40)) for _ in range(100)])
            return "400 random / half-framed datagrams"
        m.case("garbage MAVLink datagrams", garbage_mav, 0.5)

        def spoof():
            mav42 = mavutil.mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
            hb = mavutil.mavlink.MAVLink_heartbeat_message(10, 3, 0, 0, 4, 3)
            send_mav(hb.pack(mav42) for _ in range(5))
            mav1 = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
            t = feed.sim_now()
            # SYSTEM_TIME first, so the burst is on the sender's clock and reaches the decoder
            st = mavutil.mavlink.MAVLink_system_time_message(int((EPOCH + t) * 1e6), int(t * 1000))
            send_mav([st.pack(mav1)])
            for k in range(50):
                a = mavutil.mavlink.MAVLink_attitude_message(int(t * 1000) + k * 10, 3.0e38 if k % 2 else float("nan"),
                                                             -1.5, 1e30, 1e30, float("inf"), -1e30)
                send_mav([a.pack(mav1)])
            return "5 HEARTBEAT sysid 42, SYSTEM_TIME, 50 absurd ATTITUDE"
        m.case("stray HEARTBEATs + spoofed ATTITUDE burst", spoof, 0.5)

        tags = ("c:inf", "c:nan", "c:-inf", "c:99999999999999", "c:1e300")

        def bad_time():
            for tag in tags:
                for s in ("$HEHDT,10.0,T*1E", "$GPRMC,000000,A,0000.0000,N,00000.0000,E,0.0,0.0,010100,,,A*69"):
                    feed.send_udp(f"\\{tag}\\{s}\r\n".encode())
                time.sleep(0.1)

        def bad_time_told():
            told = [msg.text for t, msg in listener.select(lambda x: x.get_type() == "STATUSTEXT")
                    if msg.text.startswith("TIME")]
            return f"dropped; STATUSTEXT {told[:1]}"
        m.case("TAG " + " / ".join(tags), bad_time, 0.3, bad_time_told)

        worst = []

        def truncated():
            for _ in range(20):
                feed.send_udp(b"$HEHDT,12\r\n")
                time.sleep(0.05)
                worst.append(feed.last_heading_deg)
            return None

        def truncated_after():
            pp = [msg for t, msg in listener.select(named("PREDPATH")) if t >= time.monotonic() - 1.5]
            truth = feed.last_heading_deg
            err = max((abs((msg.data[4] - truth + 180) % 360 - 180) for msg in pp), default=float("nan"))
            return f"published heading within {err:.1f} deg of the gyro"
        m.case("truncated $HEHDT,12 x20 (checksummed source)", truncated, 0.0, truncated_after)

        def cr_only():
            t = feed.sim_now()
            batch = [feed.tag(s, t) for tt, s in lines if t - 1.0 <= tt <= t][:40]
            feed.send_udp(("\r".join(batch) + "\r").encode())
            return f"{len(batch)} sentences in one datagram, CR only"
        m.case("\\r-only line endings", cr_only, 0.5)

        def flood():
            t = feed.sim_now()
            recent = [feed.tag(s, t) for tt, s in lines if t - 0.5 <= tt <= t][:20] or ["$HEHDT,10.0,T*1E"]
            t0 = time.monotonic()
            n = 0
            while n < 10000:   # 10k/s for one second, in bursts of 100
                for _ in range(100):
                    feed.send_udp((recent[n % len(recent)] + "\r\n").encode())
                    n += 1
                time.sleep(max(0.0, t0 + n / 10000.0 - time.monotonic()))
            return f"{n} datagrams in {time.monotonic() - t0:.2f} s"
        m.case("UDP flood 10k datagrams/s for 1 s", flood, 0.0)

        def nmea_tcp_drop():
            feed.tcp_down()
            return None

        def nmea_tcp_back():
            t_up = time.monotonic()
            feed.tcp_up()
            wait_for(lambda: feed.accepted_at and feed.accepted_at[-1] > t_up, 8.0, what="the companion to reconnect")
            return f"peer gone 1 s; reconnected {feed.accepted_at[-1] - t_up:.1f} s after it was back"
        m.case("NMEA TCP peer drops and comes back", nmea_tcp_drop, 1.0, nmea_tcp_back)

        def disk_full():
            soft, hard = resource.prlimit(comp.pid, resource.RLIMIT_FSIZE)
            size = min(p.stat().st_size for p in files.values())
            resource.prlimit(comp.pid, resource.RLIMIT_FSIZE, (size + 200, hard))
            disk_full.old = (soft, hard)
            return None

        def disk_back():
            resource.prlimit(comp.pid, resource.RLIMIT_FSIZE, disk_full.old)
            pat = r"(\w+) \S+: writing again \((\d+) records lost"
            try:   # both files (the predictions file retries at its next prediction)
                wait_for(lambda: len(re.findall(pat, comp.stderr())) >= 2, 8.0, what="the outputs to write again")
            except AssertionError:
                pass
            again = re.findall(pat, comp.stderr())
            return ("file-size limit below every file for 2 s (EFBIG); not written: "
                    + ", ".join(f"{k} {n}" for k, n in again))
        m.case("disk full (file-size limit), then space again", disk_full, 2.0, disk_back)

        def hup():
            before = model.stat().st_mtime_ns if model.exists() else None
            os.kill(comp.pid, signal.SIGHUP)
            wait_for(lambda: model.exists() and model.stat().st_mtime_ns != before, 5.0, what="model saved on SIGHUP")
            json.loads(model.read_text())
            return "model saved"
        m.case("SIGHUP", hup, 0.0)

        def restart_sender():
            feed.shift_s = -600.0
            return "sender clock 600 s back from now on: re-based"
        m.case("sender restarted (clock 600 s back)", restart_sender, 1.0)

        # disk full from the start: /dev/full outputs, advisory on its own listener
        n_b = len(listener_b.select(named("PREDPATH")))
        m.rows.append(dict(case="/dev/full tlog, predictions, states (2nd process)",
                           outcome=f"{n_b} PREDPATH sent while every file failed", alive=comp_b.alive(),
                           during=n_b, resumed_s=0.0 if n_b else float("inf"), lost_before=0))

        # kill -9: every file whole, the model loads
        files_before = {k: p.read_bytes() for k, p in files.items()}
        comp.kill9()
        tl = files["tlog"].read_bytes()
        n_rec, tail = tlog_records(tl)
        n_pred = _jsonl_whole(files["pred"].read_bytes())
        json.loads(model.read_text())
        lost = sum(not p.read_bytes().startswith(files_before[k][:len(files_before[k])]) for k, p in files.items())
        m.rows.append(dict(case="kill -9 (end of run)", outcome=f"tlog {n_rec} whole records (+{tail} B), "
                           f"{n_pred} JSON lines, model loads", alive=True, during=0, resumed_s=None,
                           lost_before=lost))

        for name, p in user.items():
            rc = p.wait(60)
            err = [ln for ln in p.stderr().splitlines() if ln.strip()]
            m.rows.append(dict(case=name, outcome=f"exit {rc}: {err[0] if err else ''}"[:90],
                               alive=rc == 2 and len(err) == 1, during=0, resumed_s=None, lost_before=0))
        rc_b = comp_b.terminate()
        print("\n" + m.table())
        bad_rows = [r for r in m.rows if not r["alive"] or r["lost_before"]
                    or (r["resumed_s"] is not None and r["resumed_s"] > RESUME_S)]
        assert not bad_rows, bad_rows
        assert rc_b == 0, comp_b.stderr()[-2000:]
        err_a = comp.stderr()
        assert "Traceback" not in err_a, err_a[-3000:]
        assert "write failed" in err_a and "writing again" in err_a
        assert "Traceback" not in comp_b.stderr()
    finally:
        if feed is not None:
            feed.close()
        listener.close()
        listener_b.close()
        procs.stop_all()
