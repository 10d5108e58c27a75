"""The paper's claims (docs/model.md section 8) beside our measurements.

Each claim is a rule evaluated on the sweep's metrics; the verdict (held / not held /
differs / not measured) is computed from the numbers, never written in advance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from comparisons.stats import Interval, mean_ci

PAPER_METHOD = "tree-paper"  #: the paper's planner


@dataclass(frozen=True)
class ClaimRow:
    claim: str
    measured: str
    verdict: str


def _select(metrics: list[dict], **where) -> list[dict]:
    return [m for m in metrics if all(m.get(k) == v for k, v in where.items())]


def _values(rows: list[dict], key: str) -> list[float]:
    return [r[key] for r in rows if r.get(key) is not None]


def evaluate_claims(metrics: list[dict], method: str = PAPER_METHOD) -> list[ClaimRow]:
    """The claims table from the metrics of all cells of a sweep."""
    rows: list[ClaimRow] = []
    scenarios = sorted({m["scenario"] for m in metrics})

    def add(claim: str, measured: str, verdict: str) -> None:
        rows.append(ClaimRow(claim, measured, verdict))

    def per_scenario(backend: str, constraints: str, key: str) -> dict[str, Interval]:
        return {s: mean_ci(_values(_select(metrics, scenario=s, backend=backend, constraints=constraints), key)) for s in scenarios}

    def count_text(ci: dict[str, Interval]) -> str:
        return "; ".join(f"{s}: {v.fmt(1)}" for s, v in ci.items() if v.n)

    # 1. robust: (7) holds at every slot
    robust_below = per_scenario(method, "robust", "slots_below_C")
    measured = [v for v in robust_below.values() if v.n]
    verdict = _verdict(measured, lambda v: v.high == 0 and v.mean == 0)
    add(f"With error bounds ({method}, robust) the surveillance requirement (7) holds at every slot", "slots below C per run, " + count_text(robust_below), verdict)

    # 2. nominal: violated several times
    nominal_below = per_scenario(method, "nominal", "slots_below_C")
    measured = [v for v in nominal_below.values() if v.n]
    verdict = _verdict(measured, lambda v: v.mean >= 1)
    add(f"Without bounds ({method}, nominal, same random errors) (7) is violated several times", "slots below C per run, " + count_text(nominal_below), verdict)

    # 3. random baseline fails it
    random_below = {s: mean_ci(_values(_select(metrics, scenario=s, backend="random"), "slots_below_C")) for s in scenarios}
    measured = [v for v in random_below.values() if v.n]
    add("The random baseline fails the surveillance requirement", "slots below C per run, " + count_text(random_below), _verdict(measured, lambda v: v.mean >= 1))

    # 4. disguise: nominal ~ random, robust slightly below
    key = "disguise_mean_per_uav_per_node_per_slot"
    d_nom = per_scenario(method, "nominal", key)
    d_rob = per_scenario(method, "robust", key)
    d_rand = {s: mean_ci(_values(_select(metrics, scenario=s, backend="random"), key)) for s in scenarios}
    for claim, num, den, names, lo, hi in (
        ("Disguise of the nominal method is close to the random baseline's (within 20%)", d_nom, d_rand, ("nominal", "random"), 0.8, 1.25),
        ("Robust disguise is slightly below nominal (ratio in [0.8, 1])", d_rob, d_nom, ("robust", "nominal"), 0.8, 1.0),
    ):
        measured_text, verdict = _ratio_claim(scenarios, num, den, names, lo, hi)
        add(claim, measured_text, verdict)

    # 5. case 3 vs case 2: about 11 (3 UAVs) vs about 9 (2 UAVs)
    c2, c3 = d_rob.get("paper-case2"), d_rob.get("paper-case3")
    if c2 is not None and c3 is not None and c2.n and c3.n:
        measured = f"case 3: {c3.fmt()}, case 2: {c2.fmt()} (paper: about 11 and about 9)"
        if c3.mean > c2.mean:
            verdict = "held" if abs(c3.mean - 11) <= 2.2 and abs(c2.mean - 9) <= 1.8 else "differs (same order, other values)"
        else:
            verdict = "not held"
        add("Mean disguise per UAV per node: case 3 (3 UAVs) above case 2 (2 UAVs), about 11 vs about 9", measured, verdict)
    else:
        add("Mean disguise per UAV per node: case 3 about 11 vs case 2 about 9", "n/a", "not measured")
    return rows


def _ratio_claim(
    scenarios: list[str], num: dict[str, Interval], den: dict[str, Interval], names: tuple[str, str], lo: float, hi: float
) -> tuple[str, str]:
    """'num / den in [lo, hi]' per scenario: the measured text and the verdict."""
    parts, checks = [], []
    for s in scenarios:
        if num[s].n and den[s].n:
            ratio = num[s].mean / den[s].mean
            parts.append(f"{s}: {names[0]} {num[s].fmt()} vs {names[1]} {den[s].fmt()} (ratio {ratio:.2f})")
            checks.append(lo <= ratio <= hi)
    return "; ".join(parts) or "n/a", _bool_verdict(checks)


def _verdict(values: list[Interval], ok: Callable[[Interval], bool]) -> str:
    if not values:
        return "not measured"
    hits = [ok(v) for v in values]
    if all(hits):
        return "held"
    if not any(hits):
        return "not held"
    return "differs (held in some scenarios only)"


def _bool_verdict(checks: list[bool]) -> str:
    if not checks:
        return "not measured"
    if all(checks):
        return "held"
    if not any(checks):
        return "not held"
    return "differs (held in some scenarios only)"
