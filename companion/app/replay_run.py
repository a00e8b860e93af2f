"""``companion replay``: logs through the same pipeline as a live run, as fast as the CPU
allows, deterministic (the same logs give the same outputs bit for bit)."""

from __future__ import annotations

import sys
import time

from companion.engine.pipeline import Pipeline
from companion.engine.sinks import Sinks
from companion.io.replay import iter_records


def _pace(t_wall_due: float) -> None:
    """Sleep until ``t_wall_due`` (perf_counter time)."""
    ahead = t_wall_due - time.perf_counter()
    if ahead > 0:
        time.sleep(ahead)


def replay(cfg, paths, progress: bool = True, ident_state: dict | None = None,
           until_offset_s: float | None = None, speed: float = 0.0) -> dict:
    """Replay ``paths`` (tlogs / NMEA logs) with ``cfg``; returns a summary dict. With
    ``until_offset_s`` the replay stops that many seconds after the first record.

    ``speed`` > 0 paces the replay at that many log seconds per wall second (for watching it
    on the live page, ``display.web``); 0 runs as fast as the CPU allows. The outputs are the
    same either way."""
    web = None
    if cfg.display.web:
        from companion.display.sink import WebSink
        web = WebSink(cfg)   # WebAddressError (a ValueError): one line from the CLI
    pipe = Pipeline(cfg, ident_state)
    try:
        # no MAVLink advisory encoder: a replay has no link to send PREDPATH / NAMED_VALUE_FLOAT on
        sinks = Sinks(cfg.outputs, sysid=cfg.links.sysid or 1, mavlink=False)
    except BaseException:
        if web is not None:
            web.close()
        raise
    if web is not None:
        sinks.add(web)
        web.bind(pipe)
    stats: dict = {}
    n = 0
    t_wall0 = time.perf_counter()
    last_print = t_wall0
    t_first = t_last = None
    try:
        for rec in iter_records(paths, stats):
            n += 1
            if t_first is None:
                t_first = rec.t_s
            if until_offset_s is not None and rec.t_s - t_first > until_offset_s:
                break
            t_last = rec.t_s
            if speed > 0:
                _pace(t_wall0 + (rec.t_s - t_first) / speed)
            if rec.kind == "tick":
                ev = pipe.advance(rec.t_s)
            elif rec.kind == "nmea":
                ev = pipe.feed_nmea(rec.payload, rec.t_s, rec.source or "nmea0", t_is_source=True)
            else:
                m = rec.payload
                if getattr(m, "_link", 0) == 3:
                    continue  # what a companion sent itself: not an input
                ev = pipe.feed_mavlink(m, rec.t_s)
                veh = pipe.mavlink.vehicle
                if veh and not cfg.links.sysid:
                    sinks.set_sysid(veh["sysid"])
            if ev:
                sinks.handle(ev)
            if progress and n % 2000 == 0:
                now = time.perf_counter()
                if now - last_print > 0.5:
                    last_print = now
                    span = (t_last - t_first) if t_first is not None else 0.0
                    print(f"\rreplay: {n} records, {span:8.1f} s of log, {pipe.n_predictions} predictions",
                          end="", file=sys.stderr, flush=True)
    finally:
        sinks.close()
    wall = time.perf_counter() - t_wall0
    if progress and n:
        print(f"\rreplay: {n} records, {pipe.n_states} states, {pipe.n_predictions} predictions "
              f"in {wall:.1f} s", file=sys.stderr)
    return {"records": n, "states": pipe.n_states, "predictions": pipe.n_predictions,
            "wall_s": wall, "log_s": (t_last - t_first) if t_first is not None else 0.0,
            "tlog_bad": stats.get("tlog_bad", 0), "status": pipe.status(), "pipeline": pipe}
