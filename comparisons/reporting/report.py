"""The comparison report: tables, the paper's figures (Figs. 5-8) and the claims table,
redrawn from the saved runs of a sweep and its saved scaling study (nothing is re-run);
the tidy metrics tables (``tables/``) are written beside it."""

from __future__ import annotations

from pathlib import Path

from comparisons.reporting.claims import MIN_SEEDS
from comparisons.reporting.own_claims import all_claims, claims_sample, own_horizons
from comparisons.reporting.references_report import ceiling_section, load_ceilings, load_peers, peers_section
from comparisons.reporting.document import Document
from comparisons.reporting.horizon_report import horizon_cells, horizon_section
from comparisons.reporting.figures import RunGroup, plot_cumulative_disguise, plot_min_snr, series_figure, tracks_figure
from comparisons.reporting.plot_style import DISGUISE_NOTE, save_figure
from comparisons.experiments.scaling import ScalingResult
from comparisons.reporting.scaling_report import scaling_section
from comparisons.reporting.stats import CAUSE_METRICS, COVERTNESS_METRICS, MIN_SEEDS_FOR_INTERVAL, SUMMARY_METRICS, truth_metrics
from comparisons.experiments.sweep import reported_cells
from comparisons.reporting.tidy import metrics_tables, write_tables
from covert_nmpc.io_utils import atomic_write_text
from covert_nmpc.planners.registry import backend_order, backends_where, paper_method
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics_record import RunMetrics


def load_cells(root: Path) -> list[tuple[Path, RunMetrics]]:
    """(run directory, metrics) of the cells of the last sweep in ``root`` (:func:`comparisons.experiments.sweep.reported_cells`)."""
    return reported_cells(root)


def _groups(metrics: list[RunMetrics]) -> list[tuple[tuple[str, str, int | None, str], list[RunMetrics]]]:
    """The runs by (scenario, backend, horizon, constraints), in report order (a
    ``metrics.json`` of a version before horizons has none: None)."""
    groups: dict[tuple[str, str, int | None, str], list[RunMetrics]] = {}
    for m in metrics:
        groups.setdefault((m.scenario, m.backend, m.horizon, m.constraints), []).append(m)
    return sorted(groups.items(), key=lambda kv: (kv[0][0], backend_order(kv[0][1]), kv[0][2] or 0, kv[0][3]))


def _shown(horizon: int | None) -> str:
    return "" if horizon is None else str(horizon)


def summary_rows(metrics: list[RunMetrics]) -> list[list[str]]:
    """A row per (scenario, backend, horizon, constraints) over its seeds."""
    rows = []
    for (scen, backend, horizon, mode), ms in _groups(metrics):
        median_ms = 1e3 * float(sorted(m.solve_time.median_s for m in ms)[len(ms) // 2])
        rows.append([scen, backend, _shown(horizon), mode, str(len(ms))] + [metric.fmt(ms) for metric in SUMMARY_METRICS] + [f"{median_ms:.2f}"])
    return rows


SUMMARY_HEADER = ["scenario", "backend", "horizon", "constraints", "seeds"] + [m.label for m in SUMMARY_METRICS] + ["median plan (ms)"]


def truth_header() -> list[str]:
    return ["scenario", "backend", "horizon", "constraints", "seeds"] + [m.label for m in truth_metrics()]


def truth_rows(metrics: list[RunMetrics]) -> list[list[str]]:
    """Per (scenario, backend, horizon, constraints): the mean per run of every constraint's
    count on the truth, the infeasible and fallback UAV-slots and the inverted flight."""
    return [
        [scen, backend, _shown(horizon), mode, str(len(ms))] + [metric.fmt(ms) for metric in truth_metrics()]
        for (scen, backend, horizon, mode), ms in _groups(metrics)
    ]


def cause_header() -> list[str]:
    return ["scenario", "backend", "horizon", "constraints", "seeds"] + [m.label for m in CAUSE_METRICS]


def cause_rows(metrics: list[RunMetrics]) -> list[list[str]]:
    """Per (scenario, backend, horizon, constraints): the mean per run of the truth's
    violations by cause, and of those found between the instants."""
    return [
        [scen, backend, _shown(horizon), mode, str(len(ms))] + [metric.fmt(ms) for metric in CAUSE_METRICS]
        for (scen, backend, horizon, mode), ms in _groups(metrics)
    ]
COVERTNESS_HEADER = ["scenario", "backend", "horizon", "constraints", "seeds", "sensing range (m)", "notice range (m)"] + [
    m.label for m in COVERTNESS_METRICS
]


def covertness_rows(metrics: list[RunMetrics]) -> list[list[str]]:
    """Per (scenario, backend, horizon, constraints) whose runs set a sensing or a notice
    range: the flight beyond the sensing range and the disguise split by the notice range
    (per UAV per node per slot), the mean over seeds."""
    rows = []
    for (scen, backend, horizon, mode), ms in _groups(metrics):
        if all(m.sensing is None and m.disguise_split is None for m in ms):
            continue
        ranges = [", ".join(sorted({f"{v:g}" for v in values if v is not None})) or "unset" for values in ([m.sensing_range_m for m in ms], [m.notice_range_m for m in ms])]
        rows.append([scen, backend, _shown(horizon), mode, str(len(ms)), *ranges] + [metric.fmt(ms) for metric in COVERTNESS_METRICS])
    return rows


def _pick(cells: list[tuple[Path, RunMetrics]], scenario: str, backend: str, constraints: str | None = None) -> Path | None:
    """The first seed's run of ``backend`` in ``scenario`` at its shortest horizon flown."""
    runs = _runs(cells, scenario, backend, constraints, shortest_horizon(cells, scenario, backend))
    return runs[0] if runs else None


def shortest_horizon(cells: list[tuple[Path, RunMetrics]], scenario: str, backend: str) -> int | None:
    """The shortest horizon ``backend`` flew in ``scenario`` (None: none flown, or files without horizons)."""
    flown = [m.horizon for _, m in cells if m.scenario == scenario and m.backend == backend and m.horizon is not None]
    return min(flown) if flown else None


def _baseline_run(cells: list[tuple[Path, RunMetrics]], scenario: str) -> Path | None:
    """The first seed's run of the first baseline (a backend that does not enforce the
    constraints: random) flown in ``scenario``."""
    for backend in backends_where(lambda c: not c.enforces_constraints):
        path = _pick(cells, scenario, backend)
        if path is not None:
            return path
    return None


def _runs(
    cells: list[tuple[Path, RunMetrics]], scenario: str, backend: str, constraints: str | None = None, horizon: int | None = None
) -> list[Path]:
    """The run directories of one cell (at ``horizon``; None: any), by seed."""
    seeds = sorted(
        (m.seed, path)
        for path, m in cells
        if m.scenario == scenario and m.backend == backend and (constraints is None or m.constraints == constraints)
        and (horizon is None or m.horizon == horizon)
    )
    return [path for _, path in seeds]


def scenario_figures(cells, scenario: str, fig_dir: Path, method: str) -> list[tuple[str, str]]:
    """Figures in the form of the paper's Fig. 5: tracks and altitudes for nominal,
    robust and the random baseline (the first seed of each); min_j F_j against C and
    the cumulative disguise, the mean over seeds of every (backend, constraints) cell.
    Each is a PNG with a PDF beside it; returns (PNG name, caption) pairs."""
    picks = [
        ("no error bounds", _pick(cells, scenario, method, "nominal")),
        ("with error bounds", _pick(cells, scenario, method, "robust")),
        ("random baseline", _baseline_run(cells, scenario)),
    ]
    picks = [(label, path) for label, path in picks if path is not None]
    made = []
    if picks:
        rows = []
        for label, path in picks:
            log = SimLog.load(path / "log.npz")
            rows.append((f"{label} ({log.meta['backend']}, seed {log.meta['seed']})", log))
        name = f"{scenario}_tracks.png"
        save_figure(tracks_figure(rows, f"{scenario}: UAV and node tracks"), fig_dir / name)
        seeds = ", ".join(label for label, _ in rows)
        made.append((name, f"{scenario}: UAV tracks and altitudes (a-f of the paper's figure): {seeds}; vector copy figures/{Path(name).with_suffix('.pdf')}"))
    # SNR and disguise: every backend and constraint mode, the mean over seeds
    compare = sorted(
        {(m.backend, m.horizon, m.constraints) for _, m in cells if m.scenario == scenario},
        key=lambda bhc: (backend_order(bhc[0]), bhc[1] or 0, bhc[2]),
    )
    horizons = {b: sorted({h for c, h, _ in compare if c == b and h is not None}) for b, _, _ in compare}
    several = any(len(hs) > 1 for hs in horizons.values())  # a backend at several horizons: labels name them
    groups = [
        RunGroup.of([SimLog.load(p / "log.npz") for p in _runs(cells, scenario, b, mode, h)], several, horizons[b]) for b, h, mode in compare
    ]
    if groups:
        n = sorted({len(g.logs) for g in groups})
        band = (
            f"Lines: mean over seeds; shaded: 95 % Student-t interval of the mean (drawn from {MIN_SEEDS_FOR_INTERVAL} seeds on)"
            if n[-1] >= MIN_SEEDS_FOR_INTERVAL else f"Lines: mean over {' or '.join(map(str, n))} seed(s), no interval band (fewer than {MIN_SEEDS_FOR_INTERVAL} seeds)"
        )
        styles = "marker and colour: backend (markers of coinciding lines alternate); line style: robust solid, nominal dashed (hollow markers), random baseline dotted"
        for kind, draw, title, caption in (
            ("min_snr", plot_min_snr, "eavesdropping performance", "min_j F_j against the threshold C (g)"),
            ("disguise", plot_cumulative_disguise, "cumulative disguise", f"cumulative disguise (h): {DISGUISE_NOTE}"),
        ):
            name = f"{scenario}_{kind}.png"
            save_figure(series_figure(groups, draw, f"{scenario}: {title}"), fig_dir / name)
            made.append((name, f"{scenario}: {caption}. {band}; {styles}; vector copy figures/{Path(name).with_suffix('.pdf')}"))
    return made


def horizon_studies(root: Path) -> list[Path]:
    """The compare directories ``<root>/horizons*/`` (each with its ``sweep.json``): horizon
    studies made beside the report's runs, shown in its report."""
    return sorted(p for p in Path(root).glob("horizons*") if (p / "sweep.json").is_file())


def write_report(root: Path, title: str = "covert-nmpc comparison", command: str = "", method: str | None = None) -> Path:
    """Write ``report.md``, ``report.html``, ``figures/`` and ``tables/`` under ``root``
    (with the scaling section when ``root/scaling/scaling.json`` exists). ``command``,
    the line that regenerates the report, is kept in ``command.txt`` for redraws."""
    root = Path(root)
    method = method or paper_method()
    command_file = root / "command.txt"
    if command:
        atomic_write_text(command_file, command + "\n")
    elif command_file.exists():
        command = command_file.read_text().strip()
    cells = load_cells(root)
    metrics = [m for _, m in cells]
    fig_dir = root / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    doc = Document(title)
    if command:
        doc.para("Regenerate with:")
        doc.code(command)
    doc.para(
        f"{len(cells)} closed-loop runs. Every metric is judged on the true positions; intervals are 95% Student-t "
        f"intervals of the mean over seeds, clipped to the quantity's physical range, and shown from {MIN_SEEDS_FOR_INTERVAL} seeds "
        f"on (below, the mean and the number of seeds n). The paper's method is the tree search with its pruning ({method})."
    )
    doc.heading("The paper's claims beside our measurements")
    ceilings, peers = load_ceilings(root), load_peers(root)
    sample = claims_sample(metrics)
    if sample is not None and sample.tentative:
        doc.para(
            f"These verdicts are {sample.mark()}: a verdict drawn from fewer than {MIN_SEEDS} seeds per cell, or from "
            "missions shorter than the scenario's, may flip on a longer run (the full comparison flies 20 seeds of the whole mission)."
        )
    doc.table(
        ["claim (docs/model.md section 8; ours: docs/comparisons.md)", "measured", "verdict"],
        [[r.claim, r.measured, r.shown_verdict] for r in all_claims(metrics, method, ceilings, peers)],
    )
    doc.heading("All runs")
    doc.table(SUMMARY_HEADER, summary_rows(metrics))
    doc.heading("Every constraint on the truth")
    doc.para(
        "Per run, the mean over seeds: the violations of every constraint judged on the true positions (docs/log_format.md: "
        "instants, (instant, UAV) pairs or windows), the UAV-slots whose plan was infeasible or failed and those that flew "
        "the fallback, and the share of the flight time with abs(theta) > pi/2 (past the vertical: inverted or looping)."
    )
    doc.table(truth_header(), truth_rows(metrics))
    doc.para(
        "The same violations by cause, the first that applies (docs/model.md section 11): a teammate's fault (a rogue), "
        "the fallback flown by a UAV involved, disagreement between plans each safe on its own, estimation error; and the "
        "violations found only between the instants, by ten samples of each slot's exact trajectory (not in the counts above); "
        "with a rogue teammate, the violations in its slots that involve a planning UAV where a safe command existed, and "
        "the planning UAV-slots where none did."
    )
    doc.table(cause_header(), cause_rows(metrics))
    covertness = covertness_rows(metrics)
    if covertness:
        doc.heading("What covertness is counted on")
        doc.para(
            "Per run, the mean over seeds, on the true positions at the end of every flown slot (docs/log_format.md): the share "
            "of the flight time with no node within the sensing range ([estimation] sensing_range) and the farthest a UAV was "
            "from its nearest node; the disguise per UAV per node per slot earned within a node's notice range ([model] "
            "notice_range) and beyond it (the two add up to the run's disguise), and the part of the latter earned where the UAV "
            "was beyond the notice range of every node: a score that rests on it rests on fleeing, not on covertness."
        )
        doc.table(COVERTNESS_HEADER, covertness)
    extra_tables = horizon_section(doc, horizon_cells(cells), fig_dir, own_horizons(metrics))
    for sub in horizon_studies(root):  # studies of their own beside the report's runs
        sub_cells = reported_cells(sub)
        command = (sub / "command.txt").read_text().strip() if (sub / "command.txt").exists() else ""
        extra_tables += horizon_section(doc, horizon_cells(sub_cells), fig_dir, own_horizons([m for _, m in sub_cells]), sub.name, command)
    ceiling_section(doc, ceilings, metrics)
    peers_section(doc, peers)
    tables, parquet = write_tables(metrics_tables([(path.name, m) for path, m in cells]) + extra_tables, root / "tables")
    doc.para(
        "Tidy tables (docs/comparisons.md lists the columns): "
        + ", ".join(f"tables/{p.name}" for p in tables if p.suffix == ".csv")
        + (" and the same as Parquet." if parquet else "; Parquet skipped (pyarrow is not installed).")
    )
    for scenario in sorted({m.scenario for m in metrics}):
        doc.heading(f"Figures: {scenario}")
        for name, caption in scenario_figures(cells, scenario, fig_dir, method):
            doc.image(f"figures/{name}", caption)
    scaling_path = root / "scaling" / "scaling.json"
    if scaling_path.exists():
        scaling_section(doc, ScalingResult.load(scaling_path), root)
    atomic_write_text(root / "report.md", doc.markdown())
    atomic_write_text(root / "report.html", doc.html())
    return root / "report.md"
