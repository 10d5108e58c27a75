"""Exact joint search (S3) by branch and bound over the per-UAV candidates.

The problem has the structure that makes branch and bound work:

* the objective (13) is a sum of per-UAV shares, J = s_0 + s_1 + ... + s_{N-1};
* the SNR constraint (7)/(18) is, per (node, slot), a sum of per-UAV terms >= C;
* collisions (8)/(19) are pairwise.

UAVs are fixed one at a time in the order h = 0..N-1, each UAV's candidates in
order of share descending. At a node with UAVs 0..d-1 fixed:

* upper bound on J = partial sum + s_d + best remaining share of every unfixed UAV;
  because the candidates of UAV d are sorted, the first candidate whose bound falls
  below the incumbent ends the loop;
* SNR bound, per (node, slot): partial sum + term of UAV d + largest remaining term
  of every unfixed UAV must reach C, else the candidate is skipped;
* the remaining UAVs' candidates are filtered by collision with each UAV fixed, so the
  best remaining shares and SNR terms above are taken over compatible candidates only.

Sums are always taken in the order h = 0..N-1 (left to right), exactly as the
reference enumeration does; floating-point addition is monotone, so the bounds are
valid bounds of the computed J and F, and the search returns bit for bit the
enumeration's optimum. Ties are kept exact: a subtree is pruned only if its bound is
below the incumbent, or equal to it with a combination prefix that comes later in the
order of MODEL.md section 6 (UAV 0's sequence code most significant).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from covert_nmpc.model.constraints import collision_margin
from tree_search.candidates import SearchProblem, UavCandidates

#: Slack (m) of the broad-phase collision test, far above the rounding of distances.
_BROAD_PHASE_SLACK = 1e-6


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
    combinations evaluated.
    """

    codes: np.ndarray | None
    objective: float
    complete: bool
    nodes: int
    leaves: int


def pair_may_collide(a: UavCandidates, b: UavCandidates, problem: SearchProblem) -> bool:
    """Broad phase: can any candidate of ``a`` come within the (19) distance of one of ``b``?

    Bounds each tree's positions at slot l by a ball around their mean; if the balls
    stay further apart than S_0 + D_a + D_b at every slot, no pair can collide.
    """
    if a.size == 0 or b.size == 0:
        return False
    centre_a, centre_b = a.positions.mean(axis=0), b.positions.mean(axis=0)  # (L, 3)
    rad_a = np.max(np.linalg.norm(a.positions - centre_a, axis=-1), axis=0)
    rad_b = np.max(np.linalg.norm(b.positions - centre_b, axis=-1), axis=0)
    gap = collision_margin(centre_a, centre_b, problem.instance, a.uav, b.uav) - rad_a - rad_b
    return bool(np.any(gap <= _BROAD_PHASE_SLACK))


def compatible(problem: SearchProblem, a: UavCandidates, row: int, b: UavCandidates, rows: np.ndarray) -> np.ndarray:
    """Mask over ``rows`` of ``b`` of the candidates that keep (19) with candidate ``row`` of ``a``."""
    margin = collision_margin(a.positions[row], b.positions[rows], problem.instance, a.uav, b.uav)  # (n, L)
    return np.all(margin >= -problem.tol, axis=-1)


class BranchAndBound:
    """One run of the exact search on a :class:`SearchProblem`."""

    def __init__(self, problem: SearchProblem, budget: Budget = Budget()) -> None:
        self.problem = problem
        self.budget = budget
        self.uavs = problem.uavs
        n = problem.n_uavs
        self.collide = [[g > h and pair_may_collide(self.uavs[h], self.uavs[g], problem) for g in range(n)] for h in range(n)]
        self.best_codes: tuple[int, ...] | None = None
        self.best_J = -math.inf
        self.nodes = 0
        self.leaves = 0
        self.exhausted = False
        self._deadline = math.inf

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
        if incumbent is not None:
            J = self.evaluate(incumbent)
            if J is not None:
                self.offer(tuple(int(c) for c in incumbent), J)
        if all(u.size > 0 for u in self.uavs):
            allowed = [np.arange(u.size) for u in self.uavs]
            q = self.problem.active.shape[0]
            self._expand(0, 0.0, np.zeros(q), allowed, self._rest_bounds(allowed, 0), ())
        codes = None if self.best_codes is None else np.array(self.best_codes, dtype=np.int64)
        return SearchOutcome(codes, self.best_J, not self.exhausted, self.nodes, self.leaves)

    def _rest_bounds(self, allowed: list[np.ndarray], start: int) -> list[tuple[float, np.ndarray]]:
        """Best share and largest SNR terms of each UAV from ``start`` on, over ``allowed``."""
        return [(float(self.uavs[g].shares[allowed[g][0]]), self.uavs[g].snr[allowed[g]].max(axis=0)) for g in range(start, len(allowed))]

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
        J = partial_J + u.shares[idx]
        ok = np.all(partial_F + u.snr[idx] >= self.problem.floor, axis=-1)
        if not ok.any():
            return
        J_ok = J[ok]
        top = J_ok.max()
        code = int(u.codes[idx[ok][J_ok == top]].min())
        self.offer(prefix + (code,), float(top))

    def _expand(self, d, partial_J, partial_F, allowed, rest, prefix) -> None:
        u = self.uavs[d]
        idx = allowed[d]
        if d == len(self.uavs) - 1:
            self._leaf_level(d, partial_J, partial_F, idx, prefix)
            return
        ub = partial_J + u.shares[idx]
        F = partial_F + u.snr[idx]
        for best, top in rest[1:]:
            ub = ub + best
            F = F + top
        viable = np.nonzero(np.all(F >= self.problem.floor, axis=-1))[0]
        floor_prefix = None if self.best_codes is None else self.best_codes[: d + 1]
        for pos in viable:
            if ub[pos] < self.best_J:
                break
            c = int(idx[pos])
            here = prefix + (int(u.codes[c]),)
            if ub[pos] == self.best_J and here > floor_prefix:
                continue
            self.nodes += 1
            if self._out_of_budget():
                return
            child_allowed = list(allowed)
            child_rest = rest[1:]
            dead = False
            for g in range(d + 1, len(self.uavs)):
                if not self.collide[d][g]:
                    continue
                mask = compatible(self.problem, u, c, self.uavs[g], allowed[g])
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
            self._expand(d + 1, partial_J + u.shares[c], partial_F + u.snr[c], child_allowed, child_rest, here)
            if self.exhausted:
                return
            floor_prefix = None if self.best_codes is None else self.best_codes[: d + 1]


def branch_and_bound(problem: SearchProblem, budget: Budget = Budget(), incumbent: np.ndarray | None = None) -> SearchOutcome:
    """Exact search: the optimum of full enumeration, first in order among ties.

    ``incumbent (N,)`` sequence codes, if feasible, start the search as its first
    incumbent; the answer is the same with or without it when the search completes.
    """
    return BranchAndBound(problem, budget).run(incumbent)
