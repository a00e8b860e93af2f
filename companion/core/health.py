"""Bad-input accounting: counters per kind plus rate-limited logging of the offending line
(counted per kind, logged rate-limited, never a crash).

Rate limiting runs on the *input's* time (the ``t_s`` passed in), not the wall clock, so a
replay logs the same lines every time (determinism) and a fast replay is not silenced.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass


@dataclass
class HealthConfig:
    log_interval_s: float = 10.0   # at most one log line per kind per this much input time
    max_line_chars: int = 120      # offending lines are cut to this length in the log


class Health:
    """Counters per kind; ``bad(kind, t_s, line)`` counts and maybe logs."""

    def __init__(self, name: str, cfg: HealthConfig | None = None,
                 logger: logging.Logger | None = None) -> None:
        self.cfg = cfg or HealthConfig()
        self.counts: Counter[str] = Counter()
        self._log = logger or logging.getLogger(f"companion.{name}")
        self._last_log_t: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()

    def count(self, kind: str, n: int = 1) -> None:
        self.counts[kind] += n

    def bad(self, kind: str, t_s: float, line: object = "", level: int = logging.WARNING) -> None:
        """Count one bad item of ``kind`` and log it unless logged within the interval."""
        self.counts[kind] += 1
        last = self._last_log_t.get(kind)
        if last is not None and 0.0 <= t_s - last < self.cfg.log_interval_s:
            self._suppressed[kind] += 1
            return
        self._last_log_t[kind] = t_s
        more = self._suppressed.pop(kind, 0)
        text = line if isinstance(line, str) else repr(line)
        text = text.strip()[: self.cfg.max_line_chars]
        extra = f" (+{more} more since last report)" if more else ""
        self._log.log(level, "%s at t=%.3f: %r%s", kind, t_s, text, extra)

    def snapshot(self) -> dict[str, int]:
        return dict(sorted(self.counts.items()))


__all__ = ["Health", "HealthConfig"]
