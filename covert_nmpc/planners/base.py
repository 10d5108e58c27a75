"""The planner protocol: ``plan(instance) -> PlanResult``, shared by every backend.

A backend may optimise any surrogate internally; the result it returns is always
re-scored by the shared model (:func:`finish_plan`), so ``objective`` is the exact J
of (13) and ``status`` is honest. An infeasible or failed solve returns the shared
fallback plan (docs/model.md section 7) with that status; a backend never raises mid-flight
for a problem it cannot solve.
"""

from __future__ import annotations

import abc
import enum
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covert_nmpc.model import FEASIBILITY_TOL, ControlGrid, PlanningInstance, ViolationWeights, score_plan


class PlanStatus(enum.Enum):
    """Outcome of one planning step (docs/instances.md)."""

    OPTIMAL = "optimal"  #: proved optimal over the backend's search space
    FEASIBLE = "feasible"  #: satisfies every constraint, optimality not proved
    INFEASIBLE = "infeasible"  #: no plan found that satisfies the constraints; fallback given
    FAILED = "failed"  #: the solver broke down (error, time-out); fallback given

    @property
    def code(self) -> int:
        return list(PlanStatus).index(self)

    @classmethod
    def from_code(cls, code: int) -> "PlanStatus":
        return list(cls)[int(code)]

    @property
    def ok(self) -> bool:
        return self in (PlanStatus.OPTIMAL, PlanStatus.FEASIBLE)


@dataclass(frozen=True)
class PlanResult:
    """A joint plan for all N UAVs, as the planning UAV sees it."""

    status: PlanStatus
    controls: np.ndarray  #: (N, L, 3) commands [v, mu, phi]
    objective: float  #: exact J (13) of ``controls``, by the shared model
    solve_time_s: float
    sequences: np.ndarray | None = None  #: (N, L) grid indices, or None if off-grid
    fallback: bool = False  #: True when ``controls`` come from the fallback rule
    total_violation: float = 0.0  #: weighted violation of ``controls`` (0 if feasible)
    stats: dict[str, float] = field(default_factory=dict)  #: backend counters
    message: str = ""

    def first_control(self, uav: int) -> np.ndarray:
        return self.controls[uav, 0]

    def to_json_dict(self, planner: int) -> dict[str, Any]:
        """The ``solve --json`` object of docs/instances.md."""
        return {
            "status": self.status.value,
            "objective": self.objective,
            "sequences": None if self.sequences is None else self.sequences.astype(int).tolist(),
            "controls": self.controls.tolist(),
            "first_control": self.controls[planner, 0].tolist(),
            "solve_time_s": self.solve_time_s,
            "fallback": self.fallback,
            "total_violation": self.total_violation,
            "stats": self.stats,
            "message": self.message,
        }


@dataclass(frozen=True)
class PlannerContext:
    """What a backend gets when it is created for one UAV of a run."""

    uav: int = 0  #: index of the UAV that owns this planner
    seed: int = 0  #: seed for any randomness of the backend
    fallback_weights: ViolationWeights = ViolationWeights()


class Planner(abc.ABC):
    """A planning backend. One instance per UAV; it may keep state between slots."""

    name: str = "planner"

    def __init__(self, context: PlannerContext) -> None:
        self.context = context

    @abc.abstractmethod
    def plan(self, instance: PlanningInstance, seed_controls: np.ndarray | None = None) -> PlanResult:
        """Plan for every UAV of ``instance``.

        ``seed_controls (N, L, 3)``, if given, is a plan to warm-start from (an
        incumbent for discrete backends, an initial guess for continuous ones).
        """

    def reset(self) -> None:
        """Forget any state kept between slots (warm starts)."""


def finish_plan(
    instance: PlanningInstance,
    controls: np.ndarray | None,
    claimed: PlanStatus,
    started: float,
    *,
    sequences: np.ndarray | None = None,
    stats: dict[str, float] | None = None,
    message: str = "",
    tol: float = FEASIBILITY_TOL,
    fallback_start: np.ndarray | None = None,
    weights: ViolationWeights = ViolationWeights(),
) -> PlanResult:
    """Re-score a backend's plan with the shared model and apply the fallback rule.

    ``claimed`` is what the backend believes. A plan claimed optimal or feasible that
    fails the shared checker (beyond ``tol``) is reported infeasible. Whenever the
    final status is infeasible or failed, the plan is replaced by the shared fallback
    (seeded from the backend's plan if it has one, else ``fallback_start``).
    """
    from covert_nmpc.planners.fallback import fallback_plan

    stats = dict(stats or {})
    status = claimed
    if controls is not None:
        controls, problem = _inside_box(instance, controls)
        if problem:
            status, message = PlanStatus.FAILED, (message + "; " if message else "") + f"backend returned invalid controls: {problem}"
            controls = None
    if controls is not None and status.ok:
        score = score_plan(instance, controls, tol)
        if score.feasible:
            return PlanResult(status, controls, score.objective, time.perf_counter() - started, sequences, False, 0.0, stats, message)
        worst = ", ".join(v.describe() for v in score.violations[:3])
        status, message = PlanStatus.INFEASIBLE, (message + "; " if message else "") + f"plan failed the shared check: {worst}"
    if status.ok:  # claimed success without a plan
        status = PlanStatus.FAILED
    start = controls if controls is not None else fallback_start
    fb_controls, fb_sequences, fb_score = fallback_plan(instance, start, weights)
    return PlanResult(
        status,
        fb_controls,
        fb_score.objective,
        time.perf_counter() - started,
        fb_sequences,
        True,
        0.0 if fb_score.feasible else float(fb_score.margins.total_violation(weights)),
        stats,
        message,
    )


#: Controls may leave the box of docs/model.md section 6 by this much (relative to each
#: bound's scale) and are then clipped onto it; further out they are invalid.
BOX_TOL = 1e-6


def _inside_box(instance: PlanningInstance, controls: np.ndarray) -> tuple[np.ndarray | None, str]:
    """Check a backend's controls against shape, finiteness and the box (v in
    [V_max/n_v, V_max], |mu| <= U_max, |phi| <= Phi_max); clip tiny excursions."""
    controls = np.asarray(controls, dtype=float)
    if controls.shape != (instance.n_uavs, instance.L, 3):
        return None, f"shape {controls.shape}, expected {(instance.n_uavs, instance.L, 3)}"
    if not np.all(np.isfinite(controls)):
        return None, "not finite"
    grid = ControlGrid(instance.params)
    lo, hi = grid.lower, grid.upper
    scale = np.maximum(np.abs(hi), 1.0)
    excess = np.maximum(lo - controls, 0.0) + np.maximum(controls - hi, 0.0)
    if np.any(excess > BOX_TOL * scale):
        worst = np.unravel_index(np.argmax(excess / scale), excess.shape)
        return None, f"control {list(worst)} = {controls[worst]:.6g} outside [{lo[worst[-1]]:.6g}, {hi[worst[-1]]:.6g}]"
    return np.clip(controls, lo, hi), ""


def grid_of(instance: PlanningInstance) -> ControlGrid:
    """The control grid (14) of an instance's parameters."""
    return ControlGrid(instance.params)
