"""The planner protocol: ``plan(instance) -> PlanResult``, shared by every backend.

``Planner.plan`` is a template no backend overrides (a subclass that tries is refused
when it is defined): a backend implements :meth:`Planner.search`, which returns a
:class:`SearchOutcome` (its plan or none, the status it claims, counters, a message),
and ``plan`` always passes that outcome through the shared :func:`finish_plan`: the
box check, the re-scoring by the shared model (so ``objective`` is the exact J of (13)
and ``status`` is honest at the one tolerance ``FEASIBILITY_TOL``) and, when the
status is infeasible or failed, the shared fallback plan (docs/model.md section 7)
with the run's ``[planner.fallback]`` weights. ``plan`` also refuses a problem beyond
the backend's memory estimate and turns a ``MemoryError`` into status ``failed``, the
same way for every backend; a backend never raises mid-flight for a problem it cannot
solve.
"""

from __future__ import annotations

import abc
import enum
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance, ViolationWeights, score_plan
from covert_nmpc.model.constraints import lexicographically_better
from covert_nmpc.model.specs import Layer
from covert_nmpc.planners.budget import ProblemSize, ResourceLimits, WorkEstimate, over_limit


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
    #: the first layer (docs/model.md section 7) that ``controls`` violate: None when they
    #: are feasible, else the layer the plan gave up (lower layers may be violated too)
    given_up: Layer | None = None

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
            "given_up": None if self.given_up is None else self.given_up.value,
            "stats": self.stats,
            "message": self.message,
        }


@dataclass(frozen=True)
class PlannerContext:
    """What a backend gets when it is created for one UAV of a run."""

    uav: int = 0  #: index of the UAV that owns this planner
    seed: int = 0  #: seed for any randomness of the backend
    fallback_weights: ViolationWeights = ViolationWeights()


@dataclass(frozen=True)
class SearchOutcome:
    """What a backend's :meth:`Planner.search` found, before the shared check.

    ``controls (N, L, 3)`` is the backend's plan, or None when it has none. ``claimed``
    is the status the backend believes; the shared check decides the status returned
    (a plan claimed optimal that fails it is reported infeasible). There is no
    objective: the returned one is always the shared model's exact J. ``fallback_start``
    seeds the shared fallback when there is no plan (for example the seed plan).
    ``fallback_controls``: the backend's own fallback plan (a continuous backend's
    minimum-violation plan in its own box); the shared rule flies it instead of its grid
    plan when it is lexicographically better (docs/model.md section 7).
    ``keep_if_infeasible``: the plan is returned even when it fails the check (status
    ``infeasible``, no fallback): the random baseline, which ignores the constraints by
    design (docs/model.md section 7).
    """

    controls: np.ndarray | None
    claimed: PlanStatus
    sequences: np.ndarray | None = None  #: (N, L) grid indices of ``controls``, or None
    stats: dict[str, float] = field(default_factory=dict)  #: backend counters
    message: str = ""
    fallback_start: np.ndarray | None = None
    keep_if_infeasible: bool = False
    fallback_controls: np.ndarray | None = None

    @classmethod
    def failed(cls, message: str, fallback_start: np.ndarray | None = None, stats: dict[str, float] | None = None) -> "SearchOutcome":
        """No plan: the backend broke down (or refused); the fallback is flown."""
        return cls(None, PlanStatus.FAILED, stats=dict(stats or {}), message=message, fallback_start=fallback_start)


class Planner(abc.ABC):
    """A planning backend. One instance per UAV; it may keep state between slots.

    A backend implements :meth:`search` (and, if it keeps state, :meth:`observe` and
    :meth:`reset`), and :meth:`work_estimate` if it has a memory estimate (the one on its
    registry entry). :meth:`plan` is final: defining a subclass that overrides it is a
    ``TypeError``.
    """

    name: str = "planner"

    def __init__(self, context: PlannerContext, options: object | None = None) -> None:
        self.context = context
        self.options = options

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "plan" in cls.__dict__:
            raise TypeError(
                f"{cls.__name__} overrides Planner.plan; implement search() instead "
                "(plan() always re-scores, checks and falls back through the shared model)"
            )

    def plan(self, instance: PlanningInstance, seed_controls: np.ndarray | None = None) -> PlanResult:
        """Plan for every UAV of ``instance``: the backend's :meth:`search`, always
        finished by the shared :func:`finish_plan` with the context's fallback weights.

        ``seed_controls (N, L, 3)``, if given, is a plan to warm-start from (an
        incumbent for discrete backends, an initial guess for continuous ones); it also
        seeds the fallback when the search is refused or runs out of memory.
        """
        started = time.perf_counter()
        seed = seed_controls if _usable(instance, seed_controls) else None
        estimate = self.work_estimate(ProblemSize.of_instance(instance))
        reason = None if estimate is None else over_limit(estimate, ResourceLimits.from_options(self.options))
        if reason is not None:  # refused before the search allocates anything
            outcome = SearchOutcome.failed(reason, seed)
        else:
            try:
                outcome = self.search(instance, seed_controls)
            except MemoryError as err:
                outcome = SearchOutcome.failed(f"out of memory: {type(err).__name__}: {err}", seed)
        if not isinstance(outcome, SearchOutcome):
            raise TypeError(f"{type(self).__name__}.search returned {type(outcome).__name__}, not a SearchOutcome")
        result = finish_plan(instance, outcome, started, self.context.fallback_weights)
        self.observe(result)
        return result

    @abc.abstractmethod
    def search(self, instance: PlanningInstance, seed_controls: np.ndarray | None) -> SearchOutcome:
        """The backend's own search for a joint plan of ``instance`` (see :meth:`plan`)."""

    def work_estimate(self, size: ProblemSize) -> WorkEstimate | None:
        """Memory and work of one plan call for ``size`` (None: never refused); a
        backend returns the estimate of its registry entry with its options."""
        return None

    def observe(self, result: PlanResult) -> None:
        """Called with the final result of every :meth:`plan` (after the shared check
        and any fallback), for backends that warm-start the next slot from it."""

    def reset(self) -> None:
        """Forget any state kept between slots (warm starts)."""


def finish_plan(
    instance: PlanningInstance,
    outcome: SearchOutcome,
    started: float,
    weights: ViolationWeights = ViolationWeights(),
) -> PlanResult:
    """Re-score a backend's outcome with the shared model and apply the fallback rule.

    Controls of the wrong shape, not finite or outside the box give status ``failed``.
    A plan claimed optimal or feasible that fails the shared checker (at
    ``FEASIBILITY_TOL``) is reported infeasible. Whenever the final status is
    infeasible or failed, the plan is replaced by the shared fallback with ``weights``
    (seeded from the backend's plan if it has one, else ``outcome.fallback_start``),
    unless ``outcome.keep_if_infeasible``; the backend's own ``fallback_controls`` (if
    valid) replace the grid plan when they are lexicographically better. The result's
    ``given_up`` names the first layer its plan violates.
    """
    from covert_nmpc.planners.fallback import fallback_plan

    stats, message, status, controls = dict(outcome.stats), outcome.message, outcome.claimed, outcome.controls
    if controls is not None:
        controls, problem = _inside_box(instance, controls)
        if problem:
            status, message = PlanStatus.FAILED, (message + "; " if message else "") + f"backend returned invalid controls: {problem}"
            controls = None
    if controls is not None and (status.ok or outcome.keep_if_infeasible):
        score = score_plan(instance, controls)
        if score.feasible:
            status = status if status.ok else PlanStatus.FEASIBLE
            return PlanResult(status, controls, score.objective, time.perf_counter() - started, outcome.sequences, False, 0.0, stats, message)
        if outcome.keep_if_infeasible:
            violation = float(score.margins.total_violation(weights))
            return PlanResult(
                PlanStatus.INFEASIBLE, controls, score.objective, time.perf_counter() - started, outcome.sequences, False, violation, stats, message, score.given_up
            )
        worst = ", ".join(v.describe() for v in score.violations[:3])
        status, message = PlanStatus.INFEASIBLE, (message + "; " if message else "") + f"plan failed the shared check: {worst}"
    if status.ok:  # claimed success without a plan
        status = PlanStatus.FAILED
    start = controls if controls is not None else (outcome.fallback_start if _usable(instance, outcome.fallback_start) else None)
    fb_sequences: np.ndarray | None
    fb_controls, fb_sequences, fb_score = fallback_plan(instance, start, weights)
    own = outcome.fallback_controls
    if own is not None and _usable(instance, own):
        own, problem = _inside_box(instance, own)
        if own is not None:
            own_score = score_plan(instance, own)
            if own_score.feasible or lexicographically_better(
                own_score.margins.layer_violations(weights), own_score.objective, fb_score.margins.layer_violations(weights), fb_score.objective
            ):
                fb_controls, fb_sequences, fb_score = own, None, own_score
                stats["own_fallback"] = 1.0
            else:
                stats["own_fallback"] = 0.0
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
        fb_score.given_up,
    )


def _usable(instance: PlanningInstance, controls: np.ndarray | None) -> bool:
    """Whether ``controls`` can seed the fallback: shape (N, L, 3) and finite."""
    if controls is None:
        return False
    controls = np.asarray(controls)
    return controls.shape == (instance.n_uavs, instance.L, 3) and bool(np.all(np.isfinite(controls)))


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
