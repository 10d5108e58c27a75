"""Bounds and propagation of the exact search (:mod:`tree_search.exact`).

* broad phase: per-UAV boxes of the candidate positions tell which UAV pairs can
  break a pair constraint (collision) at all (:func:`pair_may_collide`);
* root propagation: candidates without a compatible partner in another UAV's set, or
  unable to reach the floors with the others' best sum terms, are dropped (:func:`propagate`);
* :class:`LastUavTable`: the best share the last UAV can have while bringing the SNR
  still missing, column by column, and the same for the last two UAVs together.

Every bound here is valid in exact arithmetic; where its sums run in another order
than the search's J and F, it carries a relative slack (:data:`BOUND_SLACK`) far
above the rounding error, so it never removes a combination the enumeration keeps.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.specs import pair_constraints
from tree_search.candidates import SearchProblem, UavCandidates, snr_prefilter

#: Slack (m) of the broad-phase collision test, far above the rounding of distances.
_BROAD_PHASE_SLACK = 1e-6
#: Relative slack of bounds whose sums run in another order than J's and F's.
BOUND_SLACK = 1e-9


class LastUavTable:
    """Best share of the last UAV b that still brings a given SNR, column by column.

    For each SNR column q (real or aggregated), b's candidates sorted by t_b,q
    descending with a running maximum of their shares answer "best s_b with
    t_b,q >= x" by bisection. A candidate of b that completes a feasible combination
    brings every column's need, so the smallest of these answers over q bounds its
    share. Collisions are ignored (a relaxation), and needs are lowered by a relative
    slack so that rounding never makes a bound too small.
    """

    def __init__(self, b: UavCandidates, floor: np.ndarray) -> None:
        order = np.argsort(-b.snr, axis=0, kind="stable")  # (C_b, Q) per column
        self.neg_t = np.take_along_axis(-b.snr, order, axis=0)  # ascending per column
        self.best_s = np.maximum.accumulate(b.shares[order], axis=0)
        self.slack = BOUND_SLACK * np.abs(floor)

    def best_share(self, need: np.ndarray, base: np.ndarray | None = None, target: float = -np.inf) -> np.ndarray:
        """Bound on s_b for each row of ``need (n, Q)`` (-inf when no candidate suffices).

        With ``base (n,)`` and ``target``, a row whose ``base + bound`` falls below
        ``target`` is set to -inf and skipped in the remaining columns (its exact bound
        is not needed: it is below the target either way). Columns with the largest
        need come first, so that such rows drop out early.
        """
        n = need.shape[0]
        out = np.full(n, np.inf)
        rows = np.arange(n)
        for q in np.argsort(-need.max(axis=0), kind="stable") if n else ():
            k = np.searchsorted(self.neg_t[:, q], self.slack[q] - need[rows, q], side="right")  # b's with t >= need
            out[rows] = np.minimum(out[rows], np.where(k > 0, self.best_s[np.maximum(k - 1, 0), q], -np.inf))
            if base is not None:
                low = base[rows] + out[rows] < target
                if low.any():
                    out[rows[low]] = -np.inf
                    rows = rows[~low]
                    if rows.size == 0:
                        break
        return out

    def pair_value(self, a: UavCandidates, rows: np.ndarray, residual: np.ndarray, target: float = -np.inf) -> float:
        """Bound on s_a + s_b when UAVs a (one of ``rows``) and b must bring ``residual (Q,)``
        (-inf, or any value below ``target``, once it is sure to be below ``target``)."""
        if rows.size == 0:
            return -np.inf
        s_a = a.shares[rows]
        return float(np.max(s_a + self.best_share(residual[None, :] - a.snr[rows], s_a, target)))


def boxes(u: UavCandidates) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box ``(lo, hi)``, each ``(L, 3)``, of a UAV's candidate positions per slot."""
    return u.positions.min(axis=0), u.positions.max(axis=0)


def pair_specs(problem: SearchProblem) -> tuple:
    """The active pair constraints of the problem's instance (collision (19))."""
    return pair_constraints(problem.constraints)


def conflicting_specs(a: UavCandidates, b: UavCandidates, problem: SearchProblem, box_a=None, box_b=None) -> tuple:
    """Broad phase: the pair constraints that some candidates of ``a`` and ``b`` may break.

    Bounds each tree's positions at slot l by their axis-aligned box (``box_a``,
    ``box_b`` from :func:`boxes`, computed if not given); a pair constraint that holds
    for the shortest offsets between the boxes at every slot (for collision: boxes
    further apart than S_0 + D_a + D_b) holds for every pair of candidates.
    """
    if a.size == 0 or b.size == 0:
        return ()
    (lo_a, hi_a), (lo_b, hi_b) = box_a or boxes(a), box_b or boxes(b)
    gap = np.maximum(0.0, np.maximum(lo_b - hi_a, lo_a - hi_b))  # shortest offset between the boxes
    return tuple(spec for spec in pair_specs(problem) if spec.may_conflict(gap, problem.instance, a.uav, b.uav, _BROAD_PHASE_SLACK))


def pair_may_collide(a: UavCandidates, b: UavCandidates, problem: SearchProblem, box_a=None, box_b=None) -> bool:
    """Broad phase: can any candidate of ``a`` break a pair constraint with one of ``b``?"""
    return bool(conflicting_specs(a, b, problem, box_a, box_b))


def compatible(problem: SearchProblem, a: UavCandidates, row: int, b: UavCandidates, rows: np.ndarray) -> np.ndarray:
    """Mask over ``rows`` of ``b`` of the candidates that keep every pair constraint (19)
    with candidate ``row`` of ``a``."""
    ok = np.ones(len(rows), dtype=bool)
    for spec in pair_specs(problem):
        margin = spec.pair_margins(a.positions[row], b.positions[rows], problem.instance, a.uav, b.uav)  # (n, L)
        ok &= np.all(margin >= -problem.tol, axis=-1)
    return ok


def propagate(problem: SearchProblem, clear: dict[tuple[int, int], np.ndarray]) -> tuple[SearchProblem, dict[tuple[int, int], np.ndarray]]:
    """Root propagation: drop candidates without a compatible partner in some other
    UAV's set (from the pair tables ``clear``), then those that cannot reach the floors
    with the others' best terms (:func:`~tree_search.candidates.snr_prefilter`), until nothing
    changes. Only candidates of no feasible combination are dropped.
    """
    alive = [np.ones(u.size, dtype=bool) for u in problem.uavs]
    changed = True
    while changed and all(a.any() for a in alive):
        changed = False
        for (h, g), table in clear.items():
            keep_h = alive[h] & table[:, alive[g]].any(axis=1)
            keep_g = alive[g] & table[keep_h].any(axis=0)
            if keep_h.sum() < alive[h].sum() or keep_g.sum() < alive[g].sum():
                alive[h], alive[g] = keep_h, keep_g
                changed = True
        if not all(a.any() for a in alive):
            break
        rows = [np.nonzero(a)[0] for a in alive]
        masks = snr_prefilter([u.snr[r] for u, r in zip(problem.uavs, rows)], problem.floor)
        for h, (r, m) in enumerate(zip(rows, masks)):
            if not m.all():
                alive[h][r[~m]] = False
                changed = True
    if not all(a.any() for a in alive):
        alive = [np.zeros_like(a) for a in alive]
    keep = [np.nonzero(a)[0] for a in alive]
    uavs = tuple(u.take(k) for u, k in zip(problem.uavs, keep))
    return problem.replace_uavs(uavs), {(h, g): t[np.ix_(keep[h], keep[g])] for (h, g), t in clear.items()}
