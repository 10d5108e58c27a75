"""One feasibility tolerance (the shared model's FEASIBILITY_TOL) for the planners and the truth."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.config.planner_file import load_planner_options
from covert_nmpc.config.scenario import parse_scenario, preset_text
from covert_nmpc.errors import InputError
from covert_nmpc.model import FEASIBILITY_TOL, ModelParams, score_plan
from covert_nmpc.nmpc import NmpcOptions, NmpcPlanner
from covert_nmpc.planners import PlannerContext
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation
from tests.factories import hand_instance, stationary_nodes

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
    result = NmpcPlanner(PlannerContext(), NmpcOptions(max_iter=0, retry=False, warm_start=False, time_budget_s=None)).plan(instance, seed)
    assert not np.array_equal(result.controls, seed), result.message
    assert score_plan(instance, result.controls, FEASIBILITY_TOL).feasible == result.status.ok


OLD_FILE = '[planner]\nbackend = "nmpc"\n\n[planner.nmpc]\ncheck_tol = 1e-6\n'


def test_an_old_check_tol_is_refused_naming_what_replaced_it(tmp_path):
    with pytest.raises(InputError) as err:
        parse_scenario(preset_text("paper-case1").replace('backend = "tree-paper"', 'backend = "nmpc"') + "\n[planner.nmpc]\ncheck_tol = 1e-6\n")
    assert err.value.field == "planner.nmpc.check_tol"
    assert "removed" in err.value.message and "FEASIBILITY_TOL" in err.value.message and "planner.nmpc.backoff" in err.value.message
    path = tmp_path / "opts.toml"
    path.write_text(OLD_FILE)
    with pytest.raises(InputError) as err:
        load_planner_options(path, "nmpc")
    assert err.value.field == "planner.nmpc.check_tol" and "backoff" in err.value.message


def test_the_truth_is_judged_at_the_shared_tolerance():
    """A UAV 5e-7 m under Z_min breaks (2) in the metrics too."""
    log = Simulation(parse_scenario(preset_text("paper-case1")).with_backend("random").with_run(slots=3)).run()
    p = ModelParams(**log.meta["params"])
    log.uav_states[1:, :, 2] = 150.0
    assert compute_metrics(log)["altitude_violations"] == 0
    log.uav_states[2, 0, 2] = p.Z_min - SMALL_BREAK
    assert compute_metrics(log)["altitude_violations"] == 1

