"""An animated GIF of a run, drawn only from its saved log (matplotlib's PillowWriter).

Each frame shows, at instant t_k, in the horizontal plane: the nodes and the UAVs with
their tracks so far; each UAV's planned horizon, its own sequence of ``log.plans``
rolled out from its own state by :func:`~covert_nmpc.model.rollout`; and around every
node circles at the UAVs' mean altitude z of horizontal radius sqrt(d^2 - z^2)
(:class:`Circles` chooses which): by default the range d at which the whole team at
equal distances reaches C (:func:`~covert_nmpc.model.range_for_threshold`, eqs.
(5)-(7)), lightly filled, in robust runs shrunk by the largest node margin
Delta^n_ij any UAV used (the worst case of (18)), and the smallest average-distance
threshold S_h (dotted, (12)); ``Circles.ALL`` adds the one-UAV range and both
unshrunk circles. A side panel shows the altitudes with the band [Z_min, Z_max]; the
legend is below both panels. The GIF is written atomically with the mode of every
other output file.
"""

from __future__ import annotations

import enum
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from comparisons.reporting import plot_style as ps
from covert_nmpc.errors import InputError
from covert_nmpc.io_utils import atomic_write_bytes
from covert_nmpc.model import ModelParams, range_for_threshold, rollout
from covert_nmpc.sim.log import SimLog

_CIRCLE = np.stack([np.cos(np.linspace(0, 2 * np.pi, 73)), np.sin(np.linspace(0, 2 * np.pi, 73))], axis=-1)


class Circles(enum.Enum):
    """Which circles are drawn around each node."""

    TEAM = "team"  #: C reached by the whole team (robust runs: shrunk by the margin), and S_min
    ALL = "all"  #: also the one-UAV range and, in robust runs, the unshrunk circles
    NONE = "none"  #: no circles


#: Size of a frame (inches); at the default dpi, 1296 x 729 pixels.
FRAME_INCHES = (9.6, 5.4)


@dataclass(frozen=True)
class AnimationOptions:
    """How a run is animated. ``every``: draw every k-th instant; ``max_frames``: at most
    this many frames (``every`` is raised to fit; None: no limit); ``fps``: frames per
    second of the GIF; ``dpi``: resolution (a frame is 9.6 x 5.4 in, so 1296 x 729 px
    at the default 135); ``team_plans``: also draw what each UAV planned for the other
    UAVs (thin dotted lines); ``circles``: which circles around the nodes."""

    every: int = 1
    max_frames: int | None = 120
    fps: float = 6.0
    dpi: int = 135
    team_plans: bool = False
    circles: Circles = Circles.TEAM

    def __post_init__(self) -> None:
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise InputError("every", f"must be an integer >= 1, got {self.every!r}")
        if self.max_frames is not None and (not isinstance(self.max_frames, int) or self.max_frames < 1):
            raise InputError("max_frames", f"must be an integer >= 1 or None, got {self.max_frames!r}")
        if not self.fps > 0:
            raise InputError("fps", f"must be > 0, got {self.fps!r}")
        if not isinstance(self.dpi, int) or self.dpi < 10:
            raise InputError("dpi", f"must be an integer >= 10, got {self.dpi!r}")
        if not isinstance(self.circles, Circles):
            raise InputError("circles", f"must be one of {[c.value for c in Circles]}, got {self.circles!r}")


def frame_slots(log: SimLog, options: AnimationOptions = AnimationOptions()) -> list[int]:
    """The instants k drawn, from 0 to the last flown one."""
    n = log.slots_done + 1
    every = options.every
    if options.max_frames is not None:
        every = max(every, math.ceil(n / options.max_frames))
    return list(range(0, n, every))


def planned_horizons(log: SimLog) -> np.ndarray:
    """``(K, N, N, L+1, 5)``: UAV i's plan for UAV h at slot k, rolled out from UAV i's
    estimate of UAV h (its own true state when h = i)."""
    p = ModelParams(**log.meta["params"])
    K = log.slots_done
    return rollout(log.est_uav_states[:K], log.plans[:K], p.tau, p.g)


def _horizontal(d: float, z: float) -> float:
    """Horizontal radius at which the 3-D distance to a ground point is ``d`` at altitude ``z``."""
    return math.sqrt(d * d - z * z) if d > z else 0.0


def _limits(log: SimLog, horizons: np.ndarray, reach: float) -> tuple[tuple[float, float], tuple[float, float]]:
    K = log.slots_done
    nodes = log.node_positions[: K + 1, :, :2].reshape(-1, 2)
    pts = [log.uav_states[: K + 1, :, :2].reshape(-1, 2), nodes - reach, nodes + reach]
    if horizons.size:
        pts.append(horizons[..., :2].reshape(-1, 2))
    pts = np.concatenate(pts)
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    pad = 0.05 * float(np.max(hi - lo)) + 1.0
    return (lo[0] - pad, hi[0] + pad), (lo[1] - pad, hi[1] + pad)


@dataclass(frozen=True)
class _Circle:
    """One circle drawn around every node: the 3-D range ``d`` (m), whether it is
    shrunk by the node margin, how it is drawn."""

    label: str
    d: float
    shrunk: bool
    style: dict
    filled: bool = False


def _circles(options: AnimationOptions, p: ModelParams, n: int, s_min: float, robust: bool) -> list[_Circle]:
    one, team = range_for_threshold(1, p), range_for_threshold(n, p)
    green = "#1B7837"
    if options.circles is Circles.NONE:
        return []
    if options.circles is Circles.TEAM:
        out = [_Circle(f"$C$ reached by the team of {n}" + (" (robust: shrunk by the node margin)" if robust else ""),
                       team, robust, dict(color=green, lw=0.8, alpha=0.5), filled=True)]
    else:
        out = []
        for label, d, ls in (("one UAV", one, "-"), (f"team of {n}", team, "--")):
            out.append(_Circle(f"$C$ reached: {label}", d, False, dict(color=green, lw=0.8, ls=ls, alpha=0.6)))
            if robust:
                out.append(_Circle(f"robust: {label}", d, True, dict(color=green, lw=0.6, ls=ls, alpha=0.35)))
    return out + [_Circle(f"$S_{{\\min}}$ = {s_min:g} m (average distance)", s_min, False, dict(color="0.45", lw=0.8, ls=":"))]


def animation_frames(log: SimLog, options: AnimationOptions = AnimationOptions()) -> tuple[Figure, Callable[[int], None], list[int]]:
    """The figure of the animation, the function that draws instant k on it, and the
    instants drawn. The first frame is drawn and the layout fixed."""
    p = ModelParams(**log.meta["params"])
    K, n, m = log.slots_done, log.uav_states.shape[1], log.node_positions.shape[1]
    horizons = planned_horizons(log)
    s_min = float(np.min(log.meta["uav_S"]))
    robust = bool(np.any(log.node_margins[:K] > 0))
    circles = _circles(options, p, n, s_min, robust)
    slots = frame_slots(log, options)

    xlim, ylim = _limits(log, horizons, max([c.d for c in circles], default=0.0))
    # the map gets the width its aspect needs at the frame's height (about 3.8 in), within bounds
    aspect = (ylim[1] - ylim[0]) / (xlim[1] - xlim[0])
    map_width = min(max(3.8 / aspect, 3.6), 5.8)
    fig, (ax, az) = ps.new_figure(*FRAME_INCHES, ncols=2, gridspec_kw={"width_ratios": [map_width, FRAME_INCHES[0] - 1.6 - map_width]})
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(ps.X_LABEL)
    ax.set_ylabel(ps.Y_LABEL)
    colours = [ps.uav_colour(h) for h in range(n)]
    drawn = {}
    for c in circles:
        for j in range(m):
            if c.filled:
                drawn[c.label, j] = ax.fill([], [], fc=c.style["color"], alpha=0.045, ec="none")[0]
            drawn[c.label, j, "edge"] = ax.plot([], [], label=c.label if j == 0 else None, **c.style)[0]
    node_trail = [ax.plot([], [], color=ps.NODE_COLOUR, ls=ps.node_linestyle(j), lw=1.0)[0] for j in range(m)]
    node_dot = ax.plot([], [], "s", color=ps.NODE_COLOUR, ms=6, label=f"nodes ({m}): " + ", ".join(log.meta["node_names"]))[0]
    uav_trail = [ax.plot([], [], "-", color=colours[h], lw=1.2, alpha=0.7)[0] for h in range(n)]
    uav_dot = [ax.plot([], [], "o", color=colours[h], ms=7, label=log.meta["uav_names"][h])[0] for h in range(n)]
    plan_line = [ax.plot([], [], ".-", color=colours[h], lw=2.0, ms=5)[0] for h in range(n)]
    team_line = [[ax.plot([], [], ":", color=colours[h], lw=0.8)[0] for h in range(n)] for _ in range(n)] if options.team_plans else []

    t = log.t[: K + 1]
    az.set_xlim(t[0], t[-1] + p.L * p.tau)
    z_all = np.concatenate([log.uav_states[: K + 1, :, 2].ravel(), horizons[..., 2].ravel(), [p.Z_min, p.Z_max]])
    lo, hi = np.nanmin(z_all), np.nanmax(z_all)
    az.set_ylim(lo - 0.08 * (hi - lo), hi + 0.08 * (hi - lo))
    ps.altitude_band(az, p.Z_min, p.Z_max)
    az.set_xlabel(ps.T_LABEL)
    az.set_ylabel(ps.Z_LABEL)
    alt_line = [az.plot([], [], "-", color=colours[h], lw=1.4)[0] for h in range(n)]
    alt_plan = [az.plot([], [], ".-", color=colours[h], lw=2.0, ms=4)[0] for h in range(n)]
    handles = [h for h in ax.get_legend_handles_labels()[0]]
    handles += [
        Line2D([], [], color="k", lw=1.2, alpha=0.7, label="track so far"),
        Line2D([], [], color="k", marker=".", ms=5, lw=2.0, label=f"planned horizon ({p.L} slots)"),
    ]
    ps.legend_below(fig, handles, ncol=min(len(handles), 4))
    title = fig.suptitle(" ", fontsize=11)

    def draw(k: int):
        z_mean = float(np.mean(log.uav_states[k, :, 2]))
        kk = min(k, K - 1)  # margins of the last instant: those of the last plan
        for j in range(m):
            centre = log.node_positions[k, j, :2]
            shrink = float(np.max(log.node_margins[kk, :, j]))
            for c in circles:
                xy = centre + _horizontal(c.d - (shrink if c.shrunk else 0.0), z_mean) * _CIRCLE
                drawn[c.label, j, "edge"].set_data(xy[:, 0], xy[:, 1])
                if c.filled:
                    drawn[c.label, j].set_xy(xy)
            node_trail[j].set_data(log.node_positions[: k + 1, j, 0], log.node_positions[: k + 1, j, 1])
        node_dot.set_data(log.node_positions[k, :, 0], log.node_positions[k, :, 1])
        for h in range(n):
            uav_trail[h].set_data(log.uav_states[: k + 1, h, 0], log.uav_states[: k + 1, h, 1])
            uav_dot[h].set_data([log.uav_states[k, h, 0]], [log.uav_states[k, h, 1]])
            alt_line[h].set_data(t[: k + 1], log.uav_states[: k + 1, h, 2])
            own = horizons[k, h, h] if k < K else np.full((p.L + 1, 5), np.nan)
            plan_line[h].set_data(own[:, 0], own[:, 1])
            alt_plan[h].set_data(t[k] + np.arange(p.L + 1) * p.tau, own[:, 2])
            for g, line in enumerate(team_line[h] if team_line else []):
                other = horizons[k, h, g] if k < K and g != h else np.full((p.L + 1, 5), np.nan)
                line.set_data(other[:, 0], other[:, 1])
        title.set_text(f"{log.meta['scenario']}: {ps.series_label(log.meta['backend'], log.meta['constraints'])}, "
                       f"seed {log.meta['seed']}, t = {t[k]:.0f} s")

    draw(slots[0])
    fig.canvas.draw()  # lay out once; later frames keep these positions (no jitter, no re-layout per frame)
    fig.set_layout_engine("none")
    return fig, draw, slots


def animate_run(log: SimLog, path: Path, options: AnimationOptions = AnimationOptions()) -> Path:
    """Write the GIF of ``log`` to ``path`` (atomically, with the mode of the other
    output files) and return the path."""
    if log.slots_done < 1:
        raise InputError(str(path), "the run has no flown slot to animate")
    fig, draw, slots = animation_frames(log, options)
    path = Path(path)
    writer = PillowWriter(fps=options.fps)
    with tempfile.TemporaryDirectory() as scratch:
        tmp = Path(scratch) / path.name
        # the writer's own loop draws each frame once (FuncAnimation.save draws it twice)
        with writer.saving(fig, str(tmp), options.dpi):
            for k in slots:
                draw(k)
                writer.grab_frame()
        atomic_write_bytes(path, tmp.read_bytes())
    return path
