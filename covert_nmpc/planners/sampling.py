"""The ``sampling`` backend: the cross-entropy search alone (:mod:`covert_nmpc.planners.cem`).

Per slot, one search over the continuous box for the whole team's plan, from the given
seed and the shifted previous plan (``warm_start``), with a fixed number of samples
and iterations: the same work on a busy and on a quiet machine, and no solver. Every
constraint spec is honoured through the shared scorer, which ranks the samples. The
search's best plan is claimed ``feasible`` when the shared model says it is; else it is
offered as the backend's own fallback (``SearchOutcome.fallback_controls``: the
template flies it when it beats the shared grid fallback by the fallback rule,
docs/model.md section 7).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError
from covert_nmpc.model import PlanningInstance
from covert_nmpc.model.plan import into_box, shifted, valid_plan
from covert_nmpc.planners.base import Planner, PlannerContext, PlanResult, PlanStatus, SearchOutcome
from covert_nmpc.planners.budget import DEFAULT_MEMORY_LIMIT_GIB, ProblemSize, WorkEstimate, check_memory_limit
from covert_nmpc.planners.capabilities import BackendCapabilities
from covert_nmpc.planners.fallback import fallback_estimate
from covert_nmpc.planners.cem import CemOptions, cem_estimate, cem_search, search_rng
from covert_nmpc.planners.horizon import PlannerOptions
from covert_nmpc.planners.spec import BackendSpec


@dataclass(frozen=True)
class SamplingOptions(PlannerOptions, CemOptions):
    """Options of the ``sampling`` backend (``[planner.sampling]``): the cross-entropy
    search's keys, the warm start and the memory limit."""

    warm_start: bool = option(True, "the previous slot's plan, shifted by one slot, is a start of the search")
    memory_limit_gib: float = option(DEFAULT_MEMORY_LIMIT_GIB, "larger problems are refused before anything is allocated (the estimate of the sampling search)", "GiB")

    def __post_init__(self) -> None:
        PlannerOptions.__post_init__(self)
        CemOptions.__post_init__(self)
        if not isinstance(self.warm_start, bool):
            raise InputError("warm_start", f"must be true or false, got {self.warm_start!r}")
        check_memory_limit(self.memory_limit_gib)


class SamplingPlanner(Planner):
    name = "sampling"

    def __init__(self, context: PlannerContext, options: SamplingOptions = SamplingOptions()) -> None:
        super().__init__(context, options)
        self.options: SamplingOptions = options
        self._previous: np.ndarray | None = None

    def reset(self) -> None:
        self._previous = None

    def observe(self, result: PlanResult) -> None:
        self._previous = result.controls

    def work_estimate(self, size: ProblemSize) -> WorkEstimate:
        return estimate(size, self.options)

    def search(self, instance: PlanningInstance, seed_controls: np.ndarray | None = None) -> SearchOutcome:
        starts = [into_box(instance, seed_controls)] if seed_controls is not None and valid_plan(instance, seed_controls) else []
        if self.options.warm_start and self._previous is not None and valid_plan(instance, self._previous):
            starts.append(into_box(instance, shifted(self._previous)))
        found = cem_search(instance, self.options, search_rng(self.context.seed, instance), starts, self.context.fallback_weights)
        stats = {"samples": float(found.scored), "iterations": float(self.options.iterations), "starts": float(len(starts) if self.options.with_starts else 0)}
        message = f"cross-entropy search: {found.scored} plans scored, best J = {found.objective[0]:.6g}"
        if found.feasible[0]:
            return SearchOutcome(found.best, PlanStatus.FEASIBLE, stats=stats, message=message)
        return SearchOutcome(None, PlanStatus.INFEASIBLE, stats=stats, message=message + " (infeasible)", fallback_start=found.best, fallback_controls=found.best)


def estimate(size: ProblemSize, options: SamplingOptions = SamplingOptions()) -> WorkEstimate:
    """The search's population and one chunk of its scoring (:func:`~covert_nmpc.planners.cem.cem_estimate`),
    or the shared fallback rule's when that is larger (it runs after an infeasible search)."""
    memory, operations = cem_estimate(size, options)
    fb_bytes, fb_ops = fallback_estimate(size)
    dominant = f"{options.samples} plans x {options.iterations} iterations, scored in chunks"
    return WorkEstimate("sampling", size, max(memory, fb_bytes), operations + fb_ops, dominant)


def _make(context: PlannerContext, options: SamplingOptions) -> SamplingPlanner:
    return SamplingPlanner(context, options)


SPEC = BackendSpec(
    "sampling", SamplingOptions, _make, "cross-entropy sampling search over the continuous command box (fixed samples and iterations)", estimate,
    BackendCapabilities(),
)
