"""Options of the NMPC backend and the shape that keys its NLP cache.

:class:`NmpcOptions` (TOML table ``[planner.nmpc]``) has one key of its own, the
``horizon`` of every backend (:class:`~covert_nmpc.planners.horizon.PlannerOptions`), and
four groups, each a sub-table, split by what a setting changes:

- :class:`NmpcNlp` ``[planner.nmpc.nlp]``: the NLP itself, that is
  which problem is solved (the smoothing of the objective (13), the sign-fix rounds
  that redefine it, the ``backoff`` that tightens every constraint). A change here
  changes the optimum the solver is asked for.
- :class:`NmpcSolverOptions` ``[planner.nmpc.solver]``: how one NLP solve runs (the
  solver, its iteration limit and tolerances, the Hessian, IPOPT's barrier and warm
  start settings). A change here changes how close one solve gets to that optimum.
- :class:`NmpcOrchestration` ``[planner.nmpc.orchestration]``: what one ``plan()`` call
  does around the solves (the time budget, the number of starts, the warm start from
  the previous slot, the retry, whether an unconverged iterate may be returned).
- :class:`NmpcBuild` ``[planner.nmpc.build]``: how the NLP is built and what it may
  cost (compiled C, the cache directory of the compiled NLPs, the memory limit checked
  before the NLP is built). A change here changes no number of a plan.
- :class:`GlobalStarts` ``[planner.nmpc.global_search]``, unset by default: the global
  search (:mod:`covert_nmpc.planners.cem`) that proposes the NLP's starts; giving the
  table, even empty, turns it on.

One NLP is built per :class:`ProblemShape` (N UAVs, M nodes, L slots, and what the
constraint specs add: with first-step safety the planner's index and the grid size)
and per options of a planner, then reused every slot with new parameter values (states, node predictions,
margins, weights, schedule and the model parameters).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import ClassVar, Hashable

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError, enum_value, require_integer
from covert_nmpc.model import PlanningInstance
from covert_nmpc.model.specs import active_constraints, active_terms, registered_constraints, registered_terms
from covert_nmpc.planners.budget import DEFAULT_MEMORY_LIMIT_GIB, check_memory_limit
from covert_nmpc.planners.cem import CemOptions
from covert_nmpc.planners.horizon import PlannerOptions


class NlpSolver(enum.Enum):
    """The NLP solver inside CasADi."""

    IPOPT = "ipopt"  #: interior point, MUMPS linear solver (default)
    FATROP = "fatrop"  #: structure-exploiting interior point (stage-wise NLP)


class AbsMode(enum.Enum):
    """How the absolute values of the objective (13) are made smooth."""

    SMOOTH = "smooth"  #: |x| ~ sqrt(x^2 + eps^2), one NLP solve
    SIGN_FIX = "sign-fix"  #: |x| = s x with s = sign(x) fixed at the guess, a few rounds


class FallbackMode(enum.Enum):
    """How the backend searches its fallback when no plan satisfies every constraint
    (docs/nmpc.md, :mod:`covert_nmpc.nmpc.fallback_nlp`)."""

    LAYERED = "layered"  #: minimum-violation NLP solved per layer, earlier layers capped at their optimum, then J
    WEIGHTED = "weighted"  #: one minimum-violation NLP, each layer's penalty dominating the next's
    GRID = "grid"  #: the shared grid fallback only (the rule before the fallback NLP)


@dataclass(frozen=True)
class NmpcNlp:
    """Which NLP is solved (``[planner.nmpc.nlp]``)."""

    abs_mode: AbsMode = option(AbsMode.SMOOTH, "treatment of |x| in the objective (13): smooth (one solve) or sign-fix (signs fixed at the guess, a few rounds)")
    eps: float = option(1e-3, "smoothing of |dd| in smooth mode: |x| ~ sqrt(x^2 + eps^2)", "m")
    eps_angle: float = option(0.01, "rounding of the bearing surrogate |dgamma| at 0 and at its ridge pi (smooth mode)", "rad")
    softening: float = option(1.0, "softening length of the bearing where a UAV is above a node", "m")
    sign_rounds: int = option(3, "most rounds of sign-fix (stops early when the signs settle)", "rounds")
    backoff: float = option(
        1e-6, "tightening of every scaled constraint (and of the altitude and theta bounds) in the NLP, so its plans pass the shared check at FEASIBILITY_TOL",
        "scaled units, m, rad",
    )

    def __post_init__(self) -> None:
        _enum(self, "abs_mode", AbsMode)
        _positive(self, "eps")
        _positive(self, "eps_angle")
        if not _is_number(self.softening) or self.softening < 0:
            raise InputError("softening", f"must be a number >= 0 (m), got {self.softening!r}")
        _integer(self, "sign_rounds", 1)
        if not _is_number(self.backoff) or not 0 <= self.backoff < 1:
            raise InputError("backoff", f"must be in [0, 1), got {self.backoff!r}")


@dataclass(frozen=True)
class NmpcSolverOptions:
    """How one NLP solve runs (``[planner.nmpc.solver]``)."""

    name: NlpSolver = option(NlpSolver.IPOPT, "NLP solver: ipopt (MUMPS linear solver) or fatrop (structure-exploiting)")
    max_iter: int = option(200, "solver iteration limit per NLP solve (0: no iteration, only the guesses count)", "iterations")
    tol: float = option(1e-4, "solver convergence tolerance (IPOPT and fatrop tol)")
    constr_viol_tol: float = option(1e-6, "IPOPT constr_viol_tol: largest violation of a scaled constraint row at convergence", "scaled units")
    exact_hessian: bool = option(True, "exact Hessian (false: limited-memory BFGS, measured 4x slower at N = 3)")
    mu_init: float = option(0.1, "IPOPT mu_init of a start without multipliers (IPOPT's default)")
    warm_multipliers: bool = option(False, "IPOPT: start the shifted previous plan from the previous solve's multipliers, shifted")
    warm_mu_init: float = option(1e-5, "IPOPT mu_init of such a primal-dual warm start")
    warm_bound_push: float = option(1e-3, "IPOPT warm_start_bound_push, _bound_frac, _slack_bound_push, _slack_bound_frac, _mult_bound_push of a warm start, in (0, 0.5)")

    def __post_init__(self) -> None:
        _enum(self, "name", NlpSolver)
        _integer(self, "max_iter", 0)
        _positive(self, "tol")
        _positive(self, "constr_viol_tol")
        _positive(self, "mu_init")
        _positive(self, "warm_mu_init")
        if not _is_number(self.warm_bound_push) or not 0 < self.warm_bound_push < 0.5:
            raise InputError("warm_bound_push", f"must be in (0, 0.5), got {self.warm_bound_push!r}")
        _flags(self, "exact_hessian", "warm_multipliers")


@dataclass(frozen=True)
class NmpcOrchestration:
    """What one ``plan()`` call does around the solves (``[planner.nmpc.orchestration]``)."""

    time_budget_s: float | None = option(
        None, "real-time mode: wall-clock budget of one plan() call (all solves of one slot); unset: none, the work is bounded by the solver iterations, the starts and the samples, so a flight does not depend on the load of the machine", "s"
    )
    n_starts: int = option(1, "initial guesses solved per slot (1: the warm start or the seed only)")
    warm_start: bool = option(True, "start from the previous slot's plan, shifted by one slot")
    retry: bool = option(True, "when no start converged and at most half the budget is spent, solve once more from the fallback rule's plan")
    accept_unconverged: bool = option(False, "a non-converged iterate may be returned if it passes the shared check")
    fallback: FallbackMode = option(
        FallbackMode.LAYERED,
        "fallback when no plan satisfies every constraint: layered (a minimum-violation NLP in the box, one solve per layer, then J), "
        "weighted (one such NLP, layer penalties dominating) or grid (the shared grid fallback only)",
    )

    def __post_init__(self) -> None:
        _enum(self, "fallback", FallbackMode)
        if self.time_budget_s is not None:
            _positive(self, "time_budget_s")
        _integer(self, "n_starts", 1)
        _flags(self, "warm_start", "retry", "accept_unconverged")


@dataclass(frozen=True)
class GlobalStarts(CemOptions):
    """The global search that proposes the NLP's starts (``[planner.nmpc.global_search]``,
    docs/nmpc.md): the cross-entropy search's keys and how many of its candidates are refined."""

    starts: int = option(
        3, "NLP starts per slot: the backend's own first start and the best distinct candidates (shifted previous plan, seed, cross-entropy elites) by the fallback rule; giving the table turns the search on"
    )
    distinct: float = option(0.05, "two candidates are distinct when some command differs by more than this fraction of its box width")
    with_starts: bool = option(
        False, "the given starts join the search's first population; false (default): they are candidates of the NLP starts only, and the search explores from the shared centre"
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        _integer(self, "starts", 1)
        if not _is_number(self.distinct) or not 0 <= self.distinct <= 1:
            raise InputError("distinct", f"must be a number in [0, 1], got {self.distinct!r}")


@dataclass(frozen=True)
class NmpcBuild:
    """How the NLP is built and what it may cost (``[planner.nmpc.build]``)."""

    jit: bool = option(False, "evaluate the NLP by compiled C (gcc), compiled once per NLP and cached in jit_cache_dir")
    jit_cache_dir: str = option("", "directory of the compiled NLPs; empty: $XDG_CACHE_HOME/covert_nmpc/nlp (or ~/.cache/covert_nmpc/nlp)", "path")
    memory_limit_gib: float = option(DEFAULT_MEMORY_LIMIT_GIB, "larger NLPs are refused before they are built (the estimate of covert_nmpc.nmpc.estimate)", "GiB")

    def __post_init__(self) -> None:
        _flags(self, "jit")
        if not isinstance(self.jit_cache_dir, str):
            raise InputError("jit_cache_dir", f"must be a string (a directory path, or empty for the default), got {self.jit_cache_dir!r}")
        check_memory_limit(self.memory_limit_gib)


@dataclass(frozen=True)
class NmpcOptions(PlannerOptions):
    """Options of the ``nmpc`` backend (TOML table ``[planner.nmpc]``): four groups,
    each a sub-table (this module's docstring says which setting is in which).

    Each field's meaning and unit are in its metadata (``covert-nmpc options nmpc``).
    """

    #: Keys of older scenario files that are refused with what replaced them.
    REMOVED_OPTIONS: ClassVar[dict[str, str]] = {
        "check_tol": "every plan is checked by the shared model at its one tolerance FEASIBILITY_TOL = 1e-9 "
        "(docs/model.md section 7); delete the key, and raise planner.nmpc.nlp.backoff if the NLP needs more room",
    }
    #: Keys of the flat table of older files whose name changed in the move to a sub-table
    #: (the others kept their name: :func:`~covert_nmpc.config.tables.load_table` finds them).
    MOVED_OPTIONS: ClassVar[dict[str, str]] = {"solver": "solver.name"}
    #: Sub-tables of older files that were renamed: ``[planner.nmpc.formulation]`` is now
    #: ``[planner.nmpc.nlp]`` (``formulation`` is the key of every backend, paper or consistent).
    MOVED_TABLES: ClassVar[dict[str, str]] = {"formulation": "nlp"}
    #: Where the memory limit is (:class:`~covert_nmpc.planners.budget.ResourceLimits`).
    MEMORY_LIMIT_KEY: ClassVar[str] = "build.memory_limit_gib"

    nlp: NmpcNlp = option(factory=NmpcNlp, help="which NLP is solved")
    solver: NmpcSolverOptions = option(factory=NmpcSolverOptions, help="how one NLP solve runs")
    orchestration: NmpcOrchestration = option(factory=NmpcOrchestration, help="what one plan() call does around the solves")
    build: NmpcBuild = option(factory=NmpcBuild, help="how the NLP is built and what it may cost")
    global_search: GlobalStarts | None = option(
        None, "the global search that proposes the NLP's starts (a table; unset: off, the starts of [planner.nmpc.orchestration])", default_text="unset (off)"
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, cls in (("nlp", NmpcNlp), ("solver", NmpcSolverOptions), ("orchestration", NmpcOrchestration), ("build", NmpcBuild)):
            if not isinstance(getattr(self, name), cls):
                raise InputError(name, f"must be a {cls.__name__} ([planner.nmpc.{name}] table), got {getattr(self, name)!r}")
        if self.global_search is not None and not isinstance(self.global_search, GlobalStarts):
            raise InputError("global_search", f"must be a GlobalStarts ([planner.nmpc.global_search] table), got {self.global_search!r}")

    @property
    def start_count(self) -> int:
        """The NLP starts of one slot: the global search's ``starts`` when it is on, else ``n_starts``."""
        return self.orchestration.n_starts if self.global_search is None else self.global_search.starts


@dataclass(frozen=True)
class ProblemShape:
    """What fixes the structure of the NLP; everything else is a parameter.

    N UAVs, M nodes, L slots, and ``keys``: for each constraint spec whose rows need
    more than these (:meth:`~covert_nmpc.model.specs.ConstraintSpec.nlp_key`), and each
    objective term whose stage cost does (the energy term when it is on), its name and
    key. theta_max is a plain variable bound (docs/model.md section 2), so whether it
    is set does not change the NLP and is not part of the shape.

    With first-step safety (:mod:`covert_nmpc.model.first_step`) the NLP has rows on the
    planner's own slot-1 position only, so the planner's index and the grid size K (one
    collision row per other UAV and grid command) are the first-step specs' keys. A
    planner plans for one UAV, so this costs one NLP per planner, not per slot. With one
    UAV there are no others: first-step safety is then the SNR rows (18) of l = 1
    themselves, and the plain NLP is used.
    """

    n_uavs: int
    n_nodes: int
    L: int
    keys: tuple[tuple[str, Hashable], ...] = ()

    @classmethod
    def of(cls, instance: PlanningInstance) -> ProblemShape:
        """The shape of an instance: N, M, L and the keys of the specs that need one."""
        owners = active_constraints(instance) + active_terms(instance)
        keys = tuple((owner.name, key) for owner in owners if (key := owner.nlp_key(instance)) is not None)
        return cls(instance.n_uavs, instance.n_nodes, instance.L, keys)

    def key(self, name: str) -> Hashable | None:
        """The key of the spec ``name`` (None: it has none in this NLP)."""
        return dict(self.keys).get(name)

    def specs(self) -> tuple:
        """The registered constraint specs whose rows and parameters this NLP has."""
        return tuple(spec for spec in registered_constraints() if spec.nlp_present(self))

    def terms(self) -> tuple:
        """The registered objective terms whose stage cost and parameters this NLP has."""
        return tuple(term for term in registered_terms() if term.nlp_present(self))

    @property
    def n_pairs(self) -> int:
        return self.n_uavs * (self.n_uavs - 1) // 2


def _is_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def _positive(options: object, name: str) -> None:
    value = getattr(options, name)
    if not _is_number(value) or value <= 0:
        raise InputError(name, f"must be a finite number > 0, got {value!r}")


def _integer(options: object, name: str, least: int) -> None:
    require_integer(getattr(options, name), name, least)


def _flags(options: object, *names: str) -> None:
    for name in names:
        if not isinstance(getattr(options, name), bool):
            raise InputError(name, f"must be true or false, got {getattr(options, name)!r}")


def _enum(options: object, name: str, enum_type: type[enum.Enum]) -> None:
    """Field ``name`` as a member of ``enum_type`` (a string is converted)."""
    object.__setattr__(options, name, enum_value(getattr(options, name), enum_type, name))
