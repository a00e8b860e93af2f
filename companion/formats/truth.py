"""Ground-truth sample of the simulated ship and the truth CSV layout (docs/simulator.md).

Positions are flat-earth NED from a configurable origin (companion.core.geo.LocalFrame).
Twin rudder / twin shaft runs fill the ``*2`` fields; single ones leave them ``nan``.
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass, fields

NAN = math.nan


@dataclass(frozen=True, slots=True)
class TruthSample:
    t_s: float
    north_m: float
    east_m: float
    lat_deg: float
    lon_deg: float
    u_mps: float          # surge through the water
    v_mps: float          # sway through the water
    p_radps: float
    r_radps: float
    phi_rad: float
    psi_rad: float        # continuous (not wrapped), as the model integrates it
    delta_rad: float      # actual rudder (rudder 1 when twin)
    delta_c_rad: float    # commanded rudder as given (before the angle limit)
    n_rpm: float          # actual shaft speed (shaft 1 when twin)
    n_c_rpm: float
    U_mps: float
    current_n_mps: float
    current_e_mps: float
    vn_mps: float         # ground velocity NED (water velocity rotated + current)
    ve_mps: float
    delta2_rad: float = NAN
    n2_rpm: float = NAN
    wind_rel_speed_mps: float = NAN
    wind_rel_angle_rad: float = NAN
    udot_mps2: float = 0.0  # body accelerations (for IMU / SITL JSON)
    vdot_mps2: float = 0.0

    @staticmethod
    def columns() -> list[str]:
        return [f.name for f in fields(TruthSample)]

    def row(self) -> tuple:
        return astuple(self)


def to_ship_state(s: TruthSample, valid_all: bool = True):
    """The perfect-sensor companion state for a truth sample (tests and benches that
    bypass sensors and pre-filter). Heading wrapped to [0, 2 pi) as a compass gives it."""
    from companion.core.state import ShipState  # local: keep sim_bridge importable on its own

    twin = not math.isnan(s.delta2_rad)
    rudders = (s.delta_rad, s.delta2_rad) if twin else (s.delta_rad,)
    shafts = (s.n_rpm, s.n2_rpm) if twin else (s.n_rpm,)
    st = ShipState(
        t_s=s.t_s, lat_deg=s.lat_deg, lon_deg=s.lon_deg, north_m=s.north_m, east_m=s.east_m,
        u_mps=s.u_mps, v_mps=s.v_mps, p_radps=s.p_radps, r_radps=s.r_radps,
        phi_rad=s.phi_rad, psi_rad=s.psi_rad % (2 * math.pi),
        delta_rad=sum(rudders), delta_sq_rad2=sum(d * d for d in rudders),
        n_rpm=sum(shafts) / len(shafts), n_abs_n_rpm2=sum(n * abs(n) for n in shafts),
        rudders_rad=rudders, shafts_rpm=shafts,
        delta_order_rad=s.delta_c_rad * (2 if twin else 1), n_order_rpm=s.n_c_rpm,
        vn_mps=s.vn_mps, ve_mps=s.ve_mps, sog_mps=math.hypot(s.vn_mps, s.ve_mps),
        cog_rad=math.atan2(s.ve_mps, s.vn_mps) % (2 * math.pi),
    )
    names = frozenset(n for n in ShipState.csv_columns()
                      if n != "t_s" and not math.isnan(getattr(st, n))) if valid_all else frozenset()
    import dataclasses
    return dataclasses.replace(st, valid=names)


def with_sensor_noise(st, rng):
    """``st`` (a ShipState) as the default simulated sensors would measure it
    (sim_bridge/sensors.py defaults after thesis app. E: GPS velocity 0.05 m/s, Doppler log
    0.01 kn quantised, heading 0.1 deg quantised, ROT 0.5 deg/min, roll 0.01 deg, rudder
    0.1 deg), without going through NMEA and the pre-filter: for benches and tests of the
    estimators. ``rng`` is a numpy Generator."""
    import dataclasses

    from companion.core.units import KNOT_MPS

    def q(x, d):
        return round(x / d) * d

    return dataclasses.replace(
        st, vn_mps=st.vn_mps + rng.normal(0, 0.05), ve_mps=st.ve_mps + rng.normal(0, 0.05),
        u_mps=q(st.u_mps / KNOT_MPS + rng.normal(0, 0.01), 0.01) * KNOT_MPS,
        v_mps=q(st.v_mps / KNOT_MPS + rng.normal(0, 0.01), 0.01) * KNOT_MPS,
        psi_rad=math.radians(q(math.degrees(st.psi_rad) + rng.normal(0, 0.1), 0.1)) % (2 * math.pi),
        r_radps=st.r_radps + math.radians(rng.normal(0, 0.5) / 60.0),
        phi_rad=st.phi_rad + math.radians(rng.normal(0, 0.01)),
        delta_rad=st.delta_rad + math.radians(rng.normal(0, 0.1)))
