"""The tree-search backends ``tree-exact``, ``tree-paper`` and ``tree-brute``.

Each is a library function (``solve_exact``, ``solve_paper``, ``solve_brute``) that
takes a planning instance and returns a :class:`~covert_nmpc.planners.PlanResult`
through the shared :func:`~covert_nmpc.planners.finish_plan`, and a thin
:class:`~covert_nmpc.planners.Planner` around it for the registry. They never raise
for an instance that cannot be solved: no feasible combination gives status
``infeasible`` with the shared fallback plan.

Before anything is allocated each solve function estimates its memory from N, M, L
and K (:mod:`tree_search.estimate`); beyond the options' ``memory_limit_gib`` it returns
status ``failed`` with the one-line reason and the fallback plan, and an allocation
that fails all the same (a ``MemoryError``) gives status ``failed`` and the fallback
too, never an exception.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance
from covert_nmpc.model.plan import check_controls
from covert_nmpc.planners.base import Planner, PlannerContext, PlanResult, PlanStatus, finish_plan
from covert_nmpc.planners.budget import ProblemSize, ResourceLimits, WorkEstimate, over_limit
from covert_nmpc.planners.spec import BackendSpec
from tree_search.brute import TooManyCombinations, enumerate_all
from tree_search.candidates import SearchProblem, build_problem
from tree_search.estimate import brute_estimate, exact_estimate, paper_estimate
from tree_search.exact import Budget, SearchOutcome, branch_and_bound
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


def _finish(
    instance: PlanningInstance,
    problem: SearchProblem,
    outcome: SearchOutcome,
    started: float,
    stats: dict[str, float],
    found: PlanStatus,
    notes: list[str],
    seed_controls: np.ndarray | None,
) -> PlanResult:
    stats.update(nodes=outcome.nodes, leaves=outcome.leaves, complete=float(outcome.complete))
    if outcome.codes is not None:
        status = found if outcome.complete else PlanStatus.FEASIBLE
        if not outcome.complete:
            notes.append("budget exhausted: best combination found so far, optimality not proved")
        return finish_plan(
            instance, problem.controls(outcome.codes), status, started,
            sequences=problem.sequences(outcome.codes), stats=stats, message="; ".join(notes),
        )
    if outcome.complete:
        notes.append("no combination of grid sequences satisfies the constraints")
    else:
        notes.append("budget exhausted before any feasible combination was found")
    return finish_plan(instance, None, PlanStatus.INFEASIBLE, started, stats=stats, message="; ".join(notes), fallback_start=seed_controls)


def _bounded(
    instance: PlanningInstance,
    seed_controls: np.ndarray | None,
    options: object,
    estimate: Callable[[ProblemSize, object], WorkEstimate],
    solve: Callable[[], PlanResult],
) -> PlanResult:
    """``solve()`` unless the estimate is beyond the memory limit; either refusal and a
    ``MemoryError`` give status ``failed`` with the message and the fallback plan."""
    started = time.perf_counter()
    reason = over_limit(estimate(ProblemSize.of_instance(instance), options), ResourceLimits.from_options(options))
    if reason is None:
        try:
            return solve()
        except MemoryError as err:
            reason = f"out of memory: {type(err).__name__}: {err}"
    seed = seed_controls if seed_controls is not None and np.shape(seed_controls) == (instance.n_uavs, instance.L, 3) else None
    return finish_plan(instance, None, PlanStatus.FAILED, started, message=reason, fallback_start=seed)


def solve_exact(
    instance: PlanningInstance,
    incumbent_controls: np.ndarray | None = None,
    options: TreeExactOptions = TreeExactOptions(),
) -> PlanResult:
    """The optimum of full enumeration of the grid (14), by branch and bound.

    ``incumbent_controls (N, L, 3)`` (for example an NMPC plan) is projected onto the
    grid and, if that combination is feasible, used as the first incumbent; the answer
    is the same with or without it. Status ``optimal`` when the search completed,
    ``feasible`` when the budget ran out with an incumbent, ``infeasible`` (with the
    shared fallback) when no combination is feasible or none was found in the budget;
    ``failed`` (with the fallback) beyond the memory limit (:func:`_bounded`).
    """
    return _bounded(instance, incumbent_controls, options, exact_estimate, lambda: _solve_exact(instance, incumbent_controls, options))


def _solve_exact(instance: PlanningInstance, incumbent_controls: np.ndarray | None, options: TreeExactOptions) -> PlanResult:
    started = time.perf_counter()
    codes, note = _seed_codes(instance, incumbent_controls)
    problem = build_problem(instance, prefilter=options.snr_prefilter, aggregate=options.aggregate_bounds)
    built = time.perf_counter()
    outcome = branch_and_bound(problem, Budget(options.max_nodes, options.time_limit_s), codes, options.share_bounds)
    stats: dict[str, float] = {"build_s": built - started, "search_s": time.perf_counter() - built}
    _stage_stats(problem, stats)
    return _finish(instance, problem, outcome, started, stats, PlanStatus.OPTIMAL, [note] if note else [], incumbent_controls)


def solve_paper(
    instance: PlanningInstance,
    seed_controls: np.ndarray | None = None,
    options: TreePaperOptions = TreePaperOptions(),
) -> PlanResult:
    """The paper's procedure (section III-A): pruning, vertex-removal rule, then (7).

    Its answer is the best surviving combination, which need not be the optimum (the
    removal rule is a heuristic), so a success is reported ``feasible``, never
    ``optimal``; ``seed_controls`` only seeds the fallback.
    """
    return _bounded(instance, seed_controls, options, paper_estimate, lambda: _solve_paper(instance, seed_controls, options))


def _solve_paper(instance: PlanningInstance, seed_controls: np.ndarray | None, options: TreePaperOptions) -> PlanResult:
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
    return _finish(instance, reduced, outcome, started, stats, PlanStatus.FEASIBLE, notes, seed_controls)


def solve_brute(
    instance: PlanningInstance,
    seed_controls: np.ndarray | None = None,
    options: TreeBruteOptions = TreeBruteOptions(),
) -> PlanResult:
    """Plain enumeration; refuses (status ``failed``, the count in the message) above
    ``max_combinations``. For direct use that raises instead, see
    :func:`tree_search.brute.enumerate_all`."""
    return _bounded(instance, seed_controls, options, brute_estimate, lambda: _solve_brute(instance, seed_controls, options))


def _solve_brute(instance: PlanningInstance, seed_controls: np.ndarray | None, options: TreeBruteOptions) -> PlanResult:
    started = time.perf_counter()
    timings: dict[str, float] = {}
    try:
        outcome = enumerate_all(instance, options.max_combinations, options.chunk_size, timings=timings)
    except TooManyCombinations as err:
        return finish_plan(instance, None, PlanStatus.FAILED, started, message=str(err), fallback_start=seed_controls)
    grid = ControlGrid(instance.params)
    stats: dict[str, float] = {"nodes": outcome.nodes, "leaves": outcome.leaves, "complete": 1.0, **timings}
    if outcome.codes is None:
        msg = "no combination of grid sequences satisfies the constraints"
        return finish_plan(instance, None, PlanStatus.INFEASIBLE, started, stats=stats, message=msg, fallback_start=seed_controls)
    sequences = grid.decode(outcome.codes)
    return finish_plan(instance, grid.controls(sequences), PlanStatus.OPTIMAL, started, sequences=sequences, stats=stats)


class TreePlanner(Planner):
    """A registry planner around one of the solve functions above, with its options."""

    def __init__(self, context: PlannerContext, options: object, solve: Callable[..., PlanResult], name: str) -> None:
        super().__init__(context)
        self.options = options
        self.name = name
        self._solve = solve

    def plan(self, instance: PlanningInstance, seed_controls: np.ndarray | None = None) -> PlanResult:
        return self._solve(instance, seed_controls, self.options)


def _spec(name: str, options_type: type, solve: Callable[..., PlanResult], summary: str, estimate: Callable[..., WorkEstimate]) -> BackendSpec:
    return BackendSpec(name, options_type, lambda context, options: TreePlanner(context, options, solve, name), summary, estimate)


EXACT_SPEC = _spec("tree-exact", TreeExactOptions, solve_exact, "exact tree search (branch and bound, the optimum of full enumeration)", exact_estimate)
PAPER_SPEC = _spec("tree-paper", TreePaperOptions, solve_paper, "the paper's tree search with its collision vertex-removal rule", paper_estimate)
BRUTE_SPEC = _spec("tree-brute", TreeBruteOptions, solve_brute, "full enumeration of all grid combinations (reference)", brute_estimate)
