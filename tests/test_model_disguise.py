"""Disguise metric (10) and objective (13) against hand computations.

The reference J here is written with plain Python loops and ``math.atan2`` from the
definition in docs/model.md section 4, independently of the vectorised model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covert_nmpc.model import ModelParams, bearings, disguise_terms, objective, score_plan, uav_objective, wrap_angle
from covert_nmpc.model.plan import objective_shares, plan_tracks
from tests.support.factories import random_instance

KAPPA = 100.0


def reference_terms(uav_track: np.ndarray, node_track: np.ndarray, kappa: float) -> np.ndarray:
    """g_j(l) of one UAV, by loops: (M, T-1)."""
    M, T = node_track.shape[0], node_track.shape[1]
    out = np.zeros((M, T - 1))
    for j in range(M):
        for l in range(1, T):
            def bearing_and_distance(t: int) -> tuple[float, float]:
                dx = node_track[j, t, 0] - uav_track[t, 0]
                dy = node_track[j, t, 1] - uav_track[t, 1]
                dz = node_track[j, t, 2] - uav_track[t, 2]
                return math.atan2(dy, dx), math.sqrt(dx * dx + dy * dy + dz * dz)

            g0, d0 = bearing_and_distance(l - 1)
            g1, d1 = bearing_and_distance(l)
            dgamma = g1 - g0
            while dgamma > math.pi:
                dgamma -= 2 * math.pi
            while dgamma <= -math.pi:
                dgamma += 2 * math.pi
            out[j, l - 1] = kappa * abs(dgamma) + abs(d1 - d0)
    return out


def reference_J(tracks: np.ndarray, node_track: np.ndarray, weights: np.ndarray, kappa: float, fading: float) -> float:
    total = 0.0
    for h in range(tracks.shape[0]):
        g = reference_terms(tracks[h], node_track, kappa)
        for l in range(g.shape[1]):
            total += weights[h] * fading ** (l + 1) * float(np.sum(g[:, l]))
    return total


# -- wrap_angle -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "angle,expected",
    [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi, math.pi), (-3 * math.pi, math.pi),
     (2 * math.pi, 0.0), (1.5 * math.pi, -0.5 * math.pi), (-1.5 * math.pi, 0.5 * math.pi), (7.0, 7.0 - 2 * math.pi)],
)
def test_wrap_angle_values(angle: float, expected: float) -> None:
    got = float(wrap_angle(angle))
    assert got == pytest.approx(expected, abs=1e-12), f"wrap({angle}) = {got}, expected {expected}"


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e4, 1e4))
def test_wrap_angle_range_and_congruence(angle: float) -> None:
    w = float(wrap_angle(angle))
    assert -math.pi < w <= math.pi, f"wrap({angle!r}) = {w!r} outside (-pi, pi]"
    turns = (angle - w) / (2 * math.pi)
    assert abs(turns - round(turns)) < 1e-9, f"wrap({angle}) = {w} is not congruent mod 2 pi"


def test_wrap_angle_near_minus_pi() -> None:
    for angle in (-math.pi - 1e-15, -math.pi + 1e-15, math.pi + 1e-15, np.nextafter(-math.pi, 0.0)):
        w = float(wrap_angle(angle))
        assert -math.pi < w <= math.pi, f"wrap({angle!r}) = {w!r}"


def test_wrap_angle_array_shape() -> None:
    a = np.linspace(-10, 10, 12).reshape(3, 4)
    assert wrap_angle(a).shape == (3, 4)


# -- bearings and the metric (10) -------------------------------------------------------
def test_bearing_convention_counter_clockwise_from_x() -> None:
    uav = np.array([[0.0, 0.0, 100.0]])
    nodes = np.array([[[100.0, 0.0, 0.0]], [[0.0, 100.0, 0.0]], [[-100.0, 0.0, 0.0]], [[0.0, -100.0, 0.0]]])
    got = bearings(uav, nodes)[:, 0]
    np.testing.assert_allclose(got, [0.0, math.pi / 2, math.pi, -math.pi / 2], atol=1e-15)


def test_bearing_crossing_pi_counts_the_small_difference() -> None:
    uav = np.array([[0.0, 0.0, 100.0], [0.0, 0.0, 100.0]])
    node = np.array([[[-100.0, 10.0, 0.0], [-100.0, -10.0, 0.0]]])  # crosses the -x axis
    g = disguise_terms(uav, node, KAPPA)
    expected = KAPPA * 2 * math.atan(0.1)  # 0.1993 rad, not 2 pi - 0.1993
    assert g.shape == (1, 1)
    assert g[0, 0] == pytest.approx(expected, rel=1e-12), f"g = {g[0, 0]}, expected {expected} (no 2 pi jump)"
    # and the reverse direction, and the UAV moving instead of the node
    g_rev = disguise_terms(uav, node[:, ::-1], KAPPA)
    assert g_rev[0, 0] == pytest.approx(expected, rel=1e-12)
    moving_uav = np.array([[100.0, -10.0, 100.0], [100.0, 10.0, 100.0]])
    still_node = np.zeros((1, 2, 3))
    assert disguise_terms(moving_uav, still_node, KAPPA)[0, 0] == pytest.approx(expected, rel=1e-12)


def test_metric_quarter_turns_at_constant_distance() -> None:
    uav = np.tile([0.0, 0.0, 100.0], (5, 1))
    node = np.array([[[100, 0, 0], [0, 100, 0], [-100, 0, 0], [0, -100, 0], [100, 0, 0]]], dtype=float)
    g = disguise_terms(uav, node, KAPPA)
    np.testing.assert_allclose(g, np.full((1, 4), KAPPA * math.pi / 2), rtol=1e-12)


def test_metric_radial_motion_counts_distance_only() -> None:
    h = 120.0
    uav = np.tile([0.0, 0.0, h], (3, 1))
    node = np.array([[[50, 0, 0], [80, 0, 0], [20, 0, 0]]], dtype=float)
    g = disguise_terms(uav, node, KAPPA)
    d = [math.hypot(x, h) for x in (50.0, 80.0, 20.0)]
    np.testing.assert_allclose(g[0], [abs(d[1] - d[0]), abs(d[2] - d[1])], rtol=1e-12)


def test_metric_mixed_hand_value() -> None:
    # UAV (0,0,60) -> (30,0,60); node (100,100,0) -> (100,130,0)
    uav = np.array([[0.0, 0.0, 60.0], [30.0, 0.0, 60.0]])
    node = np.array([[[100.0, 100.0, 0.0], [100.0, 130.0, 0.0]]])
    gamma0, gamma1 = math.pi / 4, math.atan2(130.0, 70.0)
    d0, d1 = math.sqrt(100**2 + 100**2 + 60**2), math.sqrt(70**2 + 130**2 + 60**2)
    expected = KAPPA * abs(gamma1 - gamma0) + abs(d1 - d0)
    assert disguise_terms(uav, node, KAPPA)[0, 0] == pytest.approx(expected, rel=1e-12)


def test_metric_matches_loop_reference_on_random_tracks() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        uav = rng.uniform(-400, 400, (5, 3))
        node = np.concatenate([rng.uniform(-400, 400, (3, 5, 2)), np.zeros((3, 5, 1))], axis=-1)
        np.testing.assert_allclose(disguise_terms(uav, node, 37.0), reference_terms(uav, node, 37.0), rtol=1e-10)


def test_disguise_terms_batch() -> None:
    rng = np.random.default_rng(6)
    uav = rng.uniform(-400, 400, (4, 2, 5, 3))
    node = np.concatenate([rng.uniform(-400, 400, (3, 5, 2)), np.zeros((3, 5, 1))], axis=-1)
    got = disguise_terms(uav, node, KAPPA)
    assert got.shape == (4, 2, 3, 4)
    np.testing.assert_allclose(got[2, 1], reference_terms(uav[2, 1], node, KAPPA), rtol=1e-10)


# -- the objective (13) -----------------------------------------------------------------
def test_uav_objective_weight_and_fading() -> None:
    uav = np.tile([0.0, 0.0, 100.0], (4, 1))
    node = np.array([[[100, 0, 0], [0, 100, 0], [-100, 0, 0], [0, -100, 0]]], dtype=float)
    per_slot = KAPPA * math.pi / 2
    p = ModelParams(fading=0.5)
    got = float(uav_objective(uav, node, p, weight=1 / 160))
    expected = per_slot / 160 * (0.5 + 0.25 + 0.125)
    assert got == pytest.approx(expected, rel=1e-12), f"J share {got}, expected {expected}"
    assert float(uav_objective(uav, node, ModelParams(), weight=2.0)) == pytest.approx(2 * 3 * per_slot, rel=1e-12)


def test_objective_is_sum_of_shares() -> None:
    rng = np.random.default_rng(8)
    p = ModelParams(fading=0.8)
    tracks = rng.uniform(-300, 300, (3, p.L + 1, 5))
    node = np.concatenate([rng.uniform(-300, 300, (2, p.L + 1, 2)), np.zeros((2, p.L + 1, 1))], axis=-1)
    w = np.array([1 / 160, 1 / 140, 1 / 120])
    shares = [float(uav_objective(tracks[h], node, p, w[h])) for h in range(3)]
    assert objective(tracks, node, p, w) == pytest.approx(math.fsum(shares), rel=1e-12)
    assert objective(tracks, node, p, w) == pytest.approx(reference_J(tracks, node, w, p.kappa, p.fading), rel=1e-10)


@pytest.mark.parametrize("fading", [1.0, 0.7])
def test_score_plan_objective_equals_reference_with_1_over_S(fading: float) -> None:
    rng = np.random.default_rng(9)
    p = ModelParams(fading=fading)
    for _ in range(10):
        inst = random_instance(rng, n_uavs=3, n_nodes=2, params=p)
        controls = np.stack([rng.uniform([10, -1, -0.5], [30, 1, 0.5], (p.L, 3)) for _ in range(3)])
        score = score_plan(inst, controls)
        ref = reference_J(score.tracks, inst.node_trajectories, 1.0 / inst.uav_S, p.kappa, fading)
        assert score.objective == pytest.approx(ref, rel=1e-10), f"J = {score.objective}, loop reference {ref}"
        np.testing.assert_allclose(score.shares, objective_shares(inst, score.tracks, controls), rtol=0)
        assert score.objective == pytest.approx(float(np.sum(score.shares)), rel=1e-13)
        for h in range(3):
            share = reference_J(score.tracks[h : h + 1], inst.node_trajectories, [1.0 / inst.uav_S[h]], p.kappa, fading)
            assert score.shares[h] == pytest.approx(share, rel=1e-10)


def test_explicit_weights_replace_1_over_S() -> None:
    rng = np.random.default_rng(10)
    inst = random_instance(rng, n_uavs=2, n_nodes=2)
    weighted = inst.replace(weights=np.array([1.0, 0.0]))
    controls = np.tile([30.0, 0.0, 0.2], (2, inst.L, 1))
    tracks = plan_tracks(inst, controls)
    ref = reference_J(tracks, inst.node_trajectories, [1.0, 0.0], inst.params.kappa, 1.0)
    assert score_plan(weighted, controls).objective == pytest.approx(ref, rel=1e-10)
    unweighted = score_plan(inst, controls)
    assert unweighted.shares[0] == pytest.approx(score_plan(weighted, controls).shares[0] / inst.uav_S[0], rel=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rot=st.floats(-math.pi, math.pi))
def test_objective_invariant_under_rotation_of_the_scene(seed: int, rot: float) -> None:
    """Rotating the whole scene about the z axis changes every bearing by the same
    angle, so (10) and J do not change; this catches wrap-around errors."""
    rng = np.random.default_rng(seed)
    tracks = np.concatenate([rng.uniform(-300, 300, (2, 4, 2)), rng.uniform(60, 240, (2, 4, 1))], axis=-1)
    node = np.concatenate([rng.uniform(-300, 300, (2, 4, 2)), np.zeros((2, 4, 1))], axis=-1)
    c, s = math.cos(rot), math.sin(rot)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    p = ModelParams()
    w = np.array([1 / 160, 1 / 140])
    J0 = objective(tracks, node, p, w)
    J1 = objective(tracks @ R.T, node @ R.T, p, w)
    assert J1 == pytest.approx(J0, rel=1e-9, abs=1e-9), f"J changed under rotation {rot}: {J0} -> {J1}"
