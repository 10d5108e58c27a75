"""Figures of runs, drawn only from their saved logs (the form of the paper's Figs. 5-7).

The drawing functions take logs (or groups of logs of the same cell over seeds) and a
matplotlib Axes; nothing here runs a simulation. Styles, labels and file writing come
from :mod:`comparisons.reporting.plot_style`. Time series over seeds are drawn as the mean with a
95 % Student-t band of the mean (:func:`comparisons.reporting.stats.mean_ci`) when there are at
least :data:`MIN_SEEDS_FOR_INTERVAL` seeds; with fewer the legend says which seed, or how many.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from matplotlib import patheffects
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from comparisons.reporting import plot_style as ps
from comparisons.reporting.stats import MIN_SEEDS_FOR_INTERVAL, mean_ci
from covert_nmpc.model import ModelParams
from covert_nmpc.planners.horizon import Lane
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics import series

#: A band is drawn from this many seeds on: the intervals' own rule (comparisons.reporting.stats).
MIN_SEEDS_FOR_INTERVAL = MIN_SEEDS_FOR_INTERVAL
#: Candidate spacings (s) of the time marks along tracks; the smallest giving at most
#: :data:`MAX_TIME_MARKS` marks is used.
TIME_MARK_STEPS = (1, 2, 5, 10, 15, 20, 30, 60, 120, 300, 600)
MAX_TIME_MARKS = 8


def label_of(log: SimLog) -> str:
    return f"{log.meta['backend']} ({log.meta['constraints']})"


@dataclass(frozen=True)
class RunGroup:
    """The runs of one (backend, horizon, constraints) cell, one per seed;
    ``show_horizon``: the label names the horizon (a figure with a backend at several
    horizons); ``horizons``: the horizons its backend has in the figure, each drawn in
    a shade and marker of its own (:func:`~comparisons.reporting.plot_style.horizon_style`)."""

    backend: str
    constraints: str
    logs: tuple[SimLog, ...]
    horizon: int | None = None
    show_horizon: bool = False
    horizons: tuple[int, ...] = ()

    @classmethod
    def of(cls, logs: Sequence[SimLog], show_horizon: bool = False, horizons: Sequence[int] = ()) -> "RunGroup":
        return cls(logs[0].meta["backend"], logs[0].meta["constraints"], tuple(logs), logs[0].horizon, show_horizon, tuple(horizons))

    @property
    def horizon_rank(self) -> int:
        """Where :attr:`horizon` is among :attr:`horizons` (0: the shortest)."""
        return sorted(self.horizons).index(self.horizon) if self.horizon in self.horizons else 0

    @property
    def name(self) -> str:
        """The backend, at its horizon when :attr:`show_horizon` (``nmpc@L=10``)."""
        return Lane(self.backend, self.horizon).label if self.show_horizon else self.backend

    @property
    def seeds(self) -> list[int]:
        return [int(log.meta["seed"]) for log in self.logs]

    def seed_note(self) -> str:
        """What a line of this group is: a seed, or a mean of n seeds (with or without a band)."""
        n = len(self.logs)
        if n == 1:
            return f"seed {self.seeds[0]}"
        if n < MIN_SEEDS_FOR_INTERVAL:
            return f"mean of n = {n} seeds, no band"
        return f"mean of n = {n} seeds, shaded: 95 % t-interval of the mean"

    def label(self, with_seeds: bool = True) -> str:
        text = ps.series_label(self.backend, self.constraints, self.name)
        return f"{text} ({self.seed_note()})" if with_seeds else text


# ----------------------------------------------------------------------------- tracks


def time_mark_step(duration: float) -> float:
    """Spacing of the time marks for a run of ``duration`` seconds."""
    for step in TIME_MARK_STEPS:
        if duration / step <= MAX_TIME_MARKS:
            return float(step)
    return float(TIME_MARK_STEPS[-1])


def track_limits(logs: Sequence[SimLog], margin: float = 0.06) -> tuple[tuple[float, float], tuple[float, float]]:
    """Bounding box of every UAV and node position of ``logs`` with a margin (a share of its larger side)."""
    pts = []
    for log in logs:
        K = log.slots_done
        pts += [log.uav_states[: K + 1, :, :2].reshape(-1, 2), log.node_positions[: K + 1, :, :2].reshape(-1, 2)]
    xy = np.concatenate(pts)
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = margin * max(float(np.max(hi - lo)), 1.0)
    return (lo[0] - pad, hi[0] + pad), (lo[1] - pad, hi[1] + pad)


def _aspect(limits) -> float:
    (x0, x1), (y0, y1) = limits
    return (y1 - y0) / (x1 - x0)


def _node_label(name: str) -> str:
    return name if "node" in name.lower() else f"node {name}"


def _spaced(xy: np.ndarray, marks: Sequence[int], gap: float, taken: list[np.ndarray]) -> list[int]:
    """The marks at least ``gap`` away from every point of ``taken`` (the labels kept
    so far in the panel, of any track, and the start and end markers) and from each
    other: where a track folds back or crosses another, its labels would pile up
    otherwise. The positions of the kept labels are added to ``taken``."""
    kept = []
    for k in marks:
        p = xy[k]
        if np.all(np.isfinite(p)) and all(np.hypot(*(p - q)) >= gap for q in taken):
            kept.append(k)
            taken.append(p)
    return kept


#: Node tracks are drawn above the markers of every start and end (hollow for the
#: nodes), so that a node track shorter than a marker still shows.
NODE_TRACK_ZORDER, NODE_MARKER_ZORDER = 3.5, 2.5


def plot_tracks(ax, log: SimLog, title: str | None = None, limits=None) -> list:
    """Horizontal tracks of the UAVs (a colour each) and the nodes (grey, a dash
    pattern each, above the hollow start and end markers), time marks with their times
    (labels kept apart, :func:`_spaced`); equal aspect on ``limits`` (default the
    data's bounding box). Returns the legend handles (every UAV and node, the markers)."""
    K = log.slots_done
    t = log.t[: K + 1]
    handles = []
    taken: list[np.ndarray] = []
    for j, name in enumerate(log.meta["node_names"]):
        xy = log.node_positions[: K + 1, j]
        handles.append(ax.plot(xy[:, 0], xy[:, 1], color=ps.NODE_COLOUR, ls=ps.node_linestyle(j), lw=1.1, label=_node_label(name),
                               zorder=NODE_TRACK_ZORDER)[0])
        ax.plot(xy[:1, 0], xy[:1, 1], color=ps.NODE_COLOUR, zorder=NODE_MARKER_ZORDER, **dict(ps.START_MARKER, mfc="none"))
        ax.plot(xy[-1:, 0], xy[-1:, 1], color=ps.NODE_COLOUR, zorder=NODE_MARKER_ZORDER, **dict(ps.END_MARKER, mfc="none"))
        taken += [xy[0, :2], xy[-1, :2]]
    (x0, x1), (y0, y1) = limits or track_limits([log])
    span = max(x1 - x0, y1 - y0)
    step = time_mark_step(float(t[-1] - t[0]))
    marks = [k for k in range(1, K) if abs((t[k] - t[0]) / step - round((t[k] - t[0]) / step)) < 1e-9]
    for h in range(len(log.meta["uav_names"])):
        xy = log.uav_states[: K + 1, h, :2]
        taken += [xy[0], xy[-1]]
    for h, name in enumerate(log.meta["uav_names"]):
        xy = log.uav_states[: K + 1, h]
        colour = ps.uav_colour(h)
        handles.append(ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.5, label=name, zorder=3)[0])
        ax.plot(xy[:1, 0], xy[:1, 1], color=colour, zorder=4, **ps.START_MARKER)
        ax.plot(xy[-1:, 0], xy[-1:, 1], color=colour, zorder=4, **ps.END_MARKER)
        ax.plot(xy[marks, 0], xy[marks, 1], "o", color=colour, ms=2.6, zorder=4)
        for k in _spaced(xy[:, :2], marks, 0.05 * span, taken):
            ax.annotate(f"{t[k]:g}", xy[k, :2], xytext=(3, 3), textcoords="offset points", fontsize=ps.NOTE_FONTSIZE, color=colour,
                        zorder=5, path_effects=[patheffects.withStroke(linewidth=2.0, foreground="white")])  # legible over a track
    handles += ps.marker_handles()
    handles.append(Line2D([], [], color="k", marker="o", ms=2.6, ls="none", label=f"every {step:g} s (labels: $t$ [s])"))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(ps.X_LABEL)
    ax.set_ylabel(ps.Y_LABEL)
    ax.set_title(title or label_of(log), fontsize=9)
    return handles


def plot_altitudes(ax, log: SimLog, title: str | None = None) -> list:
    """Altitudes of the UAVs with the band [Z_min, Z_max] labelled, inside the frame."""
    params = ModelParams(**log.meta["params"])
    K = log.slots_done
    handles = [
        ax.plot(log.t[: K + 1], log.uav_states[: K + 1, h, 2], color=ps.uav_colour(h), lw=1.5, label=name)[0]
        for h, name in enumerate(log.meta["uav_names"])
    ]
    z = log.uav_states[: K + 1, :, 2]
    z = z[np.isfinite(z)]
    lo = min(params.Z_min, float(np.min(z)) if z.size else params.Z_min)
    hi = max(params.Z_max, float(np.max(z)) if z.size else params.Z_max)
    pad = 0.08 * (hi - lo)
    ax.set_ylim(lo - pad, hi + pad)
    if K > 0:
        ax.set_xlim(log.t[0], log.t[K])
    ps.altitude_band(ax, params.Z_min, params.Z_max)
    ax.set_xlabel(ps.T_LABEL)
    ax.set_ylabel(ps.Z_LABEL)
    ax.set_title(label_of(log) if title is None else title, fontsize=9)
    return handles


# ----------------------------------------------------------------------- seed means


def stack_over_seeds(logs: Sequence[SimLog], values: Callable[[SimLog], tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """``(t, Y)``: ``values(log)`` gives ``(t, y)`` per log; Y is (seeds, T) on the
    longest t, NaN where a (shorter, partial) run has no value."""
    per = [values(log) for log in logs]
    t = max((tt for tt, _ in per), key=len)
    Y = np.full((len(per), len(t)), np.nan)
    for s, (_, y) in enumerate(per):
        Y[s, : len(y)] = y
    return t, Y


def mean_band(Y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per column of ``Y`` (seeds x instants): mean, low, high of the 95 % t-interval and n."""
    cols = [mean_ci(Y[:, k]) for k in range(Y.shape[1])]
    return tuple(np.array([getattr(c, a) for c in cols], dtype=float) for a in ("mean", "low", "high", "n"))


def draw_group(ax, group: RunGroup, t: np.ndarray, Y: np.ndarray, with_seeds: bool = True) -> Line2D:
    """The mean line of a group over seeds, with its band from :data:`MIN_SEEDS_FOR_INTERVAL` seeds on."""
    mean, low, high, n = mean_band(Y)
    kw = ps.line_kwargs(group.backend, group.constraints, len(t), horizon_rank=group.horizon_rank, horizon_count=max(len(group.horizons), 1))
    line = ax.plot(t, mean, label=group.label(with_seeds), **kw)[0]
    if len(group.logs) >= MIN_SEEDS_FOR_INTERVAL:
        ok = n >= MIN_SEEDS_FOR_INTERVAL
        ax.fill_between(t, low, high, where=ok, color=kw["color"], alpha=0.15, lw=0, zorder=kw["zorder"] - 1)
    return line


def min_snr_of(log: SimLog) -> tuple[np.ndarray, np.ndarray]:
    s = series(log)
    return s.t[1:], s.min_snr_db[1:]


def cumulative_disguise_of(log: SimLog) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative sum over slots of the mean over UAVs and nodes of g_hj (0 at t_0);
    a slot where no UAV flew adds nothing."""
    d = series(log).disguise  # (K, N, M), NaN where a UAV was not flying
    g = d.reshape(d.shape[0], d.shape[1] * d.shape[2])
    count = np.sum(np.isfinite(g), axis=1)
    per_slot = np.where(count > 0, np.nansum(g, axis=1) / np.maximum(count, 1), 0.0)
    return log.t[: len(g) + 1], np.concatenate([[0.0], np.cumsum(per_slot)])


def _with_seeds(groups: Sequence[RunGroup]) -> bool:
    """Whether each legend entry must say its seeds (they differ between groups)."""
    return len({tuple(g.seeds) for g in groups}) > 1


def seeds_title(groups: Sequence[RunGroup]) -> str:
    """The line a figure's title gives about seeds when every group has the same ones."""
    if _with_seeds(groups):
        return ""
    seeds = groups[0].seeds
    if len(seeds) == 1:
        return groups[0].seed_note()
    return f"seeds {', '.join(map(str, seeds)) if len(seeds) < MIN_SEEDS_FOR_INTERVAL else f'{min(seeds)}-{max(seeds)}'}: {groups[0].seed_note()}"


def plot_min_snr(ax, groups: Sequence[RunGroup]) -> list:
    """min_j F_j(t) in dB against the threshold C (Fig. 5g): a line per group."""
    params = ModelParams(**groups[0].logs[0].meta["params"])
    with_seeds = _with_seeds(groups)
    handles = [draw_group(ax, g, *stack_over_seeds(g.logs, min_snr_of), with_seeds) for g in groups]
    handles.append(ax.axhline(params.C_db, color=ps.THRESHOLD_COLOUR, lw=1.1, ls="-.", zorder=2, label=f"threshold $C$ = {params.C_db:g} dB"))
    lo, hi = ax.get_ylim()
    pad = 0.08 * (hi - lo)
    ax.set_ylim(min(lo, params.C_db - pad), max(hi, params.C_db + pad))  # C inside the frame, with its label
    ax.annotate(f"$C$ = {params.C_db:g} dB", (0.0, params.C_db), xycoords=("axes fraction", "data"), xytext=(3, -2),
                textcoords="offset points", va="top", fontsize=ps.NOTE_FONTSIZE + 1, color=ps.THRESHOLD_COLOUR)
    ax.set_xlabel(ps.T_LABEL)
    ax.set_ylabel(ps.MIN_SNR_LABEL)
    return handles


def plot_cumulative_disguise(ax, groups: Sequence[RunGroup]) -> list:
    """Cumulative disguise per UAV and node over time (Fig. 5h): a line per group."""
    with_seeds = _with_seeds(groups)
    handles = [draw_group(ax, g, *stack_over_seeds(g.logs, cumulative_disguise_of), with_seeds) for g in groups]
    ax.set_xlabel(ps.T_LABEL)
    ax.set_ylabel(ps.DISGUISE_LABEL, fontsize=8.5)
    return handles


# ----------------------------------------------------------------------- figures


def series_figure(groups: Sequence[RunGroup], draw, title: str) -> Figure:
    """One time-series figure (``draw`` is :func:`plot_min_snr` or
    :func:`plot_cumulative_disguise`) with the legend below the axes."""
    fig, ax = ps.new_figure(6.8, 4.0)
    handles = draw(ax, groups)
    note = seeds_title(groups)
    ax.set_title(title + (f"\n{note}" if note else ""), fontsize=9)
    ax.grid(alpha=0.25, lw=0.5)
    ps.legend_below(fig, handles, ncol=2 if any(len(h.get_label()) > 28 for h in handles) else 3)
    return fig


def tracks_figure(runs: Sequence[tuple[str, SimLog]], title: str = "") -> Figure:
    """A column per (label, log): horizontal tracks above, altitudes below, every
    column on one range (the bounding box of all the runs, the altitudes sharing their
    axis too) so that the panels compare at a glance; one legend below the figure."""
    common = track_limits([log for _, log in runs])
    limits = [common] * len(runs)
    width = 2.9  # per column; the axes get about 1 in less (tick labels, the altitude band's labels)
    top = min(max((width - 1.0) * _aspect(common), 1.2), 4.2)
    fig, axes = ps.new_figure(
        width * len(runs), top + 1.75 + 1.9, nrows=2, ncols=len(runs), squeeze=False,
        gridspec_kw={"height_ratios": [top, 1.75]},
    )
    handles = []
    for col, ((label, log), lim) in enumerate(zip(runs, limits)):
        handles = plot_tracks(axes[0, col], log, label, lim)
        plot_altitudes(axes[1, col], log, "")
    below = axes[1, :]
    for get, put in (("get_ylim", "set_ylim"), ("get_xlim", "set_xlim")):
        ranges = [getattr(ax, get)() for ax in below]
        for ax in below:
            getattr(ax, put)(min(r[0] for r in ranges), max(r[1] for r in ranges))
    if title:
        fig.suptitle(title, fontsize=10)
    ps.legend_below(fig, handles, ncol=min(len(handles), 5))
    return fig


#: The figures of one run, by file stem.
RUN_FIGURES = ("tracks", "altitudes", "min_snr", "cumulative_disguise")


def run_figure(log: SimLog, stem: str) -> Figure:
    """Figure ``stem`` (one of :data:`RUN_FIGURES`) of one run."""
    name = f"{log.meta['scenario']}: {ps.series_label(log.meta['backend'], log.meta['constraints'])}, seed {log.meta['seed']}"
    if stem == "tracks":
        lim = track_limits([log])
        fig, ax = ps.new_figure(5.6, min(max(5.6 * _aspect(lim), 2.2), 7.0) + 1.2)
        handles = plot_tracks(ax, log, name, lim)
    elif stem == "altitudes":
        fig, ax = ps.new_figure(6.0, 3.6)
        handles = plot_altitudes(ax, log, name)
    elif stem == "min_snr":
        return series_figure([RunGroup.of([log])], plot_min_snr, f"{name}: eavesdropping performance")
    elif stem == "cumulative_disguise":
        return series_figure([RunGroup.of([log])], plot_cumulative_disguise, f"{name}: cumulative disguise")
    else:
        raise ValueError(f"no run figure {stem!r}; one of {RUN_FIGURES}")
    ps.legend_below(fig, handles, ncol=4)
    return fig


def save_run_figures(log: SimLog, out_dir: Path) -> list[Path]:
    """The figures of one run in ``out_dir``: each a PNG (returned) with its PDF beside it."""
    return [ps.save_figure(run_figure(log, stem), Path(out_dir) / f"{stem}.png")[0] for stem in RUN_FIGURES]
