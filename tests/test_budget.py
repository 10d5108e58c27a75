"""Memory budgets of the backends: estimates before allocation, refusals in
one line, degradation to a plan, and the boundary of ``solve``.

The CLI tests run in a subprocess under an address-space limit (RLIMIT_AS), so a
backend that allocates what the machine cannot afford fails the test instead of
taking the machine down.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from covert_nmpc.cli import main
from covert_nmpc.config.scenario import parse_scenario
from covert_nmpc.errors import InputError
from covert_nmpc.feasibility import check_scenario
from covert_nmpc.model import PlanningInstance
from covert_nmpc.planners import PlannerContext, PlanStatus, make_planner
from covert_nmpc.planners.budget import GIB, ProblemSize
from covert_nmpc.planners.fallback import fallback_estimate
from covert_nmpc.planners.measure import estimate_of, traced_peak, worst_case_instance
from covert_nmpc.planners.registry import get_backend
from tests.support.factories import bare_preset_text, options_with_memory_limit

ROOT = Path(__file__).resolve().parents[1]
#: Address-space limit of the CLI subprocesses (the interpreter, numpy and CasADi fit in it).
LIMIT_BYTES = 3 * GIB
ISSUE_SIZE = "N = 3 UAVs, M = 3 nodes, L = 6, K = 9"


def issue_scenario_text(backend: str = "random", extra: str = "") -> str:
    """The issue's edit: paper-case1 with L = 6 and a third UAV."""
    text = bare_preset_text("paper-case1").replace("L = 3\n", "L = 6\n")
    third = '[[uavs]]\nname = "UAV3"\nstate = [300.0, 0.0, 150.0, 0.0, 1.5707963267948966]\nS = 150.0\n\n[[roads]]'
    text = text.replace("[[roads]]", third, 1)
    text = text.replace("uav_bounds = [[0.0, 10.0], [20.0, 0.0]]", "uav_bounds = [[0.0, 10.0, 10.0], [20.0, 0.0, 10.0], [10.0, 10.0, 0.0]]")
    text = text.replace("node_bounds = [[20.0, 20.0, 20.0], [30.0, 30.0, 20.0]]", "node_bounds = [[20.0, 20.0, 20.0], [30.0, 30.0, 20.0], [20.0, 20.0, 20.0]]")
    return text.replace('backend = "tree-paper"', f'backend = "{backend}"') + extra


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT_BYTES, LIMIT_BYTES))


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``covert-nmpc ARGS`` in a subprocess limited to LIMIT_BYTES of address space."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, "-m", "covert_nmpc.cli", *args], capture_output=True, text=True, timeout=timeout, env=env, preexec_fn=_limit_memory, cwd=ROOT
    )


def issue_instance() -> PlanningInstance:
    s = parse_scenario(issue_scenario_text())
    states = np.array([u.state for u in s.uavs])
    nodes = np.zeros((3, s.model.L + 1, 3))
    nodes[:, :, 0] = [[130.0], [115.0], [100.0]]
    return PlanningInstance(s.model, 0, states, np.array([u.S for u in s.uavs]), np.array([0.0, 10.0, 10.0]), nodes, np.full(3, 20.0))


@pytest.mark.parametrize("backend", ["tree-paper", "tree-exact", "tree-brute", "hybrid"])
def test_run_refuses_the_issue_scenario_in_one_line_under_a_memory_limit(tmp_path, backend):
    path = tmp_path / "edit.toml"
    # the hybrid's tree part plans min(L, 3) slots unless told otherwise: tell it the full L
    path.write_text(issue_scenario_text(extra="\n[planner.hybrid]\ntree_horizon = 6\n" if backend == "hybrid" else ""))
    out = tmp_path / "run"
    r = cli("run", str(path), "--slots", "5", "--backend", backend, "--out", str(out), "--quiet", "--no-plots")
    assert r.returncode == 2, r.stderr[-2000:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert lines[0].startswith(f"covert-nmpc: error: planner.{backend}.")
    assert ISSUE_SIZE in lines[0]
    assert ("max_combinations = 5000000" if backend == "tree-brute" else "memory limit of 4 GiB") in lines[0]
    assert list(tmp_path.iterdir()) == [path]  # nothing flown, no partial directory


def test_nmpc_flies_the_issue_scenario_under_a_memory_limit(tmp_path):
    path = tmp_path / "edit.toml"
    path.write_text(issue_scenario_text("nmpc"))
    out = tmp_path / "run"
    r = cli("run", str(path), "--slots", "2", "--out", str(out), "--quiet", "--no-plots")
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "log.npz").exists()


def test_solve_refuses_an_issue_sized_instance_with_exit_2(tmp_path):
    path = tmp_path / "step.json"
    issue_instance().save(path)
    for backend in ("tree-exact", "tree-paper"):
        r = cli("solve", str(path), "--backend", backend)
        assert r.returncode == 2, r.stderr[-2000:]
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
        assert ISSUE_SIZE in r.stderr and "4 GiB" in r.stderr


def test_solve_turns_any_other_error_into_one_line_and_exit_1(tmp_path, monkeypatch, capsys):
    path = tmp_path / "step.json"
    worst_case_instance(2, 1, 2).save(path)
    from covert_nmpc.planners.random_planner import RandomPlanner

    def broken(self, instance, seed_controls=None):
        raise RuntimeError("broken backend")

    monkeypatch.setattr(RandomPlanner, "search", broken)
    assert main(["solve", str(path), "--backend", "random"]) == 1
    err = capsys.readouterr().err
    assert err == "covert-nmpc: error: solve failed: RuntimeError: broken backend\n"


@pytest.mark.parametrize("backend, target", [
    ("tree-exact", "tree_search.backends.build_problem"),
    ("tree-paper", "tree_search.backends.paper_collision_rule"),
    ("tree-brute", "tree_search.backends.enumerate_all"),
    ("random", "covert_nmpc.planners.random_planner.step"),
])
def test_a_memory_error_inside_a_backend_becomes_failed_with_the_fallback(monkeypatch, backend, target):
    def no_memory(*args, **kwargs):
        raise MemoryError("Unable to allocate 56.1 GiB")

    module, name = target.rsplit(".", 1)
    monkeypatch.setattr(sys.modules[module] if module in sys.modules else __import__(module, fromlist=[name]), name, no_memory)
    instance = worst_case_instance(2, 2, 2)
    result = make_planner(backend, PlannerContext()).plan(instance)
    assert result.status is PlanStatus.FAILED and result.fallback
    assert result.controls.shape == (2, 2, 3)
    assert "out of memory: MemoryError: Unable to allocate 56.1 GiB" in result.message


@pytest.mark.parametrize("backend", ["tree-exact", "tree-paper", "tree-brute", "nmpc", "hybrid", "random"])
def test_a_plan_beyond_the_limit_is_refused_before_it_allocates(backend):
    options = options_with_memory_limit(backend, 1e-6)
    planner = make_planner(backend, PlannerContext(), options)
    instance = worst_case_instance(2, 2, 2)
    result = planner.plan(instance)
    assert result.status is PlanStatus.FAILED and result.fallback
    assert "N = 2 UAVs, M = 2 nodes, L = 2, K = 9" in result.message and "memory limit of 1.05 KiB" in result.message
    if backend == "nmpc":
        assert planner._solvers == {}  # the NLP was never built


def test_the_fallback_on_a_large_grid_stays_within_its_estimate():
    """K = 441 (n_mu = n_phi = 10), L = 4, first-step safety: the old rule took K^2
    sequences and a (K^2, N-1, K, 3) array (5.75 GiB); now a bounded set, in chunks."""
    code = (
        "import tracemalloc, json\n"
        "from covert_nmpc.planners.fallback import fallback_plan\n"
        "from covert_nmpc.planners.measure import ordinary_instance\n"
        "inst = ordinary_instance(4, 4, 4, 10, True)\n"
        "tracemalloc.start()\n"
        "controls, sequences, score = fallback_plan(inst)\n"
        "print(json.dumps({'peak': tracemalloc.get_traced_memory()[1], 'shape': list(controls.shape)}))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, preexec_fn=_limit_memory, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    import json

    out = json.loads(r.stdout)
    assert out["shape"] == [4, 4, 3]
    size = ProblemSize(4, 4, 4, 441, True)
    assert out["peak"] <= fallback_estimate(size)[0] <= 256 * 2**20


@pytest.mark.parametrize("backend, n, m, L", [
    ("tree-exact", 2, 3, 3), ("tree-paper", 2, 3, 3), ("tree-brute", 2, 2, 3), ("tree-exact", 1, 3, 4), ("fallback", 3, 3, 6),
])
def test_estimates_bound_the_measured_peak(backend, n, m, L):
    """Honest estimates: above the measured peak (tracemalloc) of a worst-case step,
    and not more than 4 times it."""
    instance = worst_case_instance(n, m, L)
    estimate = estimate_of(backend, instance).bytes
    peak = traced_peak(backend, instance)
    assert peak <= estimate <= 4 * peak, (peak, estimate)


def test_estimates_grow_with_the_problem():
    exact = get_backend("tree-exact")
    small, large = (exact.work_estimate(ProblemSize(2, 3, L, 9)) for L in (3, 6))
    assert small.bytes < 64 * 2**20 < 4 * GIB < large.bytes
    assert "pair tables" in large.dominant
    with pytest.raises(InputError) as err:
        exact.check_size(ProblemSize(3, 3, 6, 9))
    assert err.value.field == "planner.tree-exact.memory_limit_gib" and ISSUE_SIZE in err.value.message
    assert get_backend("nmpc").check_size(ProblemSize(3, 3, 6, 9)).bytes < 100 * 2**20


def test_check_refuses_warns_and_reports_the_estimate(capsys):
    over = parse_scenario(issue_scenario_text("tree-paper"))
    report = check_scenario(over)
    assert not report.feasible and report.over_budget[0] == "planner.tree-paper.memory_limit_gib"
    assert ISSUE_SIZE in report.over_budget[1]
    close = parse_scenario(bare_preset_text("paper-case1") + "\n[planner.tree-paper]\nmemory_limit_gib = 0.05\n")
    report = check_scenario(close)
    assert report.feasible
    assert any("more than half its memory limit of 51.2 MiB" in w for w in report.warnings), report.warnings
    assert any(f.startswith("memory: tree-paper: at most about") for f in report.facts)
    path_text = issue_scenario_text()
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "edit.toml"
        path.write_text(path_text)
        assert main(["check", str(path)]) == 0  # random flies it
        out = capsys.readouterr().out
        assert "tree-paper 14.6 TiB (refused)" in out and "nmpc " in out


def test_memory_limit_option_is_validated():
    text = bare_preset_text("paper-case1") + "\n[planner.tree-exact]\nmemory_limit_gib = 0\n"
    with pytest.raises(InputError) as err:
        parse_scenario(text)
    assert err.value.field == "planner.tree-exact.memory_limit_gib" and "must be a number > 0 (GiB), got 0" in err.value.message
    limited = parse_scenario(bare_preset_text("paper-case1") + "\n[planner.nmpc.build]\nmemory_limit_gib = 1.5\n").with_backend("nmpc")
    assert limited.planner.options.build.memory_limit_gib == 1.5


def test_the_c25_refusal_gives_each_reason_once(tmp_path, capsys):
    path = tmp_path / "c25.toml"
    path.write_text(bare_preset_text("paper-case1").replace("C_db = 5.0", "C_db = 25.0"))
    assert main(["check", str(path)]) == 2
    out = capsys.readouterr().out
    assert out.count("REFUSED:") == 1 and out.count("warning:") == 1
    assert "as planned by UAV 1 for nodes 1, 2 and 3 (at best 24.7 dB); UAV 2 for nodes 1, 2 and 3 (at best 24.0 dB)" in out
    assert main(["run", str(path), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("lowest robust altitude") == 1 and len(err) < 400


def test_shadow_refuses_a_shadow_backend_beyond_its_limit_before_flying(tmp_path, capsys):
    """Only the flown backend was checked: a shadow lane beyond its limit ran and
    reported `failed` in every slot. Now the shadow is refused before the flight."""
    path = tmp_path / "edit.toml"
    path.write_text(issue_scenario_text())
    out = tmp_path / "shadow"
    assert main(["shadow", str(path), "--fly", "random", "--shadow", "nmpc,tree-exact", "--slots", "2", "--out", str(out), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("covert-nmpc: error: planner.tree-exact.memory_limit_gib") and ISSUE_SIZE in err[0]
    assert not out.exists()
