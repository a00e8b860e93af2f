"""Normalised, timestamped measurement record: what every input adapter (NMEA, MAVLink,
simulator) produces and the pre-filter consumes (docs/design.md sec. 1, "normalised, timestamped
measurements"; state list of thesis eq. 4.1).

SI units throughout (rad, rad/s, m/s, rpm for shaft speed, degrees only for lat/lon as the
state vector carries them). Signs follow docs/design.md sec. 2: rudder + = stbd (turns the ship to
stbd), roll + = heel to stbd, yaw rate + = turning to stbd, sway + = to stbd.
"""

from __future__ import annotations

import math
from typing import NamedTuple


class Kind:
    """Measurement kinds and the layout of ``values`` for each."""

    HEADING = "heading"            # (psi_true_rad,)
    YAW_RATE = "yaw_rate"          # (r_radps,)
    ROLL = "roll"                  # (phi_rad,)
    ROLL_RATE = "roll_rate"        # (p_radps,)
    PITCH = "pitch"                # (theta_rad,) bow up +
    RUDDER = "rudder"              # (delta_rad,) index = rudder number (0 = stbd/single, 1 = port)
    RUDDER_ORDER = "rudder_order"  # (delta_c_rad,) index as RUDDER
    SHAFT_RPM = "shaft_rpm"        # (n_rpm,) index = shaft number
    SHAFT_ORDER = "shaft_order"    # (n_c_rpm,) ordered shaft speed (PRC, a skid-steer servo), index as SHAFT_RPM
    POSITION = "position"          # (lat_deg, lon_deg)
    V_GROUND_NED = "v_ground_ned"  # (vn_mps, ve_mps)
    SOG_COG = "sog_cog"            # (sog_mps, cog_rad)
    V_WATER_BODY = "v_water_body"  # (u_mps, v_mps) through the water (VBW)
    V_GROUND_BODY = "v_ground_body"  # (u_mps, v_mps) over ground, body axes (VBW)
    WATER_SPEED = "water_speed"    # (stw_mps,) longitudinal water speed (VHW)
    CURRENT = "current"            # (cn_mps, ce_mps) current flowing toward, NED (VDR)
    WIND_REL = "wind_rel"          # (speed_mps, angle_rad) relative to the bow, + stbd, wrap_pi
    WIND_TRUE = "wind_true"        # (speed_mps, angle_rad) theoretical wind relative to bow
    UTC = "utc"                    # (unix_s,) the sensor's own clock (RMC/ZDA/GGA+date, GPS)

    ALL = (HEADING, YAW_RATE, ROLL, ROLL_RATE, PITCH, RUDDER, RUDDER_ORDER, SHAFT_RPM, SHAFT_ORDER,
           POSITION, V_GROUND_NED, SOG_COG, V_WATER_BODY, V_GROUND_BODY, WATER_SPEED,
           CURRENT, WIND_REL, WIND_TRUE, UTC)


class Measurement(NamedTuple):
    """One measured quantity.

    ``t_s`` is the receive time in the input's own time base (wall clock live, log time in a
    replay, simulation time in a simulation); ``source`` names the input (e.g. ``"nmea0:HDT"``,
    ``"mav:ATTITUDE"``) so :mod:`companion.inputs.sources` can rank sources of the same quantity.
    A NamedTuple: cheap to create at tens of thousands per second.
    """

    t_s: float
    kind: str
    values: tuple[float, ...]
    source: str = ""
    index: int = 0  # type: ignore[assignment]  # a field, shadowing tuple.index by design

    @property
    def value(self) -> float:
        return self.values[0]

    def finite(self) -> bool:
        return all(math.isfinite(v) for v in self.values)


__all__ = ["Kind", "Measurement"]
