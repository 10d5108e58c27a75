"""The ``hybrid`` backend: the exact tree search and the NMPC, each seeding the other.

- ``tree-then-nmpc`` (default): tree-exact finds the best grid plan (14); the NMPC
  starts from it. The NMPC never returns less than a feasible seed, so the hybrid's
  exact J is at least tree-exact's on every instance.
- ``nmpc-then-tree``: the NMPC plans first (warm-started as usual); its plan,
  projected onto the grid, is tree-exact's first incumbent. The grid optimum is the
  same with or without it; the incumbent can only shorten the search.
- ``both``: NMPC, then tree-exact with its incumbent, then the NMPC seeded with the
  grid optimum.

With ``nmpc_sign_fix`` the grid optimum also seeds an NMPC with the sign-fixing
treatment of |dd| (:class:`~covert_nmpc.nmpc.options.AbsMode`; the seed is its only
start): the two treatments stop at different local maxima on some instances, so the
better of both is kept.
``nmpc_n_starts`` > 1 adds constant grid plans as further starts of the seeded NMPC.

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
from dataclasses import dataclass

import numpy as np

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError
from covert_nmpc.model import PlanningInstance
from covert_nmpc.nmpc.backend import NmpcPlanner
from covert_nmpc.nmpc.estimate import nmpc_estimate
from covert_nmpc.nmpc.options import AbsMode, NlpSolver, NmpcOptions
from covert_nmpc.nmpc.selection import Candidate, score_candidates
from covert_nmpc.planners.base import Planner, PlannerContext, PlanResult, PlanStatus, SearchOutcome
from covert_nmpc.planners.budget import DEFAULT_MEMORY_LIMIT_GIB, ProblemSize, WorkEstimate
from covert_nmpc.planners.capabilities import BackendCapabilities
from covert_nmpc.planners.spec import BackendSpec
from tree_search.backends import solve_exact
from tree_search.estimate import exact_estimate
from tree_search.options import TreeExactOptions


class HybridMode(enum.Enum):
    TREE_THEN_NMPC = "tree-then-nmpc"
    NMPC_THEN_TREE = "nmpc-then-tree"
    BOTH = "both"


@dataclass(frozen=True)
class HybridOptions:
    """Options of ``hybrid`` (TOML table ``[planner.hybrid]``); the NMPC part uses the
    ``nmpc`` defaults except for the fields named ``nmpc_*``."""

    mode: HybridMode = option(HybridMode.TREE_THEN_NMPC, "which part seeds which: tree-then-nmpc, nmpc-then-tree or both")
    tree_max_nodes: int | None = option(2_000_000, "tree-exact node budget", "nodes")
    tree_time_limit_s: float | None = option(None, "tree-exact wall-clock budget (unset: none)", "s")
    nmpc_time_budget_s: float | None = option(1.0, "NMPC time_budget_s per call", "s")
    nmpc_n_starts: int = option(1, "NMPC initial guesses per call (the seed, then constant grid plans)")
    nmpc_sign_fix: bool = option(False, "also seed an NMPC with the sign-fixing |dd| treatment from the grid optimum (one start)")
    nmpc_solver: NlpSolver = option(NlpSolver.IPOPT, "NLP solver of the NMPC parts: ipopt or fatrop")
    nmpc_jit: bool = option(False, "compiled NLP functions in the NMPC parts (nmpc option jit, default cache directory)")
    memory_limit_gib: float = option(DEFAULT_MEMORY_LIMIT_GIB, "larger problems are refused before anything is allocated (the larger of its two parts' estimates)", "GiB")

    def __post_init__(self) -> None:
        if isinstance(self.mode, str):
            try:
                object.__setattr__(self, "mode", HybridMode(self.mode))
            except ValueError:
                raise InputError("mode", f"unknown value {self.mode!r} (known: {', '.join(m.value for m in HybridMode)})") from None
        elif not isinstance(self.mode, HybridMode):
            raise InputError("mode", f"must be one of {[m.value for m in HybridMode]}, got {self.mode!r}")
        if not isinstance(self.nmpc_sign_fix, bool):
            raise InputError("nmpc_sign_fix", f"must be true or false, got {self.nmpc_sign_fix!r}")
        self.tree_options()  # validates the tree_* fields
        object.__setattr__(self, "nmpc_solver", self.nmpc_options().solver)  # validates the nmpc_* fields; a TOML string becomes the enum

    def tree_options(self) -> TreeExactOptions:
        try:
            return TreeExactOptions(max_nodes=self.tree_max_nodes, time_limit_s=self.tree_time_limit_s, memory_limit_gib=self.memory_limit_gib)
        except InputError as err:
            if err.field == "memory_limit_gib":
                raise
            raise InputError(f"tree_{err.field}", err.message) from None

    def nmpc_options(self, abs_mode: AbsMode = AbsMode.SMOOTH) -> NmpcOptions:
        """Options of the smooth NMPC part, or of the sign-fix part (the seed only: one start)."""
        starts = self.nmpc_n_starts if abs_mode is AbsMode.SMOOTH else 1
        try:
            return NmpcOptions(
                time_budget_s=self.nmpc_time_budget_s, n_starts=starts, solver=self.nmpc_solver, jit=self.nmpc_jit, abs_mode=abs_mode,
                memory_limit_gib=self.memory_limit_gib,
            )
        except InputError as err:
            if err.field == "memory_limit_gib":
                raise
            raise InputError(f"nmpc_{err.field}", err.message) from None


class HybridPlanner(Planner):
    name = "hybrid"

    def __init__(self, context: PlannerContext, options: HybridOptions = HybridOptions()) -> None:
        super().__init__(context, options)
        self.options: HybridOptions = options
        self.nmpc = NmpcPlanner(context, options.nmpc_options())
        self.nmpc_sign_fix = NmpcPlanner(context, options.nmpc_options(AbsMode.SIGN_FIX)) if options.nmpc_sign_fix else None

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
        return solve_exact(instance, controls, self.options.tree_options(), self.context.fallback_weights)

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
    tree = exact_estimate(size, options.tree_options())
    nlp = nmpc_estimate(size, NmpcOptions().max_iter, options.nmpc_n_starts)
    parts = 2 if options.nmpc_sign_fix else 1
    big = max(tree, nlp, key=lambda e: e.bytes)
    return WorkEstimate("hybrid", size, big.bytes, tree.operations + parts * nlp.operations, f"its {big.backend} part: {big.dominant}")


def _make(context: PlannerContext, options: HybridOptions) -> HybridPlanner:
    return HybridPlanner(context, options)


SPEC = BackendSpec(
    "hybrid", HybridOptions, _make, "tree-exact and the NMPC seeding each other, the better plan by the exact J", estimate,
    BackendCapabilities(in_default_comparison=True),
)
