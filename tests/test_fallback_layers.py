"""The safety-first fallback (docs/model.md section 7): layers chosen lexicographically,
the NMPC's own fallback in its box, and the layer given up in the result, log and metrics."""

from __future__ import annotations

import numpy as np
import pytest

from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.model import ModelParams, ViolationWeights, constraint_margins, score_plan
from covert_nmpc.model.constraints import lexicographic_best, lexicographically_better
from covert_nmpc.model.plan import plan_tracks
from covert_nmpc.model.specs import Layer, registered_constraints
from covert_nmpc.nmpc.backend import NmpcPlanner
from covert_nmpc.nmpc.hybrid import HybridPlanner
from covert_nmpc.nmpc.options import FallbackMode, NmpcOptions, NmpcOrchestration
from covert_nmpc.planners.base import PlannerContext, PlanStatus
from covert_nmpc.planners.fallback import fallback_plan
from covert_nmpc.sim.log import GIVEN_UP_UNKNOWN, SimLog
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.simulator import Simulation
from tests.support.factories import hand_instance, stationary_nodes


def _low_climber():
    """One UAV 2 m above Z_min, descending at theta = -0.35, a node below it, one slot:
    holding theta (mu = 0) ends 8.3 m below the band with the SNR met (26.9 dB >= 26 dB);
    climbing (mu = U_max) keeps the band and misses C by 1.75 dB."""
    p = ModelParams(L=1, C_db=26.0)
    return hand_instance(p, [[0.0, 0.0, 62.0, -0.35, 0.0]], stationary_nodes(p, [[0.0, 0.0]]), S=np.array([1.0]))


def test_fallback_keeps_the_band_where_the_weighted_sum_trades_it_for_decibels():
    inst = _low_climber()
    controls, _, score = fallback_plan(inst)
    assert np.min(score.margins.altitude) >= 0.0  # safety first: the band holds
    assert controls[0, 0, 1] == inst.params.U_max
    assert score.given_up is Layer.SURVEILLANCE
    # the old rule's weighted sum prefers the plan that leaves the band: the rules disagree here
    hold = controls.copy()
    hold[0, 0, 1] = 0.0
    held = score_plan(inst, hold)
    assert np.min(held.margins.altitude) == pytest.approx(-8.3, abs=0.1) and np.min(held.margins.snr) >= 0.0
    assert held.margins.total_violation() < score.margins.total_violation()
    assert held.given_up is Layer.SAFETY


def test_layer_violations_add_per_unit_weights_inside_a_layer_only():
    inst = _low_climber()
    tracks = plan_tracks(inst, np.array([[[30.0, 0.0, 0.0]]]))
    m = constraint_margins(tracks, inst)
    w = ViolationWeights(altitude_per_m=2.0, snr_per_db=7.0)
    layers = m.layer_violations(w)
    assert layers.shape == (len(Layer),)
    assert layers[0] == pytest.approx(2.0 * -np.min(m.altitude)) and layers[1] == 0.0 and layers[2] == 0.0
    assert {spec.layer for spec in registered_constraints()} == set(Layer)


def test_lexicographic_best_and_ties():
    layers = np.array([[1.0, 0.0, 0.0], [0.5, 9.0, 9.0], [0.5, 2.0, 0.0], [0.5 + 1e-9, 2.0, 0.0]])
    J = np.array([9.0, 9.0, 1.0, 5.0])
    assert lexicographic_best(layers, J) == 3  # 1e-9 more safety is a tie: the larger J wins
    assert lexicographic_best(layers[:3], J[:3]) == 2  # least safety, then least surveillance, J last
    assert lexicographic_best(layers[[2, 2]], J[[2, 2]]) == 0  # equal: the first
    assert lexicographically_better(layers[2], 1.0, layers[0], 9.0) and not lexicographically_better(layers[0], 9.0, layers[2], 1.0)
    assert lexicographically_better(layers[3], 5.0, layers[2], 1.0)


def _theta_bound_climber():
    """One UAV 4 m below Z_max climbing at theta = 0.3 with theta_max = 0.35 and an SNR
    nobody can meet (C = 60 dB): every grid plan leaves the band or the envelope (the
    only commands that turn down give theta = -0.7), the box has mu = -0.65 (theta =
    -0.35) which keeps both."""
    p = ModelParams(theta_max=0.35, C_db=60.0)
    return hand_instance(p, [[0.0, 0.0, 236.0, 0.3, 0.0]], stationary_nodes(p, [[0.0, 0.0]]), S=np.array([1.0]))


@pytest.mark.parametrize("planner", ["nmpc", "hybrid"])
def test_nmpc_fallback_respects_theta_max_where_the_grid_fallback_cannot(planner):
    inst = _theta_bound_climber()
    grid = fallback_plan(inst)[2]
    assert grid.given_up is Layer.SAFETY and np.max(np.abs(grid.tracks[0, 1:, 3])) > inst.params.theta_max + 0.3
    backend = NmpcPlanner(PlannerContext()) if planner == "nmpc" else HybridPlanner(PlannerContext())
    result = backend.plan(inst)
    assert result.status is PlanStatus.INFEASIBLE and result.fallback and result.sequences is None
    score = score_plan(inst, result.controls)
    assert np.max(np.abs(score.tracks[0, 1:, 3])) <= inst.params.theta_max  # inside the envelope
    assert np.min(score.margins.altitude) >= 0.0  # and inside the band
    assert result.given_up is Layer.SURVEILLANCE and result.to_json_dict(0)["given_up"] == "surveillance"


@pytest.mark.parametrize("mode", [FallbackMode.LAYERED, FallbackMode.WEIGHTED])
def test_both_fallback_nlps_keep_safety(mode):
    inst = _theta_bound_climber()
    result = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(fallback=mode))).plan(inst)
    assert result.given_up is Layer.SURVEILLANCE and result.stats["own_fallback"] == 1.0
    assert result.stats["fallback_nlp_solves"] >= 1


def test_grid_fallback_mode_flies_the_grid_plan():
    inst = _theta_bound_climber()
    result = NmpcPlanner(PlannerContext(), NmpcOptions(orchestration=NmpcOrchestration(fallback="grid"))).plan(inst)
    np.testing.assert_array_equal(result.controls, fallback_plan(inst)[0])
    assert result.given_up is Layer.SAFETY
    with pytest.raises(InputError) as err:
        NmpcOrchestration(fallback="lexicographic")
    assert err.value.field == "fallback" and "'lexicographic'" in err.value.message


def test_solve_says_which_layer_its_plan_gave_up(tmp_path, capsys):
    from covert_nmpc.cli import main

    path = tmp_path / "climber.json"
    _theta_bound_climber().save(path)
    assert main(["solve", str(path), "--backend", "tree-exact"]) == 0
    assert ", fallback plan, layer given up: safety" in capsys.readouterr().out.splitlines()[1]
    assert main(["solve", str(path), "--backend", "nmpc"]) == 0
    assert ", fallback plan, layer given up: surveillance" in capsys.readouterr().out.splitlines()[1]


def test_the_layer_given_up_is_logged_counted_and_old_logs_load(tmp_path):
    # paper-case1, tree-exact: in slot 4 UAV 2's estimate of UAV 1 leaves the robust band whatever it does
    log = Simulation(load_scenario("paper-case1").with_backend("tree-exact").with_run(slots=6)).run()
    assert log.fallback[4, 1] and log.given_up[4, 1] == Layer.SAFETY.code
    assert np.all((log.given_up == 0) == ~log.fallback)  # tree-exact: every infeasible step flies the fallback
    log.save(tmp_path / "log.npz")
    back = SimLog.load(tmp_path / "log.npz")
    np.testing.assert_array_equal(back.given_up, log.given_up)
    m = compute_metrics(back).to_dict()
    assert set(m["given_up_slots"]) == {layer.value for layer in Layer}
    assert sum(m["given_up_slots"].values()) == m["fallback_slots"] and m["given_up_slots"]["safety"] >= 1
    assert m["per_uav"][1]["given_up_slots"]["safety"] >= 1
    # a log written before the layers were logged
    with np.load(tmp_path / "log.npz") as data:
        arrays = {name: data[name] for name in data.files if name != "given_up"}
    np.savez_compressed(tmp_path / "old.npz", **arrays)
    old = SimLog.load(tmp_path / "old.npz")
    np.testing.assert_array_equal(old.given_up, np.where(log.fallback, GIVEN_UP_UNKNOWN, 0))
    assert compute_metrics(old).plans.given_up["unknown"] == m["fallback_slots"]
