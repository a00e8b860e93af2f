"""MAVProxy module: the companion's predicted path on MAVProxy's map, its max roll on the
console (docs/display.md "MAVProxy").

    mavproxy.py --master tcp:127.0.0.1:5760 --console --map
    module load companion.display.mavproxy_companion

MAVProxy imports a module given by its full dotted name (``MAVProxy.mavproxy.load_module``
tries ``MAVProxy.modules.mavproxy_NAME`` first, then ``NAME``), so the installed package is
enough: nothing is copied into MAVProxy. The module decodes PREDPATH (DEBUG_FLOAT_ARRAY id
350; companion.formats.predpath_decode) and the ROLLMAX_P / ROLLMAX_S / MODEL_ST / CUR_*
NAMED_VALUE_FLOATs, draws the path as a slipmap polygon with the 30 s points and the end point
marked, and shows "Roll P x S y" (with the model state) on the console's status rows. Without
the map module (or without wx) it still decodes and keeps the objects it would draw:
``companion status`` prints them. Advisory only: it sends nothing.
"""

from __future__ import annotations

import math
import time

from MAVProxy.modules.lib import mp_module

from companion.core.geo import LocalFrame
from companion.formats.predpath_decode import decode_named_float, decode_predpath

LAYER = "Companion"
COLOUR_VALID = (255, 0, 255)
COLOUR_INVALID = (160, 110, 150)
TICK_EVERY_S = 30.0
TRIAL_COLOURS = ((80, 224, 160), (255, 160, 64), (96, 176, 255), (255, 96, 96), (224, 224, 96), (192, 128, 255))
MODEL_ST_NAMES = {0: "no model", 1: "identified model", 2: "dead reckoning", 3: "constant turn rate"}


def _slip():
    """MAVProxy's slipmap object classes (importable without wx)."""
    from MAVProxy.modules.mavproxy_map import mp_slipmap_util
    return mp_slipmap_util


class CompanionModule(mp_module.MPModule):
    def __init__(self, mpstate) -> None:
        super().__init__(mpstate, "companion", "marine companion: predicted path and max roll")
        self.path = None              # latest DecodedPath
        self.paths = 0
        self.values: dict[str, float] = {}
        self.objects: list = []       # slipmap objects of the latest drawing (also without a map)
        self.trials: dict = {}        # trial paths' objects by key, latest few
        self.drawn = 0                # drawings handed to a real map
        self.last_rx = 0.0
        self.add_command("companion", self.cmd_companion, "companion display", ["status", "clear"])

    # ------------------------------------------------------------------ MAVProxy hooks
    def mavlink_packet(self, m) -> None:
        t = m.get_type()
        if t == "DEBUG_FLOAT_ARRAY":
            try:
                d = decode_predpath(m)
            except (IndexError, ValueError, TypeError):
                return   # a foreign DEBUG_FLOAT_ARRAY or a truncated one: not ours
            if d is None or not math.isfinite(d.lat_deg) or not math.isfinite(d.lon_deg):
                return
            self.path = d
            self.paths += 1
            self.last_rx = time.time()
            self.draw(d)
            self.show_console()
        elif t == "NAMED_VALUE_FLOAT":
            nv = decode_named_float(m)
            if nv is not None:
                self.values[nv[0]] = nv[1]
                self.show_console()

    def cmd_companion(self, args) -> None:
        if args and args[0] == "clear":
            self.clear()
            return
        print(self.status_text())

    def unload(self) -> None:
        self.clear()

    # ------------------------------------------------------------------ drawing
    def objects_for(self, d) -> list:
        """The slipmap objects for one decoded path: the polyline, a label at every 30 s
        point, a circle at the end point (radius one tenth of the distance sailed) and, where
        the path carries a corridor (PREDPATH layout 2), its two cross-track edges. A trial
        manoeuvre's path gets keys and a colour of its own (by request id)."""
        u = _slip()
        trial_id = getattr(d, "trial_id", -1) if getattr(d, "trial", False) else None
        key = "companion" if trial_id is None else f"companion_trial{trial_id}"
        if trial_id is not None:
            colour = TRIAL_COLOURS[trial_id % len(TRIAL_COLOURS)]
        else:
            colour = COLOUR_VALID if d.valid else COLOUR_INVALID
        latlon = [(la, lo) for (_, la, lo, _) in d.points]
        objs = [u.SlipPolygon(f"{key}_path", latlon, layer=LAYER, linewidth=2, colour=colour, showcircles=False)]
        if trial_id is None:
            for k, (t, la, lo, _) in enumerate(d.points):
                if k and abs(t / TICK_EVERY_S - round(t / TICK_EVERY_S)) < 1e-6:
                    objs.append(u.SlipLabel(f"{key}_t{int(round(t))}", (la, lo), f"{t:.0f}s", LAYER, colour))
        else:
            rud, rpm, _ = getattr(d, "trial_orders", (math.nan, math.nan, math.nan))
            text = "trial" + (f" rudder {rud:+.0f}" if math.isfinite(rud) else "") + \
                   (f" rpm {rpm:.0f}" if math.isfinite(rpm) else "")
            objs.append(u.SlipLabel(f"{key}_label", latlon[-1], text, LAYER, colour))
        n, e = d.ne_m[-1] if d.ne_m else (0.0, 0.0)
        radius = max(10.0, 0.1 * math.hypot(n, e))
        objs.append(u.SlipCircle(f"{key}_end", LAYER, latlon[-1], radius, colour, 2))
        for side, edge in zip(("port", "stbd"), corridor_edges(d)):
            objs.append(u.SlipPolygon(f"{key}_corridor_{side}", edge, layer=LAYER, linewidth=1, colour=colour,
                                      showcircles=False))
        return objs

    def draw(self, d) -> None:
        objs = self.objects_for(d)
        if getattr(d, "trial", False):
            self.trials[objs[0].key] = objs
            self.trials = dict(list(self.trials.items())[-len(TRIAL_COLOURS):])
        else:
            self.objects = objs
        mp = self.module("map")
        if mp is None or getattr(mp, "map", None) is None:
            return
        for obj in objs:
            mp.map.add_object(obj)
        self.drawn += 1

    def clear(self) -> None:
        mp = self.module("map")
        if mp is not None and getattr(mp, "map", None) is not None:
            mp.map.add_object(_slip().SlipClearLayer(LAYER))
        self.objects = []
        self.trials = {}

    # ------------------------------------------------------------------ text
    def roll_text(self) -> str:
        d, v = self.path, self.values
        port = v.get("ROLLMAX_P", d.max_roll_port_deg if d else math.nan)
        stbd = v.get("ROLLMAX_S", d.max_roll_stbd_deg if d else math.nan)
        return f"Roll max P {port:.1f} S {stbd:.1f} deg"

    def model_text(self) -> str:
        st = self.values.get("MODEL_ST")
        if st is None:
            return f"Pred {self.path.model}{'' if self.path.valid else ' (invalid)'}" if self.path else "Pred -"
        name = MODEL_ST_NAMES.get(int(abs(round(st))), "model")
        return f"Pred {name}{' (invalid)' if st < 0 else ''}"

    def show_console(self) -> None:
        self.console.set_status("CompRoll", self.roll_text(), row=6)
        self.console.set_status("CompPred", self.model_text(), row=6)

    def status_text(self) -> str:
        d = self.path
        if d is None:
            return f"companion: no PREDPATH yet ({len(self.values)} named values)"
        kinds: dict[str, int] = {}
        for o in self.objects:
            kinds[type(o).__name__] = kinds.get(type(o).__name__, 0) + 1
        poly = next((o for o in self.objects if type(o).__name__ == "SlipPolygon"), None)
        return (f"companion: {self.paths} PREDPATH, seq {d.seq}, t {d.t_start_s:.3f}, {len(d.points)} points, "
                f"end {d.points[-1][1]:.6f} {d.points[-1][2]:.6f}, model {d.model}, valid {int(d.valid)}; "
                f"{self.roll_text()}; {self.model_text()}; map objects "
                + ", ".join(f"{k} x{n}" for k, n in sorted(kinds.items()))
                + f" (polygon {len(poly.points) if poly else 0} points); drawn on a map {self.drawn}")


def corridor_edges(d) -> list:
    """The corridor's port and starboard edges as lat/lon lists (cross-track half-widths
    across the path's direction), or [] when the decoded path carries no corridor."""
    cross = list(getattr(d, "cross_hw_m", None) or [])
    ne = d.ne_m
    if len(cross) != len(ne) or len(ne) < 2 or not any(math.isfinite(c) and c > 0 for c in cross):
        return []
    frame = LocalFrame(d.lat_deg, d.lon_deg)
    port, stbd = [], []
    for k, ((n, e), c) in enumerate(zip(ne, cross)):
        (n0, e0), (n1, e1) = ne[max(0, k - 1)], ne[min(len(ne) - 1, k + 1)]
        ln = math.hypot(n1 - n0, e1 - e0) or 1.0
        pn, pe = (e1 - e0) / ln, -(n1 - n0) / ln        # unit normal to port
        c = c if math.isfinite(c) else 0.0
        port.append(frame.to_latlon(n + c * pn, e + c * pe))
        stbd.append(frame.to_latlon(n - c * pn, e - c * pe))
    return [port, stbd]


def init(mpstate):
    """MAVProxy's module entry point."""
    return CompanionModule(mpstate)
