"""The NLP's dynamics and constraints against the shared model (same inputs, tight tolerances)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from covert_nmpc.model import ControlGrid, ModelParams, constraint_margins, pair_list, step
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model import Constraint
from covert_nmpc.nmpc.constraints import GAP, constraint_bounds
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.variables import stage_symbols
from covert_nmpc.nmpc.variables import successor
from covert_nmpc.nmpc.warm_start import initial_vector
from tests.support.factories import random_instance


def random_controls(rng: np.random.Generator, instance) -> np.ndarray:
    grid = ControlGrid(instance.params)
    return rng.uniform(grid.lower, grid.upper, size=(instance.n_uavs, instance.L, 3))


@pytest.fixture(scope="module", params=[False, True], ids=["ipopt-layout", "stagewise"])
def problem(request):
    return build_problem(ProblemShape(3, 2, 3), NmpcOptions(), stagewise=request.param)


def evaluate(problem, instance, controls):
    w = initial_vector(problem.variables, instance, controls)
    p = problem.parameters.pack(instance_values(instance, with_signs=False))
    g = ca.Function("g", [problem.w, problem.p], [problem.g])(w, p)
    return np.asarray(g, dtype=float).reshape(-1), w, p


def rows_of(problem, g, kind):
    out, at = [], 0
    for grp in problem.groups:
        if grp.kind is kind:
            out.append((grp.l, g[at : at + grp.size]))
        at += grp.size
    return out


def test_casadi_step_equals_numpy_step():
    rng = np.random.default_rng(1)
    params = ModelParams()
    x, u = ca.SX.sym("x", 5), ca.SX.sym("u", 3)
    from covert_nmpc.model import step_casadi

    F = ca.Function("F", [x, u], [step_casadi(x, u, params.tau, params.g)])
    grid = ControlGrid(params)
    for _ in range(200):
        s = np.concatenate([rng.uniform(-500, 500, 2), rng.uniform(60, 240, 1), rng.uniform(-1, 1, 1), rng.uniform(-4, 4, 1)])
        c = rng.uniform(grid.lower, grid.upper)
        if rng.random() < 0.2:
            c[1:] = rng.choice([0.0, 1e-5, -1e-5], size=2)  # near the series branch of sinc
        np.testing.assert_allclose(np.asarray(F(s, c)).reshape(-1), step(s, c, params.tau, params.g), rtol=0, atol=1e-9)


def test_shooting_gaps_vanish_on_rollouts(problem):
    rng = np.random.default_rng(2)
    for _ in range(5):
        inst = random_instance(rng, 3, 2)
        g, _, _ = evaluate(problem, inst, random_controls(rng, inst))
        gaps = np.concatenate([rows for _, rows in rows_of(problem, g, GAP)])
        assert gaps.size == 3 * 3 * (5 + (2 if problem.variables.stagewise else 0))
        assert np.max(np.abs(gaps)) < 1e-9, f"largest shooting gap {np.max(np.abs(gaps)):.3g}"


def test_successor_is_the_shared_step(problem):
    rng = np.random.default_rng(3)
    inst = random_instance(rng, 3, 2)
    controls = random_controls(rng, inst)
    P = problem.parameters.symbols()
    # rebuild the symbols over the same vector to evaluate F(X[l], U[l]) directly
    S = stage_symbols(problem.variables, P)
    f = ca.Function("succ", [S.w, P.vector], [ca.vertcat(*successor(S, P, 1))])
    w = initial_vector(problem.variables, inst, controls)
    p = problem.parameters.pack(instance_values(inst, False))
    tracks = plan_tracks(inst, controls)
    np.testing.assert_allclose(np.asarray(f(w, p)).reshape(3, 5), tracks[:, 2, :], rtol=0, atol=1e-9)


def test_constraint_rows_are_scaled_model_margins(problem):
    """Every NLP row is a monotone rescaling of the shared model's margin (same sign, exact values)."""
    rng = np.random.default_rng(4)
    for _ in range(5):
        inst = random_instance(rng, 3, 2)
        controls = random_controls(rng, inst)
        g, _, _ = evaluate(problem, inst, controls)
        m = constraint_margins(plan_tracks(inst, controls), inst)
        for l, rows in rows_of(problem, g, Constraint.SNR):
            np.testing.assert_allclose(rows * 10 / math.log(10), m.snr[:, l - 1], rtol=0, atol=1e-9)
        D = inst.uav_margins
        radius = np.array([inst.params.S0 + D[h] + D[k] for h, k in pair_list(3)])
        for l, rows in rows_of(problem, g, Constraint.COLLISION):
            sep = m.collision[:, l - 1] + radius
            np.testing.assert_allclose(rows * radius**2, sep**2 - radius**2, rtol=1e-9, atol=1e-6)
        thr = inst.uav_S[:, None] + D[:, None] + inst.node_margins[None, :]
        ((_, rows),) = rows_of(problem, g, Constraint.AVG_DISTANCE)
        np.testing.assert_allclose(rows.reshape(3, 2) * thr, m.avg_distance, rtol=0, atol=1e-9)


def test_silent_node_slots_are_relaxed():
    params = ModelParams()
    inst = random_instance(np.random.default_rng(5), 2, 2, params)
    schedule = np.ones((2, params.L + 1))
    schedule[1, 2] = 0.0
    inst = inst.replace(schedule=schedule)
    problem = build_problem(ProblemShape(2, 2, params.L), NmpcOptions(), stagewise=False)
    lbg, ubg = constraint_bounds(list(problem.groups), inst, 1e-6)
    at = 0
    for grp in problem.groups:
        if grp.kind is Constraint.SNR:
            expected = [1e-6, -np.inf] if grp.l == 2 else [1e-6, 1e-6]
            assert list(lbg[at : at + 2]) == expected, f"SNR lower bounds at l={grp.l}"
        at += grp.size
    assert np.all(ubg[np.array([k for grp in problem.groups for k in [grp.kind is GAP] * grp.size])] == 0)


def test_variable_bounds_are_the_grid_hull_and_robust_altitude():
    params = ModelParams(theta_max=0.4, n_v=2)
    inst = random_instance(np.random.default_rng(6), 2, 1, params)
    problem = build_problem(ProblemShape(2, 1, params.L), NmpcOptions(), stagewise=False)
    V = problem.variables
    lbx, ubx = V.bounds(inst, 0.0)
    grid = ControlGrid(params)
    for l in range(params.L):
        at = V.u_offset(l)
        np.testing.assert_array_equal(lbx[at : at + 6], np.tile(grid.lower, 2))
        np.testing.assert_array_equal(ubx[at : at + 6], np.tile(grid.upper, 2))
    at = V.x_offset(1)
    assert lbx[at + 5 + 2] == params.Z_min + inst.uav_margins[1]
    assert ubx[at + 5 + 2] == params.Z_max - inst.uav_margins[1]
    assert (lbx[at + 3], ubx[at + 3]) == (-0.4, 0.4)
    assert lbx[at] == -np.inf and ubx[at + 4] == np.inf
