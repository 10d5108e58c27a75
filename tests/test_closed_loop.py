"""Closed loop on the paper's cases with the paper's bounded errors: the robust tree
search keeps the surveillance requirement (7) on the true positions."""

from __future__ import annotations

import pytest

from covert_nmpc.config.scenario import ConstraintMode, load_scenario
from covert_nmpc.model.specs import COLLISION, SNR
from covert_nmpc.sim.metrics import compute_metrics
from covert_nmpc.sim.metrics_record import RunMetrics
from covert_nmpc.sim.simulator import Simulation


def _metrics(name: str, backend: str, mode: ConstraintMode, slots: int | None = None) -> RunMetrics:
    s = load_scenario(name).with_backend(backend, mode)
    if slots:
        s = s.with_run(slots=slots)
    return compute_metrics(Simulation(s).run())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-case1", "paper-case2", "paper-case3"])
def test_robust_tree_search_keeps_snr_on_the_truth(name):
    m = _metrics(name, "tree-exact", ConstraintMode.ROBUST)
    assert m.slots == 90 and m.complete
    assert m.violations(SNR) == 0, m.min_snr_db
    assert m.violations(COLLISION) == 0, m.min_separation_m


def test_robust_tree_search_short_run_and_the_baseline_fails():
    robust = _metrics("paper-case2", "tree-exact", ConstraintMode.ROBUST, slots=30)
    assert robust.violations(SNR) == 0
    baseline = _metrics("paper-case2", "random", ConstraintMode.ROBUST)
    assert baseline.violations(SNR) > 0
