"""Compiled NLP functions (``jit``): the same plans as CasADi's virtual machine, compiled
once per NLP, and a plain note (no exception) when no compiler is there."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.nmpc import NlpSolver, NmpcBuild, NmpcOptions, NmpcOrchestration, NmpcPlanner, NmpcSolverOptions
from covert_nmpc.nmpc import compiled
from covert_nmpc.nmpc import solver as solver_module
from covert_nmpc.planners import PlannerContext, PlanStatus
from tests.support.factories import random_instance
from tests.test_nmpc_backend import assert_honest


def test_without_a_compiler_the_virtual_machine_is_used(monkeypatch, tmp_path):
    monkeypatch.setattr(compiled.shutil, "which", lambda name: None)
    inst = random_instance(np.random.default_rng(21), 2, 1)
    jit = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(warm_start=False), build=NmpcBuild(jit=True, jit_cache_dir=str(tmp_path)))).plan(inst)
    plain = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(warm_start=False))).plan(inst)
    assert "no C compiler" in jit.message and list(tmp_path.iterdir()) == []
    np.testing.assert_array_equal(jit.controls, plain.controls)


def test_default_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compiled.default_cache_dir() == tmp_path / "covert_nmpc" / "nlp"


@pytest.mark.slow
@pytest.mark.parametrize("solver", [NlpSolver.IPOPT, NlpSolver.FATROP])
def test_compiled_nlp_gives_the_plans_of_the_virtual_machine(solver, tmp_path):
    """One compile of a 2-UAV, 1-node NLP: about 3 s (IPOPT) and 9 s (fatrop, stage-wise)."""
    inst = random_instance(np.random.default_rng(22), 2, 1)
    options = NmpcOptions(solver=NmpcSolverOptions(name=solver), orchestration=NmpcOrchestration(warm_start=False, time_budget_s=None), build=NmpcBuild(jit=True, jit_cache_dir=str(tmp_path)))
    jit = NmpcPlanner(PlannerContext(), options).plan(inst)
    plain = NmpcPlanner(PlannerContext(), NmpcOptions(solver=NmpcSolverOptions(name=solver), orchestration=NmpcOrchestration(warm_start=False, time_budget_s=None))).plan(inst)
    assert jit.status is plain.status is PlanStatus.FEASIBLE
    assert_honest(inst, jit)
    np.testing.assert_allclose(jit.controls, plain.controls, rtol=0, atol=1e-8)
    libraries = list(tmp_path.glob("nmpc_*.so"))
    assert len(libraries) == 1
    stamp = libraries[0].stat().st_mtime_ns
    again = NmpcPlanner(PlannerContext(), options).plan(inst)  # a new planner finds it in the cache
    assert libraries[0].stat().st_mtime_ns == stamp and len(list(tmp_path.glob("nmpc_*.so"))) == 1
    np.testing.assert_array_equal(again.controls, jit.controls)


def test_an_unreadable_cached_library_falls_back_to_the_virtual_machine(monkeypatch, tmp_path):
    broken = tmp_path / "nmpc_broken.so"
    broken.write_bytes(b"not a shared library")
    monkeypatch.setattr(solver_module, "compiled_library", lambda solver, cache_dir: (str(broken), ""))
    inst = random_instance(np.random.default_rng(23), 2, 1)
    result = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(warm_start=False), build=NmpcBuild(jit=True))).plan(inst)
    plain = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(warm_start=False))).plan(inst)
    assert "could not load" in result.message
    np.testing.assert_array_equal(result.controls, plain.controls)
