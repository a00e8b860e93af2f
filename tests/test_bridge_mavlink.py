"""The ArduPilot Rover emulation: messages decode with pymavlink and match the truth; rate
requests are honoured; RC_CHANNELS_OVERRIDE steers the ship; the tlog reads in mavlogdump."""

import argparse
import math
import subprocess
import sys
from pathlib import Path

import pytest

from companion.core.mav import make_mav, mavlink
from sim_bridge.io.bridge import Bridge, add_bridge_arguments, run_bridge
from sim_bridge.io.rover_mavlink import RoverEmulator, pwm_to_rudder_rad, rudder_rad_to_pwm
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

GCS = make_mav(255, 190)


def _decode(packets):
    dec = make_mav(255, 190)
    out = []
    for p in packets:
        msgs = dec.parse_buffer(p)
        assert msgs and len(msgs) == 1, p
        out.append(msgs[0])
    return out


def _run(b, seconds):
    res = []
    for _ in range(int(round(seconds / b.sim.h))):
        outs = b.step()
        res += [(b.sim.truth, m) for m in _decode([o.data for o in outs if o.channel == "mavlink"])]
    return res


def test_messages_match_truth_at_default_1hz():
    sim = Simulator(SimConfig(step_s=0.1, current_set_deg=290, current_drift_kn=1.5), get_scenario("zigzag20"))
    b = Bridge(sim, rover=RoverEmulator())
    res = _run(b, 30.0)
    by = {}
    for s, m in res:
        by.setdefault(m.get_type(), []).append((s, m))
        assert m.get_srcSystem() == 1 and m.get_srcComponent() == 1
        assert m.get_msgbuf()[0] == 0xFD  # MAVLink 2 frame
        t = m.get_type()
        if t == "HEARTBEAT":
            assert m.type == mavlink.MAV_TYPE_SURFACE_BOAT and m.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        elif t == "ATTITUDE":
            assert m.roll == pytest.approx(s.phi_rad, abs=1e-6)
            assert math.cos(m.yaw - s.psi_rad) == pytest.approx(1.0, abs=1e-9) and -math.pi <= m.yaw < math.pi
            assert m.rollspeed == pytest.approx(s.p_radps, abs=1e-6)
            assert m.yawspeed == pytest.approx(s.r_radps, abs=1e-6)
            assert m.time_boot_ms == round(s.t_s * 1000)
        elif t == "GLOBAL_POSITION_INT":
            assert abs(m.lat - s.lat_deg * 1e7) <= 0.5 and abs(m.lon - s.lon_deg * 1e7) <= 0.5
            assert abs(m.vx - s.vn_mps * 100) <= 0.5 and abs(m.vy - s.ve_mps * 100) <= 0.5
            assert abs(((m.hdg / 100 - math.degrees(s.psi_rad)) + 180) % 360 - 180) <= 0.006
        elif t == "GPS_RAW_INT":
            assert m.fix_type == 3 and abs(m.vel - math.hypot(s.vn_mps, s.ve_mps) * 100) <= 0.5
        elif t == "VFR_HUD":
            assert m.groundspeed == pytest.approx(math.hypot(s.vn_mps, s.ve_mps), abs=1e-5)
        elif t == "SERVO_OUTPUT_RAW":
            assert abs(pwm_to_rudder_rad(m.servo1_raw) - s.delta_c_rad) <= math.radians(20) / 500 / 2 + 1e-9
            assert m.servo3_raw == round(1500 + 500 * s.n_c_rpm / 160)
        elif t == "RPM":
            assert m.rpm1 == pytest.approx(s.n_rpm, rel=1e-6)
        elif t == "SYSTEM_TIME":
            assert m.time_unix_usec == round((1700000000.0 + s.t_s) * 1e6)
    for n in ("HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "GPS_RAW_INT", "ATTITUDE",
              "GLOBAL_POSITION_INT", "VFR_HUD", "SERVO_OUTPUT_RAW", "RPM"):
        assert abs(len(by[n]) - 30) <= 1, n  # 1 Hz like Rover's defaults (+ the one at start)


def test_set_message_interval_and_request_data_stream():
    sim = Simulator(SimConfig(step_s=0.1))
    b = Bridge(sim, rover=RoverEmulator())
    cmd = GCS.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  mavlink.MAVLINK_MSG_ID_ATTITUDE, 200000, 0, 0, 0, 0, 0)
    acks = _decode([o.data for o in b.feed_mavlink(cmd.pack(GCS))])
    assert acks[0].get_type() == "COMMAND_ACK" and acks[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert acks[0].command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    bad = GCS.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 99999, 1000, 0, 0, 0, 0, 0)
    assert _decode([o.data for o in b.feed_mavlink(bad.pack(GCS))])[0].result == mavlink.MAV_RESULT_DENIED
    rds = GCS.request_data_stream_encode(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 10, 1)
    b.feed_mavlink(rds.pack(GCS))
    res = _run(b, 10.0)
    n = {}
    for _, m in res:
        n[m.get_type()] = n.get(m.get_type(), 0) + 1
    assert abs(n["ATTITUDE"] - 50) <= 1 and abs(n["GLOBAL_POSITION_INT"] - 100) <= 1
    assert abs(n["VFR_HUD"] - 10) <= 1
    stop = GCS.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   mavlink.MAVLINK_MSG_ID_VFR_HUD, -1, 0, 0, 0, 0, 0)
    b.feed_mavlink(stop.pack(GCS))
    assert not any(m.get_type() == "VFR_HUD" for _, m in _run(b, 5.0))


def test_rc_override_steers_the_ship_and_lapses_after_3s():
    sim = Simulator(SimConfig(step_s=0.1), get_scenario("straight"))
    b = Bridge(sim, rover=RoverEmulator())
    pwm = rudder_rad_to_pwm(math.radians(10.0))
    assert pwm == 1750
    for k in range(300):  # 30 s, re-sent at 2 Hz as a GCS does
        if k % 5 == 0:
            ov = GCS.rc_channels_override_encode(1, 1, pwm, 0, 65535, 0, 0, 0, 0, 0)
            b.feed_mavlink(ov.pack(GCS))
        b.step()
    s = sim.truth
    assert s.delta_c_rad == pytest.approx(math.radians(10.0))
    assert s.delta_rad == pytest.approx(math.radians(10.0), abs=1e-3)  # servo got there
    assert s.r_radps > 0.002  # turning to starboard
    for _ in range(40):  # stop sending: override lapses after RC_OVERRIDE_TIME = 3 s
        b.step()
    assert sim.truth.delta_c_rad == pytest.approx(0.0, abs=1e-9)
    mc = GCS.manual_control_encode(1, 0, -500, 800, 0, 0)
    b.feed_mavlink(mc.pack(GCS))
    b.step()
    assert sim.truth.delta_c_rad == pytest.approx(-math.radians(10.0))
    assert sim.truth.n_c_rpm == pytest.approx(128.0)


def test_tlog_reads_back_with_mavlogdump(tmp_path):
    p = argparse.ArgumentParser()
    add_bridge_arguments(p)
    path = tmp_path / "bridge.tlog"
    args = p.parse_args(["--tlog", str(path), "--fast", "--start-epoch", "1650000000",
                         "--mavlink-rate", "5"])
    args.duration_s = 20.0
    sim = Simulator(SimConfig(step_s=0.1), get_scenario("turn20"))
    assert run_bridge(sim, args) == 0
    tool = Path(sys.executable).with_name("mavlogdump.py")
    r = subprocess.run([sys.executable, str(tool), "--types", "ATTITUDE,HEARTBEAT", str(path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if "ATTITUDE" in ln]
    hb = [ln for ln in r.stdout.splitlines() if "HEARTBEAT" in ln]
    assert abs(len(lines) - 100) <= 1 and abs(len(hb) - 100) <= 1
    assert "2022-04-15" in lines[0] and "type : 11, autopilot : 3" in hb[0]
    # values from the file agree with an independent re-run of the same simulation
    ref = Simulator(SimConfig(step_s=0.1), get_scenario("turn20"))
    truth = [ref.step() for _ in range(200)]
    last_roll = float(lines[-1].split("roll :")[1].split(",")[0])
    assert last_roll == pytest.approx(truth[-1].phi_rad, abs=1e-6)
