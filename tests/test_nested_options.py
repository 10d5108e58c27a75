"""Nested options of nmpc and hybrid: sub-tables load, dump and list; old flat keys are
refused naming where they moved (docs/configuration.md, "Backend options in sub-tables")."""

from __future__ import annotations

import re
from dataclasses import replace

import pytest

from covert_nmpc.cli import main
from covert_nmpc.config.scenario import load_scenario, parse_scenario, scenario_to_toml
from covert_nmpc.errors import InputError
from covert_nmpc.model.formulation import Formulation
from covert_nmpc.nmpc import AbsMode, NlpSolver
from covert_nmpc.nmpc.hybrid import HybridMode, HybridPlanner
from covert_nmpc.planners import PlannerContext
from covert_nmpc.planners.budget import ProblemSize
from covert_nmpc.planners.registry import get_backend
from tests.support.factories import bare_preset_text


def scenario(backend: str, tables: str) -> str:
    text = bare_preset_text("paper-case1").replace('backend = "tree-paper"', f'backend = "{backend}"')
    assert f'backend = "{backend}"' in text
    return text + "\n" + tables


NMPC_TABLES = """
[planner.nmpc.nlp]
abs_mode = "sign-fix"
sign_rounds = 5

[planner.nmpc.solver]
name = "fatrop"
max_iter = 50

[planner.nmpc.orchestration]
n_starts = 3
warm_start = false

[planner.nmpc.build]
memory_limit_gib = 2.5
"""

HYBRID_TABLES = """
[planner.hybrid]
mode = "both"
sign_fix = true
memory_limit_gib = 3.0

[planner.hybrid.tree]
time_limit_s = 7.0

[planner.hybrid.nmpc.solver]
max_iter = 40

[planner.hybrid.nmpc.orchestration]
n_starts = 6
"""


def test_nmpc_sub_tables_load_into_their_groups_and_leave_the_rest_at_the_defaults():
    o = parse_scenario(scenario("nmpc", NMPC_TABLES)).planner.options
    assert (o.nlp.abs_mode, o.nlp.sign_rounds, o.nlp.eps) == (AbsMode.SIGN_FIX, 5, 1e-3)
    assert (o.solver.name, o.solver.max_iter, o.solver.tol) == (NlpSolver.FATROP, 50, 1e-4)
    assert (o.orchestration.n_starts, o.orchestration.warm_start, o.orchestration.time_budget_s) == (3, False, None)
    assert (o.build.memory_limit_gib, o.build.jit) == (2.5, False)


def test_hybrid_holds_a_tree_part_and_an_nmpc_part_with_the_hybrids_defaults():
    o = parse_scenario(scenario("hybrid", HYBRID_TABLES)).planner.options
    assert (o.mode, o.sign_fix, o.memory_limit_gib) == (HybridMode.BOTH, True, 3.0)
    # a partial [planner.hybrid.tree] keeps the hybrid's node budget, not tree-exact's 500000
    assert (o.tree.max_nodes, o.tree.time_limit_s, o.tree.memory_limit_gib) == (2_000_000, 7.0, 3.0)
    assert (o.nmpc.solver.max_iter, o.nmpc.orchestration.n_starts, o.nmpc.build.memory_limit_gib) == (40, 6, 3.0)
    planner = HybridPlanner(PlannerContext(), o)
    assert planner.nmpc.options.orchestration.n_starts == 6 and planner.nmpc.options.nlp.abs_mode is AbsMode.SMOOTH
    sign_fix = planner.nmpc_sign_fix.options  # the seed is its only start; the rest as the smooth part
    assert (sign_fix.nlp.abs_mode, sign_fix.orchestration.n_starts, sign_fix.solver.max_iter) == (AbsMode.SIGN_FIX, 1, 40)
    assert get_backend("hybrid").options_type().tree.max_nodes == 2_000_000


@pytest.mark.parametrize(
    "backend,tables,old,new",
    [
        ("nmpc", "[planner.nmpc]\nmax_iter = 50\n", "planner.nmpc.max_iter", "planner.nmpc.solver.max_iter"),
        ("nmpc", '[planner.nmpc]\nsolver = "fatrop"\n', "planner.nmpc.solver", "planner.nmpc.solver.name"),
        ("nmpc", "[planner.nmpc]\nmemory_limit_gib = 8.0\n", "planner.nmpc.memory_limit_gib", "planner.nmpc.build.memory_limit_gib"),
        ("nmpc", "[planner.nmpc]\nbackoff = 1e-5\n", "planner.nmpc.backoff", "planner.nmpc.nlp.backoff"),
        ("hybrid", "[planner.hybrid]\nnmpc_n_starts = 6\n", "planner.hybrid.nmpc_n_starts", "planner.hybrid.nmpc.orchestration.n_starts"),
        ("hybrid", "[planner.hybrid]\ntree_max_nodes = 9\n", "planner.hybrid.tree_max_nodes", "planner.hybrid.tree.max_nodes"),
        ("hybrid", "[planner.hybrid]\nnmpc_sign_fix = true\n", "planner.hybrid.nmpc_sign_fix", "planner.hybrid.sign_fix"),
        ("hybrid", '[planner.hybrid]\nnmpc_solver = "fatrop"\n', "planner.hybrid.nmpc_solver", "planner.hybrid.nmpc.solver.name"),
        # a table not flown is checked too
        ("tree-paper", "[planner.nmpc]\nwarm_start = false\n", "planner.nmpc.warm_start", "planner.nmpc.orchestration.warm_start"),
    ],
)
def test_an_old_flat_key_exits_2_naming_where_it_moved(tmp_path, capsys, backend, tables, old, new):
    path = tmp_path / "old.toml"
    path.write_text(scenario(backend, tables))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert err[0].startswith(f"covert-nmpc: error: {old}: moved to {new} ")
    with pytest.raises(InputError) as raised:
        parse_scenario(scenario(backend, tables))
    assert raised.value.field == old


def test_the_hybrids_parts_take_its_one_memory_limit_and_have_no_key_of_their_own():
    for table in ("[planner.hybrid.tree]\nmemory_limit_gib = 8.0\n", "[planner.hybrid.nmpc.build]\nmemory_limit_gib = 8.0\n"):
        with pytest.raises(InputError) as err:
            parse_scenario(scenario("hybrid", table))
        assert err.value.field.startswith("planner.hybrid.") and err.value.field.endswith(".memory_limit_gib")
        assert "planner.hybrid.memory_limit_gib sets it" in err.value.message


def test_scenario_to_toml_writes_sub_tables_and_round_trips():
    for backend, tables, solver_table, max_iter in (("nmpc", NMPC_TABLES, "[planner.nmpc.solver]", 50), ("hybrid", HYBRID_TABLES, "[planner.hybrid.nmpc.solver]", 40)):
        s = parse_scenario(scenario(backend, tables))
        text = scenario_to_toml(s)
        assert parse_scenario(text) == s
        assert re.search(rf"^{re.escape(solver_table)}\n(.+\n)*max_iter = {max_iter}\n", text, re.M)
    hybrid = scenario_to_toml(parse_scenario(scenario("hybrid", HYBRID_TABLES)))
    tree = hybrid.split("[planner.hybrid.tree]\n", 1)[1].split("\n\n", 1)[0]
    assert "memory_limit_gib" not in tree and "max_nodes = 2000000" in tree


def test_scenarios_full_writes_the_sub_tables_and_flies_the_same_options(capsys):
    assert main(["scenarios", "paper-case1", "--full"]) == 0
    full = capsys.readouterr().out
    for table in ("[planner.nmpc.nlp]", "[planner.nmpc.solver]", "[planner.nmpc.orchestration]", "[planner.nmpc.build]",
                  "[planner.hybrid.tree]", "[planner.hybrid.nmpc.solver]"):
        assert f"\n{table}\n" in full
    back, preset = parse_scenario(full), load_scenario("paper-case1")
    for backend in ("nmpc", "hybrid"):
        assert back.with_backend(backend).planner.options == preset.with_backend(backend).planner.options
    assert preset.with_backend("nmpc").planner.options == replace(get_backend("nmpc").options_type(), horizon=10, formulation=Formulation.CONSISTENT)


def test_options_lists_the_groups_as_sub_tables(capsys):
    assert main(["options", "nmpc"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("[planner.nmpc]  continuous NMPC")
    blocks = {b.split("\n", 1)[0]: b for b in out.split("\n\n")}
    assert set(blocks) >= {"[planner.nmpc.nlp]", "[planner.nmpc.solver]", "[planner.nmpc.orchestration]", "[planner.nmpc.build]"}
    assert re.search(r"^  max_iter +int +200 +iterations ", blocks["[planner.nmpc.solver]"], re.M)
    assert re.search(r"^  time_budget_s +float +unset +s ", blocks["[planner.nmpc.orchestration]"], re.M)
    assert "max_iter" not in blocks["[planner.nmpc.orchestration]"]
    assert main(["options", "hybrid"]) == 0
    blocks = {b.split("\n", 1)[0].split("  ")[0]: b for b in capsys.readouterr().out.split("\n\n")}
    assert re.search(r"^  max_nodes +int +2000000 +nodes ", blocks["[planner.hybrid.tree]"], re.M)  # the hybrid's default
    assert "memory_limit_gib" in blocks["[planner.hybrid]"]
    assert "memory_limit_gib" not in blocks["[planner.hybrid.tree]"] and "memory_limit_gib" not in blocks["[planner.hybrid.nmpc.build]"]


def test_a_memory_refusal_names_the_nmpc_key_in_its_sub_table():
    s = parse_scenario(scenario("nmpc", "[planner.nmpc.build]\nmemory_limit_gib = 1e-6\n"))
    with pytest.raises(InputError) as err:
        get_backend("nmpc").check_size(ProblemSize.of(s.model, s.n_uavs, s.n_nodes), s.planner.options)
    assert err.value.field == "planner.nmpc.build.memory_limit_gib"
    assert "([planner.nmpc.build] memory_limit_gib)" in err.value.message
