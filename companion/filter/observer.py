"""Current and sideslip observer for ships without a transverse water-speed log (no Doppler
log) or with no log at all: the thesis' open recommendation (ch. VI; docs/design.md sec. 6, 9).

A small linear Kalman filter on x = [u, v, c_n, c_e] (surge and sway through the water, current
north/east), run at the state rate:

- process: v from the identified model's sway equation, v[k+1] = lateral_step(v, p, r, phi,
  delta)[0] with the measured p, r, phi, delta (eq. 4.18 form, biases kept; the Jacobian dv'/dv
  is taken numerically), or a slow decay toward 0 while no usable and converged model exists;
  u from the model's surge equation (or held); the current is a random walk;
- measurements: GPS ground velocity = R(psi, phi) [u, v] + c (the eq. 4.14 relation read the
  other way) and, when the log gives it, the longitudinal water speed u.

Sway and the cross-heading current are told apart by the model (sway follows the helm, the
current does not) and by heading changes (a current is fixed in NED, sway turns with the ship);
along-heading current without any log is observable only through heading changes. The
estimate is flagged valid once the current's standard deviation is below ``valid_std_mps``.

Tuning: the current is a slow random walk (0.0005 m/s/sqrt(s), 0.03 m/s per hour: tidal
streams turn over hours) and the model's sway step is trusted less than the GPS (0.015
m/s/sqrt(s)). The identifier learns its sway equation from this observer's sway, which runs on
the identifier's own model: with the former 0.002 / 0.005 the loop let the cross-heading
ambiguity drift into the current (0.16 m/s sway, 9 deg set errors on the nonlinear ship,
tests/test_current.py); now the sway takes it (< 0.015 m/s).

The model's sway equation is used only while the model is usable *and* converged (its
eigenvalues steady, ``IdentifiedModel.converged``): a young model published on its skill
(containership, 1.6 L/U0 after the start) had a sway bias that the observer followed while its
current was still uncertain, so 1.5 m/s of sway went into the current within 10 s, and the
identifier, learning from this sway, kept the wrong split for 20 L/U0 (bench/fleet.py, no log,
seed 1: model 0.30 L at the horizon, published 20 %). Without the model the sway decays toward
0 and the GPS keeps it: current within 0.04 m/s throughout that run; the no-log rows of the
containership and the KVLCC2 over three seeds: 0.054-0.107 -> 0.046-0.064 L and 0.039-0.136
-> 0.039-0.133 L, published 62-100 -> 82-100 %. ``sway_gps_mps`` is the sway the
GPS sees once the estimated current is removed (model free), for diagnostics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.scale import ScaledTable, ShipScale, resolve_scaled
from companion.core.state import ShipState
from companion.filter.current import CurrentEstimate

# Ship-motion figures in the ship's units (docs/design.md sec. 3b), the containership's tuned
# values (T = L/U0 = 25 s, U0 = 7 m/s) made nondimensional: name -> (value, speed power, time
# power) for ShipScale.to_si. A random walk of q m/s/sqrt(s) is q^2 (m/s)^2/s: U0 / sqrt(T).
_T0, _U00 = 25.0, 7.0
SCALED: ScaledTable = {
    "q_current_mps_per_sqrt_s": (0.0005 * _T0 ** 0.5 / _U00, 1, 0.5),
    "q_sway_model_mps_per_sqrt_s": (0.015 * _T0 ** 0.5 / _U00, 1, 0.5),
    "q_sway_free_mps_per_sqrt_s": (0.05 * _T0 ** 0.5 / _U00, 1, 0.5),
    "sway_decay_tc_s": (30.0 / _T0, 0, -1),                  # 1.2 L/U0
    "q_surge_mps_per_sqrt_s": (0.02 * _T0 ** 0.5 / _U00, 1, 0.5),
    "init_std_mps": (1.0 / _U00, 1, 0),                       # 0.14 U0
    "valid_std_mps": (0.05 / _U00, 1, 0),                     # 0.007 U0: 0.034 L over 4.8 L/U0
}


@dataclass
class ObserverConfig:
    """No-Doppler observer. Sensor noise is absolute; the motion and current figures left
    unset (None) follow the ship's L and U0 (``SCALED``, docs/design.md sec. 3b)."""

    gps_vel_std_mps: float = 0.05        # GPS Doppler velocity noise (per axis): sensor
    log_std_mps: float = 0.02            # longitudinal log noise: sensor
    q_current_mps_per_sqrt_s: float | None = None     # current random walk; containership 0.0005 (0.03 m/s per hour)
    q_sway_model_mps_per_sqrt_s: float | None = None  # model error on the sway step; containership 0.015
    q_sway_free_mps_per_sqrt_s: float | None = None   # no model: sway random walk (0.05) ...
    sway_decay_tc_s: float | None = None              # ... decaying toward 0 with this time constant (30 s)
    q_surge_mps_per_sqrt_s: float | None = None       # containership 0.02
    init_std_mps: float | None = None                 # containership 1.0
    valid_std_mps: float | None = None   # current std (per axis) below which it is valid; containership 0.05
    use_roll: bool = True

    def resolved(self, scale: ShipScale | None = None) -> ObserverConfig:
        """A copy with every unset figure derived from ``scale`` (L, U0)."""
        return resolve_scaled(self, SCALED, scale)


class CurrentObserver:
    """``update(state, model)`` -> CurrentEstimate (mode "observer", sway_mps, surge_mps)."""

    def __init__(self, cfg: ObserverConfig | None = None, scale: ShipScale | None = None) -> None:
        self.cfg = (cfg or ObserverConfig()).resolved(scale)
        self.x: np.ndarray | None = None
        self.P = np.eye(4) * self.cfg.init_std_mps ** 2
        self._t = math.nan
        self.estimate = CurrentEstimate(math.nan, 0.0, 0.0, math.nan, math.nan, False, "observer")

    def _init(self, s: ShipState) -> None:
        u0 = s.u_mps if s.ok("u_mps") else (s.sog_mps if math.isfinite(s.sog_mps) else 0.0)
        self.x = np.array([u0, 0.0, 0.0, 0.0])
        self.P = np.eye(4) * self.cfg.init_std_mps ** 2

    def update(self, s: ShipState, model=None) -> CurrentEstimate:
        c = self.cfg
        if not s.ok("vn_mps", "ve_mps", "psi_rad"):
            return self.estimate
        if self.x is None:
            self._init(s)
            self._t = s.t_s
        dt = s.t_s - self._t
        self._t = s.t_s
        x, P = self.x, self.P
        if dt > 0:
            F = np.eye(4)
            Q = np.zeros((4, 4))
            u, v = float(x[0]), float(x[1])
            usable = (model is not None and getattr(model, "usable", False) and getattr(model, "converged", False)
                      and s.ok("r_radps") and bool(s.steering))
            if usable:
                h = float(model.h_s)
                p = s.p_radps if s.ok("p_radps") else 0.0
                phi = s.phi_rad if s.ok("phi_rad") else 0.0
                U = math.hypot(u, v)
                d = s.steer   # the steering input (rudder or differential thrust)
                v1 = model.lateral_step(v, p, s.r_radps, phi, d, U, False)[0]
                eps = 1e-3
                dv = (model.lateral_step(v + eps, p, s.r_radps, phi, d, U, False)[0] - v1) / eps
                a = dt / h  # model step h, state interval dt: scale the increment
                x[1] = v + a * (v1 - v)
                F[1, 1] = 1.0 + a * (dv - 1.0)
                Q[1, 1] = c.q_sway_model_mps_per_sqrt_s ** 2 * dt
                if s.ok("delta_sq_rad2", "n_abs_n_rpm2"):
                    u1 = model.surge_step(u, v, s.r_radps, s.delta_sq_rad2, s.n_abs_n_rpm2, False)
                    x[0] = u + a * (u1 - u)
            else:
                d = math.exp(-dt / c.sway_decay_tc_s)
                x[1] = v * d
                F[1, 1] = d
                Q[1, 1] = c.q_sway_free_mps_per_sqrt_s ** 2 * dt
            Q[0, 0] = c.q_surge_mps_per_sqrt_s ** 2 * dt
            Q[2, 2] = Q[3, 3] = c.q_current_mps_per_sqrt_s ** 2 * dt
            P = F @ P @ F.T + Q
        cphi = math.cos(s.phi_rad) if (c.use_roll and s.ok("phi_rad")) else 1.0
        cp, sp = math.cos(s.psi_rad), math.sin(s.psi_rad)
        rows = [[cp, -cphi * sp, 1.0, 0.0], [sp, cphi * cp, 0.0, 1.0]]
        z = [s.vn_mps, s.ve_mps]
        r = [c.gps_vel_std_mps ** 2] * 2
        if s.ok("u_mps"):
            rows.append([1.0, 0.0, 0.0, 0.0])
            z.append(s.u_mps)
            r.append(c.log_std_mps ** 2)
        H = np.array(rows)
        y = np.array(z) - H @ x
        S = H @ P @ H.T + np.diag(r)
        K = np.linalg.solve(S, H @ P).T
        x = x + K @ y
        IKH = np.eye(4) - K @ H
        P = IKH @ P @ IKH.T + K @ np.diag(r) @ K.T  # Joseph form: stays symmetric PD
        self.x, self.P = x, P
        std = math.sqrt(max(P[2, 2], P[3, 3]))
        # the sway the GPS sees once the (slowly varying) current is removed: eq. 4.14 read for
        # the body-y water speed; independent of the model's sway equation
        v_gps = (-(s.vn_mps - x[2]) * sp + (s.ve_mps - x[3]) * cp) / cphi
        self.estimate = CurrentEstimate.from_ne(s.t_s, float(x[2]), float(x[3]), std < c.valid_std_mps,
                                                "observer", sway_mps=float(x[1]), surge_mps=float(x[0]),
                                                sway_gps_mps=float(v_gps))
        return self.estimate
