"""The horizon study, the references beside the runs and our claims: the recommendation
rule, the ceiling and peers files, and the verdicts of our claims, on hand-built records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from comparisons.experiments.peers.record import PEERS_FORMAT
from comparisons.reporting.claims import DIFFERS_SOME, HELD, NOT_HELD, NOT_MEASURED
from comparisons.reporting.horizon_report import REAL_TIME_P95_S, HorizonCell, recommend
from comparisons.reporting.own_claims import ceiling_claim, peers_claim, recommended_claim
from comparisons.reporting.references_report import Ceiling, load_ceilings, load_peers, peer_ratios
from covert_nmpc.errors import InputError
from covert_nmpc.model.specs import COLLISION
from tests.support.metrics import run_metrics


def _cell(scen: str, backend: str, horizon: int, disguise: float, broken: int = 0, p95: float = 0.1, seeds: int = 3) -> HorizonCell:
    runs = tuple(
        run_metrics(scen, backend, "robust", seed=k, disguise=disguise, horizon=horizon, violations={COLLISION: 1} if k < broken else None)
        for k in range(seeds)
    )
    return HorizonCell(scen, backend, horizon, runs, np.array([p95 / 2] * 94 + [p95] * 6))


def test_the_rule_takes_the_shortest_safe_real_time_horizon_within_two_points_of_the_best():
    study = [
        _cell("a", "nmpc", 3, 20.0), _cell("a", "nmpc", 10, 30.0), _cell("a", "nmpc", 15, 30.3), _cell("a", "nmpc", 20, 40.0, broken=1),
        _cell("b", "nmpc", 3, 10.0), _cell("b", "nmpc", 10, 15.0), _cell("b", "nmpc", 15, 15.1), _cell("b", "nmpc", 20, 16.0),
    ]
    (rec,) = recommend(study)
    assert rec.qualified == (3, 10, 15)  # L = 20 breaks a constraint on the truth in a
    assert rec.horizon == 10  # 15 is better by less than two points: the shorter one
    assert rec.scores[20] == 1.0 and "L = 20: truth violations in a" in rec.why
    slow = [c if c.horizon != 10 else _cell(c.scenario, "nmpc", 10, c.disguise.mean, p95=2 * REAL_TIME_P95_S) for c in study]
    (rec,) = recommend(slow)
    assert rec.horizon == 15 and "p95 over 1 s in a, b" in rec.why


def test_no_recommendation_without_a_qualified_horizon_and_none_for_one_horizon():
    study = [_cell("a", "nmpc", 3, 20.0, broken=1), _cell("a", "nmpc", 10, 30.0, broken=2), _cell("a", "tree-paper", 3, 20.0)]
    (rec,) = recommend(study)  # tree-paper flew one horizon: nothing to choose
    assert rec.backend == "nmpc" and rec.horizon is None and rec.qualified == ()


def _paper_and_ours(ratio: float, ours_infeasible: int, broken: int = 0) -> list:
    runs = []
    for scen in ("a", "b"):
        for k in range(3):
            runs.append(run_metrics(scen, "tree-paper", "robust", seed=k, disguise=10.0, infeasible=40, horizon=3))
            runs.append(run_metrics(scen, "nmpc", "robust", seed=k, disguise=10.0 * ratio, infeasible=ours_infeasible, horizon=10,
                                    violations={COLLISION: 1} if (scen == "b" and k < broken) else None))
            runs.append(run_metrics(scen, "nmpc", "robust", seed=k, disguise=99.0, horizon=3))  # not the scenario's own horizon
    return runs


OWN = {("a", "nmpc"): 10, ("b", "nmpc"): 10}


def test_recommended_nmpc_claim_needs_the_ratio_the_safety_and_a_quarter_of_the_infeasible_steps():
    assert recommended_claim(_paper_and_ours(1.3, 10), "tree-paper", OWN).verdict == HELD
    assert recommended_claim(_paper_and_ours(1.29, 10), "tree-paper", OWN).verdict == NOT_HELD
    assert recommended_claim(_paper_and_ours(1.5, 11), "tree-paper", OWN).verdict == NOT_HELD  # 11/40 > 1/4
    row = recommended_claim(_paper_and_ours(1.5, 0, broken=1), "tree-paper", OWN)
    assert row.verdict == DIFFERS_SOME and "runs with a truth violation 1 of 3" in row.measured
    assert recommended_claim(_paper_and_ours(1.5, 0), "tree-paper", {}).verdict == NOT_MEASURED  # nmpc flew two horizons, none is the scenario's


def _ceiling(scen: str, disguise: float, slots: int = 100) -> Ceiling:
    return Ceiling(scen, disguise, 1.0, slots, 3, "constant", 5, 1.0, True)


def test_ceiling_claim_judges_the_recommended_lane_and_lists_every_lane():
    runs = _paper_and_ours(1.5, 0)
    row = ceiling_claim(runs, OWN, {"a": _ceiling("a", 18.0), "b": _ceiling("b", 20.0)})
    assert row.verdict == DIFFERS_SOME  # a: 15 of 18 = 83 %, b: 75 %
    assert "a (ceiling 18.00): tree-paper@L=3 55.6 %, nmpc@L=3 550.0 %, nmpc@L=10 83.3 %" in row.measured
    assert ceiling_claim(runs, OWN, {}).verdict == NOT_MEASURED
    assert ceiling_claim(runs, OWN, {"a": _ceiling("a", 18.0, slots=90)}).verdict == NOT_MEASURED  # other mission length


def _peers(ours_ms: float, do_mpc_ms: float, their_j: float) -> dict:
    def row(ms, j):
        return {"median_ms": ms, "time_vs_ours": ms / ours_ms, "iterations": 20, "j_same": 1, "j_better": 0, "j_worse": 0,
                "feasible": 2, "instances": 2, "converged": 2, "times_ms": {"0": ms, "1": ms}, "objective": {"0": 1.0, "1": j}}
    return {"format": PEERS_FORMAT, "families": {"3x2 L=3": {
        "ours": row(2 * ours_ms, 1.0), "ours + jit": row(ours_ms, 1.0), "do-mpc": row(do_mpc_ms, their_j),
        "rockit": row(9 * ours_ms, 1.0), "rockit + expand + simple bounds, to_function": row(3 * ours_ms, 1.0),
    }}}


def test_peer_ratios_take_each_sides_fastest_way_and_the_claim_wants_two_x_at_no_better_j():
    ratios = {r.peer: r for r in peer_ratios(_peers(10.0, 25.0, 1.0))}
    assert ratios["do-mpc"].ours == "ours + jit" and ratios["do-mpc"].speedup == pytest.approx(2.5)
    assert ratios["rockit"].theirs == "rockit + expand + simple bounds, to_function" and ratios["rockit"].speedup == pytest.approx(3.0)
    assert peers_claim(_peers(10.0, 25.0, 1.0)).verdict == HELD
    assert peers_claim(_peers(10.0, 15.0, 1.0)).verdict == DIFFERS_SOME  # do-mpc only 1.5x slower
    assert peers_claim(_peers(10.0, 25.0, 1.1)).verdict == DIFFERS_SOME  # do-mpc's J above ours on an instance
    assert peers_claim(None).verdict == NOT_MEASURED


def test_reference_files_that_are_not_results_are_refused_naming_them(tmp_path):
    (tmp_path / "ceiling").mkdir()
    bad = tmp_path / "ceiling" / "paper-case1.json"
    bad.write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(InputError) as err:
        load_ceilings(tmp_path)
    assert err.value.field == str(bad) and "covert-ceiling/1" in err.value.message
    assert load_peers(tmp_path) is None
    (tmp_path / "peers").mkdir()
    (tmp_path / "peers" / "peers.json").write_text("{not json")
    with pytest.raises(InputError) as err:
        load_peers(tmp_path)
    assert err.value.field.endswith("peers.json")


@pytest.mark.slow
def test_a_stored_ceiling_is_rechecked_by_the_shared_model(tmp_path):
    from comparisons.experiments.ceiling import CeilingOptions, solve_ceiling, write_result
    from covert_nmpc.config.scenario import load_scenario

    result = solve_ceiling(load_scenario("paper-case2").with_run(slots=6), CeilingOptions(flights=(), constant_starts=2, random_starts=0, max_iter=200))
    assert result.disguise is not None
    path = tmp_path / "ceiling" / "paper-case2.json"
    write_result(result, path)
    (stored,) = load_ceilings(tmp_path).values()
    assert stored.verified is True and stored.disguise == pytest.approx(result.disguise) and stored.slots == 6
    data = json.loads(path.read_text())
    data["ceiling_disguise_per_uav_per_node_per_slot"] *= 1.1  # a ceiling the plan does not fly
    path.write_text(json.dumps(data))
    assert load_ceilings(tmp_path)["paper-case2"].verified is False


def test_a_horizon_study_beside_the_runs_is_a_section_of_the_report(tmp_path):
    from covert_nmpc.cli import main

    out = tmp_path / "cmp"
    common = ["--scenarios", "paper-case2", "--backends", "random", "--constraints", "robust", "--seeds", "1", "--slots", "3",
              "--no-scaling", "--workers", "1", "--quiet"]
    assert main(["compare", *common, "--horizon", "2,3", "--out", str(out / "horizons-x")]) == 0
    assert main(["compare", *common, "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert "## Horizon study: horizons-x/" in report and "--horizon 2,3" in report
    assert "| paper-case2 | random@L=2 | 1 |" in report and "| paper-case2 | random@L=3 | 1 |" in report
    assert (out / "figures" / "horizon_study_horizons-x.png").exists() and (out / "tables" / "horizon_study_horizons-x.csv").exists()
    assert "## Horizon study\n" not in report  # the report's own runs fly one horizon each
