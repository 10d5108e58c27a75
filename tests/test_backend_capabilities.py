"""Backend capabilities on the registry entry, read by the tools instead of names."""

from __future__ import annotations

import argparse

import pytest

from comparisons.reporting.claims import evaluate_claims
from comparisons.reporting.plot_style import constraint_linestyle, series_label
from comparisons.experiments.sweep import SweepSpec
from covert_nmpc.cli import _scaling_spec
from covert_nmpc.config.scenario import ConstraintMode
from covert_nmpc.planners import BackendCapabilities, BackendSpec, get_backend, registry
from covert_nmpc.planners.random_planner import RandomOptions, RandomPlanner
from tests.support.metrics import run_metrics

FAKE_BASELINE = BackendSpec(
    "fake-baseline", RandomOptions, lambda c, o: RandomPlanner(c, o), "test: a second baseline",
    capabilities=BackendCapabilities(enforces_constraints=False, in_default_comparison=True),
)
FAKE_REFERENCE = BackendSpec("fake-reference", RandomOptions, lambda c, o: RandomPlanner(c, o), "test: a reference", capabilities=BackendCapabilities(is_reference=True))
PLAIN = BackendSpec("plain-plugin", RandomOptions, lambda c, o: RandomPlanner(c, o), "test: a third-party backend without capabilities")
SECOND_PAPER = BackendSpec("second-paper", RandomOptions, lambda c, o: RandomPlanner(c, o), "test", capabilities=BackendCapabilities(paper_method=True))


@pytest.fixture
def fakes(monkeypatch):
    """The three fake backends registered (as an entry point would register them)."""
    for name, attr in (("fake-baseline", "FAKE_BASELINE"), ("fake-reference", "FAKE_REFERENCE"), ("plain-plugin", "PLAIN")):
        monkeypatch.setitem(registry.BUILTIN_BACKENDS, name, f"tests.test_backend_capabilities:{attr}")


def test_the_shipped_capabilities():
    caps = {name: get_backend(name).capabilities for name in registry.backend_names()}
    assert [n for n, c in caps.items() if not c.enforces_constraints] == ["random"]
    assert [n for n, c in caps.items() if c.is_reference] == ["tree-brute"]
    assert registry.default_comparison() == ("tree-paper", "tree-exact", "nmpc", "hybrid", "random")
    assert registry.paper_method() == "tree-paper"


def test_a_backend_without_capabilities_gets_the_defaults(fakes):
    assert get_backend("plain-plugin").capabilities == BackendCapabilities()
    assert BackendCapabilities() == BackendCapabilities(enforces_constraints=True, is_reference=False, in_default_comparison=False, paper_method=False)
    assert "plain-plugin" not in registry.default_comparison()
    assert registry.capabilities_of("not-installed") == BackendCapabilities()


def test_the_defaults_follow_the_capabilities(fakes):
    assert registry.default_comparison() == ("tree-paper", "tree-exact", "nmpc", "hybrid", "random", "fake-baseline")
    args = argparse.Namespace(scaling_backends=None, quick=True)
    spec = _scaling_spec(args, ("tree-paper", "random"), registry.backend_names())
    assert spec.backends == ("tree-paper", "random", "tree-brute", "fake-reference")


def test_the_sweep_flies_a_baseline_in_one_mode(fakes):
    spec = SweepSpec(("paper-case1",), ("tree-exact", "fake-baseline", "plain-plugin"), (ConstraintMode.ROBUST, ConstraintMode.NOMINAL), (0,), slots=2)
    modes = {}
    for cell in spec.cells():
        modes.setdefault(cell.backend, []).append(cell.constraints)
    assert modes == {
        "tree-exact": [ConstraintMode.ROBUST, ConstraintMode.NOMINAL],
        "fake-baseline": [ConstraintMode.ROBUST],
        "plain-plugin": [ConstraintMode.ROBUST, ConstraintMode.NOMINAL],
    }


def test_figures_and_claims_treat_any_baseline_as_the_baseline(fakes):
    assert constraint_linestyle("fake-baseline", "robust") == constraint_linestyle("random", "robust") == ":"
    assert series_label("fake-baseline", "robust") == "fake-baseline (ignores constraints)"
    assert constraint_linestyle("plain-plugin", "robust") == "-"
    metrics = [run_metrics("a", "fake-baseline", "robust", seed=k, below=4) for k in range(2)]
    row = next(r for r in evaluate_claims(metrics) if r.label == "random baseline fails (7)")
    assert row.verdict == "held" and "a: 4" in row.measured


def test_exactly_one_paper_method(monkeypatch):
    monkeypatch.setitem(registry.BUILTIN_BACKENDS, "second-paper", "tests.test_backend_capabilities:SECOND_PAPER")
    with pytest.raises(LookupError, match="exactly one backend must be marked paper_method"):
        registry.paper_method()
