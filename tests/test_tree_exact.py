"""tree-exact returns exactly what full enumeration returns: same J, same combination,
ties included (the first combination in the order of docs/model.md section 6)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covert_nmpc.model import ControlGrid, PlanningInstance, score_plan
from covert_nmpc.model.constraints import collision_margin
from tests.support.factories import paper_params, random_instance
from tree_search import solve_brute, solve_exact
from tree_search.brute import enumerate_all
from tree_search.candidates import PruneCounts, SearchProblem, UavCandidates, build_problem
from tree_search.exact import BranchAndBound, branch_and_bound


def mirror_instance(rng: np.random.Generator, n_uavs: int, params) -> PlanningInstance:
    """Nodes and UAVs on the x-axis, UAVs heading along it: mirrored sequences (phi -> -phi)
    give mirrored tracks and exactly equal shares, so J has exact ties."""
    M = int(rng.integers(1, 4))
    traj = np.zeros((M, params.L + 1, 3))
    traj[..., 0] = rng.uniform(-30, 30, size=(M, 1)) + rng.uniform(-5, 5) * np.arange(params.L + 1)
    xs = [-rng.uniform(200, 260), rng.uniform(200, 260), -rng.uniform(330, 360)][:n_uavs]
    states = np.array([[x, 0.0, rng.uniform(110, 190), 0.0, 0.0] for x in xs])
    margins = np.zeros(n_uavs)
    margins[1:] = rng.uniform(0, 10, n_uavs - 1)
    S = np.array([160.0, 140.0, 120.0][:n_uavs])
    return PlanningInstance(params, 0, states, S, margins, traj, rng.uniform(0, 10, M))


def case(k: int) -> PlanningInstance:
    """Instance number k of the comparison set (deterministic)."""
    rng = np.random.default_rng(1000 + k)
    family = k % 10
    if k < 150:  # N = 2, L = 2: quick to enumerate (6561 combinations)
        n, params = 2, paper_params(L=2)
    elif k < 200:  # N = 3, L = 2 (531,441 combinations)
        n, params = 3, paper_params(L=2)
    else:  # N = 2 with the paper's horizon L = 3 (531,441 combinations)
        n, params = 2, paper_params(L=3)
    M = 1 + k % 4
    robust = k % 3 != 0
    if family == 0:  # exact ties from symmetry
        return mirror_instance(rng, n, params)
    inst = {
        1: lambda: random_instance(rng, n, M, params, robust, radius=(160.0, 260.0)),
        2: lambda: random_instance(rng, n, M, params, robust, radius=(300.0, 380.0)),  # near the SNR limit
        3: lambda: random_instance(rng, n, M, params, robust, radius=(120.0, 200.0)),  # average distance binds
        4: lambda: random_instance(rng, n, M, params.__class__(**{**params.to_dict(), "theta_max": 0.4}), robust),
    }.get(family, lambda: random_instance(rng, n, M, params, robust, radius=(180.0, 330.0)))()
    if family in (5, 6):  # UAVs close together: many colliding pairs
        states = inst.uav_states.copy()
        states[1:, :2] = states[0, :2] + rng.uniform(-110, 110, size=(n - 1, 2))
        inst = inst.replace(uav_states=states)
    if family == 7:  # zero objective weights: every feasible combination ties at J = 0
        inst = inst.replace(weights=np.zeros(n))
    if family == 8:  # one UAV without weight: ties among its sequences
        w = 1.0 / inst.uav_S
        w[k % n] = 0.0
        inst = inst.replace(weights=w)
    return inst


CASES = range(220)


@pytest.mark.parametrize("k", CASES)
def test_exact_equals_enumeration(k):
    inst = case(k)
    ref = enumerate_all(inst)
    got = branch_and_bound(build_problem(inst))
    assert got.complete
    if ref.codes is None:
        assert got.codes is None
    else:
        assert got.codes is not None, f"enumeration found J = {ref.objective}, branch and bound nothing"
        assert got.objective == ref.objective, f"J {got.objective!r} != {ref.objective!r}"
        np.testing.assert_array_equal(got.codes, ref.codes)


def test_the_case_set_covers_ties_and_infeasible_steps():
    infeasible = ties = 0
    for k in CASES:
        inst = case(k)
        if inst.params.L != 2 or inst.n_uavs != 2:
            continue
        ref = enumerate_all(inst)
        if ref.codes is None:
            infeasible += 1
            continue
        problem = build_problem(inst)
        if any(np.any(u.shares[1:] == u.shares[:-1]) for u in problem.uavs):
            ties += 1
    assert infeasible >= 10 and ties >= 20, (infeasible, ties)


def test_zero_weights_give_the_first_feasible_combination():
    """With J = 0 everywhere the tie rule alone decides: the first feasible combination."""
    rng = np.random.default_rng(5)
    params = paper_params(L=2)
    inst = random_instance(rng, 2, 2, params, robust=True, radius=(250.0, 330.0)).replace(weights=np.zeros(2))
    grid = ControlGrid(params)
    seqs = grid.sequences()
    first = None
    for c0 in range(len(seqs)):
        for c1 in range(len(seqs)):
            if score_plan(inst, grid.controls(np.stack([seqs[c0], seqs[c1]]))).feasible:
                first = (c0, c1)
                break
        if first:
            break
    assert first is not None
    got = branch_and_bound(build_problem(inst))
    assert tuple(got.codes) == first and got.objective == 0.0


@pytest.mark.parametrize("k", [0, 10, 21, 35, 152, 163])
def test_backends_agree_through_the_planner_protocol(k):
    inst = case(k)
    exact, brute = solve_exact(inst), solve_brute(inst)
    assert exact.status == brute.status
    assert exact.objective == brute.objective
    np.testing.assert_array_equal(exact.sequences, brute.sequences)
    if exact.status.ok:
        assert exact.status.value == "optimal" and not exact.fallback
        assert score_plan(inst, exact.controls).feasible


# -- synthetic problems: J ties with different per-UAV splits -----------------
# Real instances rarely tie with different splits (s_a + s_b == s_c + s_d, s_a != s_c),
# which is where a wrong tie rule or a non-strict prune would show. Small integer
# shares make such ties common; codes are shuffled so code order differs from share order.


def synthetic_problem(rng: np.random.Generator, n: int, sizes: list[int], q: int):
    params = paper_params(L=2)
    inst = random_instance(rng, n, 1, params, robust=True)
    grid = ControlGrid(params)
    uavs = []
    for h, size in enumerate(sizes):
        codes = rng.choice(grid.size**params.L, size=size, replace=False).astype(np.int64)
        shares = rng.integers(0, 4, size=size).astype(float)
        centre = np.array([0.0, 0.0, 150.0]) + 60.0 * h
        positions = centre + rng.uniform(-80, 80, size=(size, params.L, 3))
        snr = rng.uniform(0.0, 2.5, size=(size, q))
        order = np.lexsort((codes, -shares))
        counts = PruneCounts(size, 0, size, size, size)
        uavs.append(UavCandidates(h, codes[order], positions[order], shares[order], snr[order], counts))
    active = np.zeros((q, 2), dtype=np.int64)
    return SearchProblem(inst, grid, tuple(uavs), active, np.full(q, float(n)), 1e-9)


def reference_search(problem):
    """Every combination of the synthetic candidates, summed in order h = 0..N-1."""
    best = (-np.inf, None)
    for rows in itertools.product(*(range(u.size) for u in problem.uavs)):
        us = problem.uavs
        ok = all(
            np.all(collision_margin(us[h].positions[rows[h]], us[g].positions[rows[g]], problem.instance, h, g) >= -problem.tol)
            for h in range(len(us))
            for g in range(h + 1, len(us))
        )
        J, F = us[0].shares[rows[0]], us[0].snr[rows[0]]
        for u, r in zip(us[1:], rows[1:]):
            J, F = J + u.shares[r], F + u.snr[r]
        if not ok or not np.all(F >= problem.floor):
            continue
        codes = tuple(int(u.codes[r]) for u, r in zip(us, rows))
        if J > best[0] or (J == best[0] and codes < best[1]):
            best = (J, codes)
    return best


@settings(max_examples=120, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 3), q=st.integers(0, 3), data=st.data())
def test_ties_with_different_splits_on_synthetic_problems(seed, n, q, data):
    sizes = data.draw(st.lists(st.integers(1, 12), min_size=n, max_size=n))
    problem = synthetic_problem(np.random.default_rng(seed), n, sizes, q)
    J, codes = reference_search(problem)
    got = BranchAndBound(problem, share_bounds_after=0).run()  # every bound from the first node
    assert got.complete
    if codes is None:
        assert got.codes is None
    else:
        assert got.objective == J and tuple(got.codes) == codes


def tight_case(k: int) -> PlanningInstance:
    """Coverage near the link limit, UAVs close together: instances where the bounds
    decide (N = 2 with L = 3, N = 3 with L = 2, so enumeration stays affordable)."""
    from comparisons.experiments.paper_like import paper_like_instance

    n, L = (2, 3) if k % 2 else (3, 2)
    rng = np.random.default_rng([77, k])
    return paper_like_instance(rng, n, 2 + k % 3, paper_params(L=L), radius=(270.0, 330.0), arc=0.45 * n, spread=70.0)


@pytest.mark.parametrize("aggregate", [False, True])
@pytest.mark.parametrize("k", range(16))
def test_exact_equals_enumeration_where_the_bounds_decide(k, aggregate):
    inst = tight_case(k)
    ref = enumerate_all(inst)
    search = BranchAndBound(build_problem(inst, aggregate=aggregate), share_bounds_after=0)
    got = search.run()
    assert got.complete
    assert (got.codes is None) == (ref.codes is None)
    if ref.codes is not None:
        assert got.objective == ref.objective
        np.testing.assert_array_equal(got.codes, ref.codes)


def test_exact_equals_the_kept_full_enumeration_at_n3_l3():
    """Tight N = 3, L = 3 steps (3.9e8 combinations): the answers of full enumeration are
    kept in a file (``python -m comparisons.benchmarks.bench_tree --reference`` recomputes them,
    minutes each); here the last-pair bound is what proves the optimum."""
    import json

    from comparisons.experiments.paper_like import REFERENCE, REFERENCE_NAMES, TIGHT_DIR

    kept = json.loads(REFERENCE.read_text())
    assert set(kept) == set(REFERENCE_NAMES)
    for name, ref in kept.items():
        got = branch_and_bound(build_problem(PlanningInstance.load(TIGHT_DIR / f"{name}.json")))
        assert got.complete, name
        assert [int(c) for c in got.codes] == ref["codes"], name
        assert got.objective == pytest.approx(ref["objective"], rel=1e-13), name


@pytest.mark.parametrize("variant", ["one_uav", "all_silent", "partly_silent"])
def test_edge_cases_equal_enumeration(variant):
    rng = np.random.default_rng(9)
    if variant == "one_uav":
        inst = random_instance(rng, 1, 3, paper_params(), robust=False, radius=(250.0, 330.0))
    else:
        inst = random_instance(rng, 2, 2, paper_params(L=2), robust=True, radius=(300.0, 420.0))
        schedule = np.zeros((2, 3)) if variant == "all_silent" else np.array([[1, 0, 1], [1, 1, 0]])
        inst = inst.replace(schedule=schedule)
    ref = enumerate_all(inst)
    got = branch_and_bound(build_problem(inst))
    assert got.complete and (got.codes is None) == (ref.codes is None)
    if ref.codes is not None:
        assert got.objective == ref.objective
        np.testing.assert_array_equal(got.codes, ref.codes)
    if variant == "all_silent":
        assert ref.codes is not None  # no SNR constraint left


@pytest.mark.parametrize("k", [1, 15, 32, 146, 170, 190, "tight6", "tight13"])
def test_first_step_safety_is_respected_exactly(k):
    """The shared checker's optional first-step safety (the planner's first command safe
    against every grid command of the others); in these steps it changes the answer."""
    base = tight_case(int(k[5:])) if isinstance(k, str) else case(k)
    inst = base.replace(first_step_safe=True)
    ref = enumerate_all(inst)
    got = branch_and_bound(build_problem(inst))
    assert (got.codes is None) == (ref.codes is None)
    if ref.codes is not None:
        assert got.objective == ref.objective
        np.testing.assert_array_equal(got.codes, ref.codes)
    result = solve_exact(inst)
    if result.status.ok:
        assert score_plan(inst, result.controls).feasible
