"""Per-UAV candidates of the tree search, and the per-UAV model pieces they use."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.model import ControlGrid, constraint_margins, rollout, uav_objective
from covert_nmpc.model.constraints import (
    altitude_margin,
    avg_distance_margin,
    collision_clear,
    collision_margin,
    flight_path_margin,
    pair_list,
    snr_floor,
    snr_terms,
)
from covert_nmpc.model.disguise import track_distances
from covert_nmpc.model.plan import objective_shares, plan_tracks
from tests.support.factories import paper_params, random_instance
from tree_search.candidates import build_problem, grow_trees


@pytest.mark.parametrize("seed", range(6))
def test_per_uav_pieces_agree_with_constraint_margins(seed):
    rng = np.random.default_rng(seed)
    params = paper_params(theta_max=0.6) if seed % 2 else paper_params()
    inst = random_instance(rng, 3, 3, params, robust=True, planner=seed % 3)
    grid = ControlGrid(params)
    controls = grid.controls(rng.integers(0, grid.size, size=(5, 3, params.L)))  # 5 joint plans
    tracks = plan_tracks(inst, controls)  # (5, N, L+1, 5)
    ref = constraint_margins(tracks, inst)
    d_future = track_distances(tracks, inst.node_trajectories)[..., 1:]  # (5, N, M, L)
    F = 0.0
    for h in range(3):
        np.testing.assert_array_equal(altitude_margin(tracks[:, h, 1:, 2], inst, h), ref.altitude[:, h])
        np.testing.assert_allclose(avg_distance_margin(d_future[:, h], inst, h), ref.avg_distance[:, h], rtol=0, atol=1e-9)
        F = F + snr_terms(d_future[:, h], inst, h)
    np.testing.assert_allclose(10 * np.log10(F) - params.C_db, ref.snr_db, rtol=0, atol=1e-9)
    for k, (h, g) in enumerate(pair_list(3)):
        margin = collision_margin(tracks[:, h, 1:, :3], tracks[:, g, 1:, :3], inst, h, g)
        np.testing.assert_allclose(margin, ref.collision[:, k], rtol=0, atol=1e-9)
    fp = flight_path_margin(tracks[:, :, 1:, 3], inst)
    if params.theta_max is None:
        assert fp is None and ref.flight_path is None
    else:
        np.testing.assert_array_equal(fp, ref.flight_path)
    # the linear SNR floor is the dB check's boundary
    floor = snr_floor(inst)
    assert 10 * np.log10(floor) - params.C_db == pytest.approx(-1e-9, abs=1e-12)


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
        # shares accumulated along the tree equal the model's uav_objective bit for bit
        np.testing.assert_array_equal(leaves.raw_shares, uav_objective(ref[ok], inst.node_trajectories, params, 1.0))
        if h == 0:
            assert leaves.vertices_outside > 0 and leaves.codes.size < grid.size**params.L


def test_shares_and_terms_match_the_shared_scorer():
    rng = np.random.default_rng(7)
    inst = random_instance(rng, 3, 2, paper_params(L=2))
    problem = build_problem(inst, prefilter=False)
    rows = [rng.integers(0, u.size) for u in problem.uavs]
    codes = np.array([u.codes[r] for u, r in zip(problem.uavs, rows)])
    tracks = plan_tracks(inst, problem.controls(codes))
    shares = objective_shares(inst, tracks)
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
