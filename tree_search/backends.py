"""The tree-search backends ``tree-exact``, ``tree-paper`` and ``tree-brute``.

Each is a search (``_search_exact``, ``_search_paper``, ``_search_brute``) that returns
a :class:`~covert_nmpc.planners.base.SearchOutcome`, run by a thin
:class:`~covert_nmpc.planners.Planner` for the registry, whose ``plan`` template
re-scores and checks the outcome and gives the shared fallback. The library functions
``solve_exact``, ``solve_paper`` and ``solve_brute`` plan one instance through that
same template. They never raise for an instance that cannot be solved: no feasible
combination gives status ``infeasible`` with the shared fallback plan.

Before anything is allocated the template checks each backend's memory estimate from
N, M, L and K (:mod:`tree_search.estimate`); beyond the options' ``memory_limit_gib`` it
returns status ``failed`` with the one-line reason and the fallback plan, and an
allocation that fails all the same (a ``MemoryError``) gives status ``failed`` and the
fallback too, never an exception.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance, ViolationWeights
from covert_nmpc.model.plan import check_controls
from covert_nmpc.planners.base import Planner, PlannerContext, PlanResult, PlanStatus, SearchOutcome
from covert_nmpc.planners.budget import ProblemSize, WorkEstimate
from covert_nmpc.planners.capabilities import BackendCapabilities
from covert_nmpc.planners.spec import BackendSpec
from tree_search.brute import TooManyCombinations, enumerate_all
from tree_search.candidates import SearchProblem, build_problem
from tree_search.estimate import brute_estimate, exact_estimate, paper_estimate
from tree_search.exact import Budget, branch_and_bound
from tree_search.exact import SearchOutcome as TreeOutcome
from tree_search.options import TreeBruteOptions, TreeExactOptions, TreePaperOptions
from tree_search.paper import paper_collision_rule


def _stage_stats(problem: SearchProblem, stats: dict[str, float]) -> None:
    for u in problem.uavs:
        c = u.counts
        stats[f"uav{u.uav}.vertices_outside"] = c.vertices_outside
        stats[f"uav{u.uav}.after_altitude"] = c.after_altitude
        stats[f"uav{u.uav}.after_avg_distance"] = c.after_avg_distance
        stats[f"uav{u.uav}.after_snr"] = c.after_snr


def _seed_codes(instance: PlanningInstance, seed_controls: np.ndarray | None) -> tuple[np.ndarray | None, str]:
    """Project a seed plan onto the grid (14); an unusable seed is ignored with a note."""
    if seed_controls is None:
        return None, ""
    try:
        check_controls(instance, seed_controls)
    except ValueError as err:
        return None, f"seed ignored: {err}"
    grid = ControlGrid(instance.params)
    return grid.encode(grid.project(np.asarray(seed_controls, dtype=float))), ""


def _outcome(
    problem: SearchProblem,
    outcome: TreeOutcome,
    stats: dict[str, float],
    found: PlanStatus,
    notes: list[str],
    seed_controls: np.ndarray | None,
) -> SearchOutcome:
    stats.update(nodes=outcome.nodes, leaves=outcome.leaves, complete=float(outcome.complete))
    if outcome.codes is not None:
        status = found if outcome.complete else PlanStatus.FEASIBLE
        if not outcome.complete:
            notes.append("budget exhausted: best combination found so far, optimality not proved")
        return SearchOutcome(problem.controls(outcome.codes), status, problem.sequences(outcome.codes), stats, "; ".join(notes))
    if outcome.complete:
        notes.append("no combination of grid sequences satisfies the constraints")
    else:
        notes.append("budget exhausted before any feasible combination was found")
    return SearchOutcome(None, PlanStatus.INFEASIBLE, stats=stats, message="; ".join(notes), fallback_start=seed_controls)


def solve_exact(
    instance: PlanningInstance,
    incumbent_controls: np.ndarray | None = None,
    options: TreeExactOptions = TreeExactOptions(),
    weights: ViolationWeights = ViolationWeights(),
) -> PlanResult:
    """The optimum of full enumeration of the grid (14), by branch and bound.

    ``incumbent_controls (N, L, 3)`` (for example an NMPC plan) is projected onto the
    grid and, if that combination is feasible, used as the first incumbent; the answer
    is the same with or without it. Status ``optimal`` when the search completed,
    ``feasible`` when the budget ran out with an incumbent, ``infeasible`` (with the
    shared fallback, weighted by ``weights``) when no combination is feasible or none
    was found in the budget; ``failed`` (with the fallback) beyond the memory limit.
    """
    return EXACT_SPEC.factory(PlannerContext(fallback_weights=weights), options).plan(instance, incumbent_controls)


def _search_exact(instance: PlanningInstance, incumbent_controls: np.ndarray | None, options: TreeExactOptions) -> SearchOutcome:
    started = time.perf_counter()
    codes, note = _seed_codes(instance, incumbent_controls)
    problem = build_problem(instance, prefilter=options.snr_prefilter, aggregate=options.aggregate_bounds)
    built = time.perf_counter()
    outcome = branch_and_bound(problem, Budget(options.max_nodes, options.time_limit_s), codes, options.share_bounds)
    stats: dict[str, float] = {"build_s": built - started, "search_s": time.perf_counter() - built}
    notes = [note] if note else []
    if codes is not None:  # an incumbent was given: did its projection onto the grid start the search?
        stats["incumbent_seeded"] = float(outcome.seeded)
        notes.append("incumbent: the seed's grid projection" if outcome.seeded else "incumbent ignored: the seed's grid projection is infeasible")
    _stage_stats(problem, stats)
    return _outcome(problem, outcome, stats, PlanStatus.OPTIMAL, notes, incumbent_controls)


def solve_paper(
    instance: PlanningInstance,
    seed_controls: np.ndarray | None = None,
    options: TreePaperOptions = TreePaperOptions(),
    weights: ViolationWeights = ViolationWeights(),
) -> PlanResult:
    """The paper's procedure (section III-A): pruning, vertex-removal rule, then (7).

    Its answer is the best surviving combination, which need not be the optimum (the
    removal rule is a heuristic), so a success is reported ``feasible``, never
    ``optimal``; ``seed_controls`` only seeds the fallback.
    """
    return PAPER_SPEC.factory(PlannerContext(fallback_weights=weights), options).plan(instance, seed_controls)


def _search_paper(instance: PlanningInstance, seed_controls: np.ndarray | None, options: TreePaperOptions) -> SearchOutcome:
    started = time.perf_counter()
    problem = build_problem(instance, prefilter=False)
    reduced, removed = paper_collision_rule(problem, options.collision_tie)
    built = time.perf_counter()
    outcome = branch_and_bound(reduced, Budget(options.max_nodes, options.time_limit_s))
    stats: dict[str, float] = {"build_s": built - started, "search_s": time.perf_counter() - built}
    _stage_stats(problem, stats)
    for u, r in zip(reduced.uavs, removed):
        stats[f"uav{u.uav}.collision_vertices_removed"] = r
        stats[f"uav{u.uav}.after_collision"] = u.size
    notes = ["paper's procedure: best surviving combination, optimality not claimed"]
    return _outcome(reduced, outcome, stats, PlanStatus.FEASIBLE, notes, seed_controls)


def solve_brute(
    instance: PlanningInstance,
    seed_controls: np.ndarray | None = None,
    options: TreeBruteOptions = TreeBruteOptions(),
    weights: ViolationWeights = ViolationWeights(),
) -> PlanResult:
    """Plain enumeration; refuses (status ``failed``, the count in the message) above
    ``max_combinations``. For direct use that raises instead, see
    :func:`tree_search.brute.enumerate_all`."""
    return BRUTE_SPEC.factory(PlannerContext(fallback_weights=weights), options).plan(instance, seed_controls)


def _search_brute(instance: PlanningInstance, seed_controls: np.ndarray | None, options: TreeBruteOptions) -> SearchOutcome:
    timings: dict[str, float] = {}
    try:
        outcome = enumerate_all(instance, options.max_combinations, options.chunk_size, timings=timings)
    except TooManyCombinations as err:
        return SearchOutcome.failed(str(err), seed_controls)
    grid = ControlGrid(instance.params)
    stats: dict[str, float] = {"nodes": outcome.nodes, "leaves": outcome.leaves, "complete": 1.0, **timings}
    if outcome.codes is None:
        msg = "no combination of grid sequences satisfies the constraints"
        return SearchOutcome(None, PlanStatus.INFEASIBLE, stats=stats, message=msg, fallback_start=seed_controls)
    sequences = grid.decode(outcome.codes)
    return SearchOutcome(grid.controls(sequences), PlanStatus.OPTIMAL, sequences, stats)


Search = Callable[[PlanningInstance, "np.ndarray | None", Any], SearchOutcome]
Estimate = Callable[[ProblemSize, Any], WorkEstimate]


class TreePlanner(Planner):
    """A registry planner around one of the searches above, with its options and the
    memory estimate of its registry entry."""

    def __init__(self, context: PlannerContext, options: object, search: Search, estimate: Estimate, name: str) -> None:
        super().__init__(context, options)
        self.name = name
        self._search = search
        self._estimate = estimate

    def work_estimate(self, size: ProblemSize) -> WorkEstimate:
        return self._estimate(size, self.options)

    def search(self, instance: PlanningInstance, seed_controls: np.ndarray | None = None) -> SearchOutcome:
        return self._search(instance, seed_controls, self.options)


def _spec(name: str, options_type: type, search: Search, summary: str, estimate: Estimate, capabilities: BackendCapabilities) -> BackendSpec:
    return BackendSpec(name, options_type, lambda context, options: TreePlanner(context, options, search, estimate, name), summary, estimate, capabilities)


EXACT_SPEC = _spec(
    "tree-exact", TreeExactOptions, _search_exact, "exact tree search (branch and bound, the optimum of full enumeration)", exact_estimate,
    BackendCapabilities(in_default_comparison=True),
)
PAPER_SPEC = _spec(
    "tree-paper", TreePaperOptions, _search_paper, "the paper's tree search with its collision vertex-removal rule", paper_estimate,
    BackendCapabilities(in_default_comparison=True, paper_method=True),
)
BRUTE_SPEC = _spec(
    "tree-brute", TreeBruteOptions, _search_brute, "full enumeration of all grid combinations (reference)", brute_estimate,
    BackendCapabilities(is_reference=True),
)
