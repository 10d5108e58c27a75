"""What a planner backend is to the registry: :class:`BackendSpec`.

Every backend module defines its spec with this class at import time; the registry
(:mod:`covert_nmpc.planners.registry`) names the backends by import path and loads a
backend's module only when it is chosen. This module imports no backend and not the
registry, so a backend module imports it at the top.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from covert_nmpc.planners.base import Planner, PlannerContext
from covert_nmpc.planners.budget import ProblemSize, ResourceLimits, WorkEstimate, require_within
from covert_nmpc.planners.capabilities import BackendCapabilities


@dataclass(frozen=True)
class BackendSpec:
    """A planner backend: its name, its options dataclass and how to build it.

    ``estimate(size, options)``, if given, is the backend's memory and work estimate
    of one plan call (:mod:`covert_nmpc.planners.budget`); a backend without one is
    never refused for its size. ``capabilities``: its roles in comparisons
    (:mod:`covert_nmpc.planners.capabilities`; the defaults unless it says otherwise).
    """

    name: str
    options_type: type
    factory: Callable[[PlannerContext, Any], Planner]
    summary: str
    estimate: Callable[[ProblemSize, Any], WorkEstimate] | None = None
    capabilities: BackendCapabilities = BackendCapabilities()

    def work_estimate(self, size: ProblemSize, options: object | None = None) -> WorkEstimate | None:
        """The estimate for ``size`` with ``options`` (the defaults if None)."""
        if self.estimate is None:
            return None
        return self.estimate(size, options if options is not None else self.options_type())

    def check_size(self, size: ProblemSize, options: object | None = None) -> WorkEstimate | None:
        """The estimate, after raising :class:`~covert_nmpc.errors.InputError` (one line) if it is beyond
        the options' memory limit (or a size limit of the backend's own)."""
        options = options if options is not None else self.options_type()
        estimate = self.work_estimate(size, options)
        if estimate is not None:
            require_within(estimate, ResourceLimits.from_options(options))
        return estimate
