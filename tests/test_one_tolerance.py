"""One feasibility tolerance (the shared model's FEASIBILITY_TOL) for the planners and
the truth, and one agreement tolerance for first commands."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from comparisons.experiments.shadow import ShadowRecorder
from covert_nmpc.config.planner_file import load_planner_options
from covert_nmpc.config.scenario import load_scenario, parse_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.model import FEASIBILITY_TOL, ModelParams, score_plan
from covert_nmpc.model.agreement import COMMAND_AGREEMENT_TOL, commands_agree
from covert_nmpc.nmpc import NmpcOptions, NmpcOrchestration, NmpcPlanner, NmpcSolverOptions
from covert_nmpc.planners import PlannerContext
from covert_nmpc.sim.disagreement import analyse_disagreement
from covert_nmpc.model.specs import ALTITUDE
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation
from tests.support.factories import bare_preset_text, hand_instance, stationary_nodes

#: Between the one tolerance (1e-9) and the NMPC's former check_tol (1e-6).
SMALL_BREAK = 5e-7


def level_instance(below: float):
    """Two UAVs in level flight, UAV 0 ``below`` m under Z_min: flying straight keeps
    it there at every slot; every other constraint holds."""
    p = ModelParams(L=3)
    states = [[250.0, 0.0, p.Z_min - below, 0.0, np.pi / 2], [-250.0, 0.0, 150.0, 0.0, -np.pi / 2]]
    return hand_instance(p, states, stationary_nodes(p, [[0.0, 0.0]]), S=[160.0, 140.0])


def straight(instance) -> np.ndarray:
    return np.tile([instance.params.V_max, 0.0, 0.0], (instance.n_uavs, instance.L, 1))


def test_the_nmpc_returns_no_plan_outside_the_shared_tolerance():
    """With no NLP iteration only the starting plans count: the seed, 5e-7 m under
    Z_min, was accepted at check_tol = 1e-6; at the one tolerance it is not."""
    instance = level_instance(SMALL_BREAK)
    seed = straight(instance)
    margins = score_plan(instance, seed).margins
    assert float(np.min(margins.altitude)) == pytest.approx(-SMALL_BREAK, abs=1e-9)
    result = NmpcPlanner(PlannerContext(), NmpcOptions(solver=NmpcSolverOptions(max_iter=0), orchestration=NmpcOrchestration(retry=False, warm_start=False, time_budget_s=None))).plan(instance, seed)
    assert not np.array_equal(result.controls, seed), result.message
    assert score_plan(instance, result.controls, FEASIBILITY_TOL).feasible == result.status.ok


OLD_FILE = '[planner]\nbackend = "nmpc"\n\n[planner.nmpc]\ncheck_tol = 1e-6\n'


def test_an_old_check_tol_is_refused_naming_what_replaced_it(tmp_path):
    with pytest.raises(InputError) as err:
        parse_scenario(bare_preset_text("paper-case1").replace('backend = "tree-paper"', 'backend = "nmpc"') + "\n[planner.nmpc]\ncheck_tol = 1e-6\n")
    assert err.value.field == "planner.nmpc.check_tol"
    assert "removed" in err.value.message and "FEASIBILITY_TOL" in err.value.message and "planner.nmpc.nlp.backoff" in err.value.message
    path = tmp_path / "opts.toml"
    path.write_text(OLD_FILE)
    with pytest.raises(InputError) as err:
        load_planner_options(path, "nmpc")
    assert err.value.field == "planner.nmpc.check_tol" and "backoff" in err.value.message


def test_the_truth_is_judged_at_the_shared_tolerance():
    """A UAV 5e-7 m under Z_min breaks (2) in the metrics too."""
    log = Simulation(parse_scenario(bare_preset_text("paper-case1")).with_backend("random").with_run(slots=3)).run()
    p = ModelParams(**log.meta["params"])
    log.uav_states[1:, :, 2] = 150.0
    assert compute_metrics(log).violations(ALTITUDE) == 0
    log.uav_states[2, 0, 2] = p.Z_min - SMALL_BREAK
    assert compute_metrics(log).violations(ALTITUDE) == 1


# -- one agreement tolerance ------------------------------------------------------------
def test_commands_agree_within_a_thousandth_of_each_bound():
    p = ModelParams()
    base = np.array([25.0, 0.2, -0.1])
    for k, bound in enumerate((p.V_max, p.U_max, p.Phi_max)):
        close, far = base.copy(), base.copy()
        close[k] += 0.5 * COMMAND_AGREEMENT_TOL * bound
        far[k] += 2.0 * COMMAND_AGREEMENT_TOL * bound
        assert commands_agree(base, close, p) and not commands_agree(base, far, p)
    assert COMMAND_AGREEMENT_TOL == 1e-3


def _first_slot(scenario):
    records = []
    Simulation(scenario.with_run(slots=1)).run(on_slot=records.append)
    return records[0]


def _nudged(result, uav: int, share: float, params):
    """``result`` with UAV ``uav``'s first speed lowered by ``share`` of V_max."""
    controls = result.controls.copy()
    controls[uav, 0, 0] -= share * params.V_max
    return dataclasses.replace(result, controls=controls)


@pytest.mark.parametrize("share, agrees", [(0.5 * COMMAND_AGREEMENT_TOL, True), (2.0 * COMMAND_AGREEMENT_TOL, False)])
def test_shadow_and_disagreement_use_the_one_agreement_tolerance(share, agrees):
    scenario = load_scenario("paper-case2").with_backend("tree-exact")
    record = _first_slot(scenario)
    recorder = ShadowRecorder(scenario, ["tree-exact"])
    instance, flown = record.instances[0], record.results[0]
    recorder._store(0, 0, 0, instance, flown, flown.solve_time_s)
    recorder._store(0, 0, 1, instance, _nudged(flown, 0, share, scenario.model), 0.0)
    assert bool(recorder.data.agrees[0, 0, 1]) is agrees
    assert recorder.data.meta["agree_tol"] == COMMAND_AGREEMENT_TOL
    # the decentralised guarantee: UAV 1's plan for UAV 0 nudged the same way
    log = Simulation(scenario.with_run(slots=1)).run()
    log.plans[0, 1, 0, 0] = log.commands[0, 0] - np.array([share * scenario.model.V_max, 0.0, 0.0])
    log.plans[0, 0, 1, 0] = log.commands[0, 1]
    result = analyse_disagreement(log)
    assert result["first_commands_compared"] == 2
    assert result["first_commands_differing"] == (0 if agrees else 1)
