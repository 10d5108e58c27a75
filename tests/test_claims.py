"""The claims' verdicts (one test per rule, on hand-built metrics) and the intervals
of the report tables (none below 3 seeds, clipped to the physical range)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comparisons.reporting.claims import DIFFERS_SOME, DIFFERS_VALUES, HELD, NOT_HELD, NOT_MEASURED, evaluate_claims
from comparisons.reporting.report import SUMMARY_HEADER, summary_rows, truth_header, truth_rows
from comparisons.reporting.stats import (
    INFEASIBLE_PERCENT,
    NONNEGATIVE,
    PERCENT,
    SLOTS_BELOW_C,
    SUMMARY_METRICS,
    Bounds,
    mean_ci,
)
from covert_nmpc.model.specs import ALTITUDE, FLIGHT_PATH, NO_FLY
from covert_nmpc.sim.metrics_record import RunMetrics, count_label, in_flight
from tests.support.metrics import run_metrics

T_975 = {2: 4.302652729911275, 3: 3.182446305284263}  # Student-t quantiles by degrees of freedom


def _run(scenario: str, backend: str, constraints: str, below: int = 0, disguise: float = 1.0, seed: int = 0) -> RunMetrics:
    return run_metrics(scenario, backend, constraints, seed=seed, below=below, disguise=disguise)


def _verdicts(metrics: list[RunMetrics]) -> dict[str, str]:
    return {row.label: row.verdict for row in evaluate_claims(metrics)}


ROBUST = "robust: (7) holds at every slot"
NOMINAL = "nominal: (7) violated several times"
RANDOM = "random baseline fails (7)"
NOM_VS_RANDOM = "nominal disguise close to random"
ROB_VS_NOM = "robust disguise slightly below nominal"
CASES = "case 3 vs case 2 (about 11 vs 9)"
NONE_VIOLATED = "robust: no constraint violated on the truth"


def test_robust_claim_needs_zero_slots_below_c_in_every_scenario():
    zero = [_run(s, "tree-paper", "robust", 0, seed=k) for s in ("a", "b") for k in range(3)]
    assert _verdicts(zero)[ROBUST] == HELD
    one_miss = zero[:-1] + [_run("b", "tree-paper", "robust", 1, seed=2)]  # b: mean 1/3
    assert _verdicts(one_miss)[ROBUST] == DIFFERS_SOME
    assert _verdicts([_run(s, "tree-paper", "robust", 2) for s in ("a", "b")])[ROBUST] == NOT_HELD
    assert _verdicts([_run("a", "tree-exact", "robust", 0)])[ROBUST] == NOT_MEASURED  # not the paper's method
    assert _verdicts([_run("a", "tree-paper", "robust", 0)])[ROBUST] == HELD  # one seed: no interval, the mean decides


def test_nominal_claim_needs_a_mean_of_at_least_one_slot_below_c():
    assert _verdicts([_run("a", "tree-paper", "nominal", b, seed=k) for k, b in enumerate((1, 1))])[NOMINAL] == HELD
    assert _verdicts([_run("a", "tree-paper", "nominal", b, seed=k) for k, b in enumerate((0, 1))])[NOMINAL] == NOT_HELD
    mixed = [_run("a", "tree-paper", "nominal", 3), _run("b", "tree-paper", "nominal", 0)]
    assert _verdicts(mixed)[NOMINAL] == DIFFERS_SOME
    assert _verdicts([_run("a", "tree-paper", "robust", 3)])[NOMINAL] == NOT_MEASURED


def test_no_constraint_violated_claim_judges_every_constraint_on_the_truth():
    """Section III-B: with error bounds none of the original constraints is violated. Held
    where no run of the method (robust) breaks any constraint judged in flight."""
    clean = [run_metrics(s, "tree-paper", "robust", seed=k) for s in ("a", "b") for k in range(2)]
    assert _verdicts(clean)[NONE_VIOLATED] == HELD
    theta = clean[:-1] + [run_metrics("b", "tree-paper", "robust", seed=1, violations={FLIGHT_PATH: 2})]
    row = next(r for r in evaluate_claims(theta) if r.label == NONE_VIOLATED)
    assert row.verdict == DIFFERS_SOME
    assert row.measured == "a: 0 of 2 runs with a violation; b: 1 of 2 runs with a violation (theta-envelope violations 2)"
    assert row.line() == f"{NONE_VIOLATED}: {DIFFERS_SOME} (runs with a violation: a 0/2, b 1/2)"
    for spec in in_flight():  # each constraint alone breaks the claim
        assert _verdicts([run_metrics("a", "tree-paper", "robust", violations={spec: 1})])[NONE_VIOLATED] == NOT_HELD, spec
    others = [run_metrics("a", "tree-paper", "nominal", below=3), run_metrics("a", "nmpc", "robust", violations={ALTITUDE: 1})]
    assert _verdicts(others + clean[:2])[NONE_VIOLATED] == HELD  # other modes and backends are other claims
    assert _verdicts(others)[NONE_VIOLATED] == NOT_MEASURED
    old = run_metrics("a", "tree-paper", "robust", violations={FLIGHT_PATH: None, NO_FLY: None})  # a file of an older version
    row = next(r for r in evaluate_claims([old]) if r.label == NONE_VIOLATED)
    assert row.verdict == HELD and "not judged: flight_path in 1, no_fly in 1 (written by an older version)" in row.measured


def test_random_claim_counts_the_baseline_in_either_mode():
    assert _verdicts([_run("a", "random", "robust", 2), _run("b", "random", "nominal", 1)])[RANDOM] == HELD
    assert _verdicts([_run("a", "random", "robust", 0), _run("b", "random", "robust", 0)])[RANDOM] == NOT_HELD
    assert _verdicts([_run("a", "random", "robust", 0), _run("b", "random", "robust", 5)])[RANDOM] == DIFFERS_SOME
    assert _verdicts([_run("a", "tree-paper", "nominal", 5)])[RANDOM] == NOT_MEASURED


def _disguise(scenario: str, nominal: float, random: float, robust: float) -> list[RunMetrics]:
    return [
        _run(scenario, "tree-paper", "nominal", disguise=nominal),
        _run(scenario, "random", "robust", disguise=random),
        _run(scenario, "tree-paper", "robust", disguise=robust),
    ]


def test_nominal_disguise_within_20_percent_of_random():
    assert _verdicts(_disguise("a", 10.0, 8.0, 9.0))[NOM_VS_RANDOM] == HELD  # ratio 1.25: the bound is inside
    assert _verdicts(_disguise("a", 10.0, 12.5, 9.0))[NOM_VS_RANDOM] == HELD  # ratio 0.8
    assert _verdicts(_disguise("a", 10.0, 5.0, 9.0))[NOM_VS_RANDOM] == NOT_HELD  # ratio 2
    assert _verdicts(_disguise("a", 10.0, 10.0, 9.0) + _disguise("b", 10.0, 20.0, 9.0))[NOM_VS_RANDOM] == DIFFERS_SOME
    assert _verdicts([_run("a", "tree-paper", "nominal")])[NOM_VS_RANDOM] == NOT_MEASURED  # no random run


def test_robust_disguise_slightly_below_nominal():
    assert _verdicts(_disguise("a", 10.0, 10.0, 9.0))[ROB_VS_NOM] == HELD  # ratio 0.9
    assert _verdicts(_disguise("a", 10.0, 10.0, 10.0))[ROB_VS_NOM] == HELD  # ratio 1: the bound is inside
    assert _verdicts(_disguise("a", 10.0, 10.0, 11.0))[ROB_VS_NOM] == NOT_HELD  # above nominal
    assert _verdicts(_disguise("a", 10.0, 10.0, 7.0))[ROB_VS_NOM] == NOT_HELD  # ratio 0.7: far below
    assert _verdicts(_disguise("a", 10.0, 10.0, 9.0) + _disguise("b", 10.0, 10.0, 12.0))[ROB_VS_NOM] == DIFFERS_SOME


def test_case_3_above_case_2_near_11_and_9():
    def cases(c3: float, c2: float) -> list[RunMetrics]:
        return [_run("paper-case3", "tree-paper", "robust", disguise=c3), _run("paper-case2", "tree-paper", "robust", disguise=c2)]

    assert _verdicts(cases(11.0, 9.0))[CASES] == HELD
    assert _verdicts(cases(13.2, 7.2))[CASES] == HELD  # at the 20% edges
    assert _verdicts(cases(20.0, 10.0))[CASES] == DIFFERS_VALUES  # same order, other values
    assert _verdicts(cases(8.0, 9.0))[CASES] == NOT_HELD
    assert _verdicts(cases(11.0, 9.0)[:1])[CASES] == NOT_MEASURED


def test_a_claim_line_gives_the_claim_the_verdict_and_the_means():
    rows = evaluate_claims([_run("a", "random", "robust", 2, seed=0), _run("a", "random", "robust", 3, seed=1)])
    line = next(r for r in rows if r.label == RANDOM).line()
    assert line == "random baseline fails (7): held (slots below C: a 2.5)"
    assert next(r for r in rows if r.label == RANDOM).measured == "slots below C per run, a: 2.5 (n = 2)"


def test_no_interval_below_three_seeds():
    """Issue 13 (11): two seeds gave '74.2 % [21.2, 127.1]' (a t factor of 12.7)."""
    two = [70.04, 78.36]
    ci = mean_ci(two, PERCENT)
    assert ci.n == 2 and ci.low is None and ci.high is None
    assert ci.fmt(1) == "74.2 (n = 2)"
    assert mean_ci([3.0]).fmt(1) == "3.0 (n = 1)"
    three = mean_ci([1.0, 2.0, 3.0])
    assert three.high - three.mean == pytest.approx(T_975[2] / np.sqrt(3))  # s = 1
    assert three.fmt(1) == f"2.0 [{2 - T_975[2] / np.sqrt(3):.1f}, {2 + T_975[2] / np.sqrt(3):.1f}]"


def test_intervals_are_clipped_to_the_physical_range():
    pct = mean_ci([90.0, 99.0, 100.0, 100.0], PERCENT)  # unclipped high: 104.8
    s = np.std([90.0, 99.0, 100.0, 100.0], ddof=1)
    assert 97.25 + T_975[3] * s / 2 > 100
    assert pct.high == 100.0 and pct.low == pytest.approx(97.25 - T_975[3] * s / 2)
    counts = mean_ci([0, 0, 3], NONNEGATIVE)  # unclipped low: -2.48
    assert counts.low == 0.0 and counts.high == pytest.approx(1 + T_975[2] * math.sqrt(3) / math.sqrt(3))
    free = mean_ci([0, 0, 3])
    assert free.low < 0
    assert Bounds(-1.0, 1.0).clip(5.0) == 1.0 and Bounds(-1.0, 1.0).clip(-5.0) == -1.0
    # the ranges of the report's metrics, given once with the metric
    assert INFEASIBLE_PERCENT.bounds == PERCENT and SLOTS_BELOW_C.bounds == NONNEGATIVE
    assert SUMMARY_HEADER[5:-1] == [m.label for m in SUMMARY_METRICS]


def _cell(infeasible: int, below: int, seed: int) -> RunMetrics:
    return run_metrics("a", "nmpc", "robust", seed=seed, below=below, min_snr_db=6.0 + seed, infeasible=infeasible, slots=100)


def test_summary_table_with_two_and_three_seeds():
    two = summary_rows([_cell(70, 0, 0), _cell(78, 1, 1)])[0]
    assert two[5] == "0.5 (n = 2)" and two[9] == "74.0 (n = 2)"
    three = summary_rows([_cell(98, 0, 0), _cell(100, 0, 1), _cell(100, 3, 2)])[0]
    col = dict(zip(SUMMARY_HEADER, three))
    low, high = col["infeasible UAV-slots (%)"].split("[")[1].rstrip("]").split(", ")
    assert float(high) == 100.0 and float(low) > 90
    assert col["slots below C"].startswith("1.0 [0.0, ")


def test_truth_table_has_every_constraint_and_the_inverted_flight():
    runs = [
        run_metrics("a", "nmpc", "robust", seed=k, violations={NO_FLY: k}, infeasible=10 * k, fallback=5 * k, inverted_s=20.0 * k)
        for k in range(3)
    ]
    header, row = truth_header(), truth_rows(runs)[0]
    extra = ["infeasible UAV-slots (%)", "fallback UAV-slots (%)", "abs(theta) > pi/2 (% of flight time)"]
    assert header[5:] == [count_label(spec) for spec in in_flight()] + extra
    col = dict(zip(header, row))
    assert row[:5] == ["a", "nmpc", "", "robust", "3"] and col["slots below C"] == "0.0"
    assert col["no-fly entries"].startswith("1.0 [0.0, ")  # 0, 1, 2 entries
    assert col["infeasible UAV-slots (%)"].startswith("10.0 [0.0, ")  # 0, 10, 20 of 100
    assert col["fallback UAV-slots (%)"].startswith("5.0 [0.0, ")
    assert col["abs(theta) > pi/2 (% of flight time)"].startswith("20.0 [0.0, ")  # 0, 20, 40 s of 100 s


def test_cause_table_shows_the_causes_and_the_violations_between_instants():
    from dataclasses import replace as with_fields

    from comparisons.reporting.report import cause_header, cause_rows
    from covert_nmpc.sim.metrics_record import CauseCounts, FrozenMap, TruthCauses

    def causes(k: int) -> TruthCauses:
        at = CauseCounts(0, FrozenMap.of({"average_distance": k}), 2 * k, 1)
        return TruthCauses(at, CauseCounts(0, FrozenMap(), 0, 0, k), FrozenMap(), 10)

    runs = [with_fields(run_metrics("a", "nmpc", "robust", seed=k), causes=causes(k)) for k in range(3)]
    col = dict(zip(cause_header(), cause_rows(runs)[0]))
    assert col["by a teammate's fault"] == "0.0" and col["by estimation"] == "1.0"
    assert col["by the fallback"].startswith("1.0 [") and col["by disagreement"].startswith("2.0 [") and col["between instants"].startswith("1.0 [")
    old = [run_metrics("a", "nmpc", "robust", seed=k) for k in range(3)]  # files written before the causes
    assert cause_rows(old)[0][5:] == ["n/a"] * 7
    assert col["rogue: UAV-slots without a safe command"] == "n/a"  # no rogue flew


def test_verdicts_from_few_seeds_or_short_missions_are_marked_tentative():
    from comparisons.reporting.own_claims import all_claims, claims_sample
    from covert_nmpc.config.scenario import load_scenario

    mission = load_scenario("paper-case2").run.slots

    def runs(seeds: int, slots: int) -> list[RunMetrics]:
        return [
            run_metrics("paper-case2", backend, mode, seed=s, below=below, slots=slots)
            for s in range(seeds) for backend, mode, below in (("tree-paper", "robust", 0), ("tree-paper", "nominal", 2), ("random", "robust", 3))
        ]

    short = claims_sample(runs(2, 30))
    assert (short.seeds, short.slots, short.shortened) == (2, 30, True) and short.mark() == "tentative (2 seeds, 30 slots)"
    rows = {r.label: r for r in all_claims(runs(2, 30))}
    assert rows[NOMINAL].verdict == HELD and rows[NOMINAL].shown_verdict == "held, tentative (2 seeds, 30 slots)"
    assert rows[NOMINAL].line().startswith("nominal: (7) violated several times: held, tentative (2 seeds, 30 slots) (")
    assert rows[CASES].tentative == ""  # not measured: nothing to mark
    assert rows["ours vs do-mpc and rockit"].tentative == ""  # the peers' benchmark is not drawn from the runs
    # 3 seeds of a shortened mission, 2 seeds of the whole one: still tentative; 3 seeds of the whole: not
    assert claims_sample(runs(3, 30)).mark() == "tentative (3 seeds, 30 slots)"
    assert claims_sample(runs(2, mission)).mark() == f"tentative (2 seeds, {mission} slots)"
    whole = claims_sample(runs(3, mission))
    assert not whole.tentative and whole.mark() == ""
    assert all(r.tentative == "" for r in all_claims(runs(3, mission)))
    # one cell with fewer seeds than the others marks the verdicts too
    assert claims_sample(runs(3, mission) + [run_metrics("paper-case2", "hybrid", "robust", seed=0, slots=mission)]).seeds == 1


def test_the_disguise_column_has_its_unit():
    # g (10) = kappa |d gamma| + |d d|: kappa in m/rad, so the disguise is in metres
    assert "disguise / UAV / node / slot (m)" in SUMMARY_HEADER
