"""The hybrid backend: never below tree-exact, honest in every mode."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.config.tables import load_table
from covert_nmpc.errors import InputError
from covert_nmpc.model import score_plan
from covert_nmpc.nmpc import AbsMode, NlpSolver
from covert_nmpc.nmpc.hybrid import HybridMode, HybridOptions, HybridPlanner
from covert_nmpc.planners import PlannerContext, PlanStatus, make_planner
from tests.support.factories import random_instance
from tests.test_nmpc_backend import assert_honest, far_instance
from tree_search.backends import solve_exact


@pytest.mark.parametrize("mode", list(HybridMode))
def test_hybrid_is_never_below_tree_exact(mode):
    planner = HybridPlanner(PlannerContext(), HybridOptions(mode=mode))
    rng = np.random.default_rng(30 + list(HybridMode).index(mode))
    compared = 0
    for _ in range(5):
        inst = random_instance(rng, int(rng.integers(1, 4)), int(rng.integers(1, 4)))
        tree = solve_exact(inst)
        result = planner.plan(inst)
        assert_honest(inst, result)
        if tree.status.ok:
            compared += 1
            assert result.status is PlanStatus.FEASIBLE
            assert result.objective >= tree.objective - 1e-12
    assert compared >= 3


def test_tree_then_nmpc_reports_both_parts():
    inst = random_instance(np.random.default_rng(40), 2, 2)
    result = HybridPlanner(PlannerContext()).plan(inst)
    assert "tree: optimal" in result.message and "nmpc seeded" in result.message
    assert result.stats["nmpc_seeded.objective"] >= result.stats["tree.objective"] - 1e-12
    assert result.objective == pytest.approx(score_plan(inst, result.controls).objective, abs=1e-12)


def test_sign_fix_part_is_seeded_by_the_grid_optimum_and_kept_when_better():
    inst = random_instance(np.random.default_rng(41), 2, 2)
    plain = HybridPlanner(PlannerContext()).plan(inst)
    both = HybridPlanner(PlannerContext(), HybridOptions(sign_fix=True)).plan(inst)
    assert_honest(inst, both)
    assert "nmpc sign-fix seeded: feasible" in both.message and "nmpc sign-fix seeded" not in plain.message
    parts = [both.stats[f"{key}.objective"] for key in ("tree", "nmpc_seeded", "nmpc_sign-fix_seeded")]
    assert both.objective == pytest.approx(max(parts), abs=1e-12)
    assert both.stats["nmpc_seeded.objective"] == pytest.approx(plain.stats["nmpc_seeded.objective"], abs=1e-12)
    assert both.objective >= plain.objective - 1e-12


def test_hybrid_infeasible_instance_gives_the_fallback():
    inst = far_instance()
    result = HybridPlanner(PlannerContext(), HybridOptions(mode=HybridMode.BOTH)).plan(inst)
    assert result.status is PlanStatus.INFEASIBLE and result.fallback
    assert_honest(inst, result)


def test_registry_and_options():
    assert isinstance(make_planner("hybrid", PlannerContext()), HybridPlanner)
    assert HybridOptions(mode="both").mode is HybridMode.BOTH
    fatrop = load_table(HybridOptions, {"nmpc": {"solver": {"name": "fatrop"}}}, "planner.hybrid")
    assert fatrop.nmpc_part().solver.name is NlpSolver.FATROP and fatrop.nmpc_part(AbsMode.SIGN_FIX).solver.name is NlpSolver.FATROP
    bad = (
        ("mode", "sideways"), ("nmpc.orchestration.n_starts", 0), ("tree.max_nodes", 0), ("nmpc.orchestration.time_budget_s", -1.0),
        ("sign_fix", "yes"), ("nmpc.solver.name", "snopt"), ("nmpc.build.jit", 1),
    )
    for key, value in bad:
        table: dict = {}
        *tables, last = key.split(".")
        sub = table
        for name in tables:
            sub = sub.setdefault(name, {})
        sub[last] = value
        with pytest.raises(InputError) as err:
            load_table(HybridOptions, table, "planner.hybrid")
        assert err.value.field == f"planner.hybrid.{key}" and repr(value) in err.value.message
