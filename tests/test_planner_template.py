"""Honesty by construction: ``Planner.plan`` is a template that every backend goes
through (re-scoring, the shared check, the fallback with the run's weights)."""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from covert_nmpc.model import ModelParams, ViolationWeights, score_plan
from covert_nmpc.model.specs import Layer
from covert_nmpc.planners import Planner, PlannerContext, PlanStatus, SearchOutcome, backend_names, get_backend, make_planner
from covert_nmpc.planners.budget import ProblemSize
from covert_nmpc.planners.fallback import fallback_plan
from tests.support.factories import hand_instance, options_with_memory_limit, stationary_nodes

BACKENDS = backend_names()
#: Weights that would prefer breaking (12), the mean distance, to breaking (7), the SNR,
#: if layers were traded (they are not: docs/model.md section 7).
SNR_FIRST = ViolationWeights(snr_per_db=1000.0, avg_distance_per_m=0.001)
#: Weights inside the safety layer: keep the band and come closer, or the reverse.
ALTITUDE_FIRST = ViolationWeights(altitude_per_m=1000.0, collision_per_m=0.001)
SEPARATION_FIRST = ViolationWeights(altitude_per_m=0.001, collision_per_m=1000.0)


def tradeoff_instance(S: float = 400.0):
    """With S_h = 400 m no plan keeps both (7) and (12): the UAVs are 350 m from the
    node; the fallback keeps (7), the higher layer, and breaks (12). With S_h = 100 m
    the fallback rule finds a feasible plan."""
    p = ModelParams(L=2)
    states = [[350.0, 0.0, 150.0, 0.0, np.pi / 2], [-350.0, 0.0, 150.0, 0.0, -np.pi / 2]]
    return hand_instance(p, states, stationary_nodes(p, [[0.0, 0.0]]), S=[S, S])


def crowded_instance():
    """Two UAVs 50 m apart side by side (S_0 = 100 m) in a 10 m altitude band: turning
    (radius 168 m) cannot part them in two slots, climbing or diving leaves the band,
    so every plan trades altitude against separation, inside the safety layer."""
    p = ModelParams(L=2, Z_min=60.0, Z_max=70.0)
    states = [[0.0, 25.0, 65.0, 0.0, 0.0], [0.0, -25.0, 65.0, 0.0, 0.0]]
    return hand_instance(p, states, stationary_nodes(p, [[30.0, 0.0]]), S=[10.0, 10.0])


def diving_plan(instance) -> np.ndarray:
    """Full speed, nose down at every slot: below Z_min within L slots (infeasible)."""
    p = instance.params
    plan = np.tile([p.V_max, -p.U_max, 0.0], (instance.n_uavs, instance.L, 1))
    assert not score_plan(instance, plan).feasible
    return plan


def snr_violation(instance, controls) -> float:
    margins = score_plan(instance, controls).margins
    return float(np.sum(np.maximum(-margins.snr, 0.0)))


def test_a_backend_cannot_override_plan():
    with pytest.raises(TypeError, match="overrides Planner.plan; implement search"):

        class Sneaky(Planner):  # noqa: F841  (refused at definition)
            def plan(self, instance, seed_controls=None):
                raise AssertionError("never called")

            def search(self, instance, seed_controls):
                raise AssertionError("never called")


def test_a_search_must_return_an_outcome():
    class ReturnsAPlan(Planner):
        def search(self, instance, seed_controls):
            return make_planner("tree-exact", PlannerContext()).plan(instance)

    with pytest.raises(TypeError, match="not a SearchOutcome"):
        ReturnsAPlan(PlannerContext()).plan(tradeoff_instance())


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_lying_search_is_corrected_for_every_backend(backend):
    """Whatever a backend's search claims, plan() reports what the shared model says."""
    instance = tradeoff_instance()
    planner = make_planner(backend, PlannerContext())
    lie = diving_plan(instance)
    planner.search = lambda inst, seed: SearchOutcome(lie, PlanStatus.OPTIMAL, message="trust me")
    result = planner.plan(instance)
    assert result.status is PlanStatus.INFEASIBLE and result.fallback
    assert "failed the shared check" in result.message and "trust me" in result.message
    np.testing.assert_array_equal(result.controls, fallback_plan(instance, lie)[0])
    assert result.objective == score_plan(instance, result.controls).objective
    # a feasible plan claimed optimal keeps its claim, with the exact J (no claimed objective exists)
    easy = tradeoff_instance(S=100.0)
    good = fallback_plan(easy)[0]
    assert score_plan(easy, good).feasible
    planner.search = lambda inst, seed: SearchOutcome(good, PlanStatus.OPTIMAL)
    honest = planner.plan(easy)
    assert honest.status is PlanStatus.OPTIMAL and not honest.fallback
    np.testing.assert_array_equal(honest.controls, good)
    assert honest.objective == score_plan(easy, good).objective


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_planner_refuses_by_the_estimate_on_its_registry_entry(backend):
    spec = get_backend(backend)
    options = spec.options_type()
    planner = make_planner(backend, PlannerContext(), options)
    size = ProblemSize.of_instance(tradeoff_instance())
    assert planner.work_estimate(size) == spec.work_estimate(size, options)


@pytest.mark.parametrize("backend", [b for b in BACKENDS if get_backend(b).capabilities.enforces_constraints])
def test_the_fallback_weights_reach_every_backend_on_an_infeasible_instance(backend):
    instance = crowded_instance()
    high = make_planner(backend, PlannerContext(fallback_weights=ALTITUDE_FIRST)).plan(instance)
    close = make_planner(backend, PlannerContext(fallback_weights=SEPARATION_FIRST)).plan(instance)
    assert high.status is close.status is PlanStatus.INFEASIBLE and high.fallback and close.fallback
    assert not np.array_equal(high.controls, close.controls), "the weights did not change the fallback plan"
    m_high, m_close = score_plan(instance, high.controls).margins, score_plan(instance, close.controls).margins
    assert np.min(m_high.altitude) >= 0.0 > np.min(m_close.altitude)
    assert np.sum(np.maximum(-m_close.collision, 0.0)) < np.sum(np.maximum(-m_high.collision, 0.0))
    assert close.total_violation == pytest.approx(float(m_close.total_violation(SEPARATION_FIRST)))


@pytest.mark.parametrize("backend", [b for b in BACKENDS if get_backend(b).capabilities.enforces_constraints])
def test_the_fallback_weights_never_trade_one_layer_for_another(backend):
    """SNR_FIRST makes (12) almost free against (7): surveillance comes first with any
    weights, so both fallbacks keep (7) and break (12)."""
    instance = tradeoff_instance()
    default = make_planner(backend, PlannerContext()).plan(instance)
    weighted = make_planner(backend, PlannerContext(fallback_weights=SNR_FIRST)).plan(instance)
    assert default.status is weighted.status is PlanStatus.INFEASIBLE and default.fallback and weighted.fallback
    assert snr_violation(instance, default.controls) == snr_violation(instance, weighted.controls) == 0.0
    assert default.given_up is weighted.given_up is Layer.AVERAGE_DISTANCE


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_fallback_weights_reach_every_backend_when_it_is_refused(backend):
    """The template's refusal (beyond the memory limit) falls back with the run's weights too."""
    instance = crowded_instance()
    options = options_with_memory_limit(backend, 1e-9)
    high = make_planner(backend, PlannerContext(fallback_weights=ALTITUDE_FIRST), options).plan(instance)
    close = make_planner(backend, PlannerContext(fallback_weights=SEPARATION_FIRST), options).plan(instance)
    assert high.status is close.status is PlanStatus.FAILED and "refused" in close.message
    np.testing.assert_array_equal(close.controls, fallback_plan(instance, None, SEPARATION_FIRST)[0])
    assert not np.array_equal(high.controls, close.controls)


def _solve(*args: str) -> dict:
    done = subprocess.run([sys.executable, "-m", "covert_nmpc.cli", "solve", *args, "--json"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_solve_config_honours_the_fallback_table(tmp_path):
    instance = crowded_instance()
    path = tmp_path / "step.json"
    instance.save(path)
    config = tmp_path / "opts.toml"
    config.write_text("[planner.fallback]\naltitude_per_m = 0.001\ncollision_per_m = 1000.0\n")
    plain = _solve(str(path), "--backend", "tree-exact")
    weighted = _solve(str(path), "--backend", "tree-exact", "--config", str(config))
    assert plain["status"] == weighted["status"] == "infeasible"
    np.testing.assert_array_equal(np.array(plain["controls"]), fallback_plan(instance)[0])
    np.testing.assert_array_equal(np.array(weighted["controls"]), fallback_plan(instance, None, SEPARATION_FIRST)[0])
    assert plain["controls"] != weighted["controls"]
    # beside a backend table, and in a whole scenario file, the same
    config.write_text("[planner.tree-exact]\nmax_nodes = 1000000\n\n[planner.fallback]\naltitude_per_m = 0.001\ncollision_per_m = 1000.0\n")
    assert _solve(str(path), "--backend", "tree-exact", "--config", str(config))["controls"] == weighted["controls"]


def test_the_example_backend_of_the_docs_works(tmp_path):
    """docs/backends.md: its example backend plans through the template."""
    text = (Path(__file__).parents[1] / "docs" / "backends.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    namespace: dict = {"__name__": "docs_example"}
    exec(compile(code, "docs/backends.md", "exec", dont_inherit=True), namespace)
    spec = namespace["SPEC"]
    planner = spec.factory(PlannerContext(), spec.options_type())
    straight = np.tile([30.0, 0.0, 0.0], (2, 2, 1))
    easy, hard = tradeoff_instance(S=100.0), tradeoff_instance()
    assert score_plan(easy, straight).feasible and not score_plan(hard, straight).feasible
    result = planner.plan(easy)
    assert result.status is PlanStatus.FEASIBLE and not result.fallback and result.message == "straight ahead"
    assert result.objective == score_plan(easy, straight).objective
    result = planner.plan(hard)
    assert result.status is PlanStatus.INFEASIBLE and result.fallback and "straight ahead" in result.message
    np.testing.assert_array_equal(result.controls, fallback_plan(hard, straight)[0])
