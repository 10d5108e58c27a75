"""The ``nmpc`` backend: continuous commands by multiple-shooting NLP (CasADi).

Per slot: fill the cached NLP of the instance's shape with the instance's numbers,
solve it from one or more initial guesses, and return the best feasible plan among
the NLP results and the guesses themselves, as a search outcome that the planner
template re-scores by the shared model (:func:`covert_nmpc.planners.base.finish_plan`).

Initial guesses, in order: the given seed; else the previous slot's plan shifted by
one slot (warm start); else the shared fallback rule's grid plan (cold start); then
constant grid plans up to ``n_starts``. With ``retry`` (default), a slot where no
solve converged is solved once more from the fallback rule's plan, if at most half
the time budget is spent; the retry may use the other half. When no NLP result and
no guess is feasible, the fallback rule's plan is checked too before giving up (it is
returned as ``feasible`` when it passes).

Time budget: the clock starts after the one-off NLP builds. Each solve stops at
time_budget_s / (n_starts x rounds) (IPOPT's max_wall_time; rounds = sign_rounds
for AbsMode.SIGN_FIX, else 1), the retry at time_budget_s / (2 x rounds), and no
start begins once the budget is spent (the retry once half of it is), so a slot's
solves end within the budget. fatrop has no such limit inside a
solve: with it the budget is only checked between starts.

Statuses (always with a plan, never an exception):

- ``feasible``: the returned plan passes the shared checker at the shared
  ``FEASIBILITY_TOL`` (1e-9). The NLP gets no slack for that: it keeps every
  constraint ``backoff`` inside its bound, so that IPOPT's own tolerance
  (``constr_viol_tol``) does not leave the plan outside.
  The message says whether it is an NLP result or a starting plan (for example
  the seed, kept because the NLP failed or found less).
- ``infeasible``: no candidate passes, and the solver reported local
  infeasibility, or converged to a point that fails the check, or the robust
  altitude band is empty. The backend's own fallback (below) or the shared grid
  fallback, the better by the fallback rule, is returned.
- ``failed``: no candidate passes and the solver broke down (iteration or time
  budget, evaluation error, non-finite numbers), or the NLP's estimated memory is
  beyond ``memory_limit_gib`` (:mod:`covert_nmpc.nmpc.estimate`; checked before it is
  built, by the planner template), or an allocation failed. The same fallback is
  returned (the shared grid fallback alone when the backend never reached its search).

The backend's own fallback (option ``fallback``, :mod:`covert_nmpc.nmpc.fallback_nlp`):
when no candidate passes, a minimum-violation NLP in the backend's box, layer by layer
(safety, surveillance, average distance, then J; docs/model.md section 7), started from
the better of the shared grid fallback and the least-violation candidate; its best
iterate by the rule is offered to the template (``SearchOutcome.fallback_controls``),
or returned ``feasible`` when it satisfies every constraint.

Ctrl-C is not a breakdown: it stops IPOPT within an iteration and leaves plan() as
KeyboardInterrupt (no further start, no retry).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance
from covert_nmpc.model.plan import score_batch
from covert_nmpc.nmpc.constraints import constraint_bounds
from covert_nmpc.nmpc.estimate import nmpc_estimate
from covert_nmpc.nmpc.fallback_nlp import RelaxedNlp
from covert_nmpc.nmpc.nlp import build_problem
from covert_nmpc.nmpc.options import AbsMode, FallbackMode, NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import SIGN_BLOCK, instance_values
from covert_nmpc.nmpc.selection import Candidate, score_candidates
from covert_nmpc.nmpc.solver import BuiltSolver, Duals, SolveOutcome
from covert_nmpc.nmpc.warm_start import (
    FALLBACK_START,
    Start,
    constant_grid_plans,
    fallback_start,
    initial_vector,
    into_box,
    shifted,
    shifted_duals,
    sign_parameters,
    valid_plan,
)
from covert_nmpc.planners.base import Planner, PlannerContext, PlanResult, PlanStatus, SearchOutcome
from covert_nmpc.planners.budget import ProblemSize, WorkEstimate
from covert_nmpc.planners.cem import cem_estimate, cem_search, distinct_plans, lexicographic_ranking, search_rng
from covert_nmpc.planners.fallback import fallback_plan
from covert_nmpc.planners.capabilities import BackendCapabilities
from covert_nmpc.planners.spec import BackendSpec

#: lbx, ubx, lbg, ubg of one solve.
Bounds = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class NmpcPlanner(Planner):
    """Continuous NMPC over the hull of the grid; one NLP cache per planner."""

    name = "nmpc"

    def __init__(self, context: PlannerContext, options: NmpcOptions = NmpcOptions()) -> None:
        super().__init__(context, options)
        self.options: NmpcOptions = options
        self._solvers: dict[ProblemShape, BuiltSolver] = {}
        self._relaxed: dict[ProblemShape, RelaxedNlp] = {}
        self._previous: np.ndarray | None = None
        #: the shape, plan and multipliers of the last NLP result returned (for warm_multipliers)
        self._previous_duals: tuple[ProblemShape, np.ndarray, Duals] | None = None
        self._winner_duals: tuple[ProblemShape, np.ndarray, Duals] | None = None

    def reset(self) -> None:
        """Forget the previous plan (the NLP cache is kept: it holds no slot data)."""
        self._previous = None
        self._previous_duals = None

    def remember(self, controls: np.ndarray, duals: tuple[ProblemShape, Duals] | None = None) -> None:
        """Warm-start the next slot from ``controls (N, L, 3)`` (a caller's final plan).

        ``duals``: the shape and multipliers of the solve that found ``controls`` (as
        :attr:`last_duals` gives them), for a primal-dual warm start. Without them, the
        multipliers of this planner's last NLP result are kept only if ``controls`` is
        that result."""
        self._previous = np.asarray(controls, dtype=float)
        if duals is not None:
            self._previous_duals = (duals[0], self._previous, duals[1])
        elif self._previous_duals is not None and not np.array_equal(self._previous_duals[1], self._previous):
            self._previous_duals = None

    @property
    def last_duals(self) -> tuple[ProblemShape, Duals] | None:
        """The shape and multipliers of the NLP result the last plan() returned (None when
        it returned a starting plan or the fallback)."""
        prev = self._previous_duals
        return None if prev is None else (prev[0], prev[2])

    def work_estimate(self, size: ProblemSize) -> WorkEstimate:
        return estimate(size, self.options)

    def search(self, instance: PlanningInstance, seed_controls: np.ndarray | None = None) -> SearchOutcome:
        self._winner_duals = None
        try:
            return self._plan(instance, seed_controls)
        except MemoryError:
            raise  # the template's "out of memory"
        except Exception as err:  # the backend boundary: report, never raise mid-flight
            start = seed_controls if valid_plan(instance, seed_controls) else None
            return SearchOutcome.failed(f"nmpc error: {type(err).__name__}: {err}", start)

    def observe(self, result: PlanResult) -> None:
        """Warm-start the next slot from the plan returned (the fallback included), with
        the multipliers of the NLP result that found it, if it is one."""
        self._previous = result.controls
        won = self._winner_duals
        self._previous_duals = won if won is not None and np.array_equal(won[1], result.controls) else None

    # -- one slot -------------------------------------------------------------------
    def solver_for(self, shape: ProblemShape) -> tuple[BuiltSolver, float]:
        """The cached solver of ``shape`` and the time spent building it now (0 if cached)."""
        if shape in self._solvers:
            return self._solvers[shape], 0.0
        built = BuiltSolver(shape, self.options, self._wall_limit())
        self._solvers[shape] = built
        return built, built.build_time_s

    def _wall_limit(self) -> float | None:
        """IPOPT's max_wall_time per solve: the slot budget shared by the n_starts starts."""
        o = self.options
        if o.orchestration.time_budget_s is None:
            return None
        return o.orchestration.time_budget_s / (o.start_count * self._rounds())

    def _rounds(self) -> int:
        return self.options.nlp.sign_rounds if self.options.nlp.abs_mode is AbsMode.SIGN_FIX else 1

    def _plan(self, instance: PlanningInstance, seed_controls: np.ndarray | None) -> SearchOutcome:
        o = self.options
        shape = ProblemShape.of(instance)
        built, build_time = self.solver_for(shape)
        notes: list[str] = [built.jit_note] if built.jit_note else []
        stats = {"build_time_s": 0.0, "nlp_solves": 0.0, "nlp_converged": 0.0, "nlp_iterations": 0.0, "nlp_time_s": 0.0, "nlp_warm_solves": 0.0}
        starts = self._starts(instance, seed_controls, notes, built, shape)
        if o.global_search is not None:
            starts = self._global_starts(instance, starts, notes, stats)
        if any(s.duals is not None for s in starts):
            build_time += built.ensure(warm=True)  # one-off, like the build
        stats["build_time_s"] = build_time
        clock = time.perf_counter()  # the time budget covers the solves, not the one-off builds
        V = built.problem.variables
        lbx, ubx = V.bounds(instance, o.nlp.backoff)
        if np.any(lbx > ubx):
            notes.append("robust altitude band Z_min + D_h <= z <= Z_max - D_h is empty")
            return self._finish(instance, [], starts, stats, notes, infeasible=True)
        lbg, ubg = constraint_bounds(list(built.problem.groups), instance, o.nlp.backoff)
        values = instance_values(instance, with_signs=o.nlp.abs_mode is AbsMode.SIGN_FIX)
        bounds = (lbx, ubx, lbg, ubg)
        outcomes: list[tuple[Start, SolveOutcome]] = []
        self._run(built, instance, values, starts, bounds, stats, notes, clock, outcomes)
        if o.orchestration.retry and not any(out.converged for _, out in outcomes) and all(s.label != FALLBACK_START for s in starts):
            half = None if o.orchestration.time_budget_s is None else o.orchestration.time_budget_s / 2
            if half is not None and time.perf_counter() - clock > half:
                notes.append(f"no retry: more than half the time budget {o.orchestration.time_budget_s:g} s spent")
            else:
                extra = fallback_start(instance)
                starts.append(extra)
                limit = None if half is None else half / self._rounds()
                built_s = built.ensure(wall_limit_s=limit)  # one-off, like the build: off the clock
                build_time += built_s
                stats["build_time_s"] = build_time
                self._run(built, instance, values, [extra], bounds, stats, notes, clock + built_s, outcomes, limit)
        return self._finish(instance, outcomes, starts, stats, notes, infeasible=False)

    def _run(
        self,
        built: BuiltSolver,
        instance: PlanningInstance,
        values: dict[str, np.ndarray],
        starts: list[Start],
        bounds: Bounds,
        stats: dict[str, float],
        notes: list[str],
        clock: float,
        outcomes: list[tuple[Start, SolveOutcome]],
        wall_limit_s: float | None = None,
    ) -> None:
        """Solve from each start in turn while the time budget lasts (at least one solve);
        ``wall_limit_s``: IPOPT's limit per solve (None: the planner's)."""
        budget = self.options.orchestration.time_budget_s
        for start in starts:
            if outcomes and budget is not None and time.perf_counter() - clock > budget:
                notes.append(f"time budget {budget:g} s spent before start {start.label}")
                return
            rounds = self._solve_from(built, instance, values, start, bounds, stats, wall_limit_s)
            outcomes.extend((start, outcome) for outcome in rounds)
            summary = ", ".join(f"{out.status} ({out.iterations} it)" for out in rounds)
            notes.append(f"start {start.label}: {summary}")

    def _starts(self, instance: PlanningInstance, seed_controls: np.ndarray | None, notes: list[str], built: BuiltSolver, shape: ProblemShape) -> list[Start]:
        """Initial guesses in order: the seed, else the shifted previous plan (with the
        shifted multipliers of the solve that found it, when ``warm_multipliers``), else
        the fallback rule's grid plan (a cold start); then constant grid plans up to n_starts."""
        starts: list[Start] = []
        if seed_controls is not None:
            if valid_plan(instance, seed_controls):
                starts.append(Start("seed", into_box(instance, seed_controls)))
            else:
                notes.append("seed ignored (wrong shape, non-finite or speed <= 0)")
        warm = None if starts else self.warm_plan(instance)
        if warm is not None:
            starts.append(Start("shift", warm, self._shifted_duals(built, shape)))
        if not starts:
            starts.append(fallback_start(instance))
        grid = ControlGrid(instance.params)
        for extra in constant_grid_plans(grid, instance.n_uavs, instance.L, self.options.orchestration.n_starts):
            if len(starts) >= self.options.orchestration.n_starts:
                break
            starts.append(extra)
        return starts

    def _global_starts(self, instance: PlanningInstance, starts: list[Start], notes: list[str], stats: dict[str, float]) -> list[Start]:
        """The starts of the global search (docs/nmpc.md): the backend's own first start,
        then the best distinct candidates by the fallback rule among the other starts, the
        shifted previous plan (also when a seed is given) and the cross-entropy elites
        (:mod:`covert_nmpc.planners.cem`), up to ``global_search.starts`` in all."""
        gs, weights = self.options.global_search, self.context.fallback_weights
        if gs is None:
            raise ValueError("the global starts need [planner.nmpc.global_search]")
        began = time.perf_counter()
        own, anchors = starts[0], list(starts)
        shift = self.warm_plan(instance)
        if shift is not None and all(a.label != "shift" for a in anchors):
            anchors.append(Start("shift", shift))
        found = cem_search(instance, gs, search_rng(self.context.seed, instance), [a.controls for a in anchors], weights)
        pool = anchors[1:] + [Start(f"cem {k}", c) for k, c in enumerate(found.controls)]
        score = score_batch(instance, np.stack([c.controls for c in pool]), weights)
        order = lexicographic_ranking(score.layers, score.objective, len(pool))
        picks = distinct_plans(np.stack([pool[k].controls for k in order]), gs.starts - 1, gs.distinct, instance, taken=[own.controls])
        chosen = [own] + [pool[order[k]] for k in picks]
        stats["search_samples"] = float(found.scored)
        stats["search_time_s"] = time.perf_counter() - began
        stats["search_starts"] = float(len(chosen))
        notes.append(f"global search: {found.scored} plans scored, best J = {found.objective[0]:.6g}; starts {', '.join(c.label for c in chosen)}")
        return chosen

    def warm_plan(self, instance: PlanningInstance) -> np.ndarray | None:
        """The previous slot's plan shifted by one slot, in the box: the warm start of an
        unseeded plan() on ``instance`` (None: no usable previous plan, or ``warm_start`` off)."""
        if self.options.orchestration.warm_start and self._previous is not None and valid_plan(instance, self._previous):
            return into_box(instance, shifted(self._previous))
        return None

    def _shifted_duals(self, built: BuiltSolver, shape: ProblemShape) -> Duals | None:
        """The previous NLP result's multipliers shifted one slot, if usable for this shape."""
        prev = self._previous_duals
        if not (self.options.solver.warm_multipliers and built.supports_warm and prev is not None and prev[0] == shape):
            return None  # (plan() and remember() keep prev only while it belongs to self._previous)
        return shifted_duals(built.problem.variables, built.problem.groups, prev[2])

    def _solve_from(
        self,
        built: BuiltSolver,
        instance: PlanningInstance,
        values: dict[str, np.ndarray],
        start: Start,
        bounds: Bounds,
        stats: dict[str, float],
        wall_limit_s: float | None = None,
    ) -> list[SolveOutcome]:
        """One start: a single solve (SMOOTH) or up to sign_rounds solves (SIGN_FIX), each
        round from the previous round's result with its signs; every round is returned.
        The start's multipliers (if any) warm-start the first round only."""
        o = self.options
        V, layout = built.problem.variables, built.problem.parameters
        rounds = self._rounds()
        outcomes: list[SolveOutcome] = []
        guess = start.controls
        duals = start.duals
        for _ in range(rounds):
            if o.nlp.abs_mode is AbsMode.SIGN_FIX:
                values = {**values, SIGN_BLOCK: sign_parameters(instance, guess)}
            outcome = built.solve(initial_vector(V, instance, guess), layout.pack(values), *bounds, duals=duals, wall_limit_s=wall_limit_s)
            duals = None
            outcomes.append(outcome)
            stats["nlp_solves"] += 1
            stats["nlp_iterations"] += outcome.iterations
            stats["nlp_time_s"] += outcome.time_s
            stats["nlp_converged"] += float(outcome.converged)
            stats["nlp_warm_solves"] += float(outcome.warm)
            if not outcome.converged or outcome.w is None:
                break
            new_guess = into_box(instance, V.controls(outcome.w))
            if o.nlp.abs_mode is AbsMode.SIGN_FIX and np.array_equal(sign_parameters(instance, new_guess), values[SIGN_BLOCK]):
                break  # signs settled: the next round would solve the same problem
            guess = new_guess
        return outcomes

    def _finish(
        self,
        instance: PlanningInstance,
        outcomes: list[tuple[Start, SolveOutcome]],
        starts: list[Start],
        stats: dict[str, float],
        notes: list[str],
        infeasible: bool,
    ) -> SearchOutcome:
        o = self.options
        candidates: list[Candidate] = []
        for start, outcome in outcomes:
            usable = outcome.w is not None and np.all(np.isfinite(outcome.w)) and (outcome.converged or o.orchestration.accept_unconverged)
            if usable:
                candidates.append(Candidate(f"nlp from {start.label}", into_box(instance, self._controls(instance, outcome)), True, outcome.duals))
        candidates.extend(Candidate(s.label, s.controls, False) for s in starts)
        message = "; ".join(notes)
        scored = score_candidates(instance, candidates, self.context.fallback_weights) if candidates else None
        best = scored.best_feasible() if scored is not None else None
        if best is None and all(s.label != FALLBACK_START for s in starts):
            # last resort before the fallback: the fallback rule's grid plan may be feasible
            extra = fallback_start(instance)
            candidates.append(Candidate(extra.label, extra.controls, False))
            scored = score_candidates(instance, candidates, self.context.fallback_weights)
            best = scored.best_feasible()
        if best is not None and scored is not None:
            winner = scored.candidates[best]
            stats["winner_from_nlp"] = float(winner.from_nlp)
            if winner.duals is not None:
                self._winner_duals = (ProblemShape.of(instance), winner.controls, winner.duals)
            if not winner.from_nlp:
                message += f"; returned starting plan {winner.label} (no NLP result was feasible and better)"
            return SearchOutcome(winner.controls, PlanStatus.FEASIBLE, stats=stats, message=message)
        stats["winner_from_nlp"] = 0.0
        checked_out = any(c.from_nlp for c in candidates)
        infeasible = infeasible or checked_out or any(out.infeasible for _, out in outcomes)
        status = PlanStatus.INFEASIBLE if infeasible else PlanStatus.FAILED
        least = scored.candidates[scored.least_violation()].controls if scored is not None else None
        if o.orchestration.fallback is FallbackMode.GRID:
            return SearchOutcome(least, status, stats=stats, message=message or "no start")
        grid, own, found = self._own_fallback(instance, least, stats, notes)
        message = "; ".join(notes)
        if found:
            return SearchOutcome(own, PlanStatus.FEASIBLE, stats=stats, message=message + "; returned the fallback NLP's plan (it satisfies every constraint)")
        return SearchOutcome(grid, status, stats=stats, message=message, fallback_controls=own)

    def _own_fallback(self, instance: PlanningInstance, start: np.ndarray | None, stats: dict[str, float], notes: list[str]) -> tuple[np.ndarray, np.ndarray, bool]:
        """The backend's fallback in its own box (:mod:`covert_nmpc.nmpc.fallback_nlp`):
        the relaxed NLP from the better (by the fallback rule) of the shared grid fallback
        and ``start``. Returns the grid fallback, the best plan by the rule among it,
        ``start`` and the NLP's iterates, and whether that plan is feasible."""
        o, weights = self.options, self.context.fallback_weights
        grid, _, _ = fallback_plan(instance, start, weights)
        candidates = [Candidate(FALLBACK_START, grid, False)] + ([Candidate("least violation", start, False)] if start is not None else [])
        begin = candidates[score_candidates(instance, candidates, weights).least_violation()].controls
        shape = ProblemShape.of(instance)
        relaxed, built_s = self._relaxed_for(shape)
        values = instance_values(instance, with_signs=o.nlp.abs_mode is AbsMode.SIGN_FIX)
        if o.nlp.abs_mode is AbsMode.SIGN_FIX:
            values = {**values, SIGN_BLOCK: sign_parameters(instance, begin)}
        iterates = relaxed.search(instance, relaxed.base.parameters.pack(values), begin, layered=o.orchestration.fallback is FallbackMode.LAYERED)
        stats["fallback_nlp_build_s"] = built_s
        stats["fallback_nlp_solves"] = float(len(iterates))
        stats["fallback_nlp_iterations"] = float(sum(it.iterations for it in iterates))
        stats["fallback_nlp_time_s"] = float(sum(it.time_s for it in iterates))
        notes.append("fallback nlp: " + (", ".join(f"{it.label}: {it.status} ({it.iterations} it)" for it in iterates) or "no solve"))
        candidates += [Candidate(it.label, into_box(instance, it.controls), True) for it in iterates]
        scored = score_candidates(instance, candidates, weights)
        best = scored.least_violation()
        return grid, scored.candidates[best].controls, bool(scored.feasible[best])

    def _relaxed_for(self, shape: ProblemShape) -> tuple[RelaxedNlp, float]:
        """The cached relaxed NLP of ``shape`` and the time spent building it now (0 if
        cached); on the stacked layout of the planner's NLP (built apart for fatrop)."""
        if shape in self._relaxed:
            return self._relaxed[shape], 0.0
        started = time.perf_counter()
        cached = self._solvers.get(shape)
        base = cached.problem if cached is not None and not cached.problem.variables.stagewise else build_problem(shape, self.options, stagewise=False)
        self._relaxed[shape] = RelaxedNlp(base, self.options, self.context.fallback_weights)
        return self._relaxed[shape], time.perf_counter() - started

    def _controls(self, instance: PlanningInstance, outcome: SolveOutcome) -> np.ndarray:
        if outcome.w is None:
            raise ValueError("a solve that raised has no iterate")
        return self._solvers[ProblemShape.of(instance)].problem.variables.controls(outcome.w)


def estimate(size: ProblemSize, options: NmpcOptions = NmpcOptions()) -> WorkEstimate:
    """The backend's memory and work estimate (:func:`covert_nmpc.nmpc.estimate.nmpc_estimate`)."""
    nlp = nmpc_estimate(size, options.solver.max_iter, options.start_count)
    if options.global_search is None:
        return nlp
    memory, operations = cem_estimate(size, options.global_search)  # before the NLP solves, its memory freed
    return replace(nlp, bytes=max(nlp.bytes, memory), operations=nlp.operations + operations)


def _make(context: PlannerContext, options: NmpcOptions) -> NmpcPlanner:
    return NmpcPlanner(context, options)


SPEC = BackendSpec(
    "nmpc", NmpcOptions, _make, "continuous NMPC: multiple-shooting NLP over the grid hull (CasADi, IPOPT)", estimate,
    BackendCapabilities(in_default_comparison=True),
)
