"""The horizon study: the same backends flown at several horizons on the same cells
(``compare --backends nmpc@L=3,nmpc@L=10`` or ``--horizon 3,6,10``), drawn only from the
saved runs.

Per (scenario, backend, horizon) of the robust runs: the disguise, every truth violation,
the infeasible UAV-slots and the plan times pooled over every UAV-slot of every seed
(median and 95th percentile, read from the logs). :func:`recommend` picks a horizon per
backend by a stated rule (:data:`RULE`), computed from those numbers, never written in
advance; the report shows it beside the horizon the presets set.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from comparisons.reporting import plot_style as ps
from comparisons.reporting.document import Document
from comparisons.reporting.stats import DISGUISE, INFEASIBLE_PERCENT, Interval
from comparisons.reporting.tidy import Table
from covert_nmpc.planners.horizon import Lane
from covert_nmpc.planners.registry import backend_order
from covert_nmpc.sim.log import SimLog
from covert_nmpc.sim.metrics_record import RunMetrics

#: A plan must come within this many seconds at the 95th percentile (the real-time target).
REAL_TIME_P95_S = 1.0
#: Horizons whose disguise is within this share of the best qualified one count as equal;
#: the shortest of them is recommended (the cheapest within the seeds' noise).
EQUAL_SHARE = 0.02
RULE = (
    f"a horizon qualifies for a backend when, in every scenario of the study, no run breaks any constraint on the truth and "
    f"the 95th percentile of its plan times (over every UAV-slot of every seed) is at most {REAL_TIME_P95_S:g} s; among the "
    f"qualified horizons, each scored by the mean over the scenarios of its disguise as a share of the best disguise that "
    f"backend flew in the scenario, the recommended one is the shortest within {100 * EQUAL_SHARE:g} points of the best score"
)


@dataclass(frozen=True)
class HorizonCell:
    """The robust runs of one (scenario, backend, horizon), one per seed."""

    scenario: str
    backend: str
    horizon: int
    runs: tuple[RunMetrics, ...]
    plan_times_s: np.ndarray  #: every UAV-slot's plan time of every seed (NaN dropped)

    @property
    def label(self) -> str:
        return Lane(self.backend, self.horizon).label

    @property
    def disguise(self) -> Interval:
        return DISGUISE.interval(self.runs)

    @property
    def infeasible(self) -> Interval:
        return INFEASIBLE_PERCENT.interval(self.runs)

    @property
    def violations_per_run(self) -> float:
        return float(np.mean([m.truth_violations for m in self.runs]))

    @property
    def runs_violating(self) -> int:
        return sum(m.truth_violations > 0 for m in self.runs)

    def plan_time_s(self, q: float) -> float:
        return float(np.percentile(self.plan_times_s, q)) if self.plan_times_s.size else float("nan")

    @property
    def real_time(self) -> bool:
        return self.plan_time_s(95) <= REAL_TIME_P95_S

    @property
    def safe(self) -> bool:
        return self.runs_violating == 0


def _plan_times(paths: list[Path]) -> np.ndarray:
    times = [SimLog.load(p / "log.npz").solve_time.ravel() for p in paths]
    x = np.concatenate(times) if times else np.zeros(0)
    return x[np.isfinite(x)]


def horizon_cells(cells: list[tuple[Path, RunMetrics]]) -> list[HorizonCell]:
    """The robust cells of every scenario in which some backend flew two horizons or
    more (empty: no horizon study in this sweep), in report order."""
    robust = [(p, m) for p, m in cells if m.constraints == "robust" and m.horizon is not None]
    flown: dict[tuple[str, str], set[int]] = {}
    for _, m in robust:
        flown.setdefault((m.scenario, m.backend), set()).add(m.horizon)
    studied = {scen for (scen, _), hs in flown.items() if len(hs) > 1}
    groups: dict[tuple[str, str, int], list[tuple[Path, RunMetrics]]] = {}
    for p, m in robust:
        if m.scenario in studied:
            groups.setdefault((m.scenario, m.backend, m.horizon), []).append((p, m))
    out = []
    for (scen, backend, h), members in sorted(groups.items(), key=lambda kv: (kv[0][0], backend_order(kv[0][1]), kv[0][2])):
        members.sort(key=lambda pm: pm[1].seed)
        out.append(HorizonCell(scen, backend, h, tuple(m for _, m in members), _plan_times([p for p, _ in members])))
    return out


@dataclass(frozen=True)
class Recommendation:
    backend: str
    horizon: int | None  #: None: no horizon qualified
    scores: dict[int, float]  #: horizon -> mean share of the backend's best disguise per scenario (qualified or not)
    qualified: tuple[int, ...]
    why: str


def recommend(study: list[HorizonCell]) -> list[Recommendation]:
    """Per backend flown at two horizons or more in every scenario of ``study``: the
    horizon :data:`RULE` picks."""
    scenarios = sorted({c.scenario for c in study})
    out = []
    for backend in sorted({c.backend for c in study}, key=backend_order):
        mine = [c for c in study if c.backend == backend]
        horizons = sorted(set.intersection(*({c.horizon for c in mine if c.scenario == s} for s in scenarios)))
        if len(horizons) < 2:
            continue
        cell = {(c.scenario, c.horizon): c for c in mine}
        best = {s: max(cell[s, h].disguise.mean for h in horizons) for s in scenarios}
        scores = {h: float(np.mean([cell[s, h].disguise.mean / best[s] for s in scenarios])) for h in horizons}
        qualified = tuple(h for h in horizons if all(cell[s, h].safe and cell[s, h].real_time for s in scenarios))
        if not qualified:
            out.append(Recommendation(backend, None, scores, (), "no horizon is safe on the truth and real-time in every scenario"))
            continue
        top = max(scores[h] for h in qualified)
        pick = min(h for h in qualified if scores[h] >= top - EQUAL_SHARE)
        dropped = [h for h in horizons if h not in qualified]
        why = f"{100 * scores[pick]:.1f} % of its best disguise on average (best qualified: {100 * top:.1f} %)"
        if dropped:
            reasons = []
            for h in dropped:
                bad = [s for s in scenarios if not cell[s, h].safe]
                slow = [s for s in scenarios if not cell[s, h].real_time]
                parts = ([f"truth violations in {', '.join(bad)}"] if bad else []) + ([f"p95 over {REAL_TIME_P95_S:g} s in {', '.join(slow)}"] if slow else [])
                reasons.append(f"L = {h}: {'; '.join(parts)}")
            why += "; not qualified: " + "; ".join(reasons)
        out.append(Recommendation(backend, pick, scores, qualified, why))
    return out


STUDY_HEADER = [
    "scenario", "lane", "seeds", "disguise / UAV / node / slot (m)", "truth violations per run", "runs with a violation",
    "infeasible UAV-slots (%)", "median plan (ms)", "p95 plan (ms)",
]


def study_rows(study: list[HorizonCell]) -> list[list[str]]:
    return [
        [c.scenario, c.label, str(len(c.runs)), c.disguise.fmt(2), f"{c.violations_per_run:.2f}", f"{c.runs_violating} of {len(c.runs)}",
         c.infeasible.fmt(1), f"{1e3 * c.plan_time_s(50):.1f}", f"{1e3 * c.plan_time_s(95):.1f}"]
        for c in study
    ]


def study_table(study: list[HorizonCell], stem: str = "horizon_study") -> Table:
    """``<stem>.csv``: one row per (scenario, backend, horizon)."""
    columns = ("scenario", "backend", "horizon", "seeds", "disguise_mean", "truth_violations_per_run", "runs_with_violation",
               "infeasible_pct_mean", "plan_median_s", "plan_p95_s")
    rows = tuple(
        {"scenario": c.scenario, "backend": c.backend, "horizon": c.horizon, "seeds": len(c.runs), "disguise_mean": c.disguise.mean,
         "truth_violations_per_run": c.violations_per_run, "runs_with_violation": c.runs_violating,
         "infeasible_pct_mean": c.infeasible.mean, "plan_median_s": c.plan_time_s(50), "plan_p95_s": c.plan_time_s(95)}
        for c in study
    )
    return Table(stem, columns, rows)


def horizon_figure(study: list[HorizonCell]) -> Figure:
    """Per scenario (columns): the disguise (top; 95 % t-interval bars from
    :data:`MIN_SEEDS_FOR_INTERVAL` seeds on) and the median (solid) and p95 (dashed) plan
    time (bottom, log scale, the real-time line dotted) against the horizon, a line per backend."""
    scenarios = sorted({c.scenario for c in study})
    fig, axes = ps.new_figure(2.6 * len(scenarios) + 0.6, 5.2, nrows=2, ncols=len(scenarios), squeeze=False, sharex=True)
    handles: dict[str, object] = {}
    for col, scen in enumerate(scenarios):
        top, bottom = axes[0][col], axes[1][col]
        mine = [c for c in study if c.scenario == scen]
        for backend in sorted({c.backend for c in mine}, key=backend_order):
            cs = sorted((c for c in mine if c.backend == backend), key=lambda c: c.horizon)
            style = ps.backend_style(backend)
            x = [c.horizon for c in cs]
            d = [c.disguise for c in cs]
            err = None
            if all(v.low is not None for v in d):
                err = np.array([[v.mean - v.low for v in d], [v.high - v.mean for v in d]])
            line = top.errorbar(x, [v.mean for v in d], yerr=err, color=style.colour, marker=style.marker, ms=4.5, lw=1.4, capsize=2.5, zorder=style.zorder)
            handles.setdefault(backend, line)
            bottom.plot(x, [c.plan_time_s(50) for c in cs], color=style.colour, marker=style.marker, ms=4.5, lw=1.4, zorder=style.zorder)
            bottom.plot(x, [c.plan_time_s(95) for c in cs], color=style.colour, marker=style.marker, ms=3.5, lw=1.0, ls="--", mfc="white", zorder=style.zorder)
        bottom.axhline(REAL_TIME_P95_S, color=ps.THRESHOLD_COLOUR, ls=":", lw=1.0)
        bottom.set_yscale("log")
        top.set_title(scen, fontsize=9)
        bottom.set_xlabel("horizon L [slots]")
        if col == 0:
            top.set_ylabel("disguise / UAV / node / slot (m)")
            bottom.set_ylabel("plan time [s]: median, p95 (dashed)")
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
    ps.legend_below(fig, list(handles.values()), list(handles.keys()), ncol=min(len(handles), 6))
    return fig


def horizon_section(
    doc: Document, study: list[HorizonCell], fig_dir: Path, preset_horizons: dict[tuple[str, str], int] | None = None,
    name: str = "", command: str = "",
) -> list[Table]:
    """The report's horizon study (nothing when ``study`` is empty); returns its tidy table.
    ``preset_horizons``: (scenario, backend) -> the horizon the scenario gives the backend;
    ``name``: the study's sub-directory (a study beside the report's own runs: its heading,
    figure and table carry the name), ``command``: the line that ran it."""
    if not study:
        return []
    doc.heading(f"Horizon study: {name}/" if name else "Horizon study")
    if command:
        doc.para(f"Runs of the sub-directory {name}/, made with:")
        doc.code(command)
    seeds = sorted({len(c.runs) for c in study})
    first = sorted({m.seed for c in study for m in c.runs})
    doc.para(
        f"The robust runs of every backend flown at several horizons, {' or '.join(map(str, seeds))} seeds a cell "
        f"(seeds {first[0]}..{first[-1]}). W, the window of "
        "the average distance judged on the truth, stays the scenario's at every horizon, and a plan longer than W keeps every "
        "window of W ending in its horizon (rolling, the flown slots from the UAV's memory; docs/model.md section 5). Truth "
        "violations: every constraint's count on the true positions per run (docs/log_format.md). Plan times: every UAV-slot of "
        "every seed pooled, 2 cores shared by the sweep's workers."
    )
    doc.table(STUDY_HEADER, study_rows(study))
    stem = f"horizon_study_{name}" if name else "horizon_study"
    figure = f"{stem}.png"
    ps.save_figure(horizon_figure(study), fig_dir / figure)
    doc.image(f"figures/{figure}", f"Disguise and plan time against the horizon L per backend (robust, mean over seeds); vector copy figures/{stem}.pdf")
    recs = recommend(study)
    if recs:
        doc.para(f"The recommended horizon per backend, by this rule: {RULE}.")
        rows = []
        for r in recs:
            presets = sorted({h for (s, b), h in (preset_horizons or {}).items() if b == r.backend and any(c.scenario == s for c in study)})
            scores = ", ".join(f"L = {h}: {100 * v:.1f} %" + ("" if h in r.qualified else " (not qualified)") for h, v in sorted(r.scores.items()))
            rows.append([r.backend, "none" if r.horizon is None else str(r.horizon), ", ".join(map(str, presets)) or "n/a", scores, r.why])
        doc.table(["backend", "recommended L", "scenarios' own L", "score per horizon", "why"], rows)
    return [study_table(study, stem)]
