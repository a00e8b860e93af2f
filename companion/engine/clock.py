"""Times from outside are data: validate them before they reach the estimator grid
(docs/design.md sec. 1, "one time base"; Pollard 2003 sec. V.G samples on a fixed grid).

Every time the pipeline is fed (a receive time, an NMEA TAG-block ``c:``, a MAVLink
``time_boot_ms``) belongs to one *clock* (the local receive clock, or one sender). A
:class:`ClockGuard` maps each clock onto one monotone *pipeline time*:

- a non-finite time is dropped (counted);
- a step of a clock that its own history does not explain (backwards by more than
  ``tolerance_s``, forward by more than ``max_jump_s`` beyond what the receive clock
  advanced, or a sender time more than ``max_offset_s`` from the receive clock) is a
  *candidate*: dropped, and kept in mind. If the clock's later readings continue from the
  candidate for ``confirm_s`` of its own time, the clock really jumped (a restarted sender,
  concatenated logs, a wrong RTC): it is accepted, and when it went backwards or is absurd it
  is re-based onto the pipeline time (the estimator continues; the filters restart on the new
  data). If a reading continues the old time base instead, the candidate was a bad time
  (counted as an outlier);
- so one bad datagram can neither freeze nor stall the grid, and a pipeline time never goes
  backwards by more than ``tolerance_s`` (which the pre-filter drops as late data).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class ClockVerdict:
    """What the guard made of one reading: ``t_s`` the pipeline time (None: dropped) and a
    warning to tell (None: nothing new)."""

    t_s: float | None
    warning: str | None = None
    restarted: bool = False   # a clock jump was confirmed: time-dependent state should restart


@dataclass
class _Track:
    shift_s: float = 0.0                 # pipeline time = clock time + shift
    last_src: float | None = None
    last_rx: float | None = None
    cand_src: float | None = None        # an unexplained reading waiting for confirmation
    cand_rx: float | None = None


@dataclass
class ClockGuard:
    """See the module docstring. ``reading(key, t_src, t_rx)``: ``t_rx`` is the local receive
    time when it is independent of ``t_src`` (live ``--clock source``), else None."""

    tolerance_s: float = 2.0
    max_jump_s: float = 30.0
    max_offset_s: float = 3.2e8           # about ten years
    confirm_s: float = 0.5                # a new time base must run this long to be believed
    counts: dict[str, int] = field(default_factory=dict)
    t_max: float | None = None            # newest pipeline time handed out
    _tracks: dict[str, _Track] = field(default_factory=dict)

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    def _unexplained(self, tr: _Track, t: float, rx: float | None) -> bool:
        if self._absurd(tr, t, rx):
            return True
        if tr.last_src is None:
            return False
        d_src = t - tr.last_src
        d_rx = max(rx - tr.last_rx, 0.0) if rx is not None and tr.last_rx is not None else 0.0
        return d_src < -self.tolerance_s or d_src - d_rx > self.max_jump_s

    def _absurd(self, tr: _Track, t: float, rx: float | None) -> bool:
        return rx is not None and self.max_offset_s > 0 and abs(t + tr.shift_s - rx) > self.max_offset_s

    def _continues(self, t: float, rx: float | None, t0: float, rx0: float | None) -> bool:
        d_src = t - t0
        d_rx = max(rx - rx0, 0.0) if rx is not None and rx0 is not None else 0.0
        return -self.tolerance_s <= d_src <= d_rx + self.max_jump_s

    def reading(self, key: str, t_src: float, t_rx: float | None = None) -> ClockVerdict:
        if not math.isfinite(t_src) or (t_rx is not None and not math.isfinite(t_rx)):
            self._count("non_finite")
            return ClockVerdict(None, f"TIME: {key} time not finite, dropped")
        tr = self._tracks.get(key)
        if tr is None:
            tr = self._tracks[key] = _Track()
        elif t_rx is None and tr.cand_src is None and tr.last_src is not None:
            # the common case (no receive time, no candidate): _unexplained and _accept inline
            d_src = t_src - tr.last_src
            if not (d_src < -self.tolerance_s or d_src > self.max_jump_s):
                tr.last_src, tr.last_rx = t_src, None
                t = t_src + tr.shift_s
                if self.t_max is None or t > self.t_max:
                    self.t_max = t
                return ClockVerdict(t)
        if not self._unexplained(tr, t_src, t_rx):
            if tr.cand_src is not None:
                self._count("outlier")   # the old base continued: the candidate was one bad time
                tr.cand_src = tr.cand_rx = None
            return self._accept(tr, t_src, t_rx)
        if tr.cand_src is not None and self._continues(t_src, t_rx, tr.cand_src, tr.cand_rx):
            if t_src - tr.cand_src < self.confirm_s:
                # several lines with one bad time (one datagram) are no evidence: wait for the
                # new time base to run on
                self._count("unexplained")
                return ClockVerdict(None)
            # The new time base ran on consistently: the clock really jumped.
            back = tr.last_src is not None and t_src < tr.last_src
            absurd = self._absurd(tr, t_src, t_rx)
            jump = t_src - tr.last_src if tr.last_src is not None else math.nan
            tr.cand_src = tr.cand_rx = None
            if back or absurd or tr.last_src is None:
                anchor = self.t_max if self.t_max is not None else t_src
                if absurd and (self.t_max is None or abs(self.t_max - t_rx) > self.max_offset_s):
                    anchor = t_rx
                tr.shift_s = anchor - t_src
                self._count("rebased")
                what = "far off the receive clock" if absurd else f"jumped {jump:+.0f} s"
                v = self._accept(tr, t_src, t_rx)
                return ClockVerdict(v.t_s, f"TIME: {key} clock {what}: re-based", restarted=True)
            self._count("jump_forward")
            v = self._accept(tr, t_src, t_rx)
            return ClockVerdict(v.t_s, f"TIME: {key} clock jumped {jump:+.0f} s", restarted=False)
        tr.cand_src, tr.cand_rx = t_src, t_rx
        self._count("unexplained")
        return ClockVerdict(None, f"TIME: {key} time {t_src:.0f} not plausible, dropped")

    def _accept(self, tr: _Track, t_src: float, t_rx: float | None) -> ClockVerdict:
        tr.last_src, tr.last_rx = t_src, t_rx
        t = t_src + tr.shift_s
        if self.t_max is None or t > self.t_max:
            self.t_max = t
        return ClockVerdict(t)

    def status(self) -> dict:
        return {"counts": dict(sorted(self.counts.items())),
                "shift_s": {k: tr.shift_s for k, tr in sorted(self._tracks.items()) if tr.shift_s}}


__all__ = ["ClockGuard", "ClockVerdict"]
