"""``companion run``: the live process. Thin I/O around the sans-I/O pipeline.

Three parts (docs/architecture.md "Live loop"): the links (companion.app.live_links: reader
threads deliver timestamped NMEA lines and MAVLink messages to one inbox; sending never
blocks), the timers (companion.app.scheduler) and the sinks (companion.engine.sinks). The
loop, :class:`LiveSession`, sleeps on the inbox until input arrives or a timer is due, feeds
the input in receive order to the pipeline, records each item to the tlog with exactly the
time it feeds (so ``companion replay`` of that tlog gives the same predictions bit for bit),
and sends the advisory MAVLink messages back on the autopilot link and the extra outputs.
Advisory only: it never arms, changes mode or sends actuator commands; the one command it
sends is MAV_CMD_SET_MESSAGE_INTERVAL (telemetry rates) when configured, with
PARAM_REQUEST_READ of SERVO1..4_FUNCTION (read-only: rudder or skid steering).
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from companion.app.config import vessel_identity
from companion.app.live_links import Input, LiveLinks, check_urls
from companion.app.model_store import ModelStore, default_model_file
from companion.app.scheduler import Scheduler
from companion.core.mav import COMPANION_COMPID, load_signing_key, make_mav, mavlink, setup_signing
from companion.engine.pipeline import Pipeline
from companion.engine.sinks import Sinks
from companion.inputs.mavlink import SERVO_FUNCTION_PARAMS
from companion.io.links import LinkUrlError
from companion.io.recording import Recorder
from companion.predict.trust import is_trial_request

log = logging.getLogger("companion")

# Telemetry the companion needs at the estimator rate from an ArduPilot Rover (docs/protocols.md 5:
# SITL streams everything at 1 Hz by default, far too slow for identification).
TICK_AFTER_S = 1.0  # with no input for this long, advance the estimator clock every so often
SILENT_LINK_S = 10.0  # an input link that has delivered nothing for this long is told about once
LOSS_REPORT_S = 60.0  # losses (receive drops, queue full, bad signatures) told at most this often
# ``companion run`` takes its input in passes at most this often: each wake-up of a thread costs
# tens of microseconds of CPU on a loaded board whatever it does, so the loop collects what the
# readers stamped meanwhile (receive times are taken by the readers, not by the loop) instead of
# waking for every line; outputs are at most this much later (predictions come once a second).
PASS_PERIOD_S = 0.1

REQUESTED_MESSAGES = ("ATTITUDE", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "VFR_HUD",
                      "SERVO_OUTPUT_RAW", "RPM", "SYSTEM_TIME")


def quantise_time(t_s: float) -> float:
    """The time a tlog record can carry exactly: whole microseconds, low two bits clear
    (they hold the link number). Feeding the pipeline this value makes live == replay."""
    return (int(round(t_s * 1e6)) & ~3) / 1e6


class StatusLine:
    """The one-line live status on the terminal (stderr); the loop calls ``show`` every
    ``outputs.status_every_s``."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet or not sys.stderr.isatty()

    def show(self, text: str) -> None:
        if self.quiet:
            return
        cols = 160
        print("\r" + text[:cols].ljust(cols), end="", file=sys.stderr, flush=True)

    def end(self) -> None:
        if not self.quiet:
            print(file=sys.stderr)


def status_text(pipe: Pipeline, rates: dict[str, float], losses: dict[str, int] | None = None) -> str:
    """The status line: model, prediction, current, input rates and every loss counted."""
    p = pipe.last_prediction
    model = str(getattr(pipe.model, "status", "waiting")).split(";")[0]
    cur = pipe.current.estimate
    parts = [f"model {model}"]
    if p is not None:
        end = p.path[-1] if p.path else None
        parts.append(f"pred {p.model}{'' if p.valid else ' (invalid)'} end hdg {p.end_heading_deg:.0f}"
                     if end else "pred -")
        parts.append(f"roll max P {p.max_roll_port_deg:.1f} S {p.max_roll_stbd_deg:.1f} deg")
        if p.cross_hw_m:   # the corridor at the horizon (companion.predict.corridor)
            parts.append(f"{100 * p.corridor_p:.0f}% +-{p.cross_hw_m[-1]:.0f} m across")
        if p.rudder_adv_port_deg == p.rudder_adv_port_deg:   # roll-limited rudder advice is on
            parts.append(f"rudder max P {p.rudder_adv_port_deg:.0f} S {p.rudder_adv_stbd_deg:.0f} deg")
    if cur.valid:
        parts.append(f"current {cur.set_deg:.0f}/{cur.drift_kn:.2f} kn ({cur.mode})")
    parts.append(f"sway {pipe.sway_source}")
    parts.append("in " + " ".join(f"{k} {v:.0f}/s" for k, v in rates.items()))
    lost = {"no sender time": pipe.unclocked, **(losses or {})}
    if any(lost.values()):
        parts.append("lost " + " ".join(f"{k} {v}" for k, v in lost.items() if v))
    return " | ".join(parts)


def interval_request(mav, target_sys: int, name: str, rate_hz: float):
    """MAV_CMD_SET_MESSAGE_INTERVAL for message ``name`` at ``rate_hz`` (to the autopilot)."""
    msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
    return mavlink.MAVLink_command_long_message(
        target_sys, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / rate_hz, 0, 0, 0, 0, 0)


class LiveSession:
    """One live run: the pipeline between the links and the sinks, driven by the scheduler.

    ``step(now)`` is one pass of the loop (wait for input at most until the next timer, feed
    it, do what is due) so tests drive it with their own links and clock. ``pass_period_s``
    (wall clock, 0 in tests): a pass starts at least this long after the previous one."""

    def __init__(self, cfg, pipe: Pipeline, links: LiveLinks, sinks: Sinks, recorder: Recorder,
                 store: ModelStore | Path, status: StatusLine, clock: Callable[[], float] = time.time,
                 signing_key: bytes | None = None, pass_period_s: float = 0.0) -> None:
        self.cfg = cfg
        self.pipe = pipe
        self.links = links
        self.sinks = sinks
        self.recorder = recorder
        # a ModelStore, or just the model file's path (tests, embedders)
        self.store = store if isinstance(store, ModelStore) else ModelStore(Path(store))
        self.status = status
        self.clock = clock
        now = clock()
        self.sched = Scheduler(now, source_clock=pipe.source_clock, tick_after_s=TICK_AFTER_S,
                               status_s=cfg.outputs.status_every_s)
        self.counts = {"nmea": 0, "mavlink": 0}
        self.rates = {"nmea": 0.0, "mavlink": 0.0}
        self._last_counts = dict(self.counts)
        self._last_rate_s = now
        self.vehicle_sysid: int | None = None
        self.signing_key = signing_key
        self._mav_enc = self._encoder(cfg.links.sysid or 1)
        self._t_start = now
        self._silent_told: set[str] = set()
        self._losses_told: dict[str, int] = {}
        self._next_loss_report = now
        self.pass_period_s = pass_period_s
        self._next_pass_mono = 0.0

    def _encoder(self, sysid: int):
        """Packs our commands (rate requests) as (sysid, COMPANION_COMPID), signed if asked."""
        enc = make_mav(sysid, COMPANION_COMPID)
        if self.signing_key is not None:
            setup_signing(enc, self.signing_key)
        return enc

    # -- sending ---------------------------------------------------------------------------
    def send(self, packets: list[bytes], t_log: float, autopilot_only: bool = False) -> None:
        """Advisory packets go to the autopilot link and every extra output; commands to
        the autopilot (``autopilot_only``) never to the outputs (a ground station)."""
        for pkt in packets:
            self.links.send_autopilot(pkt)
            if not autopilot_only:
                self.links.send_outputs(pkt)
            self.recorder.mavlink_out(t_log, pkt)

    def publish(self, events, t_log: float) -> None:
        if events:
            self.send(self.sinks.handle(events), t_log)
            self.links.send_nmea(self.sinks.take_nmea())

    # -- input -----------------------------------------------------------------------------
    def feed(self, item: Input) -> None:
        if item.kind == "gcs":   # a ground station: only a trial request is an input
            if not is_trial_request(item.payload):
                return
            item = Input(item.t_rx_s, "mavlink", 0, item.payload)
        t = quantise_time(item.t_rx_s)
        self.counts[item.kind] += 1
        if item.kind == "nmea":
            self.recorder.nmea(t, item.payload, item.source_index)
            ev = self.pipe.feed_nmea(item.payload, t, f"nmea{item.source_index}")
        else:
            self.recorder.mavlink_in(t, item.payload)
            ev = self.pipe.feed_mavlink(item.payload, t)
        self.publish(ev, t)

    def tick(self, now: float) -> None:
        """Nothing heard: advance the estimator clock anyway, so lost sensors are flagged (and
        said as STATUSTEXT); logged, so replay ticks the same."""
        t = quantise_time(now)
        self.recorder.tick(t)
        self.publish(self.pipe.advance(t), t)

    def _follow_vehicle(self, now: float) -> None:
        veh = self.pipe.mavlink.vehicle
        if veh and veh.get("sysid") != self.vehicle_sysid:
            self.vehicle_sysid = veh["sysid"]
            if not self.cfg.links.sysid:  # speak as the vehicle's onboard computer
                self.sinks.set_sysid(self.vehicle_sysid)
                self._mav_enc = self._encoder(self.vehicle_sysid)
            log.info("vehicle: sysid %s type %s autopilot %s", self.vehicle_sysid, veh.get("type"),
                     veh.get("autopilot"))
            self.sched.request_now(now)  # rate requests whatever links.sysid is

    # -- timers ----------------------------------------------------------------------------
    def _can_request(self) -> bool:
        return (self.cfg.links.request_rates and self.links.autopilot is not None
                and self.vehicle_sysid is not None)

    def periodic(self, now: float) -> None:
        due = self.sched.due(now, self._can_request())
        if due.heartbeat:
            hb = self.sinks.heartbeat()
            if hb:
                self.send([hb], quantise_time(now))
        if due.request:
            enc = self._mav_enc
            reqs = [interval_request(enc, self.vehicle_sysid, n, self.cfg.links.request_rate_hz)
                    for n in REQUESTED_MESSAGES]
            if self.cfg.mavlink_in.servo.steering == "auto":  # read-only: how the boat steers
                reqs += [mavlink.MAVLink_param_request_read_message(self.vehicle_sysid, 1, p.encode(), -1)
                         for p in SERVO_FUNCTION_PARAMS]
            self.send([m.pack(enc) for m in reqs], quantise_time(now), autopilot_only=True)
        if due.save or self.store.due(self.pipe, now):
            self.store.save(self.pipe)
        if due.status:
            self._check_links(now)
            dt = now - self._last_rate_s
            self.rates = {k: (self.counts[k] - self._last_counts[k]) / dt for k in self.counts}
            self._last_counts, self._last_rate_s = dict(self.counts), now
            if not self.status.quiet:
                self.status.show(status_text(self.pipe, self.rates, self.links.losses()))

    def _check_links(self, now: float) -> None:
        """Tell (log + STATUSTEXT, so also in the tlog) about an input link that never
        delivered anything (an autopilot that connects and never sends) and new losses."""
        for ln in self.links.inputs:
            if (ln.last_rx_s is None and ln.name not in self._silent_told
                    and now - self._t_start >= SILENT_LINK_S):
                self._silent_told.add(ln.name)
                state = "connected but " if ln.connected else ""
                self.send(self.sinks.tell(f"LINK: {ln.name} {state}silent for {SILENT_LINK_S:.0f} s ({ln.url})"),
                          quantise_time(now))
        if now < self._next_loss_report:
            return
        lost = self.links.losses()
        new = {k: v - self._losses_told.get(k, 0) for k, v in lost.items()
               if k != "send_dropped_bytes" and v > self._losses_told.get(k, 0)}
        if new:
            self._losses_told = dict(lost)
            self._next_loss_report = now + LOSS_REPORT_S
            self.send(self.sinks.tell("LINK: lost " + " ".join(f"{k} {v}" for k, v in new.items())),
                      quantise_time(now))

    # -- the loop --------------------------------------------------------------------------
    def step(self) -> None:
        """Sleep on the links until input or the next timer; handle both."""
        if self.pass_period_s > 0:
            rest = self._next_pass_mono - time.monotonic()
            if rest > 0:
                time.sleep(rest)
            self._next_pass_mono = time.monotonic() + self.pass_period_s
        timeout = self.sched.timeout_s(self.clock(), self._can_request())
        batch = self.links.wait(timeout)
        now = self.clock()
        if batch:
            self.sched.input_seen(now)
        elif self.sched.tick_due(now):
            self.tick(now)
        for item in batch:
            self.feed(item)
        self._follow_vehicle(now)
        self.periodic(self.clock())

    def run(self, stop: threading.Event, duration_s: float | None = None,
            stop_when: Callable[[], bool] | None = None) -> None:
        t_start = self.clock()
        while not stop.is_set():
            if duration_s is not None and self.clock() - t_start >= duration_s:
                break
            if stop_when is not None and stop_when():
                break
            self.step()


def _open_outputs(cfg, sysid: int, signing_key: bytes | None):
    """Sinks and recorder, or a one-line reason they cannot be opened."""
    sinks = None
    try:
        sinks = Sinks(cfg.outputs, sysid=sysid, signing_key=signing_key)
        return sinks, Recorder(cfg.outputs.tlog or None, cfg.outputs.nmea_capture or None, sysid=sysid), None
    except OSError as e:
        if sinks is not None:
            sinks.close()
        return None, None, f"cannot open {e.filename or 'an output file'}: {e.strerror or e}"


def _make_pipeline(cfg, store: ModelStore) -> Pipeline:
    """The pipeline, warm-started from the saved model when it fits."""
    ident_state = store.load()
    try:
        return Pipeline(cfg, ident_state)
    except Exception as e:  # noqa: BLE001 - a stale or foreign model file never stops a run
        log.warning("saved model %s does not fit this configuration (%s): starting fresh", store.path, e)
        return Pipeline(cfg, None)


def run_live(cfg, quiet: bool = False, fresh: bool = False, duration_s: float | None = None,
             stop: threading.Event | None = None, stop_when=None) -> int:
    """Run until SIGINT/SIGTERM, ``duration_s``, ``stop`` is set or ``stop_when()`` is true.

    Exit code 0, 2 for a user mistake (bad URL, an output that cannot be opened: one line on
    stderr, nothing started), 1 for an internal error (logged, state still saved)."""
    stop = stop or threading.Event()
    err = check_urls(cfg)
    key = None
    if not err and cfg.links.signing_key_file:
        try:
            key = load_signing_key(cfg.links.signing_key_file)
        except ValueError as e:
            err = str(e)
    sysid = cfg.links.sysid or 1
    sinks, recorder, err = (None, None, err) if err else _open_outputs(cfg, sysid, key)
    if err:
        print(f"companion run: {err}", file=sys.stderr)
        return 2
    web = None
    if cfg.display.web:  # the live page (docs/display.md): asked for, so a failure stops here
        from companion.display.sink import WebAddressError, WebSink
        try:
            web = WebSink(cfg)
        except WebAddressError as e:
            print(f"companion run: {e}", file=sys.stderr)
            sinks.close()
            recorder.close()
            return 2
        sinks.add(web)
    try:
        links = LiveLinks(cfg, signing_key=key)
    except (LinkUrlError, ValueError, OSError) as e:
        print(f"companion run: {e}", file=sys.stderr)
        sinks.close()
        recorder.close()
        return 2
    # The saved model: loaded only once every argument has proved usable.
    out = cfg.outputs
    model_path = (Path(out.model_file) if out.model_file else
                  default_model_file(vessel_identity(cfg, cfg.links.sysid or cfg.mavlink_in.vehicle_sysid)))
    store = ModelStore(model_path, fresh)
    pipe = _make_pipeline(cfg, store)
    if web is not None:
        web.bind(pipe)
    session = LiveSession(cfg, pipe, links, sinks, recorder, store, StatusLine(quiet), signing_key=key,
                          pass_period_s=PASS_PERIOD_S)
    old_term = old_hup = None
    if threading.current_thread() is threading.main_thread():
        old_term = signal.signal(signal.SIGTERM, lambda _s, _f: stop.set())
        old_hup = signal.signal(signal.SIGHUP, lambda _s, _f: store.request_save())
    rc = 0
    try:
        session.run(stop, duration_s, stop_when)
    except KeyboardInterrupt:
        pass
    except Exception:  # a bug: say so, but still save and close everything below
        log.exception("companion stopped by an internal error")
        rc = 1
    finally:
        session.status.end()
        links.stop()
        saved = store.save(pipe, "exit")
        sinks.close()
        recorder.close()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
            signal.signal(signal.SIGHUP, old_hup)
    lost = {"without sender time": pipe.unclocked, **links.losses()}
    log.info("companion: %d NMEA lines, %d MAVLink messages, %d states, %d predictions%s; %s",
             session.counts["nmea"], session.counts["mavlink"], pipe.n_states, pipe.n_predictions,
             "".join(f", {k} {v}" for k, v in lost.items() if v),
             f"model saved to {store.last_target}" if saved else f"model not saved ({store.not_saved_why})")
    return rc
