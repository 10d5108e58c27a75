"""First-step safety: the own first command is safe against every grid command of the
others, checked against brute-force enumeration of the others' first commands."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from covert_nmpc.model import ControlGrid, score_plan, snr, step
from covert_nmpc.model.first_step import first_step_margins, safe_first_commands
from tests.support.factories import random_instance


def brute_safe(instance) -> np.ndarray:
    """The planner's safe first commands by enumeration: every margin of
    :func:`brute_margins` at the position each command reaches is >= 0."""
    p = instance.params
    grid = ControlGrid(p)
    safe = np.ones(grid.size, dtype=bool)
    for k in range(grid.size):
        own = step(instance.uav_states[instance.planner], grid.commands[k], p.tau, p.g)[:3]
        collision, snr_db = brute_margins(instance, own)
        safe[k] = bool(np.all(collision >= -1e-9) and np.all(snr_db >= -1e-9))
    return safe


@pytest.mark.parametrize("seed", range(12))
def test_safe_first_commands_match_enumeration(seed):
    rng = np.random.default_rng(seed)
    inst = random_instance(rng, n_uavs=2 + seed % 2, n_nodes=1 + seed % 3, radius=(120.0, 330.0))
    np.testing.assert_array_equal(safe_first_commands(inst), brute_safe(inst))


def head_on():
    """Two UAVs 157 m apart flying at each other near a node: some own first commands
    are unsafe (the other may come straight on), some are safe (climbing away)."""
    from covert_nmpc.model import ModelParams, PlanningInstance

    states = np.array([[0.0, 0.0, 150.0, 0.0, 0.0], [157.0, 0.0, 150.0, 0.0, np.pi]])
    traj = np.zeros((1, 4, 3))
    traj[0, :, 0] = 78.5
    traj[0, :, 1] = 150.0
    return PlanningInstance(ModelParams(), 0, states, np.array([160.0, 140.0]), np.zeros(2), traj, np.zeros(1))


def test_head_on_mask():
    inst = head_on()
    mask = safe_first_commands(inst)
    np.testing.assert_array_equal(mask, brute_safe(inst))
    assert mask.any() and not mask.all(), mask


def test_the_shared_checker_enforces_it_only_when_asked():
    inst = head_on()
    mask = safe_first_commands(inst)
    grid = ControlGrid(inst.params)
    unsafe = int(np.flatnonzero(~mask)[0])
    controls = grid.controls(np.array([[unsafe] * 3, [4] * 3]))
    plain = score_plan(inst, controls)
    strict = score_plan(inst.replace(first_step_safe=True), controls)
    assert not strict.feasible
    assert any(v.constraint.value.startswith("first_step") for v in strict.violations)
    assert all(not v.constraint.value.startswith("first_step") for v in plain.violations)
    collision, snr_db = first_step_margins(inst, step(inst.uav_states[0], grid.commands[unsafe], 1.0)[:3])
    assert min(collision.min(initial=np.inf), snr_db.min()) < 0


def test_instance_round_trip_keeps_the_flag(tmp_path):
    inst = random_instance(np.random.default_rng(1)).replace(first_step_safe=True)
    inst.save(tmp_path / "i.json")
    from covert_nmpc.model import PlanningInstance

    assert PlanningInstance.load(tmp_path / "i.json").first_step_safe


def brute_margins(instance, own) -> tuple[np.ndarray, np.ndarray]:
    """The first-step margins of the planner at ``own`` by loops: the collision margin of
    every other UAV's every grid command, and the SNR margin of each node as the minimum
    over every combination of the others' commands (enumerated, not split per UAV)."""
    p = instance.params
    grid = ControlGrid(p)
    i = instance.planner
    others = [h for h in range(instance.n_uavs) if h != i]
    node = instance.node_trajectories[:, 1, :]
    D, E = instance.uav_margins, instance.node_margins
    reach = {h: [step(instance.uav_states[h], grid.commands[k], p.tau, p.g)[:3] for k in range(grid.size)] for h in others}
    collision = [float(np.linalg.norm(own - reach[h][k])) - (p.S0 + D[h]) for h in others for k in range(grid.size)]
    snr_db = np.full(instance.n_nodes, np.inf)
    for combo in itertools.product(range(grid.size), repeat=len(others)):
        F = snr(np.linalg.norm(own - node, axis=1) + E, p)
        for h, k in zip(others, combo):
            F = F + snr(np.linalg.norm(reach[h][k] - node, axis=1) + D[h] + E, p)
        snr_db = np.minimum(snr_db, 10 * np.log10(F) - p.C_db)
    return np.array(collision), np.where(instance.transmitting[:, 1] > 0, snr_db, np.inf)


@pytest.mark.parametrize("seed", range(6))
def test_first_step_margins_match_enumeration(seed):
    """The margin values (not only their signs, which the mask test checks) against loops."""
    rng = np.random.default_rng(50 + seed)
    inst = random_instance(rng, n_uavs=2 + seed % 2, n_nodes=1 + seed % 3, radius=(120.0, 330.0), robust=True)
    if seed == 0:  # node 0 silent at l = 1: no first-step SNR row for it
        schedule = np.ones((inst.n_nodes, inst.L + 1))
        schedule[0, 1] = 0.0
        inst = inst.replace(schedule=schedule)
    own = rng.uniform(-200, 200, 3) + [0.0, 0.0, 150.0]
    collision, snr_db = first_step_margins(inst, own)
    ref_collision, ref_snr = brute_margins(inst, own)
    np.testing.assert_allclose(collision, ref_collision, rtol=0, atol=1e-9)
    np.testing.assert_allclose(snr_db, ref_snr, rtol=0, atol=1e-9)


def test_head_on_margin_by_hand():
    """Both UAVs flying straight on at 30 m/s for one slot end 157 - 60 = 97 m apart:
    the collision margin of the other's straight command (grid index 4) is 97 - 100 m."""
    inst = head_on()
    straight = ControlGrid(inst.params).index(1, 0, 0)
    assert straight == 4
    collision, _ = first_step_margins(inst, np.array([30.0, 0.0, 150.0]))
    assert collision[straight] == pytest.approx(-3.0, abs=1e-9)
    # the other's hardest climb/turn commands end further away: only the straight one is closest
    assert int(np.argmin(collision)) == straight
