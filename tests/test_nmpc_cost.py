"""The NLP objective against the exact J of the shared model."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from covert_nmpc.model import ControlGrid, ModelParams, PlanningInstance, score_plan
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import AbsMode, NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.warm_start import initial_vector, sign_parameters
from tests.factories import random_instance


def surrogate_J(options: NmpcOptions, instance: PlanningInstance, controls: np.ndarray, stagewise: bool = False) -> float:
    problem = build_problem(ProblemShape(instance.n_uavs, instance.n_nodes, instance.L), options, stagewise)
    values = instance_values(instance, with_signs=options.abs_mode is AbsMode.SIGN_FIX)
    if options.abs_mode is AbsMode.SIGN_FIX:
        values["sign"] = sign_parameters(instance, controls)
    f = ca.Function("f", [problem.w, problem.p], [problem.f])
    return -float(f(initial_vector(problem.variables, instance, controls), problem.parameters.pack(values)))


@pytest.mark.parametrize("stagewise", [False, True])
def test_smoothed_objective_tends_to_exact_J(stagewise):
    rng = np.random.default_rng(10)
    inst = random_instance(rng, 2, 3)
    grid = ControlGrid(inst.params)
    controls = rng.uniform(grid.lower, grid.upper, size=(2, inst.L, 3))
    exact = score_plan(inst, controls).objective
    n_terms = 2 * 3 * inst.L * 2
    w_max = float(np.max(inst.objective_weights))
    errors = []
    for eps in (1.0, 1e-2, 1e-4, 1e-6):
        err = surrogate_J(NmpcOptions(eps=eps), inst, controls, stagewise) - exact
        assert 0 <= err <= n_terms * w_max * eps + 1e-12, f"eps={eps}: surrogate - exact = {err:.3g}"
        errors.append(err)
    assert errors == sorted(errors, reverse=True)
    assert errors[-1] < 1e-6


def test_sign_fixed_objective_is_tight_at_its_guess():
    rng = np.random.default_rng(11)
    inst = random_instance(rng, 3, 2)
    grid = ControlGrid(inst.params)
    controls = rng.uniform(grid.lower, grid.upper, size=(3, inst.L, 3))
    value = surrogate_J(NmpcOptions(abs_mode=AbsMode.SIGN_FIX), inst, controls)
    assert value == pytest.approx(score_plan(inst, controls).objective, abs=1e-9)


def test_bearing_change_does_not_jump_at_pi():
    """A UAV passing a node on its west side: the bearing crosses +-pi; J counts the small turn."""
    params = ModelParams(L=2)
    states = np.array([[100.0, 30.0, 150.0, 0.0, -np.pi / 2], [-400.0, 0.0, 150.0, 0.0, 0.0]])
    nodes = np.zeros((1, 3, 3))  # a node at the origin; UAV 0 flies south along x = 100
    inst = PlanningInstance(params, 0, states, np.array([160.0, 140.0]), np.zeros(2), nodes, np.zeros(1))
    controls = np.tile([30.0, 0.0, 0.0], (2, 2, 1))
    exact = score_plan(inst, controls).objective
    smooth = surrogate_J(NmpcOptions(eps=1e-7), inst, controls)
    assert smooth == pytest.approx(exact, abs=1e-6)
    assert exact < 1.5, f"J = {exact:.3f}; a 2 pi jump would add kappa * 2 pi / S_1 = 3.9"
