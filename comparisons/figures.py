"""Figures of one run, drawn only from its saved log (the form of the paper's Figs. 5-7).

Every function takes logs (or series derived from them) and a matplotlib Axes or an
output path; nothing here runs a simulation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from covert_nmpc.model import ModelParams  # noqa: E402
from covert_nmpc.sim.log import SimLog  # noqa: E402
from covert_nmpc.sim.metrics import series  # noqa: E402


def label_of(log: SimLog) -> str:
    return f"{log.meta['backend']} ({log.meta['constraints']})"


def plot_tracks(ax, log: SimLog, title: str | None = None) -> None:
    """Horizontal tracks of the UAVs (solid) and the nodes (dashed)."""
    K = log.slots_done
    for j, name in enumerate(log.meta["node_names"]):
        xy = log.node_positions[: K + 1, j]
        ax.plot(xy[:, 0], xy[:, 1], "--", color="0.4", lw=1, label=name if j == 0 else None)
        ax.plot(xy[-1, 0], xy[-1, 1], "s", color="0.4", ms=3)
    for h, name in enumerate(log.meta["uav_names"]):
        xy = log.uav_states[: K + 1, h]
        line = ax.plot(xy[:, 0], xy[:, 1], lw=1.2, label=name)[0]
        ax.plot(xy[0, 0], xy[0, 1], "o", color=line.get_color(), ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or label_of(log))
    ax.legend(fontsize=7, loc="best")


def plot_altitudes(ax, log: SimLog, title: str | None = None) -> None:
    params = ModelParams(**log.meta["params"])
    K = log.slots_done
    for h, name in enumerate(log.meta["uav_names"]):
        ax.plot(log.t[: K + 1], log.uav_states[: K + 1, h, 2], lw=1.2, label=name)
    for z in (params.Z_min, params.Z_max):
        ax.axhline(z, color="k", lw=0.8, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("altitude z (m)")
    ax.set_title(title or label_of(log))
    ax.legend(fontsize=7)


def plot_min_snr(ax, logs: Sequence[SimLog], labels: Sequence[str] | None = None) -> None:
    """min_j F_j(t) in dB against the threshold C (Fig. 5g)."""
    params = ModelParams(**logs[0].meta["params"])
    for k, log in enumerate(logs):
        s = series(log)
        ax.plot(s.t[1:], s.min_snr_db[1:], lw=1.2, label=labels[k] if labels else label_of(log))
    ax.axhline(params.C_db, color="r", lw=1, ls="--", label=f"C = {params.C_db:g} dB")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("min_j F_j (dB)")
    ax.legend(fontsize=7)


def plot_cumulative_disguise(ax, logs: Sequence[SimLog], labels: Sequence[str] | None = None) -> None:
    """Cumulative disguise sum_h sum_j g_hj over time (Fig. 5h)."""
    for k, log in enumerate(logs):
        s = series(log)
        cumulative = np.concatenate([[0.0], np.cumsum(np.sum(s.disguise, axis=(1, 2)))])
        ax.plot(s.t, cumulative, lw=1.2, label=labels[k] if labels else label_of(log))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("cumulative disguise")
    ax.legend(fontsize=7)


def save_run_figures(log: SimLog, out_dir: Path) -> list[Path]:
    """The four figures of one run, as PNG files in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, draw in (
        ("tracks", lambda ax: plot_tracks(ax, log)),
        ("altitudes", lambda ax: plot_altitudes(ax, log)),
        ("min_snr", lambda ax: plot_min_snr(ax, [log])),
        ("cumulative_disguise", lambda ax: plot_cumulative_disguise(ax, [log])),
    ):
        fig, ax = plt.subplots(figsize=(6, 4.5))
        draw(ax)
        fig.tight_layout()
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
