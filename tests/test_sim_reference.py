"""The simulator against the original MSS toolbox truth runs (tests/fixtures/reference/*.csv.gz,
see tests/fixtures/README.md), and the key figures of truth_summary.json recomputed from our own
runs (docs/containership.md sec. 5)."""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from sim_bridge.sim.manoeuvres import get_scenario
from sim_bridge.sim.simulator import SimConfig, Simulator

REF = Path(__file__).resolve().parent / "fixtures" / "reference"

# file stem -> (model, rudder limit deg, scenario, duration s); settings per tests/fixtures/README.md
CASES = {
    "container_zigzag20": ("nonlinear", 10.0, "zigzag20", 600.0),
    "container_turn35": ("nonlinear", 10.0, "turn35", 600.0),
    "container_rpm_step": ("nonlinear", 10.0, "rpm_step", 400.0),
    "lcontainer_zigzag20": ("linear", 10.0, "zigzag20", 600.0),
    "container_lim20_zigzag20": ("nonlinear", 20.0, "zigzag20", 600.0),
    "container_lim20_turn_port20": ("nonlinear", 20.0, "turn_port20", 600.0),
    "lcontainer_lim20_zigzag20": ("linear", 20.0, "zigzag20", 600.0),
}


def test_every_reference_csv_has_a_case():
    stems = {p.name.removesuffix(".csv.gz") for p in REF.glob("*.csv.gz")}
    assert stems, f"no reference CSVs found in {REF}"
    assert stems <= set(CASES), f"reference files without a test case: {stems - set(CASES)}"


@cache
def _run(stem: str):
    model, lim, scen, dur = CASES[stem]
    sim = Simulator(SimConfig(model=model, rudder_limit_deg=lim, integrator="rk4", step_s=0.1),
                    get_scenario(scen))
    out = sim.run(dur)
    cols = ("t_s", "north_m", "east_m", "psi_rad", "phi_rad", "U_mps", "u_mps", "v_mps",
            "r_radps", "p_radps", "delta_rad", "delta_c_rad", "n_rpm")
    return {c: np.array([getattr(s, c) for s in out]) for c in cols}


@cache
def _ref(stem: str):
    return np.genfromtxt(REF / f"{stem}.csv.gz", delimiter=",", names=True)


@pytest.mark.parametrize("stem", sorted(CASES))
def test_matches_reference_csv(stem):
    ours, ref = _run(stem), _ref(stem)
    assert len(ours["t_s"]) == len(ref["t_s"])
    np.testing.assert_allclose(ours["t_s"], ref["t_s"], atol=1e-9)
    err_psi_deg = np.max(np.abs(np.degrees(ours["psi_rad"] - ref["psi_rad"])))
    err_pos_m = np.max(np.hypot(ours["north_m"] - ref["x_m"], ours["east_m"] - ref["y_m"]))
    err_U = np.max(np.abs(ours["U_mps"] - ref["U_mps"]))
    err_phi_deg = np.max(np.abs(np.degrees(ours["phi_rad"] - ref["phi_rad"])))
    err_dc = np.max(np.abs(ours["delta_c_rad"] - ref["delta_c_rad"]))
    print(f"{stem}: max |dpsi| {err_psi_deg:.2e} deg, |dpos| {err_pos_m:.2e} m, "
          f"|dU| {err_U:.2e} m/s, |dphi| {err_phi_deg:.2e} deg")
    assert err_psi_deg < 0.1
    assert err_pos_m < 2.0
    assert err_U < 0.01
    assert err_phi_deg < 0.05
    assert err_dc < 1e-9           # same zig-zag switching instants
    # every model state, not just the four scored ones (catches a wrong but compensating term)
    for col in ("u_mps", "v_mps", "r_radps", "p_radps", "delta_rad"):
        np.testing.assert_allclose(ours[col], ref[col], atol=1e-6, err_msg=col)
    if "n_rpm" in ref.dtype.names:
        np.testing.assert_allclose(ours["n_rpm"], ref["n_rpm"], atol=1e-6)


@pytest.fixture(scope="module")
def summary():
    return json.loads((REF / "truth_summary.json").read_text())


def _peaks(t, psi_deg, switch_times):
    """Overshoot peaks after each reversal: sample extremum + 3-point parabola (summary rule)."""
    out = []
    for i, ts in enumerate(switch_times):
        te = switch_times[i + 1] if i + 1 < len(switch_times) else t[-1]
        idx = np.where((t >= ts) & (t <= te))[0]
        seg = psi_deg[idx]
        j = idx[np.argmax(np.abs(seg))]
        y0, y1, y2 = psi_deg[j - 1], psi_deg[j], psi_deg[j + 1]
        den = y0 - 2 * y1 + y2
        off = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        out.append((t[j] + off * 0.1, y1 - 0.25 * (y0 - y2) * off))
    return out


def _switch_times(t, dc):
    return [float(t[i]) for i in range(1, len(dc)) if np.sign(dc[i]) != np.sign(dc[i - 1])]


@pytest.mark.parametrize("stem,key", [("container_zigzag20", "container_zigzag20"),
                                      ("lcontainer_zigzag20", "lcontainer_zigzag20")])
def test_zigzag_overshoots(stem, key, summary):
    r = _run(stem)
    sw = _switch_times(r["t_s"], r["delta_c_rad"])
    ref = summary[key]
    assert sw == pytest.approx(ref["switch_times_s"], abs=1e-6)
    peaks = _peaks(r["t_s"], np.degrees(r["psi_rad"]), sw)
    for (tp, psip), pk in zip(peaks, ref["peaks"]):
        assert tp == pytest.approx(pk["peak_t_s"], abs=0.02)
        assert abs(psip) - 20.0 == pytest.approx(pk["overshoot_deg"], abs=2e-3)
    assert np.max(np.abs(np.degrees(r["phi_rad"]))) == pytest.approx(ref["phi_maxabs_deg"], abs=2e-3)
    assert r["U_mps"][-1] == pytest.approx(ref["U_end_mps"], abs=1e-3)


def _cross(t, y, level, *cols):
    i = int(np.argmax(y >= level))
    f = (level - y[i - 1]) / (y[i] - y[i - 1])
    return [c[i - 1] + f * (c[i] - c[i - 1]) for c in (t,) + cols]


def test_turning_circle_figures(summary):
    r = _run("container_turn35")
    dpsi = np.degrees(r["psi_rad"])
    t90, adv, tr = _cross(r["t_s"], dpsi, 90.0, r["north_m"], r["east_m"])
    t180, _, tac = _cross(r["t_s"], dpsi, 180.0, r["north_m"], r["east_m"])
    s = summary["container_turn35"]
    assert t90 == pytest.approx(s["at90"]["t_s"], abs=0.01)
    assert adv == pytest.approx(s["advance_m(north@90)"], abs=0.05)
    assert tr == pytest.approx(s["transfer_m(east@90)"], abs=0.05)
    assert tac == pytest.approx(s["tactical_diameter_m(east@180)"], abs=0.05)
    assert t180 == pytest.approx(s["at180"]["t_s"], abs=0.01)
    assert r["U_mps"][-1] == pytest.approx(s["end"]["U_mps"], abs=1e-4)
    assert math.degrees(r["r_radps"][-1]) == pytest.approx(s["end"]["r_degps"], abs=1e-4)
    assert math.degrees(r["phi_rad"][-1]) == pytest.approx(s["end"]["phi_deg"], abs=1e-3)


def test_shaft_step_figures(summary):
    r = _run("container_rpm_step")
    s = summary["container_rpm_step"]
    assert r["U_mps"][500] == pytest.approx(s["u_at_50_mps"], abs=1e-9)
    assert r["U_mps"][-1] == pytest.approx(s["u_end_mps"], abs=1e-4)
    assert r["n_rpm"][-1] == pytest.approx(s["n_end_rpm"], abs=1e-4)
    assert r["north_m"][-1] == pytest.approx(s["x_end_m"], abs=0.01)
    assert np.max(np.abs(r["east_m"])) == 0.0 and np.max(np.abs(r["v_mps"])) == 0.0
    # 63.2 % of the shaft change reached at 6.0 s after the step (first sample past it)
    n0, n1 = r["n_rpm"][0], s["nc_after_rpm"]
    frac = (n0 - r["n_rpm"]) / (n0 - n1)
    t63 = r["t_s"][np.argmax(frac >= 0.632)] - 50.0
    assert t63 == pytest.approx(s["n_t_63.2pct_s"], abs=0.1)
    # fraction of the steady speed drop (7 -> 4.2 m/s) reached at 400 s
    drop = (7.0 - r["U_mps"][-1]) / (7.0 - s["steady_u_at_0p6n0_mps"])
    assert drop == pytest.approx(s["fraction_of_speed_drop_reached_at_400s"], abs=1e-3)


def test_lim20_zigzag_extremes():
    # tests/fixtures/README.md: with the 20 deg limit heading stays within -25.4..+25.8 deg,
    # roll -7.4..+6.6 deg, speed 5.12 m/s at 600 s
    r = _run("container_lim20_zigzag20")
    psi = np.degrees(r["psi_rad"])
    phi = np.degrees(r["phi_rad"])
    assert psi.min() == pytest.approx(-25.4, abs=0.05) and psi.max() == pytest.approx(25.8, abs=0.05)
    assert phi.min() == pytest.approx(-7.4, abs=0.05) and phi.max() == pytest.approx(6.6, abs=0.05)
    assert r["U_mps"][-1] == pytest.approx(5.12, abs=0.005)
