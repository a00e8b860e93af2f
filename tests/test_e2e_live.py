"""End to end with the real programs (docs/bridge.md).

``sim-bridge`` in its own process streams NMEA 0183 over UDP *and* over a serial line (a socat
pty pair) and speaks MAVLink 2 as an ArduPilot Rover on TCP (``tcpin``, as SITL's SERIAL1);
``companion run`` (a subprocess) reads all three and sends its advisory messages to a
pymavlink client on its ``--out udpout:`` port. Judged against independent references: the
pymavlink decoding of what arrived, the predictions file, ``mavlogdump.py`` on the tlog, and
``companion replay`` of that tlog.

Also: kill -9 in the middle (warm start from the saved model, tlog and predictions readable)
and an autopilot link that drops while NMEA keeps coming (the loop must not stall).
"""

from __future__ import annotations

import hashlib
import json
import statistics
import subprocess
import time

import pytest

from companion.app.config import Config, vessel_identity
from companion.formats.predpath_decode import decode_named_float, decode_predpath
from e2e_util import (
    MavListener,
    Procs,
    child_env,
    companion_heartbeat,
    free_port,
    mavlink_msg_module,
    mavlogdump_types,
    metres_between,
    named,
    need,
    read_jsonl,
    socat_pty_pair,
    tlog_records,
    wait_for,
    wait_tcp_listening,
)

pytestmark = pytest.mark.timeout(240)



# --------------------------------------------------------------------------------------------
# 1 + 4: one live session (bridge -> UDP + serial pty + TCP -> companion -> pymavlink client)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def live(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("e2e_live")
    env = child_env(tmp)
    procs = Procs(tmp, env)
    listener = None
    try:
        _, pty_bridge, pty_companion = socat_pty_pair(procs)
        nmea_port, mav_port = free_port("udp"), free_port("tcp")
        listener = MavListener()
        files = {k: tmp / v for k, v in dict(tlog="companion.tlog", pred="predictions.jsonl",
                                             truth="truth.csv").items()}
        t0 = time.monotonic()
        comp = procs.start("companion", [
            need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{nmea_port}",
            "--nmea", f"serial:{pty_companion}:4800", "--mavlink", f"tcp:127.0.0.1:{mav_port}",
            "--out", f"udpout:127.0.0.1:{listener.port}", "--tlog", files["tlog"],
            "--predictions", files["pred"], "--fresh", "--quiet"])
        bridge = procs.start("bridge", [
            need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "600", "--realtime",
            "--nmea-out", f"udpout:127.0.0.1:{nmea_port}", "--nmea-out", f"serial:{pty_bridge}:4800",
            "--mavlink-out", f"tcpin:127.0.0.1:{mav_port}", "--truth-csv", files["truth"]])
        # Within 60 s the first PREDPATH, then about ten seconds of them to measure the rate.
        listener.wait(named("PREDPATH"), 1, 60.0, "PREDPATH from the companion")
        t_first = time.monotonic() - t0
        listener.wait(named("PREDPATH"), 11, 40.0, "PREDPATH from the companion")
        assert comp.alive() and bridge.alive(), comp.stderr()[-2000:]
        rc = comp.terminate(timeout_s=15.0)  # SIGTERM: graceful shutdown, files flushed
        time.sleep(0.3)  # the last datagrams
        msgs = listener.snapshot()
        yield dict(tmp=tmp, files=files, msgs=msgs, rc=rc, t_first=t_first, env=env,
                   stderr=comp.stderr())
    finally:
        if listener is not None:
            listener.close()
        procs.stop_all()


def test_live_companion_messages_arrive_at_1hz_and_decode_to_the_predictions_file(live):
    assert live["rc"] == 0, live["stderr"][-2000:]
    assert "Traceback" not in live["stderr"]
    msgs = live["msgs"]
    assert live["t_first"] < 60.0

    hbs = [(t, m) for t, m in msgs if companion_heartbeat(m)]
    assert hbs, "no companion HEARTBEAT"
    for _, m in hbs:
        assert (m.type, m.autopilot) == (18, 8)                       # ONBOARD_CONTROLLER, INVALID
        assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 191)  # the vehicle's sysid 1
    vehicle = [m for _, m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
    assert not vehicle, "the companion must not forward the autopilot's own heartbeats"
    # the rate requests (COMMAND_LONG SET_MESSAGE_INTERVAL) go to the autopilot only (the tlog
    # holds them: see the replay test), never to a ground station on --out
    assert not [m for _, m in msgs if m.get_type() == "COMMAND_LONG"]

    def wall_rate(items):
        ts = [t for t, _ in items]
        return (len(ts) - 1) / (ts[-1] - ts[0])

    pp = [(t, m) for t, m in msgs if named("PREDPATH")(m)]
    rp = [(t, m) for t, m in msgs if named("ROLLMAX_P")(m)]
    rs = [(t, m) for t, m in msgs if named("ROLLMAX_S")(m)]
    rates = {k: wall_rate(v) for k, v in dict(heartbeat=hbs, predpath=pp, rollmax_p=rp, rollmax_s=rs).items()}
    print(f"first PREDPATH after {live['t_first']:.1f} s; wall rates (Hz): "
          + ", ".join(f"{k} {v:.2f}" for k, v in rates.items()))
    for k, v in rates.items():
        assert 0.7 < v < 1.3, (k, v)
    spacing = statistics.median(b.time_usec - a.time_usec for (_, a), (_, b) in zip(pp, pp[1:])) * 1e-6
    assert abs(spacing - 1.0) < 0.05  # 1 Hz in the input's time base too
    assert abs(len(rp) - len(pp)) <= 1 and abs(len(rs) - len(pp)) <= 1

    # Decoded PREDPATH (companion.formats.predpath_decode) against the predictions file, within 1 m.
    preds = {round(p["t"], 3): p for p in read_jsonl(live["files"]["pred"])}
    worst_m = 0.0
    n_points = 0
    order = [m for _, m in msgs]
    for _, m in pp:
        d = decode_predpath(m)
        p = preds.get(round(d.t_start_s, 3))
        assert p is not None, f"PREDPATH at t={d.t_start_s:.3f} not in the predictions file"
        worst_m = max(worst_m, metres_between(d.lat_deg, d.lon_deg, p["lat"], p["lon"]))
        by_offset = {round(q[0], 3): q for q in p["path"]}
        assert d.version == 2 and len(d.points) == 7 and d.horizon_s == p["horizon_s"]
        offsets = [round(q[0], 3) for q in p["path"]]
        for k, (t_off, lat, lon, hdg) in enumerate(d.points[1:], start=1):
            q = by_offset[round(t_off, 3)]
            worst_m = max(worst_m, metres_between(lat, lon, q[1], q[2]))
            assert abs((hdg - q[3] + 180) % 360 - 180) < 0.01
            if p["cross_hw_m"]:    # the corridor (layout 2) as in the file; null = unbounded
                hw = p["cross_hw_m"][offsets.index(round(t_off, 3))]
                assert (hw is None and not d.cross_hw_m[k] < 1e30) or abs(d.cross_hw_m[k] - hw) < 1e-2 * max(1, hw)
            n_points += 1
        assert abs(d.max_roll_port_deg - p["max_roll_port_deg"]) < 1e-3
        assert abs(d.max_roll_stbd_deg - p["max_roll_stbd_deg"]) < 1e-3
        # the ROLLMAX_P / _S that follow this PREDPATH carry the same maxima
        i = next(k for k, x in enumerate(order) if x is m)
        after = {decode_named_float(x)[0]: decode_named_float(x)[1] for x in order[i + 1:i + 7]
                 if x.get_type() == "NAMED_VALUE_FLOAT" and decode_named_float(x)}
        if "ROLLMAX_P" in after:
            assert abs(after["ROLLMAX_P"] - p["max_roll_port_deg"]) < 1e-3
            assert abs(after["ROLLMAX_S"] - p["max_roll_stbd_deg"]) < 1e-3
    print(f"{len(pp)} PREDPATH, {n_points} points: worst distance to the predictions file {worst_m * 1000:.2f} mm")
    assert worst_m < 1.0


def test_live_session_used_all_three_links(live):
    """The tlog (read with pymavlink's own tlog reader) holds NMEA lines from both NMEA links
    (TUNNEL target_component = source index: 0 = UDP, 1 = serial pty) and the autopilot's
    MAVLink, and the predictions came from states that had heading and position."""
    mavutil = mavlink_msg_module()
    log = mavutil.mavlink_connection(str(live["files"]["tlog"]))
    per_source: dict[int, int] = {}
    vehicle = 0
    while True:
        m = log.recv_match()
        if m is None:
            break
        if m.get_type() == "TUNNEL" and m.payload_type == 32800:
            per_source[m.target_component] = per_source.get(m.target_component, 0) + 1
        elif m.get_srcComponent() == 1:
            vehicle += 1
    print(f"tlog: NMEA lines per source {per_source}, {vehicle} autopilot messages")
    assert per_source.get(0, 0) > 100 and per_source.get(1, 0) > 100
    assert vehicle > 50
    preds = read_jsonl(live["files"]["pred"])
    assert len(preds) >= 11 and all(p["inputs_valid"] for p in preds[-5:])


def test_replay_of_the_live_tlog_gives_the_same_predictions_bit_for_bit(live):
    tmp, files = live["tmp"], live["files"]
    out = tmp / "replayed.jsonl"
    r = subprocess.run([need("companion"), "replay", str(files["tlog"]), "--predictions", str(out), "--quiet"],
                       capture_output=True, timeout=120, env=live["env"])
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    live_bytes, replay_bytes = files["pred"].read_bytes(), out.read_bytes()
    n = live_bytes.count(b"\n")
    assert n >= 11
    assert replay_bytes == live_bytes, "replay differs from the live predictions"

    rc, counts, err = mavlogdump_types(files["tlog"])
    print(f"mavlogdump: exit {rc}, {sum(counts.values())} messages: {dict(sorted(counts.items()))}")
    assert rc == 0, err[-1000:]
    assert counts.get("DEBUG_FLOAT_ARRAY") == n       # one PREDPATH per prediction line
    assert counts.get("NAMED_VALUE_FLOAT") == 6 * n   # ROLLMAX_P/S, CUR_SET/DRIFT/MODE, MODEL_ST
    for typ in ("TUNNEL", "HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "COMMAND_LONG"):
        assert counts.get(typ, 0) > 0, typ


# --------------------------------------------------------------------------------------------
# 5: kill -9 in the middle
# --------------------------------------------------------------------------------------------
def test_kill_9_then_restart_warm_starts_and_the_files_stay_readable(tmp_path):
    env = child_env(tmp_path)
    procs = Procs(tmp_path, env)
    model = tmp_path / "state" / "companion" / f"model-{vessel_identity(Config())}.json"
    try:
        nmea_port, mav_port = free_port("udp"), free_port("tcp")
        procs.start("bridge", [
            need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "3000", "--speedup", "4",
            "--nmea-out", f"udpout:127.0.0.1:{nmea_port}", "--nmea-out-tags",
            "--mavlink-out", f"tcpin:127.0.0.1:{mav_port}"])
        wait_tcp_listening(mav_port)
        base = [need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{nmea_port}",
                "--mavlink", f"tcp:127.0.0.1:{mav_port}", "--clock", "source", "--quiet"]

        # A: a clean run leaves the identified model behind.
        a = procs.start("companion_a", base + ["--fresh", "--duration", "8",
                                               "--predictions", tmp_path / "a.jsonl"])
        assert a.wait(40) == 0, a.stderr()[-2000:]
        assert model.is_file() and "model saved to" in a.stderr()
        saved = model.read_bytes()
        json.loads(saved)

        # B: warm start, killed with SIGKILL while predictions flow.
        b_tlog, b_pred = tmp_path / "b.tlog", tmp_path / "b.jsonl"
        b = procs.start("companion_b", base + ["--tlog", b_tlog, "--predictions", b_pred])
        # 9 lines: the 9th prediction's PREDPATH may not be in the tlog yet at the kill (the
        # predictions line is written first), the 8th's is, a second earlier
        wait_for(lambda: b_pred.is_file() and b_pred.read_bytes().count(b"\n") >= 9, 40,
                 what="9 predictions from run B")
        digest = hashlib.sha256(saved).hexdigest()[:16]
        assert f"warm start from {model} (sha256 {digest})" in b.stderr()
        assert "does not fit" not in b.stderr()
        assert b.kill9() == -9

        # The tlog is readable up to its last record, by mavlogdump and by a framing walk.
        n_rec, tail = tlog_records(b_tlog.read_bytes())
        rc, counts, err = mavlogdump_types(b_tlog)
        total = sum(counts.values())
        print(f"after kill -9: tlog {n_rec} complete records (+{tail} trailing bytes), mavlogdump exit {rc} "
              f"reads {total}: {dict(sorted(counts.items()))}")
        assert rc == 0, err[-1000:]
        assert total > 0 and total == n_rec
        assert counts.get("DEBUG_FLOAT_ARRAY", 0) >= 8
        preds = read_jsonl(b_pred, allow_partial_last=True)  # every line valid but perhaps the last
        assert len(preds) >= 8
        # The model file is whole (written by rename, never in place).
        after_kill = model.read_bytes()
        json.loads(after_kill)

        # C: the restart warm-starts from exactly those bytes, and they load unchanged.
        c = procs.start("companion_c", base + ["--duration", "2"])
        assert c.wait(30) == 0, c.stderr()[-2000:]
        digest_c = hashlib.sha256(after_kill).hexdigest()[:16]
        assert f"warm start from {model} (sha256 {digest_c})" in c.stderr()
        assert "does not fit" not in c.stderr() and "unreadable" not in c.stderr()
        from companion.engine.pipeline import Pipeline
        state = json.loads(after_kill)
        pipe = Pipeline(Config(), state)
        loaded = pipe.ident.to_dict()
        assert pipe.warm_started and state["lateral"] and state["n_updates"] > 0
        # the estimators (theta, P, noise terms, update counts) exactly as saved; the
        # identifier's clock and the config (this run's config wins) are not carried over
        for key in ("lateral", "surge", "n_updates"):
            assert loaded.get(key) == state.get(key), key
    finally:
        procs.stop_all()


# --------------------------------------------------------------------------------------------
# The autopilot link drops and comes back; NMEA keeps coming: processing must not stall
# --------------------------------------------------------------------------------------------
def test_a_dropped_autopilot_link_neither_stalls_the_nmea_nor_stays_down(tmp_path):
    """pymavlink's TCP client reconnects inside ``write`` (1 s sleeps); before app.py sent
    from its own threads, the loop stalled on every heartbeat once the autopilot had gone:
    4 predictions in 15 s instead of 14. The autopilot restarting on the same port is
    picked up again by itself (links that drop come back)."""
    env = child_env(tmp_path)
    procs = Procs(tmp_path, env)
    try:
        nmea_port, mav_port = free_port("udp"), free_port("tcp")
        procs.start("bridge_nmea", [need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "600",
                                    "--realtime", "--nmea-out", f"udpout:127.0.0.1:{nmea_port}"])
        mav_cmd = [need("sim-bridge"), "run", "--scenario", "zigzag20", "--realtime",
                   "--mavlink-out", f"tcpin:127.0.0.1:{mav_port}", "--duration"]
        mav1 = procs.start("bridge_mav1", mav_cmd + ["3"])
        wait_tcp_listening(mav_port)
        pred, tlog = tmp_path / "p.jsonl", tmp_path / "c.tlog"
        t0 = time.monotonic()
        c = procs.start("companion", [need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{nmea_port}",
                                      "--mavlink", f"tcp:127.0.0.1:{mav_port}", "--predictions", pred,
                                      "--tlog", tlog, "--duration", "14", "--fresh", "--quiet"])
        mav1.wait(20)  # the autopilot goes away after 3 s ...
        time.sleep(2.0)
        t_back = time.time()
        procs.start("bridge_mav2", mav_cmd + ["600"])  # ... and is back on the same port 2 s later
        assert c.wait(40) == 0, c.stderr()[-2000:]
        wall = time.monotonic() - t0
        ts = [p["t"] for p in read_jsonl(pred)]
        gaps = [b - a for a, b in zip(ts, ts[1:])]
        mavutil = mavlink_msg_module()
        log = mavutil.mavlink_connection(str(tlog))
        after = 0
        while True:
            m = log.recv_match()
            if m is None:
                break
            if m.get_srcComponent() == 1 and m._timestamp > t_back:
                after += 1
        print(f"{len(ts)} predictions in a 14 s run ({wall:.1f} s wall), largest gap {max(gaps):.2f} s; "
              f"{after} autopilot messages after it came back")
        assert len(ts) >= 11 and max(gaps) < 2.5
        assert wall < 14 + 10
        assert after > 10, "the companion did not reconnect to the restarted autopilot"
    finally:
        procs.stop_all()
