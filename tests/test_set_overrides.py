"""``--set KEY=VALUE``: one option changed from the command line, typed and checked by
the option's own field, recorded in the run's scenario.toml and its directory hash."""

from __future__ import annotations

import json

import pytest

from comparisons.experiments.sweep import SweepSpec, cell_identity, flown_scenario
from covert_nmpc.cli import main
from covert_nmpc.config.overrides import Override, apply_overrides, changed_options, parse_overrides, parse_value
from covert_nmpc.config.scenario import ConstraintMode, load_scenario, parse_scenario, preset_text, scenario_to_dict
from covert_nmpc.errors import InputError
from covert_nmpc.runs import default_run_dir


@pytest.mark.parametrize(
    "text, value",
    [("5", 5), ("5.5", 5.5), ("-1e3", -1000.0), ("true", True), ("[1, 2.5]", [1, 2.5]), ('"a b"', "a b"), ("nmpc", "nmpc"),
     ("level-off", "level-off"), ("{ period = 10, on = 7 }", {"period": 10, "on": 7})],
)
def test_a_value_is_a_toml_value_and_a_bare_word_a_string(text, value):
    assert parse_value(text) == value and type(parse_value(text)) is type(value)


@pytest.mark.parametrize("text", ["model.C_db", "=5", "model..C_db=5", "model.C_db=[1, 2", 'scenario.name="open'])
def test_a_malformed_set_is_refused_naming_the_flag(text):
    with pytest.raises(InputError) as err:
        Override.parse(text)
    assert err.value.field == "--set"


def test_overrides_set_nested_keys_arrays_of_tables_by_index_and_the_last_wins():
    data = {"model": {"C_db": 6.0}, "uavs": [{"S": 160.0}, {"S": 170.0}]}
    out = apply_overrides(data, parse_overrides(["uavs.1.S=150", "planner.nmpc.solver.max_iter=40", "model.C_db=4", "model.C_db=5.5"]))
    assert out == {"model": {"C_db": 5.5}, "uavs": [{"S": 160.0}, {"S": 150}], "planner": {"nmpc": {"solver": {"max_iter": 40}}}}
    assert data == {"model": {"C_db": 6.0}, "uavs": [{"S": 160.0}, {"S": 170.0}]}  # the parsed file is left as it was
    for text, words in (("uavs.2.S=1", "index 2 is beyond the 2 [[uavs]] tables"), ("uavs.S=1", "address one by its index, uavs.0.<key>"),
                        ("faults.0.uav=1", "no [[faults]] tables"), ("model=1", "is a table"), ("model.C_db.x=1", "model.C_db is a value")):
        with pytest.raises(InputError) as err:
            apply_overrides(data, parse_overrides([text]))
        assert err.value.field == f"--set {text.split('=')[0]}" and words in err.value.message


def test_values_are_typed_and_checked_by_the_options_own_fields():
    s = load_scenario("paper-case1", parse_overrides(["planner.first_step_safe=true", "uavs.0.S=150", "planner.backend=nmpc",
                                                       "planner.nmpc.solver.max_iter=50", "planner.avg_constraint=rolling"]))
    assert s.planner.first_step_safe is True and s.uavs[0].S == 150.0 and s.planner.backend == "nmpc"
    assert s.planner.options.solver.max_iter == 50 and s.planner.avg_constraint.value == "rolling"
    for text, field in (("model.C_db=loud", "model.C_db"), ("uavs.0.S=-3", "uavs[0].S"), ("planner.constraints=tight", "planner.constraints"),
                        ("planner.nmpc.solver.max_iter=0.5", "planner.nmpc.solver.max_iter")):
        with pytest.raises(InputError) as err:
            load_scenario("paper-case1", parse_overrides([text]))
        assert err.value.field == field


def test_an_unknown_key_gets_the_files_own_did_you_mean():
    with pytest.raises(InputError) as from_file:
        parse_scenario(preset_text("paper-case1").replace("kappa =", "kapa =", 1))
    with pytest.raises(InputError) as from_set:
        load_scenario("paper-case1", parse_overrides(["model.kapa=0.5"]))
    assert str(from_set.value) == str(from_file.value) and str(from_set.value).endswith("did you mean 'kappa'?")
    with pytest.raises(InputError, match=r"^planner\.nmpc\.solver\.max_itr: unknown key .*did you mean 'max_iter'\?$"):
        load_scenario("paper-case1", parse_overrides(["planner.nmpc.solver.max_itr=3"]))
    with pytest.raises(InputError, match=r"^modle: unknown table .*did you mean 'model'\?$"):
        load_scenario("paper-case1", parse_overrides(["modle.C_db=3"]))


def test_run_records_the_values_in_scenario_toml_and_its_hash_and_lists_them_first(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["run", "paper-case2", "--backend", "random", "--slots", "2", "--no-plots"]
    assert main(args) == 0
    plain_dir = next((tmp_path / "runs").iterdir())
    assert "set:" not in capsys.readouterr().out.splitlines()[0]
    assert main(args + ["--set", "planner.first_step_safe=true", "--set", "uavs.1.S=150"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.endswith("; set: planner.first_step_safe = true (was false), uavs.1.S = 150.0 (was 140.0)"), first
    dirs = sorted((tmp_path / "runs").iterdir())
    assert len(dirs) == 2  # another hash: another directory, no refusal
    (set_dir,) = [d for d in dirs if d != plain_dir]
    flown = load_scenario(str(set_dir / "scenario.toml"))
    assert flown.planner.first_step_safe is True and flown.uavs[1].S == 150
    expected = load_scenario("paper-case2", parse_overrides(["planner.first_step_safe=true", "uavs.1.S=150"])).with_backend("random").with_run(slots=2)
    assert set_dir == tmp_path / default_run_dir(expected, "paper-case2")
    assert main(args + ["--set", "model.kapa=1", "--quiet"]) == 2
    assert capsys.readouterr().err.startswith("covert-nmpc: error: model.kapa: unknown key")


def test_a_flag_wins_over_a_set_of_the_same_option(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "paper-case2", "--set", "planner.backend=tree-exact", "--backend", "random", "--slots", "1", "--no-plots", "--out", str(out)]) == 0
    assert capsys.readouterr().out.splitlines()[0].startswith("paper-case2: backend random,")


def test_check_shadow_compare_and_solve_take_set(tmp_path, capsys):
    assert main(["check", "paper-case1"]) == 0
    assert main(["check", "paper-case1", "--set", "model.C_db=40"]) == 2  # beyond the link budget: refused
    assert "C = 40 dB" in capsys.readouterr().out
    shadow = tmp_path / "s"
    assert main(["shadow", "paper-case2", "--fly", "random", "--shadow", "random", "--slots", "1", "--no-plots", "--quiet",
                 "--set", "uavs.0.S=150", "--out", str(shadow)]) == 0
    assert load_scenario(str(shadow / "run" / "scenario.toml")).uavs[0].S == 150
    spec = SweepSpec(("paper-case2",), ("random",), (ConstraintMode.ROBUST,), (0,), 2, (), parse_overrides(["uavs.0.S=150"]))
    (cell,) = spec.cells()
    assert spec.base("paper-case2").uavs[0].S == 150
    assert cell_identity(flown_scenario(cell, spec.base("paper-case2"))) != cell_identity(flown_scenario(cell))
    out = tmp_path / "cmp"
    assert main(["compare", "--scenarios", "paper-case2", "--backends", "random", "--constraints", "robust", "--seeds", "1", "--slots", "2",
                 "--no-scaling", "--workers", "1", "--quiet", "--set", "uavs.0.S=150", "--out", str(out)]) == 0
    (run,) = (out / "runs").iterdir()
    assert load_scenario(str(run / "scenario.toml")).uavs[0].S == 150
    assert "--set 'uavs.0.S=150'" in (out / "report.md").read_text()
    assert main(["compare", "--scenarios", "paper-case2", "--set", "uavs.9.S=1", "--out", str(tmp_path / "no")]) == 2
    assert not (tmp_path / "no").exists()
    capsys.readouterr()
    assert main(["run", "paper-case2", "--backend", "random", "--slots", "1", "--no-plots", "--quiet", "--dump-instances", "--out", str(tmp_path / "i")]) == 0
    instance = sorted((tmp_path / "i" / "instances").glob("*.json"))[0]
    assert main(["solve", str(instance), "--backend", "tree-exact", "--json", "--set", "planner.tree-exact.max_nodes=1"]) == 0
    budget = json.loads(capsys.readouterr().out)
    assert main(["solve", str(instance), "--backend", "tree-exact", "--json"]) == 0
    full = json.loads(capsys.readouterr().out)
    assert budget["status"] != "optimal" and full["status"] == "optimal"
    assert main(["solve", str(instance), "--backend", "tree-exact", "--set", "model.C_db=3"]) == 2
    assert "--set model.C_db: only planner.* keys can be set here" in capsys.readouterr().err


def test_changed_options_lists_every_differing_key():
    a = scenario_to_dict(load_scenario("paper-case1"))
    b = scenario_to_dict(load_scenario("paper-case1", parse_overrides(["uavs.1.S=150", "planner.first_step_safe=true"])))
    assert changed_options(a, b) == [("planner.first_step_safe", False, True), ("uavs.1.S", a["uavs"][1]["S"], 150)]
    assert changed_options(a, a) == []


def test_the_help_says_it(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--set KEY=VALUE" in text and "a damaged log.npz, metrics.json, shadow.npz or instance file" in text
    for command in ("run", "shadow", "compare", "check", "solve"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert "--set KEY=VALUE" in capsys.readouterr().out
