"""End to end with third-party peers (docs/bridge.md): MAVProxy as the ground station between the
simulated autopilot and the companion, and gpsd as the companion's NMEA source.

MAVProxy (checked on 1.8.75): packets an ``--out`` client sends are forwarded to the master
(the autopilot) only, never to the other ``--out`` clients; a real ArduPilot does not send a
message back on the link it came from. So a companion attached to one MAVProxy output is heard
by the autopilot and logged by MAVProxy, but a ground station on another output only sees it
when it reaches MAVProxy on a *master* link: here the companion's ``--out`` goes to a second
``--master udpin:`` (with an ArduPilot autopilot, attach the companion to the autopilot's own
port, e.g. SITL SERIAL1 tcp 5762, and the autopilot's routing does the rest).

gpsd (checked on 3.22): it re-emits raw NMEA to a client that sends
``?WATCH={"enable":true,"nmea":true}``, but its packet lexer silently drops sentences whose
talker it does not know: of the bridge's talkers only GP and II pass; HE (HDT/THS/ROT), AG
(RSA/ROR), ER (RPM) and VD (VBW/VHW/VDR) vanish, and without a heading the companion makes no
prediction. The test puts a talker-rewriting relay (HE/AG/ER/VD -> II, checksums redone, as a
multiplexer with talker substitution does) in front of gpsd. The companion's NMEA client does
not speak the gpsd protocol; a tiny adapter here sends the WATCH command and forwards the
NMEA lines over UDP.
"""

from __future__ import annotations

import functools
import math
import socket
import threading
import time

import pytest

from companion.formats.predpath_decode import decode_predpath
from e2e_util import (
    MavListener,
    Procs,
    angle_diff_deg,
    child_env,
    companion_heartbeat,
    free_port,
    mavlink_msg_module,
    metres_between,
    named,
    need,
    read_jsonl,
    read_truth_csv,
    start_mavproxy,
    wait_for,
    wait_tcp_listening,
)

pytestmark = pytest.mark.timeout(240)



# --------------------------------------------------------------------------------------------
# MAVProxy
# --------------------------------------------------------------------------------------------
def test_companion_behind_mavproxy_reaches_a_ground_station_on_another_output(tmp_path):
    mavproxy = need("mavproxy.py")
    (tmp_path / "home").mkdir()
    env = child_env(tmp_path, HOME=tmp_path / "home")  # MAVProxy keeps state in ~/.mavproxy
    procs = Procs(tmp_path, env)
    listener = None
    try:
        mav_port, q_port, s_port = free_port("tcp"), free_port("udp"), free_port("udp")
        listener = MavListener()  # the ground station, on MAVProxy's second output
        procs.start("bridge", [need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "600",
                               "--realtime", "--mavlink-out", f"tcpin:127.0.0.1:{mav_port}"])
        wait_tcp_listening(mav_port)
        mp, mp_dir = start_mavproxy(procs, mavproxy, tmp_path, mav_port, s_port, (q_port, listener.port),
                                    "set flushlogs True")
        # MAVProxy is up when the vehicle's heartbeat comes out of its output
        listener.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 1, 60.0,
                      "vehicle HEARTBEAT through MAVProxy")
        pred = tmp_path / "p.jsonl"
        comp = procs.start("companion", [
            need("companion"), "run", "--no-nmea", "--mavlink", f"udpin:127.0.0.1:{q_port}",
            "--out", f"udpout:127.0.0.1:{s_port}", "--predictions", pred, "--fresh", "--quiet"])
        listener.wait(named("PREDPATH"), 3, 60.0, "PREDPATH through MAVProxy")
        listener.wait(named("ROLLMAX_P"), 3, 10.0, "ROLLMAX_P through MAVProxy")
        assert comp.terminate(15.0) == 0, comp.stderr()[-2000:]
        assert mp.alive(), mp.stdout()[-2000:]
        msgs = [m for _, m in listener.snapshot()]
        ours = [m for m in msgs if m.get_srcComponent() == 191]
        hbs = [m for m in ours if companion_heartbeat(m)]
        assert hbs and all((m.type, m.autopilot, m.get_srcSystem()) == (18, 8, 1) for m in hbs)
        paths = [decode_predpath(m) for m in ours if named("PREDPATH")(m)]
        roll = [m for m in ours if named("ROLLMAX_P")(m)]
        preds = {round(p["t"], 3): p for p in read_jsonl(pred)}
        # the companion ran on the telemetry MAVProxy relayed, and its paths arrived intact
        assert len(preds) >= 3
        for d in paths:
            p = preds[round(d.t_start_s, 3)]
            assert metres_between(d.lat_deg, d.lon_deg, p["lat"], p["lon"]) < 1.0
        print(f"through MAVProxy: {len(hbs)} HEARTBEAT 18/191, {len(paths)} PREDPATH, {len(roll)} ROLLMAX_P; "
              f"companion wrote {len(preds)} predictions")
        assert len(roll) >= 3
    finally:
        if listener is not None:
            listener.close()
        procs.stop_all()
    # MAVProxy logged what the companion sent it (its tlog, read with pymavlink)
    # ... and MAVProxy logged what the companion sent it (its own tlog, read with pymavlink)
    tlog = mp_dir / "mav.tlog"
    assert tlog.is_file() and tlog.stat().st_size > 0, "MAVProxy wrote no tlog"
    mavutil = mavlink_msg_module()
    log = mavutil.mavlink_connection(str(tlog))
    seen = set()
    while True:
        m = log.recv_match()
        if m is None:
            break
        if m.get_srcComponent() == 191:
            seen.add(m.get_type())
    print(f"MAVProxy's tlog holds from compid 191: {sorted(seen)}")
    assert {"HEARTBEAT", "DEBUG_FLOAT_ARRAY", "NAMED_VALUE_FLOAT"} <= seen


# --------------------------------------------------------------------------------------------
# gpsd
# --------------------------------------------------------------------------------------------
GPSD_TALKERS_DROPPED = {"HE", "AG", "ER", "VD"}  # gpsd 3.22's lexer rejects these


def _checksum(body: str) -> str:
    return f"{functools.reduce(lambda a, c: a ^ ord(c), body, 0):02X}"


def retalk(line: bytes) -> bytes:
    """``$HEHDT,...*hh`` -> ``$IIHDT,...*hh`` with the checksum redone, for the talkers
    gpsd drops; other lines unchanged."""
    s = line.decode("ascii", "replace").strip()
    if len(s) > 6 and s[0] == "$" and s[1:3] in GPSD_TALKERS_DROPPED and "*" in s:
        body = "II" + s[3:s.index("*")]
        return f"${body}*{_checksum(body)}\r\n".encode("ascii")
    return s.encode("ascii") + b"\r\n"


class _Thread:
    def __init__(self, target, name):
        self.stop = threading.Event()
        self.t = threading.Thread(target=target, args=(self.stop,), name=name, daemon=True)
        self.t.start()

    def join(self):
        self.stop.set()
        self.t.join(3.0)


def _relay(in_port: int, out_port: int, stats: dict):
    """UDP relay with talker rewriting: bridge -> here -> gpsd."""
    def run(stop):
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", in_port))
        rx.settimeout(0.2)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            while not stop.is_set():
                try:
                    data = rx.recv(65536)
                except TimeoutError:
                    continue
                out = b"".join(retalk(ln) for ln in data.split(b"\n") if ln.strip())
                stats["relayed"] = stats.get("relayed", 0) + 1
                tx.sendto(out, ("127.0.0.1", out_port))
        finally:
            rx.close()
            tx.close()
    return _Thread(run, "retalk-relay")


def _gpsd_adapter(gpsd_port: int, out_port: int, stats: dict):
    """gpsd client: ``?WATCH={"enable":true,"nmea":true}``, then every NMEA line it gets
    (the JSON reports skipped) forwarded as a UDP datagram to the companion."""
    def run(stop):
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s = None
        try:
            t_end = time.monotonic() + 30.0
            while s is None and not stop.is_set() and time.monotonic() < t_end:
                try:
                    s = socket.create_connection(("127.0.0.1", gpsd_port), timeout=1.0)
                except OSError:
                    time.sleep(0.1)
            if s is None:
                return
            s.sendall(b'?WATCH={"enable":true,"nmea":true}\n')
            s.settimeout(0.2)
            buf = b""
            while not stop.is_set():
                try:
                    data = s.recv(65536)
                except TimeoutError:
                    continue
                if not data:
                    return
                buf += data
                *lines, buf = buf.split(b"\n")
                for ln in lines:
                    ln = ln.strip()
                    if ln[:1] in (b"$", b"!"):
                        typ = ln[3:6].decode("ascii", "replace")
                        stats[typ] = stats.get(typ, 0) + 1
                        tx.sendto(ln + b"\r\n", ("127.0.0.1", out_port))
        finally:
            tx.close()
            if s is not None:
                s.close()
    return _Thread(run, "gpsd-adapter")


def test_gpsd_as_the_nmea_source_heading_and_position_reach_the_companion(tmp_path):
    gpsd = need("gpsd")
    env = child_env(tmp_path)
    procs = Procs(tmp_path, env)
    relay = adapter = None
    stats_relay: dict = {}
    stats_gpsd: dict = {}
    try:
        bridge_port, gpsd_in, gpsd_port, comp_port = (free_port("udp"), free_port("udp"), free_port("tcp"),
                                                     free_port("udp"))
        relay = _relay(bridge_port, gpsd_in, stats_relay)
        procs.start("gpsd", [gpsd, "-N", "-n", "-S", str(gpsd_port), f"udp://127.0.0.1:{gpsd_in}"])
        wait_tcp_listening(gpsd_port)
        adapter = _gpsd_adapter(gpsd_port, comp_port, stats_gpsd)
        pred, truth = tmp_path / "p.jsonl", tmp_path / "truth.csv"
        comp = procs.start("companion", [
            need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{comp_port}", "--mavlink", "",
            "--predictions", pred, "--fresh", "--quiet"])
        epoch = time.time()  # GPS time = wall time: gpsd sees a plausible clock
        procs.start("bridge", [need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "600",
                               "--realtime", "--start-epoch", f"{epoch:.3f}", "--truth-csv", truth,
                               "--nmea-out", f"udpout:127.0.0.1:{bridge_port}"])
        wait_for(lambda: pred.is_file() and pred.read_bytes().count(b"\n") >= 6, 60.0,
                 what="6 predictions from NMEA through gpsd")
        assert comp.terminate(15.0) == 0, comp.stderr()[-2000:]
    finally:
        for th in (adapter, relay):
            if th is not None:
                th.join()
        procs.stop_all()
    print(f"gpsd re-emitted: {dict(sorted(stats_gpsd.items()))}")
    for typ in ("HDT", "GGA", "RMC", "XDR"):
        assert stats_gpsd.get(typ, 0) > 0, f"no {typ} out of gpsd"

    # Every prediction starts on the true track, with the true heading there, at the true time.
    rows = read_truth_csv(truth)
    preds = read_jsonl(pred)
    worst_m = worst_deg = worst_s = 0.0
    ts = [r["t_s"] for r in rows]
    for p in preds:
        k = min(range(len(rows)), key=lambda i: metres_between(p["lat"], p["lon"], rows[i]["lat_deg"],
                                                               rows[i]["lon_deg"]))
        r = rows[k]
        worst_m = max(worst_m, metres_between(p["lat"], p["lon"], r["lat_deg"], r["lon_deg"]))
        worst_deg = max(worst_deg, angle_diff_deg(p["heading_deg"], math.degrees(r["psi_rad"]) % 360.0))
        worst_s = max(worst_s, abs(p["t"] - (epoch + ts[k])))
    print(f"{len(preds)} predictions via gpsd: start within {worst_m:.1f} m of the true track, heading "
          f"within {worst_deg:.2f} deg of the truth there, time within {worst_s:.2f} s")
    assert worst_m < 15.0 and worst_deg < 3.0 and worst_s < 3.0
