"""``companion run``: the live process. Thin I/O around the sans-I/O pipeline.

Links (companion.transports) deliver timestamped NMEA lines and MAVLink messages from reader
threads; this loop merges them in receive order, records each to the tlog with exactly the
time it feeds to the pipeline (so ``companion replay`` of that tlog gives the same predictions
bit for bit), and sends the advisory MAVLink messages back on the autopilot link and the
extra outputs. Advisory only: it never arms, changes mode or sends actuator commands; the one
command it sends is MAV_CMD_SET_MESSAGE_INTERVAL (telemetry rates) when configured.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

from companion.mav import mavlink, make_mav
from companion.pipeline import Pipeline
from companion.recording import Recorder
from companion.session import Sinks
from companion.transports import LinkUrlError, open_link

log = logging.getLogger("companion")

# Telemetry the companion needs at the estimator rate from an ArduPilot Rover (protocols.md 5:
# SITL streams everything at 1 Hz by default, far too slow for identification).
REQUESTED_MESSAGES = ("ATTITUDE", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "VFR_HUD",
                      "SERVO_OUTPUT_RAW", "RPM", "SYSTEM_TIME")


def quantise_time(t_s: float) -> float:
    """The time a tlog record can carry exactly: whole microseconds, low two bits clear
    (they hold the link number). Feeding the pipeline this value makes live == replay."""
    return (int(round(t_s * 1e6)) & ~3) / 1e6


def default_model_file(ship_name: str) -> Path:
    base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in ship_name) or "ship"
    return base / "companion" / f"model-{safe}.json"


def save_model_atomic(path: Path, state: dict) -> None:
    """Write-then-rename: a crash mid-write leaves the previous model intact."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(state, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_model(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        log.warning("saved model %s unreadable (%s): starting fresh", path, e)
        return None


class StatusLine:
    """The one-line live status on the terminal (stderr), at most once a second."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet or not sys.stderr.isatty()
        self.last = 0.0

    def show(self, text: str, now: float, force: bool = False) -> None:
        if self.quiet or (now - self.last < 1.0 and not force):
            return
        self.last = now
        cols = 160
        print("\r" + text[:cols].ljust(cols), end="", file=sys.stderr, flush=True)

    def end(self) -> None:
        if not self.quiet:
            print(file=sys.stderr)


def status_text(pipe: Pipeline, rates: dict[str, float]) -> str:
    p = pipe.last_prediction
    model = str(getattr(pipe.model, "status", "waiting")).split(";")[0]
    cur = pipe.current.estimate
    parts = [f"model {model}"]
    if p is not None:
        end = p.path[-1] if p.path else None
        parts.append(f"pred {p.model}{'' if p.valid else ' (invalid)'} end hdg {p.end_heading_deg:.0f}"
                     if end else "pred -")
        parts.append(f"roll max P {p.max_roll_port_deg:.1f} S {p.max_roll_stbd_deg:.1f} deg")
    if cur.valid:
        parts.append(f"current {cur.set_deg:.0f}/{cur.drift_kn:.2f} kn ({cur.mode})")
    parts.append("in " + " ".join(f"{k} {v:.0f}/s" for k, v in rates.items()))
    return " | ".join(parts)


def _interval_request(mav, target_sys: int, name: str, rate_hz: float):
    msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
    return mavlink.MAVLink_command_long_message(
        target_sys, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / rate_hz, 0, 0, 0, 0, 0)


def run_live(cfg, quiet: bool = False, fresh: bool = False, duration_s: float | None = None,
             stop: threading.Event | None = None, stop_when=None) -> int:
    """Run until SIGINT/SIGTERM, ``duration_s``, ``stop`` is set or ``stop_when()`` is true."""
    stop = stop or threading.Event()
    out = cfg.outputs
    model_path = Path(out.model_file) if out.model_file else default_model_file(cfg.ship.name)
    ident_state = None if fresh else load_model(model_path)
    if ident_state is not None:
        log.info("warm start from %s", model_path)
    try:
        pipe = Pipeline(cfg, ident_state)
    except (KeyError, ValueError, TypeError) as e:
        log.warning("saved model %s does not fit this configuration (%s): starting fresh", model_path, e)
        pipe = Pipeline(cfg, None)
    sysid = cfg.links.sysid or 1
    sinks = Sinks(out, sysid=sysid)
    recorder = Recorder(out.tlog or None, out.nmea_capture or None, sysid=sysid)

    links = []
    try:
        for k, url in enumerate(cfg.links.nmea):
            links.append(("nmea", k, open_link(url, "nmea", name=f"nmea{k}")))
        mav_link = None
        if cfg.links.mavlink:
            mav_link = open_link(cfg.links.mavlink, "mavlink", name="mav", source_system=sysid)
            links.append(("mavlink", 0, mav_link))
        outs = [open_link(u, "mavlink", name=f"out{k}", source_system=sysid) for k, u in enumerate(cfg.links.out)]
        nmea_outs = []
        if out.nmea_out:
            from sim_bridge.links import open_link as open_out_link
            nmea_outs = [open_out_link(u, default_port=10110, default_baud=4800) for u in out.nmea_out]
    except (LinkUrlError, ValueError, OSError) as e:
        print(f"companion run: {e}", file=sys.stderr)
        for _, _, ln in links:
            ln.stop()
        sinks.close()
        recorder.close()
        return 2
    if not links:
        print("companion run: no input: give --nmea URL and/or --mavlink URL", file=sys.stderr)
        sinks.close()
        recorder.close()
        return 2

    def _term(_signo, _frame):
        stop.set()

    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, _term)

    def send(packets: list[bytes], t_log: float) -> None:
        for pkt in packets:
            if mav_link is not None:
                mav_link.send(pkt)
            for o in outs:
                o.send(pkt)
            recorder.mavlink_out(t_log, pkt)

    status = StatusLine(quiet)
    counts = {"nmea": 0, "mavlink": 0}
    rates = {"nmea": 0.0, "mavlink": 0.0}
    t_start = time.time()
    next_hb = next_save = next_req = t_start
    last_rate_t, last_counts = t_start, dict(counts)
    vehicle_sysid = None
    mav_enc = make_mav(sysid, 191)
    rc = 0
    try:
        while not stop.is_set():
            now = time.time()
            if duration_s is not None and now - t_start >= duration_s:
                break
            if stop_when is not None and stop_when():
                break
            batch = []
            for kind, k, ln in links:
                for t_rx, payload in ln.drain():
                    batch.append((t_rx, kind, k, payload))
            if not batch:
                time.sleep(0.005)
            batch.sort(key=lambda b: b[0])  # stable: equal times keep link order
            for t_rx, kind, k, payload in batch:
                t = quantise_time(t_rx)
                counts[kind] += 1
                if kind == "nmea":
                    recorder.nmea(t, payload, k)
                    ev = pipe.feed_nmea(payload, t, f"nmea{k}")
                else:
                    if payload.get_type() == "BAD_DATA":
                        continue
                    recorder.mavlink_in(t, payload)
                    ev = pipe.feed_mavlink(payload, t)
                if ev:
                    send(sinks.handle(ev), t)
                    for line in sinks.take_nmea():
                        for o in nmea_outs:
                            o.send((line + "\r\n").encode("ascii", "replace"))
            veh = pipe.mavlink.vehicle
            if veh and veh.get("sysid") != vehicle_sysid and not cfg.links.sysid:
                vehicle_sysid = veh["sysid"]
                sinks.set_sysid(vehicle_sysid)
                mav_enc = make_mav(vehicle_sysid, 191)
                log.info("vehicle: sysid %s type %s autopilot %s", vehicle_sysid, veh.get("type"), veh.get("autopilot"))
                next_req = now
            now = time.time()
            if now >= next_hb:
                next_hb = now + 1.0
                hb = sinks.heartbeat()
                if hb:
                    send([hb], quantise_time(now))
            if (cfg.links.request_rates and mav_link is not None and vehicle_sysid is not None
                    and now >= next_req):
                next_req = now + 30.0  # re-request: an autopilot reboot forgets intervals
                send([_interval_request(mav_enc, vehicle_sysid, n, cfg.links.request_rate_hz).pack(mav_enc)
                      for n in REQUESTED_MESSAGES], quantise_time(now))
            if now >= next_save:
                next_save = now + 60.0
                _save(model_path, pipe)
            if now - last_rate_t >= 1.0:
                rates = {k: (counts[k] - last_counts[k]) / (now - last_rate_t) for k in counts}
                last_rate_t, last_counts = now, dict(counts)
                status.show(status_text(pipe, rates), now)
    except KeyboardInterrupt:
        pass
    except Exception:  # a bug: say so, but still save and close everything below
        log.exception("companion stopped by an internal error")
        rc = 1
    finally:
        status.end()
        for _, _, ln in links:
            ln.stop()
        for o in outs:
            o.stop()
        for o in nmea_outs:
            o.close()
        _save(model_path, pipe)
        sinks.close()
        recorder.close()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    log.info("companion: %d NMEA lines, %d MAVLink messages, %d states, %d predictions; model saved to %s",
             counts["nmea"], counts["mavlink"], pipe.n_states, pipe.n_predictions, model_path)
    return rc


def _save(path: Path, pipe: Pipeline) -> None:
    if pipe.ident is None or pipe.n_states == 0:
        return
    try:
        save_model_atomic(path, pipe.ident.to_dict())
    except OSError as e:
        log.warning("cannot save the model to %s: %s", path, e)
