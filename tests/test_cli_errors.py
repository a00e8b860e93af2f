"""User mistakes on the command line end in exit code 2 and one line on stderr, never a
traceback: bad URLs, missing or unwritable files, bad config TOML, unknown options, for both
``companion`` and ``sim-bridge`` (run as the installed console scripts, in subprocesses)."""

from __future__ import annotations

import socket
import subprocess
from concurrent.futures import ThreadPoolExecutor

import pytest

from companion.app.config import Config, vessel_identity
from e2e_util import child_env, need

# ~45 interpreter starts, two at a time: ~45 s on a quiet 2-core machine, 3-4x that under load
pytestmark = pytest.mark.timeout(480)

# {tmp} is replaced by the test's temporary directory, {busy} by a TCP port in use.
COMPANION_CASES = {
    "unknown option": ["--bogus"],
    "unknown run option": ["run", "--bogus"],
    "unknown command": ["bogus"],
    "bad number": ["run", "--duration", "abc"],
    "bad clock choice": ["replay", "--clock", "bogus", "{tmp}/x.tlog"],
    "unknown URL kind": ["run", "--nmea", "foo:bar", "--duration", "1"],
    "URL port out of range": ["run", "--mavlink", "udpin:127.0.0.1:99999", "--no-nmea", "--duration", "1"],
    "tcp URL without host": ["run", "--mavlink", "tcp::5762", "--no-nmea", "--duration", "1"],
    "bad --nmea-out URL": ["run", "--nmea-out", "foo:1", "--nmea", "udpin:127.0.0.1:0", "--mavlink", "",
                           "--duration", "1"],
    "no input at all": ["run", "--no-nmea", "--mavlink", "", "--duration", "1"],
    "NMEA output port in use": ["run", "--nmea-out", "tcpin:127.0.0.1:{busy}", "--nmea", "udpin:127.0.0.1:0",
                                "--mavlink", "", "--duration", "1"],
    "tlog under a file": ["run", "--tlog", "{tmp}/afile/x.tlog", "--nmea", "udpin:127.0.0.1:0", "--mavlink", "",
                          "--duration", "1"],
    "missing config": ["run", "--config", "{tmp}/missing.toml", "--duration", "1"],
    "config not TOML": ["run", "--config", "{tmp}/bad.toml", "--duration", "1"],
    "config unknown key": ["run", "--config", "{tmp}/unknown.toml", "--duration", "1"],
    "config wrong type": ["run", "--config", "{tmp}/type.toml", "--duration", "1"],
    "config bad value": ["run", "--config", "{tmp}/value.toml", "--duration", "1"],
    "config --check missing": ["config", "--check", "{tmp}/missing.toml"],
    "replay missing log": ["replay", "{tmp}/missing.tlog"],
    "replay model file not JSON": ["replay", "--model-file", "{tmp}/bad.json", "{tmp}/x.tlog"],
    "report missing files": ["report", "{tmp}/missing.jsonl", "--held", "{tmp}/h.csv", "--truth", "{tmp}/t.csv"],
    # these three were bugs (cli.py until a34f26a): a FileExistsError traceback, the help on
    # stdout with nothing on stderr, and "0 records" with exit 0
    "replay predictions under a file": ["replay", "--predictions", "{tmp}/afile/p.jsonl", "{tmp}/x.tlog"],
    "no command": [],
    "replay of a file with no records": ["replay", "{tmp}/garbage.tlog"],
}

BRIDGE_CASES = {
    "no command": [],
    "unknown option": ["--bogus"],
    "unknown command": ["bogus"],
    "unknown run option": ["run", "--bogus"],
    "no scenario": ["run"],
    "unknown scenario": ["run", "--scenario", "nope"],
    "bad current": ["run", "--scenario", "zigzag20", "--current", "abc"],
    "bad speedup": ["run", "--scenario", "zigzag20", "--duration", "1", "--nmea-out", "udpout:127.0.0.1:9",
                    "--speedup", "0"],
    "unknown URL kind": ["run", "--scenario", "zigzag20", "--duration", "1", "--nmea-out", "foo:1"],
    "URL port out of range": ["run", "--scenario", "zigzag20", "--duration", "1", "--mavlink-out",
                              "tcpin:127.0.0.1:99999"],
    "missing serial device": ["run", "--scenario", "zigzag20", "--duration", "1", "--nmea-out",
                              "serial:{tmp}/no-such-tty:4800"],
    "TCP port in use": ["run", "--scenario", "zigzag20", "--duration", "1", "--mavlink-out",
                        "tcpin:127.0.0.1:{busy}"],
    "missing schedule": ["run", "--schedule", "{tmp}/missing.csv"],
    "bad schedule": ["run", "--schedule", "{tmp}/bad_schedule.csv", "--duration", "1"],
    "NMEA log in a missing dir": ["run", "--scenario", "zigzag20", "--duration", "1", "--nmea-log",
                                  "{tmp}/missing/x.log"],
    "bad sensor option": ["run", "--scenario", "zigzag20", "--duration", "1", "--sensor-rate", "gps=x",
                          "--nmea-log", "{tmp}/x.log"],
    "held options without file": ["run", "--scenario", "zigzag20", "--held-truth-every", "5"],
}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    (tmp / "afile").write_text("a file, not a directory\n")
    (tmp / "bad.toml").write_text("[ship\n")
    (tmp / "unknown.toml").write_text("[ship]\nlenght_m = 175.0\n")
    (tmp / "type.toml").write_text('[ship]\nlength_m = "long"\n')
    (tmp / "value.toml").write_text("[ship]\nlength_m = -1.0\n")
    (tmp / "bad.json").write_text("{\n")
    (tmp / "garbage.tlog").write_bytes(b"not a tlog at all\n" * 10)
    (tmp / "x.tlog").write_bytes(b"")
    (tmp / "bad_schedule.csv").write_text("t_s,rudder_deg\n0,abc\n")
    env = child_env(tmp)
    # A saved model is present, so a run that logs its warm start before checking its
    # arguments would show up as a second stderr line.
    model = tmp / "state" / "companion" / f"model-{vessel_identity(Config())}.json"
    model.parent.mkdir(parents=True)
    model.write_text('{"version": 1}')
    busy = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    ctx = dict(tmp=tmp, env=env, busy=busy.getsockname()[1])
    # Every case up front, two at a time (each companion start imports numpy/scipy: ~1 s).
    jobs = {("companion", k): a for k, a in COMPANION_CASES.items()}
    jobs.update({("sim-bridge", k): a for k, a in BRIDGE_CASES.items()})
    exe = {"companion": need("companion"), "sim-bridge": need("sim-bridge")}
    with ThreadPoolExecutor(max_workers=2) as pool:
        futs = {key: pool.submit(_run, ctx, exe[key[0]], args) for key, args in jobs.items()}
        ctx["results"] = {key: f.result() for key, f in futs.items()}
    yield ctx
    busy.close()


def _run(setup, exe: str, args: list[str]):
    argv = [a.format(tmp=setup["tmp"], busy=setup["busy"]) for a in args]
    r = subprocess.run([exe, *argv], capture_output=True, timeout=180, env=setup["env"], cwd=setup["tmp"])
    return r.returncode, r.stderr.decode(errors="replace"), r.stdout.decode(errors="replace")


def _assert_one_line_error(rc: int, err: str, out: str, what: str) -> None:
    assert "Traceback" not in err + out, f"{what}: traceback\n{err[-1500:]}"
    lines = err.strip().splitlines()
    assert rc == 2, f"{what}: exit {rc}, stderr {err[-500:]!r}"
    assert len(lines) == 1 and len(lines[0]) > 10, f"{what}: stderr is not one line: {err[-800:]!r}"


@pytest.mark.parametrize("case", sorted(COMPANION_CASES))
def test_companion_user_mistakes(setup, case):
    rc, err, out = setup["results"][("companion", case)]
    _assert_one_line_error(rc, err, out, case)


@pytest.mark.parametrize("case", sorted(BRIDGE_CASES))
def test_sim_bridge_user_mistakes(setup, case):
    rc, err, out = setup["results"][("sim-bridge", case)]
    _assert_one_line_error(rc, err, out, case)


def test_error_messages_name_the_fix(setup):
    """A few messages checked for content: they say what to type instead."""
    res = setup["results"]
    assert "udpin:HOST:PORT" in res[("companion", "unknown URL kind")][1]
    assert "companion config --example" in res[("companion", "missing config")][1]
    assert "lenght_m" in res[("companion", "config unknown key")][1]
    assert "zigzag20" in res[("sim-bridge", "unknown scenario")][1]
    assert "udpout:HOST:PORT" in res[("sim-bridge", "unknown URL kind")][1]


def test_output_into_a_closed_pipe_is_not_an_error(setup):
    """``companion config --example | head -0``: a reader that goes away is not a user
    mistake: exit 0, nothing on stderr (cli.py's BrokenPipeError branch)."""
    p = subprocess.Popen([need("companion"), "config", "--example"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=setup["env"])
    p.stdout.close()  # the reader is gone before the first write
    err = p.stderr.read().decode(errors="replace")
    rc = p.wait(30)
    assert "Traceback" not in err
    assert (rc, err) == (0, ""), f"exit {rc}, stderr {err!r}"
