"""The paper's randomised baseline (section IV-B).

Every slot, every UAV applies a command drawn uniformly from the grid (14). The
baseline ignores the surveillance, collision and average-distance constraints by
design: its plan is scored honestly by the shared check (status ``feasible`` when it
happens to satisfy them, ``infeasible`` otherwise) but never replaced by the fallback
rule (its outcome is ``keep_if_infeasible``; its registry entry says
``enforces_constraints = false``).

**[choice]** The paper does not say whether its random UAVs keep to the altitude band
(2). With theta free and mu = +-U_max, a uniform random walk of the flight-path angle
flies a UAV into the ground within seconds, which no real baseline would do. By
default (``keep_altitude_band = true``) each command is drawn uniformly among those that
keep the next state inside [Z_min, Z_max] (and |theta| <= theta_max when set), or the
one closest to the band when none does; ``false`` gives the unconstrained draw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_nmpc.config.docfield import option
from covert_nmpc.model import ControlGrid, PlanningInstance, step
from covert_nmpc.planners.base import Planner, PlannerContext, PlanStatus, SearchOutcome
from covert_nmpc.planners.budget import DEFAULT_MEMORY_LIMIT_GIB, MIB, ProblemSize, WorkEstimate, check_memory_limit
from covert_nmpc.planners.capabilities import BackendCapabilities
from covert_nmpc.planners.horizon import PlannerOptions
from covert_nmpc.planners.spec import BackendSpec


@dataclass(frozen=True)
class RandomOptions(PlannerOptions):
    """Options of the random baseline (``[planner.random]``)."""

    keep_altitude_band: bool = option(
        True, "draw only grid commands that keep the next state in [Z_min, Z_max] (and |theta| <= theta_max); false: the unconstrained uniform draw"
    )
    memory_limit_gib: float = option(DEFAULT_MEMORY_LIMIT_GIB, "larger problems are refused before anything is allocated (the estimate of the random planner)", "GiB")

    def __post_init__(self) -> None:
        super().__post_init__()
        check_memory_limit(self.memory_limit_gib)


class RandomPlanner(Planner):
    name = "random"

    def __init__(self, context: PlannerContext, options: RandomOptions = RandomOptions()) -> None:
        super().__init__(context, options)
        self.options: RandomOptions = options
        self._rng = np.random.default_rng([context.seed, context.uav])

    def reset(self) -> None:
        self._rng = np.random.default_rng([self.context.seed, self.context.uav])

    def work_estimate(self, size: ProblemSize) -> WorkEstimate:
        return estimate(size, self.options)

    def search(self, instance: PlanningInstance, seed_controls: np.ndarray | None = None) -> SearchOutcome:
        grid = ControlGrid(instance.params)
        if self.options.keep_altitude_band:
            sequences = self._draw_in_band(instance, grid)
        else:
            sequences = self._rng.integers(0, grid.size, size=(instance.n_uavs, instance.L))
        return SearchOutcome(
            grid.controls(sequences), PlanStatus.FEASIBLE, sequences,
            message="random baseline: constraints are not enforced", keep_if_infeasible=True,
        )

    def _draw_in_band(self, instance: PlanningInstance, grid: ControlGrid) -> np.ndarray:
        p = instance.params
        states = np.array(instance.uav_states)
        sequences = np.zeros((instance.n_uavs, instance.L), dtype=np.int64)
        for l in range(instance.L):
            sequences[:, l], states = draw_in_band(states, p, grid, self._rng)
        return sequences


def band_outside(next_states: np.ndarray, p) -> np.ndarray:
    """How far next states ``(..., 5)`` lie outside the altitude band (m), plus 1e3 per
    radian beyond theta_max when set: 0 for an admissible command of the random rule."""
    z = next_states[..., 2]
    outside = np.maximum(p.Z_min - z, 0.0) + np.maximum(z - p.Z_max, 0.0)
    if p.theta_max is not None:
        outside = outside + 1e3 * np.maximum(np.abs(next_states[..., 3]) - p.theta_max, 0.0)
    return outside


def draw_in_band(states: np.ndarray, p, grid: ControlGrid, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One slot of the random rule for UAVs ``states (N, 5)``: per UAV, a grid command
    drawn uniformly among those whose next state keeps the band (and theta_max), else
    the one closest to it; the indices ``(N,)`` and the next states ``(N, 5)``."""
    nxt = step(states[:, None, :], grid.commands[None, :, :], p.tau, p.g)  # (N, K, 5)
    outside = band_outside(nxt, p)
    chosen = np.zeros(states.shape[0], dtype=np.int64)
    for h in range(states.shape[0]):
        allowed = np.flatnonzero(outside[h] == 0.0)
        if allowed.size:
            chosen[h] = allowed[rng.integers(allowed.size)]
        else:
            chosen[h] = int(np.argmin(outside[h]))
    return chosen, nxt[np.arange(states.shape[0]), chosen]


def estimate(size: ProblemSize, options: RandomOptions = RandomOptions()) -> WorkEstimate:
    """Per slot, every UAV's K next states (and their altitude check): N K numbers, a few times."""
    per_slot = size.n_uavs * size.K * 5 * 8 * 8
    return WorkEstimate("random", size, MIB // 4 + per_slot, float(size.L * per_slot), f"the {size.n_uavs} x K = {size.n_uavs * size.K} next states of a slot")


def _make(context: PlannerContext, options: RandomOptions) -> RandomPlanner:
    return RandomPlanner(context, options)


SPEC = BackendSpec(
    "random", RandomOptions, _make, "the paper's randomised baseline (uniform grid commands)", estimate,
    BackendCapabilities(enforces_constraints=False, in_default_comparison=True),
)
