"""PNG plots of predictions (thesis fig. 5.25/5.28 style): predicted 2-minute paths over the
ship's track, and, when the simulator's held-order truth is given, beside the path the ship
really sails with the orders held."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.core.geo import LocalFrame
from companion.eval.plots import draw_corridor
from companion.formats.predictions import read_predictions


def plot_predictions(predictions, out_dir, held_csv=None, epoch_s: float = 0.0,
                     every_s: float = 60.0, n_detail: int = 4) -> list[str]:
    from companion.eval.plots import pyplot
    from companion.eval.scoring import read_held

    plt = pyplot()

    preds = list(read_predictions(predictions))
    if not preds:
        raise ValueError(f"{predictions}: no predictions in the file")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    frame = LocalFrame(preds[0].lat, preds[0].lon)
    held = read_held(held_csv) if held_csv else {}
    forks = np.array(sorted(held)) if held else np.array([])
    track = np.array([frame.to_ned(p.lat, p.lon) for p in preds])
    files = []

    fig, ax = plt.subplots(figsize=(8, 8))
    ax.plot(track[:, 1], track[:, 0], "k-", lw=1, label="own track")
    t_next = preds[0].t
    for p in preds:
        if p.t < t_next:
            continue
        t_next = p.t + every_s
        pts = np.array([frame.to_ned(q[1], q[2]) for q in p.path])
        ax.plot(pts[:, 1], pts[:, 0], "-", lw=1.2, color="tab:blue" if p.model == "model" else "tab:orange")
    ax.plot([], [], color="tab:blue", label="predicted 2 min (identified model)")
    ax.plot([], [], color="tab:orange", label="predicted 2 min (fallback baseline)")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="best")
    ax.set_title(f"Predicted paths every {every_s:.0f} s")
    f = out / "predictions_track.png"
    fig.savefig(f, dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append(str(f))

    if forks.size:
        # detail panels at instants that coincide with held-order forks, spread over the run
        def latest_fork(p):
            i = int(np.searchsorted(forks, p.t - epoch_s + 1e-6)) - 1
            return float(forks[i]) if i >= 0 else None

        cands = [p for p in preds if p.valid and latest_fork(p) is not None
                 and p.t - epoch_s - latest_fork(p) < 5.0]
        if cands:
            pick = [cands[int(i)] for i in np.linspace(len(cands) // 2, len(cands) - 1, min(n_detail, len(cands)))]
            fig, axes = plt.subplots(1, len(pick), figsize=(4.5 * len(pick), 4.5), squeeze=False)
            for ax, p in zip(axes[0], pick):
                tf = latest_fork(p)
                hp = held[tf]
                hp = hp[hp[:, 0] >= (p.t - epoch_s - tf) - 1e-6]  # the held path from the prediction's instant
                hn = np.array([frame.to_ned(a, b) for a, b in hp[:, 1:3]])
                pn = np.array([frame.to_ned(q[1], q[2]) for q in p.path])
                ax.plot(hn[:, 1], hn[:, 0], "k-", lw=2, label="held-order truth")
                ax.plot(pn[:, 1], pn[:, 0], "--", color="tab:blue", lw=1.5, label=f"predicted ({p.model})")
                draw_corridor(ax, p, frame, label=f"{100 * p.corridor_p:.0f} % corridor")
                ax.set_aspect("equal")
                ax.set_title(f"t = {p.t - epoch_s:.0f} s")
                ax.set_xlabel("east (m)")
            axes[0][0].set_ylabel("north (m)")
            axes[0][0].legend(loc="best", fontsize=8)
            f = out / "predictions_vs_held.png"
            fig.savefig(f, dpi=110, bbox_inches="tight")
            plt.close(fig)
            files.append(str(f))
    return files
