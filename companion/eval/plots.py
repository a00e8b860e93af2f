"""Plots of a params CSV like thesis fig. 5.8/5.9/5.11-5.13 (matplotlib, Agg, PNG files)."""

from __future__ import annotations

import csv
import math
from pathlib import Path


def _read(path) -> dict[str, list[float]]:
    cols: dict[str, list[float]] = {}
    with open(path, newline="") as fh:
        for rec in csv.DictReader(fh):
            for k, v in rec.items():
                cols.setdefault(k, []).append(float(v) if v not in ("", None) else math.nan)
    return cols


def plot_params(params_csv, out_dir) -> list[str]:
    """Parameters (fig. 5.8), eigenvalues (fig. 5.9), biases (fig. 5.33) and trace/cond of each
    P (fig. 5.11-5.13) against time. Returns the PNG paths written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = _read(params_csv)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = cols.get("t_s", [])
    t0 = t[0] if t else 0.0
    t = [x - t0 for x in t]  # seconds from the first row (live runs carry UNIX times)
    stem = Path(params_csv).stem
    paths: list[str] = []
    groups = {
        "parameters": [k for k in cols if k.startswith(("f_", "g_", "e0_", "surge_"))],
        "eigenvalues": [k for k in cols if k.startswith("eig")],
        "biases": [k for k in cols if k.startswith("bias_")],
        "covariance": [k for k in cols if k.startswith(("trace_", "cond_"))],
    }
    for name, keys in groups.items():
        if not keys or not t:
            continue
        fig, ax = plt.subplots(figsize=(9, 5))
        for k in keys:
            ax.plot(t, cols[k], label=k, lw=1)
        if name == "covariance":
            ax.set_yscale("log")
        ax.set_xlabel("time from start (s)")
        ax.set_title(f"{stem}: {name}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncol=4)
        p = out / f"{stem}_{name}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(str(p))
    return paths
