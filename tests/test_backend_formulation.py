"""A backend's own formulation and terminal set (``[planner.<backend>] formulation`` and
``terminal``) over the scenario's ``[planner]`` ones; the NLP's options in
``[planner.nmpc.nlp]``; ``compare --first-seed``."""

from __future__ import annotations

import pytest

from covert_nmpc.cli import main
from covert_nmpc.config.scenario import parse_scenario, preset_text
from covert_nmpc.errors import InputError
from covert_nmpc.model import PlanningInstance
from covert_nmpc.model.formulation import Formulation, TerminalSet

CONSISTENT, PAPER = Formulation.CONSISTENT, Formulation.PAPER


def _text(table: str) -> str:
    """paper-case2 without the option tables of nmpc and hybrid, plus ``table``."""
    text = preset_text("paper-case2")
    for header in ("[planner.nmpc]", "[planner.hybrid]"):
        if header in text:
            head, _, rest = text.partition(header)
            nxt = rest.find("\n[")
            text = head + ("" if nxt < 0 else rest[nxt + 1:])
    return text + "\n" + table + "\n"


def test_a_backends_own_formulation_overrides_the_planners_for_that_backend_only():
    s = parse_scenario(_text('[planner.nmpc]\nformulation = "consistent"\nterminal = "level-off"'))
    assert s.planner.formulation is PAPER and s.planner.terminal is TerminalSet.NONE
    nmpc, tree = s.with_backend("nmpc"), s.with_backend("tree-paper")
    assert (nmpc.formulation, nmpc.terminal) == (CONSISTENT, TerminalSet.LEVEL_OFF)
    assert (tree.formulation, tree.terminal) == (PAPER, TerminalSet.NONE)
    asked = nmpc.with_formulation(PAPER)  # run --formulation wins over the backend's own
    assert (asked.formulation, asked.terminal) == (PAPER, TerminalSet.LEVEL_OFF)
    with pytest.raises(InputError) as err:
        parse_scenario(_text('[planner.nmpc]\nformulation = "strict"'))
    assert err.value.field == "planner.nmpc.formulation" and "consistent" in err.value.message


def test_a_run_flies_and_saves_the_backends_own_formulation(tmp_path, capsys):
    path = tmp_path / "own.toml"
    path.write_text(_text('[planner.tree-exact]\nformulation = "consistent"'))
    out = tmp_path / "run"
    assert main(["run", str(path), "--backend", "tree-exact", "--slots", "2", "--dump-instances", "--no-plots", "--out", str(out)]) == 0
    assert capsys.readouterr().out.splitlines()[0].startswith("paper-case2: backend tree-exact, horizon 3, robust constraints, consistent formulation, 2 slots")
    assert PlanningInstance.load(out / "instances" / "slot0001_uav0.json").formulation is CONSISTENT
    again = tmp_path / "again"
    assert main(["run", str(out / "scenario.toml"), "--slots", "2", "--dump-instances", "--no-plots", "--out", str(again)]) == 0  # it flies again as it flew
    assert PlanningInstance.load(again / "instances" / "slot0001_uav0.json").formulation is CONSISTENT


def test_the_hybrids_formulation_is_that_of_both_parts():
    o = parse_scenario(_text('[planner.hybrid]\nformulation = "consistent"')).with_backend("hybrid").planner.options
    assert o.formulation is o.tree.formulation is o.nmpc.formulation is CONSISTENT
    with pytest.raises(InputError) as err:
        parse_scenario(_text('[planner.hybrid.nmpc]\nformulation = "consistent"'))
    assert err.value.field == "planner.hybrid.nmpc.formulation" and "planner.hybrid.formulation" in err.value.message


@pytest.mark.parametrize("table", ["[planner.nmpc.formulation]", "[planner.hybrid.nmpc.formulation]"])
def test_the_nlp_options_of_older_files_are_refused_naming_their_new_table(table):
    with pytest.raises(InputError) as err:
        parse_scenario(_text(f"{table}\neps = 0.01"))
    new = table.replace("formulation]", "nlp]")
    assert err.value.field == table[1:-1] and f"moved to {new}" in err.value.message
    nlp = parse_scenario(_text(f"{new}\neps = 0.01")).with_backend(table.split(".")[1]).planner.options
    assert (nlp.nmpc.nlp if hasattr(nlp, "tree") else nlp.nlp).eps == 0.01


def test_compare_flies_the_seeds_from_first_seed(tmp_path, capsys):
    out = tmp_path / "cmp"
    args = ["compare", "--scenarios", "paper-case2", "--backends", "random", "--constraints", "robust", "--seeds", "2", "--first-seed", "7",
            "--slots", "2", "--no-scaling", "--workers", "1", "--quiet", "--out", str(out)]
    assert main(args) == 0
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["paper-case2__random__robust__seed7__k2", "paper-case2__random__robust__seed8__k2"]
    assert "--seeds 2 --first-seed 7" in (out / "command.txt").read_text()
    assert main(args[:-1] + [str(tmp_path / "bad")] + ["--first-seed", "-1"]) == 2
    assert "--first-seed: must be >= 0, got -1" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_fatrop_is_refused_before_a_flight_whose_plans_keep_rolling_windows(tmp_path, capsys):
    from covert_nmpc.feasibility import check_scenario, solver_refusal

    path = tmp_path / "fatrop.toml"
    path.write_text(_text('[planner.nmpc]\nhorizon = 10\n\n[planner.nmpc.solver]\nname = "fatrop"'))  # W = L = 3
    out = tmp_path / "run"
    assert main(["run", str(path), "--backend", "nmpc", "--slots", "2", "--no-plots", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("covert-nmpc: error: planner.nmpc.solver.name: fatrop cannot hold the rolling windows")
    assert "longer than W = 3" in err[0] and not out.exists()
    cmp = tmp_path / "cmp"
    args = ["compare", "--scenarios", str(path), "--backends", "tree-paper,nmpc", "--constraints", "robust", "--seeds", "1", "--slots", "2",
            "--no-scaling", "--workers", "1", "--quiet", "--out", str(cmp)]
    assert main(args) == 2
    assert "nmpc in fatrop: fatrop cannot hold" in capsys.readouterr().err and not (cmp / "runs").exists()  # refused before any cell
    short = parse_scenario(_text('[planner.nmpc.solver]\nname = "fatrop"')).with_backend("nmpc")  # L = W, the horizon rule
    assert solver_refusal(short) is None and check_scenario(short).over_budget is None
    hybrid = parse_scenario(_text('[planner.hybrid]\nhorizon = 10\n\n[planner.hybrid.nmpc.solver]\nname = "fatrop"')).with_backend("hybrid")
    assert solver_refusal(hybrid)[0] == "planner.hybrid.nmpc.solver.name"
