"""The conventions of every figure of the project, in one place (docs/comparisons.md, "Figures").

- a colour, a marker and a drawing order per backend, so that tree-paper and tree-exact
  stay apart where their curves coincide (different markers at offset positions,
  tree-paper drawn on top);
- a line style per constraint mode: robust solid, nominal dashed, the random baseline
  (which ignores the constraints) dotted;
- the axis labels, as math text with units;
- legends outside the data (below the figure or to the right of an axes);
- :func:`new_figure`: a figure of matplotlib's object API on the Agg canvas, never
  pyplot's, so drawing needs no display and no global backend setting;
- :func:`save_figure`: a PNG at print resolution and a PDF beside it, both written
  atomically by :func:`~covert_nmpc.io_utils.atomic_write_bytes`, so they get the mode of
  every other output file (0666 less the umask).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_hex, to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from covert_nmpc.io_utils import atomic_write_bytes
from covert_nmpc.planners.registry import capabilities_of

#: Resolution of every PNG (dots per inch).
PRINT_DPI = 300
#: Format of the vector copy written beside every PNG.
VECTOR_SUFFIX = ".pdf"
#: Font size of legends and small annotations (points).
LEGEND_FONTSIZE = 8
NOTE_FONTSIZE = 6.5


@dataclass(frozen=True)
class BackendStyle:
    """How one backend is drawn: ``colour``, ``marker``, ``zorder`` (higher on top) and
    ``phase`` (0..1, where along the marker period its markers sit)."""

    colour: str
    marker: str
    zorder: float
    phase: float


#: Okabe-Ito colours (readable with colour-blindness and in grey).
BACKEND_STYLES = {
    "tree-paper": BackendStyle("#0072B2", "o", 3.6, 0.0),
    "tree-exact": BackendStyle("#E69F00", "s", 3.4, 0.5),
    "tree-brute": BackendStyle("#CC79A7", "D", 3.3, 0.25),
    "nmpc": BackendStyle("#009E73", "^", 3.2, 0.75),
    "hybrid": BackendStyle("#D55E00", "v", 3.1, 0.125),
    "random": BackendStyle("#6E6E6E", "x", 3.0, 0.625),
}
_OTHER = ("#56B4E9", "P", 2.9), ("#000000", "*", 2.8), ("#F0E442", "h", 2.7)

CONSTRAINT_LINESTYLES = {"robust": "-", "nominal": "--"}
BASELINE_LINESTYLE = ":"
#: Colours of the UAVs in track and altitude plots, and line styles of the nodes.
UAV_COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
NODE_COLOUR = "0.35"
NODE_LINESTYLES = ((0, (5, 2)), (0, (1, 1.3)), (0, (5, 1.5, 1, 1.5)), (0, (2, 2)), (0, (8, 2, 1, 2, 1, 2)))
START_MARKER = dict(marker="o", mfc="white", ms=5.5, mew=1.2, ls="none")
END_MARKER = dict(marker="s", ms=4.5, ls="none")
THRESHOLD_COLOUR = "#B2182B"

#: Axis labels (math text, units in brackets).
X_LABEL = r"$x$ [m]"
Y_LABEL = r"$y$ [m]"
Z_LABEL = r"altitude $z$ [m]"
T_LABEL = r"time $t$ [s]"
MIN_SNR_LABEL = r"$\min_j F_j$ [dB]"
#: The disguise axis: the metric g_hj (10) of docs/model.md section 4, a mean per UAV
#: and node, summed over the slots flown.
DISGUISE_LABEL = (
    "cumulative disguise per UAV and node [m]\n"
    r"$\sum_{l \leq k}\ \mathrm{mean}_{h,j}\ (\kappa |\Delta\gamma_{hj}(l)| + |\Delta d_{hj}(l)|)$"
)
DISGUISE_NOTE = (
    "disguise g_hj(l) = kappa |dgamma_hj| + |dd_hj| of slot l (docs/model.md section 4: bearing change in rad "
    "weighted by kappa, range change in m), averaged over UAVs h and nodes j, summed over the slots so far"
)
PLAN_TIME_LABEL = r"median plan time [s]"


def backend_style(backend: str) -> BackendStyle:
    """The style of ``backend``; backends without one get the next spare style."""
    if backend in BACKEND_STYLES:
        return BACKEND_STYLES[backend]
    colour, marker, zorder = _OTHER[sum(map(ord, backend)) % len(_OTHER)]
    return BackendStyle(colour, marker, zorder, 0.375)


def is_baseline(backend: str) -> bool:
    """A backend that ignores the constraints (random; its registry entry says
    ``enforces_constraints = false``): flown in one mode, drawn dotted."""
    return not capabilities_of(backend).enforces_constraints


def constraint_linestyle(backend: str, constraints: str) -> str:
    """Robust solid, nominal dashed; a baseline, which ignores constraints, dotted."""
    if is_baseline(backend):
        return BASELINE_LINESTYLE
    return CONSTRAINT_LINESTYLES.get(constraints, "-.")


def series_label(backend: str, constraints: str, name: str | None = None) -> str:
    """``name`` (default the backend; a lane label ``nmpc@L=10``) and the constraint mode."""
    name = name or backend
    return f"{name} (ignores constraints)" if is_baseline(backend) else f"{name}, {constraints}"


#: Markers of a backend's further horizons (its own marker is the shortest's).
HORIZON_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "h")
#: How far towards white the shortest of several horizons of a backend is drawn (the
#: longest in the backend's colour).
HORIZON_LIGHTEN = 0.6


def horizon_style(backend: str, rank: int, count: int) -> BackendStyle:
    """The style of ``backend`` at the ``rank``-th shortest of ``count`` horizons in a
    figure: its colour, lighter for shorter horizons, and a marker of its own per horizon
    (its usual style for one horizon)."""
    s = backend_style(backend)
    if count <= 1:
        return s
    mix = HORIZON_LIGHTEN * (count - 1 - rank) / (count - 1)
    colour = to_hex(tuple(c + (1.0 - c) * mix for c in to_rgb(s.colour)))
    others = [m for m in HORIZON_MARKERS if m != s.marker]
    marker = s.marker if rank == 0 else others[(rank - 1) % len(others)]
    return BackendStyle(colour, marker, s.zorder, (s.phase + rank / (2 * count)) % 1.0)


def line_kwargs(backend: str, constraints: str, points: int, marks: int = 10, horizon_rank: int = 0, horizon_count: int = 1) -> dict:
    """Keyword arguments of ``ax.plot`` for a series of ``points`` points: about
    ``marks`` markers, at the backend's phase of the marker period (so two backends'
    markers never sit on the same points). A backend at the ``horizon_rank``-th of
    ``horizon_count`` horizons in the figure is drawn in :func:`horizon_style`."""
    s = horizon_style(backend, horizon_rank, horizon_count)
    step = max(1, points // marks)
    return dict(
        color=s.colour, marker=s.marker, ls=constraint_linestyle(backend, constraints), lw=1.4, ms=4.5,
        markevery=(int(round(s.phase * step)) % step, step), zorder=s.zorder,
        mfc="white" if constraints == "nominal" else s.colour, mew=1.0,
    )


def uav_colour(h: int) -> str:
    return UAV_COLOURS[h % len(UAV_COLOURS)]


def node_linestyle(j: int):
    return NODE_LINESTYLES[j % len(NODE_LINESTYLES)]


def marker_handles() -> list[Line2D]:
    """Legend entries explaining the start and end markers of tracks."""
    return [
        Line2D([], [], color="k", label="start", **START_MARKER),
        Line2D([], [], color="k", label="end", **END_MARKER),
    ]


def new_figure(width: float, height: float, **subplots) -> tuple[Figure, object]:
    """A figure and its axes (``Figure.subplots``) with the constrained layout (which
    keeps outside legends in the figure), drawn on the Agg canvas."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(**subplots)


def legend_below(fig: Figure, handles: Sequence, labels: Sequence[str] | None = None, ncol: int | None = None):
    """One legend for the whole figure, below its axes (outside every one of them)."""
    labels = [h.get_label() for h in handles] if labels is None else list(labels)
    ncol = ncol or min(len(handles), 4)
    return fig.legend(handles, labels, loc="outside lower center", ncol=ncol, fontsize=LEGEND_FONTSIZE, frameon=False)


def legend_right(ax, handles: Sequence | None = None, title: str | None = None):
    """A legend to the right of ``ax``, outside its frame."""
    if handles is None:
        handles = ax.get_legend_handles_labels()[0]
    return ax.legend(
        handles=list(handles), loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
        fontsize=LEGEND_FONTSIZE, title=title, title_fontsize=LEGEND_FONTSIZE, frameon=False,
    )


def altitude_band(ax, z_min: float, z_max: float) -> None:
    """The altitude band [Z_min, Z_max]: dashed lines, labelled on the right axis (outside the data)."""
    for value in (z_min, z_max):
        ax.axhline(value, color="k", lw=0.8, ls=(0, (4, 2)), zorder=1)
    band = ax.secondary_yaxis("right")
    band.set_yticks([z_min, z_max], labels=[rf"$Z_{{\min}}$ = {z_min:g}", rf"$Z_{{\max}}$ = {z_max:g}"])
    band.tick_params(labelsize=NOTE_FONTSIZE + 0.5, length=2)


def vector_path(png: Path) -> Path:
    return Path(png).with_suffix(VECTOR_SUFFIX)


def save_figure(fig: Figure, path: Path) -> list[Path]:
    """Write ``fig`` to ``path`` (a ``.png`` at :data:`PRINT_DPI`) and its vector copy
    beside it. Both files are written atomically with the mode of every other output.
    Returns the two paths."""
    path = Path(path)
    if path.suffix != ".png":
        raise ValueError(f"figure path must end in .png: {path}")
    out = []
    for target, options in (
        (path, dict(format="png", dpi=PRINT_DPI)),
        (vector_path(path), dict(format=VECTOR_SUFFIX[1:], metadata={"CreationDate": None})),
    ):
        buffer = io.BytesIO()
        fig.savefig(buffer, bbox_inches="tight", pad_inches=0.04, **options)
        atomic_write_bytes(target, buffer.getvalue())
        out.append(target)
    return out
