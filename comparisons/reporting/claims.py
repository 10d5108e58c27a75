"""The paper's claims (docs/model.md section 8) beside our measurements.

Each claim is a rule evaluated on the sweep's metrics; the verdict (held / not held /
differs / not measured) is computed from the numbers, never written in advance.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Mapping

from comparisons.reporting.stats import DISGUISE, MIN_SEEDS_FOR_INTERVAL, SLOTS_BELOW_C, Interval, Metric
from covert_nmpc.planners.registry import capabilities_of, paper_method
from covert_nmpc.sim.metrics_record import RunMetrics, count_label, in_flight

HELD, NOT_HELD, NOT_MEASURED = "held", "not held", "not measured"
DIFFERS_SOME = "differs (held in some scenarios only)"
DIFFERS_VALUES = "differs (same order, other values)"


@dataclass(frozen=True)
class ClaimRow:
    claim: str  #: the claim in full (the report's table)
    measured: str  #: per scenario, means with intervals
    verdict: str
    label: str = ""  #: the claim in a few words (the line printed by ``compare``)
    short: str = ""  #: the measured means in a few words
    #: "tentative (n seeds, k slots)" when the verdict rests on a short sample (:class:`Sample`), else ""
    tentative: str = ""

    @property
    def shown_verdict(self) -> str:
        """The verdict as printed: with its tentative mark, if any."""
        return f"{self.verdict}, {self.tentative}" if self.tentative else self.verdict

    def line(self) -> str:
        """One line: the claim in short, the verdict, the measured means."""
        return f"{self.label or self.claim}: {self.shown_verdict} ({self.short or self.measured})"


#: Fewer seeds per cell than this make every verdict drawn from the runs tentative (as
#: intervals, shown from this many seeds on).
MIN_SEEDS = MIN_SEEDS_FOR_INTERVAL


@dataclass(frozen=True)
class Sample:
    """How much the runs behind a verdict hold: the fewest seeds of any cell (scenario,
    backend, horizon, constraints), the fewest slots of any run, and whether some run
    flew fewer slots than its scenario's mission (or was cut short)."""

    seeds: int
    slots: int
    shortened: bool

    @classmethod
    def of(cls, metrics: list[RunMetrics], mission_slots: Mapping[str, int]) -> "Sample | None":
        """``mission_slots``: scenario -> its mission's slots (a scenario not in it: the
        longest run of it). None without runs."""
        if not metrics:
            return None
        cells: dict[tuple, set[int]] = {}
        longest: dict[str, int] = {}
        for m in metrics:
            cells.setdefault((m.scenario, m.backend, m.horizon, m.constraints), set()).add(m.seed)
            longest[m.scenario] = max(longest.get(m.scenario, 0), m.slots)
        mission = {s: mission_slots.get(s, k) for s, k in longest.items()}
        shortened = any(m.slots < mission[m.scenario] or not m.complete for m in metrics)
        return cls(min(len(seeds) for seeds in cells.values()), min(m.slots for m in metrics), shortened)

    @property
    def tentative(self) -> bool:
        return self.seeds < MIN_SEEDS or self.shortened

    def mark(self) -> str:
        """``tentative (2 seeds, 30 slots)`` for a short sample, else ""."""
        if not self.tentative:
            return ""
        return f"tentative ({count_label_n(self.seeds, 'seed')}, {count_label_n(self.slots, 'slot')})"


def count_label_n(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def mark_tentative(rows: list[ClaimRow], sample: "Sample | None") -> list[ClaimRow]:
    """``rows`` with the sample's tentative mark on every measured verdict."""
    if sample is None or not sample.tentative:
        return rows
    return [r if r.verdict == NOT_MEASURED else replace(r, tentative=sample.mark()) for r in rows]


def _select(metrics: list[RunMetrics], **where) -> list[RunMetrics]:
    return [m for m in metrics if all(getattr(m, k) == v for k, v in where.items())]


def at_shortest_horizon(metrics: list[RunMetrics]) -> list[RunMetrics]:
    """The cells of each (scenario, backend) at the shortest horizon it flew there (the
    paper's L = 3 in the presets): a backend flown at several horizons is judged once.
    Files without a horizon (older versions) are all kept."""
    shortest: dict[tuple, int] = {}
    for m in metrics:
        if m.horizon is not None:
            key = (m.scenario, m.backend)
            shortest[key] = min(shortest.get(key, m.horizon), m.horizon)
    return [m for m in metrics if m.horizon is None or m.horizon == shortest[(m.scenario, m.backend)]]


def evaluate_claims(metrics: list[RunMetrics], method: str | None = None) -> list[ClaimRow]:
    """The claims table from the metrics of all cells of a sweep. ``method``: the
    backend the claims are about (default: the one marked ``paper_method``, tree-paper);
    "the random baseline" is every backend that does not enforce the constraints. Each
    backend is judged at its shortest horizon flown (:func:`at_shortest_horizon`)."""
    method = method or paper_method()
    metrics = at_shortest_horizon(metrics)
    rows: list[ClaimRow] = []
    scenarios = sorted({m.scenario for m in metrics})
    baseline = [m for m in metrics if not capabilities_of(m.backend).enforces_constraints]

    def per_scenario(metric: Metric, of: list[RunMetrics] = metrics, **where) -> dict[str, Interval]:
        return {s: metric.interval(_select(of, scenario=s, **where)) for s in scenarios}

    def count_text(ci: dict[str, Interval]) -> str:
        return "slots below C per run, " + "; ".join(f"{s}: {v.fmt(1)}" for s, v in ci.items() if v.n)

    def means(ci: dict[str, Interval], digits: int = 1) -> str:
        return ", ".join(f"{s} {v.mean:.{digits}f}" for s, v in ci.items() if v.n) or "n/a"

    def measured(ci: dict[str, Interval]) -> list[Interval]:
        return [v for v in ci.values() if v.n]

    # 1. robust: (7) holds at every slot (a count: a zero mean means zero in every run)
    robust_below = per_scenario(SLOTS_BELOW_C, backend=method, constraints="robust")
    rows.append(
        ClaimRow(
            f"With error bounds ({method}, robust) the surveillance requirement (7) holds at every slot",
            count_text(robust_below),
            _verdict(measured(robust_below), lambda v: v.mean == 0 and v.high in (None, 0)),
            "robust: (7) holds at every slot",
            "slots below C: " + means(robust_below),
        )
    )

    # 1b. robust: none of the original constraints is violated (Section III-B), every
    # constraint judged on the truth, in every run
    rows.append(_none_violated_claim(method, scenarios, _select(metrics, backend=method, constraints="robust")))

    # 2. nominal: violated several times
    nominal_below = per_scenario(SLOTS_BELOW_C, backend=method, constraints="nominal")
    rows.append(
        ClaimRow(
            f"Without bounds ({method}, nominal, same random errors) (7) is violated several times",
            count_text(nominal_below),
            _verdict(measured(nominal_below), lambda v: v.mean >= 1),
            "nominal: (7) violated several times",
            "slots below C: " + means(nominal_below),
        )
    )

    # 3. random baseline fails it
    random_below = per_scenario(SLOTS_BELOW_C, baseline)
    rows.append(
        ClaimRow(
            "The random baseline fails the surveillance requirement",
            count_text(random_below),
            _verdict(measured(random_below), lambda v: v.mean >= 1),
            "random baseline fails (7)",
            "slots below C: " + means(random_below),
        )
    )

    # 4. disguise: nominal ~ random, robust slightly below
    d_nom = per_scenario(DISGUISE, backend=method, constraints="nominal")
    d_rob = per_scenario(DISGUISE, backend=method, constraints="robust")
    d_rand = per_scenario(DISGUISE, baseline)
    for claim, label, num, den, names, lo, hi in (
        ("Disguise of the nominal method is close to the random baseline's (within 20%)", "nominal disguise close to random",
         d_nom, d_rand, ("nominal", "random"), 0.8, 1.25),
        ("Robust disguise is slightly below nominal (ratio in [0.8, 1])", "robust disguise slightly below nominal",
         d_rob, d_nom, ("robust", "nominal"), 0.8, 1.0),
    ):
        rows.append(_ratio_claim(claim, label, scenarios, num, den, names, lo, hi))

    # 5. case 3 vs case 2: about 11 (3 UAVs) vs about 9 (2 UAVs)
    c2, c3 = d_rob.get("paper-case2"), d_rob.get("paper-case3")
    label = "case 3 vs case 2 (about 11 vs 9)"
    if c2 is not None and c3 is not None and c2.n and c3.n:
        text = f"case 3: {c3.fmt()}, case 2: {c2.fmt()} (paper: about 11 and about 9)"
        if c3.mean > c2.mean:
            verdict = HELD if abs(c3.mean - 11) <= 2.2 and abs(c2.mean - 9) <= 1.8 else DIFFERS_VALUES
        else:
            verdict = NOT_HELD
        short = f"case 3 {c3.mean:.2f}, case 2 {c2.mean:.2f}"
        rows.append(ClaimRow("Mean disguise per UAV per node: case 3 (3 UAVs) above case 2 (2 UAVs), about 11 vs about 9", text, verdict, label, short))
    else:
        rows.append(ClaimRow("Mean disguise per UAV per node: case 3 about 11 vs case 2 about 9", "n/a", NOT_MEASURED, label, "n/a"))
    return rows


def _none_violated_claim(method: str, scenarios: list[str], runs: list[RunMetrics]) -> ClaimRow:
    """'None of the original constraints is violated': per scenario, the runs in which
    some constraint judged on the truth (every registered one, from the specs) is
    violated, with the constraints and their counts; held where there is none."""
    parts, short, checks = [], [], []
    for s in scenarios:
        of = [m for m in runs if m.scenario == s]
        if not of:
            continue
        broken = [m for m in of if m.truth_violations]
        totals = {spec: sum(m.violations(spec) or 0 for m in of) for spec in in_flight()}
        unjudged = {spec: sum(m.truth[spec].violations is None for m in of) for spec in in_flight()}
        detail = ", ".join(f"{count_label(spec)} {n}" for spec, n in totals.items() if n)
        missing = ", ".join(f"{spec.name} in {n}" for spec, n in unjudged.items() if n)
        parts.append(
            f"{s}: {len(broken)} of {len(of)} runs with a violation" + (f" ({detail})" if detail else "")
            + (f"; not judged: {missing} (written by an older version)" if missing else "")
        )
        short.append(f"{s} {len(broken)}/{len(of)}")
        checks.append(not broken)
    judged = ", ".join(count_label(spec) for spec in in_flight())
    return ClaimRow(
        f"With error bounds ({method}, robust) none of the original constraints is violated (Section III-B), "
        f"judged on the truth over every constraint: {judged}",
        "; ".join(parts) or "n/a",
        _bool_verdict(checks),
        "robust: no constraint violated on the truth",
        "runs with a violation: " + (", ".join(short) or "n/a"),
    )


def _ratio_claim(
    claim: str, label: str, scenarios: list[str], num: dict[str, Interval], den: dict[str, Interval],
    names: tuple[str, str], lo: float, hi: float,
) -> ClaimRow:
    """'num / den in [lo, hi]' in every scenario."""
    parts, ratios, checks = [], [], []
    for s in scenarios:
        if num[s].n and den[s].n:
            ratio = num[s].mean / den[s].mean
            parts.append(f"{s}: {names[0]} {num[s].fmt()} vs {names[1]} {den[s].fmt()} (ratio {ratio:.2f})")
            ratios.append(f"{s} {ratio:.2f}")
            checks.append(lo <= ratio <= hi)
    short = f"{names[0]} / {names[1]}: " + ", ".join(ratios) if ratios else "n/a"
    return ClaimRow(claim, "; ".join(parts) or "n/a", _bool_verdict(checks), label, short)


def _verdict(values: list[Interval], ok: Callable[[Interval], bool]) -> str:
    return _bool_verdict([ok(v) for v in values])


def _bool_verdict(checks: list[bool]) -> str:
    if not checks:
        return NOT_MEASURED
    if all(checks):
        return HELD
    if not any(checks):
        return NOT_HELD
    return DIFFERS_SOME
