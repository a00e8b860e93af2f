"""When the live loop does its periodic work (docs/architecture.md "Live loop"): pure timers
on the wall clock, no I/O, so they are unit-tested with a fake clock.

- ``tick``: with no input for ``tick_after_s``, advance the estimator clock once per
  ``tick_after_s`` so lost sensors are flagged (receive clock only: on the sender's clock
  there is no time to advance to);
- ``heartbeat``: our HEARTBEAT, 1 Hz (MAVLink's convention);
- ``request``: MAV_CMD_SET_MESSAGE_INTERVAL again every ``request_s`` (an autopilot reboot
  forgets intervals), at once when a vehicle appears (:meth:`request_now`);
- ``save``: the identified model, every ``save_s``;
- ``status``: the status line and input rates, every ``status_s``.
"""

from __future__ import annotations

from typing import NamedTuple


class Due(NamedTuple):   # one per loop pass: a tuple is the cheapest record
    tick: bool = False
    heartbeat: bool = False
    request: bool = False
    save: bool = False
    status: bool = False


class Scheduler:
    def __init__(self, t0_s: float, source_clock: bool = False, tick_after_s: float = 1.0,
                 heartbeat_s: float = 1.0, request_s: float = 30.0, save_s: float = 60.0,
                 status_s: float = 1.0) -> None:
        self.source_clock = source_clock
        self.tick_after_s = tick_after_s
        self.heartbeat_s = heartbeat_s
        self.request_s = request_s
        self.save_s = save_s
        self.status_s = status_s
        self.last_input_s = t0_s
        self.next_tick_s = t0_s
        self.next_heartbeat_s = t0_s
        self.next_request_s = t0_s
        self.next_save_s = t0_s
        self.next_status_s = t0_s + status_s

    def input_seen(self, now_s: float) -> None:
        self.last_input_s = now_s

    def request_now(self, now_s: float) -> None:
        self.next_request_s = now_s

    def tick_due(self, now_s: float) -> bool:
        """An estimator tick is due (and taken: the next one is ``tick_after_s`` later)."""
        if self.source_clock or now_s - self.last_input_s < self.tick_after_s or now_s < self.next_tick_s:
            return False
        self.next_tick_s = now_s + self.tick_after_s
        return True

    def due(self, now_s: float, can_request: bool = True) -> Due:
        """The periodic jobs due at ``now_s`` (each taken: its timer moves on)."""
        hb = now_s >= self.next_heartbeat_s
        if hb:
            self.next_heartbeat_s = now_s + self.heartbeat_s
        req = can_request and now_s >= self.next_request_s
        if req:
            self.next_request_s = now_s + self.request_s
        save = now_s >= self.next_save_s
        if save:
            self.next_save_s = now_s + self.save_s
        st = now_s >= self.next_status_s
        if st:
            self.next_status_s = now_s + self.status_s
        return Due(heartbeat=hb, request=req, save=save, status=st)

    def timeout_s(self, now_s: float, can_request: bool = True, cap_s: float = 1.0) -> float:
        """How long the loop may sleep on its links before something is due (0..cap_s)."""
        t = min(self.next_heartbeat_s, self.next_save_s, self.next_status_s)
        if can_request:
            t = min(t, self.next_request_s)
        if not self.source_clock:
            t = min(t, max(self.last_input_s + self.tick_after_s, self.next_tick_s))
        return max(0.0, min(cap_s, t - now_s))


__all__ = ["Due", "Scheduler"]
