"""Primal-dual warm starts of the NMPC: the shift of the multipliers, when they are used,
and the options that tune them."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.errors import InputError
from covert_nmpc.model import step
from covert_nmpc.nmpc import NmpcBuild, NmpcOptions, NmpcOrchestration, NmpcPlanner, NmpcSolverOptions, ProblemShape
from covert_nmpc.model import Constraint
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.solver import Duals
from covert_nmpc.nmpc.warm_start import shifted_duals
from covert_nmpc.planners import PlannerContext, PlanStatus
from tests.support.factories import random_instance
from tests.test_nmpc_backend import assert_honest


@pytest.fixture(scope="module")
def problem():
    return build_problem(ProblemShape(2, 2, 3), NmpcOptions(), stagewise=False)


def test_shifted_duals_move_every_stage_one_slot_ahead(problem):
    V, groups = problem.variables, problem.groups
    n_rows = sum(g.size for g in groups)
    duals = Duals(np.arange(V.size, dtype=float), 1000.0 + np.arange(n_rows, dtype=float))
    out = shifted_duals(V, groups, duals)
    L = problem.shape.L
    for l in range(L):
        src = min(l + 1, L - 1)
        np.testing.assert_array_equal(out.lam_x[V.u_offset(l) : V.u_offset(l) + V.nu], duals.lam_x[V.u_offset(src) : V.u_offset(src) + V.nu])
    for l in range(1, L + 1):
        src = min(l + 1, L)
        np.testing.assert_array_equal(out.lam_x[V.x_offset(l) : V.x_offset(l) + V.nx], duals.lam_x[V.x_offset(src) : V.x_offset(src) + V.nx])
    blocks, at = {}, 0
    for g in groups:
        blocks[(g.kind, g.l)] = slice(at, at + g.size)
        at += g.size
    for (kind, l), rows in blocks.items():
        src = blocks.get((kind, l + 1), rows)
        np.testing.assert_array_equal(out.lam_g[rows], duals.lam_g[src], err_msg=f"{kind} l={l}")
    # the average-distance rows (one block, l = L) and the last stage keep their own
    avg = blocks[(Constraint.AVG_DISTANCE, L)]
    np.testing.assert_array_equal(out.lam_g[avg], duals.lam_g[avg])
    assert not np.shares_memory(out.lam_x, duals.lam_x)


def next_slot(instance, controls):
    """The instance one slot later: the UAVs apply their first commands, the nodes stay."""
    p = instance.params
    return instance.replace(uav_states=step(instance.uav_states, controls[:, 0], p.tau, p.g))


def two_slots(options: NmpcOptions, seed: int = 3):
    planner = NmpcPlanner(PlannerContext(), options)
    first_instance = random_instance(np.random.default_rng(seed), 2, 2)
    first = planner.plan(first_instance)
    second_instance = next_slot(first_instance, first.controls)
    return planner, first, second_instance


def test_warm_multipliers_start_the_shifted_plan_and_save_iterations():
    warm_planner, first, inst = two_slots(NmpcOptions(solver=NmpcSolverOptions(warm_multipliers=True), orchestration=NmpcOrchestration(time_budget_s=None)))
    assert first.status is PlanStatus.FEASIBLE and first.stats["nlp_warm_solves"] == 0
    assert warm_planner.last_duals is not None and warm_planner.last_duals[0] == ProblemShape(2, 2, inst.L)
    warm = warm_planner.plan(inst)
    cold_planner, _, _ = two_slots(NmpcOptions(solver=NmpcSolverOptions(warm_multipliers=False), orchestration=NmpcOrchestration(time_budget_s=None)))
    cold = cold_planner.plan(inst)
    assert "start shift" in warm.message and "start shift" in cold.message
    assert warm.stats["nlp_warm_solves"] == 1 and cold.stats["nlp_warm_solves"] == 0
    assert warm.stats["nlp_converged"] == 1
    assert warm.stats["nlp_iterations"] < cold.stats["nlp_iterations"], (warm.stats, cold.stats)
    assert_honest(inst, warm)


def test_multipliers_are_dropped_with_a_foreign_plan():
    planner, first, inst = two_slots(NmpcOptions(solver=NmpcSolverOptions(warm_multipliers=True), orchestration=NmpcOrchestration(time_budget_s=None)))
    planner.remember(first.controls * np.array([0.99, 1.0, 1.0]))  # not the plan the multipliers belong to
    assert planner.last_duals is None
    assert planner.plan(inst).stats["nlp_warm_solves"] == 0


def test_given_multipliers_are_used_with_the_given_plan():
    source, first, inst = two_slots(NmpcOptions(solver=NmpcSolverOptions(warm_multipliers=True), orchestration=NmpcOrchestration(time_budget_s=None)))
    other = NmpcPlanner(PlannerContext(), NmpcOptions(solver=NmpcSolverOptions(warm_multipliers=True), orchestration=NmpcOrchestration(time_budget_s=None)))
    other.remember(first.controls, source.last_duals)
    assert other.plan(inst).stats["nlp_warm_solves"] == 1
    source.reset()
    assert source.last_duals is None


def test_seed_is_solved_cold():
    planner, first, inst = two_slots(NmpcOptions(solver=NmpcSolverOptions(warm_multipliers=True), orchestration=NmpcOrchestration(time_budget_s=None)))
    result = planner.plan(inst, seed_controls=first.controls)
    assert "start seed" in result.message and result.stats["nlp_warm_solves"] == 0


@pytest.mark.parametrize(
    "group,field,value",
    [
        (NmpcSolverOptions, "mu_init", 0.0), (NmpcSolverOptions, "warm_mu_init", -1e-5), (NmpcSolverOptions, "warm_bound_push", 0.5),
        (NmpcSolverOptions, "warm_bound_push", 0.0), (NmpcSolverOptions, "constr_viol_tol", 0.0), (NmpcSolverOptions, "warm_multipliers", "yes"),
        (NmpcBuild, "jit", 1), (NmpcBuild, "jit_cache_dir", None),
    ],
)
def test_warm_and_jit_options_are_validated(group, field, value):
    with pytest.raises(InputError) as err:
        group(**{field: value})
    assert err.value.field == field and repr(value) in err.value.message


def test_retry_from_the_fallback_rule_after_a_failed_start():
    """From a poor previous plan (both UAVs holding grid command 6) IPOPT stops at local
    infeasibility; the retry from the fallback rule's plan converges (feasible instance)."""
    from covert_nmpc.model import ControlGrid

    inst = random_instance(np.random.default_rng(0), 2, 2)
    grid = ControlGrid(inst.params)
    poor = np.repeat(grid.commands[[6, 6]][:, None, :], inst.L, axis=1)
    results = {}
    for retry in (False, True):
        planner = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(retry=retry, time_budget_s=None)))
        planner.remember(poor)
        results[retry] = planner.plan(inst)
        assert "start shift: Infeasible_Problem_Detected" in results[retry].message
        assert_honest(inst, results[retry])
    assert results[False].stats["nlp_converged"] == 0 and results[False].stats["nlp_solves"] == 1
    assert results[True].stats["nlp_converged"] == 1 and results[True].stats["nlp_solves"] == 2
    assert "start fallback rule: Solve_Succeeded" in results[True].message
    assert results[True].status is PlanStatus.FEASIBLE and results[True].objective >= results[False].objective - 1e-12


def test_no_retry_once_half_the_budget_is_spent():
    inst = random_instance(np.random.default_rng(12), 3, 2)
    planner = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(time_budget_s=1e-9)))
    planner.plan(inst)  # the cold start is the fallback rule's plan itself: nothing to retry from
    result = planner.plan(inst)  # from the shifted plan, stopped by the budget
    assert "start shift: Maximum_WallTime_Exceeded" in result.message
    assert "no retry: more than half the time budget" in result.message and result.stats["nlp_solves"] == 1
    assert_honest(inst, result)
