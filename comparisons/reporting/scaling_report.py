"""Figure, tables and tidy CSV of a scaling study, drawn only from its saved result."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.ticker import MaxNLocator

from comparisons.reporting import plot_style as ps
from comparisons.reporting.document import Document
from comparisons.experiments.scaling import CRASHED, MEASURED, REFUSED, SKIPPED, TIMEOUT, ScalingResult, operation_count
from comparisons.reporting.tidy import Table, write_tables

#: How a cell without a time is marked at the top of its panel, and its legend entry.
STATE_MARKERS = {
    REFUSED: dict(marker="x", ms=6, mew=1.6, ls="none"),
    TIMEOUT: dict(marker="^", ms=6, ls="none"),
    CRASHED: dict(marker="*", ms=7, ls="none"),
    SKIPPED: dict(marker="o", ms=5, mfc="none", mew=1.1, ls="none"),
}
#: Cells without a time sit in the band above this axes fraction (shaded), a row per line.
MARK_BAND = 0.78
STATE_LABELS = {
    REFUSED: "refused (beyond the backend's limit)",
    TIMEOUT: "timed out (a plan over {timeout:g} s)",
    CRASHED: "crashed (the worker died)",
    SKIPPED: "skipped (a smaller cell over {slow:g} s)",
}

CELL_COLUMNS = (
    "backend", "n_uavs", "n_nodes", "state", "repeats", "median_s", "q25_s", "q75_s", "min_s", "max_s", "setup_s",
    "operation_count", "within_tau", "optimal", "feasible", "infeasible", "failed", "note",
)


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def scaling_table(result: ScalingResult) -> Table:
    """One row per (backend, N, M) cell (``scaling.csv``)."""
    tau = result.params.tau
    rows = []
    for c in result.cells:
        t = np.array(c.times_s, dtype=float) if c.state == MEASURED else np.zeros(0)
        rows.append(
            {
                "backend": c.backend, "n_uavs": c.n_uavs, "n_nodes": c.n_nodes, "state": c.state, "repeats": len(c.times_s),
                "median_s": _num(c.median_s), "q25_s": _num(c.quantile_s(0.25)), "q75_s": _num(c.quantile_s(0.75)),
                "min_s": _num(float(np.min(t))) if t.size else None, "max_s": _num(float(np.max(t))) if t.size else None,
                "setup_s": _num(c.setup_s), "operation_count": operation_count(result.params, c.n_uavs, c.n_nodes),
                "within_tau": bool(c.median_s <= tau) if c.state == MEASURED else None,
                **{s: sum(x == s for x in c.statuses) for s in ("optimal", "feasible", "infeasible", "failed")},
                "note": c.note,
            }
        )
    return Table("scaling", CELL_COLUMNS, tuple(rows))


def _cell_text(result: ScalingResult, backend: str, n: int, m: int) -> str:
    c = result.cell(backend, n, m)
    if c is None:
        return ""
    if c.state != MEASURED:
        return c.state
    return f"{1e3 * c.median_s:.3g}"


def time_tables(result: ScalingResult) -> list[tuple[str, list[str], list[list[str]]]]:
    """Per backend: (caption, header, rows) of median plan times (ms), rows N, columns M."""
    spec = result.spec
    header = ["N \\ M"] + [str(m) for m in spec.n_nodes]
    out = [
        (
            "operation count of section IV-A, (N + M L) + M K^(L N)",
            header,
            [[str(n)] + [f"{operation_count(result.params, n, m):.3g}" for m in spec.n_nodes] for n in spec.n_uavs],
        )
    ]
    for b in spec.backends:
        rows = [[str(n)] + [_cell_text(result, b, n, m) for m in spec.n_nodes] for n in spec.n_uavs]
        out.append((f"{b}: median plan time (ms) over {spec.repeats} instances", header, rows))
    return out


def _ms(cell) -> str:
    if cell is None:
        return "not run"
    return f"{1e3 * cell.median_s:.3g}" if cell.state == MEASURED else cell.state


def largest_team_rows(result: ScalingResult) -> tuple[list[str], list[list[str]]]:
    """Largest N planned within tau (median), per backend and M; ">= N" when N is the
    largest tried (the grid, or the team search at M = team_nodes)."""
    spec, tau = result.spec, result.params.tau
    header = ["backend"] + [f"M = {m}" for m in spec.n_nodes] + [f"median at that N, M = {spec.team_nodes} (ms)", "median at N + 1 (ms)"]
    rows = []
    for b in spec.backends:
        row = [b]
        for m in spec.n_nodes:
            n = result.largest_team(b, m, tau)
            row.append("none" if n is None else (f">= {n} (largest tried)" if n == result.searched_up_to(b, m) else str(n)))
        n = result.largest_team(b, spec.team_nodes, tau)
        row.append(_ms(result.cell(b, n, spec.team_nodes)) if n is not None else "")
        row.append(_ms(result.cell(b, (n or 0) + 1, spec.team_nodes)) if n != result.searched_up_to(b, spec.team_nodes) else "not tried")
        rows.append(row)
    return header, rows


def _state_marks(ax, points: list[tuple[float, str]], row: int, rows: int, colour: str) -> None:
    """Cells without a time, at the top of ``ax`` (a row per line, so lines do not
    cover each other), marked by their state."""
    if points and not any(isinstance(p, Rectangle) and p.get_gid() == "no-time" for p in ax.patches):
        ax.add_patch(Rectangle((0, MARK_BAND), 1, 1 - MARK_BAND, transform=ax.transAxes, color="0.93", lw=0, zorder=0, gid="no-time"))
    for x, state in points:
        y = 1 - (1 - MARK_BAND) * (row + 0.7) / (max(rows, 3) + 0.4)
        ax.plot([x], [y], transform=ax.get_xaxis_transform(), color=colour, **STATE_MARKERS[state])


def plot_scaling(result: ScalingResult, path: Path) -> Path:
    """Write :func:`scaling_figure` to ``path`` (PNG) and its PDF; returns the PNG."""
    return ps.save_figure(scaling_figure(result), path)[0]


def scaling_figure(result: ScalingResult) -> Figure:
    """Fig. 8's form: median plan time against M, a line per N, one panel per backend;
    a panel of the time against N at M = team_nodes (the team search), a line per
    backend; and a panel with the operation counts of section IV-A. Cells without a
    time are marked at the top of their panel by state; an unused grid slot holds the
    legend (else it is below the figure)."""
    spec, tau = result.spec, result.params.tau
    against_n = f"against N at M = {spec.team_nodes}"
    panels = list(spec.backends) + [against_n, "operation count"]
    ncols = min(3, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = ps.new_figure(3.3 * ncols, 2.7 * nrows + 0.9, nrows=nrows, ncols=ncols, squeeze=False)
    M = np.array(spec.n_nodes)
    n_colour = {n: colormaps["viridis"](k / max(len(spec.n_uavs) - 1, 1) * 0.85) for k, n in enumerate(spec.n_uavs)}
    n_marker = dict(zip(spec.n_uavs, "osD^vP*h"))
    finite = [c.median_s for c in result.cells if c.state == MEASURED and np.isfinite(c.median_s)]
    lo, hi = min(finite + [tau]) / 2, max(finite + [tau]) * 1.5
    ylim = (lo, 10 ** (math.log10(lo) + (math.log10(hi) - math.log10(lo)) / (MARK_BAND - 0.02)))  # the top band is left to the marks
    handles: dict[str, object] = {}
    states = set()
    for k, name in enumerate(panels):
        ax = axes[k // ncols, k % ncols]
        ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.25, lw=0.5, which="major")
        if name == "operation count":
            for n in spec.n_uavs:
                line = ax.plot(M, [operation_count(result.params, n, m) for m in M], color=n_colour[n], marker=n_marker[n], ms=4, lw=1.3, label=f"$N$ = {n}")[0]
                handles.setdefault(line.get_label(), line)
            ax.set_xlabel(r"nodes $M$")
            ax.set_xticks(M)
            ax.set_ylabel("operations (unit constants)")
            continue
        tau_line = ax.axhline(tau, color=ps.THRESHOLD_COLOUR, ls=":", lw=1.1, label=rf"$\tau$ = {tau:g} s (slot length)")
        handles.setdefault("tau", tau_line)
        ax.set_ylim(*ylim)
        ax.set_yticks([10.0**e for e in range(math.ceil(math.log10(lo)), math.floor(math.log10(hi)) + 1)])  # none in the band
        ax.set_ylabel(ps.PLAN_TIME_LABEL)
        if name == against_n:
            for row, b in enumerate(spec.backends):
                cells = sorted((c for c in result.cells if c.backend == b and c.n_nodes == spec.team_nodes), key=lambda c: c.n_uavs)
                st = ps.backend_style(b)
                y = [c.median_s if c.state == MEASURED else np.nan for c in cells]
                line = ax.plot([c.n_uavs for c in cells], y, color=st.colour, marker=st.marker, ms=4, lw=1.3, zorder=st.zorder, label=b)[0]
                handles.setdefault(b, line)
                _state_marks(ax, [(c.n_uavs, c.state) for c in cells if c.state != MEASURED], row, len(spec.backends), st.colour)
                states.update(c.state for c in cells if c.state != MEASURED)
            ax.set_xlabel(r"UAVs $N$")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            continue
        for row, n in enumerate(spec.n_uavs):
            cells = {m: result.cell(name, n, m) for m in M}
            y = [c.median_s if c is not None and c.state == MEASURED else np.nan for c in cells.values()]
            line = ax.plot(M, y, color=n_colour[n], marker=n_marker[n], ms=4, lw=1.3, label=f"$N$ = {n}")[0]
            handles.setdefault(line.get_label(), line)
            missing = [(m, c.state) for m, c in cells.items() if c is not None and c.state != MEASURED]
            _state_marks(ax, missing, row, len(spec.n_uavs), n_colour[n])
            states.update(state for _, state in missing)
        ax.set_xlabel(r"nodes $M$")
        ax.set_xticks(M)
    by_n = [h for key, h in handles.items() if key.startswith("$N$")]
    marks = [handles["tau"]] + [
        Line2D([], [], color="0.3", label=STATE_LABELS[state].format(timeout=spec.plan_timeout_s, slow=spec.slow_limit_s), **STATE_MARKERS[state])
        for state in STATE_MARKERS if state in states
    ]
    if states:
        marks.append(Rectangle((0, 0), 1, 1, color="0.93", label="shaded: cells without a time"))
    by_backend = [h for key, h in handles.items() if key != "tau" and not key.startswith("$N$")] + marks
    spare = [axes[k // ncols, k % ncols] for k in range(len(panels), nrows * ncols)]
    for ax in spare:
        ax.axis("off")
    # two legends, one per encoding: the colours of N (viridis) never sit beside the backends' colours
    titles = (f"UAVs $N$: panels against $M$ and {panels[-1]}", "backends: the panel against $N$")
    style = dict(fontsize=ps.LEGEND_FONTSIZE, title_fontsize=ps.LEGEND_FONTSIZE, frameon=False)
    if spare:  # the unused slot holds the legends: no empty panel
        first = spare[0].legend(handles=by_n, loc="upper center", title=titles[0], ncol=min(len(by_n), 3), **style)
        spare[0].add_artist(first)
        spare[0].legend(handles=by_backend, loc="lower center", title=titles[1], ncol=1 if len(spare) == 1 else 2, **style)
    else:
        fig.legend(by_n, [h.get_label() for h in by_n], loc="outside lower left", title=titles[0], ncol=min(len(by_n), 3), **style)
        fig.legend(by_backend, [h.get_label() for h in by_backend], loc="outside lower right", title=titles[1], ncol=2, **style)
    return fig


def scaling_section(doc: Document, result: ScalingResult, root: Path) -> None:
    """The report's section: Fig. 8, the time tables beside the operation counts, the
    largest team within tau; writes ``figures/fig8_scaling.png`` and ``tables/scaling.csv``."""
    spec, tau, meta = result.spec, result.params.tau, result.meta
    doc.heading("Plan time against N and M (Fig. 8)")
    load = meta.get("load_average")
    doc.para(
        f"Median wall-clock time of one plan() call over {spec.repeats} generated instances per cell "
        f"({'robust' if spec.robust else 'nominal'}, UAV 0 planning, each backend's default options, one warm-up plan "
        f"not timed), beside the operation count of section IV-A with unit constants. Cells: 'refused' (every plan "
        f"failed, e.g. tree-brute above its enumeration limit), 'timeout' (a plan took over {spec.plan_timeout_s:g} s), "
        f"'crashed' (the worker process died), 'skipped' (a smaller cell was slower than {spec.slow_limit_s:g} s, "
        "timed out or crashed). "
        f"Study wall time {meta.get('wall_time_s', float('nan')):.0f} s on {meta.get('cpu_count', '?')} cores"
        + (f", load average at the end {load}" if load else "") + "."
    )
    plot_scaling(result, root / "figures" / "fig8_scaling.png")
    doc.image(
        "figures/fig8_scaling.png",
        "median plan time against M per N and backend, against N at fixed M, and the operation count (Fig. 8); "
        "cells without a time are marked in the shaded band at the top of their panel (x refused, triangle timed out, "
        "star crashed, circle skipped); vector copy figures/fig8_scaling.pdf",
    )
    for caption, header, rows in time_tables(result):
        doc.para(caption)
        doc.table(header, rows)
    header, rows = largest_team_rows(result)
    doc.para(
        f"Largest team N planned within tau = {tau:g} s (median), per M: over the grid N = {min(spec.n_uavs)}..{max(spec.n_uavs)}, "
        f"and at M = {spec.team_nodes} the search goes on while the previous N planned within tau, up to N = {spec.team_max_uavs}."
    )
    doc.table(header, rows)
    write_tables([scaling_table(result)], root / "tables")
