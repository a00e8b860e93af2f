"""The companion's state vector (thesis eq. 4.1; docs/design.md sec. 2) and the model interface
the predictor consumes.

``ShipState`` is what the pre-filter emits at the estimator rate and what identification,
current estimation and prediction consume. SI units, angles in rad; NED earth frame, body
frame x forward / y starboard / z down. A quantity the ship does not measure (or whose
sensor is stale) is ``nan`` and its validity flag is False; consumers must check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Protocol

NAN = math.nan


@dataclass(frozen=True, slots=True)
class ShipState:
    t_s: float                      # time in the input's own time base (s)
    lat_deg: float = NAN
    lon_deg: float = NAN
    north_m: float = NAN            # position in the companion's local NED frame
    east_m: float = NAN
    u_mps: float = NAN              # surge through the water (body x), speed log / estimate
    v_mps: float = NAN              # sway through the water (body y, + stbd)
    p_radps: float = NAN            # roll rate (+ stbd side down)
    r_radps: float = NAN            # yaw rate (+ turning to stbd)
    phi_rad: float = NAN            # roll angle (+ heel to stbd)
    psi_rad: float = NAN            # true heading, wrapped to [0, 2 pi)
    delta_rad: float = NAN          # effective rudder delta_R = sum of rudders (eq. 2.1)
    delta_sq_rad2: float = NAN      # surge rudder input sum delta_i^2 (eq. 2.1); diff_thrust^2 without a rudder
    n_rpm: float = NAN              # mean shaft speed (display)
    n_abs_n_rpm2: float = NAN       # thrust input sum n_i |n_i| (eq. 2.2), rpm^2
    # differential thrust of a rudderless boat steered by its shafts (skid steer), nondimensional
    # in [-1, 1]: (sum_port n|n| - sum_stbd n|n|) / sum n^2, + = port faster = yaw moment to
    # stbd; valid only on a vessel with port and stbd shafts and no rudder (``steer``)
    diff_thrust: float = NAN
    diff_thrust_order: float = NAN  # the same of the shaft orders (PRC, skid-steer servos), if known
    rudders_rad: tuple[float, ...] = ()
    shafts_rpm: tuple[float, ...] = ()
    delta_order_rad: float = NAN    # ordered (commanded) effective rudder, if known (ROR / autopilot)
    n_order_rpm: float = NAN        # ordered shaft speed, if known
    vn_mps: float = NAN             # ground (inertial) velocity, NED, from GPS
    ve_mps: float = NAN
    sog_mps: float = NAN
    cog_rad: float = NAN
    wind_rel_speed_mps: float = NAN
    wind_rel_angle_rad: float = NAN  # relative to the bow, + stbd
    current_n_mps: float = NAN      # current reported by a sensor (VDR), if any
    current_e_mps: float = NAN
    valid: frozenset[str] = field(default_factory=frozenset)  # names of valid fields

    def ok(self, *names: str) -> bool:
        """True when every named field is valid (and finite)."""
        return self.valid.issuperset(names)

    @property
    def steering(self) -> str:
        """What the models' steering input ``steer`` is: ``"rudder"`` (the effective rudder
        ``delta_rad``), ``"diff_thrust"`` (a rudderless boat's ``diff_thrust``) or ``""`` (none
        valid). The pre-filter never makes both valid on one vessel (docs/design.md sec. 2)."""
        v = self.valid
        return "rudder" if "delta_rad" in v else ("diff_thrust" if "diff_thrust" in v else "")

    @property
    def steer(self) -> float:
        """The models' steering input (the regressor's input column, the predictor's held
        input): ``delta_rad`` (rad) or ``diff_thrust`` (nondimensional), see ``steering``;
        nan when neither is valid."""
        v = self.valid
        return self.delta_rad if "delta_rad" in v else (self.diff_thrust if "diff_thrust" in v else NAN)

    @staticmethod
    def csv_columns() -> list[str]:
        return [f.name for f in fields(ShipState) if f.name not in ("valid", "rudders_rad", "shafts_rpm")]


class PredictionModel(Protocol):
    """A discrete ship model the predictor integrates (docs/design.md sec. 4 and 7): what
    companion.predict.predictor and the current observer use, nothing more.

    Implemented by the identifier's snapshot (companion.ident.model.IdentifiedModel), its
    parameter ensembles (``EnsembleModel``: the same steps on arrays), and in tests by the true
    linear containership. Steps are of the model's own ``h_s``.
    """

    name: str               # published as Prediction.model
    h_s: float
    usable: bool            # the predictor falls back to its baseline while False
    prime_I: bool           # lateral_step uses U1_mps (prime-I state converted at the new speed)
    needs_thrust: bool      # surge_step needs n|n|; without it the predictor holds the surge
    bias_roll_rad: float    # identified roll-sensor bias (nan: none), removed from published roll

    def lateral_step(self, v: float, p: float, r: float, phi: float, delta_R_rad: float,
                     U_mps: float, first: bool, U1_mps: float | None = None) -> tuple[float, float, float]:
        """[v p r][k+1] from [v p r phi][k] and delta_R[k] (eq. 4.15-4.19): ``first`` adds the
        ELS noise terms (filtering the initial state), later steps keep only the bias terms;
        ``U1_mps`` is the speed at k+1 if known."""
        ...

    def surge_step(self, u: float, v: float, r: float, delta_sq_rad2: float,
                   n_abs_n_rpm2: float, first: bool) -> float:
        """u[k+1] (eq. 2.6); a constant-surge model returns u."""
        ...
