"""The planning instance: JSON round trip and validation (docs/instances.md)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from covert_nmpc.errors import InputError
from covert_nmpc.model import ModelParams, PlanningInstance
from covert_nmpc.model.params import INSTANCE_OPTIONAL
from tests.support.factories import random_instance

# A small hand-written instance (two UAVs, one node) in the format of docs/instances.md.
EXAMPLE = """{
  "format": "covert-instance/1",
  "params": {
    "P_dbm": 20, "noise_dbm": -80, "P0_db": -20, "a": 3, "C_db": 5,
    "kappa": 100, "S0": 100, "V_max": 30, "U_max": 1.0, "Phi_max": 0.5,
    "Z_min": 60, "Z_max": 240, "tau": 1.0, "L": 3,
    "n_v": 1, "n_mu": 1, "n_phi": 1,
    "theta_max": null, "fading": 1.0
  },
  "planner": 0,
  "uavs": [
    {"state": [0, -150, 150, 0, 0], "S": 160, "margin": 0},
    {"state": [0,  150, 150, 0, 0], "S": 140, "margin": 10}
  ],
  "nodes": [
    {"trajectory": [[0, 0, 0], [5, 0, 0], [10, 0, 0], [15, 0, 0]], "margin": 20}
  ]
}"""


def example() -> dict:
    return json.loads(EXAMPLE)


def assert_same_instance(a: PlanningInstance, b: PlanningInstance) -> None:
    assert a.params == b.params
    assert a.planner == b.planner
    for name in ("uav_states", "uav_S", "uav_margins", "node_trajectories", "node_margins"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in ("schedule", "weights"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.meta == b.meta
    assert a.to_dict() == b.to_dict()


def test_instance_md_example_loads(tmp_path: Path) -> None:
    path = tmp_path / "example.json"
    path.write_text(EXAMPLE)
    inst = PlanningInstance.load(path)
    assert inst.params == ModelParams()
    assert (inst.n_uavs, inst.n_nodes, inst.L, inst.planner) == (2, 1, 3, 0)
    np.testing.assert_array_equal(inst.uav_states[1], [0, 150, 150, 0, 0])
    np.testing.assert_array_equal(inst.uav_margins, [0, 10])
    np.testing.assert_array_equal(inst.node_margins, [20])
    np.testing.assert_array_equal(inst.node_trajectories[0, 3], [15, 0, 0])
    np.testing.assert_allclose(inst.objective_weights, [1 / 160, 1 / 140])
    np.testing.assert_array_equal(inst.transmitting, np.ones((1, 4)))
    assert inst.schedule is None and inst.weights is None and inst.meta == {}


@pytest.mark.parametrize("extras", ["none", "schedule", "weights", "all"])
def test_json_round_trip(tmp_path: Path, extras: str) -> None:
    rng = np.random.default_rng(3)
    inst = random_instance(rng, n_uavs=3, n_nodes=2, params=ModelParams(theta_max=0.7, fading=0.9, n_phi=2), planner=1)
    changes: dict = {}
    if extras in ("schedule", "all"):
        changes["schedule"] = np.array([[1, 0, 1, 1], [0, 0, 1, 0]], dtype=float)
    if extras in ("weights", "all"):
        changes["weights"] = np.array([0.5, 0.0, 1.25])
    if extras == "all":
        changes["meta"] = {"scenario": "paper-case2", "slot": 17, "seed": 3, "note": ["a", 1.5]}
    inst = inst.replace(**changes)
    path = tmp_path / "sub" / "inst.json"
    inst.save(path)
    back = PlanningInstance.load(path)
    assert_same_instance(inst, back)
    # and once more, through the file written by the loaded copy
    back.save(tmp_path / "again.json")
    assert (tmp_path / "again.json").read_text() == path.read_text()
    assert not list(tmp_path.glob("**/*.tmp")), "temporary files left behind"


def test_round_trip_keeps_exact_floats() -> None:
    inst = random_instance(np.random.default_rng(4))
    back = PlanningInstance.from_dict(json.loads(json.dumps(inst.to_dict())))
    assert_same_instance(inst, back)


def test_arrays_are_read_only() -> None:
    inst = PlanningInstance.from_dict(example())
    with pytest.raises(ValueError):
        inst.uav_states[0, 0] = 1.0


def test_nominal_and_replace() -> None:
    inst = PlanningInstance.from_dict(example())
    nom = inst.nominal()
    assert np.all(nom.uav_margins == 0) and np.all(nom.node_margins == 0)
    np.testing.assert_array_equal(nom.uav_states, inst.uav_states)
    with pytest.raises(InputError) as err:
        inst.replace(planner=1)  # UAV 1 has margin 10: it cannot be the planner
    assert err.value.field == "uavs[1].margin"


def mutate(path: list, value=None, delete: bool = False) -> dict:
    data = example()
    target = data
    for key in path[:-1]:
        target = target[key]
    if delete:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return data


CASES = [
    ("params type", mutate(["params", "Z_min"], "60"), "params.Z_min", "'60'"),
    ("params bool", mutate(["params", "L"], True), "params.L", "True"),
    ("params unknown key", mutate(["params", "Zmin"], 60), "params.Zmin", "unknown key"),
    ("params impossible", mutate(["params", "Z_min"], 300), "params.Z_min", "300"),
    ("params not an object", mutate(["params"], [1, 2]), "params", "list"),
    ("planner float", mutate(["planner"], 0.0), "planner", "0.0"),
    ("planner string", mutate(["planner"], "0"), "planner", "'0'"),
    ("planner bool", mutate(["planner"], False), "planner", "False"),
    ("planner out of range", mutate(["planner"], 2), "planner", "2"),
    ("planner negative", mutate(["planner"], -1), "planner", "-1"),
    ("planner margin non-zero", mutate(["uavs", 0, "margin"], 5), "uavs[0].margin", "5"),
    ("missing format", mutate(["format"], delete=True), "format", "missing"),
    ("wrong format", mutate(["format"], "covert-instance/3"), "format", "covert-instance/3"),
    ("missing nodes", mutate(["nodes"], delete=True), "nodes", "missing"),
    ("missing params", mutate(["params"], delete=True), "params", "missing"),
    ("missing planner", mutate(["planner"], delete=True), "planner", "missing"),
    ("missing state", mutate(["uavs", 1, "state"], delete=True), "uavs[1].state", "missing"),
    ("missing S", mutate(["uavs", 0, "S"], delete=True), "uavs[0].S", "missing"),
    ("missing trajectory", mutate(["nodes", 0, "trajectory"], delete=True), "nodes[0].trajectory", "missing"),
    ("missing uav margin", mutate(["uavs", 1, "margin"], delete=True), "uavs[1].margin", "missing"),
    ("missing planner's margin", mutate(["uavs", 0, "margin"], delete=True), "uavs[0].margin", "missing"),
    ("missing node margin", mutate(["nodes", 0, "margin"], delete=True), "nodes[0].margin", "missing"),
    ("missing theta_max", mutate(["params", "theta_max"], delete=True), "params.theta_max", "null when unset"),
    ("unknown top-level key", mutate(["plan"], 1), "plan", "unknown key"),
    ("unknown uav key", mutate(["uavs", 1, "speed"], 3), "uavs[1].speed", "unknown key"),
    ("unknown node key", mutate(["nodes", 0, "velocity"], 3), "nodes[0].velocity", "unknown key"),
    ("state too short", mutate(["uavs", 0, "state"], [0, 0, 150, 0]), "uavs[0].state", "4"),
    ("state entry string", mutate(["uavs", 0, "state"], [0, "x", 150, 0, 0]), "uavs[0].state[1]", "'x'"),
    ("state not a list", mutate(["uavs", 0, "state"], 5), "uavs[0].state", "int"),
    ("S null", mutate(["uavs", 1, "S"], None), "uavs[1].S", "None"),
    ("S zero", mutate(["uavs", 1, "S"], 0), "uavs[].S", "1/S"),
    ("S negative", mutate(["uavs", 1, "S"], -140), "uavs[].S", "-140"),
    ("trajectory too short", mutate(["nodes", 0, "trajectory"], [[0, 0, 0], [5, 0, 0], [10, 0, 0]]), "nodes[0].trajectory", "3"),
    ("trajectory too long for L", mutate(["params", "L"], 2), "nodes[0].trajectory", "4"),
    ("trajectory point of 2", mutate(["nodes", 0, "trajectory"], [[0, 0], [5, 0], [10, 0], [15, 0]]), "nodes[0].trajectory[0]", "2"),
    ("node margin string", mutate(["nodes", 0, "margin"], "20"), "nodes[0].margin", "'20'"),
    ("negative uav margin", mutate(["uavs", 1, "margin"], -10), "uavs[1].margin", "-10"),
    ("negative node margin", mutate(["nodes", 0, "margin"], -20), "nodes[0].margin", "-20"),
    ("schedule value", mutate(["nodes", 0, "schedule"], [1, 2, 1, 1]), "nodes[].schedule", "0 or 1"),
    ("schedule length", mutate(["nodes", 0, "schedule"], [1, 1, 1]), "nodes[0].schedule", "3"),
    ("weight of one UAV only", mutate(["uavs", 0, "weight"], 1.0), "uavs[].weight", "every UAV"),
    ("uavs empty", mutate(["uavs"], []), "uavs", "non-empty"),
    ("uavs not a list", mutate(["uavs"], {"state": [0, 0, 0, 0, 0]}), "uavs", "non-empty list"),
    ("uav not an object", mutate(["uavs", 0], [0, 0, 150, 0, 0]), "uavs[0]", "list"),
    ("nodes empty", mutate(["nodes"], []), "nodes", "non-empty"),
    ("meta not an object", mutate(["meta"], [1]), "meta", "list"),
]


@pytest.mark.parametrize("label,data,field,shown", CASES, ids=[c[0] for c in CASES])
def test_validation_error_names_the_field(label: str, data: dict, field: str, shown: str) -> None:
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict(data)
    assert err.value.field == field, f"{label}: error names {err.value.field!r} ({err.value}), expected {field!r}"
    assert shown in str(err.value), f"{label}: message {str(err.value)!r} does not show {shown!r}"


def test_top_level_not_an_object() -> None:
    with pytest.raises(InputError, match="JSON object, got list"):
        PlanningInstance.from_dict([example()])


@pytest.mark.parametrize(
    "old,new,field",
    [
        ('"state": [0, -150, 150, 0, 0]', '"state": [0, -150, NaN, 0, 0]', "uavs[0].state[2]"),
        ('"margin": 20', '"margin": Infinity', "nodes[0].margin"),
        ('"C_db": 5', '"C_db": -Infinity', "params.C_db"),
        ('"S": 140', '"S": NaN', "uavs[1].S"),
        ('[15, 0, 0]', '[15, NaN, 0]', "nodes[0].trajectory[3][1]"),
        ('"theta_max": null', '"theta_max": NaN', "params.theta_max"),
    ],
)
def test_non_finite_json_constants_name_the_field(tmp_path: Path, old: str, new: str, field: str) -> None:
    assert old in EXAMPLE
    path = tmp_path / "bad.json"
    path.write_text(EXAMPLE.replace(old, new, 1))
    with pytest.raises(InputError) as err:
        PlanningInstance.load(path)
    assert err.value.field == field, f"non-finite value: error names {err.value.field!r} ({err.value}), expected {field!r}"
    assert "finite" in str(err.value)


def test_load_errors_name_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "missing.json"
    with pytest.raises(InputError) as err:
        PlanningInstance.load(missing)
    assert err.value.field == str(missing) and "cannot read" in str(err.value)
    broken = tmp_path / "broken.json"
    broken.write_text(EXAMPLE[:-3])
    with pytest.raises(InputError) as err:
        PlanningInstance.load(broken)
    assert err.value.field == str(broken) and "not valid JSON" in str(err.value)


def test_constructor_validation() -> None:
    inst = PlanningInstance.from_dict(example())
    with pytest.raises(InputError) as err:
        inst.replace(uav_states=np.zeros((2, 4)))
    assert err.value.field == "uavs[].state"
    with pytest.raises(InputError) as err:
        inst.replace(uav_S=np.array([160.0]))
    assert err.value.field == "uavs[].S"
    with pytest.raises(InputError) as err:
        inst.replace(node_trajectories=np.zeros((1, 4, 2)))
    assert err.value.field == "nodes[].trajectory"
    with pytest.raises(InputError) as err:
        inst.replace(uav_states=np.array([[0, 0, np.nan, 0, 0], [0, 1, 2, 0, 0]]))
    assert err.value.field == "uavs[].state" and "finite" in str(err.value)
    with pytest.raises(InputError) as err:
        inst.replace(weights=np.array([1.0, -1.0]))
    assert err.value.field == "uavs[].weight"
    with pytest.raises(InputError) as err:
        inst.replace(planner=np.int64(5))
    assert err.value.field == "planner"
    assert inst.replace(planner=np.int64(0)).planner == 0  # numpy integers are accepted


# -- required fields (docs/instances.md, "Required fields") -------------------------

REQUIRED_PARAMS = [f.name for f in dataclasses.fields(ModelParams) if f.name not in INSTANCE_OPTIONAL]


@pytest.mark.parametrize("key", REQUIRED_PARAMS)
def test_an_instance_without_a_parameter_is_refused(key: str) -> None:
    """An instance is one UAV's whole knowledge of one step: a parameter it leaves out
    is a broken file, never a default (the default belongs to scenarios)."""
    data = mutate(["params", key], delete=True)
    with pytest.raises(InputError) as err:
        PlanningInstance.from_dict(data)
    assert err.value.field == f"params.{key}" and "missing" in err.value.message, str(err.value)


def test_only_the_formats_additions_may_be_left_out() -> None:
    # the format's params (the example) may lack g, avg_window and notice_range
    assert INSTANCE_OPTIONAL == {"g", "avg_window", "notice_range"}
    inst = PlanningInstance.from_dict(example())  # no g, theta_max null
    assert inst.params.g == ModelParams().g and inst.params.theta_max is None and inst.params.notice_range is None
    data = mutate(["params", "theta_max"], 0.5)
    assert PlanningInstance.from_dict(data).params.theta_max == 0.5
    # a scenario's [model] keeps its defaults
    assert ModelParams.from_dict({"L": 4}, "model") == ModelParams(L=4)


def test_every_shipped_instance_file_has_every_field() -> None:
    root = Path(__file__).resolve().parents[1] / "comparisons" / "data"
    data = {f: json.loads(f.read_text()) for f in sorted(root.rglob("*.json"))}
    files = [f for f, d in data.items() if isinstance(d, dict) and d.get("format") == "covert-instance/1"]
    assert len(files) >= 10
    for f in files:
        assert PlanningInstance.load(f).to_dict()["params"].keys() == data[f]["params"].keys(), f.name
