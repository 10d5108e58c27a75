"""The nmpc backend: honest results, seeds never lost, documented failure paths."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.errors import InputError
from covert_nmpc.model import FEASIBILITY_TOL, ModelParams, PlanningInstance, score_plan
from covert_nmpc.nmpc import AbsMode, NlpSolver, NmpcNlp, NmpcOptions, NmpcOrchestration, NmpcPlanner, NmpcSolverOptions
from covert_nmpc.planners import PlannerContext, PlanStatus, make_planner
from covert_nmpc.planners.fallback import fallback_plan
from tests.support.factories import random_instance

CHECK_TOL = FEASIBILITY_TOL  # the one tolerance of the shared checker


@pytest.fixture(scope="module")
def planner() -> NmpcPlanner:
    return NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(warm_start=False)))


def seeded_instances(rng: np.random.Generator, tries: int):
    """Random 2x2 instances that have a feasible grid plan, with that plan (the fallback rule's)."""
    for _ in range(tries):
        inst = random_instance(rng, 2, 2)
        controls, _, score = fallback_plan(inst)
        if score.feasible:
            yield inst, controls


def assert_honest(instance: PlanningInstance, result) -> None:
    score = score_plan(instance, result.controls, CHECK_TOL)
    assert result.objective == pytest.approx(score.objective, abs=1e-9)
    if result.status.ok:
        assert score.feasible, [v.describe() for v in score.violations]
        assert not result.fallback
    else:
        assert result.fallback


@pytest.mark.parametrize("n_uavs,n_nodes", [(1, 1), (2, 2), (3, 2), (2, 3)])
def test_plans_pass_the_shared_checker(planner, n_uavs, n_nodes):
    rng = np.random.default_rng(100 + 10 * n_uavs + n_nodes)
    statuses = []
    for _ in range(4):
        inst = random_instance(rng, n_uavs, n_nodes, robust=bool(rng.integers(2)))
        result = planner.plan(inst)
        assert_honest(inst, result)
        statuses.append(result.status)
    assert PlanStatus.FEASIBLE in statuses


def test_seeded_plan_is_never_worse_than_a_feasible_seed(planner):
    seeded = 0
    for inst, seed in seeded_instances(np.random.default_rng(7), 8):
        seeded += 1
        result = planner.plan(inst, seed_controls=seed)
        assert result.status is PlanStatus.FEASIBLE
        assert result.objective >= score_plan(inst, seed).objective - 1e-12
        assert_honest(inst, result)
    assert seeded >= 3


def test_seed_is_returned_when_the_nlp_cannot_iterate():
    """max_iter = 0: no NLP result counts, the feasible seed is returned as it is."""
    zero = NmpcPlanner(PlannerContext(), NmpcOptions(solver=NmpcSolverOptions(max_iter=0)))
    inst, seed = next(seeded_instances(np.random.default_rng(8), 10))
    result = zero.plan(inst, seed_controls=seed)
    assert result.status is PlanStatus.FEASIBLE and not result.fallback
    np.testing.assert_array_equal(result.controls, seed)
    assert "Maximum_Iterations_Exceeded" in result.message and "returned starting plan seed" in result.message


def far_instance(params: ModelParams = ModelParams()) -> PlanningInstance:
    """UAVs 3 km from the nodes: C cannot be met within L slots (and straight flight fails too)."""
    states = np.array([[3000.0, 0.0, 150.0, 0.0, 0.0], [3000.0, 400.0, 150.0, 0.0, 0.0]])
    nodes = np.zeros((1, params.L + 1, 3))
    return PlanningInstance(params, 0, states, np.array([160.0, 140.0]), np.zeros(2), nodes, np.zeros(1))


def test_zero_iteration_budget_without_feasible_start_fails_with_fallback():
    result = NmpcPlanner(PlannerContext(), NmpcOptions(solver=NmpcSolverOptions(max_iter=0))).plan(far_instance())
    assert result.status is PlanStatus.FAILED and result.fallback
    assert "Maximum_Iterations_Exceeded" in result.message
    assert_honest(far_instance(), result)


def test_unreachable_snr_is_infeasible_with_fallback(planner):
    inst = far_instance()
    result = planner.plan(inst)
    assert result.status is PlanStatus.INFEASIBLE and result.fallback
    assert result.total_violation > 0
    assert_honest(inst, result)


def test_empty_robust_altitude_band_is_infeasible_without_solving(planner):
    inst = random_instance(np.random.default_rng(9), 2, 1)
    margins = np.array([0.0, 100.0])  # Z_min + 100 > Z_max - 100
    inst = inst.replace(uav_margins=margins)
    result = planner.plan(inst)
    assert result.status is PlanStatus.INFEASIBLE and result.fallback
    assert "altitude band" in result.message and result.stats["nlp_solves"] == 0


def test_nan_in_an_estimate_fails_with_fallback(planner):
    """An instance validates its numbers, so a NaN estimate is injected past the validation,
    as a corrupted estimator would; the NaN reaches IPOPT through the parameter vector."""
    inst = random_instance(np.random.default_rng(10), 2, 2)
    states = inst.uav_states.copy()
    states[1, 0] = np.nan
    object.__setattr__(inst, "uav_states", states)
    result = planner.plan(inst)
    assert result.status is PlanStatus.FAILED and result.fallback
    assert result.controls.shape == (2, inst.L, 3) and np.all(np.isfinite(result.controls))


def test_nan_seed_is_ignored_and_reported(planner):
    inst = random_instance(np.random.default_rng(11), 2, 2)
    seed = np.full((2, inst.L, 3), np.nan)
    result = planner.plan(inst, seed_controls=seed)
    assert "seed ignored" in result.message
    assert_honest(inst, result)


def test_wall_clock_budget_stops_the_solver():
    inst = random_instance(np.random.default_rng(12), 3, 2)
    result = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(time_budget_s=1e-9, warm_start=False))).plan(inst)
    assert "Maximum_WallTime_Exceeded" in result.message
    assert_honest(inst, result)


def test_nlp_is_built_once_per_shape_and_warm_started():
    pl = NmpcPlanner(PlannerContext(), NmpcOptions())
    rng = np.random.default_rng(13)
    a, b = random_instance(rng, 2, 2), random_instance(rng, 2, 2)
    first = pl.plan(a)
    second = pl.plan(b)
    assert first.stats["build_time_s"] > 0 and second.stats["build_time_s"] == 0
    assert "start shift" in second.message
    third = pl.plan(random_instance(rng, 3, 1))
    assert third.stats["build_time_s"] > 0 and len(pl._solvers) == 2
    pl.reset()
    assert "start shift" not in pl.plan(b).message


@pytest.mark.parametrize("mode", [AbsMode.SMOOTH, AbsMode.SIGN_FIX])
def test_both_abs_modes_improve_on_their_feasible_start(mode):
    pl = NmpcPlanner(PlannerContext(), NmpcOptions(nlp=NmpcNlp(abs_mode=mode), orchestration=NmpcOrchestration(warm_start=False)))
    improved = 0
    for inst, seed in seeded_instances(np.random.default_rng(14), 6):
        result = pl.plan(inst, seed_controls=seed)
        assert_honest(inst, result)
        improved += result.objective > score_plan(inst, seed).objective + 1e-6
    assert improved >= 2


def test_multi_start_keeps_the_best_start(planner):
    rng = np.random.default_rng(15)
    inst = random_instance(rng, 2, 2)
    single = planner.plan(inst)
    multi = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(n_starts=4, warm_start=False))).plan(inst)
    assert multi.stats["nlp_solves"] == 4
    if single.status.ok:
        assert multi.objective >= single.objective - 1e-12, "the single start is one of the multi-starts"


def test_registry_builds_the_backend():
    pl = make_planner("nmpc", PlannerContext(uav=1))
    assert isinstance(pl, NmpcPlanner) and pl.options == NmpcOptions()


@pytest.mark.parametrize(
    "group,field,value",
    [
        (NmpcNlp, "eps", 0.0), (NmpcSolverOptions, "max_iter", -1), (NmpcOrchestration, "n_starts", 0), (NmpcSolverOptions, "name", "snopt"),
        (NmpcNlp, "abs_mode", "l1"), (NmpcOrchestration, "time_budget_s", -1.0), (NmpcNlp, "backoff", 2.0), (NmpcOrchestration, "warm_start", 1),
    ],
)
def test_options_are_validated(group, field, value):
    with pytest.raises(InputError) as err:
        group(**{field: value})
    assert err.value.field == field and repr(value) in err.value.message


def test_options_accept_enum_names_from_toml():
    options = NmpcOptions(nlp=NmpcNlp(abs_mode="sign-fix"), solver=NmpcSolverOptions(name="fatrop"))
    assert options.nlp.abs_mode is AbsMode.SIGN_FIX and options.solver.name is NlpSolver.FATROP


def test_fatrop_gives_the_answers_of_ipopt():
    """The stage-wise NLP solved by fatrop: same plans as IPOPT from the same seeds."""
    ipopt = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(warm_start=False, time_budget_s=None)))
    fatrop = NmpcPlanner(PlannerContext(), NmpcOptions(solver=NmpcSolverOptions(name=NlpSolver.FATROP), orchestration=NmpcOrchestration(warm_start=False, time_budget_s=None)))
    compared = 0
    for inst, seed in seeded_instances(np.random.default_rng(16), 8):
        a, b = ipopt.plan(inst, seed), fatrop.plan(inst, seed)
        assert_honest(inst, b)
        assert a.status is b.status is PlanStatus.FEASIBLE
        assert b.objective == pytest.approx(a.objective, rel=1e-6)
        compared += 1
    assert compared >= 3
