"""Constraints (2), (7), (8), (12) and the robust (17)-(20) as margins.

Hand-computed margins on small configurations, then the robust forms against a
brute-force worst case: true configurations are sampled inside the error bounds
(UAV positions in 3-D balls of radius D_h, node positions in 2-D disks of radius
E_j, the planner's own D_i = 0) and the nominal margins of every true configuration
are compared with the robust margins of the estimate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covert_nmpc.model import (
    Constraint,
    ControlGrid,
    ModelParams,
    PlanningInstance,
    ViolationWeights,
    constraint_margins,
    pair_list,
    score_plan,
)
from covert_nmpc.model.plan import plan_tracks
from tests.support.factories import hand_instance, random_instance, stationary_nodes

P = ModelParams()  # Z in [60, 240], S0 = 100, C = 5 dB, link gain 80 dB, L = 3
G_LINK = 1e8


def db(x: float) -> float:
    return 10.0 * math.log10(x)


def hand_tracks(positions) -> np.ndarray:
    """(N, L+1, 5) tracks from positions (N, L+1, 3), angles 0."""
    pos = np.asarray(positions, dtype=float)
    return np.concatenate([pos, np.zeros(pos.shape[:-1] + (2,))], axis=-1)


# UAV 0 straight above the node, then too low, then too high; UAV 1 nearby.
POS_A = [
    [[0, 0, 150], [0, 0, 100], [0, 0, 50], [0, 0, 250]],
    [[200, 0, 120], [160, 0, 120], [60, 0, 130], [0, 30, 210]],
]


def setup_a(uav_margins=(0.0, 0.0), node_margin=0.0, **extra) -> tuple[PlanningInstance, np.ndarray]:
    tracks = hand_tracks(POS_A)
    inst = hand_instance(P, tracks[:, 0], stationary_nodes(P, [[0.0, 0.0]]), S=[160.0, 140.0],
                         uav_margins=np.array(uav_margins), node_margins=np.array([node_margin]), **extra)
    return inst, tracks


D1_A = [math.dist(p, (0, 0, 0)) for p in POS_A[1][1:]]  # 200, 143.18, 212.13


def test_nominal_margins_by_hand() -> None:
    inst, tracks = setup_a()
    m = constraint_margins(tracks, inst)
    np.testing.assert_allclose(m.altitude, [[40, -10, -10], [60, 70, 30]], atol=1e-12)
    np.testing.assert_allclose(m.collision, [[math.hypot(160, 20) - 100, 0.0, 50 - 100]], atol=1e-9)
    assert m.pairs == ((0, 1),)
    expected_snr = [db(G_LINK / d0**3 + G_LINK / d1**3) - 5 for d0, d1 in zip((100, 50, 250), D1_A)]
    np.testing.assert_allclose(m.snr, [expected_snr], atol=1e-9)
    assert m.snr[0, 0] == pytest.approx(db(112.5) - 5, abs=1e-9)  # 100 + 12.5 linear
    np.testing.assert_allclose(m.avg_distance, [[400 / 3 - 160], [sum(D1_A) / 3 - 140]], atol=1e-9)
    assert m.flight_path is None
    assert not m.feasible()


def test_robust_margins_by_hand() -> None:
    """Planner 0 (D_0 = 0), D_1 = 10 m, E_0 = 20 m."""
    inst, tracks = setup_a(uav_margins=(0.0, 10.0), node_margin=20.0)
    m = constraint_margins(tracks, inst)
    np.testing.assert_allclose(m.altitude, [[40, -10, -10], [50, 60, 20]], atol=1e-12)  # Z in [70, 230] for UAV 1
    np.testing.assert_allclose(m.collision, [[math.hypot(160, 20) - 110, -10.0, -60.0]], atol=1e-9)
    expected_snr = [db(G_LINK / (d0 + 20) ** 3 + G_LINK / (d1 + 30) ** 3) - 5 for d0, d1 in zip((100, 50, 250), D1_A)]
    np.testing.assert_allclose(m.snr, [expected_snr], atol=1e-9)
    assert m.snr[0, 0] == pytest.approx(db(1e8 / 120**3 + 1e8 / 230**3) - 5, abs=1e-9)
    np.testing.assert_allclose(m.avg_distance, [[400 / 3 - 180], [sum(D1_A) / 3 - 170]], atol=1e-9)
    # nominal() drops every margin
    np.testing.assert_allclose(constraint_margins(tracks, inst.nominal()).altitude, [[40, -10, -10], [60, 70, 30]])


def test_collision_pairs_of_three_use_both_margins() -> None:
    """Planner 1: D = [10, 0, 15]; the pair (0, 2) of two other UAVs gets D_0 + D_2."""
    pos = [[[0, 0, 150]] * 4, [[300, 0, 150]] * 4, [[0, 200, 150]] * 4]
    tracks = hand_tracks(pos)
    inst = hand_instance(P, tracks[:, 0], stationary_nodes(P, [[100.0, 100.0]]), uav_margins=np.array([10.0, 0.0, 15.0]), planner=1)
    m = constraint_margins(tracks, inst)
    assert m.pairs == pair_list(3) == ((0, 1), (0, 2), (1, 2))
    np.testing.assert_allclose(m.collision[:, 0], [300 - 110, 200 - 125, math.hypot(300, 200) - 115], atol=1e-9)
    assert pair_list(1) == () and pair_list(4)[-1] == (2, 3)


def test_single_uav_has_no_collision_margins() -> None:
    tracks = hand_tracks([[[200, 0, 150]] * 4])
    inst = hand_instance(P, tracks[:, 0], stationary_nodes(P, [[0.0, 0.0]]))
    m = constraint_margins(tracks, inst)
    assert m.collision.shape == (0, 3)
    assert m.feasible() is True
    assert m.worst()[Constraint.COLLISION] == np.inf


def test_flight_path_margin() -> None:
    p = ModelParams(theta_max=0.3)
    tracks = hand_tracks([[[200, 0, 150]] * 4])
    tracks[0, 1:, 3] = [0.1, -0.4, 0.3]
    inst = hand_instance(p, tracks[:, 0], stationary_nodes(p, [[0.0, 0.0]]))
    m = constraint_margins(tracks, inst)
    np.testing.assert_allclose(m.flight_path, [[0.2, -0.1, 0.0]], atol=1e-15)
    assert [(v.constraint, v.index) for v in m.violations()] == [(Constraint.FLIGHT_PATH, (0, 2))]
    assert m.violations()[0].amount == pytest.approx(0.1)
    assert Constraint.FLIGHT_PATH.unit == "rad" and Constraint.SNR.unit == "dB" and Constraint.ALTITUDE.unit == "m"


def test_schedule_switches_the_snr_constraint_off() -> None:
    far = stationary_nodes(P, [[0.0, 0.0], [3000.0, 0.0]])  # node 1 is far out of reach
    tracks = hand_tracks([[[200, 0, 150]] * 4])
    always = hand_instance(P, tracks[:, 0], far, S=[160.0])
    m = constraint_margins(tracks, always)
    assert np.all(m.snr[1] < 0) and np.all(m.snr[0] > 0)
    schedule = np.array([[1, 1, 1, 1], [1, 0, 0, 1]], dtype=float)  # node 1 silent at l = 1, 2
    inst = always.replace(schedule=schedule)
    ms = constraint_margins(tracks, inst)
    assert np.all(np.isinf(ms.snr[1, :2])) and ms.snr[1, 2] == pytest.approx(m.snr[1, 2])
    np.testing.assert_array_equal(ms.snr[0], m.snr[0])
    assert [v.index for v in ms.violations() if v.constraint is Constraint.SNR] == [(1, 3)]
    # s_j at l = 0 is never checked; a node that is silent all horizon has no SNR constraint
    silent = always.replace(schedule=np.array([[1, 1, 1, 1], [1, 0, 0, 0]], dtype=float))
    assert constraint_margins(tracks, silent).feasible()
    assert constraint_margins(tracks, silent).total_violation() == 0.0


def test_violations_indices_and_amounts() -> None:
    tracks = hand_tracks(POS_A)
    nodes = stationary_nodes(P, [[0.0, 0.0], [5000.0, 0.0]])
    inst = hand_instance(P, tracks[:, 0], nodes, S=[160.0, 140.0])
    m = constraint_margins(tracks, inst)
    got = {(v.constraint, v.index): v.amount for v in m.violations()}
    snr_far = [db(G_LINK / math.dist(POS_A[0][l], (5000, 0, 0)) ** 3 + G_LINK / math.dist(POS_A[1][l], (5000, 0, 0)) ** 3) - 5 for l in (1, 2, 3)]
    expected = {
        (Constraint.ALTITUDE, (0, 2)): 10.0,
        (Constraint.ALTITUDE, (0, 3)): 10.0,
        (Constraint.SNR, (1, 1)): -snr_far[0],
        (Constraint.SNR, (1, 2)): -snr_far[1],
        (Constraint.SNR, (1, 3)): -snr_far[2],
        (Constraint.COLLISION, (0, 1, 3)): 50.0,
        (Constraint.AVG_DISTANCE, (0, 0)): 160 - 400 / 3,
    }
    assert set(got) == set(expected), f"violations {sorted(got, key=str)}"
    for key, amount in expected.items():
        assert got[key] == pytest.approx(amount, abs=1e-9), f"{key}: amount {got[key]}, expected {amount}"
    # the collision at l = 2 sits exactly on S_0: not a violation
    assert m.collision[0, 1] == pytest.approx(0.0, abs=1e-12)
    d = m.violations()[0].to_dict()
    assert d == {"constraint": "altitude", "index": [0, 2], "amount": 10.0, "unit": "m"}
    assert "altitude[0, 2] violated by 10 m" == m.violations()[0].describe()
    w = ViolationWeights(altitude_per_m=2.0, snr_per_db=0.5, collision_per_m=3.0, avg_distance_per_m=7.0)
    total = 2.0 * 20 + 0.5 * (-sum(snr_far)) + 3.0 * 50 + 7.0 * (160 - 400 / 3)
    assert m.total_violation(w) == pytest.approx(total, rel=1e-12)
    assert m.total_violation() == pytest.approx(20 + 10 * (-sum(snr_far)) + 50 + (160 - 400 / 3), rel=1e-12)
    worst = m.worst()
    assert worst[Constraint.ALTITUDE] == pytest.approx(-10.0) and worst[Constraint.COLLISION] == pytest.approx(-50.0)


def test_feasibility_tolerance() -> None:
    tracks = hand_tracks([[[200, 0, 60 - 1e-10]] * 4])  # 1e-10 m below Z_min
    inst = hand_instance(P, tracks[:, 0], stationary_nodes(P, [[0.0, 0.0]]), S=[160.0])
    m = constraint_margins(tracks, inst)
    assert m.feasible() is True and m.violations() == []
    assert m.feasible(tol=0.0) is False and len(m.violations(tol=0.0)) == 3


def test_batched_margins_equal_single() -> None:
    rng = np.random.default_rng(0)
    inst = random_instance(rng, n_uavs=3, n_nodes=2, params=ModelParams(theta_max=0.6))
    grid = ControlGrid(inst.params)
    seqs = rng.integers(0, grid.size, (4, 5, 3, inst.L))
    tracks = plan_tracks(inst, grid.controls(seqs))
    mb = constraint_margins(tracks, inst)
    feas = mb.feasible()
    tv = mb.total_violation()
    assert feas.shape == (4, 5) and tv.shape == (4, 5)
    for a in range(4):
        for b in range(5):
            ms = constraint_margins(tracks[a, b], inst)
            for name in ("altitude", "snr", "collision", "avg_distance", "flight_path"):
                np.testing.assert_array_equal(getattr(mb, name)[a, b], getattr(ms, name))
            assert feas[a, b] == ms.feasible()
            assert tv[a, b] == pytest.approx(ms.total_violation(), rel=1e-12)
    with pytest.raises(ValueError, match="unbatched"):
        mb.violations()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_uavs=st.integers(1, 3), robust=st.booleans())
def test_total_violation_zero_iff_feasible(seed: int, n_uavs: int, robust: bool) -> None:
    rng = np.random.default_rng(seed)
    inst = random_instance(rng, n_uavs=n_uavs, n_nodes=2, robust=robust)
    grid = ControlGrid(inst.params)
    controls = grid.controls(rng.integers(0, grid.size, (n_uavs, inst.L)))
    m = score_plan(inst, controls).margins
    tv = float(m.total_violation())
    assert tv >= 0.0
    assert (tv == 0.0) == bool(m.feasible(tol=0.0)), f"total violation {tv} but feasible(tol=0) = {m.feasible(tol=0.0)}"
    assert (len(m.violations(tol=0.0)) == 0) == (tv == 0.0)


# -- robust constraints against a brute-force worst case ---------------------------------
def ball(rng: np.random.Generator, n: int, dim: int, radius: np.ndarray, surface: bool) -> np.ndarray:
    """``n`` samples per radius, uniform in the ``dim``-ball (or on its surface): (n, K, dim)."""
    radius = np.asarray(radius, dtype=float)
    u = rng.normal(size=(n, radius.size, dim))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    r = np.ones((n, radius.size, 1)) if surface else rng.uniform(size=(n, radius.size, 1)) ** (1.0 / dim)
    return u * r * radius[None, :, None]


def true_margins(inst: PlanningInstance, controls: np.ndarray, e_uav: np.ndarray, e_node: np.ndarray):
    """Nominal margins of the true configuration: estimates shifted by the errors."""
    states = inst.uav_states.copy()
    states[:, :3] += e_uav
    traj = inst.node_trajectories.copy()
    traj[..., :2] += e_node[:, None, :]
    truth = inst.replace(uav_states=states, node_trajectories=traj).nominal()
    return constraint_margins(plan_tracks(truth, controls), truth)


FIELDS = ("altitude", "snr", "collision", "avg_distance")


def worst_gaps(inst: PlanningInstance, controls: np.ndarray, samples) -> dict[str, np.ndarray]:
    """min over sampled truths of (true nominal margin - robust margin), per element."""
    robust = constraint_margins(plan_tracks(inst, controls), inst)
    gaps = {f: np.full(getattr(robust, f).shape, np.inf) for f in FIELDS}
    for e_uav, e_node in samples:
        tm = true_margins(inst, controls, e_uav, e_node)
        for f in FIELDS:
            gaps[f] = np.minimum(gaps[f], getattr(tm, f) - getattr(robust, f))
    return gaps


def random_samples(rng: np.random.Generator, inst: PlanningInstance, n: int):
    D, E = inst.uav_margins, inst.node_margins
    out = []
    for surface in (False, True):
        eu = ball(rng, n, 3, D, surface)
        en = ball(rng, n, 2, E, surface)
        out += list(zip(eu, en))
    return out


def aligned_samples(inst: PlanningInstance, controls: np.ndarray):
    """Adversarial errors on the bounds, one set per constraint element."""
    tracks = plan_tracks(inst, controls)
    D, E = inst.uav_margins, inst.node_margins
    N, M, L = inst.n_uavs, inst.n_nodes, inst.L
    pos = tracks[:, 1:, :3]  # (N, L, 3)
    node = inst.node_trajectories[:, 1:, :]  # (M, L, 3)
    out = []

    def unit(v: np.ndarray) -> np.ndarray:
        n = np.linalg.norm(v)
        return v / n if n > 0 else np.zeros_like(v)

    for sign in (-1.0, 1.0):  # altitude: everybody down, everybody up
        eu = np.zeros((N, 3))
        eu[:, 2] = sign * D
        out.append((eu, np.zeros((M, 2))))
    for (h, g) in pair_list(N):  # collision: towards each other at slot l
        for l in range(L):
            u = unit(pos[h, l] - pos[g, l])
            eu = np.zeros((N, 3))
            eu[h], eu[g] = -D[h] * u, D[g] * u
            out.append((eu, np.zeros((M, 2))))
    # distance-based, at slot l: node j away from (SNR (18)) or towards (average
    # distance (20)) UAV h, and every UAV away from or towards the moved node
    for sign in (1.0, -1.0):
        for j in range(M):
            for h in range(N):
                for l in range(L):
                    w = unit(pos[h, l, :2] - node[j, l, :2])
                    en = np.zeros((M, 2))
                    en[j] = -sign * E[j] * w
                    moved = node[j, l].copy()
                    moved[:2] += en[j]
                    eu = np.stack([sign * D[k] * unit(pos[k, l] - moved) for k in range(N)])
                    out.append((eu, en))
    return out


def robust_cases(seed: int, count: int):
    """Random robust instances with random grid plans, some feasible, some not."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        n = int(rng.integers(2, 4))
        inst = random_instance(rng, n_uavs=n, n_nodes=int(rng.integers(1, 3)), planner=int(rng.integers(0, n)), robust=True)
        grid = ControlGrid(inst.params)
        out.append((inst, grid.controls(rng.integers(0, grid.size, (n, inst.L))), rng))
    return out


@pytest.mark.parametrize("case", range(6))
def test_robust_margin_is_a_lower_bound_of_every_true_margin(case: int) -> None:
    inst, controls, rng = robust_cases(100 + case, 1)[0]
    samples = random_samples(rng, inst, 120) + aligned_samples(inst, controls)
    gaps = worst_gaps(inst, controls, samples)
    for f in FIELDS:
        worst = float(np.min(gaps[f])) if gaps[f].size else 0.0
        assert worst >= -1e-9, f"{f}: a true configuration inside the bounds is {-worst:.3e} below the robust margin"


def test_robust_feasible_plans_satisfy_the_nominal_constraints_for_every_sampled_truth() -> None:
    checked = 0
    for inst, _, rng in robust_cases(7, 8):
        grid = ControlGrid(inst.params)
        seqs = rng.integers(0, grid.size, (300, inst.n_uavs, inst.L))
        margins = constraint_margins(plan_tracks(inst, grid.controls(seqs)), inst)
        feasible = np.flatnonzero(margins.feasible())
        if feasible.size == 0:
            continue
        # the robust-feasible plans closest to the robust boundary (in metres) are the hardest
        worst = margins.worst()
        closeness = np.minimum.reduce([worst[c][feasible] for c in (Constraint.ALTITUDE, Constraint.COLLISION, Constraint.AVG_DISTANCE)])
        tightest = feasible[np.argsort(closeness)[:2]]
        for k in tightest:
            controls = grid.controls(seqs[k])
            for e_uav, e_node in random_samples(rng, inst, 30) + aligned_samples(inst, controls):
                tm = true_margins(inst, controls, e_uav, e_node)
                assert tm.feasible(tol=1e-9), (
                    f"robust-feasible plan {seqs[k].tolist()} violates {[v.describe() for v in tm.violations()]} "
                    f"under errors {e_uav.tolist()}, {e_node.tolist()}"
                )
            checked += 1
    assert checked >= 8, f"only {checked} robust-feasible plans found to check"


def test_robust_bounds_are_tight_for_collision_and_altitude() -> None:
    for inst, controls, _ in robust_cases(21, 4):
        gaps = worst_gaps(inst, controls, aligned_samples(inst, controls))
        D = inst.uav_margins
        # altitude: exact for every UAV with an error bound (the side that binds is reached)
        robust = constraint_margins(plan_tracks(inst, controls), inst)
        for h in range(inst.n_uavs):
            assert np.max(gaps["altitude"][h]) < 1e-9, f"altitude gap of UAV {h} (D = {D[h]}): {gaps['altitude'][h]}"
        # collision: exact for every pair and slot
        assert np.max(np.abs(gaps["collision"])) < 1e-9, f"collision gaps {gaps['collision']} (margins {robust.collision})"


def test_robust_bounds_are_tight_for_snr_and_avg_distance_without_node_errors() -> None:
    """With E = 0 the errors of (18) all point away from the node: exact at each (j, l)."""
    for inst, controls, _ in robust_cases(31, 4):
        inst = inst.replace(node_margins=np.zeros(inst.n_nodes))
        gaps = worst_gaps(inst, controls, aligned_samples(inst, controls))
        assert np.max(gaps['snr']) < 1e-9, f"SNR gaps (dB) {gaps['snr']}"
        # (20) holds the error constant over the horizon while the direction turns a
        # little: within 2 % of the margin D_h (exact for a straight radial track)
        slack = 0.02 * inst.uav_margins[:, None] + 1e-9
        assert np.all(gaps["avg_distance"] <= slack), f"avg-distance gaps {gaps['avg_distance']} > {slack.ravel()}"


def test_avg_distance_tight_on_a_radial_climb() -> None:
    """UAV 1 climbs straight away from a still node along the line of sight, so the
    direction of its UAV error is constant and the aligned error reaches the robust
    margin of (20) exactly. A 2-D node error of size E moved towards the UAV shortens
    d_l to sqrt((r_l - E)^2 + z_l^2) (r horizontal), not to d_l - E: the bound is then
    reached up to that projection loss (plus a little for the turned direction)."""
    r0, z0 = 200.0, 100.0
    theta, psi = math.atan2(z0, r0), 0.3
    own = [r0 * math.cos(psi), r0 * math.sin(psi), z0, theta, psi]
    far_own = [-400.0, -400.0, 150.0, 0.0, 0.0]  # the planner, far away; its D is 0
    controls = np.array([[[30.0, 0.0, 0.0]] * 3, [[30.0, 0.0, 0.0]] * 3])
    D, E = 12.0, 15.0
    base = hand_instance(P, [far_own, own], stationary_nodes(P, [[0.0, 0.0]]), S=[100.0, 100.0],
                         uav_margins=np.array([0.0, D]), node_margins=np.array([0.0]))
    gaps = worst_gaps(base, controls, aligned_samples(base, controls))
    assert abs(gaps["avg_distance"][1, 0]) < 1e-9, f"avg gap {gaps['avg_distance'][1, 0]}"
    with_node = base.replace(node_margins=np.array([E]))
    samples = aligned_samples(with_node, controls) + random_samples(np.random.default_rng(0), with_node, 100)
    gap = float(worst_gaps(with_node, controls, samples)["avg_distance"][1, 0])
    tr = plan_tracks(with_node, controls)[1, 1:, :3]
    r, z = np.hypot(tr[:, 0], tr[:, 1]), tr[:, 2]
    projection_loss = float(np.mean(E - (np.hypot(r, z) - np.hypot(r - E, z))))
    assert -1e-9 <= gap <= projection_loss + 0.01 * D, f"avg gap {gap} not in [0, {projection_loss} + 0.01 D]"


def test_nominal_plan_can_be_violated_inside_the_bounds() -> None:
    """The margins matter: a plan that is nominally feasible but robustly infeasible
    at a collision has a true configuration inside the bounds that collides."""
    pos = [[[0, 0, 150]] * 4, [[105, 0, 150]] * 4]  # 105 m apart, S0 = 100, D_1 = 10
    tracks = hand_tracks(pos)
    inst = hand_instance(P, tracks[:, 0], stationary_nodes(P, [[50.0, 200.0]]), S=[10.0, 10.0], uav_margins=np.array([0.0, 10.0]))
    assert constraint_margins(tracks, inst.nominal()).collision.min() == pytest.approx(5.0)
    assert constraint_margins(tracks, inst).collision.min() == pytest.approx(-5.0)
    e = np.array([[0.0, 0.0, 0.0], [-10.0, 0.0, 0.0]])
    truth = inst.replace(uav_states=inst.uav_states + np.c_[e, np.zeros((2, 2))]).nominal()
    assert constraint_margins(tracks + np.c_[e, np.zeros((2, 2))][:, None, :], truth).collision.min() == pytest.approx(-5.0)
