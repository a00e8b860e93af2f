"""MAVLink advisory output: a pure encoder, no I/O (docs/protocols.md sec. 2.2-2.4;
layout in docs/outputs.md).

The companion never commands the vessel; it only publishes:

- HEARTBEAT: type ONBOARD_CONTROLLER (18), autopilot INVALID (8), state ACTIVE, sent with the
  vehicle's sysid and compid 191 (MAV_COMP_ID_ONBOARD_COMPUTER). (sysid, compid) = (1, 1) is the
  autopilot's own address: ArduPilot treats such packets as loopback and drops them, and a GCS
  would take them for the autopilot, so the encoder refuses it.
- DEBUG_FLOAT_ARRAY "PREDPATH" (MAVLink 2 only, exactly 58 floats): the predicted path as
  north/east offsets from a start position carried as float32 hi + lo parts (no float32 loss),
  with its uncertainty corridor and max-roll intervals (layout version 2); layout
  ``PREDPATH_LAYOUT`` below, decoder in ``companion.formats.predpath_decode`` (reads 1 and 2).
- NAMED_VALUE_FLOAT: ROLLMAX_P, ROLLMAX_S (deg, magnitudes), CUR_SET (deg true), CUR_DRIFT (kn),
  CUR_MODE (0 none, 1 doppler, 2 observer, 3 sensor), MODEL_ST (model code, see MODEL_CODES;
  negative when the prediction is not valid); RUDADV_P, RUDADV_S (deg) when roll-limited rudder
  advice is on.
- COMMAND_ACK answering a trial-manoeuvre request (COMMAND_LONG MAV_CMD_USER_1 to compid 191).
- STATUSTEXT on state changes only (model usable / lost, inputs lost / back, current mode).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from companion.core.geo import LocalFrame
from companion.core.mav import COMPANION_COMPID, make_mav, mavlink
from companion.formats.predictions import Prediction

PREDPATH_NAME = b"PREDPATH"
PREDPATH_VERSION = 2
N_FLOATS = 58
MODEL_CODES = {"none": 0, "model": 1, "dr": 2, "ctrv": 3}
CURRENT_MODES = {"none": 0, "doppler": 1, "observer": 2, "sensor": 3}
SEQ_MOD = 32768        # array_id of the 1 Hz prediction: sequence mod 32768; 32768 + id: a trial answer
FLAG_TRIAL, FLAG_NULL_ZONE = 1, 2

# Version 1 (documented in docs/outputs.md): header 0..21, 12 points x (north, east, heading).
V1_HEADER, V1_POINTS = 22, 12
# Version 2: header 0..27, 6 points x (north, east, heading, along-track, cross-track half-width).
HEADER = 28
N_POINTS = 6
POINT_FLOATS = 5

# index -> meaning (documentation, also used by the decoder's tests)
PREDPATH_LAYOUT = {
    0: "start lat hi (float32(lat_deg))", 1: "start lat lo (lat_deg - hi)",
    2: "start lon hi", 3: "start lon lo",
    4: "start heading deg [0,360)", 5: "start roll deg (+ stbd)",
    6: "step s between points", 7: "number of points (6)",
    8: "end heading deg", 9: "horizon s",
    10: "max roll port deg (>= 0; nan unknown)", 11: "max roll stbd deg (>= 0; nan unknown)",
    12: "model code (0 none, 1 identified model, 2 dr, 3 ctrv)", 13: "valid (1/0)",
    14: "current set deg true (nan unknown)", 15: "current drift kn (nan unknown)",
    16: "layout version (2)", 17: "current mode (0 none 1 doppler 2 observer 3 sensor)",
    18: "max roll port interval low deg", 19: "max roll port interval high deg",
    20: "max roll stbd interval low deg", 21: "max roll stbd interval high deg",
    22: "corridor probability (nan: no corridor)", 23: "corridor inflation at the horizon",
    24: "flags: 1 trial manoeuvre, 2 null zone (straight heading line shown)",
    25: "trial rudder order deg (nan keep)", 26: "trial rpm order (nan keep)", 27: "trial start offset s",
    28: "point 1 north m", 29: "point 1 east m", 30: "point 1 heading deg",
    31: "point 1 along-track half-width m", 32: "point 1 cross-track half-width m",
    # ... point k at 28 + 5 (k - 1), at t = k * step
}


def model_code(name: str) -> int:
    return MODEL_CODES.get(name, 1)  # any other name is an identified/true model


def f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def f32_safe(x: float) -> float:
    """float32 of x; beyond float32's range +-inf (a width of 'unbounded'), nan stays nan."""
    if not math.isfinite(x):
        return x
    return x if abs(x) < 3.4e38 else math.copysign(math.inf, x)


def split_f32(x: float) -> tuple[float, float]:
    """x = hi + lo with both float32: the residual's own float32 error is ~1e-13 deg."""
    hi = f32(x)
    return hi, f32(x - hi)


def _interp(ts: list[float], ys: list[float], t: float) -> float:
    if not ys or len(ys) != len(ts):
        return math.nan
    j = 0
    while j < len(ts) - 2 and ts[j + 1] < t:
        j += 1
    t0, t1 = ts[j], ts[j + 1]
    w = 0.0 if t1 <= t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)
    return ys[j] + w * (ys[j + 1] - ys[j])


def resample_path(p: Prediction, n_points: int = N_POINTS) -> tuple[float, list[tuple[float, float, float]]]:
    """(step_s, [(north_m, east_m, heading_deg)] at k * step, k = 1..n) from the prediction's
    track (linear interpolation, heading unwrapped)."""
    pts = p.path
    horizon = pts[-1][0]
    step = horizon / n_points
    frame = LocalFrame(p.lat, p.lon)
    ned = [frame.to_ned(la, lo) for (_, la, lo, _, _) in pts]
    hdg = [pts[0][3]]
    for q in pts[1:]:
        hdg.append(hdg[-1] + ((q[3] - hdg[-1] + 180.0) % 360.0 - 180.0))
    ts = [q[0] for q in pts]
    out = []
    for k in range(1, n_points + 1):
        t = k * step
        out.append((_interp(ts, [n for n, _ in ned], t), _interp(ts, [e for _, e in ned], t),
                    _interp(ts, hdg, t) % 360.0))
    return step, out


def predpath_floats(p: Prediction, version: int = PREDPATH_VERSION,
                    trial_orders: tuple[float, float, float] = (math.nan, math.nan, math.nan)) -> list[float]:
    """The 58 floats of PREDPATH for ``p`` (layout PREDPATH_LAYOUT; ``version=1`` the old
    12-point layout without corridor). ``trial_orders``: (rudder deg, rpm, start offset s) of a
    trial manoeuvre answer."""
    d = [0.0] * N_FLOATS
    d[0], d[1] = split_f32(p.lat)
    d[2], d[3] = split_f32(p.lon)
    d[4] = p.heading_deg
    d[5] = p.roll_deg
    n_pts = V1_POINTS if version == 1 else N_POINTS
    step, pts = resample_path(p, n_pts)
    d[6] = step
    d[7] = float(len(pts))
    d[8] = p.end_heading_deg
    d[9] = p.path[-1][0]
    d[10] = p.max_roll_port_deg
    d[11] = p.max_roll_stbd_deg
    d[12] = float(model_code(p.model))
    d[13] = 1.0 if p.valid else 0.0
    d[14] = p.current_set_deg
    d[15] = p.current_drift_kn
    d[16] = float(version)
    d[17] = float(CURRENT_MODES.get(p.current_mode, 0))
    if version == 1:
        for k, (n, e, h) in enumerate(pts):
            i = V1_HEADER + 3 * k
            d[i], d[i + 1], d[i + 2] = n, e, h
        return [f32_safe(x) for x in d]
    d[18], d[19] = p.max_roll_port_iv_deg
    d[20], d[21] = p.max_roll_stbd_iv_deg
    d[22] = p.corridor_p
    d[23] = p.corridor_inflation
    d[24] = float((FLAG_TRIAL if p.trial else 0) | (FLAG_NULL_ZONE if p.null_zone else 0))
    d[25], d[26], d[27] = trial_orders
    ts = [q[0] for q in p.path]
    for k, (n, e, h) in enumerate(pts):
        i = HEADER + POINT_FLOATS * k
        t = (k + 1) * step
        d[i], d[i + 1], d[i + 2] = n, e, h
        d[i + 3] = _interp(ts, p.along_hw_m, t)
        d[i + 4] = _interp(ts, p.cross_hw_m, t)
    return [f32_safe(x) for x in d]


@dataclass
class AdvisoryConfig:
    sysid: int = 1                    # the vehicle's system id
    compid: int = COMPANION_COMPID    # 191


class AdvisoryEncoder:
    """Builds the advisory MAVLink messages; ``pack`` turns one into wire bytes (MAVLink 2)."""

    def __init__(self, cfg: AdvisoryConfig | None = None) -> None:
        self.cfg = cfg or AdvisoryConfig()
        s, c = self.cfg.sysid, self.cfg.compid
        if (s, c) == (1, 1):
            raise ValueError("refusing to send as (sysid, compid) = (1, 1): that is the autopilot's "
                             "own address (ArduPilot drops it as loopback); use compid 191")
        if not (1 <= s <= 255 and 1 <= c <= 255):
            raise ValueError(f"sysid/compid must be 1..255, got ({s}, {c})")
        self.mav = make_mav(s, c)
        self._seq = 0
        self._last: dict[str, object] = {}

    def pack(self, msg) -> bytes:
        return msg.pack(self.mav)

    def heartbeat(self):
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE, 3)

    def named_float(self, name: str, value: float, time_boot_ms: int):
        b = name.encode("ascii")
        if len(b) > 10:
            raise ValueError(f"NAMED_VALUE_FLOAT name {name!r} longer than 10 bytes")
        boot = int(time_boot_ms) & 0xFFFFFFFF if math.isfinite(time_boot_ms) else 0
        return mavlink.MAVLink_named_value_float_message(boot, b, f32_safe(value))

    def status_text(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO):
        b = text.encode("ascii", "replace")[:50]
        return mavlink.MAVLink_statustext_message(severity, b)

    def predpath(self, p: Prediction, array_id: int | None = None,
                 trial_orders: tuple[float, float, float] = (math.nan, math.nan, math.nan)):
        """DEBUG_FLOAT_ARRAY PREDPATH; time_usec = start-state time (input time base) in us,
        array_id = a sequence number (mod 32768) so a display can see drops, or the given
        ``array_id`` (a trial answer: 32768 + request id). Never raises: a number float32
        cannot carry is sent as +-inf, a prediction without a usable track with N = 0 and
        valid = 0."""
        t_us = int(round(p.t * 1e6)) if math.isfinite(p.t) and 0 <= p.t < 1.8e13 else 0
        if array_id is None:
            array_id = self._seq % SEQ_MOD
            self._seq += 1
        try:
            floats = [f32_safe(float(x)) for x in predpath_floats(p, trial_orders=trial_orders)]
        except (ArithmeticError, IndexError, ValueError, TypeError):
            floats = [math.nan] * N_FLOATS
            floats[7], floats[13], floats[16] = 0.0, 0.0, float(PREDPATH_VERSION)
            floats[12], floats[17] = float(model_code(p.model)), float(CURRENT_MODES.get(p.current_mode, 0))
        return mavlink.MAVLink_debug_float_array_message(t_us, PREDPATH_NAME, array_id & 0xFFFF, floats)

    def prediction_messages(self, p: Prediction, time_boot_ms: int) -> list:
        """PREDPATH + the NAMED_VALUE_FLOATs for one prediction."""
        code = float(model_code(p.model))
        return [
            self.predpath(p),
            self.named_float("ROLLMAX_P", p.max_roll_port_deg, time_boot_ms),
            self.named_float("ROLLMAX_S", p.max_roll_stbd_deg, time_boot_ms),
            self.named_float("CUR_SET", p.current_set_deg, time_boot_ms),
            self.named_float("CUR_DRIFT", p.current_drift_kn, time_boot_ms),
            self.named_float("CUR_MODE", float(CURRENT_MODES.get(p.current_mode, 0)), time_boot_ms),
            self.named_float("MODEL_ST", code if p.valid else -code, time_boot_ms),
        ] + ([self.named_float("RUDADV_P", p.rudder_adv_port_deg, time_boot_ms),
              self.named_float("RUDADV_S", p.rudder_adv_stbd_deg, time_boot_ms)]
             if math.isfinite(p.rudder_adv_port_deg) or math.isfinite(p.rudder_adv_stbd_deg) else [])

    def command_ack(self, command: int, result: int, target_system: int, target_component: int):
        return mavlink.MAVLink_command_ack_message(command, result, 0, 0, target_system, target_component)

    def transitions(self, p: Prediction) -> list:
        """STATUSTEXT for what changed since the previous prediction (nothing the first time
        except the initial state)."""
        out = []
        now = {"usable": p.model_usable and model_code(p.model) not in (2, 3),
               "inputs": p.inputs_valid, "cmode": p.current_mode}
        last = self._last
        if last.get("usable") != now["usable"]:
            out.append(self.status_text("PRED: model converged, using identified model"
                                        if now["usable"] else f"PRED: model not usable, fallback {p.model}",
                                        mavlink.MAV_SEVERITY_INFO if now["usable"] else mavlink.MAV_SEVERITY_WARNING))
        if last.get("inputs") != now["inputs"]:
            out.append(self.status_text("PRED: sensor inputs valid" if now["inputs"]
                                        else "PRED: sensor lost, prediction invalid",
                                        mavlink.MAV_SEVERITY_INFO if now["inputs"] else mavlink.MAV_SEVERITY_WARNING))
        if last.get("cmode") != now["cmode"]:
            out.append(self.status_text(f"PRED: current mode {now['cmode']}"))
        self._last = now
        return out
