"""Decoder for the companion's advisory MAVLink messages, for ground-station plugins
(docs/outputs.md). Self-contained: needs nothing beyond the Python standard library and the
pymavlink message objects it is given (anything with ``.name``/``.data`` or ``.get_type()``).
Copy this one file into a plugin if you like.

    from companion.formats.predpath_decode import decode_predpath
    for msg in ...:                                   # pymavlink messages
        if msg.get_type() == "DEBUG_FLOAT_ARRAY":
            path = decode_predpath(msg)               # None unless it is PREDPATH
            if path: draw(path.points)                # [(t_offset_s, lat, lon, heading_deg)]

Reads layout versions 1 (12 points, no corridor) and 2 (6 points with along/cross-track
corridor half-widths, max-roll intervals, trial/null-zone flags); docs/outputs.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

# flat-earth NED -> lat/lon, identical to companion.core.geo.LocalFrame (WGS-84 radii at the start)
_A = 6378137.0
_E2 = 6.69437999014e-3
MODEL_NAMES = {0: "none", 1: "model", 2: "dr", 3: "ctrv"}
CURRENT_MODE_NAMES = {0: "none", 1: "doppler", 2: "observer", 3: "sensor"}
NAMED_FLOATS = ("ROLLMAX_P", "ROLLMAX_S", "CUR_SET", "CUR_DRIFT", "CUR_MODE", "MODEL_ST",
                "RUDADV_P", "RUDADV_S")
TRIAL_ARRAY_ID_BASE = 32768   # array_id >= this: the answer to trial request (array_id - 32768)
_NAN = float("nan")


def _to_latlon(lat0: float, lon0: float, north_m: float, east_m: float) -> tuple[float, float]:
    s = math.sin(math.radians(lat0))
    d = 1.0 - _E2 * s * s
    n = _A / math.sqrt(d)
    m = _A * (1.0 - _E2) / (d * math.sqrt(d))
    return (lat0 + math.degrees(north_m / m),
            lon0 + math.degrees(east_m / (n * math.cos(math.radians(lat0)))))


def _name(msg) -> str:
    n = msg.name
    if isinstance(n, bytes):
        n = n.decode("ascii", "replace")
    return n.rstrip("\x00")


@dataclass
class DecodedPath:
    t_start_s: float            # start-state time (input time base) from time_usec
    seq: int                    # array_id: sequence number mod 65536
    lat_deg: float
    lon_deg: float
    heading_deg: float
    roll_deg: float
    step_s: float
    horizon_s: float
    end_heading_deg: float
    max_roll_port_deg: float
    max_roll_stbd_deg: float
    model: str
    valid: bool
    current_set_deg: float
    current_drift_kn: float
    current_mode: str
    version: int
    points: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, lat, lon, hdg
    ne_m: list[tuple[float, float]] = field(default_factory=list)                  # offsets, metres
    # version 2 (nan / empty in version 1): corridor half-widths per point (offset 0 first: 0),
    # max-roll intervals, flags
    corridor_p: float = _NAN
    corridor_inflation: float = _NAN
    along_hw_m: list[float] = field(default_factory=list)
    cross_hw_m: list[float] = field(default_factory=list)
    max_roll_port_iv_deg: tuple[float, float] = (_NAN, _NAN)
    max_roll_stbd_iv_deg: tuple[float, float] = (_NAN, _NAN)
    trial: bool = False
    null_zone: bool = False
    trial_id: int = -1                  # request id of a trial answer, else -1
    trial_orders: tuple[float, float, float] = (_NAN, _NAN, _NAN)   # rudder deg, rpm, start s


def decode_predpath(msg) -> DecodedPath | None:
    """PREDPATH DEBUG_FLOAT_ARRAY -> DecodedPath (points include offset 0 = the start)."""
    if _name(msg) != "PREDPATH":
        return None
    d = [float(x) for x in msg.data]
    version = int(round(d[16]))
    lat0 = d[0] + d[1]   # float64 sum of the float32 hi + lo parts
    lon0 = d[2] + d[3]
    step = d[6]
    n_pts = int(round(d[7]))
    head, per = (22, 3) if version == 1 else (28, 5)
    n_pts = max(0, min(n_pts, (len(d) - head) // per))
    pts = [(0.0, lat0, lon0, d[4] % 360.0)]
    ne = [(0.0, 0.0)]
    along, cross = [0.0], [0.0]
    for k in range(n_pts):
        i = head + per * k
        n, e, h = d[i], d[i + 1], d[i + 2]
        la, lo = _to_latlon(lat0, lon0, n, e)
        pts.append(((k + 1) * step, la, lo, h % 360.0))
        ne.append((n, e))
        if per == 5:
            along.append(d[i + 3])
            cross.append(d[i + 4])
    out = DecodedPath(
        t_start_s=msg.time_usec * 1e-6, seq=int(msg.array_id), lat_deg=lat0, lon_deg=lon0,
        heading_deg=d[4], roll_deg=d[5], step_s=step, horizon_s=d[9], end_heading_deg=d[8],
        max_roll_port_deg=d[10], max_roll_stbd_deg=d[11],
        model=MODEL_NAMES.get(int(round(d[12])), "model"), valid=d[13] > 0.5,
        current_set_deg=d[14], current_drift_kn=d[15],
        current_mode=CURRENT_MODE_NAMES.get(int(round(d[17])), "none"), version=version,
        points=pts, ne_m=ne)
    if version >= 2:
        flags = int(d[24]) if math.isfinite(d[24]) else 0
        out.corridor_p, out.corridor_inflation = d[22], d[23]
        out.along_hw_m, out.cross_hw_m = along, cross
        out.max_roll_port_iv_deg = (d[18], d[19])
        out.max_roll_stbd_iv_deg = (d[20], d[21])
        out.trial, out.null_zone = bool(flags & 1), bool(flags & 2)
        out.trial_orders = (d[25], d[26], d[27])
        if out.trial and out.seq >= TRIAL_ARRAY_ID_BASE:
            out.trial_id = out.seq - TRIAL_ARRAY_ID_BASE
    return out


def decode_named_float(msg) -> tuple[str, float] | None:
    """(name, value) of one of the companion's NAMED_VALUE_FLOATs, else None."""
    n = _name(msg)
    return (n, float(msg.value)) if n in NAMED_FLOATS else None


def is_companion_heartbeat(msg) -> bool:
    """HEARTBEAT of type ONBOARD_CONTROLLER (18) with autopilot INVALID (8)."""
    return msg.get_type() == "HEARTBEAT" and msg.type == 18 and msg.autopilot == 8
