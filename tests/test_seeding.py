"""Seeding across horizons: the NMPC's long plan as tree-exact's incumbent, the tree's
short optimum as the NMPC's start (the hybrid's ``tree_horizon``)."""

from __future__ import annotations

import numpy as np
import pytest

from comparisons.experiments.paper_like import TIGHT_DIR
from covert_nmpc.config.tables import load_table
from covert_nmpc.errors import InputError
from covert_nmpc.model import ControlGrid, ModelParams, PlanningInstance, score_plan
from covert_nmpc.nmpc.hybrid import HybridMode, HybridOptions, HybridPlanner
from covert_nmpc.nmpc.seeding import cut_plan, extend_plan, short_instance
from covert_nmpc.planners import PlannerContext, PlanStatus
from covert_nmpc.planners.budget import ProblemSize
from tests.support.factories import random_instance
from tree_search import TreeExactOptions, solve_exact

EXACT = TreeExactOptions(max_nodes=None)


def work(result) -> tuple[float, float]:
    return result.stats["nodes"], result.stats["leaves"]


def test_a_seed_only_prunes_on_a_tight_instance():
    """Seeded with its optimum (the best incumbent there is), the search returns the same
    optimum, plan and status and does strictly less work on this tight instance."""
    inst = PlanningInstance.load(TIGHT_DIR / "tight_37_N2_M2.json")
    cold = solve_exact(inst, None, EXACT)
    seeded = solve_exact(inst, cold.controls, EXACT)
    assert cold.status is seeded.status is PlanStatus.OPTIMAL
    assert seeded.objective == cold.objective
    assert np.array_equal(seeded.controls, cold.controls) and np.array_equal(seeded.sequences, cold.sequences)
    assert seeded.stats["incumbent_seeded"] == 1.0 and "incumbent: the seed's grid projection" in seeded.message
    assert work(seeded) == (9, 258) and work(cold) == (14, 398)


def test_an_infeasible_seed_is_reported_and_ignored():
    inst = PlanningInstance.load(TIGHT_DIR / "tight_37_N2_M2.json")
    cold = solve_exact(inst, None, EXACT)
    grid = ControlGrid(inst.params)
    bad = np.repeat(grid.commands[[0]][None], inst.n_uavs, axis=0).repeat(inst.L, axis=1)  # all UAVs at the slowest command
    assert not score_plan(inst, bad).feasible
    seeded = solve_exact(inst, bad, EXACT)
    assert seeded.stats["incumbent_seeded"] == 0.0 and "incumbent ignored" in seeded.message
    assert seeded.objective == cold.objective and work(seeded) == work(cold)
    assert "incumbent_seeded" not in cold.stats


def test_short_instance_keeps_the_window_and_the_first_slots():
    inst = random_instance(np.random.default_rng(3), 2, 2, ModelParams(L=6, avg_window=3))
    short = short_instance(inst, 4)
    assert short.L == 4 and short.params.W == 3
    assert np.array_equal(short.node_trajectories, inst.node_trajectories[:, :5])
    assert short_instance(inst, 6) is inst
    whole = random_instance(np.random.default_rng(3), 2, 2, ModelParams(L=6))
    assert short_instance(whole, 4).params.W == 6  # W = the long instance's L, not the cut's


def test_extend_plan_tail_or_hold():
    short = np.arange(2 * 2 * 3, dtype=float).reshape(2, 2, 3) + 1
    held = extend_plan(short, 4)
    assert held.shape == (2, 4, 3) and np.array_equal(held[:, :2], short) and np.array_equal(held[:, 2], short[:, 1]) and np.array_equal(held[:, 3], short[:, 1])
    tail = np.full((2, 4, 3), 7.0)
    assert np.array_equal(extend_plan(short, 4, tail)[:, 2:], tail[:, 2:])
    assert np.array_equal(extend_plan(short, 4, np.zeros((2, 3, 3))), held)  # a tail of the wrong length: held
    assert np.array_equal(cut_plan(held, 2), short) and cut_plan(None, 2) is None


def long_instance(seed: int = 5, L: int = 5) -> PlanningInstance:
    return random_instance(np.random.default_rng(seed), 2, 2, ModelParams(L=L, avg_window=3))


def test_nmpc_then_tree_at_a_shorter_horizon_seeds_the_tree():
    inst = long_instance()
    planner = HybridPlanner(PlannerContext(), HybridOptions(mode=HybridMode.NMPC_THEN_TREE, horizon=5, tree_horizon=3))
    result = planner.plan(inst)
    assert result.status is PlanStatus.FEASIBLE and result.controls.shape == (2, 5, 3)
    assert result.stats["tree.horizon"] == 3.0 and "tree@L=3: optimal" in result.message
    # the tree part: tree-exact's optimum of the step's first 3 slots, the same with the
    # NMPC's plan (a fresh NMPC plans the same) cut to those slots as incumbent or without
    first = HybridPlanner(PlannerContext(), HybridOptions(horizon=5)).nmpc.plan(inst)
    alone = solve_exact(short_instance(inst, 3), None, HybridOptions().tree)
    seeded = solve_exact(short_instance(inst, 3), cut_plan(first.controls, 3), HybridOptions().tree)
    assert seeded.status is alone.status is PlanStatus.OPTIMAL
    assert seeded.objective == alone.objective and np.array_equal(seeded.controls, alone.controls)
    assert seeded.stats["incumbent_seeded"] == result.stats["tree.incumbent_seeded"]
    assert f"tree@L=3: optimal J={alone.objective:.6g}" in result.message
    assert result.objective == pytest.approx(score_plan(inst, result.controls).objective, abs=1e-12)


def test_tree_then_nmpc_starts_the_nmpc_from_the_tree_optimum():
    inst = long_instance()
    options = HybridOptions(mode=HybridMode.TREE_THEN_NMPC, horizon=5, tree_horizon=3)
    result = HybridPlanner(PlannerContext(), options).plan(inst)
    assert "tree@L=3: optimal" in result.message and "nmpc seeded: feasible" in result.message
    tree = solve_exact(short_instance(inst, 3), None, options.tree)
    seed = extend_plan(tree.controls, 5)  # no previous plan: the last command held
    grid = ControlGrid(inst.params)
    assert np.all(seed >= grid.lower) and np.all(seed <= grid.upper)  # inside the NMPC's box
    # the NMPC part was started from that seed (its own start, as its message says)
    nmpc = HybridPlanner(PlannerContext(), options).nmpc.plan(inst, seed)
    assert "start seed:" in nmpc.message
    assert result.stats["nmpc_seeded.objective"] == pytest.approx(nmpc.objective, abs=1e-12)
    assert result.objective >= nmpc.objective - 1e-12


def test_tree_horizon_option():
    assert HybridOptions(horizon=10, tree_horizon=3).tree.horizon == 3
    assert HybridOptions(horizon=10).tree.horizon == 3  # unset: the hybrid's horizon, at most 3
    assert HybridOptions(horizon=2).tree.horizon == 2
    assert HybridOptions(horizon=10, tree_horizon=10).tree.horizon == 10
    with pytest.raises(InputError) as err:
        HybridOptions(horizon=3, tree_horizon=4)
    assert err.value.field == "tree_horizon"
    with pytest.raises(InputError):
        HybridOptions(tree_horizon=0)
    loaded = load_table(HybridOptions, {"horizon": 10, "tree_horizon": 3, "mode": "both"}, "planner.hybrid")
    assert loaded.tree_horizon == 3 and loaded.tree.horizon == 3 and loaded.nmpc.horizon == 10


def test_the_memory_estimate_is_the_tree_part_at_its_own_horizon():
    """At L = 10 the tree part alone would need (K^10)^2 pair tables: refused; with a
    tree horizon of 3 (the default at long horizons) the hybrid plans."""
    size = ProblemSize(2, 2, 10, 9)
    planner = HybridPlanner(PlannerContext(), HybridOptions(horizon=10, tree_horizon=10))
    assert planner.work_estimate(size).bytes > 1e15
    short = HybridPlanner(PlannerContext(), HybridOptions(horizon=10, tree_horizon=3)).work_estimate(size)
    assert short.bytes < 1e10
    assert HybridPlanner(PlannerContext(), HybridOptions(horizon=10)).work_estimate(size).bytes == short.bytes
