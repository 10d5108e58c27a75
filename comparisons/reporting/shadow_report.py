"""Tables and figures of a shadow run, drawn only from its :class:`ShadowData`.

``shadow.csv`` is tidy: one row per (slot, UAV, lane). ``shadow.md``/``.html`` hold a
table per UAV (one row per lane), ``figures/shadow_objective.png`` and
``figures/shadow_solve_time.png`` (each with a PDF beside it) plot J and plan time over
the run per lane, with the fallback slots marked.

Lanes may plan over different horizons, and J (13) sums one term per planned slot: a
lane of 10 slots has a larger J than one of 3 on the same instance without planning any
better. Every comparison of J between lanes is therefore made per planned slot, J / L
(:func:`per_slot_objective`), and each lane is shown with its horizon L.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from comparisons.reporting import plot_style as ps
from comparisons.reporting.document import Document
from comparisons.experiments.shadow_data import ShadowData
from comparisons.reporting.tidy import Table, write_tables
from covert_nmpc.io_utils import atomic_write_text
from covert_nmpc.planners.horizon import Lane

#: Shading of the slots where the flying lane flew the fallback plan.
FALLBACK_COLOUR = "#F4A582"

#: Columns of ``shadow.csv`` before the worst margins (one ``worst_<constraint>_<unit>``
#: column per constraint follows).
ROW_COLUMNS = (
    "slot", "t_s", "uav", "uav_name", "lane", "backend", "horizon", "role", "status", "feasible", "fallback",
    "objective", "objective_per_slot", "objective_per_slot_minus_flying", "total_violation", "solve_time_s",
    "first_v", "first_mu", "first_phi", "command_distance", "agrees",
)


def _backend(label: str) -> str:
    return Lane.parse(label.removesuffix(" (flying)"), "lane").backend


def lane_horizons(data: ShadowData) -> list[int] | None:
    """The planning horizon of every lane (slots), None for a shadow file written before
    horizons were recorded."""
    horizons = data.meta.get("horizons")
    return [int(h) for h in horizons] if horizons else None


def per_slot_objective(data: ShadowData) -> np.ndarray:
    """``(K, N, B)`` J of each lane's plan divided by the lane's horizon L: the one
    measure of J compared between lanes (NaN everywhere when the horizons are unknown)."""
    horizons = lane_horizons(data)
    if horizons is None:
        return np.full(data.objective.shape, np.nan)
    return data.objective / np.asarray(horizons, float)


def lane_title(data: ShadowData, b: int) -> str:
    """Lane ``b``'s label with its horizon: ``nmpc (L = 10)``."""
    horizons = lane_horizons(data)
    label = data.lanes[b]
    return label if horizons is None else f"{label} (L = {horizons[b]})"


def _worst_columns(data: ShadowData) -> list[str]:
    return [f"worst_{c}_{u}" for c, u in zip(data.meta["constraint_names"], data.meta["constraint_units"])]


def _num(x) -> float | None:
    x = float(x)
    return None if np.isnan(x) else x


def shadow_table(data: ShadowData) -> Table:
    """The tidy table of a shadow run (``shadow.csv``)."""
    names = data.meta["status_names"]
    horizons = lane_horizons(data)  # shadow files of versions before horizons have none
    per_slot = per_slot_objective(data)
    worst_cols = _worst_columns(data)
    tau = float(data.meta["tau"])
    rows = []
    K, N, B = data.objective.shape
    for k in range(K):
        for i in range(N):
            for b, label in enumerate(data.lanes):
                row = {
                    "slot": k, "t_s": k * tau, "uav": i, "uav_name": data.meta["uav_names"][i], "lane": b,
                    "backend": _backend(label), "horizon": horizons[b] if horizons else None, "role": "fly" if b == 0 else "shadow",
                    "status": names[data.status[k, i, b]], "feasible": bool(data.feasible[k, i, b]),
                    "fallback": bool(data.fallback[k, i, b]), "objective": _num(data.objective[k, i, b]),
                    "objective_per_slot": _num(per_slot[k, i, b]),
                    "objective_per_slot_minus_flying": _num(per_slot[k, i, b] - per_slot[k, i, 0]),
                    "total_violation": _num(data.total_violation[k, i, b]), "solve_time_s": _num(data.solve_time[k, i, b]),
                    "first_v": _num(data.first_command[k, i, b, 0]), "first_mu": _num(data.first_command[k, i, b, 1]),
                    "first_phi": _num(data.first_command[k, i, b, 2]),
                    "command_distance": _num(data.command_distance[k, i, b]), "agrees": bool(data.agrees[k, i, b]),
                }
                row.update({col: _num(data.worst[k, i, b, c]) for c, col in enumerate(worst_cols)})
                rows.append(row)
    return Table("shadow", ROW_COLUMNS + tuple(worst_cols), tuple(rows))


SUMMARY_HEADER = [
    "lane", "horizon L (slots)", "slots", "first command agrees (%)", "mean J", "mean J/L",
    "mean J/L - J/L(flying)", "J/L >= J/L(flying) (%)",
    "feasible (%)", "optimal / feasible / infeasible / failed", "fallback slots", "min SNR margin (dB)",
    "min collision margin (m)", "min avg-distance margin (m)", "min altitude margin (m)",
    "median plan (ms)", "p95 plan (ms)", "max plan (ms)",
]


def _fmt(x: float, digits: int = 2) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.{digits}f}"


def _stat(fn, values: np.ndarray, *args) -> float:
    """``fn(values)`` over the finite values, NaN when there are none."""
    values = values[np.isfinite(values)]
    return float(fn(values, *args)) if values.size else float("nan")


def uav_summary(data: ShadowData, uav: int) -> list[list[str]]:
    """One row per lane of UAV ``uav`` (the columns of :data:`SUMMARY_HEADER`)."""
    names = data.meta["constraint_names"]
    col = {c: names.index(c) for c in ("snr", "collision", "avg_distance", "altitude")}
    rows = []
    horizons = lane_horizons(data)
    per_slot = per_slot_objective(data)[:, uav]
    J0 = per_slot[:, 0]
    for b, label in enumerate(data.lanes):
        J = data.objective[:, uav, b]
        JL = per_slot[:, b]
        t = data.solve_time[:, uav, b] * 1e3
        status = data.status[:, uav, b]
        counts = " / ".join(str(int(np.sum(status == code))) for code in range(len(data.meta["status_names"])))
        worst = data.worst[:, uav, b]

        def wmin(name: str) -> float:
            return _stat(np.min, worst[:, col[name]])

        def pct(flags: np.ndarray) -> float:
            return _stat(np.mean, 100.0 * flags.astype(float))

        rows.append(
            [
                label, "unknown" if horizons is None else str(horizons[b]), str(len(J)), _fmt(pct(data.agrees[:, uav, b]), 1),
                _fmt(_stat(np.mean, J), 3), _fmt(_stat(np.mean, JL), 3), _fmt(_stat(np.mean, JL - J0), 3),
                "n/a" if horizons is None else _fmt(pct(JL >= J0 - 1e-9), 1),
                _fmt(pct(data.feasible[:, uav, b]), 1), counts, str(int(np.sum(data.fallback[:, uav, b]))),
                _fmt(wmin("snr")), _fmt(wmin("collision"), 1), _fmt(wmin("avg_distance"), 1), _fmt(wmin("altitude"), 1),
                _fmt(_stat(np.median, t)), _fmt(_stat(np.percentile, t, 95)), _fmt(_stat(np.max, t)),
            ]
        )
    return rows


def plot_lanes(data: ShadowData, values: np.ndarray, ylabel: str, path: Path, log: bool = False) -> list[Path]:
    """Write :func:`lanes_figure` to ``path`` (PNG) and its PDF; returns both paths."""
    return ps.save_figure(lanes_figure(data, values, ylabel, log), path)


def lanes_figure(data: ShadowData, values: np.ndarray, ylabel: str, log: bool = False) -> Figure:
    """One panel per UAV: ``values (K, N, B)`` over time, a line per lane (the flying
    lane wide and grey, the shadows in their backends' colours and markers); slots where
    the flying lane flew the fallback plan are shaded, and a shadow lane's fallback
    plans are marked by a cross on its line. One legend below the panels."""
    K, N, _ = values.shape
    t = np.arange(K) * float(data.meta["tau"])
    fig, axes = ps.new_figure(6.8, 2.0 * N + 1.3, nrows=N, ncols=1, squeeze=False, sharex=True)
    handles: dict[str, object] = {}
    for i in range(N):
        ax = axes[i, 0]
        for b, label in enumerate(data.lanes):
            if b == 0:
                style = dict(lw=3.0, color="0.2", alpha=0.3, zorder=2)
            else:
                st = ps.backend_style(_backend(label))
                style = dict(lw=1.2, color=st.colour, marker=st.marker, ms=3.5, zorder=st.zorder,
                             markevery=(int(st.phase * max(K // 10, 1)), max(K // 10, 1)))
            title = lane_title(data, b)
            handles.setdefault(title, ax.plot(t, values[:, i, b], label=title, **style)[0])
        for k in np.flatnonzero(data.fallback[:, i, 0]):
            span = ax.axvspan(t[k] - 0.5 * (t[1] - t[0] if K > 1 else 1.0), t[k] + 0.5 * (t[1] - t[0] if K > 1 else 1.0),
                              color=FALLBACK_COLOUR, alpha=0.35, lw=0, zorder=0, label="flying lane flew the fallback plan")
            handles.setdefault("fallback span", span)
        for b in range(1, len(data.lanes)):
            k = np.flatnonzero(data.fallback[:, i, b])
            if k.size:
                colour = ps.backend_style(_backend(data.lanes[b])).colour
                marks = ax.plot(t[k], values[k, i, b], ls="none", marker="X", ms=7, mfc="white", mec=colour, mew=1.3, zorder=5,
                                label="a shadow lane returned the fallback plan")[0]
                handles.setdefault("fallback mark", marks)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(ylabel, fontsize=9)
        ax.grid(alpha=0.25, lw=0.5)
        ax.set_title(f"{data.meta['uav_names'][i]}: its own instance each slot", fontsize=9)
    axes[-1, 0].set_xlabel(ps.T_LABEL)
    fig.suptitle(f"{data.meta['scenario']}: {data.meta['fly']} flies ({data.meta['constraints']}), seed {data.meta['seed']}", fontsize=10)
    ps.legend_below(fig, list(handles.values()), ncol=3)
    return fig


def _objective_plotted(data: ShadowData) -> np.ndarray:
    """J per planned slot, or J itself for a file without horizons."""
    return data.objective if lane_horizons(data) is None else per_slot_objective(data)


def _objective_label(data: ShadowData) -> str:
    return r"exact $J$ (13)" if lane_horizons(data) is None else r"exact $J$ (13) per planned slot, $J/L$"


def write_shadow_outputs(data: ShadowData, out_dir: Path, figures: bool = True) -> list[Path]:
    """``shadow.csv`` (and ``.parquet``), ``shadow.md``, ``shadow.html`` and, with
    ``figures``, the two figures."""
    out_dir = Path(out_dir)
    paths, parquet = write_tables([shadow_table(data)], out_dir)
    fig_dir = out_dir / "figures"
    if figures:
        paths += plot_lanes(data, _objective_plotted(data), _objective_label(data), fig_dir / "shadow_objective.png")
        paths += plot_lanes(data, np.maximum(data.solve_time, 1e-6), "plan time [s]", fig_dir / "shadow_solve_time.png", log=True)
    m = data.meta
    doc = Document(f"Shadow run: {m['scenario']}, {m['fly']} flies")
    doc.para(
        f"{data.slots_done} slots{' (partial: ' + m.get('error', 'interrupted') + ')' if m.get('partial') else ''}, "
        f"constraints {m['constraints']}, seed {m['seed']}. At every slot each UAV's own planning instance was also "
        f"given to {', '.join(m['shadows'])}; every plan is re-scored by the shared model. A first command agrees "
        f"when each component is within {m['agree_tol']:g} of its bound of the flying backend's. Margins are the "
        "smallest over the run (negative: violated on the UAV's estimates). Plan times are wall-clock per call."
    )
    horizons = lane_horizons(data)
    if horizons is None:
        doc.para("This shadow file does not record the lanes' horizons: J is over each lane's own horizon and is not compared per slot.")
    else:
        doc.para(
            "Horizons: " + ", ".join(f"{label} L = {h}" for label, h in zip(data.lanes, horizons)) + ". J (13) sums one term per "
            "planned slot, so a lane of a longer horizon has a larger J without planning better: lanes are compared on J/L, "
            "the mean J per planned slot" + (" (all lanes plan the same horizon here)." if len(set(horizons)) == 1 else
            "; J itself is over each lane's own horizon and is not comparable between them.")
        )
    doc.para(
        "Data: shadow.csv (one row per slot, UAV and lane)" + (", shadow.parquet" if parquet else " (Parquet skipped: pyarrow not installed)")
        + ", shadow.npz (the arrays). Flight: run/ (an ordinary run directory)."
    )
    for i, name in enumerate(m["uav_names"]):
        doc.heading(name)
        doc.table(SUMMARY_HEADER, uav_summary(data, i))
    if figures:
        doc.heading("Over the run")
        marks = "shaded: the flying lane flew the fallback plan; crosses: a shadow lane returned it"
        what = "exact J of each lane's plan" if horizons is None else "exact J per planned slot (J/L) of each lane's plan, its horizon in the legend,"
        doc.image("figures/shadow_objective.png", f"{what} on the same instance, per UAV ({marks}; PDF beside it)")
        doc.image("figures/shadow_solve_time.png", f"plan time per call, per UAV, log scale ({marks}; PDF beside it)")
    atomic_write_text(out_dir / "shadow.md", doc.markdown())
    atomic_write_text(out_dir / "shadow.html", doc.html())
    return paths + [out_dir / "shadow.md", out_dir / "shadow.html"]
