"""bench/floor.py's per-instant figures against the simulator's own truth: from the TRUE
state the true model sails exactly the held-order truth (zero error); a filtered state off
by a known position only is off by that offset all along (the dynamics do not depend on
position); a heading error alone grows with the distance sailed."""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import floor  # noqa: E402
from companion.core.state import ShipState  # noqa: E402
from sim_bridge.sim.manoeuvres import get_scenario  # noqa: E402
from sim_bridge.sim.simulator import SimConfig, Simulator  # noqa: E402

FIELDS = frozenset(("lat_deg", "lon_deg", "psi_rad", "u_mps", "v_mps", "r_radps", "p_radps", "phi_rad"))


def _state_of(sim, dn=0.0, de=0.0, dpsi=0.0):
    t = sim.truth
    lat, lon = sim.frame.to_latlon(t.north_m + dn, t.east_m + de)
    return ShipState(t_s=floor.EPOCH + t.t_s, lat_deg=lat, lon_deg=lon, psi_rad=(t.psi_rad + dpsi) % (2 * math.pi),
                     u_mps=t.u_mps, v_mps=t.v_mps, r_radps=t.r_radps, p_radps=t.p_radps, phi_rad=t.phi_rad,
                     valid=FIELDS)


def test_floor_from_true_and_offset_states():
    sim = Simulator(SimConfig(ship="otter"), get_scenario("zigzag20", 1.3333))
    sim.run(15.0)
    fk = sim.fork()
    horizon = 6.4
    h_steps = int(round(horizon / sim.h))
    n_h, e_h, _, _ = fk.fork().advance_held(h_steps)
    exact = floor.floor_extra(fk, _state_of(fk), None, sim, h_steps, horizon, (n_h, e_h))
    assert max(max(exact["floor_" + v]) for v in floor.VARIANTS) < 1e-6
    assert exact["st_pos"] < 1e-6 and exact["st_psi"] < 1e-9
    off = floor.floor_extra(fk, _state_of(fk, dn=0.3, de=-0.4), None, sim, h_steps, horizon, (n_h, e_h))
    assert all(abs(e - 0.5) < 1e-3 for e in off["floor_pos"]) and abs(off["st_pos"] - 0.5) < 1e-3
    assert max(off["floor_psi"]) < 1e-6            # the position error is in "pos" only
    turned = floor.floor_extra(fk, _state_of(fk, dpsi=math.radians(1.0)), None, sim, h_steps, horizon, (n_h, e_h))
    e = turned["floor_psi"]
    # a 1 deg heading error rotates the path about its start: about 1 deg x distance sailed
    assert e[0] < e[1] < e[2] and 0.5 * 0.0175 * 1.2 * horizon < e[2] < 1.5 * 0.0175 * 1.6 * horizon
