"""The global search (issue 19): the cross-entropy search, the ``sampling`` backend and
the NMPC's starts from its candidates."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from covert_nmpc.config.scenario import parse_scenario, preset_text, scenario_to_dict
from covert_nmpc.errors import InputError
from covert_nmpc.model import PlanningInstance, score_plan
from covert_nmpc.model.constraints import lexicographic_best
from covert_nmpc.model.plan import score_batch
from covert_nmpc.nmpc import NmpcOptions, NmpcPlanner
from covert_nmpc.nmpc.hybrid import HybridOptions, HybridPlanner
from covert_nmpc.nmpc.options import AbsMode, GlobalStarts
from covert_nmpc.planners.base import PlannerContext
from covert_nmpc.planners.budget import ProblemSize
from covert_nmpc.planners.cem import CemCentre, CemOptions, colour_filter, coloured_normals, cem_search, distinct_plans, lexicographic_ranking, search_rng
from covert_nmpc.planners.registry import get_backend, make_planner
from covert_nmpc.planners.sampling import SamplingOptions

TIGHT = Path(__file__).parent.parent / "comparisons" / "data" / "tight"
SMALL = CemOptions(samples=64, iterations=3, elites=8)


def tight(name: str) -> PlanningInstance:
    return PlanningInstance.load(TIGHT / f"{name}.json")


# -- ranking ------------------------------------------------------------------------------
def test_ranking_is_lexicographic_over_the_layers_then_J():
    layers = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 5.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    J = np.array([9.0, 8.0, 1.0, 2.0, 50.0])
    # feasible ones by J (3 then 2), then the average-distance violation, then surveillance, then safety
    assert lexicographic_ranking(layers, J, 5).tolist() == [3, 2, 1, 0, 4]
    assert lexicographic_ranking(layers, J, 2).tolist() == [3, 2]


def test_a_feasible_plan_always_beats_an_infeasible_one_with_higher_J():
    inst = tight("tight_00_N2_M2")
    found = cem_search(inst, CemOptions(samples=64, iterations=1, elites=32), np.random.default_rng(3))
    feasible = found.feasible
    assert 0 < feasible.sum() < feasible.size  # both kinds among the elites of this draw
    assert np.max(found.objective[~feasible]) > np.min(found.objective[feasible])  # some infeasible plan has the higher J
    first_bad = int(np.argmin(feasible))
    assert feasible[:first_bad].all() and not feasible[first_bad:].any()  # yet every feasible elite comes first


def test_near_equal_maxima_go_to_the_first_in_order():
    layers = np.zeros((3, 3))
    J = np.array([1.0, 1.0005, 0.5])
    assert lexicographic_best(layers, J) == 1  # the default tolerance tells them apart
    assert lexicographic_best(layers, J, j_tol=1e-3) == 0  # near-equal: the first


def test_distinct_plans_skip_near_copies():
    inst = tight("tight_00_N2_M2")
    base = np.broadcast_to(np.array([20.0, 0.0, 0.0]), (inst.n_uavs, inst.L, 3)).copy()
    near = base.copy()
    near[0, 0, 0] += 1e-3
    far = base.copy()
    far[1, 2, 2] = inst.params.Phi_max
    plans = np.stack([base, near, far])
    assert distinct_plans(plans, 3, 0.05, inst) == [0, 2]
    assert distinct_plans(plans, 3, 0.05, inst, taken=[base]) == [2]
    assert distinct_plans(plans, 1, 0.05, inst) == [0]


# -- the cross-entropy search -------------------------------------------------------------
def test_coloured_draws_have_unit_variance_and_correlated_neighbours():
    assert np.array_equal(coloured_normals(np.random.default_rng(4), (5, 2, 6, 3), 0.0), np.random.default_rng(4).standard_normal((5, 2, 6, 3)))
    for beta in (1.0, 2.0):
        F = colour_filter(10, beta)
        cov = F @ F.T  # the covariance of the coloured slots
        assert np.allclose(np.diag(cov), 1.0)
        assert np.all(np.diag(cov, 1) > 0.3)  # neighbouring slots move together
    assert np.diag(colour_filter(10, 2.0) @ colour_filter(10, 2.0).T, 1).min() > np.diag(colour_filter(10, 1.0) @ colour_filter(10, 1.0).T, 1).max()
    draws = coloured_normals(np.random.default_rng(4), (3, 2, 10, 3), 1.0)
    assert draws.shape == (3, 2, 10, 3) and np.all(np.isfinite(draws))


def test_cem_is_reproducible_for_a_seed_and_changes_with_it():
    inst = tight("tight_12_N3_M2")
    a = cem_search(inst, SMALL, np.random.default_rng(7))
    b = cem_search(inst, SMALL, np.random.default_rng(7))
    c = cem_search(inst, SMALL, np.random.default_rng(8))
    assert np.array_equal(a.controls, b.controls) and np.array_equal(a.objective, b.objective)
    assert not np.array_equal(a.controls, c.controls)
    assert a.scored == SMALL.samples * SMALL.iterations  # the fixed work, no starts given


def test_cem_scores_are_the_shared_models():
    inst = tight("tight_12_N3_M2")
    found = cem_search(inst, SMALL, np.random.default_rng(1))
    for k in (0, 3):
        s = score_plan(inst, found.controls[k])
        assert found.objective[k] == s.objective and bool(found.feasible[k]) == s.feasible
    p = inst.params
    lo, hi = np.array([p.V_max / p.n_v, -p.U_max, -p.Phi_max]), np.array([p.V_max, p.U_max, p.Phi_max])
    assert np.all(found.controls >= lo) and np.all(found.controls <= hi)


def test_a_given_start_is_never_lost():
    inst = tight("tight_12_N3_M2")
    exact = make_planner("tree-exact", PlannerContext()).plan(inst)
    found = cem_search(inst, SMALL, np.random.default_rng(2), [exact.controls])
    assert found.feasible[0] and found.objective[0] >= exact.objective - 1e-3 * max(1.0, exact.objective)
    ignored = cem_search(inst, replace(SMALL, with_starts=False), np.random.default_rng(2), [exact.controls])
    assert ignored.scored == SMALL.samples * SMALL.iterations  # with_starts false: the start is not in the population


def test_the_draws_do_not_depend_on_the_planning_uav():
    inst = tight("tight_12_N3_M2").replace(meta={"slot": 5})
    plans = [make_planner("sampling", PlannerContext(uav=h, seed=11), SamplingOptions(samples=32, iterations=2, elites=4)).plan(inst) for h in range(3)]
    assert all(np.array_equal(p.controls, plans[0].controls) for p in plans)
    assert np.array_equal(search_rng(11, inst).standard_normal(4), search_rng(11, inst).standard_normal(4))
    other = inst.replace(meta={"slot": 6})
    assert not np.array_equal(search_rng(11, inst).standard_normal(4), search_rng(11, other).standard_normal(4))


@pytest.mark.parametrize("name", ["tight_00_N2_M2", "tight_12_N3_M2", "tight_44_N3_M4"])
def test_sampling_backend_is_feasible_and_near_tree_exact(name):
    """Stated fraction: the sampling backend's J is at least 95 % of tree-exact's optimum at
    the same horizon (measured 98.5-99.6 % on these instances with the defaults)."""
    inst = tight(name)
    exact = make_planner("tree-exact", PlannerContext()).plan(inst)
    sampled = make_planner("sampling", PlannerContext()).plan(inst)
    assert exact.status.ok
    assert score_plan(inst, sampled.controls).feasible and sampled.status.ok and not sampled.fallback
    assert sampled.objective >= 0.95 * exact.objective
    assert sampled.stats["samples"] == 256 * 8 + sampled.stats["starts"]


# -- options and estimates ----------------------------------------------------------------
@pytest.mark.parametrize(
    "cls, field, value",
    [(CemOptions, "samples", 0), (CemOptions, "elites", 300), (CemOptions, "smoothing", 0.0), (CemOptions, "iterations", 1.5), (GlobalStarts, "starts", 0), (GlobalStarts, "distinct", -1.0), (CemOptions, "centre", "sideways"), (CemOptions, "colour", -1.0), (SamplingOptions, "with_starts", 1)],
)
def test_bad_search_options_name_the_field(cls, field, value):
    with pytest.raises(InputError) as err:
        cls(**{field: value})
    assert err.value.field == field


def test_the_nmpc_searches_from_the_shared_centre_and_the_sampling_backend_keeps_its_starts():
    assert (GlobalStarts().centre, GlobalStarts().with_starts) == (CemCentre.SHARED, False)
    assert (SamplingOptions().centre, SamplingOptions().with_starts) == (CemCentre.SHARED, True)
    assert CemOptions(centre="starts").centre is CemCentre.STARTS


def _with_table(text: str, table: str) -> str:
    return text.replace('backend = "tree-paper"', 'backend = "nmpc"', 1) + f"\n{table}\n"


def test_the_global_search_table_turns_it_on_and_unset_leaves_the_scenario_as_it_was():
    plain = parse_scenario(_with_table(preset_text("paper-case1"), ""))
    assert plain.planner.options.global_search is None
    assert "global_search" not in scenario_to_dict(plain)["planner"]["nmpc"]
    on = parse_scenario(_with_table(preset_text("paper-case1"), "[planner.nmpc.global_search]\nstarts = 4\nsamples = 100"))
    assert on.planner.options.global_search == GlobalStarts(starts=4, samples=100)
    assert on.planner.options.start_count == 4
    with pytest.raises(InputError) as err:
        parse_scenario(_with_table(preset_text("paper-case1"), "[planner.nmpc.global_search]\nstarts = 0"))
    assert err.value.field == "planner.nmpc.global_search.starts"


def test_estimates_grow_with_the_search():
    size = ProblemSize(3, 4, 10, 75)
    spec = get_backend("sampling")
    small, big = spec.work_estimate(size, SamplingOptions(samples=64)), spec.work_estimate(size, SamplingOptions(samples=4096))
    assert big.operations > small.operations and big.bytes >= small.bytes
    nmpc = get_backend("nmpc")
    assert nmpc.work_estimate(size, NmpcOptions(global_search=GlobalStarts())).operations > nmpc.work_estimate(size).operations


# -- the NMPC's starts from the candidates -------------------------------------------------
@pytest.mark.parametrize("name", ["tight_00_N2_M2", "tight_06_N2_M4", "tight_18_N3_M4", "tight_42_N3_M2"])
def test_nmpc_with_global_starts_is_never_worse_than_with_its_one_start(name):
    inst = tight(name)
    one = NmpcPlanner(PlannerContext(), NmpcOptions()).plan(inst)
    wide = NmpcPlanner(PlannerContext(), NmpcOptions(global_search=GlobalStarts(samples=64, iterations=4, elites=8))).plan(inst)
    assert wide.stats["search_starts"] == 3 and "starts fallback rule" in wide.message  # its own first start comes first
    feasible = score_batch(inst, np.stack([wide.controls, one.controls])).feasible
    assert feasible[0] or not feasible[1]  # never infeasible where the one start was feasible
    if one.status.ok:
        assert wide.status.ok and wide.objective >= one.objective - 1e-9 * max(1.0, abs(one.objective))


def test_the_hybrid_refines_the_tree_optimum_among_the_global_starts():
    inst = tight("tight_18_N3_M4")
    small = GlobalStarts(samples=64, iterations=4, elites=8)
    plain = HybridPlanner(PlannerContext(), HybridOptions()).plan(inst)
    wide = HybridPlanner(PlannerContext(), HybridOptions(nmpc=NmpcOptions(global_search=small)))
    result = wide.plan(inst)
    assert wide.nmpc.options.global_search == small and wide.options.nmpc_part(AbsMode.SIGN_FIX).global_search is None
    assert plain.status.ok and result.status.ok
    assert result.objective >= plain.objective - 1e-9 * max(1.0, plain.objective)  # the tree's optimum is the seeded part's own first start
