"""Plots of a params CSV like thesis fig. 5.8/5.9/5.11-5.13, and the uncertainty corridor of
a prediction / the trial-manoeuvre view (matplotlib, Agg, PNG files)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from companion.eval import PlotsUnavailable


def pyplot():
    """matplotlib.pyplot on the Agg backend (PNG files, no display), imported only here and
    only when a plot is drawn; PlotsUnavailable with a one-line fix when it is missing."""
    try:
        import matplotlib
    except ImportError:
        raise PlotsUnavailable("plots need matplotlib: pip install 'marine-companion[plots]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
    plt = pyplot()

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


def corridor_polygon(pred, frame) -> tuple[list[float], list[float]] | None:
    """(east, north) of the corridor's outline in ``frame``: each path point offset by its
    cross-track half-width to both sides, plus the end point's ellipse cap (along-track half-
    width); None without a (finite) corridor. docs/outputs.md "Corridor"."""
    hw = pred.cross_hw_m
    if not hw or len(hw) != len(pred.path) or not all(math.isfinite(x) for x in hw):
        return None
    pts = [frame.to_ned(q[1], q[2]) for q in pred.path]
    left, right = [], []
    for k, ((n, e), c) in enumerate(zip(pts, hw)):
        a, b = pts[max(k - 1, 0)], pts[min(k + 1, len(pts) - 1)]
        cr = math.atan2(b[1] - a[1], b[0] - a[0]) if (a != b) else math.radians(pred.path[k][3])
        dn, de = -math.sin(cr) * c, math.cos(cr) * c
        left.append((n - dn, e - de))
        right.append((n + dn, e + de))
    n_end, e_end = pts[-1]
    a_end = pred.along_hw_m[-1] if pred.along_hw_m and math.isfinite(pred.along_hw_m[-1]) else 0.0
    cap = []
    for j in range(13):   # the half ellipse ahead of the end point, right side to left side
        th = -math.pi / 2 + math.pi * j / 12
        ca, cc = math.cos(th) * a_end, math.sin(th) * hw[-1]
        cap.append((n_end + ca * math.cos(cr) - cc * math.sin(cr), e_end + ca * math.sin(cr) + cc * math.cos(cr)))
    ring = right + cap + left[::-1]
    return [p[1] for p in ring], [p[0] for p in ring]


def draw_corridor(ax, pred, frame, color="tab:blue", alpha=0.18, label=None) -> bool:
    """Fill the corridor of ``pred`` on matplotlib axes ``ax`` (east right, north up)."""
    poly = corridor_polygon(pred, frame)
    if poly is None:
        return False
    ax.fill(poly[0], poly[1], color=color, alpha=alpha, lw=0, label=label)
    return True


def plot_trials(preds, out_png) -> str:
    """The trial-manoeuvre view: every trial path with its corridor, side by side."""
    from companion.core.geo import LocalFrame

    plt = pyplot()
    frame = LocalFrame(preds[0].lat, preds[0].lon)
    fig, ax = plt.subplots(figsize=(8, 8))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, p in enumerate(preds):
        c = colors[k % len(colors)]
        draw_corridor(ax, p, frame, color=c, alpha=0.12)
        pts = [frame.to_ned(q[1], q[2]) for q in p.path]
        ax.plot([q[1] for q in pts], [q[0] for q in pts], "-", color=c, lw=1.5, label=p.trial or p.model)
    ax.plot([0.0], [0.0], "k^", ms=9)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="best", fontsize=8)
    p0 = preds[0]
    ax.set_title(f"trial manoeuvres, {p0.horizon_s:.0f} s, corridors {100 * p0.corridor_p:.0f} %"
                 if math.isfinite(p0.corridor_p) else f"trial manoeuvres, {p0.horizon_s:.0f} s")
    Path(out_png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return str(out_png)
