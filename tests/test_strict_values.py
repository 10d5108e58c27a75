"""Values that were accepted in silence: a node's start beyond its open road, two UAVs
or nodes of one name, and an empty scenario file."""

from __future__ import annotations

import pytest

from covert_nmpc.cli import main
from covert_nmpc.config.scenario import load_scenario, parse_scenario, preset_text
from covert_nmpc.errors import InputError
from covert_nmpc.world.roads import Road

CASE1 = preset_text("paper-case1")


def _refused(text: str) -> InputError:
    with pytest.raises(InputError) as err:
        parse_scenario(text)
    return err.value


def test_a_start_beyond_an_open_road_is_refused_naming_the_field(tmp_path, capsys):
    road = Road(load_scenario("paper-case1").roads[0])
    assert not road.closed and road.length > 1200.0  # the arc length of a sine of 1200 m along its axis
    err = _refused(CASE1.replace("start = 115.0", "start = 5000.0"))
    assert err.field == "nodes[1].start"
    assert err.message == f"must be in [0, {road.length:.1f}] m, the length of the open road 'curvy', got 5000"
    assert _refused(CASE1.replace("start = 130.0", "start = -1.0")).field == "nodes[0].start"
    # the very end is on the road
    assert parse_scenario(CASE1.replace("start = 130.0", f"start = {road.length}")).nodes[0].start == road.length
    path = tmp_path / "far.toml"
    path.write_text(CASE1.replace("start = 115.0", "start = 5000.0"))
    assert main(["check", str(path)]) == 2
    assert capsys.readouterr().err.startswith("covert-nmpc: error: nodes[1].start: must be in [0, ")


def test_a_start_on_a_closed_road_goes_round():
    text = preset_text("paper-case2")
    s = load_scenario("paper-case2")
    closed = [k for k, nd in enumerate(s.nodes) if Road(next(r for r in s.roads if r.name == nd.road)).closed]
    assert closed, "paper-case2 has a node on a closed road"
    far = text.replace("start = 30.0", "start = 5000.0")
    assert far != text and parse_scenario(far).nodes[1].start == 5000.0


@pytest.mark.parametrize(
    "old, new, field, name",
    [
        ('name = "UAV2"', 'name = "UAV1"', "uavs[1].name", "UAV1"),
        ('name = "UAV2"', 'name = ""', None, None),  # the default name UAV2 is unique: accepted
        ('name = "UAV1"', 'name = "UAV2"', "uavs[1].name", "UAV2"),
        ('name = "node3"', 'name = "node1"', "nodes[2].name", "node1"),
        ('name = "node1"', 'name = "node2"', "nodes[1].name", "node2"),
    ],
)
def test_two_uavs_or_nodes_of_one_name_are_refused(old, new, field, name):
    text = CASE1.replace(old, new, 1)
    assert text != CASE1
    if field is None:
        assert parse_scenario(text).uav_names == ["UAV1", "UAV2"]
        return
    err = _refused(text)
    assert err.field == field and err.message.startswith(f"{name!r} is the name of ")


@pytest.mark.parametrize("content", ["", "\n  \n", "# a comment only\n"])
def test_an_empty_scenario_file_is_named_as_empty(tmp_path, capsys, content):
    path = tmp_path / "empty.toml"
    path.write_text(content)
    with pytest.raises(InputError) as err:
        load_scenario(path)
    assert err.value.field == str(path) and err.value.message.startswith("the scenario file is empty")
    assert main(["run", str(path), "--quiet"]) == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith(f"covert-nmpc: error: {path}: the scenario file is empty") and "\n" not in line
