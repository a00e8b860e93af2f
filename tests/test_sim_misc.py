"""Simulator behaviour beyond the reference runs: determinism, waves, current, twin, helm
override, forks / held-order truth, integrators, schedules and the CLI's errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.units import kn_to_mps
from sim_bridge.cli import main
from sim_bridge.ships import containership as cs
from sim_bridge.sim.held import held_paths, held_paths_arrays
from sim_bridge.sim.manoeuvres import (
    Schedule,
    ShaftStep,
    TurningCircle,
    ZigZag,
    get_scenario,
    list_scenarios,
    thesis_excitation,
)
from sim_bridge.sim.simulator import SimConfig, Simulator


def _arr(samples, name):
    return np.array([getattr(s, name) for s in samples])


# ---------------------------------------------------------------- determinism / CLI output
def test_same_scenario_and_seed_give_bit_identical_truth_csv(tmp_path, capsys):
    paths = [tmp_path / f"t{i}.csv" for i in range(2)]
    for p in paths:
        assert main(["run", "--scenario", "zigzag20", "--duration", "120", "--waves", "--seed", "7",
                     "--current", "45,1.5", "--truth-csv", str(p)]) == 0
    a, b = (p.read_bytes() for p in paths)
    assert a == b and len(a) > 100_000
    assert main(["run", "--scenario", "zigzag20", "--duration", "120", "--waves", "--seed", "8",
                 "--current", "45,1.5", "--truth-csv", str(paths[1])]) == 0
    assert paths[1].read_bytes() != a
    header = a.split(b"\n", 1)[0].decode().split(",")
    for col in ("t_s", "north_m", "east_m", "lat_deg", "lon_deg", "u_mps", "v_mps", "p_radps",
                "r_radps", "phi_rad", "psi_rad", "delta_rad", "delta_c_rad", "n_rpm", "n_c_rpm",
                "U_mps", "current_n_mps", "current_e_mps"):
        assert col in header
    out = capsys.readouterr().out
    assert "zig-zag overshoots" in out


def test_waves_seeded():
    def run(seed, waves=True):
        sim = Simulator(SimConfig(waves=waves, seed=seed), get_scenario("straight"))
        return _arr(sim.run(300.0), "phi_rad")
    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # calm run stays exactly upright; waves give a roll of a fraction of a degree to degrees
    assert np.all(run(1, waves=False) == 0.0)
    rms = math.degrees(float(np.sqrt(np.mean(a ** 2))))
    assert 0.1 < rms < 3.0, rms


def test_current_appears_in_ground_track_exactly():
    set_deg, drift_kn = 120.0, 2.0
    cn = kn_to_mps(drift_kn) * math.cos(math.radians(set_deg))
    ce = kn_to_mps(drift_kn) * math.sin(math.radians(set_deg))
    calm = Simulator(SimConfig(), TurningCircle(35.0)).run(300.0)
    cur = Simulator(SimConfig(current_set_deg=set_deg, current_drift_kn=drift_kn), TurningCircle(35.0)).run(300.0)
    t = _arr(cur, "t_s")
    # water-relative motion unchanged; displacement = calm track + Vc t
    np.testing.assert_array_equal(_arr(cur, "psi_rad"), _arr(calm, "psi_rad"))
    np.testing.assert_allclose(_arr(cur, "north_m") - _arr(calm, "north_m"), cn * t, atol=1e-8)
    np.testing.assert_allclose(_arr(cur, "east_m") - _arr(calm, "east_m"), ce * t, atol=1e-8)
    np.testing.assert_allclose(_arr(cur, "vn_mps") - _arr(calm, "vn_mps"), cn, atol=1e-12)
    np.testing.assert_allclose(_arr(cur, "ve_mps") - _arr(calm, "ve_mps"), ce, atol=1e-12)
    assert cur[-1].current_n_mps == pytest.approx(cn) and cur[-1].current_e_mps == pytest.approx(ce)
    # straight run: course over ground = atan2 of (7 m/s north + current)
    s = Simulator(SimConfig(current_set_deg=90.0, current_drift_kn=2.0)).run(100.0)[-1]
    assert s.east_m == pytest.approx(kn_to_mps(2.0) * 100.0, abs=1e-9)
    assert s.north_m == pytest.approx(700.0, abs=1e-6)


def test_lat_lon_from_origin():
    s = Simulator(SimConfig(origin_lat_deg=10.0, origin_lon_deg=20.0)).run(100.0)[-1]
    # 700 m north at 10 deg N: WGS-84 meridian radius 6337.8 km -> 0.0063283 deg
    assert s.lat_deg - 10.0 == pytest.approx(math.degrees(700.0 / 6337.8e3), rel=1e-4)
    assert s.lon_deg == pytest.approx(20.0, abs=1e-12)


# ---------------------------------------------------------------- model options
def test_twin_equals_single_screw_with_halves():
    single = Simulator(SimConfig(rudder_limit_deg=20), ZigZag(20, 20)).run(200.0)
    twin = Simulator(SimConfig(rudder_limit_deg=20, twin=True), ZigZag(20, 20)).run(200.0)
    for c in ("north_m", "east_m", "psi_rad", "phi_rad", "U_mps", "n_rpm", "delta_rad"):
        np.testing.assert_allclose(_arr(twin, c), _arr(single, c), atol=1e-9, rtol=1e-12, err_msg=c)
    np.testing.assert_array_equal(_arr(twin, "delta2_rad"), _arr(twin, "delta_rad"))
    np.testing.assert_array_equal(_arr(twin, "n2_rpm"), _arr(twin, "n_rpm"))
    assert math.isnan(single[-1].delta2_rad) and math.isnan(single[-1].n2_rpm)


def test_linear_model_has_no_shaft_and_constant_surge():
    out = Simulator(SimConfig(model="linear"), ShaftStep(10.0, 0.5)).run(100.0)
    assert np.all(_arr(out, "u_mps") == 7.0)
    assert np.all(_arr(out, "n_rpm") == Simulator().n0_rpm)


def test_steady_rpm_equilibrium():
    assert cs.steady_n_rpm(7.0) == pytest.approx(66.8523219694, abs=1e-8)
    x = [7.0, 0, 0, 0, 0, 0, 0, 0, 0, cs.steady_n_rpm(7.0)]
    assert abs(cs.xdot(x, 0.0, x[9], 0.17, 0.087)[0]) < 1e-12


def test_slowing_ship_does_not_raise_and_stopped_model_is_a_clear_error():
    sim = Simulator(SimConfig(), TurningCircle(35.0))
    sim.set_helm(n_c_rpm=-50.0)          # astern order: raised to min_rpm (container.m cannot)
    out = sim.run(3000.0)
    assert out[-1].n_c_rpm == 1.0 and 0.0 < out[-1].U_mps < 1.0
    with pytest.raises(cs.ShipStoppedError, match="n > 0"):
        cs.xdot([7.0, 0, 0, 0, 0, 0, 0, 0, 0, 0.0], 0.0, 60.0, 0.17, 0.087)
    with pytest.raises(cs.ShipStoppedError, match="U > 0"):
        cs.xdot([0.0, 0, 0, 0, 0, 0, 0, 0, 0, 60.0], 0.0, 60.0, 0.17, 0.087)


def test_integrators_converge_with_their_order():
    # against RK4 at 0.01 s (independent of the step under test): Euler ~h, RK2 ~h^2
    def end(integ, h):
        s = Simulator(SimConfig(integrator=integ, step_s=h), TurningCircle(35.0)).run(200.0)[-1]
        return np.array([s.north_m, s.east_m])
    ref = end("rk4", 0.02)
    e_eu = [np.linalg.norm(end("euler", h) - ref) for h in (0.2, 0.1)]
    e_rk2 = [np.linalg.norm(end("rk2", h) - ref) for h in (0.2, 0.1)]
    assert 1.6 < e_eu[0] / e_eu[1] < 2.4
    assert 3.0 < e_rk2[0] / e_rk2[1] < 5.0
    assert e_rk2[1] < e_eu[1]
    assert np.linalg.norm(end("rk4", 0.1) - ref) < 1e-3


# ---------------------------------------------------------------- helm, forks, held truth
def test_set_helm_overrides_and_clear_returns_to_scenario():
    sim = Simulator(SimConfig(), TurningCircle(35.0))
    sim.set_helm(delta_c_rad=math.radians(-5.0))
    s = sim.run(20.0)[-1]
    assert s.delta_c_rad == math.radians(-5.0) and s.delta_rad == pytest.approx(math.radians(-5.0), abs=1e-4)
    sim.clear_helm()
    assert sim.step().delta_c_rad == math.radians(35.0)


def test_fork_holds_orders_and_leaves_main_untouched():
    plain = Simulator(SimConfig(), ZigZag(20, 20)).run(300.0)
    sim = Simulator(SimConfig(), ZigZag(20, 20))
    sim.run(50.0)
    fork = sim.fork()
    main_rest = sim.run(250.0)
    # forking changed nothing on the main run
    np.testing.assert_array_equal(_arr(main_rest, "psi_rad"), _arr(plain[500:], "psi_rad"))
    held = fork.run(100.0)
    dc = _arr(held, "delta_c_rad")
    assert np.all(dc == math.radians(20.0))       # never reversed, though main reversed at 62 s
    # identical to the main run until the main run's first reversal (t = 62.0 s)
    n_same = 120
    np.testing.assert_array_equal(_arr(held, "psi_rad")[:n_same + 1], _arr(main_rest, "psi_rad")[:n_same + 1])
    assert held[-1].psi_rad > main_rest[1000].psi_rad + math.radians(10)


def test_held_paths_equal_main_run_when_orders_never_change():
    main_run = Simulator(SimConfig(), TurningCircle(35.0)).run(400.0)
    hp = held_paths_arrays(Simulator(SimConfig(), TurningCircle(35.0)), every_s=50.0,
                           horizon_s=120.0, duration_s=250.0)
    assert hp.north_m.shape == (6, 1201)
    np.testing.assert_allclose(hp.t_start_s, np.arange(6) * 50.0)
    n = _arr(main_run, "north_m")
    e = _arr(main_run, "east_m")
    for i, t0 in enumerate(hp.t_start_s):
        k0 = int(round(t0 / 0.1))
        np.testing.assert_array_equal(hp.north_m[i], n[k0:k0 + 1201])
        np.testing.assert_array_equal(hp.east_m[i], e[k0:k0 + 1201])
    np.testing.assert_allclose(hp.lat_deg[1, -1], main_run[500 + 1200].lat_deg, atol=1e-12)
    rows = list(held_paths(Simulator(SimConfig(), TurningCircle(35.0)), 50.0, 120.0, 50.0))
    assert len(rows) == 2 * 1201 and rows[1201][:2] == (50.0, 0.0)
    assert rows[-1][2] == pytest.approx(n[500 + 1200], abs=1e-9)


def test_held_truth_csv_from_cli(tmp_path, capsys):
    p = tmp_path / "held.csv"
    assert main(["run", "--scenario", "zigzag20", "--duration", "60", "--held-truth-csv", str(p),
                 "--held-truth-every", "30", "--held-truth-horizon", "60"]) == 0
    lines = p.read_text().splitlines()
    assert lines[0] == "t_start_s,t_offset_s,north_m,east_m,lat_deg,lon_deg,psi_rad,phi_rad"
    assert len(lines) == 1 + 3 * 601


# ---------------------------------------------------------------- scenarios
def test_schedule_piecewise_constant_and_csv(tmp_path):
    sch = Schedule([(0, 0, None), (10, 5, None), (20, -5, 60.0)])
    sim = Simulator(SimConfig(), sch)
    out = sim.run(30.0)
    dc, nc = _arr(out, "delta_c_rad"), _arr(out, "n_c_rpm")
    assert dc[99] == 0.0 and dc[100] == math.radians(5) and dc[200] == math.radians(-5)
    assert nc[199] == Simulator().n0_rpm and nc[200] == 60.0
    f = tmp_path / "s.csv"
    f.write_text("t_s,rudder_deg,rpm\n0,0,\n10,5,\n20,-5,60\n")
    out2 = Simulator(SimConfig(), Schedule.from_csv(f)).run(30.0)
    np.testing.assert_array_equal(_arr(out2, "psi_rad"), _arr(out, "psi_rad"))
    bad = tmp_path / "bad.csv"
    bad.write_text("0,0\n5,abc\n")
    with pytest.raises(ValueError, match="expected t_s,rudder_deg"):
        Schedule.from_csv(bad)


def test_builtins_and_thesis_excitation():
    names = set(list_scenarios())
    assert {"zigzag10", "zigzag20", "turn35", "turn_port20", "rpm_step", "thesis", "straight"} <= names
    out = Simulator(SimConfig(rudder_limit_deg=20.0), thesis_excitation()).run(600.0)
    dc = np.degrees(_arr(out, "delta_c_rad"))
    assert dc.max() == pytest.approx(20.0) and dc.min() == pytest.approx(-20.0)
    # pulses of both signs and several lengths, including a few-second one (roll mode)
    runs, cur, start = [], dc[0], 0
    for k in range(1, len(dc)):
        if dc[k] != cur:
            runs.append((cur, (k - start) * 0.1))
            cur, start = dc[k], k
    lens_pos = {round(dur_s) for v, dur_s in runs if v > 0}
    lens_neg = {round(dur_s) for v, dur_s in runs if v < 0}
    assert len(lens_pos) >= 3 and len(lens_neg) >= 3 and min(lens_pos | lens_neg) <= 5
    assert len(set(_arr(out, "n_c_rpm"))) == 2          # an RPM change
    phi = np.degrees(_arr(out, "phi_rad"))
    assert phi.max() - phi.min() > 5.0                  # roll is excited


def test_zigzag_port_first_mirrors_stbd():
    a = Simulator(SimConfig(), ZigZag(20, 20, first="stbd")).run(150.0)
    b = Simulator(SimConfig(), ZigZag(20, 20, first="port")).run(150.0)
    np.testing.assert_allclose(_arr(b, "psi_rad"), -_arr(a, "psi_rad"), atol=1e-9)
    with pytest.raises(ValueError, match="stbd"):
        ZigZag(first="left")


# ---------------------------------------------------------------- CLI errors
@pytest.mark.parametrize("argv,expect", [
    (["run", "--scenario", "nope"], "zigzag20"),
    (["run"], "--scenario"),
    (["run", "--scenario", "zigzag20", "--current", "90"], "SET,DRIFT"),
    (["run", "--scenario", "zigzag20", "--integrator", "rk3"], "rk4"),
    (["run", "--scenario", "zigzag20", "--step", "0"], "positive"),
    (["run", "--schedule", "/nonexistent/x.csv"], "no such file"),
    (["run", "--scenario", "zigzag20", "--held-truth-every", "10"], "--held-truth-csv"),
    (["run", "--scenario", "zigzag20", "--rudder-limit", "120"], "(0, 90]"),
    ([], "scenarios"),
])
def test_cli_bad_arguments_one_line_error(argv, expect, capsys):
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert expect in err, err


def test_cli_scenarios_lists_builtins(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in list_scenarios():
        assert name in out


def test_fork_continues_the_same_wave_sequence():
    # orders never change in a turn, so with waves the fork must replay the main run exactly
    sim = Simulator(SimConfig(waves=True, seed=3), TurningCircle(20.0))
    sim.run(50.0)
    fork = sim.fork()
    a = _arr(sim.run(100.0), "phi_rad")
    b = _arr(fork.run(100.0), "phi_rad")
    np.testing.assert_array_equal(a, b)
    assert np.std(a) > 0.0
