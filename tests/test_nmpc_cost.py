"""The NLP objective against the exact J of the shared model."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from covert_nmpc.model import ControlGrid, ModelParams, PlanningInstance, score_plan
from covert_nmpc.nmpc.cost import abs_bearing_change
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import AbsMode, NmpcNlp, NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import SIGN_BLOCK, instance_values
from covert_nmpc.nmpc.warm_start import initial_vector, sign_parameters
from tests.support.factories import random_instance


def surrogate_J(options: NmpcOptions, instance: PlanningInstance, controls: np.ndarray, stagewise: bool = False) -> float:
    problem = build_problem(ProblemShape(instance.n_uavs, instance.n_nodes, instance.L), options, stagewise)
    values = instance_values(instance, with_signs=options.nlp.abs_mode is AbsMode.SIGN_FIX)
    if options.nlp.abs_mode is AbsMode.SIGN_FIX:
        values[SIGN_BLOCK] = sign_parameters(instance, controls)
    f = ca.Function("f", [problem.w, problem.p], [problem.f])
    return -float(f(initial_vector(problem.variables, instance, controls), problem.parameters.pack(values)))


@pytest.mark.parametrize("stagewise", [False, True])
def test_smoothed_objective_tends_to_exact_J(stagewise):
    rng = np.random.default_rng(10)
    inst = random_instance(rng, 2, 3)
    grid = ControlGrid(inst.params)
    controls = rng.uniform(grid.lower, grid.upper, size=(2, inst.L, 3))
    exact = score_plan(inst, controls).objective
    n_terms = 2 * 3 * inst.L
    w_max = float(np.max(inst.objective_weights))
    errors = []
    for eps in (1.0, 1e-2, 1e-4, 1e-6):
        # each term is off by at most eps (distance) and kappa * atan(eps_angle) (bearing)
        err = abs(surrogate_J(NmpcOptions(nlp=NmpcNlp(eps=eps, eps_angle=eps / 10, softening=0.0)), inst, controls, stagewise) - exact)
        bound = n_terms * w_max * (eps + inst.params.kappa * np.arctan(eps / 10))
        assert err <= bound, f"eps={eps}: |surrogate - exact| = {err:.3g} > {bound:.3g}"
        errors.append(err)
    assert errors == sorted(errors, reverse=True)
    assert errors[-1] < 1e-9


def test_softened_bearing_tends_to_the_horizontal_angle():
    rng = np.random.default_rng(12)
    inst = random_instance(rng, 2, 2)
    grid = ControlGrid(inst.params)
    controls = rng.uniform(grid.lower, grid.upper, size=(2, inst.L, 3))
    exact = score_plan(inst, controls).objective
    errors = [abs(surrogate_J(NmpcOptions(nlp=NmpcNlp(eps=1e-9, eps_angle=1e-9, softening=s)), inst, controls) - exact) for s in (10.0, 3.0, 1.0, 0.1)]
    assert errors == sorted(errors, reverse=True) and errors[-1] < 1e-5, errors


def test_sign_fixed_objective_is_tight_at_its_guess():
    rng = np.random.default_rng(11)
    inst = random_instance(rng, 3, 2)
    grid = ControlGrid(inst.params)
    controls = rng.uniform(grid.lower, grid.upper, size=(3, inst.L, 3))
    value = surrogate_J(NmpcOptions(nlp=NmpcNlp(abs_mode=AbsMode.SIGN_FIX, eps_angle=1e-9, softening=0.0)), inst, controls)
    assert value == pytest.approx(score_plan(inst, controls).objective, abs=1e-9)


def test_bearing_surrogate_is_smooth_at_the_ridge_and_above_a_node():
    """|dgamma| has a ridge at a half turn (pi) and no gradient straight above a node;
    the surrogate stays within atan(e) of it at the ridge and has finite, continuous
    gradients in both places."""
    a, b = ca.SX.sym("a", 2), ca.SX.sym("b", 2)
    e, soft = 0.03, 3.0
    expr = abs_bearing_change(a, b, soft, e)
    f = ca.Function("f", [a, b], [expr])
    grad = ca.Function("g", [a, b], [ca.gradient(expr, ca.vertcat(a, b))])
    for delta in np.linspace(-0.2, 0.2, 41):  # a turn of pi + delta, far from the node
        angle = np.pi + delta
        prev, nxt = np.array([100.0, 0.0]), 80.0 * np.array([np.cos(angle), np.sin(angle)])
        exact = abs((angle + np.pi) % (2 * np.pi) - np.pi)
        # off by the rounding atan(e) and the elevations s / |r| of the two 3-D vectors
        assert abs(float(f(prev, nxt)) - exact) <= np.arctan(e) + soft * (1 / 100 + 1 / 80) + 1e-9
    left = np.asarray(grad([100.0, 0.0], 80.0 * np.array([np.cos(np.pi - 1e-4), np.sin(np.pi - 1e-4)])))
    right = np.asarray(grad([100.0, 0.0], 80.0 * np.array([np.cos(np.pi + 1e-4), np.sin(np.pi + 1e-4)])))
    # the exact |dgamma| has a ridge: its gradient jumps by 2 / |rel_next| = 0.025 across it
    assert np.max(np.abs(left - right)) < 0.01 * 2 / 80.0, "the surrogate's gradient is continuous at the ridge"
    for above in ([0.0, 0.0], [1e-9, 0.0], [0.0, -1e-9]):  # straight above the node at l
        g = np.asarray(grad([30.0, 0.0], above))
        assert np.all(np.isfinite(g)) and np.max(np.abs(g)) < 1.0, g


def test_bearing_change_does_not_jump_at_pi():
    """A UAV passing a node on its west side: the bearing crosses +-pi; J counts the small turn."""
    params = ModelParams(L=2)
    states = np.array([[100.0, 30.0, 150.0, 0.0, -np.pi / 2], [-400.0, 0.0, 150.0, 0.0, 0.0]])
    nodes = np.zeros((1, 3, 3))  # a node at the origin; UAV 0 flies south along x = 100
    inst = PlanningInstance(params, 0, states, np.array([160.0, 140.0]), np.zeros(2), nodes, np.zeros(1))
    controls = np.tile([30.0, 0.0, 0.0], (2, 2, 1))
    exact = score_plan(inst, controls).objective
    smooth = surrogate_J(NmpcOptions(nlp=NmpcNlp(eps=1e-9, eps_angle=1e-9, softening=0.0)), inst, controls)
    assert smooth == pytest.approx(exact, abs=1e-6)
    assert exact < 1.5, f"J = {exact:.3f}; a 2 pi jump would add kappa * 2 pi / S_1 = 3.9"
