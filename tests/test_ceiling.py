"""The whole-mission ceiling (comparisons/experiments/ceiling.py): one clairvoyant NLP over
every slot on the true node tracks, judged by the shared checker."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from comparisons.experiments.ceiling import CeilingOptions, flown_plan, mission_disguise, mission_instance, share_of_ceiling, solve_ceiling
from covert_nmpc.cli import main
from covert_nmpc.config.faults import FaultConfig, FaultKind
from covert_nmpc.config.scenario import load_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.model import FEASIBILITY_TOL
from covert_nmpc.model.plan import score_plan
from covert_nmpc.model.specs import AVG_DISTANCE
from covert_nmpc.sim.simulator import Simulation
from covert_nmpc.sim.truth import judge_run

SLOTS = 6
SMALL = CeilingOptions(flights=("tree-exact",), constant_starts=2, random_starts=1, hold_slots=2, slots=SLOTS)


@pytest.fixture(scope="module")
def case1_ceiling():
    return solve_ceiling(load_scenario("paper-case1"), SMALL)


def test_the_mission_instance_is_the_truth_with_zero_margins_and_every_window_of_W():
    scenario = load_scenario("paper-case1").with_run(slots=SLOTS)
    instance = mission_instance(scenario)
    log = Simulation(scenario).run()
    assert instance.L == SLOTS and instance.params.W == scenario.model.W == 3
    assert np.array_equal(instance.node_trajectories, log.node_positions.transpose(1, 0, 2))
    assert not np.any(instance.uav_margins) and not np.any(instance.node_margins)
    # the flight's average-distance margins on the mission instance are the truth's, window by window
    controls = log.commands.transpose(1, 0, 2)
    mission = score_plan(instance, controls).margins[AVG_DISTANCE]  # (N, M * E), node major
    truth = judge_run(log, FEASIBILITY_TOL)[AVG_DISTANCE].margins  # (E, N, M)
    E = SLOTS - 3 + 1
    assert truth.shape == (E, 2, 3)
    np.testing.assert_allclose(mission.reshape(2, 3, E).transpose(2, 0, 1), truth, atol=1e-9)


def test_the_ceiling_plan_passes_the_shared_checker_on_the_mission(case1_ceiling):
    result = case1_ceiling
    assert result.controls is not None and result.controls.shape == (2, SLOTS, 3)
    score = score_plan(result.instance, result.controls)
    assert score.feasible, score.violations
    assert result.objective == pytest.approx(score.objective, rel=1e-12)
    assert result.disguise == pytest.approx(mission_disguise(result.instance, result.controls), rel=1e-12)
    assert len(result.starts) == 1 + 2 + 1


def test_the_ceiling_is_at_least_the_closed_loop_flight_on_the_same_mission(case1_ceiling):
    result = case1_ceiling
    controls, disguise, horizon, _ = flown_plan(load_scenario("paper-case1"), "tree-exact", SLOTS)
    flown = score_plan(result.instance, controls)
    assert flown.feasible  # so the inequality below is one the ceiling must keep
    assert result.objective >= flown.objective
    # the flight's metrics measure the disguise the mission instance measures
    assert mission_disguise(result.instance, controls) == pytest.approx(disguise, rel=1e-12)
    (record,) = result.flights
    assert record.backend == "tree-exact" and record.horizon == horizon == 3 and record.disguise == pytest.approx(disguise)
    assert record.objective_on_mission == pytest.approx(flown.objective)


def test_share_of_the_ceiling():
    assert share_of_ceiling(27.0, 60.0) == pytest.approx(45.0)
    assert share_of_ceiling(None, 60.0) is None
    assert share_of_ceiling(27.0, None) is None
    assert share_of_ceiling(27.0, 0.0) is None


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"constant_starts": -1}, "constant_starts"),
        ({"hold_slots": 0}, "hold_slots"),
        ({"max_iter": 1.5}, "max_iter"),
        ({"flights": ("nope",)}, "flights"),
        ({"flights": ("nope@L=4",)}, "flights"),
        ({"flights": ("nmpc@L=x",)}, "flights"),
        ({"flights": ("nmpc@L=0",)}, "flights"),
        ({"slots": 0}, "slots"),
        ({"flights": (), "constant_starts": 0, "random_starts": 0}, "constant_starts"),
    ],
)
def test_bad_options_are_input_errors(changes, field):
    with pytest.raises(InputError) as err:
        CeilingOptions(**changes)
    assert err.value.field == field


def test_a_mission_beyond_the_longest_horizon_or_with_faults_is_refused():
    scenario = load_scenario("paper-case1")
    with pytest.raises(InputError) as err:
        mission_instance(scenario, 101)
    assert err.value.field == "slots"
    faulty = replace(scenario, faults=(FaultConfig(FaultKind.DROPOUT, 0, 5),))
    with pytest.raises(InputError) as err:
        mission_instance(faulty)
    assert err.value.field == "faults"


def test_cli_prints_the_ceiling_and_writes_its_json(tmp_path, capsys):
    out = tmp_path / "ceiling.json"
    code = main(["ceiling", "paper-case1", "--slots", "4", "--flights", "tree-exact", "--constant-starts", "1", "--random-starts", "0", "--quiet", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["format"] == "covert-ceiling/1" and data["slots"] == 4 and data["window_slots"] == 3
    assert f"ceiling {data['ceiling_disguise_per_uav_per_node_per_slot']:.2f} disguise" in printed
    assert np.array(data["plan"]).shape == (2, 4, 3)
    assert [s["label"] for s in data["starts"]] == ["flight tree-exact", "grid 4"]
    (flight,) = data["flights"]
    assert flight["share_of_ceiling_pct"] == pytest.approx(100 * flight["disguise"] / data["ceiling_disguise_per_uav_per_node_per_slot"])
    assert f"{flight['share_of_ceiling_pct']:.1f} % of the ceiling" in printed


def test_cli_bad_input_is_one_line_and_exit_2(capsys):
    assert main(["ceiling", "paper-case1", "--flights", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == ["covert-nmpc: error: flights: unknown backend 'nope' (known: hybrid, nmpc, random, sampling, tree-brute, tree-exact, tree-paper)"]


def test_a_flight_at_another_horizon():
    controls, disguise, horizon, _ = flown_plan(load_scenario("paper-case1"), "tree-exact@L=2", 3)
    assert horizon == 2 and controls.shape == (2, 3, 3)
    instance = mission_instance(load_scenario("paper-case1"), 3)
    assert mission_disguise(instance, controls) == pytest.approx(disguise, rel=1e-12)


def test_a_mission_shorter_than_W_keeps_no_window_as_the_truth_judges_none():
    scenario = load_scenario("paper-case1").with_run(slots=2)
    instance = mission_instance(scenario)
    log = Simulation(scenario).run()
    assert instance.params.W == 3
    assert score_plan(instance, log.commands.transpose(1, 0, 2)).margins[AVG_DISTANCE].size == 0
    assert judge_run(log, FEASIBILITY_TOL)[AVG_DISTANCE].bad.size == 0
