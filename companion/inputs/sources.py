"""Several sources of one quantity: a documented priority with fall-back on staleness
(heading from HDT and from ATTITUDE, say; docs/design.md sec. 1).

Rule: for each quantity (a key such as ``"heading"`` or ``("rudder", 1)``) the *active*
source is the best-ranked source whose last measurement is no older than ``stale_s``.
Measurements from other sources are counted and skipped, so a filter never mixes two
sensors with different biases. When the active source goes stale the next best takes over
at its next measurement; when a better one comes back it takes over again at once.

Rank = (kind rank, sentence/message type rank, source name): lower is better. The default
tables below put the dedicated, higher-rate or more direct sensor first (gyro THS/HDT
before a magnetic HDG/HDM, a Doppler log VBW before VHW before GPS SOG). Sources not in a
table rank after every listed one, in name order (deterministic).
"""

from __future__ import annotations

from dataclasses import dataclass, field

# Priority of sentence / message types per measurement kind, best first.
DEFAULT_TYPE_PRIORITY: dict[str, tuple[str, ...]] = {
    "heading": ("THS", "HDT", "ATTITUDE", "HDG", "HDM", "GLOBAL_POSITION_INT", "VFR_HUD"),
    "yaw_rate": ("ROT", "ATTITUDE"),
    "roll": ("XDR", "HRM", "ATTITUDE"),
    "roll_rate": ("ATTITUDE",),
    "rudder": ("RSA", "XDR"),
    "rudder_order": ("ROR", "SERVO_OUTPUT_RAW"),
    "shaft_rpm": ("RPM", "ESC_TELEMETRY_1_TO_4", "SERVO_OUTPUT_RAW"),
    "shaft_order": ("PRC", "SERVO_OUTPUT_RAW"),
    "position": ("GGA", "RMC", "GLL", "GLOBAL_POSITION_INT", "GPS_RAW_INT"),
    "v_ground_ned": ("GLOBAL_POSITION_INT",),
    "sog_cog": ("RMC", "VTG", "GPS_RAW_INT", "VFR_HUD"),
    "wind_rel": ("MWV",),
    "current": ("VDR",),
}


def source_type(source: str) -> str:
    """``"nmea0:HDT"`` -> ``"HDT"``; ``"nmea0:RPM:E"`` -> ``"RPM"``."""
    parts = source.split(":")
    return parts[1] if len(parts) > 1 else parts[0]


@dataclass
class _SrcStat:
    last_t: float
    rank: tuple
    used: int = 0
    skipped: int = 0


@dataclass
class _Quantity:
    stale_s: float
    sources: dict[str, _SrcStat] = field(default_factory=dict)
    active: str | None = None
    switches: int = 0


class SourceSelector:
    """Chooses, per quantity, which source's measurements are used."""

    def __init__(self, stale_s: dict[str, float] | float = 2.0,
                 type_priority: dict[str, tuple[str, ...]] | None = None) -> None:
        self._stale = stale_s
        self._prio = DEFAULT_TYPE_PRIORITY if type_priority is None else type_priority
        self._q: dict[object, _Quantity] = {}
        self.switched = False  # did the last ``offer`` change the active source?

    def _stale_for(self, key) -> float:
        if isinstance(self._stale, dict):
            k = key[0] if isinstance(key, tuple) else key
            return self._stale.get(k, 2.0)
        return self._stale

    def rank(self, kind: str, source: str, kind_rank: int = 0) -> tuple:
        table = self._prio.get(kind, ())
        typ = source_type(source)
        tr = table.index(typ) if typ in table else len(table)
        return (kind_rank, tr, source)

    def offer(self, key, kind: str, source: str, t_s: float, kind_rank: int = 0) -> bool:
        """Register a measurement; True if it comes from the source to use now."""
        q = self._q.get(key)
        if q is None:
            q = self._q[key] = _Quantity(self._stale_for(key))
        srcs = q.sources
        st = srcs.get(source)
        if st is None:
            st = srcs[source] = _SrcStat(t_s, self.rank(kind, source, kind_rank))
        st.last_t = t_s
        stale = q.stale_s
        best = best_rank = None
        for name, s in srcs.items():
            if t_s - s.last_t <= stale and (best is None or s.rank < best_rank):
                best, best_rank = name, s.rank
        self.switched = False
        if best != q.active:
            if q.active is not None:
                q.switches += 1
                self.switched = True
            q.active = best
        if best == source:
            st.used += 1
            return True
        st.skipped += 1
        return False

    def reset(self) -> None:
        self._q.clear()

    def status(self) -> dict:
        out = {}
        for key, q in self._q.items():
            name = key if isinstance(key, str) else ":".join(str(k) for k in key)
            out[name] = {
                "active": q.active,
                "switches": q.switches,
                "sources": {s: {"last_t_s": st.last_t, "used": st.used, "skipped": st.skipped}
                            for s, st in sorted(q.sources.items(), key=lambda kv: kv[1].rank)},
            }
        return out


__all__ = ["DEFAULT_TYPE_PRIORITY", "SourceSelector", "source_type"]
