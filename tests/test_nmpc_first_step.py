"""First-step safety in the NMPC's NLP: rows equal to the shared model's margins, plans
that pass the strict shared check, and the flag-off NLP unchanged."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from covert_nmpc.model import FEASIBILITY_TOL, ControlGrid, ModelParams, score_plan
from covert_nmpc.model.first_step import first_step_margins, safe_first_commands
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.nmpc import NlpSolver, NmpcOptions, NmpcOrchestration, NmpcPlanner, NmpcSolverOptions, ProblemShape
from covert_nmpc.model import Constraint
from covert_nmpc.nmpc.constraints import GAP, constraint_bounds
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.warm_start import initial_vector
from covert_nmpc.planners import PlannerContext, PlanStatus
from tests.support.factories import hand_instance, random_instance, stationary_nodes
from tests.test_nmpc_backend import assert_honest

CHECK_TOL = FEASIBILITY_TOL  # the one tolerance of the shared checker
SOLVERS = [NlpSolver.IPOPT, NlpSolver.FATROP]


def planner(solver: NlpSolver = NlpSolver.IPOPT) -> NmpcPlanner:
    return NmpcPlanner(PlannerContext(), NmpcOptions(solver=NmpcSolverOptions(name=solver), orchestration=NmpcOrchestration(warm_start=False, time_budget_s=None)))


def own_first_margins(instance, controls) -> tuple[np.ndarray, np.ndarray]:
    return first_step_margins(instance, plan_tracks(instance, controls)[instance.planner, 1, :3])


def head_on(node_xy=(40.0, 40.0), other_margin: float = 0.0):
    """Two UAVs 157 m apart flying at each other (as in test_model_first_step) with the
    node off their line: going straight on is what J asks, and the other UAV may come
    straight on too, so the plain NMPC plan's first step is unsafe."""
    params = ModelParams()
    states = [[0.0, 0.0, 150.0, 0.0, 0.0], [157.0, 0.0, 150.0, 0.0, np.pi]]
    return hand_instance(params, states, stationary_nodes(params, [node_xy]), uav_margins=np.array([0.0, other_margin]))


def test_shape_key_holds_the_flag_and_the_owner():
    inst = random_instance(np.random.default_rng(1), 3, 2, planner=2)
    assert ProblemShape.of(inst) == ProblemShape(3, 2, inst.L)
    safe = ProblemShape.of(inst.replace(first_step_safe=True))
    K = ControlGrid(inst.params).size
    assert safe == ProblemShape(3, 2, inst.L, (("first_step_collision", (2, K)), ("first_step_snr", (2, K)))) and K == 9
    one = random_instance(np.random.default_rng(2), 1, 2).replace(first_step_safe=True)
    assert ProblemShape.of(one) == ProblemShape(1, 2, one.L), "one UAV: the SNR rows of l = 1 are the first-step rows"
    pl = planner()
    pl.plan(inst)
    pl.plan(inst.replace(first_step_safe=True))
    assert len(pl._solvers) == 2


@pytest.mark.parametrize("stagewise", [False, True], ids=["ipopt-layout", "stagewise"])
@pytest.mark.parametrize("owner", [0, 1])
def test_first_step_rows_are_scaled_model_margins(stagewise, owner):
    rng = np.random.default_rng(3 + owner)
    for trial in range(4):
        inst = random_instance(rng, 3, 2, planner=owner, radius=(120.0, 330.0)).replace(first_step_safe=True)
        if trial == 0:  # node 1 silent in slot 1: its first-step SNR row is relaxed
            schedule = np.ones((2, inst.L + 1))
            schedule[1, 1] = 0.0
            inst = inst.replace(schedule=schedule)
        problem = build_problem(ProblemShape.of(inst), NmpcOptions(), stagewise)
        grid = ControlGrid(inst.params)
        controls = rng.uniform(grid.lower, grid.upper, size=(3, inst.L, 3))
        w = initial_vector(problem.variables, inst, controls)
        p = problem.parameters.pack(instance_values(inst, with_signs=False))
        g = np.asarray(ca.Function("g", [problem.w, problem.p], [problem.g])(w, p), dtype=float).reshape(-1)
        lbg, _ = constraint_bounds(list(problem.groups), inst, 1e-6)
        rows, bounds, at = {}, {}, 0
        for grp in problem.groups:
            if grp.kind in (Constraint.FIRST_STEP_COLLISION, Constraint.FIRST_STEP_SNR):
                assert grp.l == 1
                rows[grp.kind], bounds[grp.kind] = g[at : at + grp.size], lbg[at : at + grp.size]
            at += grp.size
        collision, snr_db = own_first_margins(inst, controls)
        others = [h for h in range(3) if h != owner]
        radius = np.repeat(inst.params.S0 + inst.uav_margins[others], grid.size)
        sep = collision + radius
        np.testing.assert_allclose(rows[Constraint.FIRST_STEP_COLLISION] * radius**2, sep**2 - radius**2, rtol=1e-9, atol=1e-6)
        on = inst.transmitting[:, 1] > 0
        np.testing.assert_allclose(rows[Constraint.FIRST_STEP_SNR][on] * 10 / math.log(10), snr_db[on], rtol=0, atol=1e-9)
        assert list(bounds[Constraint.FIRST_STEP_SNR]) == [1e-6 if s else -np.inf for s in on]
        assert np.all(bounds[Constraint.FIRST_STEP_COLLISION] == 1e-6)


def test_first_step_rows_are_path_rows_of_stage_one():
    """Stage-wise order for fatrop: stage 1 is its gap, then its path rows, the first-step
    rows last, then stage 2 begins."""
    safe = random_instance(np.random.default_rng(0), 3, 2, planner=0).replace(first_step_safe=True)
    problem = build_problem(ProblemShape.of(safe), NmpcOptions(), stagewise=True)
    kinds = [(grp.kind, grp.l) for grp in problem.groups]
    assert kinds[:7] == [
        (GAP, 0),
        (GAP, 1),
        (Constraint.SNR, 1),
        (Constraint.COLLISION, 1),
        (Constraint.FIRST_STEP_COLLISION, 1),
        (Constraint.FIRST_STEP_SNR, 1),
        (GAP, 2),
    ]


@pytest.mark.parametrize("solver", SOLVERS, ids=lambda s: s.value)
def test_ok_plans_are_first_step_safe(solver):
    pl = planner(solver)
    rng = np.random.default_rng(20)
    ok = 0
    for k in range(8):
        n_uavs, n_nodes = [(2, 2), (3, 2), (2, 3)][k % 3]
        inst = random_instance(rng, n_uavs, n_nodes, planner=k % n_uavs, radius=(120.0, 330.0)).replace(first_step_safe=True)
        result = pl.plan(inst)
        assert_honest(inst, result)
        if result.status.ok:
            ok += 1
            assert score_plan(inst, result.controls, CHECK_TOL).feasible
            collision, snr_db = own_first_margins(inst, result.controls)
            assert collision.min(initial=np.inf) >= -CHECK_TOL and snr_db.min() >= -CHECK_TOL
    assert ok >= 5


@pytest.mark.parametrize("solver", SOLVERS, ids=lambda s: s.value)
def test_head_on_unsafe_first_step_is_avoided_by_the_nlp(solver):
    inst = head_on()
    plain = planner(solver).plan(inst)
    assert plain.status.ok and min(m.min(initial=np.inf) for m in own_first_margins(inst, plain.controls)) < -1e-3, "premise: the plain plan is unsafe"
    strict = inst.replace(first_step_safe=True)
    assert not score_plan(strict, plain.controls, CHECK_TOL).feasible
    result = planner(solver).plan(strict)
    assert_honest(strict, result)
    assert result.status is PlanStatus.FEASIBLE and result.stats["winner_from_nlp"] == 1.0, result.message
    collision, snr_db = own_first_margins(strict, result.controls)
    assert collision.min() >= -CHECK_TOL and snr_db.min() >= -CHECK_TOL
    assert result.objective <= plain.objective + 1e-9, "a tighter NLP from the same start found more J than the plain one"


def test_fatrop_gives_the_answers_of_ipopt_with_first_step_safety():
    ipopt, fatrop = planner(), planner(NlpSolver.FATROP)
    rng = np.random.default_rng(30)
    instances = [head_on().replace(first_step_safe=True)]
    instances += [random_instance(rng, 3, 2, planner=1, radius=(120.0, 330.0)).replace(first_step_safe=True) for _ in range(3)]
    for inst in instances:
        a, b = ipopt.plan(inst), fatrop.plan(inst)
        assert a.status is b.status is PlanStatus.FEASIBLE
        assert b.objective == pytest.approx(a.objective, rel=1e-6)


def test_head_on_without_a_safe_first_command_is_honestly_infeasible():
    """With D = 10 m on the other UAV no grid command keeps 110 m from all of its
    reachable positions, and the NLP finds no safe point of the hull either: it reports
    infeasibility and the fallback is returned."""
    strict = head_on(other_margin=10.0).replace(first_step_safe=True)
    assert not safe_first_commands(strict).any()
    result = planner().plan(strict)
    assert_honest(strict, result)
    assert result.status is PlanStatus.INFEASIBLE and result.fallback
    assert "Infeasible_Problem_Detected" in result.message


#: plans of the NMPC before first-step safety existed (same options, same instances)
PREVIOUS_PLANS = {
    (31, 2, 2): (
        2.631905159308233,
        [
            [[30.0, 0.8349389133, 0.3661700689], [30.0, -0.2249927998, -0.09762115359], [30.0, 0.0751910781, 0.03650764221]],
            [[30.0, 0.5236249697, 0.4999947496], [30.0, -0.1474219228, 0.4214044564], [30.0, 0.04912716215, -0.1503972919]],
        ],
    ),
    (32, 3, 2): (
        3.6130372601989653,
        [
            [[30.0, 0.6657537454, -0.4999995593], [30.0, -0.2822796721, -0.4999992039], [30.0, 0.009371729112, -0.4999973674]],
            [[30.0, 0.8552557014, 0.4999893265], [30.0, -0.2324469504, 0.151626388], [30.0, 0.07762972227, -0.05398886227]],
            [[30.0, 0.8553857588, 0.499999151], [30.0, -0.257615481, 0.4999986413], [30.0, 0.04805602873, 0.4999947958]],
        ],
    ),
    (33, 2, 3): (
        3.508012743932415,
        [
            [[30.0, 0.3674784506, -0.4999984143], [30.0, -0.09969405939, -0.4999953177], [30.0, 0.04348291082, -0.4999681615]],
            [[30.0, 0.7299879535, -0.4999993376], [30.0, -0.2225233948, -0.4999982843], [30.0, 0.0594133583, -0.4999895801]],
        ],
    ),
}


@pytest.mark.parametrize("key", sorted(PREVIOUS_PLANS), ids=lambda k: f"seed{k[0]}-{k[1]}x{k[2]}")
def test_flag_off_gives_the_previous_plans(key):
    """Regression against plans recorded before the first-step rows existed: without the
    flag the NLP, its parameters and the plan are unchanged (regenerate the numbers only
    when the NLP is changed on purpose)."""
    seed, n_uavs, n_nodes = key
    inst = random_instance(np.random.default_rng(seed), n_uavs, n_nodes)
    recorded = NmpcOptions(solver=NmpcSolverOptions(tol=1e-6), orchestration=NmpcOrchestration(warm_start=False, time_budget_s=None))  # the tolerance they were recorded with
    result = NmpcPlanner(PlannerContext(), recorded).plan(inst)
    objective, controls = PREVIOUS_PLANS[key]
    assert result.status is PlanStatus.FEASIBLE
    np.testing.assert_allclose(result.controls, np.array(controls), rtol=0, atol=1e-8)
    assert result.objective == pytest.approx(objective, rel=1e-9)
