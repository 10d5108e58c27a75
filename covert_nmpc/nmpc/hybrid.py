"""The ``hybrid`` backend: the exact tree search and the NMPC, each seeding the other.

- ``tree-then-nmpc`` (default): tree-exact finds the best grid plan (14); the NMPC
  starts from it. The NMPC never returns less than a feasible seed, so the hybrid's
  exact J is at least tree-exact's on every instance.
- ``nmpc-then-tree``: the NMPC plans first (warm-started as usual); its plan,
  projected onto the grid, is tree-exact's first incumbent. The grid optimum is the
  same with or without it; the incumbent can only shorten the search.
- ``both``: NMPC, then tree-exact with its incumbent, then the NMPC seeded with the
  grid optimum.

With ``sign_fix`` the grid optimum also seeds an NMPC with the sign-fixing
treatment of |dd| (:class:`~covert_nmpc.nmpc.options.AbsMode`; the seed is its only
start): the two treatments stop at different local maxima on some instances, so the
better of both is kept.
``nmpc.orchestration.n_starts`` > 1 adds constant grid plans as further starts of the seeded NMPC.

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
from typing import ClassVar

import numpy as np

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError
from covert_nmpc.model import PlanningInstance
from covert_nmpc.nmpc.backend import NmpcPlanner
from covert_nmpc.nmpc.estimate import nmpc_estimate
from covert_nmpc.nmpc.options import AbsMode, NmpcOptions
from covert_nmpc.nmpc.selection import Candidate, score_candidates
from covert_nmpc.planners.base import Planner, PlannerContext, PlanResult, PlanStatus, SearchOutcome
from covert_nmpc.planners.budget import DEFAULT_MEMORY_LIMIT_GIB, ProblemSize, WorkEstimate, check_memory_limit
from covert_nmpc.planners.capabilities import BackendCapabilities
from covert_nmpc.planners.horizon import PlannerOptions
from covert_nmpc.planners.spec import BackendSpec
from tree_search.backends import solve_exact
from tree_search.estimate import exact_estimate
from tree_search.options import TreeExactOptions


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
    (``[planner.hybrid.nmpc.formulation]``, ``.solver``, ``.orchestration``, ``.build``,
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
    }

    mode: HybridMode = option(HybridMode.TREE_THEN_NMPC, "which part seeds which: tree-then-nmpc, nmpc-then-tree or both")
    sign_fix: bool = option(False, "also seed an NMPC with the sign-fixing |dd| treatment from the grid optimum (one start)")
    memory_limit_gib: float = option(
        DEFAULT_MEMORY_LIMIT_GIB, "larger problems are refused before anything is allocated (the larger of its two parts' estimates); the limit of both parts", "GiB"
    )
    tree: TreeExactOptions = option(factory=lambda: HYBRID_TREE_DEFAULT, help="the tree-exact part")
    nmpc: NmpcOptions = option(factory=NmpcOptions, help="the NMPC part")

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.mode, str):
            try:
                object.__setattr__(self, "mode", HybridMode(self.mode))
            except ValueError:
                raise InputError("mode", f"unknown value {self.mode!r} (known: {', '.join(m.value for m in HybridMode)})") from None
        elif not isinstance(self.mode, HybridMode):
            raise InputError("mode", f"must be one of {[m.value for m in HybridMode]}, got {self.mode!r}")
        if not isinstance(self.sign_fix, bool):
            raise InputError("sign_fix", f"must be true or false, got {self.sign_fix!r}")
        check_memory_limit(self.memory_limit_gib)
        if not isinstance(self.tree, TreeExactOptions):
            raise InputError("tree", f"must be a TreeExactOptions ([planner.hybrid.tree] table), got {self.tree!r}")
        if not isinstance(self.nmpc, NmpcOptions):
            raise InputError("nmpc", f"must be an NmpcOptions ([planner.hybrid.nmpc.*] tables), got {self.nmpc!r}")
        # the one limit of both parts (a limit the parts were given is replaced)
        object.__setattr__(self, "tree", replace(self.tree, memory_limit_gib=self.memory_limit_gib, horizon=self.horizon))
        object.__setattr__(
            self, "nmpc", replace(self.nmpc, horizon=self.horizon, build=replace(self.nmpc.build, memory_limit_gib=self.memory_limit_gib))
        )

    def nmpc_part(self, abs_mode: AbsMode | None = None) -> NmpcOptions:
        """The options of the NMPC part; with ``abs_mode`` those of the part seeded with
        that treatment of |dd| (the seed its only start)."""
        if abs_mode is None:
            return self.nmpc
        return replace(
            self.nmpc, formulation=replace(self.nmpc.formulation, abs_mode=abs_mode), orchestration=replace(self.nmpc.orchestration, n_starts=1)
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

    def _tree(self, instance: PlanningInstance, incumbent: PlanResult | None) -> PlanResult:
        controls = incumbent.controls if incumbent is not None and incumbent.status.ok else None
        return solve_exact(instance, controls, self.options.tree, self.context.fallback_weights)

    def _plan(self, instance: PlanningInstance, seed_controls: np.ndarray | None) -> SearchOutcome:
        mode = self.options.mode
        parts: list[tuple[str, PlanResult]] = []
        if mode in (HybridMode.NMPC_THEN_TREE, HybridMode.BOTH):
            parts.append(("nmpc", self.nmpc.plan(instance, seed_controls)))
            parts.append(("tree", self._tree(instance, parts[-1][1])))
        else:
            parts.append(("tree", self._tree(instance, None)))
        if mode in (HybridMode.TREE_THEN_NMPC, HybridMode.BOTH):
            tree = parts[-1][1]
            seed = tree.controls if tree.status.ok else seed_controls
            parts.append(("nmpc seeded", self.nmpc.plan(instance, seed)))
            if self.nmpc_sign_fix is not None:
                parts.append(("nmpc sign-fix seeded", self.nmpc_sign_fix.plan(instance, seed)))
        stats: dict[str, float] = {}
        for label, r in parts:
            key = label.replace(" ", "_")
            stats[f"{key}.objective"] = r.objective if r.status.ok else float("nan")
            stats[f"{key}.time_s"] = r.solve_time_s
            stats.update({f"{key}.{k}": v for k, v in r.stats.items() if k in ("nodes", "leaves", "nlp_iterations", "nlp_converged")})
        message = "; ".join(f"{label}: {r.status.value} J={r.objective:.6g}" for label, r in parts)
        ok = [(label, r) for label, r in parts if r.status.ok]
        if ok:
            label, best = max(ok, key=lambda item: item[1].objective)  # first on ties: max keeps the first
            return SearchOutcome(best.controls, PlanStatus.FEASIBLE, best.sequences, stats, f"{message}; returned {label}")
        status = PlanStatus.INFEASIBLE if any(r.status is PlanStatus.INFEASIBLE for _, r in parts) else PlanStatus.FAILED
        # the parts' fallbacks (the NMPC parts' own, in their box): the best by the fallback rule
        scored = score_candidates(instance, [Candidate(label, r.controls, False) for label, r in parts], self.context.fallback_weights)
        own = scored.candidates[scored.least_violation()].controls
        return SearchOutcome(None, status, stats=stats, message=message, fallback_start=parts[-1][1].controls, fallback_controls=own)


def estimate(size: ProblemSize, options: HybridOptions = HybridOptions()) -> WorkEstimate:
    """The larger of its parts' estimates (they run one after the other)."""
    tree = exact_estimate(size, options.tree)
    nlp = nmpc_estimate(size, options.nmpc.solver.max_iter, options.nmpc.orchestration.n_starts)
    parts = 2 if options.sign_fix else 1
    big = max(tree, nlp, key=lambda e: e.bytes)
    return WorkEstimate("hybrid", size, big.bytes, tree.operations + parts * nlp.operations, f"its {big.backend} part: {big.dominant}")


def _make(context: PlannerContext, options: HybridOptions) -> HybridPlanner:
    return HybridPlanner(context, options)


SPEC = BackendSpec(
    "hybrid", HybridOptions, _make, "tree-exact and the NMPC seeding each other, the better plan by the exact J", estimate,
    BackendCapabilities(in_default_comparison=True),
)
