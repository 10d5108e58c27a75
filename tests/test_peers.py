"""The NMPC's NLP in do-mpc and rockit (comparisons.experiments.peers, optional extra ``peers``).

The one-slot cut of the NLP is tested without the extra (it is our own code); the peers
themselves only where do-mpc and rockit are installed (skipped otherwise, saying so).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from comparisons.experiments.paper_like import paper_like_instance
from comparisons.experiments.peers.dompc_peer import DoMpcPeer
from comparisons.experiments.peers.ours import OursSolver
from comparisons.experiments.peers.rockit_peer import Dynamics, RockitPeer
from comparisons.experiments.peers.stages import StageFunctions
from covert_nmpc.model import ControlGrid, ModelParams, score_plan
from covert_nmpc.nmpc import NmpcOptions
from covert_nmpc.nmpc.constraints import GAP, constraint_bounds
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import NmpcSolverOptions, ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.warm_start import fallback_start, initial_vector

SKIP_REASON = "the optional extra 'peers' is not installed (pip install '.[peers]')"


def start_instance(n: int, m: int, L: int, seed: int):
    """A paper-like planning step (the NMPC benchmark's instances)."""
    return paper_like_instance(np.random.default_rng([n, m, L, seed]), n, m, ModelParams(L=L))


def _silent(instance):
    """The instance with node 1 silent in slots 1 and 2 (rows without a bound)."""
    schedule = np.ones((instance.n_nodes, instance.L + 1))
    schedule[1, 1:3] = 0.0
    return instance.replace(schedule=schedule)


def _random_plan(instance, seed):
    grid = ControlGrid(instance.params)
    rng = np.random.default_rng(seed)
    return rng.uniform(grid.lower, grid.upper, size=(instance.n_uavs, instance.L, 3))


@pytest.mark.parametrize("instance", [start_instance(3, 2, 3, 0), _silent(start_instance(2, 3, 4, 1))], ids=["3x2 L=3", "2x3 L=4 silent"])
def test_slot_cut_is_our_nlp(instance):
    """Summed over the slots, the one-slot functions give our NLP's objective, its
    constraint rows (gaps aside) and their bounds, at any plan."""
    options = NmpcOptions()
    problem = build_problem(ProblemShape.of(instance), options, stagewise=False)
    ours = ca.Function("ours", [problem.w, problem.p], [problem.f, problem.g])
    p = problem.parameters.pack(instance_values(instance, False))
    keep = np.concatenate([[grp.kind is not GAP] * grp.size for grp in problem.groups])
    lbg, ubg = constraint_bounds(list(problem.groups), instance, options.nlp.backoff)
    sf = StageFunctions.of(instance, options)
    S = sf.slot_values(instance)
    L = instance.L
    for seed in range(3):
        plan = _random_plan(instance, seed)
        f, g = (np.asarray(v).ravel() for v in ours(initial_vector(problem.variables, instance, plan), p))
        U, X = sf.start(instance, plan)
        total = sum(float(sf.objective(X[l - 1], X[l], S[l - 1])) for l in range(1, L + 1))
        rows = [np.asarray(sf.rows(X[l], S[l - 1])).ravel() for l in range(1, L + 1)]
        sums = sum(np.asarray(sf.distances(X[l], S[l - 1])).ravel() for l in range(1, L + 1))
        rows.append(np.asarray(sf.horizon(sums, S[-1])).ravel())
        assert -total == pytest.approx(f[0], rel=1e-12)
        np.testing.assert_allclose(np.concatenate(rows), g[keep], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(sf.plan(U), np.clip(plan, ControlGrid(instance.params).lower, ControlGrid(instance.params).upper))
    lo = np.concatenate([sf.path_bounds(instance, l)[0] for l in range(1, L + 1)] + [sf.horizon_bounds(instance)[0]])
    hi = np.concatenate([sf.path_bounds(instance, l)[1] for l in range(1, L + 1)] + [sf.horizon_bounds(instance)[1]])
    np.testing.assert_array_equal(lo, lbg[keep])
    np.testing.assert_array_equal(hi, ubg[keep])
    assert np.isneginf(lo).any() == (instance.schedule is not None)


def test_first_step_safety_refused():
    instance = start_instance(3, 2, 3, 0).replace(first_step_safe=True)
    with pytest.raises(NotImplementedError, match="first-step safety"):
        StageFunctions.of(instance)


def _peer(kind, instance, options):
    if kind == "do-mpc":
        pytest.importorskip("do_mpc", reason=SKIP_REASON)
        return DoMpcPeer(instance, options)
    pytest.importorskip("rockit", reason=SKIP_REASON)
    fast = kind == "rockit + expand + simple bounds"
    return RockitPeer(instance, options, expand=fast, simple_bounds=fast)


PEERS = ["do-mpc", "rockit", "rockit + expand + simple bounds"]


@pytest.mark.parametrize("kind", PEERS)
@pytest.mark.parametrize("tol, rel", [(1e-4, 1e-4), (1e-8, 1e-8)], ids=["default tol", "tol 1e-8"])
def test_peer_plan_feasible_and_as_good_as_ours(kind, tol, rel):
    """From our cold start, each peer's plan passes our checker and its exact J is ours
    within a tolerance that shrinks with IPOPT's tol (the same NLP, the same local maximum)."""
    instance = _silent(start_instance(3, 2, 3, 0))
    options = NmpcOptions(solver=NmpcSolverOptions(tol=tol))
    start = fallback_start(instance).controls
    ours = score_plan(instance, OursSolver(instance, options).solve(instance, start).controls)
    result = _peer(kind, instance, options).solve(instance, start)
    assert result.converged, result.status
    theirs = score_plan(instance, result.controls)
    assert ours.feasible and theirs.feasible, theirs.violations
    assert theirs.objective == pytest.approx(ours.objective, rel=rel)
    assert theirs.objective != pytest.approx(score_plan(instance, start).objective, rel=1e-3)  # it did optimise


@pytest.mark.parametrize("kind", PEERS)
def test_peer_reuses_its_problem_across_instances(kind):
    """One peer of a shape solves other instances of the shape with their own numbers."""
    first, second = start_instance(3, 2, 3, 0), _silent(start_instance(3, 2, 3, 1))
    options = NmpcOptions(solver=NmpcSolverOptions(tol=1e-8))
    peer = _peer(kind, first, options)
    peer.solve(first, fallback_start(first).controls)
    start = fallback_start(second).controls
    ours = score_plan(second, OursSolver(second, options).solve(second, start).controls)
    theirs = score_plan(second, peer.solve(second, start).controls)
    assert theirs.feasible
    assert theirs.objective == pytest.approx(ours.objective, rel=1e-8)


def test_rockit_function_gives_the_solve_plan():
    pytest.importorskip("rockit", reason=SKIP_REASON)
    instance = start_instance(3, 2, 3, 0)
    peer = RockitPeer(instance, NmpcOptions(), expand=True)
    start = fallback_start(instance).controls
    solved = peer.solve(instance, start).controls
    controls, wall = peer.solve_function(instance, start)
    np.testing.assert_allclose(controls, solved, rtol=1e-9, atol=1e-9)
    assert wall > 0


def test_rockit_rk4_is_an_approximation_of_the_slot_map():
    """rockit's RK4 on (1) instead of the exact slot map: a plan close to ours, not ours;
    more steps per slot bring it closer."""
    pytest.importorskip("rockit", reason=SKIP_REASON)
    instance = start_instance(3, 2, 3, 0)
    options = NmpcOptions(solver=NmpcSolverOptions(tol=1e-8))
    start = fallback_start(instance).controls
    ours = score_plan(instance, OursSolver(instance, options).solve(instance, start).controls).objective
    gaps = []
    for steps in (1, 4):
        plan = RockitPeer(instance, options, expand=True, simple_bounds=True, dynamics=Dynamics.RK4, steps=steps).solve(instance, start).controls
        gaps.append(abs(score_plan(instance, plan).objective - ours) / ours)
    assert 1e-9 < gaps[0] < 1e-3
    assert gaps[1] < gaps[0]


def test_rockit_with_simple_bounds_follows_our_iterates():
    """With ``detect_simple_bounds`` rockit's IPOPT gets our variable bounds: the same
    iterations and plan as ours, also where its default (bounds as rows) ends elsewhere
    (this 3x2 L=10 instance: 19 iterations and J 12.85 against our 58 and 16.52)."""
    pytest.importorskip("rockit", reason=SKIP_REASON)
    instance = start_instance(3, 2, 10, 4)
    options = NmpcOptions()
    start = fallback_start(instance).controls
    ours = OursSolver(instance, options).solve(instance, start)
    rows = RockitPeer(instance, options, expand=True).solve(instance, start)
    bounds = RockitPeer(instance, options, expand=True, simple_bounds=True).solve(instance, start)
    assert bounds.iterations == ours.iterations
    j = [score_plan(instance, r.controls).objective for r in (ours, rows, bounds)]
    assert j[2] == pytest.approx(j[0], rel=1e-9)
    assert j[1] < 0.9 * j[0]
