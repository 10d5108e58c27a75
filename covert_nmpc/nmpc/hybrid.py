"""The ``hybrid`` backend: the exact tree search and the NMPC, each seeding the other.

- ``tree-then-nmpc`` (default): tree-exact finds the best grid plan (14); the NMPC
  starts from it. The NMPC never returns less than a feasible seed, so the hybrid's
  exact J is at least tree-exact's on every instance.
- ``nmpc-then-tree``: the NMPC plans first (warm-started as usual); its plan,
  projected onto the grid, is tree-exact's first incumbent. The grid optimum is the
  same with or without it; the incumbent can only shorten the search.
- ``both``: NMPC, then tree-exact with its incumbent, then the NMPC seeded with the
  grid optimum.

With ``tree_horizon`` shorter than the hybrid's ``horizon`` the tree part plans the
first ``tree_horizon`` slots of the step only (:mod:`covert_nmpc.nmpc.seeding`): in
``nmpc-then-tree`` and ``both`` the NMPC's plan cut to those slots is its incumbent;
its optimum, extended to the full horizon by a tail (the NMPC's plan of the step in
``both``, else the NMPC part's shifted previous plan, else the last command held), is
the seed of the NMPC in ``tree-then-nmpc`` and ``both``, and a candidate of the final
choice. docs/nmpc.md measures both directions.

With ``sign_fix`` the grid optimum also seeds an NMPC with the sign-fixing
treatment of |dd| (:class:`~covert_nmpc.nmpc.options.AbsMode`; the seed is its only
start): the two treatments stop at different local maxima on some instances, so the
better of both is kept.
``nmpc.orchestration.n_starts`` > 1 adds constant grid plans as further starts of the seeded NMPC;
``[planner.hybrid.nmpc.global_search]`` makes the tree's optimum (the seed), the NMPC part's
shifted previous plan and the cross-entropy elites candidates of the NMPC's starts
(docs/nmpc.md, "Global search").

The plan returned is the best by the exact J among the feasible results (each part
comes back through the planner template, so its ``objective`` is the shared model's
J), and it is re-scored once more by the hybrid's own template. Its status is ``feasible`` (the grid optimum is not an optimum
over the continuous box), or ``infeasible`` / ``failed`` when no part found a feasible
plan: then the parts' fallbacks (the NMPC parts' own minimum-violation plans in their
box, :mod:`covert_nmpc.nmpc.fallback_nlp`) are offered, the best by the fallback rule,
and flown unless the shared grid fallback beats it (docs/model.md section 7).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace
from typing import ClassVar, overload

import numpy as np

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError, enum_value
from covert_nmpc.model import PlanningInstance
from covert_nmpc.nmpc.backend import NmpcPlanner
from covert_nmpc.nmpc.estimate import nmpc_estimate
from covert_nmpc.nmpc.options import AbsMode, NmpcOptions
from covert_nmpc.nmpc.seeding import cut_plan, extend_plan, short_instance
from covert_nmpc.nmpc.selection import Candidate, score_candidates
from covert_nmpc.planners.base import Planner, PlannerContext, PlanResult, PlanStatus, SearchOutcome
from covert_nmpc.planners.budget import DEFAULT_MEMORY_LIMIT_GIB, ProblemSize, WorkEstimate, check_memory_limit
from covert_nmpc.planners.capabilities import BackendCapabilities
from covert_nmpc.planners.horizon import PlannerOptions, check_horizon
from covert_nmpc.planners.spec import BackendSpec
from tree_search.backends import solve_exact
from tree_search.estimate import exact_estimate
from tree_search.options import TreeExactOptions

#: The tree part's horizon when ``tree_horizon`` is unset and the hybrid plans longer: the
#: paper's L, where the grid search is fastest (docs/nmpc.md, "NMPC and tree seeding each other").
DEFAULT_TREE_HORIZON = 3


class HybridMode(enum.Enum):
    TREE_THEN_NMPC = "tree-then-nmpc"
    NMPC_THEN_TREE = "nmpc-then-tree"
    BOTH = "both"


#: The tree part's defaults in the hybrid: a larger node budget than tree-exact's own.
HYBRID_TREE_DEFAULT = TreeExactOptions(max_nodes=2_000_000)


@dataclass(frozen=True)
class HybridOptions(PlannerOptions):
    """Options of ``hybrid`` (TOML table ``[planner.hybrid]``): its own keys, the tree part
    ``tree`` (``[planner.hybrid.tree]``, the keys of tree-exact) and the NMPC part ``nmpc``
    (``[planner.hybrid.nmpc.nlp]``, ``.solver``, ``.orchestration``, ``.build``,
    the keys of nmpc). Both parts run under the hybrid's one ``memory_limit_gib``: it
    replaces theirs, which are no keys of the sub-tables (``SHARED_OPTIONS``)."""

    #: Keys of the flat table of older files and where they are now.
    MOVED_OPTIONS: ClassVar[dict[str, str]] = {
        "tree_max_nodes": "tree.max_nodes",
        "tree_time_limit_s": "tree.time_limit_s",
        "nmpc_time_budget_s": "nmpc.orchestration.time_budget_s",
        "nmpc_n_starts": "nmpc.orchestration.n_starts",
        "nmpc_sign_fix": "sign_fix",
        "nmpc_solver": "nmpc.solver.name",
        "nmpc_jit": "nmpc.build.jit",
    }
    #: Keys of the parts that the hybrid's own key sets (its one limit for both parts).
    SHARED_OPTIONS: ClassVar[dict[str, str]] = {
        "tree.memory_limit_gib": "memory_limit_gib", "nmpc.build.memory_limit_gib": "memory_limit_gib", "tree.horizon": "horizon", "nmpc.horizon": "horizon",
        "tree.formulation": "formulation", "nmpc.formulation": "formulation", "tree.terminal": "terminal", "nmpc.terminal": "terminal",
        "tree.first_step_safe": "first_step_safe", "nmpc.first_step_safe": "first_step_safe",
    }

    mode: HybridMode = option(HybridMode.TREE_THEN_NMPC, "which part seeds which: tree-then-nmpc, nmpc-then-tree or both")
    tree_horizon: int | None = option(
        None, "horizon of the tree part, at most the hybrid's (unset: the hybrid's horizon, at most DEFAULT_TREE_HORIZON = 3, the paper's L); shorter: the tree plans the step's first slots and seeds or is seeded across horizons",
        "slots", default_text="min(horizon, 3)",
    )
    sign_fix: bool = option(False, "also seed an NMPC with the sign-fixing |dd| treatment from the grid optimum (one start)")
    memory_limit_gib: float = option(
        DEFAULT_MEMORY_LIMIT_GIB, "larger problems are refused before anything is allocated (the larger of its two parts' estimates); the limit of both parts", "GiB"
    )
    tree: TreeExactOptions = option(factory=lambda: HYBRID_TREE_DEFAULT, help="the tree-exact part")
    nmpc: NmpcOptions = option(factory=NmpcOptions, help="the NMPC part")

    @overload
    def tree_horizon_at(self, horizon: int) -> int: ...
    @overload
    def tree_horizon_at(self, horizon: None) -> int | None: ...
    def tree_horizon_at(self, horizon: int | None) -> int | None:
        """The tree part's horizon when the hybrid plans ``horizon`` slots (None: unknown
        yet, the instance's): ``tree_horizon``, else ``horizon`` capped at
        :data:`DEFAULT_TREE_HORIZON` (the grid has 9^L sequences per UAV; beyond the
        paper's L the tree seeds the first slots and the NMPC plans the rest)."""
        if self.tree_horizon is not None:
            return self.tree_horizon if horizon is None else min(self.tree_horizon, horizon)
        return None if horizon is None else min(horizon, DEFAULT_TREE_HORIZON)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "mode", enum_value(self.mode, HybridMode, "mode"))
        if self.tree_horizon is not None:
            check_horizon(self.tree_horizon, "tree_horizon")
            if self.horizon is not None and self.tree_horizon > self.horizon:
                raise InputError("tree_horizon", f"must be at most the hybrid's horizon {self.horizon} (slots), got {self.tree_horizon}")
        if not isinstance(self.sign_fix, bool):
            raise InputError("sign_fix", f"must be true or false, got {self.sign_fix!r}")
        check_memory_limit(self.memory_limit_gib)
        if not isinstance(self.tree, TreeExactOptions):
            raise InputError("tree", f"must be a TreeExactOptions ([planner.hybrid.tree] table), got {self.tree!r}")
        if not isinstance(self.nmpc, NmpcOptions):
            raise InputError("nmpc", f"must be an NmpcOptions ([planner.hybrid.nmpc.*] tables), got {self.nmpc!r}")
        # the one limit of both parts (a limit the parts were given is replaced)
        # the hybrid's own formulation and terminal set for both parts
        tree = replace(
            self.tree, memory_limit_gib=self.memory_limit_gib, horizon=self.tree_horizon_at(self.horizon), formulation=self.formulation, terminal=self.terminal
        )
        nmpc = replace(
            self.nmpc, horizon=self.horizon, build=replace(self.nmpc.build, memory_limit_gib=self.memory_limit_gib),
            formulation=self.formulation, terminal=self.terminal,
        )
        object.__setattr__(self, "tree", tree)
        object.__setattr__(self, "nmpc", nmpc)

    def nmpc_part(self, abs_mode: AbsMode | None = None) -> NmpcOptions:
        """The options of the NMPC part; with ``abs_mode`` those of the part seeded with
        that treatment of |dd| (the seed its only start)."""
        if abs_mode is None:
            return self.nmpc
        return replace(
            self.nmpc, nlp=replace(self.nmpc.nlp, abs_mode=abs_mode), orchestration=replace(self.nmpc.orchestration, n_starts=1), global_search=None
        )


class HybridPlanner(Planner):
    name = "hybrid"

    def __init__(self, context: PlannerContext, options: HybridOptions = HybridOptions()) -> None:
        super().__init__(context, options)
        self.options: HybridOptions = options
        self.nmpc = NmpcPlanner(context, options.nmpc_part())
        self.nmpc_sign_fix = NmpcPlanner(context, options.nmpc_part(AbsMode.SIGN_FIX)) if options.sign_fix else None

    def reset(self) -> None:
        self.nmpc.reset()
        if self.nmpc_sign_fix is not None:
            self.nmpc_sign_fix.reset()

    def work_estimate(self, size: ProblemSize) -> WorkEstimate:
        return estimate(size, self.options)  # checked before either part allocates

    def search(self, instance: PlanningInstance, seed_controls: np.ndarray | None = None) -> SearchOutcome:
        try:
            return self._plan(instance, seed_controls)
        except MemoryError:
            raise  # the template's "out of memory"
        except Exception as err:  # the backend boundary: report, never raise mid-flight
            return SearchOutcome.failed(f"hybrid error: {type(err).__name__}: {err}")

    def observe(self, result: PlanResult) -> None:
        self.nmpc.remember(result.controls)
        if self.nmpc_sign_fix is not None:
            self.nmpc_sign_fix.remember(result.controls)

    def tree_horizon(self, instance: PlanningInstance) -> int:
        """The tree part's horizon on ``instance``: ``tree_horizon``, at most the instance's L."""
        return self.options.tree_horizon_at(instance.L)

    def _tree(self, instance: PlanningInstance, incumbent: PlanResult | None) -> PlanResult:
        controls = incumbent.controls if incumbent is not None and incumbent.status.ok else None
        return solve_exact(instance, cut_plan(controls, instance.L), self.options.tree, self.context.fallback_weights)

    def _plan(self, instance: PlanningInstance, seed_controls: np.ndarray | None) -> SearchOutcome:
        mode = self.options.mode
        short = short_instance(instance, self.tree_horizon(instance))
        parts: list[_Part] = []
        first = None
        if mode in (HybridMode.NMPC_THEN_TREE, HybridMode.BOTH):
            first = self.nmpc.plan(instance, seed_controls)
            parts.append(_Part.full("nmpc", first))
        tree = self._tree(short, first)
        if short is instance:
            parts.append(_Part.full("tree", tree))
        else:  # its plan extended to the full horizon, judged there
            tail = first.controls if first is not None and first.status.ok else self.nmpc.warm_plan(instance)
            parts.append(_Part.extended(f"tree@L={short.L}", tree, extend_plan(tree.controls, instance.L, tail), instance, self.context))
        if mode in (HybridMode.TREE_THEN_NMPC, HybridMode.BOTH):
            grid = parts[-1]
            seed = grid.controls if grid.result.status.ok else seed_controls
            parts.append(_Part.full("nmpc seeded", self.nmpc.plan(instance, seed)))
            if self.nmpc_sign_fix is not None:
                parts.append(_Part.full("nmpc sign-fix seeded", self.nmpc_sign_fix.plan(instance, seed)))
        stats: dict[str, float] = {}
        for part in parts:
            r, key = part.result, part.key
            stats[f"{key}.objective"] = part.objective if part.ok else float("nan")
            stats[f"{key}.time_s"] = r.solve_time_s
            stats.update({f"{key}.{k}": v for k, v in r.stats.items() if k in ("nodes", "leaves", "nlp_iterations", "nlp_converged", "incumbent_seeded")})
        if short is not instance:
            stats["tree.horizon"] = float(short.L)
        message = "; ".join(part.summary() for part in parts)
        ok = [part for part in parts if part.ok]
        if ok:
            best = max(ok, key=lambda part: part.objective)  # first on ties: max keeps the first
            return SearchOutcome(best.controls, PlanStatus.FEASIBLE, best.sequences, stats, f"{message}; returned {best.label}")
        status = PlanStatus.INFEASIBLE if any(part.result.status is PlanStatus.INFEASIBLE for part in parts) else PlanStatus.FAILED
        # the parts' fallbacks (the NMPC parts' own, in their box): the best by the fallback rule
        scored = score_candidates(instance, [Candidate(part.label, part.controls, False) for part in parts], self.context.fallback_weights)
        own = scored.candidates[scored.least_violation()].controls
        return SearchOutcome(None, status, stats=stats, message=message, fallback_start=parts[-1].controls, fallback_controls=own)


@dataclass(frozen=True)
class _Part:
    """One part's result and its plan over the hybrid's full horizon, with the exact J
    and feasibility there (those of its result when it planned the full horizon)."""

    label: str
    result: PlanResult
    controls: np.ndarray
    ok: bool
    objective: float
    sequences: np.ndarray | None

    @property
    def key(self) -> str:
        return self.label.split("@")[0].replace(" ", "_")

    def summary(self) -> str:
        own = f"{self.label}: {self.result.status.value} J={self.result.objective:.6g}"
        if self.controls is self.result.controls:
            return own
        return own + (f" (extended: J={self.objective:.6g})" if self.ok else " (extended: infeasible)")

    @classmethod
    def full(cls, label: str, result: PlanResult) -> "_Part":
        return cls(label, result, result.controls, result.status.ok, result.objective, result.sequences)

    @classmethod
    def extended(cls, label: str, result: PlanResult, controls: np.ndarray, instance: PlanningInstance, context: PlannerContext) -> "_Part":
        """A part that planned fewer slots: ``controls`` is its plan extended to ``instance``,
        scored there by the shared model (a grid plan of its horizon, no longer one of the full)."""
        scored = score_candidates(instance, [Candidate(label, controls, False)], context.fallback_weights)
        ok = result.status.ok and bool(scored.feasible[0])
        return cls(label, result, controls, ok, float(scored.objective[0]), None)


def estimate(size: ProblemSize, options: HybridOptions = HybridOptions()) -> WorkEstimate:
    """The larger of its parts' estimates (they run one after the other)."""
    tree = exact_estimate(replace(size, L=options.tree_horizon_at(size.L)), options.tree)
    nlp = nmpc_estimate(size, options.nmpc.solver.max_iter, options.nmpc.start_count)
    parts = 2 if options.sign_fix else 1
    big = max(tree, nlp, key=lambda e: e.bytes)
    return WorkEstimate("hybrid", size, big.bytes, tree.operations + parts * nlp.operations, f"its {big.backend} part: {big.dominant}")


def _make(context: PlannerContext, options: HybridOptions) -> HybridPlanner:
    return HybridPlanner(context, options)


SPEC = BackendSpec(
    "hybrid", HybridOptions, _make, "tree-exact and the NMPC seeding each other, the better plan by the exact J", estimate,
    BackendCapabilities(in_default_comparison=True),
)
