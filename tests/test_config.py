"""Scenario files: presets, typed loading, and errors that name the key and value."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from covert_nmpc.config.scenario import (
    ConstraintMode,
    EstimationMode,
    load_scenario,
    parse_scenario,
    preset_names,
    preset_text,
    scenario_to_toml,
)
from covert_nmpc.errors import InputError

PRESETS = ["paper-case1", "paper-case2", "paper-case3", "paper-literal", "fixed-wing-case1", "fixed-wing-case2", "fixed-wing-case3"]


def test_presets_are_listed_and_load():
    assert set(PRESETS) <= set(preset_names())
    for name in PRESETS:
        s = load_scenario(name)
        assert s.run.name == name
        assert s.model.L == 3 and s.model.tau == 1.0 and s.run.slots == 90
        assert s.planner.constraints is ConstraintMode.ROBUST
        assert s.estimation.mode is EstimationMode.BOUNDED


@pytest.mark.parametrize("case", [1, 2, 3])
def test_fixed_wing_presets_are_the_paper_worlds_with_the_envelope(case):
    """Everything but the envelope, the window W, the formulation, the camera model and the backend is the paper preset's."""
    from covert_nmpc.config.scenario import NodePredictor
    from covert_nmpc.model.formulation import Formulation, TerminalSet
    from covert_nmpc.model.history import AvgConstraint

    paper, wing = load_scenario(f"paper-case{case}"), load_scenario(f"fixed-wing-case{case}")
    m = wing.model
    assert (m.theta_max, m.U_max, m.V_max, m.n_v) == (0.35, 0.35, 30.0, 2)  # speeds 15 and 30 m/s
    assert m == replace(paper.model, theta_max=0.35, U_max=0.35, n_v=2, avg_window=3)
    assert (wing.uavs, wing.roads, wing.nodes) == (paper.uavs, paper.roads, paper.nodes)
    # the estimation is the paper's with the camera model of docs/scenarios.md
    camera = dict(pointing_error=0.003, sensing_range=2000.0, node_prediction_growth=6.0, node_predictor=NodePredictor.CONSTANT_VELOCITY, velocity_window=8)
    assert wing.estimation == replace(paper.estimation, **camera)
    assert replace(wing.run, name=paper.run.name, description=paper.run.description) == paper.run
    assert (wing.planner.formulation, wing.planner.terminal) == (Formulation.CONSISTENT, TerminalSet.LEVEL_OFF)
    assert (paper.planner.formulation, paper.planner.terminal) == (Formulation.PAPER, TerminalSet.NONE)
    assert (wing.planner.avg_constraint, paper.planner.avg_constraint) == (AvgConstraint.ROLLING, AvgConstraint.HORIZON)


def test_paper_case_bounds_match_model_md_section_8():
    c1 = load_scenario("paper-case1")
    np.testing.assert_array_equal(c1.uav_bounds(), [[0, 10], [20, 0]])
    np.testing.assert_array_equal(c1.node_bounds(), [[20, 20, 20], [30, 30, 20]])
    assert [u.S for u in c1.uavs] == [160, 140]
    c2 = load_scenario("paper-case2")
    np.testing.assert_array_equal(c2.node_bounds(), [[20, 25], [10, 15]])
    c3 = load_scenario("paper-case3")
    np.testing.assert_array_equal(c3.uav_bounds(), [[0, 10, 10], [20, 0, 20], [15, 15, 0]])
    np.testing.assert_array_equal(c3.node_bounds(), [[20, 25], [10, 15], [10, 10]])
    assert [u.S for u in c3.uavs] == [160, 140, 120]
    assert load_scenario("paper-literal").model.P0_db == -50
    assert c1.model.P0_db == -20


@pytest.mark.parametrize("name", PRESETS)
def test_toml_round_trip(name):
    s = load_scenario(name)
    assert parse_scenario(scenario_to_toml(s)) == s
    other = s.with_backend("random", ConstraintMode.NOMINAL)
    assert parse_scenario(scenario_to_toml(other)) == other


def _edit(old: str, new: str, name: str = "paper-case1") -> str:
    text = preset_text(name)
    assert old in text, old
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    "old,new,field,value",
    [
        ("Z_min = 60.0", "Z_min = 250.0", "model.Z_min", "250"),
        ("n_v = 1", "n_v = 0", "model.n_v", "0"),
        ("L = 3", "L = 0", "model.L", "0"),
        ("kappa = 100.0", 'kappa = "a lot"', "model.kappa", "a lot"),
        ("tau = 1.0", "tau = -1.0", "model.tau", "-1"),
        ("kappa = 100.0", "kappa = 100.0\nkapa = 3", "model.kapa", "unknown key"),
        ("slots = 90", "slots = 0", "scenario.slots", "0"),
        ("slots = 90", "slots = 9.5", "scenario.slots", "9.5"),
        ('backend = "tree-paper"', 'backend = "simplex"', "planner.backend", "simplex"),
        ('constraints = "robust"', 'constraints = "loose"', "planner.constraints", "loose"),
        ('mode = "bounded"', 'mode = "oracle"', "estimation.mode", "oracle"),
        ("uav_bounds = [[0.0, 10.0], [20.0, 0.0]]", "uav_bounds = [[0.0, -10.0], [20.0, 0.0]]", "estimation.uav_bounds", "-10"),
        ("uav_bounds = [[0.0, 10.0], [20.0, 0.0]]", "uav_bounds = [[0.0, 10.0]]", "estimation.uav_bounds", "2 x 2"),
        ("node_bounds = [[20.0, 20.0, 20.0], [30.0, 30.0, 20.0]]", "node_bounds = [[20.0, 20.0], [30.0, 30.0]]", "estimation.node_bounds", "2 x 3"),
        ('road = "curvy"', 'road = "motorway"', "nodes[0].road", "motorway"),
        ("speed = 5.0", "speed = -5.0", "nodes[0].speed", "-5"),
        ("S = 160.0", "S = -160.0", "uavs[0].S", "-160"),
        ("state = [0.0, -200.0, 150.0, 0.0, 0.0]", "state = [0.0, -200.0, 150.0]", "uavs[0].state", "5 entries"),
        ('kind = "sine"', 'kind = "spiral"', "roads[0].kind", "spiral"),
        ("wavelength = 400.0", "wavelength = 0.0", "roads[0].wavelength", "0"),
    ],
)
def test_bad_values_are_rejected_naming_key_and_value(old, new, field, value):
    with pytest.raises(InputError) as err:
        parse_scenario(_edit(old, new))
    message = str(err.value)
    assert message.startswith(field), message
    assert value in message, message


def test_unknown_table_and_bad_toml():
    with pytest.raises(InputError, match="^extra: unknown table"):
        parse_scenario(preset_text("paper-case1") + "\n[extra]\nx = 1\n")
    with pytest.raises(InputError, match="not valid TOML"):
        parse_scenario("[model\n")


def test_backend_options_table_is_validated():
    text = preset_text("paper-case1") + "\n[planner.random]\nsurprise = 1\n"
    with pytest.raises(InputError, match=re.escape("planner.random.surprise: unknown key")):
        parse_scenario(text)


def test_missing_file_and_unknown_preset():
    with pytest.raises(InputError, match="cannot read"):
        load_scenario("does/not/exist.toml")
    with pytest.raises(InputError, match="neither a preset"):
        load_scenario("paper-case9")
