"""Figure, tables and tidy CSV of a scaling study, drawn only from its saved result."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from comparisons.document import Document  # noqa: E402
from comparisons.scaling import MEASURED, TIMEOUT, ScalingResult, operation_count  # noqa: E402
from comparisons.tidy import Table, write_tables  # noqa: E402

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


def plot_scaling(result: ScalingResult, path: Path) -> Path:
    """Fig. 8's form: median plan time against M, a line per N, one panel per backend;
    a panel of the time against N at M = team_nodes (the team search), a line per
    backend; and a last panel with the operation counts of section IV-A."""
    spec, tau = result.spec, result.params.tau
    against_n = f"against N at M = {spec.team_nodes}"
    panels = list(spec.backends) + [against_n, "operation count"]
    ncols = min(3, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.6 * nrows), squeeze=False)
    M = np.array(spec.n_nodes)
    for k, name in enumerate(panels):
        ax = axes[k // ncols, k % ncols]
        if name == against_n:
            for b in spec.backends:
                cells = sorted((c for c in result.cells if c.backend == b and c.n_nodes == spec.team_nodes), key=lambda c: c.n_uavs)
                y = [c.median_s if c.state == MEASURED else np.nan for c in cells]
                if np.any(np.isfinite(y)):
                    line = ax.plot([c.n_uavs for c in cells], y, "o-", ms=3, lw=1.2, label=b)[0]
                    late = [c.n_uavs for c in cells if c.state == TIMEOUT]
                    ax.plot(late, [spec.plan_timeout_s] * len(late), "x", ms=7, color=line.get_color())
            ax.axhline(tau, color="r", ls=":", lw=1, label=f"tau = {tau:g} s (x: a plan over {spec.plan_timeout_s:g} s)")
            ax.set_yscale("log")
            ax.set_xlabel("N (UAVs)")
            ax.set_ylabel("median plan time (s)")
            ax.set_title(name, fontsize=10)
            ax.legend(fontsize=6, loc="best")
            continue
        for n in spec.n_uavs:
            if name == "operation count":
                y = [operation_count(result.params, n, m) for m in M]
            else:
                cells = [result.cell(name, n, m) for m in M]
                y = [c.median_s if c is not None and c.state == MEASURED else np.nan for c in cells]
            if np.any(np.isfinite(y)):
                ax.plot(M, y, "o-", ms=3, lw=1.2, label=f"N = {n}")
        if name != "operation count":
            ax.axhline(tau, color="r", ls=":", lw=1, label=f"tau = {tau:g} s")
            ax.set_ylabel("median plan time (s)")
        else:
            ax.set_ylabel("operations (unit constants)")
        ax.set_yscale("log")
        ax.set_xlabel("M (nodes)")
        ax.set_xticks(M)
        ax.set_title(name, fontsize=10)
        ax.legend(fontsize=7)
    for k in range(len(panels), nrows * ncols):
        axes[k // ncols, k % ncols].axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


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
    doc.image("figures/fig8_scaling.png", "median plan time against M per N and backend, against N at fixed M, and the operation count (Fig. 8)")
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
