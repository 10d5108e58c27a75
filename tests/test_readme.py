"""The README matches the program: its examples change what they say they change, its
option keys are the ones the program reads, and it says how long the tests take."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

from covert_nmpc.config.describe import all_rows
from covert_nmpc.config.overrides import parse_overrides
from covert_nmpc.config.scenario import load_scenario, preset_names
from covert_nmpc.planners.registry import backend_names

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def _commands() -> list[list[str]]:
    """Every ``covert-nmpc ...`` line of the README's code blocks, split like a shell (comments dropped)."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", README, flags=re.S):
        for line in block.splitlines():
            if line.startswith("covert-nmpc "):
                out.append(shlex.split(line, comments=True))
    return out


def _flag(args: list[str], name: str) -> list[str]:
    return [args[i + 1] for i, a in enumerate(args) if a == name]


def test_every_horizon_example_changes_the_horizon_the_preset_gives():
    examples = [a for a in _commands() if a[1] == "run" and "--horizon" in a]
    assert examples
    for args in examples:
        scenario = load_scenario(args[2])
        backend = (_flag(args, "--backend") or [scenario.planner.backend])[0]
        assert scenario.with_backend(backend).horizon != int(_flag(args, "--horizon")[0]), " ".join(args)


def test_every_set_example_is_accepted_and_changes_something():
    examples = [a for a in _commands() if "--set" in a]
    assert examples
    for args in examples:
        name = args[2] if args[2] in preset_names() else "paper-case1"
        before = load_scenario(name)
        after = load_scenario(name, parse_overrides(_flag(args, "--set")))
        assert after != before, " ".join(args)
    for key in re.findall(r"--set ([a-z][\w.\-]*=[^\s`]+)", README):
        load_scenario("paper-case1", parse_overrides([key]))


def test_the_memory_keys_are_where_the_program_reads_them():
    assert "[planner.<backend>] memory_limit_gib`" not in README  # nmpc's is planner.nmpc.build.memory_limit_gib
    tables = {row.table for row in all_rows() if row.key == "memory_limit_gib"}
    for backend in backend_names():
        own = [t for t in tables if t == f"planner.{backend}" or t.startswith(f"planner.{backend}.")]
        assert own, backend
    assert "planner.nmpc.build" in tables and "`[planner.nmpc.build]`" in README
    assert "planner.nmpc.build.memory_limit_gib" in README


def test_it_says_how_long_the_tests_take_and_how_to_skip_the_slow_ones():
    assert "pip install . && covert-nmpc compare --quick --out report\npip install '.[test]' && python -m pytest\n" in README
    assert re.search(r"about \d+(-\d+)? min on 2 cores", README)
    assert "python -m pytest --skip-slow" in README
