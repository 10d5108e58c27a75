"""Per-UAV candidates of the tree search, and the per-UAV model pieces they use."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.model import ControlGrid, constraint_margins, rollout, uav_objective
from covert_nmpc.model.constraints import altitude_margin, collision_clear, collision_margin, flight_path_margin
from covert_nmpc.model.specs import Leaves, Scope, TrackView, active_constraints, pair_list
from covert_nmpc.model.disguise import track_distances
from covert_nmpc.model.plan import objective_shares, plan_tracks
from tests.support.factories import paper_params, random_instance
from tree_search.candidates import build_problem, grow_trees


@pytest.mark.parametrize("seed", range(6))
def test_tree_hooks_of_every_spec_decide_as_the_shared_checker(seed):
    """Guards that the tree search prunes exactly what the shared checker refuses: for
    every registered constraint, its vertex test on one UAV's state at depth l, its leaf
    test on one UAV's track and its pair test agree with the checker's margins of that
    UAV (pair) at l on random joint plans. (The checker's margins themselves are pinned
    against hand-computed values in tests/test_model_constraints.py.)"""
    rng = np.random.default_rng(seed)
    params = paper_params(theta_max=0.3) if seed % 2 else paper_params()
    inst = random_instance(rng, 3, 3, params, robust=True, planner=seed % 3).replace(first_step_safe=seed % 3 == 0)
    grid = ControlGrid(params)
    controls = grid.controls(rng.integers(0, grid.size, size=(40, 3, params.L)))  # 40 joint plans
    tracks = plan_tracks(inst, controls)  # (40, N, L+1, 5)
    margins = constraint_margins(tracks, inst)
    view = TrackView(tracks, inst)
    tol = 1e-9
    seen = set()
    for spec in active_constraints(inst):
        m = margins[spec]
        rows = spec.row_uavs(inst)
        for h in range(3):
            owner = np.full(40, h)
            for l in range(1, params.L + 1):
                got = spec.vertex_ok(tracks[:, h, l], owner, l, inst, tol)
                if got is None:
                    continue
                seen.add(spec.scope)
                if spec.scope is Scope.PLANNER:  # the planner's first position only
                    want = np.all(m[..., 0] >= -tol, axis=-1) if (h == inst.planner and l == 1) else np.ones(40, bool)
                else:
                    want = np.all(m[:, rows == h, l - 1] >= -tol, axis=-1)
                np.testing.assert_array_equal(got, want, err_msg=f"{spec.name} h={h} l={l}")
            got = spec.leaf_ok(Leaves(tracks[:, h, 1:, :3], view.d_future[:, h], h), inst, tol)
            if got is not None:
                seen.add("leaf")
                np.testing.assert_array_equal(got, np.all(m[:, rows == h] >= -tol, axis=(-2, -1)), err_msg=spec.name)
        if spec.scope is Scope.PER_PAIR:
            for k, (h, g) in enumerate(pair_list(3)):
                table = spec.clear(tracks[:, h, 1:, :3], tracks[:, g, 1:, :3], inst, h, g, tol)
                np.testing.assert_array_equal(np.diag(table), np.all(m[:, k] >= -tol, axis=-1))
        if spec.scope is Scope.UAV_SUM:  # the per-UAV terms summed in order h = 0..N-1 give the checker's margins
            terms = spec.terms(Leaves(tracks[:, :, 1:, :3], view.d_future, np.arange(3)), inst)
            np.testing.assert_array_equal(spec.sum_margins(terms[:, 0] + terms[:, 1] + terms[:, 2], inst), m)
            floor = spec.floor(inst, tol)
            assert spec.sum_margins(np.full(m.shape[1:], floor), inst)[spec.columns(inst)[:, 0], spec.columns(inst)[:, 1]] == pytest.approx(-tol, abs=1e-12)
    assert Scope.PER_UAV in seen and "leaf" in seen
    if inst.first_step_safe:
        assert Scope.PLANNER in seen


@pytest.mark.parametrize("seed", range(4))
def test_tree_growth_matches_rollout_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    params = paper_params(L=3, theta_max=0.8) if seed % 2 else paper_params(L=2)
    inst = random_instance(rng, 2, 2, params)
    # put UAV 0 near the floor so that the altitude band removes subtrees
    states = inst.uav_states.copy()
    states[0, 2], states[0, 3] = params.Z_min + 35.0, -0.3
    inst = inst.replace(uav_states=states)
    grid = ControlGrid(params)
    all_tracks = [rollout(inst.uav_states[h], grid.controls(grid.sequences()), params.tau, params.g) for h in range(2)]
    for h, leaves in enumerate(grow_trees(inst, grid)):
        ref = all_tracks[h]
        ok = np.all(altitude_margin(ref[:, 1:, 2], inst, h) >= -1e-9, axis=-1)
        fp = flight_path_margin(ref[:, 1:, 3], inst)
        if fp is not None:
            ok &= np.all(fp >= -1e-9, axis=-1)
        np.testing.assert_array_equal(leaves.codes, np.nonzero(ok)[0])
        np.testing.assert_array_equal(leaves.positions, ref[ok][:, 1:, :3])
        np.testing.assert_array_equal(leaves.d_future, track_distances(ref[ok], inst.node_trajectories)[..., 1:])
        # shares accumulated along the tree equal the model's uav_objective bit for bit: both
        # go through specs.objective.extend, so this guards the tree's parent indexing and
        # path walk (uav_objective is checked against an independent J in test_model_disguise)
        np.testing.assert_array_equal(leaves.raw_shares[0], uav_objective(ref[ok], inst.node_trajectories, params, 1.0))
        if h == 0:
            assert leaves.vertices_outside > 0 and leaves.codes.size < grid.size**params.L


def test_shares_and_terms_match_the_shared_scorer():
    """Guards the tree's bookkeeping (parents, path walk, sorting, weights): both sum
    through specs.objective, so a leaf's share must equal the scorer's for its codes.
    (J itself is checked against an independent reference in tests/test_model_disguise.py.)"""
    rng = np.random.default_rng(7)
    inst = random_instance(rng, 3, 2, paper_params(L=2))
    problem = build_problem(inst, prefilter=False)
    rows = [rng.integers(0, u.size) for u in problem.uavs]
    codes = np.array([u.codes[r] for u, r in zip(problem.uavs, rows)])
    tracks = plan_tracks(inst, problem.controls(codes))
    shares = objective_shares(inst, tracks, problem.controls(codes))
    np.testing.assert_array_equal(shares, [u.shares[r] for u, r in zip(problem.uavs, rows)])
    np.testing.assert_array_equal(tracks[:, 1:, :3], np.array([u.positions[r] for u, r in zip(problem.uavs, rows)]))
    for u in problem.uavs:  # sorted by share descending, ties by code ascending
        assert np.all(np.diff(u.shares) <= 0)


def test_silent_slots_impose_no_snr_constraint():
    rng = np.random.default_rng(3)
    inst = random_instance(rng, 2, 2, paper_params(L=2))
    schedule = np.ones((2, 3))
    schedule[0, 1:] = 0.0  # node 0 silent over the horizon
    schedule[1, 2] = 0.0  # node 1 silent at l = 2
    problem = build_problem(inst.replace(schedule=schedule))
    np.testing.assert_array_equal(problem.active, [[1, 0]])
    assert all(u.snr.shape[1] == 1 for u in problem.uavs)


def test_prune_counts_are_consistent():
    rng = np.random.default_rng(11)
    inst = random_instance(rng, 2, 3, paper_params(), robust=True, radius=(150.0, 260.0))
    for u in build_problem(inst).uavs:
        c = u.counts
        assert c.sequences == 729
        assert c.sequences >= c.after_altitude >= c.after_avg_distance >= c.after_snr == u.size


@pytest.mark.parametrize("seed", range(5))
def test_collision_clear_equals_the_direct_check(seed):
    rng = np.random.default_rng(seed)
    inst = random_instance(rng, 3, 1, paper_params(), robust=True)
    a = rng.uniform(-150, 150, size=(60, 3, 3)) + [0, 0, 150]
    b = rng.uniform(-150, 150, size=(45, 3, 3)) + [40, 0, 150]
    limit = inst.params.S0 + inst.uav_margins[1] + inst.uav_margins[2]
    # put some pairs exactly on the boundary (and a hair inside/outside) at one slot
    for k, offset in enumerate((0.0, 1e-12, -1e-12, 1e-9, -1e-9)):
        direction = np.array([0.6, 0.8, 0.0])
        b[k, 1] = a[k, 1] + (limit - 1e-9 + offset) * direction
    ref = np.all(collision_margin(a[:, None], b[None, :], inst, 1, 2) >= -1e-9, axis=-1)
    got = collision_clear(a, b, inst, 1, 2)
    assert 0.0 < ref.mean() < 1.0
    np.testing.assert_array_equal(got, ref)
