"""The fleet against its published sources (docs/simulator.md "Fleet"): the KVLCC2 MMG model
against Yasukawa & Yoshimura (2015), the Otter USV against the design figures of MSS otter.m,
Froude scaling against the unscaled ship (nondimensional trajectories identical), and every
output working for every ship."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from sim_bridge.cli import main
from sim_bridge.sim.manoeuvres import Schedule, TurningCircle, ZigZag, get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator


def _run(ship, scenario, units, **kw):
    sim = Simulator(SimConfig(ship=ship, **kw), scenario)
    return sim, sim.run(units * sim.ship.time_s)


def _overshoots(samples, a_deg):
    """First and second zig-zag overshoot (deg) from the heading record."""
    psi = np.degrees([s.psi_rad for s in samples])
    dc = np.array([s.delta_c_rad for s in samples])
    s1 = int(np.argmax(dc < 0))
    s2 = s1 + int(np.argmax(dc[s1:] > 0))
    s3 = s2 + int(np.argmax(dc[s2:] < 0))
    return psi[s1:s2].max() - a_deg, -psi[s2:s3].min() - a_deg


def test_kvlcc2_turning_circle_against_the_paper():
    """35 deg stbd turn (paper: advance ~3.1 L, tactical diameter ~3.1-3.3 L; speed about
    halves in the hard-over turn)."""
    sim, out = _run("kvlcc2", TurningCircle(35.0), 40.0)
    L, U0 = sim.ship.length_m, sim.ship.u0_mps
    psi = np.array([s.psi_rad for s in out])
    i90, i180 = int(np.argmax(psi >= math.pi / 2)), int(np.argmax(psi >= math.pi))
    advance, tactical = out[i90].north_m / L, out[i180].east_m / L
    speed_ratio = out[-1].U_mps / U0
    print(f"KVLCC2 35 deg: advance {advance:.2f} L, tactical diameter {tactical:.2f} L, "
          f"steady speed {speed_ratio:.2f} U0")
    assert abs(advance - 3.1) < 0.25
    assert 2.9 < tactical < 3.5
    assert 0.3 < speed_ratio < 0.6
    assert all(s.phi_rad == 0.0 for s in out)        # 3-DOF: no roll equation


def test_kvlcc2_zigzag_overshoots():
    """10/10 and 20/20 zig-zag first/second overshoots. The paper's stated figures are ~8 deg
    (10/10 first) and 13-15 deg (20/20); ours are 5.0 / 14.0 and 10.7 / 15.9 deg (table 5
    coefficients, self-propulsion shaft speed at 15.5 kn): asserted within 3.5 deg."""
    res = {}
    for a in (10.0, 20.0):
        _, out = _run("kvlcc2", ZigZag(a, a), 30.0)
        res[a] = _overshoots(out, a)
    print("KVLCC2 overshoots (1st, 2nd): " + ", ".join(f"{a:g}/{a:g}: {o1:.1f}, {o2:.1f} deg"
                                                      for a, (o1, o2) in res.items()))
    assert abs(res[10.0][0] - 8.0) < 3.5
    assert 11.0 < res[10.0][1] < 22.0
    assert abs(res[20.0][0] - 14.0) < 3.5
    assert res[20.0][0] > res[10.0][0]


def test_kvlcc2_holds_service_speed_straight():
    sim, out = _run("kvlcc2", Schedule([(0.0, 0.0, None)]), 10.0)
    assert abs(out[-1].u_mps - 15.5 * 1852 / 3600) < 1e-6
    assert out[-1].n_rpm == pytest.approx(sim.n0_rpm)


def test_otter_design_figures():
    """otter.m data: 6 kn top speed at full thrust, trim -7.5 deg (13.5 cm lower aft) with
    the 280 N m ballast moment, yaw time constant ~1 s; port propeller faster = starboard
    turn; per-shaft rpm, no rudder."""
    from sim_bridge.ships import otter as ot
    spec_nmax = ot.N_MAX_RPM
    sim = Simulator(SimConfig(ship="otter"), Schedule([(0.0, 0.0, None)]))
    sim.run(30.0)
    theta = math.degrees(sim.state[15])        # settled trim at the service speed
    assert theta == pytest.approx(-7.5, abs=0.2)
    sim = Simulator(SimConfig(ship="otter", n0_rpm=spec_nmax), Schedule([(0.0, 0.0, None)]))
    out = sim.run(40.0)
    assert out[-1].u_mps == pytest.approx(6 * 0.5144, rel=0.005)
    # small steering step at U0: yaw-rate time constant from the 63 % point
    sim = Simulator(SimConfig(ship="otter"), TurningCircle(2.0))
    out = sim.run(10.0)
    r = np.array([s.r_radps for s in out])
    t63 = out[int(np.argmax(r >= 0.632 * r[-1]))].t_s
    print(f"Otter: top speed {6 * 0.5144:.3f} m/s, trim {theta:.2f} deg, yaw 63 % at {t63:.2f} s")
    assert 0.5 < t63 < 2.0 and r[-1] > 0
    assert out[-1].n2_rpm > out[-1].n_rpm        # port (shaft 2) faster in a starboard turn
    assert math.isnan(out[-1].delta_rad)


@pytest.mark.parametrize("ship,scen", [("containership", "zigzag20"), ("kvlcc2", "turn35_pullout"),
                                       ("otter", "zigzag10")])
def test_froude_scaling_keeps_the_nondimensional_trajectory(ship, scen):
    """1:50 model vs the ship: positions / L, heading, roll, u / U0, n / n0 at equal t U0 / L
    identical to rounding (the scaling acts on the equations, same integrator)."""
    s = 1.0 / 50.0
    full = Simulator(SimConfig(ship=ship), get_scenario(scen, Simulator(SimConfig(ship=ship)).ship.time_s))
    model = Simulator(SimConfig(ship=ship, scale=s), get_scenario(scen, full.ship.time_s * math.sqrt(s)))
    assert model.ship.length_m == pytest.approx(full.ship.length_m * s)
    assert model.h == pytest.approx(full.h * math.sqrt(s))
    n = int(round(12.0 * full.ship.time_s / full.h))
    a, b = full.run(n * full.h), model.run(n * model.h)
    La, Lb = full.ship.length_m, model.ship.length_m
    for x, y in ((a[-1], b[-1]), (a[n // 2], b[n // 2])):
        assert y.t_s * model.ship.u0_mps / Lb == pytest.approx(x.t_s * full.ship.u0_mps / La, rel=1e-9)
        assert y.north_m / Lb == pytest.approx(x.north_m / La, abs=1e-9)
        assert y.east_m / Lb == pytest.approx(x.east_m / La, abs=1e-9)
        assert y.psi_rad == pytest.approx(x.psi_rad, abs=1e-9)
        assert y.phi_rad == pytest.approx(x.phi_rad, abs=1e-9)
        assert y.u_mps / model.ship.u0_mps == pytest.approx(x.u_mps / full.ship.u0_mps, rel=1e-9)
        assert y.n_rpm / model.n0_rpm == pytest.approx(x.n_rpm / full.n0_rpm, rel=1e-9)
        assert y.r_radps * Lb / model.ship.u0_mps == pytest.approx(x.r_radps * La / full.ship.u0_mps, abs=1e-9)


def test_scale_option_and_errors(capsys):
    assert main(["run", "--ship", "containership", "--scale", "1:50", "--scenario", "zigzag10",
                 "--duration", "5"]) == 0
    assert "L 3.5 m" in capsys.readouterr().out
    assert main(["run", "--ship", "nosuch", "--scenario", "zigzag10"]) == 2
    assert "choose one of" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["run", "--scale", "50:1", "--scenario", "zigzag10"])


def test_froude_sensors_option(tmp_path):
    """``--scale 1:50 --froude-sensors``: the instruments of the full-scale ship's
    nondimensional quality, i.e. GGA sqrt(50) times as often per second (the same number per
    L/U0) and SOG with one more decimal to carry the speed's resolution (docs/simulator.md)."""
    from companion.formats.nmea_log import parse_logged_line

    def gga_rate_and_sog_decimals(*extra):
        log = tmp_path / f"l{len(extra)}.nmea"
        assert main(["run", "--ship", "containership", "--scale", "1:50", "--scenario", "zigzag10",
                     "--duration", "20", "--fast", "--nmea-log", str(log), *extra]) == 0
        lines = [parse_logged_line(x) for x in log.read_text().splitlines()]
        gga = [x.unix_s for x in lines if x.sentence[3:6] == "GGA"]
        vtg = [x.sentence.split(",")[5] for x in lines if x.sentence[3:6] == "VTG"]
        return (len(gga) - 1) / (gga[-1] - gga[0]), len(vtg[-1].split(".")[1])

    rate_abs, dec_abs = gga_rate_and_sog_decimals()
    rate_fr, dec_fr = gga_rate_and_sog_decimals("--froude-sensors")
    assert rate_fr / rate_abs == pytest.approx(math.sqrt(50.0), rel=0.1)
    assert dec_fr == dec_abs + 1


@pytest.mark.parametrize("ship", ["containership", "lcontainer", "kvlcc2", "otter"])
def test_every_output_for_every_ship(ship, tmp_path):
    """NMEA log, tlog, truth and held truth for each ship; rudder-less: per-shaft RPM 1/2, no
    RSA/ROR, SERVO1/SERVO3 = left/right throttle."""
    from pymavlink import mavutil

    from companion.formats.nmea_log import parse_logged_line
    sim = Simulator(SimConfig(ship=ship))
    dur = f"{min(60.0, 6.0 * sim.ship.time_s):.2f}"
    hor = f"{round(2.0 * sim.ship.time_s / sim.h) * sim.h:.6g}"
    every = f"{round(sim.ship.time_s / sim.h) * sim.h:.6g}"
    files = {k: tmp_path / f"{k}" for k in ("nmea", "tlog", "truth", "held")}
    rc = main(["run", "--ship", ship, "--scenario", "zigzag10", "--duration", dur, "--fast",
               "--nmea-log", str(files["nmea"]), "--tlog", str(files["tlog"]),
               "--truth-csv", str(files["truth"]), "--held-truth-csv", str(files["held"]),
               "--held-truth-every", every, "--held-truth-horizon", hor])
    assert rc == 0
    kinds, rpm_numbers = set(), set()
    for line in files["nmea"].read_text().splitlines():
        sent = parse_logged_line(line).sentence
        kinds.add(sent[3:6])
        if sent[3:6] == "RPM":
            rpm_numbers.add(sent.split(",")[2])
    assert {"HDT", "ROT", "GGA", "RPM"} <= kinds
    held = files["held"].read_text().splitlines()
    assert len(held) > 3 and len(files["truth"].read_text().splitlines()) > 10
    m = mavutil.mavlink_connection(str(files["tlog"]))
    servo = []
    while (msg := m.recv_match(type="SERVO_OUTPUT_RAW")) is not None:
        servo.append((msg.servo1_raw, msg.servo3_raw))
    assert servo
    if ship == "otter":
        assert "RSA" not in kinds and "ROR" not in kinds and "VBW" not in kinds
        assert rpm_numbers == {"1", "2"}
        # starboard steering first: left (port, servo 1) throttle above right (servo 3)
        assert any(a > b for a, b in servo)
    else:
        assert "RSA" in kinds and rpm_numbers == {"0"}


def test_sensor_suites_leave_sensors_out(tmp_path):
    log = tmp_path / "n.nmea"
    assert main(["run", "--scenario", "zigzag10", "--duration", "20", "--fast", "--nmea-log", str(log),
                 "--no-sensor", "roll,doppler", "--no-sensor", "rudder", "--sensor-rate", "gps=1"]) == 0
    text = log.read_text()
    assert "XDR" not in text and "HRM" not in text and "VBW" not in text and "VDR" not in text
    assert "RSA" not in text and "ROR" in text and "HDT" in text     # rudder order only
    assert 19 <= text.count("GGA") <= 22                               # 1 Hz GPS over 20 s
    assert main(["run", "--scenario", "zigzag10", "--duration", "2", "--fast", "--nmea-log", str(log),
                 "--no-sensor", "wheel"]) == 2


def test_sitl_json_skid_steer_and_servo_map():
    """Rudder-less ship in the SITL JSON backend: servo 1 / 3 = left / right throttle;
    containership: PWM 2000 = the ship's rudder limit."""
    from sim_bridge.io.sitl_json import SitlJsonPhysics
    pkt = struct.Struct("<HHI16H")
    core = SitlJsonPhysics(lambda: Simulator(SimConfig(ship="otter")))
    for k in range(400):   # 8 s at 50 Hz, left throttle 90 %, right 40 %
        core.handle(pkt.pack(18458, 50, k + 1, 1950, 1500, 1700, *[1500] * 13))
    assert core.sim.truth.r_radps > 0.05 and core.sim.truth.n2_rpm > core.sim.truth.n_rpm
    core = SitlJsonPhysics(lambda: Simulator(SimConfig(rudder_limit_deg=10.0)))
    assert core.steer_full_deg == 10.0
    core.handle(pkt.pack(18458, 50, 1, 2000, 1500, 1700, *[1500] * 13))
    assert core.sim.commands[0] == pytest.approx(math.radians(10.0))


def test_rover_answers_servo_function_params():
    """The companion asks SERVOn_FUNCTION to learn rudder vs skid steering (ArduPilot values
    26/70 GroundSteering/Throttle, 73/74 ThrottleLeft/Right)."""
    from pymavlink.dialects.v20 import ardupilotmega as M

    from sim_bridge.io.rover_mavlink import RoverConfig, RoverEmulator
    gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
    for skid, want in ((True, 73.0), (False, 26.0)):
        rover = RoverEmulator(RoverConfig(skid_steer=skid))
        req = M.MAVLink_param_request_read_message(1, 1, b"SERVO1_FUNCTION", -1).pack(gcs)
        vals = gcs.parse_buffer(b"".join(rover.receive(req, 0.0))) or []
        assert vals and vals[0].get_type() == "PARAM_VALUE"
        assert vals[0].param_id == "SERVO1_FUNCTION" and vals[0].param_value == want
        lst = M.MAVLink_param_request_list_message(1, 1).pack(gcs)
        assert len(gcs.parse_buffer(b"".join(rover.receive(lst, 0.0))) or []) == 4
