"""The command line stays light: ``--help`` imports none of the numeric or plotting
libraries, and plotting without matplotlib (an optional extra) says what to install."""

from __future__ import annotations

import subprocess
import sys

from companion.app.cli import main

HEAVY = ("scipy", "filterpy", "matplotlib", "numpy", "pymavlink")


def test_help_imports_nothing_heavy():
    code = ("import sys; from companion.app.cli import build_parser; build_parser().format_help(); "
            f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_plot_without_matplotlib_says_which_extra(tmp_path, monkeypatch, capsys):
    csv = tmp_path / "p.csv"
    csv.write_text("t_s,f_a\n0.0,1.0\n1.0,2.0\n")
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if not installed
    assert main(["plot", "params", str(csv), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "marine-companion[plots]" in err and "\n" not in err


def test_configuration_imports_no_filter_or_statistics_library():
    code = ("import sys, companion.app.config as c; c.example_toml(); "
            "print(sorted(m for m in ('scipy.stats', 'filterpy', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
