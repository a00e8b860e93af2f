"""``companion run``: the live process. Thin I/O around the sans-I/O pipeline.

Links (companion.io.transports) deliver timestamped NMEA lines and MAVLink messages from reader
threads; this loop merges them in receive order, records each to the tlog with exactly the
time it feeds to the pipeline (so ``companion replay`` of that tlog gives the same predictions
bit for bit), and sends the advisory MAVLink messages back on the autopilot link and the
extra outputs. Advisory only: it never arms, changes mode or sends actuator commands; the one
command it sends is MAV_CMD_SET_MESSAGE_INTERVAL (telemetry rates) when configured.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import queue
import signal
import sys
import threading
import time
from pathlib import Path

from companion.core.mav import make_mav, mavlink
from companion.engine.pipeline import Pipeline
from companion.engine.sinks import Sinks
from companion.io.recording import Recorder
from companion.io.transports import LinkUrlError, open_link, parse_url

log = logging.getLogger("companion")

# Telemetry the companion needs at the estimator rate from an ArduPilot Rover (docs/protocols.md 5:
# SITL streams everything at 1 Hz by default, far too slow for identification).
TICK_AFTER_S = 1.0  # with no input for this long, advance the estimator clock every so often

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
        raw = path.read_bytes()
        state = json.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        log.warning("saved model %s unreadable (%s): starting fresh", path, e)
        return None
    if not isinstance(state, dict) or not state:
        log.warning("saved model %s holds no model: starting fresh", path)
        return None
    state_digest = hashlib.sha256(raw).hexdigest()[:16]
    log.info("warm start from %s (sha256 %s)", path, state_digest)
    return state


class _Sender:
    """Sends packets on one output link from its own thread.

    pymavlink's TCP client reconnects *inside* ``write`` (mavtcp.reconnect: retries with
    1 s sleeps), so a dropped autopilot link would stall the whole processing loop for
    seconds per packet. The loop only queues; a full queue (the link is stuck) drops the
    newest packets and counts them."""

    def __init__(self, link, maxsize: int = 2000) -> None:
        self.link = link
        self.dropped = 0
        self._q: queue.Queue = queue.Queue(maxsize=maxsize)
        self._t = threading.Thread(target=self._run, name=f"send-{link.name}", daemon=True)
        self._t.start()

    def send(self, pkt: bytes) -> None:
        try:
            self._q.put_nowait(pkt)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        while True:
            pkt = self._q.get()
            if pkt is None:
                return
            try:
                self.link.send(pkt)
            except Exception as e:  # noqa: BLE001 - a sender must never die
                log.warning("send on %s failed: %s", self.link.name, e)

    def stop(self, timeout_s: float = 1.0) -> None:
        """Flush what is queued (bounded by ``timeout_s``), then end the thread."""
        try:
            self._q.put(None, timeout=timeout_s)
        except queue.Full:
            pass
        self._t.join(timeout_s)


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


def _check_urls(cfg) -> str | None:
    """Every link URL parsed before anything starts: the first error as one line, or None."""
    from companion.io.links import UrlError
    from companion.io.links import parse_url as parse_out_url
    try:
        for u in list(cfg.links.nmea) + ([cfg.links.mavlink] if cfg.links.mavlink else []) + list(cfg.links.out):
            parse_url(u)
        for u in cfg.outputs.nmea_out:
            parse_out_url(u, default_port=10110, default_baud=4800)
    except (LinkUrlError, UrlError) as e:
        return str(e)
    if not cfg.links.nmea and not cfg.links.mavlink:
        return "no input: give --nmea URL and/or --mavlink URL"
    return None


def run_live(cfg, quiet: bool = False, fresh: bool = False, duration_s: float | None = None,
             stop: threading.Event | None = None, stop_when=None) -> int:
    """Run until SIGINT/SIGTERM, ``duration_s``, ``stop`` is set or ``stop_when()`` is true.

    Exit code 0, 2 for a user mistake (bad URL, an output that cannot be opened: one line on
    stderr, nothing started), 1 for an internal error (logged, state still saved)."""
    stop = stop or threading.Event()
    out = cfg.outputs
    err = _check_urls(cfg)
    if err:
        print(f"companion run: {err}", file=sys.stderr)
        return 2
    sysid = cfg.links.sysid or 1
    sinks = recorder = None
    try:
        sinks = Sinks(out, sysid=sysid)
        recorder = Recorder(out.tlog or None, out.nmea_capture or None, sysid=sysid)
    except OSError as e:
        if sinks is not None:
            sinks.close()
        print(f"companion run: cannot open {e.filename or 'an output file'}: {e.strerror or e}", file=sys.stderr)
        return 2
    links = []
    outs = []
    nmea_outs = []
    try:
        for k, url in enumerate(cfg.links.nmea):
            links.append(("nmea", k, open_link(url, "nmea", name=f"nmea{k}")))
        mav_link = None
        if cfg.links.mavlink:
            mav_link = open_link(cfg.links.mavlink, "mavlink", name="mav", source_system=sysid)
            links.append(("mavlink", 0, mav_link))
        outs = [open_link(u, "mavlink", name=f"out{k}", source_system=sysid) for k, u in enumerate(cfg.links.out)]
        if out.nmea_out:
            from companion.io.links import open_link as open_out_link
            for u in out.nmea_out:
                try:
                    nmea_outs.append(open_out_link(u, default_port=10110, default_baud=4800))
                except OSError as e:
                    raise OSError(f"cannot open the NMEA output {u}: {e.strerror or e}") from None
    except (LinkUrlError, ValueError, OSError) as e:
        print(f"companion run: {e}", file=sys.stderr)
        for ln in [ln for _, _, ln in links] + outs:
            ln.stop()
        for o in nmea_outs:
            o.close()
        sinks.close()
        recorder.close()
        return 2

    # The saved model: loaded only once every argument has proved usable.
    model_path = Path(out.model_file) if out.model_file else default_model_file(cfg.ship.name)
    ident_state = None if fresh else load_model(model_path)
    try:
        pipe = Pipeline(cfg, ident_state)
    except Exception as e:  # noqa: BLE001 - a stale or foreign model file never stops a run
        log.warning("saved model %s does not fit this configuration (%s): starting fresh", model_path, e)
        pipe = Pipeline(cfg, None)

    def _term(_signo, _frame):
        stop.set()

    old_term = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, _term)

    mav_sender = _Sender(mav_link) if mav_link is not None else None
    out_senders = [_Sender(o) for o in outs]

    def send(packets: list[bytes], t_log: float, autopilot_only: bool = False) -> None:
        """Advisory packets go to the autopilot link and every extra output; commands to
        the autopilot (``autopilot_only``) never to the outputs (a ground station)."""
        for pkt in packets:
            if mav_sender is not None:
                mav_sender.send(pkt)
            if not autopilot_only:
                for o in out_senders:
                    o.send(pkt)
            recorder.mavlink_out(t_log, pkt)

    status = StatusLine(quiet)
    counts = {"nmea": 0, "mavlink": 0}
    rates = {"nmea": 0.0, "mavlink": 0.0}
    t_start = time.time()
    next_hb = next_save = next_req = next_tick = last_input_t = t_start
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
            for o in outs:
                o.drain()  # what ground stations send back is not an input; keep the queue empty
            if not batch:
                time.sleep(0.005)
                if (not pipe.source_clock and now - last_input_t >= TICK_AFTER_S
                        and now >= next_tick):
                    # Nothing heard: advance the estimator clock anyway, so lost sensors are
                    # flagged (and said as STATUSTEXT); logged, so replay ticks the same.
                    next_tick = now + TICK_AFTER_S
                    t = quantise_time(now)
                    recorder.tick(t)
                    ev = pipe.advance(t)
                    if ev:
                        send(sinks.handle(ev), t)
            else:
                last_input_t = now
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
                      for n in REQUESTED_MESSAGES], quantise_time(now), autopilot_only=True)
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
        for s in ([mav_sender] if mav_sender is not None else []) + out_senders:
            s.stop()
        for _, _, ln in links:
            ln.stop()
        for o in outs:
            o.stop()
        for o in nmea_outs:
            o.close()
        saved = _save(model_path, pipe)
        sinks.close()
        recorder.close()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    dropped = sum(s.dropped for s in ([mav_sender] if mav_sender is not None else []) + out_senders)
    log.info("companion: %d NMEA lines, %d MAVLink messages, %d states, %d predictions%s; %s",
             counts["nmea"], counts["mavlink"], pipe.n_states, pipe.n_predictions,
             f", {dropped} packets not sent (output stuck)" if dropped else "",
             f"model saved to {model_path}" if saved else "model not saved (nothing identified)")
    return rc


def _save(path: Path, pipe: Pipeline) -> bool:
    """Save the identified model (atomically); True when written."""
    if pipe.ident is None or pipe.n_states == 0:
        return False
    try:
        save_model_atomic(path, pipe.ident.to_dict())
    except OSError as e:
        log.warning("cannot save the model to %s: %s", path, e)
        return False
    return True
