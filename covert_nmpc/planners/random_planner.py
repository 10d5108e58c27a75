"""The paper's randomised baseline (section IV-B).

Every slot, every UAV applies a command drawn uniformly from the grid (14). The
baseline ignores the constraints by design: its plan is scored honestly (status
``feasible`` when it happens to satisfy them, ``infeasible`` otherwise) but never
replaced by the fallback rule, so the simulator flies what the paper's baseline flies.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance, score_plan
from covert_nmpc.planners.base import Planner, PlannerContext, PlanResult, PlanStatus


@dataclass(frozen=True)
class RandomOptions:
    """The random baseline has no options."""


class RandomPlanner(Planner):
    name = "random"

    def __init__(self, context: PlannerContext, options: RandomOptions = RandomOptions()) -> None:
        super().__init__(context)
        self.options = options
        self._rng = np.random.default_rng([context.seed, context.uav])

    def reset(self) -> None:
        self._rng = np.random.default_rng([self.context.seed, self.context.uav])

    def plan(self, instance: PlanningInstance, seed_controls: np.ndarray | None = None) -> PlanResult:
        started = time.perf_counter()
        grid = ControlGrid(instance.params)
        sequences = self._rng.integers(0, grid.size, size=(instance.n_uavs, instance.L))
        controls = grid.controls(sequences)
        score = score_plan(instance, controls)
        status = PlanStatus.FEASIBLE if score.feasible else PlanStatus.INFEASIBLE
        return PlanResult(
            status,
            controls,
            score.objective,
            time.perf_counter() - started,
            sequences,
            fallback=False,
            total_violation=0.0 if score.feasible else score.total_violation,
            message="random baseline: constraints are not enforced",
        )


def _make(context: PlannerContext, options: RandomOptions) -> RandomPlanner:
    return RandomPlanner(context, options)


from covert_nmpc.planners.registry import BackendSpec  # noqa: E402  (registry imports base only)

SPEC = BackendSpec("random", RandomOptions, _make, "the paper's randomised baseline (uniform grid commands)")
