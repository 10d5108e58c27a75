"""The planner protocol: finish_plan, the shared fallback rule and the random baseline."""

from __future__ import annotations

import time

import numpy as np
import pytest

from covert_nmpc.errors import InputError
from covert_nmpc.model import ControlGrid, ModelParams, PlanningInstance, ViolationWeights, constraint_margins, score_plan
from covert_nmpc.model.plan import objective_shares, plan_tracks
from covert_nmpc.planners import PlannerContext, PlanStatus, SearchOutcome, finish_plan, get_backend, make_planner
from covert_nmpc.planners.fallback import fallback_plan
from covert_nmpc.planners.random_planner import RandomOptions, RandomPlanner
from tests.support.factories import hand_instance, random_instance, stationary_nodes

P2 = ModelParams(L=2)  # K^L = 81 sequences per UAV: joint plans can be enumerated


def descending_instance(params: ModelParams = P2) -> PlanningInstance:
    """Two UAVs just above Z_min, diving: flying straight on breaks (2); climbing does not."""
    states = [[250.0, 0.0, 62.0, -0.3, np.pi / 2], [-250.0, 0.0, 150.0, 0.0, -np.pi / 2]]
    return hand_instance(params, states, stationary_nodes(params, [[0.0, 0.0]]), S=[160.0, 140.0])


def level_instance(below: float, params: ModelParams = P2) -> PlanningInstance:
    """Two UAVs in level flight, UAV 0 ``below`` m under Z_min: flying straight keeps it
    there (margin -below at every slot); climbing clears it."""
    states = [[250.0, 0.0, params.Z_min - below, 0.0, np.pi / 2], [-250.0, 0.0, 150.0, 0.0, -np.pi / 2]]
    return hand_instance(params, states, stationary_nodes(params, [[0.0, 0.0]]), S=[160.0, 140.0])


def straight(inst: PlanningInstance) -> np.ndarray:
    return np.tile([inst.params.V_max, 0.0, 0.0], (inst.n_uavs, inst.L, 1))


def all_joint_plans(inst: PlanningInstance):
    """Every joint grid plan of a 2-UAV instance: (sequences (C, 2, L), violation, J)."""
    grid = ControlGrid(inst.params)
    seq = grid.sequences()
    a, b = np.meshgrid(np.arange(len(seq)), np.arange(len(seq)), indexing="ij")
    joint = np.stack([seq[a.ravel()], seq[b.ravel()]], axis=1)
    tracks = plan_tracks(inst, grid.controls(joint))
    margins = constraint_margins(tracks, inst)
    return joint, margins.total_violation(), np.sum(objective_shares(inst, tracks, grid.controls(joint)), axis=-1)


# -- finish_plan ------------------------------------------------------------------------
def finish(inst, controls, claimed, started=None, **outcome):
    """finish_plan of the outcome (controls, claimed, **outcome), default weights."""
    return finish_plan(inst, SearchOutcome(controls, claimed, **outcome), time.perf_counter() if started is None else started)


def test_feasible_plan_is_kept_and_rescored() -> None:
    inst = descending_instance()
    grid = ControlGrid(inst.params)
    joint, violation, J = all_joint_plans(inst)
    k = int(np.flatnonzero(violation == 0)[0])
    controls = grid.controls(joint[k])
    started = time.perf_counter()
    res = finish(inst, controls, PlanStatus.OPTIMAL, started, sequences=joint[k], stats={"nodes": 3.0}, message="ok")
    assert res.status is PlanStatus.OPTIMAL and not res.fallback
    np.testing.assert_array_equal(res.controls, controls)
    np.testing.assert_array_equal(res.sequences, joint[k])
    assert res.objective == score_plan(inst, controls).objective
    assert res.objective == pytest.approx(J[k], rel=1e-12)
    assert res.total_violation == 0.0 and res.stats == {"nodes": 3.0} and res.message == "ok"
    assert res.solve_time_s >= 0.0


def test_claimed_objective_is_ignored_off_grid() -> None:
    """A continuous plan is scored by the shared model; sequences stay None."""
    inst = descending_instance()
    controls = straight(inst)
    controls[:, :, 1] = 0.8  # climb: feasible, off the grid (mu = 0.8 rad/s)
    res = finish(inst, controls, PlanStatus.FEASIBLE)
    assert res.status is PlanStatus.FEASIBLE and res.sequences is None and not res.fallback
    assert res.objective == score_plan(inst, controls).objective


def test_plan_failing_the_checker_is_downgraded_with_fallback() -> None:
    inst = descending_instance()
    bad = straight(inst)  # UAV 0 dives below Z_min
    assert not score_plan(inst, bad).feasible
    res = finish(inst, bad, PlanStatus.OPTIMAL, message="backend says optimal")
    assert res.status is PlanStatus.INFEASIBLE and res.fallback
    assert "failed the shared check" in res.message and "altitude[0, " in res.message and "backend says optimal" in res.message
    fb_controls, fb_sequences, fb_score = fallback_plan(inst, bad)
    np.testing.assert_array_equal(res.controls, fb_controls)
    np.testing.assert_array_equal(res.sequences, fb_sequences)
    score = score_plan(inst, res.controls)
    assert res.objective == score.objective
    assert res.total_violation == (0.0 if score.feasible else score.total_violation)
    # a feasible plan exists here, and the fallback finds one
    assert score.feasible, [v.describe() for v in score.violations]


def test_the_one_tolerance_is_the_shared_models() -> None:
    """A plan 5e-7 m below Z_min is infeasible: finish_plan takes no looser tolerance."""
    inst = level_instance(below=5e-7)
    res = finish(inst, straight(inst), PlanStatus.FEASIBLE)
    assert res.status is PlanStatus.INFEASIBLE and res.fallback
    assert "altitude" in res.message


@pytest.mark.parametrize(
    "make_bad",
    [
        lambda c: c[:, :1],  # wrong shape
        lambda c: c[:1],  # one UAV missing
        lambda c: np.where(np.arange(3) == 1, np.nan, c),  # NaN mu
        lambda c: np.where(np.arange(3) == 0, 0.0, c),  # v = 0
        lambda c: np.where(np.arange(3) == 0, -30.0, c),  # v < 0
        lambda c: np.where(np.arange(3) == 2, np.inf, c),  # infinite phi
    ],
    ids=["short", "missing-uav", "nan", "v=0", "v<0", "inf"],
)
@pytest.mark.parametrize("claimed", [PlanStatus.OPTIMAL, PlanStatus.FEASIBLE, PlanStatus.INFEASIBLE])
def test_invalid_controls_fail_with_fallback(make_bad, claimed: PlanStatus) -> None:
    inst = descending_instance()
    start = straight(inst)
    res = finish(inst, make_bad(straight(inst)), claimed, fallback_start=start)
    assert res.status is PlanStatus.FAILED and res.fallback
    assert "invalid controls" in res.message
    np.testing.assert_array_equal(res.controls, fallback_plan(inst, start)[0])
    assert res.objective == score_plan(inst, res.controls).objective


def test_claimed_success_without_a_plan_fails() -> None:
    inst = descending_instance()
    res = finish(inst, None, PlanStatus.FEASIBLE)
    assert res.status is PlanStatus.FAILED and res.fallback
    np.testing.assert_array_equal(res.controls, fallback_plan(inst, None)[0])


@pytest.mark.parametrize("claimed", [PlanStatus.INFEASIBLE, PlanStatus.FAILED])
def test_reported_failures_keep_their_status_and_get_the_fallback(claimed: PlanStatus) -> None:
    inst = descending_instance()
    guess = straight(inst)
    res = finish(inst, guess, claimed, fallback_start=None)
    assert res.status is claimed and res.fallback
    np.testing.assert_array_equal(res.controls, fallback_plan(inst, guess)[0])  # seeded from the backend's plan
    assert res.objective == score_plan(inst, res.controls).objective
    res2 = finish(inst, None, claimed, fallback_start=guess)
    np.testing.assert_array_equal(res2.controls, res.controls)


def test_plan_result_json_and_status_codes() -> None:
    inst = descending_instance()
    res = finish(inst, straight(inst), PlanStatus.OPTIMAL)
    out = res.to_json_dict(planner=1)
    assert out["status"] == "infeasible" and out["fallback"] is True
    assert out["objective"] == res.objective
    assert out["first_control"] == res.controls[1, 0].tolist() == res.first_control(1).tolist()
    assert np.array(out["sequences"]).shape == (2, inst.L) and np.array(out["controls"]).shape == (2, inst.L, 3)
    for status in PlanStatus:
        assert PlanStatus.from_code(status.code) is status
    assert [s.ok for s in PlanStatus] == [True, True, False, False]


# -- the fallback rule ----------------------------------------------------------------------
def test_fallback_is_deterministic() -> None:
    rng = np.random.default_rng(5)
    for _ in range(4):
        inst = random_instance(rng, n_uavs=3, n_nodes=2)
        start = ControlGrid(inst.params).controls(rng.integers(0, 9, (3, inst.L)))
        copy = PlanningInstance.from_dict(inst.to_dict())
        a = fallback_plan(inst, start)
        b = fallback_plan(copy, start.copy())
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        assert a[2].objective == b[2].objective


def test_fallback_finds_a_feasible_plan_when_one_exists() -> None:
    inst = descending_instance()
    joint, violation, J = all_joint_plans(inst)
    assert np.any(violation == 0) and violation[np.flatnonzero((joint == ControlGrid(P2).index(1, 0, 0)).all(axis=(1, 2)))[0]] > 0
    controls, sequences, score = fallback_plan(inst, None)  # starts from "straight", which dives
    assert score.feasible, [v.describe() for v in score.violations]
    np.testing.assert_array_equal(controls, ControlGrid(P2).controls(sequences))
    # block-optimal: no single UAV can raise J (at zero violation) with the other fixed
    code = ControlGrid(P2).encode(sequences)
    n_seq = ControlGrid(P2).size ** P2.L
    rows = np.arange(len(joint))
    other_fixed = {0: rows[rows % n_seq == code[1]], 1: rows[rows // n_seq == code[0]]}
    for h, idx in other_fixed.items():
        best = np.max(np.where(violation[idx] == 0, J[idx], -np.inf))
        assert score.objective >= best - 1e-9, f"UAV {h} could reach J = {best} > {score.objective}"


def test_fallback_never_worse_than_its_start() -> None:
    rng = np.random.default_rng(6)
    weights = ViolationWeights(altitude_per_m=3.0, snr_per_db=1.0, collision_per_m=0.5, avg_distance_per_m=2.0)
    seen_infeasible = 0
    for _ in range(12):
        inst = random_instance(rng, n_uavs=int(rng.integers(2, 4)), n_nodes=2, robust=True)
        grid = ControlGrid(inst.params)
        start = grid.controls(rng.integers(0, grid.size, (inst.n_uavs, inst.L)))
        for w in (ViolationWeights(), weights):
            before = float(score_plan(inst, start).margins.total_violation(w))
            controls, _, score = fallback_plan(inst, start, w)
            after = float(score.margins.total_violation(w))
            assert after <= before + 1e-9, f"fallback raised the violation from {before} to {after}"
            seen_infeasible += before > 0
    assert seen_infeasible >= 5


def test_fallback_single_uav_reaches_the_least_violation() -> None:
    """With one UAV, block coordinate descent is exhaustive over its sequences."""
    rng = np.random.default_rng(8)
    p = ModelParams()
    grid = ControlGrid(p)
    for _ in range(5):
        inst = random_instance(rng, n_uavs=1, n_nodes=2, params=p, radius=(250.0, 450.0))
        tracks = plan_tracks(inst, grid.controls(grid.sequences()[:, None]))
        violation = constraint_margins(tracks, inst).total_violation()
        _, _, score = fallback_plan(inst, None)
        assert score.total_violation == pytest.approx(float(np.min(violation)), abs=1e-9)


# -- the random baseline ------------------------------------------------------------------------
@pytest.mark.parametrize("band", [True, False])
def test_random_planner_is_reproducible(band: bool) -> None:
    inst = random_instance(np.random.default_rng(1), n_uavs=2, n_nodes=2)
    opts = RandomOptions(keep_altitude_band=band)
    a = RandomPlanner(PlannerContext(uav=1, seed=42), opts)
    b = RandomPlanner(PlannerContext(uav=1, seed=42), opts)
    runs_a = [a.plan(inst).sequences for _ in range(5)]
    runs_b = [b.plan(inst).sequences for _ in range(5)]
    for x, y in zip(runs_a, runs_b):
        np.testing.assert_array_equal(x, y)
    a.reset()
    np.testing.assert_array_equal(a.plan(inst).sequences, runs_a[0])
    other_seed = RandomPlanner(PlannerContext(uav=1, seed=43), opts)
    other_uav = RandomPlanner(PlannerContext(uav=0, seed=42), opts)
    for other in (other_seed, other_uav):
        runs = [other.plan(inst).sequences for _ in range(5)]
        assert any(not np.array_equal(x, y) for x, y in zip(runs, runs_a)), "different seed or UAV gave the same draws"


@pytest.mark.parametrize("band", [True, False])
def test_random_planner_is_scored_but_never_replaced(band: bool) -> None:
    rng = np.random.default_rng(2)
    planner = RandomPlanner(PlannerContext(uav=0, seed=7), RandomOptions(keep_altitude_band=band))
    statuses = set()
    for _ in range(25):
        inst = random_instance(rng, n_uavs=2, n_nodes=2, robust=True)
        res = planner.plan(inst)
        grid = ControlGrid(inst.params)
        assert not res.fallback
        assert res.sequences.shape == (2, inst.L) and np.all((0 <= res.sequences) & (res.sequences < grid.size))
        np.testing.assert_array_equal(res.controls, grid.controls(res.sequences))
        score = score_plan(inst, res.controls)
        assert res.objective == score.objective
        assert res.status is (PlanStatus.FEASIBLE if score.feasible else PlanStatus.INFEASIBLE)
        assert res.total_violation == (0.0 if score.feasible else score.total_violation)
        statuses.add(res.status)
    assert statuses == {PlanStatus.FEASIBLE, PlanStatus.INFEASIBLE}


@pytest.mark.parametrize("band", [True, False])
def test_random_planner_draws_every_grid_command(band: bool) -> None:
    """Deep inside the altitude band every command is allowed, so both modes draw
    uniformly from (14): each of the K commands about 1/K of the time."""
    p = ModelParams()
    inst = hand_instance(p, [[250.0, 0.0, 150.0, 0.0, 0.0], [-250.0, 0.0, 150.0, 0.0, 0.0]], stationary_nodes(p, [[0.0, 0.0]]))
    planner = RandomPlanner(PlannerContext(uav=0, seed=3), RandomOptions(keep_altitude_band=band))
    draws = np.concatenate([planner.plan(inst).sequences.ravel() for _ in range(200)])
    counts = np.bincount(draws, minlength=9)
    mean = draws.size / 9
    assert np.all((counts > 0.7 * mean) & (counts < 1.3 * mean)), f"command counts {counts.tolist()} (mean {mean:.0f})"


def test_random_planner_keeps_the_altitude_band() -> None:
    p = ModelParams()
    inst = hand_instance(p, [[250.0, 0.0, 63.0, -0.4, 0.0], [-250.0, 0.0, 236.0, 0.45, 0.0]], stationary_nodes(p, [[0.0, 0.0]]))
    banded = RandomPlanner(PlannerContext(uav=0, seed=1), RandomOptions(keep_altitude_band=True))
    free = RandomPlanner(PlannerContext(uav=0, seed=1), RandomOptions(keep_altitude_band=False))
    free_violations = 0
    for _ in range(40):
        res = banded.plan(inst)
        z = score_plan(inst, res.controls).tracks[:, 1:, 2]
        assert np.all((z >= p.Z_min) & (z <= p.Z_max)), f"banded random plan leaves the band: z = {z.round(2).tolist()}"
        z_free = score_plan(inst, free.plan(inst).controls).tracks[:, 1:, 2]
        free_violations += int(np.any((z_free < p.Z_min) | (z_free > p.Z_max)))
    assert free_violations > 0, "the unconstrained draw never left the band: the test instance is too easy"


def test_registry_builds_the_random_backend() -> None:
    planner = make_planner("random", PlannerContext(uav=1, seed=9))
    assert isinstance(planner, RandomPlanner) and planner.options == RandomOptions()
    spec = get_backend("random")
    assert spec.name == "random" and spec.options_type is RandomOptions
    with pytest.raises(InputError) as err:
        get_backend("no-such-backend")
    assert err.value.field == "planner.backend" and "no-such-backend" in err.value.message


def test_controls_outside_the_box_are_invalid_and_tiny_excursions_clipped() -> None:
    inst = descending_instance()
    controls = straight(inst)
    controls[:, :, 1] = 0.8
    controls[0, 0, 0] = 27.3  # below V_max / n_v = 30 m/s
    res = finish(inst, controls, PlanStatus.FEASIBLE)
    assert res.status is PlanStatus.FAILED and res.fallback
    assert "outside [30, 30]" in res.message
    controls[0, 0, 0] = 30.0
    controls[0, 1, 1] = 1.0 + 1e-9  # an IPOPT-sized excursion past U_max is clipped
    res = finish(inst, controls, PlanStatus.FEASIBLE)
    assert not res.fallback and res.controls[0, 1, 1] == 1.0
