"""``config --check`` validates what ``run`` will use, through the same function: every
mistake of the issue's list is one line naming the key, the value and the allowed range, and
``run`` / ``replay`` refuse the same file with the same line before opening anything."""

import dataclasses

import pytest

from companion.app.cli import main
from companion.app.config import Config, check_config, example_toml, load_config

BAD = [
    ("[prefilter]\nrate_hz = 0\n", "prefilter.rate_hz = 0.0", "0.5 .. 100"),
    ("[predict]\ntrack_every_s = 0\n", "track_every_s", "positive"),   # PredictConfig's own check
    ("[prefilter.stale_s]\nheading = \"1.5\"\n", "prefilter.stale_s.heading must be a number", "'1.5'"),
    ("[prefilter]\nstale_s = \"1.5\"\n", "prefilter.stale_s must be a table", "'1.5'"),
    ("[nmea_in]\nmax_line_chars = -1\n", "nmea_in.max_line_chars = -1", "82 .. 4096"),
    ("[predict]\nhorizon_s = 1e9\n", "predict.horizon_s = 1000000000.0", "1 .. 3600"),
    ("[predict]\nhorizon_s = 3000.0\ntrack_every_s = 0.02\n", "predict.horizon_s / predict.track_every_s",
     "100000 steps"),
    ("[prefilter]\ngate_reset_s = nan\n", "prefilter.gate_reset_s = nan", "finite"),
    ("[prefilter]\nheading_std_rad = 0.0\n", "prefilter.heading_std_rad = 0.0", "> 0"),
    ("[prefilter.stale_s]\nheadin = 2.0\n", "prefilter.stale_s.headin", "known here"),
    ("[identify]\nlam = 1.5\n", "identify.lam = 1.5", "0.5 .. 1"),
    ("[links]\nsysid = 300\n", "links.sysid = 300", "0 .. 255"),
    ("[outputs]\npredict_rate_hz = inf\n", "outputs.predict_rate_hz = inf", "finite"),
    ("[predict]\npredictor = \"foo\"\n", "cannot be used", "foo"),
    ("prefilter = 3\n", "prefilter must be a table", "3"),
]


@pytest.mark.parametrize("toml, key, allowed", BAD, ids=[b[1][:40] for b in BAD])
def test_check_and_run_refuse_the_same_mistake_in_one_line(tmp_path, capsys, toml, key, allowed):
    cfg = tmp_path / "ship.toml"
    cfg.write_text(toml)
    assert main(["config", "--check", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and all(line.startswith("companion: config error: ") for line in err)
    assert key in err[0] and allowed in err[0], err
    assert "Traceback" not in "\n".join(err)
    # run uses the same check: refused before any link or file is opened
    tlog = tmp_path / "x.tlog"
    assert main(["run", "--config", str(cfg), "--nmea", "udpin:127.0.0.1:0", "--mavlink", "",
                 "--tlog", str(tlog), "--duration", "1", "--quiet"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[0] == err[0]
    assert not tlog.exists()


def test_a_partial_nested_table_keeps_the_other_defaults(tmp_path):
    p = tmp_path / "ship.toml"
    p.write_text("[prefilter.stale_s]\nheading = 2.5\n")
    cfg = check_config(load_config(p))
    default = Config().prefilter.stale_s
    assert cfg.prefilter.stale_s == {**default, "heading": 2.5}


def test_one_key_of_a_section_keeps_every_other_default_of_that_section(tmp_path):
    """Config's sections have defaults of their own (the pre-filter holds back 0.2 s where
    PreFilterConfig alone says 0): setting one key in a file must not reset the others. It
    did: '[prefilter] gate_prob = 0.9999' (the default value) took the hold-back to 0 and the
    stock zig-zag replay's 120 s error from 9.6 m to 30.8 m."""
    p = tmp_path / "ship.toml"
    p.write_text("[prefilter]\ngate_prob = 0.9999\n[identify]\nbias_max_deg = 4.0\n")
    cfg = check_config(load_config(p))
    default = Config()
    assert default.prefilter.hold_back_s == 0.2
    assert dataclasses.replace(cfg.prefilter, gate_prob=default.prefilter.gate_prob) == default.prefilter
    assert cfg.identify.bias_max_deg == 4.0
    assert dataclasses.replace(cfg.identify, bias_max_deg=default.identify.bias_max_deg) == default.identify
    assert dataclasses.replace(cfg, prefilter=default.prefilter, identify=default.identify) == default


def test_the_example_file_and_the_defaults_pass(tmp_path):
    p = tmp_path / "ex.toml"
    p.write_text(example_toml())
    check_config(load_config(p))
    check_config(Config())


def test_a_rudderless_boat_is_describable(tmp_path, capsys):
    """``rudders = 0``: a skid-steer boat (two shafts) passes; one shaft, or a rudder servo map,
    is refused in one line saying what to set."""
    ok = tmp_path / "skid.toml"
    ok.write_text("[ship]\nrudders = 0\nshafts = 2\n")
    assert check_config(load_config(ok)).ship.rudders == 0
    for toml, what in (("[ship]\nrudders = 0\n", "set shafts = 2"),
                       ('[ship]\nrudders = 0\nshafts = 2\n[mavlink_in.servo]\nsteering = "rudder"\n',
                        'set steering = "skid"')):
        bad = tmp_path / "bad.toml"
        bad.write_text(toml)
        assert main(["config", "--check", str(bad)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "ship.rudders = 0" in err[0] and what in err[0], err
