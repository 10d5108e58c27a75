"""Finding and giving options: ``covert-nmpc options``, ``scenarios NAME --full``,
planner-only files for ``solve --config``, and errors naming a mistyped backend table."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from covert_nmpc.cli import main
from covert_nmpc.config.describe import all_rows, generated_block, scenario_rows
from covert_nmpc.config.planner_file import load_planner_options
from covert_nmpc.config.scenario import load_scenario, parse_scenario, preset_text
from covert_nmpc.errors import InputError
from covert_nmpc.planners.registry import backend_names, get_backend
from covert_nmpc.sim.log import SimLog
from tests.support.factories import hand_instance, paper_params, stationary_nodes

DOCS = Path(__file__).resolve().parents[1] / "docs"


# -- one place of each option's meaning ------------------------------------------

@pytest.mark.parametrize("backend", backend_names())
def test_every_option_of_every_backend_has_a_meaning(backend):
    """New options cannot be added undocumented: each field of each registered
    backend's options dataclass carries its one-line meaning."""
    cls = get_backend(backend).options_type
    for f in dataclasses.fields(cls):
        assert f.metadata.get("help"), f"{cls.__name__}.{f.name} ([planner.{backend}] {f.name}) has no meaning: declare it with option(..., help)"
        assert "unit" in f.metadata, f"{cls.__name__}.{f.name} has no unit (\"\" for none)"


def test_every_key_of_the_scenario_tables_has_a_meaning():
    rows = scenario_rows()
    assert {r.table for r in rows} == {"scenario", "model", "estimation", "estimation.kalman", "planner", "planner.fallback", "energy"}
    for r in rows:
        assert r.meaning, f"[{r.table}] {r.key} has no meaning"
    assert "options" not in {r.key for r in rows if r.table == "planner"}  # loader-filled fields are no keys


def test_configuration_md_has_the_generated_option_tables_and_every_key():
    text = (DOCS / "configuration.md").read_text()
    assert generated_block() in text, "docs/configuration.md is stale: run python -m covert_nmpc.config.describe docs/configuration.md"
    missing = [f"[{r.table}] {r.key}" for r in all_rows() if f"`{r.key}`" not in text]
    assert not missing, f"docs/configuration.md does not mention {missing}"


# -- covert-nmpc options -----------------------------------------------------------

def _row(out: str, key: str) -> list[str]:
    line = next(line for line in out.splitlines() if line.split()[:1] == [key])
    return re.split(r"\s{2,}", line.strip())


def test_options_lists_every_option_with_type_default_unit_and_meaning(capsys):
    assert main(["options"]) == 0
    out = capsys.readouterr().out
    for backend in backend_names():
        assert f"[planner.{backend}]" in out
    for table in ("[scenario]", "[model]", "[estimation]", "[estimation.kalman]", "[planner]", "[planner.fallback]"):
        assert f"\n{table}\n" in f"\n{out}"
    assert len([line for line in out.splitlines() if line.startswith("  ") and not line.split()[0] == "key"]) == len(all_rows())
    assert main(["options", "nmpc"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("[planner.nmpc]") and "[planner.hybrid]" not in out
    assert _row(out, "time_budget_s") == ["time_budget_s", "float", "1.0", "s", "wall-clock budget of one plan() call (all solves of one slot)"]
    assert _row(out, "name")[:3] == ["name", "ipopt | fatrop", '"ipopt"']
    assert main(["options", "tree-exact"]) == 0
    out = capsys.readouterr().out
    assert _row(out, "time_limit_s")[:4] == ["time_limit_s", "float", "unset", "s"]
    assert _row(out, "max_nodes")[:4] == ["max_nodes", "int", "500000", "nodes"]


def test_options_of_an_unknown_backend_exit_2_naming_it_and_the_known_ones(capsys):
    assert main(["options", "nmcp"]) == 2
    err = capsys.readouterr().err
    assert "'nmcp' is not a known backend" in err and "did you mean 'nmpc'" in err
    assert all(name in err for name in backend_names())
    assert "Traceback" not in err


# -- the typo of a [planner.<backend>] table ---------------------------------------

def test_a_mistyped_backend_table_is_named():
    with pytest.raises(InputError) as err:
        parse_scenario(preset_text("paper-case1") + "\n[planner.nmcp]\nmax_iter = 10\n")
    assert err.value.field == "planner.nmcp"
    assert "'nmcp' is not a known backend" in err.value.message and "did you mean 'nmpc'?" in err.value.message
    with pytest.raises(InputError) as err:
        parse_scenario(preset_text("paper-case1").replace('backend = "tree-paper"', 'backend = "tree-exat"'))
    assert err.value.field == "planner.backend" and "did you mean 'tree-exact'?" in err.value.message


# -- scenarios NAME --full ---------------------------------------------------------

def _strip_record(log: SimLog) -> str:
    """The log's content hash without its copy of the scenario text (the full file
    also carries the tables of backends it does not fly)."""
    return dataclasses.replace(log, meta={k: v for k, v in log.meta.items() if k != "scenario_toml"}).content_hash()


@pytest.mark.parametrize("name,backend", [("paper-case1", None), ("paper-case3", "tree-exact")])
def test_scenarios_full_writes_every_table_and_flies_like_the_preset(tmp_path, capsys, name, backend):
    assert main(["scenarios", name, "--full"]) == 0
    text = capsys.readouterr().out
    for table in ["scenario", "model", "estimation", "estimation.kalman", "planner", "planner.fallback"] + [f"planner.{b}" for b in backend_names()]:
        assert f"\n[{table}]\n" in text, table
    assert "# unset (no value; add the key to set it): time_limit_s" in text  # tree-exact's None default is named
    full = tmp_path / "full.toml"
    full.write_text(text)
    parsed, preset = load_scenario(full), load_scenario(name)
    for part in ("run", "model", "uavs", "roads", "nodes", "estimation", "faults"):
        assert getattr(parsed, part) == getattr(preset, part), part
    assert parsed.planner.options == preset.planner.options and parsed.planner.backend == preset.planner.backend
    hashes = []
    for i, source in enumerate((name, str(full))):
        out = tmp_path / f"run{i}"
        args = ["run", source, "--slots", "4", "--out", str(out), "--quiet", "--no-plots"] + (["--backend", backend] if backend else [])
        assert main(args) == 0
        hashes.append(_strip_record(SimLog.load(out / "log.npz")))
    assert hashes[0] == hashes[1]


def test_scenarios_full_of_a_file_keeps_its_tables_and_arrays(tmp_path, capsys):
    text = preset_text("paper-case2").replace('mode = "bounded"', 'mode = "kalman"\nmargin_source = "covariance"\nangle_bounds = [[0.0, 0.1], [0.2, 0.0]]')
    text += "\n[estimation.kalman]\nprocess_noise = 2.5\n\n[planner.nmpc.solver]\nname = \"fatrop\"\n"
    text += "\n[[faults]]\nkind = \"dropout\"\nuav = 1\nstart = 3\n"
    source = tmp_path / "mine.toml"
    source.write_text(text)
    assert main(["scenarios", str(source), "--full"]) == 0
    full = capsys.readouterr().out
    s, back = load_scenario(source), parse_scenario(full)
    assert back.estimation == s.estimation and back.estimation.kalman.process_noise == 2.5
    assert back.faults == s.faults and back.nodes == s.nodes
    assert back.with_backend("nmpc").planner.options == s.with_backend("nmpc").planner.options
    assert '[planner.nmpc.solver]\nname = "fatrop"' in full
    assert main(["scenarios", "--full"]) == 2


def test_plain_scenarios_name_still_prints_the_commented_preset(capsys):
    assert main(["scenarios", "paper-case1"]) == 0
    assert capsys.readouterr().out == preset_text("paper-case1")


def test_run_directory_scenario_toml_carries_the_flown_backends_table(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "paper-case1", "--backend", "tree-exact", "--slots", "1", "--out", str(out), "--quiet", "--no-plots"]) == 0
    text = (out / "scenario.toml").read_text()
    assert "[planner.tree-exact]" in text and "max_nodes = 500000" in text
    assert load_scenario(out / "scenario.toml").planner.options == load_scenario("paper-case1").with_backend("tree-exact").planner.options


# -- solve --config with a planner-only file ---------------------------------------

@pytest.fixture
def instance_file(tmp_path) -> Path:
    p = paper_params()
    inst = hand_instance(p, [[0, -150, 150, 0, 0], [0, 150, 150, 0, 0]], stationary_nodes(p, [[0, 0]]))
    path = tmp_path / "inst.json"
    inst.save(path)
    return path


def test_solve_config_accepts_a_planner_only_file(tmp_path, capsys, instance_file):
    cfg = tmp_path / "brute.toml"
    cfg.write_text("[planner.tree-brute]\nmax_combinations = 10\n")
    assert main(["solve", str(instance_file), "--backend", "tree-brute", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "optimal"
    # the file's max_combinations = 10 is applied: the 531,441 combinations are refused
    # before anything is allocated (exit 2, one line naming the option)
    assert main(["solve", str(instance_file), "--backend", "tree-brute", "--config", str(cfg), "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("covert-nmpc: error: planner.tree-brute.max_combinations") and "531441" in err.replace(",", "")


def test_load_planner_options_from_each_kind_of_source(tmp_path):
    only = tmp_path / "only.toml"
    only.write_text('[planner]\nbackend = "nmpc"\n\n[planner.nmpc.solver]\nmax_iter = 7\n\n[planner.tree-exact]\nmax_nodes = 9\n')
    assert load_planner_options(only, "nmpc").solver.max_iter == 7
    assert load_planner_options(only, "tree-exact").max_nodes == 9
    with pytest.raises(InputError) as err:
        load_planner_options(only, "tree-paper")
    assert err.value.field == "planner.tree-paper" and "[planner.nmpc], [planner.tree-exact]" in err.value.message
    typo = tmp_path / "typo.toml"
    typo.write_text("[planner.nmcp.solver]\nmax_iter = 7\n")
    with pytest.raises(InputError, match=r"^planner\.nmcp: 'nmcp' is not a known backend"):
        load_planner_options(typo, "nmpc")
    bad = tmp_path / "bad.toml"
    bad.write_text("[planner.nmpc.solver]\nmax_itr = 7\n")
    with pytest.raises(InputError, match=r"^planner\.nmpc\.solver\.max_itr: unknown key"):
        load_planner_options(bad, "nmpc")
    # a whole scenario and a preset, as before
    scen = tmp_path / "scen.toml"
    scen.write_text(preset_text("paper-case1") + "\n[planner.tree-exact]\nmax_nodes = 11\n")
    assert load_planner_options(scen, "tree-exact").max_nodes == 11
    assert load_planner_options("paper-case1", "tree-exact") == get_backend("tree-exact").options_type()
    partial = tmp_path / "partial.toml"
    partial.write_text("[model]\nL = 3\n\n[planner.tree-exact]\nmax_nodes = 11\n")
    with pytest.raises(InputError, match="uavs: need at least one"):
        load_planner_options(partial, "tree-exact")  # not planner-only: checked as a scenario
