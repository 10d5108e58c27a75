"""The tree-search backends through the planner protocol: honest statuses, the shared
checker, incumbents, budgets, fallback, refusal, options and the paper's rule."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covert_nmpc.errors import InputError
from covert_nmpc.model import ControlGrid, score_plan
from covert_nmpc.model.constraints import collision_margin, pair_list
from covert_nmpc.planners import PlannerContext, PlanStatus, make_planner
from tests.support.factories import paper_params, random_instance
from tests.test_tree_exact import case
from tree_search import CollisionTie, TreeBruteOptions, TreeExactOptions, TreePaperOptions, solve_brute, solve_exact, solve_paper
from tree_search.brute import TooManyCombinations, enumerate_all
from tree_search.candidates import build_problem
from tree_search.paper import paper_collision_rule


@pytest.mark.parametrize("k", range(0, 200, 7))
def test_every_plan_passes_the_shared_checker_and_paper_is_never_better(k):
    inst = case(k)
    exact = solve_exact(inst)
    paper = solve_paper(inst)
    for result in (exact, paper):
        if result.status.ok:
            assert not result.fallback
            assert score_plan(inst, result.controls).feasible
        else:
            assert result.status is PlanStatus.INFEASIBLE and result.fallback
    assert paper.status is not PlanStatus.OPTIMAL
    if exact.status is PlanStatus.INFEASIBLE:
        assert paper.status is PlanStatus.INFEASIBLE
    if paper.status.ok:
        assert exact.status is PlanStatus.OPTIMAL and paper.objective <= exact.objective


def test_paper_rule_leaves_no_colliding_vertices_and_shrinks_the_larger_tree():
    rng = np.random.default_rng(2)
    inst = random_instance(rng, 2, 2, paper_params(L=3), robust=True)
    states = inst.uav_states.copy()
    states[1, :3] = states[0, :3] + [90.0, 40.0, 0.0]  # start close: many colliding vertices
    states[0, 2] = 75.0  # near the floor: UAV 0's tree is pruned, so it is the smaller one
    inst = inst.replace(uav_states=states)
    problem = build_problem(inst, prefilter=False)
    reduced, removed = paper_collision_rule(problem, CollisionTie.LATER)
    assert problem.uavs[0].size < problem.uavs[1].size
    assert removed[1] > 0
    a, b = reduced.uavs
    for (h, g) in pair_list(2):
        margin = collision_margin(a.positions[:, None], b.positions[None, :], inst, h, g)
        assert np.all(margin >= -reduced.tol)
    # survivors are a subset, with the same data
    assert set(a.codes) <= set(problem.uavs[0].codes) and set(b.codes) <= set(problem.uavs[1].codes)


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(k=st.integers(0, 149), seed=st.integers(0, 2**32 - 1), which=st.sampled_from(["optimum", "random", "other"]))
def test_incumbent_leaves_the_result_unchanged(k, seed, which):
    inst = case(k)
    base = solve_exact(inst)
    grid = ControlGrid(inst.params)
    rng = np.random.default_rng(seed)
    if which == "optimum":
        seed_controls = base.controls
    elif which == "random":  # mostly infeasible: must be ignored
        seed_controls = grid.controls(rng.integers(0, grid.size, size=(inst.n_uavs, inst.L)))
    else:  # a feasible, usually worse plan (the paper's) or off-grid noise around the optimum
        paper = solve_paper(inst)
        seed_controls = paper.controls if paper.status.ok else base.controls + rng.normal(0, 0.05, base.controls.shape)
    seeded = solve_exact(inst, seed_controls)
    assert seeded.status == base.status
    assert seeded.objective == base.objective
    np.testing.assert_array_equal(seeded.sequences, base.sequences)
    if which == "optimum" and base.status.ok:
        assert seeded.stats["nodes"] + seeded.stats["leaves"] <= base.stats["nodes"] + base.stats["leaves"]


def test_unusable_seed_is_ignored_with_a_note():
    inst = case(1)
    result = solve_exact(inst, np.zeros((5, 2, 3)))
    assert result.status == solve_exact(inst).status
    assert "seed ignored" in result.message


def _hard_feasible_case():
    for k in range(150, 200):
        inst = case(k)
        full = solve_exact(inst)
        if full.status is PlanStatus.OPTIMAL and full.stats["nodes"] + full.stats["leaves"] > 5:
            return inst, full
    raise AssertionError("no N = 3 case needs more than 5 nodes")


def test_budget_exhaustion_returns_incumbent_or_infeasible():
    inst, full = _hard_feasible_case()
    tiny = solve_exact(inst, options=TreeExactOptions(max_nodes=1))
    assert tiny.status in (PlanStatus.FEASIBLE, PlanStatus.INFEASIBLE)
    assert tiny.stats["complete"] == 0.0
    assert "budget exhausted" in tiny.message
    if tiny.status is PlanStatus.FEASIBLE:
        assert score_plan(inst, tiny.controls).feasible and tiny.objective <= full.objective
    else:
        assert tiny.fallback
    # with a feasible incumbent the budget keeps at least that plan
    seeded = solve_exact(inst, full.controls, TreeExactOptions(max_nodes=1))
    assert seeded.status is PlanStatus.FEASIBLE and seeded.objective == full.objective
    timed = solve_exact(inst, options=TreeExactOptions(max_nodes=None, time_limit_s=1e-9))
    assert timed.status in (PlanStatus.FEASIBLE, PlanStatus.INFEASIBLE) and timed.stats["complete"] == 0.0


def test_infeasible_instance_gives_the_fallback_without_exception():
    rng = np.random.default_rng(0)
    inst = random_instance(rng, 2, 3, paper_params(L=2), robust=True, radius=(700.0, 800.0))  # out of SNR range
    for solve in (solve_exact, solve_paper, solve_brute):
        result = solve(inst)
        assert result.status is PlanStatus.INFEASIBLE
        assert result.fallback and result.total_violation > 0
        assert result.controls.shape == (2, 2, 3)
        assert "no combination" in result.message


def test_brute_refuses_large_problems_with_the_count():
    inst = random_instance(np.random.default_rng(0), 3, 2, paper_params())
    count = str((9**3) ** 3)  # 9 grid commands, L = 3: 729 sequences per UAV, N = 3 UAVs
    result = solve_brute(inst)
    assert result.status is PlanStatus.FAILED and result.fallback
    assert count == "387420489" and count in result.message
    with pytest.raises(TooManyCombinations, match=count) as err:
        enumerate_all(inst)
    assert isinstance(err.value, ValueError)
    small = solve_brute(case(3), options=TreeBruteOptions(max_combinations=100))
    assert small.status is PlanStatus.FAILED and str((9**2) ** 2) in small.message  # N = 2, L = 2


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: TreeExactOptions(max_nodes=0), "max_nodes"),
        (lambda: TreeExactOptions(max_nodes=True), "max_nodes"),
        (lambda: TreeExactOptions(time_limit_s=-1.0), "time_limit_s"),
        (lambda: TreeExactOptions(snr_prefilter="yes"), "snr_prefilter"),
        (lambda: TreePaperOptions(collision_tie="largest"), "collision_tie"),
        (lambda: TreeBruteOptions(max_combinations=0), "max_combinations"),
        (lambda: TreeBruteOptions(chunk_size=2.5), "chunk_size"),
    ],
)
def test_options_are_validated(make, field):
    with pytest.raises(InputError) as err:
        make()
    assert err.value.field == field


def test_options_accept_strings_for_enums_and_registry_builds_planners():
    assert TreePaperOptions(collision_tie="earlier").collision_tie is CollisionTie.EARLIER
    inst = case(11)
    ref = solve_exact(inst)
    for name in ("tree-exact", "tree-paper", "tree-brute"):
        planner = make_planner(name, PlannerContext(uav=0))
        assert planner.name == name
        result = planner.plan(inst)
        assert result.status.ok == ref.status.ok
    assert make_planner("tree-exact", PlannerContext()).plan(inst).objective == ref.objective


@pytest.mark.parametrize("flag, value", [("snr_prefilter", False), ("aggregate_bounds", True), ("share_bounds", False)])
def test_bound_switches_do_not_change_the_answer(flag, value):
    off = TreeExactOptions(**{flag: value})
    for k in (2, 12, 22, 152, 165, 172):
        inst = case(k)
        a = solve_exact(inst)
        b = solve_exact(inst, options=off)
        assert a.status == b.status and a.objective == b.objective
        np.testing.assert_array_equal(a.sequences, b.sequences)


def test_brute_reports_its_two_phases():
    """tree-brute's stats split its time into the per-UAV tables and the enumeration."""
    inst = random_instance(np.random.default_rng(5), 2, 2, paper_params(L=2))
    result = solve_brute(inst)
    assert result.stats["tables_s"] > 0 and result.stats["enumeration_s"] > 0
    assert result.stats["tables_s"] + result.stats["enumeration_s"] <= result.solve_time_s
