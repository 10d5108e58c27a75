"""Exact joint search (S3) by branch and bound over the per-UAV candidates.

The problem has the structure that makes branch and bound work:

* the objective (13) is a sum of per-UAV shares, J = s_0 + s_1 + ... + s_{N-1};
* the SNR constraint (7)/(18) is, per (node, slot), a sum of per-UAV terms >= C (as is
  every sum constraint: :class:`~covert_nmpc.model.specs.Scope` ``UAV_SUM``);
* collisions (8)/(19) are pairwise (as is every pair constraint), the rest per UAV
  (pruned before the search, :mod:`tree_search.candidates`).

UAVs are fixed one at a time in the order h = 0..N-1, each UAV's candidates in
order of share descending. At a node with UAVs 0..d-1 fixed:

* upper bound on J = partial sum + s_d + best remaining share of every unfixed UAV;
  because the candidates of UAV d are sorted, the first candidate whose bound falls
  below the incumbent ends the loop;
* SNR bound, per (node, slot): partial sum + term of UAV d + largest remaining term
  of every unfixed UAV must reach C, else the candidate is skipped;
* the remaining UAVs' candidates are filtered by collision with each UAV fixed (from
  pair tables computed once at the root), so the best remaining shares and SNR terms
  above are taken over compatible candidates only;
* pair bound: for a pair that can collide, the best share of the later UAV among the
  partners clear of candidate c replaces its best share (skips c);
* last-UAV and last-pair bounds (:class:`~tree_search.bounds.LastUavTable`): the best
  share the last UAV (the last two UAVs) can have while bringing the SNR still missing.

Before the search, :func:`~tree_search.bounds.propagate` drops candidates that no
feasible combination uses.

Sums are always taken in the order h = 0..N-1 (left to right), exactly as the
reference enumeration does; floating-point addition is monotone, so the bounds are
valid bounds of the computed J and F, and the search returns bit for bit the
enumeration's optimum. Ties are kept exact: a subtree is pruned only if its bound is
below the incumbent, or equal to it with a combination prefix that comes later in the
order of docs/model.md section 6 (UAV 0's sequence code most significant).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from tree_search.bounds import BOUND_SLACK, LastUavTable, boxes, compatible, conflicting_specs, propagate
from tree_search.candidates import SearchProblem

#: Nodes before the SNR-aware share bounds switch on (a deterministic warm-up).
SHARE_BOUNDS_AFTER = 8
#: Tries of the last-pair bound at a depth before it is dropped there if it never pruned.
PAIR_TRIALS = 24


def _rows(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``values[idx]`` for an ascending subset ``idx`` of the rows; all rows: no copy."""
    return values if idx.size == values.shape[0] else values[idx]


@dataclass(frozen=True)
class Budget:
    """Search limits: ``max_nodes`` tree nodes (prefixes and leaves), ``time_limit_s`` seconds."""

    max_nodes: int | None = None
    time_limit_s: float | None = None


@dataclass(frozen=True)
class SearchOutcome:
    """Result of a joint search.

    ``codes (N,)`` is the best combination found (None if none), ``objective`` its J
    as the sum of shares in order h = 0..N-1 (-inf if none); ``complete`` is True when
    the search ran to the end, so the answer is proved (optimal, or infeasible when
    ``codes`` is None). ``nodes`` counts fixed prefixes, ``leaves`` complete
    combinations evaluated. ``seeded``: a given incumbent was feasible and started the
    search as its first incumbent.
    """

    codes: np.ndarray | None
    objective: float
    complete: bool
    nodes: int
    leaves: int
    seeded: bool = False


class BranchAndBound:
    """One run of the exact search on a :class:`SearchProblem`."""

    def __init__(self, problem: SearchProblem, budget: Budget = Budget(), share_bounds: bool = True, share_bounds_after: int = SHARE_BOUNDS_AFTER) -> None:
        self.budget = budget
        n = problem.n_uavs
        us = problem.uavs
        box = [boxes(u) if u.size else None for u in us]
        clear: dict[tuple[int, int], np.ndarray] = {}
        for h in range(n):
            for g in range(h + 1, n):
                for spec in conflicting_specs(us[h], us[g], problem, box[h], box[g]):  # (19): collision_clear
                    table = spec.clear(us[h].positions, us[g].positions, problem.instance, h, g, problem.tol)
                    clear[h, g] = table if (h, g) not in clear else clear[h, g] & table
        self.problem, self.clear = propagate(problem, clear) if clear else (problem, clear)
        self.uavs = self.problem.uavs
        # pair bound: best share of g among the candidates clear of candidate c of h
        self.pair_best = {}
        for (h, g), table in self.clear.items():
            if table.size == 0:
                self.pair_best[h, g] = np.full(table.shape[0], -np.inf)
                continue
            first = np.argmax(table, axis=1)  # g's candidates are sorted by share descending
            self.pair_best[h, g] = np.where(table[np.arange(first.size), first], self.uavs[g].shares[first], -np.inf)
        self.best_codes: tuple[int, ...] | None = None
        self.best_J = -math.inf
        self.nodes = 0
        self.leaves = 0
        self.exhausted = False
        self._deadline = math.inf
        usable = share_bounds and n >= 2 and all(u.size for u in self.uavs)
        self._usable_last = usable
        self._share_after = share_bounds_after
        self._last: LastUavTable | None = None
        self.pruned_by_pair = 0
        self._pair_stats: dict[int, list[int]] = {}  # depth -> [tries, prunes] of the last-pair bound

    # -- incumbent ------------------------------------------------------------
    def evaluate(self, codes: np.ndarray) -> float | None:
        """J of the combination ``codes (N,)`` if it is feasible, else None."""
        rows = [u.lookup(int(c)) for u, c in zip(self.uavs, codes)]
        if min(rows) < 0:
            return None
        for h in range(len(rows)):
            for g in range(h + 1, len(rows)):
                if not compatible(self.problem, self.uavs[h], rows[h], self.uavs[g], np.array([rows[g]]))[0]:
                    return None
        J = self.uavs[0].shares[rows[0]]
        F = self.uavs[0].snr[rows[0]]
        for u, r in zip(self.uavs[1:], rows[1:]):
            J = J + u.shares[r]
            F = F + u.snr[r]
        return float(J) if bool(np.all(F >= self.problem.floor)) else None

    def offer(self, codes: tuple[int, ...], J: float) -> None:
        """Keep ``codes`` if it beats the incumbent (larger J, or equal J and first in order)."""
        if J > self.best_J or (J == self.best_J and (self.best_codes is None or codes < self.best_codes)):
            self.best_J, self.best_codes = J, codes

    # -- search ---------------------------------------------------------------
    def run(self, incumbent: np.ndarray | None = None) -> SearchOutcome:
        started = time.perf_counter()
        if self.budget.time_limit_s is not None:
            self._deadline = started + self.budget.time_limit_s
        seeded = False
        if incumbent is not None:
            J = self.evaluate(incumbent)
            if J is not None:
                self.offer(tuple(int(c) for c in incumbent), J)
                seeded = True
        if all(u.size > 0 for u in self.uavs):
            allowed = [np.arange(u.size) for u in self.uavs]
            q = self.problem.floor.shape[0]
            self._expand(0, 0.0, np.zeros(q), allowed, self._rest_bounds(allowed, 0), ())
        codes = None if self.best_codes is None else np.array(self.best_codes, dtype=np.int64)
        return SearchOutcome(codes, self.best_J, not self.exhausted, self.nodes, self.leaves, seeded)

    def _rest_bounds(self, allowed: list[np.ndarray], start: int) -> list[tuple[float, np.ndarray]]:
        """Best share and largest SNR terms of each UAV from ``start`` on, over ``allowed``."""
        return [(float(self.uavs[g].shares[allowed[g][0]]), _rows(self.uavs[g].snr, allowed[g]).max(axis=0)) for g in range(start, len(allowed))]

    def _share_bounds_on(self) -> bool:
        """The SNR-aware share bounds, once the search has passed its first nodes
        (easy steps end before they would pay for their tables)."""
        return self._usable_last and self.nodes >= self._share_after

    def last(self) -> LastUavTable:
        if self._last is None:
            self._last = LastUavTable(self.uavs[-1], self.problem.floor)
        return self._last

    def _pair_worth_trying(self, d: int) -> bool:
        """The last-pair bound costs a bisection per candidate of the next UAV and column;
        at a depth where it pruned nothing in its first PAIR_TRIALS tries it is dropped
        (a deterministic rule: the answer does not depend on it)."""
        tries, hits = self._pair_stats.setdefault(d, [0, 0])
        return hits > 0 or tries < PAIR_TRIALS

    def _pair_prunes(self, d, c, partial_J, partial_F, allowed, rest) -> bool:
        """Does the last-pair bound show that fixing candidate ``c`` of UAV ``d`` cannot
        reach the incumbent? (UAVs between d and the last two count with their best
        share and largest SNR terms.)"""
        u = self.uavs[d]
        residual = self.problem.floor - (partial_F + u.snr[c])
        J = partial_J + u.shares[c]
        for best, top in rest[:-2]:
            J, residual = J + best, residual - top
        threshold = self.best_J - BOUND_SLACK * max(1.0, abs(self.best_J))
        target = threshold - J - BOUND_SLACK * max(1.0, abs(threshold))  # rows below it cannot help
        bound = J + self.last().pair_value(self.uavs[-2], allowed[-2], residual, target)
        stats = self._pair_stats.setdefault(d, [0, 0])
        stats[0] += 1
        if bound < threshold:
            stats[1] += 1
            self.pruned_by_pair += 1
            return True
        return False

    def _out_of_budget(self) -> bool:
        b = self.budget
        if b.max_nodes is not None and self.nodes + self.leaves >= b.max_nodes:
            self.exhausted = True
        elif self._deadline < math.inf and time.perf_counter() > self._deadline:
            self.exhausted = True
        return self.exhausted

    def _leaf_level(self, d: int, partial_J: float, partial_F: np.ndarray, idx: np.ndarray, prefix: tuple[int, ...]) -> None:
        u = self.uavs[d]
        self.leaves += idx.size
        J = partial_J + _rows(u.shares, idx)
        ok = np.all(partial_F + _rows(u.snr, idx) >= self.problem.floor, axis=-1)
        if not ok.any():
            return
        J_ok = J[ok]
        top = J_ok.max()
        code = int(u.codes[idx[ok][J_ok == top]].min())
        self.offer(prefix + (code,), float(top))

    def _expand(self, d, partial_J, partial_F, allowed, rest, prefix) -> None:
        u = self.uavs[d]
        idx = allowed[d]
        n = len(self.uavs)
        if d == n - 1:
            self._leaf_level(d, partial_J, partial_F, idx, prefix)
            return
        ub = partial_J + _rows(u.shares, idx)  # non-increasing along idx: ends the loop
        pair_ub = ub  # per candidate, with the pair bounds: skips it
        F = partial_F + _rows(u.snr, idx)
        for g, (best, top) in zip(range(d + 1, n), rest[1:]):
            ub = ub + best
            pair = self.pair_best.get((d, g))
            pair_ub = pair_ub + (best if pair is None else np.minimum(best, pair[idx]))
            F = F + top
        viable = np.nonzero(np.all(F >= self.problem.floor, axis=-1))[0]
        last_ub = None  # last-UAV bound per candidate (penultimate level), made when first needed
        floor_prefix = None if self.best_codes is None else self.best_codes[: d + 1]
        for pos in viable:
            if ub[pos] < self.best_J:
                break
            c = int(idx[pos])
            here = prefix + (int(u.codes[c]),)
            if pair_ub[pos] < self.best_J or (pair_ub[pos] == self.best_J and here > floor_prefix):
                continue
            if d == n - 2 and self.best_J > -math.inf and self._share_bounds_on():
                threshold = self.best_J - BOUND_SLACK * max(1.0, abs(self.best_J))
                if last_ub is None:  # rows set to -inf lie below today's threshold, so below later ones
                    need = self.problem.floor - (partial_F + _rows(u.snr, idx))
                    base = partial_J + _rows(u.shares, idx)
                    last_ub = base + self.last().best_share(need, base, threshold - BOUND_SLACK * max(1.0, abs(threshold)))
                if last_ub[pos] < threshold:
                    continue
            self.nodes += 1
            if self._out_of_budget():
                return
            child_allowed = list(allowed)
            child_rest = rest[1:]
            dead = False
            for g in range(d + 1, n):
                table = self.clear.get((d, g))
                if table is None:
                    continue
                mask = table[c, allowed[g]]
                if mask.all():
                    continue
                if not mask.any():
                    dead = True
                    break
                child_allowed[g] = allowed[g][mask]
                child_rest = None
            if dead:
                continue
            if child_rest is None:
                child_rest = self._rest_bounds(child_allowed, d + 1)
            if d <= n - 3 and self._share_bounds_on() and self._pair_worth_trying(d) and self._pair_prunes(d, c, partial_J, partial_F, child_allowed, child_rest):
                continue
            self._expand(d + 1, partial_J + u.shares[c], partial_F + u.snr[c], child_allowed, child_rest, here)
            if self.exhausted:
                return
            floor_prefix = None if self.best_codes is None else self.best_codes[: d + 1]


def branch_and_bound(problem: SearchProblem, budget: Budget = Budget(), incumbent: np.ndarray | None = None, share_bounds: bool = True) -> SearchOutcome:
    """Exact search: the optimum of full enumeration, first in order among ties.

    ``incumbent (N,)`` sequence codes, if feasible, start the search as its first
    incumbent; the answer is the same with or without it when the search completes.
    ``share_bounds`` switches the last-UAV and last-pair bounds (for measurements).
    """
    return BranchAndBound(problem, budget, share_bounds).run(incumbent)
