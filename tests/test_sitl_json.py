"""ArduPilot SITL JSON physics: a fake SITL sends real-format servo packets over UDP."""

import json
import math
import socket
import struct
import threading

import pytest

from sim_bridge.io.sitl_json import SitlJsonPhysics, parse_servo_packet, serve, state_json
from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

PKT = struct.Struct("<HHI16H")


def _make():
    return Simulator(SimConfig(step_s=0.02), get_scenario("straight"))


def _pkt(count, pwm1=1500, pwm3=1500 + int(500 * 66.8523219694 / 160), rate=50, magic=18458):
    pwm = [0] * 16
    pwm[0], pwm[2] = pwm1, pwm3
    return PKT.pack(magic, rate, count, *pwm)


def test_fake_sitl_exchange_over_udp():
    core = SitlJsonPhysics(_make, hold_s=0.0)
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    th = threading.Thread(target=serve, kwargs=dict(core=core, max_frames=1500, idle_timeout_s=5.0, sock=srv))
    th.start()
    sitl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sitl.settimeout(2.0)
    try:
        replies = []
        for k in range(1500):  # 30 s at 50 Hz, full starboard helm (servo1 2000 = +20 deg)
            sitl.sendto(_pkt(k + 1, pwm1=2000), ("127.0.0.1", port))
            d = sitl.recv(4096)
            replies.append(d)
        th.join(timeout=10)
    finally:
        sitl.close()
    txt = replies[-1].decode()
    assert txt.startswith("\n") and txt.endswith("\n") and " " not in txt
    assert txt.index('"velocity"') < txt.index('"attitude"') or '"velocity_' not in txt
    j = json.loads(txt)
    assert j["timestamp"] == pytest.approx(30.0)
    # against an independent run of the same ship with the same order held
    ref = _make()
    ref.set_helm(delta_c_rad=math.radians(20.0), n_c_rpm=(1500 + int(500 * 66.8523219694 / 160) - 1500) / 500 * 160)
    for _ in range(1500):
        s = ref.step()
    assert j["position"][0] == pytest.approx(s.north_m, abs=1e-5)
    assert j["position"][1] == pytest.approx(s.east_m, abs=1e-5)
    assert j["velocity"][:2] == pytest.approx([s.vn_mps, s.ve_mps], abs=1e-5)
    assert j["attitude"][0] == pytest.approx(s.phi_rad, abs=1e-6)
    assert j["imu"]["gyro"][2] == pytest.approx(s.r_radps, abs=1e-6) and s.r_radps > 0
    assert sorted(j) == ["attitude", "imu", "position", "timestamp", "velocity"]
    ts = [json.loads(r)["timestamp"] for r in replies]
    assert all(b - a == pytest.approx(0.02) for a, b in zip(ts, ts[1:]))


def test_duplicates_reset_hold_and_bad_packets():
    core = SitlJsonPhysics(_make, hold_s=1.0)
    r1 = core.handle(_pkt(1))
    assert core.handle(_pkt(1)) == r1 and core.duplicates == 1
    j = json.loads(r1)
    # held at rest: level, still -> specific force (0, 0, -g)
    assert j["velocity"] == [0.0, 0.0, 0.0]
    assert j["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -9.80665], abs=1e-6)
    for k in range(2, 200):
        r = core.handle(_pkt(k))
    assert json.loads(r)["velocity"][0] > 6.0  # released after 1 s: sailing at ~7 m/s
    assert core.handle(_pkt(5)) is not None and core.resets == 1
    assert json.loads(core.handle(_pkt(6)))["timestamp"] == pytest.approx(0.04)
    assert core.handle(b"\x00" * 40) is None and core.handle(b"short") is None
    assert core.bad_packets == 2


def test_32_channel_packet_and_nan_free_json():
    pwm = [1500] * 32
    d = struct.pack("<HHI32H", 29569, 1200, 7, *pwm)
    p = parse_servo_packet(d)
    assert p.frame_rate_hz == 1200 and p.frame_count == 7 and len(p.pwm) == 32
    s = _make().truth
    import dataclasses
    txt = state_json(1.0, dataclasses.replace(s, udot_mps2=math.nan)).decode()
    assert "NaN" not in txt and "Infinity" not in txt
