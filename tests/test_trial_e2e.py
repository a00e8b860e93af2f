"""End to end: a ground station asks a running ``companion run`` for a trial manoeuvre over
MAVLink (COMMAND_LONG MAV_CMD_USER_1 to compid 191; docs/outputs.md "Trial manoeuvre") and
decodes the answer: COMMAND_ACK and a PREDPATH of its own array_id."""

from __future__ import annotations

import math
import time

import pytest

from companion.formats.predpath_decode import decode_predpath
from companion.predict.trial import MAV_CMD_TRIAL, TRIAL_ARRAY_ID_BASE
from e2e_util import MavListener, Procs, child_env, free_port, named, need, wait_for

pytestmark = pytest.mark.timeout(180)


def test_trial_request_over_mavlink_is_answered_with_ack_and_its_own_predpath(tmp_path):
    env = child_env(tmp_path)
    procs = Procs(tmp_path, env)
    listener = MavListener()
    try:
        nmea_port = free_port("udp")
        comp = procs.start("companion", [
            need("companion"), "run", "--nmea", f"udpin:127.0.0.1:{nmea_port}", "--mavlink", "",
            "--out", f"udpout:127.0.0.1:{listener.port}", "--clock", "source", "--fresh", "--quiet"])
        procs.start("bridge", [
            need("sim-bridge"), "run", "--scenario", "zigzag20", "--duration", "400", "--speedup", "4",
            "--nmea-out", f"udpout:127.0.0.1:{nmea_port}", "--nmea-out-tags"])

        def model_path():
            for _, m in listener.select(named("PREDPATH")):
                d = decode_predpath(m)
                if d.model == "model" and d.valid and not d.trial:
                    return d
            return None
        start = wait_for(model_path, 120.0, 0.2, "a PREDPATH from the identified model")
        mav = listener.conn.mav
        answer = None
        for _ in range(20):       # the model may still be too young: TEMPORARILY_REJECTED, retry
            t_sent = time.monotonic()
            mav.command_long_send(1, 191, MAV_CMD_TRIAL, 0, 20.0, math.nan, 0.0, 0.0, 0.0, 0.0, 7.0)

            def ack(t_sent=t_sent):
                for t, m in listener.select(lambda m: m.get_type() == "COMMAND_ACK"):
                    if t >= t_sent and m.command == MAV_CMD_TRIAL:
                        return m
                return None
            a = wait_for(ack, 20.0, 0.05, "COMMAND_ACK of the trial request")
            assert (a.get_srcComponent(), a.target_system, a.target_component) == (191, 255, 190)
            if a.result == 0:     # MAV_RESULT_ACCEPTED
                answer = a
                break
            assert a.result == 1, a.result    # TEMPORARILY_REJECTED: no usable model yet
            time.sleep(1.0)
        assert answer is not None, "the trial request was never accepted"

        def trial_path():
            for _, m in listener.select(named("PREDPATH")):
                if m.array_id == TRIAL_ARRAY_ID_BASE + 7:
                    return decode_predpath(m)
            return None
        d = wait_for(trial_path, 10.0, 0.05, "the trial's PREDPATH (array_id 32775)")
        assert d.trial and d.trial_id == 7 and d.version == 2 and d.model == "model"
        assert d.trial_orders[0] == 20.0 and math.isnan(d.trial_orders[1])
        assert len(d.points) == 7 and d.horizon_s == 120.0
        # physics, not the companion's word: 20 deg of starboard rudder turns the ship to starboard
        turn = (d.end_heading_deg - d.heading_deg + 180.0) % 360.0 - 180.0
        assert turn > 10.0, (d.heading_deg, d.end_heading_deg)
        assert abs(d.t_start_s - start.t_start_s) < 400.0
        assert comp.alive(), comp.stderr()[-2000:]
        assert "Traceback" not in comp.stderr()
    finally:
        listener.close()
        procs.stop_all()
