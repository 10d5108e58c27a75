"""An animated GIF of a run, drawn only from its saved log (matplotlib's PillowWriter).

Each frame shows, at instant t_k, in the horizontal plane: the nodes and the UAVs with
their tracks so far; around every node the SNR band at the UAVs' mean altitude z, as
circles of horizontal radius sqrt(d^2 - z^2) where d is the range at which one UAV
alone (solid) or the whole team at equal distances (dashed) reaches C
(:func:`~covert_nmpc.model.range_for_threshold`, eqs. (5)-(7)); in robust runs the
same circles shrunk by the largest node margin Delta^n_ij any UAV used (thin, the
worst case of (18) for the planning UAV itself); the smallest average-distance
threshold S_h (dotted, (12)); and each UAV's planned horizon, its own sequence of
``log.plans`` rolled out from its own state by :func:`~covert_nmpc.model.rollout`.
A side panel shows the altitudes with the band [Z_min, Z_max].
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import PillowWriter  # noqa: E402

from covert_nmpc.errors import InputError  # noqa: E402
from covert_nmpc.model import ModelParams, range_for_threshold, rollout  # noqa: E402
from covert_nmpc.sim.log import SimLog  # noqa: E402

_CIRCLE = np.stack([np.cos(np.linspace(0, 2 * np.pi, 73)), np.sin(np.linspace(0, 2 * np.pi, 73))], axis=-1)


@dataclass(frozen=True)
class AnimationOptions:
    """How a run is animated. ``every``: draw every k-th instant; ``max_frames``: at most
    this many frames (``every`` is raised to fit; None: no limit); ``fps``: frames per
    second of the GIF; ``dpi``: resolution; ``team_plans``: also draw what each UAV
    planned for the other UAVs (thin dotted lines)."""

    every: int = 1
    max_frames: int | None = 120
    fps: float = 6.0
    dpi: int = 70
    team_plans: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise InputError("every", f"must be an integer >= 1, got {self.every!r}")
        if self.max_frames is not None and (not isinstance(self.max_frames, int) or self.max_frames < 1):
            raise InputError("max_frames", f"must be an integer >= 1 or None, got {self.max_frames!r}")
        if not self.fps > 0:
            raise InputError("fps", f"must be > 0, got {self.fps!r}")
        if not isinstance(self.dpi, int) or self.dpi < 10:
            raise InputError("dpi", f"must be an integer >= 10, got {self.dpi!r}")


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


def animate_run(log: SimLog, path: Path, options: AnimationOptions = AnimationOptions()) -> Path:
    """Write the GIF of ``log`` to ``path`` (atomically) and return the path."""
    if log.slots_done < 1:
        raise InputError(str(path), "the run has no flown slot to animate")
    p = ModelParams(**log.meta["params"])
    K, n, m = log.slots_done, log.uav_states.shape[1], log.node_positions.shape[1]
    horizons = planned_horizons(log)
    ranges = {"one UAV": range_for_threshold(1, p), f"team of {n}": range_for_threshold(n, p)}
    s_min = float(np.min(log.meta["uav_S"]))
    robust = bool(np.any(log.node_margins[:K] > 0))
    slots = frame_slots(log, options)

    fig, (ax, az) = plt.subplots(1, 2, figsize=(9.6, 5.4), gridspec_kw={"width_ratios": [1.6, 1]})
    xlim, ylim = _limits(log, horizons, max(ranges.values()))
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    colours = [f"C{h % 10}" for h in range(n)]
    band = {}
    for j in range(m):
        for label, style in zip(ranges, ("-", "--")):
            band[j, label] = ax.plot([], [], style, color="tab:green", lw=1.0, alpha=0.7, label=f"C reached: {label}" if j == 0 else None)[0]
            if robust:
                band[j, label, "robust"] = ax.plot([], [], style, color="tab:green", lw=0.6, alpha=0.45, label=f"robust: {label}" if j == 0 else None)[0]
        band[j, "S"] = ax.plot([], [], ":", color="0.5", lw=0.8, label=f"S_min = {s_min:g} m" if j == 0 else None)[0]
    node_trail = [ax.plot([], [], "-", color="0.55", lw=0.8)[0] for _ in range(m)]
    node_dot = ax.plot([], [], "s", color="0.3", ms=5, label="nodes")[0]
    uav_trail = [ax.plot([], [], "-", color=colours[h], lw=1.0, alpha=0.6)[0] for h in range(n)]
    uav_dot = [ax.plot([], [], "o", color=colours[h], ms=6, label=log.meta["uav_names"][h])[0] for h in range(n)]
    plan_line = [ax.plot([], [], ".-", color=colours[h], lw=1.8, ms=4)[0] for h in range(n)]
    team_line = [[ax.plot([], [], ":", color=colours[h], lw=0.8)[0] for h in range(n)] for _ in range(n)] if options.team_plans else []
    ax.legend(fontsize=6, loc="upper right")

    t = log.t[: K + 1]
    az.set_xlim(t[0], t[-1] + p.L * p.tau)
    z_all = np.concatenate([log.uav_states[: K + 1, :, 2].ravel(), horizons[..., 2].ravel(), [p.Z_min, p.Z_max]])
    az.set_ylim(np.nanmin(z_all) - 10, np.nanmax(z_all) + 10)
    for zb in (p.Z_min, p.Z_max):
        az.axhline(zb, color="k", ls=":", lw=0.8)
    az.set_xlabel("t (s)")
    az.set_ylabel("altitude z (m)")
    alt_line = [az.plot([], [], "-", color=colours[h], lw=1.0)[0] for h in range(n)]
    alt_plan = [az.plot([], [], ".-", color=colours[h], lw=1.6, ms=3)[0] for h in range(n)]
    title = fig.suptitle("")

    def draw(k: int):
        z_mean = float(np.mean(log.uav_states[k, :, 2]))
        kk = min(k, K - 1)  # margins of the last instant: those of the last plan
        for j in range(m):
            centre = log.node_positions[k, j, :2]
            shrink = float(np.max(log.node_margins[kk, :, j]))
            for label, d in ranges.items():
                xy = centre + _horizontal(d, z_mean) * _CIRCLE
                band[j, label].set_data(xy[:, 0], xy[:, 1])
                if robust:
                    xy = centre + _horizontal(d - shrink, z_mean) * _CIRCLE
                    band[j, label, "robust"].set_data(xy[:, 0], xy[:, 1])
            xy = centre + _horizontal(s_min, z_mean) * _CIRCLE
            band[j, "S"].set_data(xy[:, 0], xy[:, 1])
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
        title.set_text(f"{log.meta['scenario']}: {log.meta['backend']} ({log.meta['constraints']}), t = {t[k]:.0f} s")

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".gif", dir=path.parent)
    os.close(fd)
    writer = PillowWriter(fps=options.fps)
    try:
        # the writer's own loop draws each frame once (FuncAnimation.save draws it twice)
        with writer.saving(fig, tmp, options.dpi):
            for k in slots:
                draw(k)
                writer.grab_frame()
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    finally:
        plt.close(fig)
    return path
