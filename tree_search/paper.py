"""The paper's search procedure in S3 (section III-A, last paragraph).

1. drop vertices outside the altitude band (and their subtrees);
2. drop sequences that violate the average-distance constraint (12)/(20);
3. collisions (8)/(19): "when a vertex of a tree is within a S_0 distance of a vertex
   of another tree, one of these two vertices is removed. The rule is to remove the
   vertex in the tree with more vertices";
4. check (7)/(18) on the surviving combinations and keep the best J of (13).

Steps 1-2 are :func:`~tree_search.candidates.build_problem` without the SNR
prefilter. Step 3 is a heuristic: it can remove the true optimum, or every feasible
combination. How the project reads it **[choice]**:

* vertices are compared at the same depth l (the same instant t_k + l tau), with the
  robust distance S_0 + D_h + D_g of (19);
* pairs of trees are taken in the order (0, 1), (0, 2), ..., (1, 2), ...; depths
  l = 1..L; vertex pairs in the order of their prefix codes;
* a tree's size is its number of vertices at depths 1..L that still lie on a
  surviving sequence (removing a vertex removes its subtree, and an ancestor left
  without any surviving sequence goes with it);
* equal sizes: the ``tie`` option says which tree loses the vertex.

Step 4 runs the exact branch and bound on the survivors (no surviving pair collides
any more), which is the same as checking (7) on every surviving combination.
"""

from __future__ import annotations

import enum

import numpy as np

from covert_nmpc.model.specs import pair_list
from tree_search.candidates import SearchProblem
from tree_search.bounds import conflicting_specs


class CollisionTie(enum.Enum):
    """Which tree loses the vertex when two colliding trees have the same size."""

    LATER = "later"  #: the tree of the UAV with the larger index
    EARLIER = "earlier"  #: the tree of the UAV with the smaller index


class _Tree:
    """One UAV's surviving sequences in code order, with their alive flags."""

    def __init__(self, codes: np.ndarray, positions: np.ndarray, K: int, L: int) -> None:
        self.order = np.argsort(codes, kind="stable")
        self.codes = codes[self.order]
        self.positions = positions[self.order]  # (C, L, 3)
        self.alive = np.ones(self.codes.size, dtype=bool)
        self.prefix = [self.codes // K ** (L - l) for l in range(1, L + 1)]  # per depth l
        self.removed = 0

    def size(self) -> int:
        """Vertices at depths 1..L that lie on a surviving sequence."""
        total = 0
        for pre in self.prefix:
            alive = pre[self.alive]
            total += int(alive.size and 1 + np.count_nonzero(np.diff(alive)))
        return total

    def vertices(self, l: int) -> tuple[np.ndarray, np.ndarray]:
        """Alive vertices at depth ``l``: their prefix codes and positions ``(V, 3)``."""
        rows = np.nonzero(self.alive)[0]
        pre = self.prefix[l - 1][rows]
        first = np.concatenate(([True], pre[1:] != pre[:-1])) if pre.size else np.zeros(0, bool)
        return pre[first], self.positions[rows[first], l - 1]

    def remove(self, l: int, code: int) -> None:
        lo, hi = np.searchsorted(self.prefix[l - 1], [code, code + 1])
        self.alive[lo:hi] = False
        self.removed += 1


def paper_collision_rule(problem: SearchProblem, tie: CollisionTie = CollisionTie.LATER) -> tuple[SearchProblem, list[int]]:
    """Apply step 3 to the candidates of ``problem``.

    Returns the reduced problem and, per UAV, the number of vertices the rule removed.
    """
    K, L = problem.grid.size, problem.instance.L
    trees = [_Tree(u.codes, u.positions, K, L) for u in problem.uavs]
    for h, g in pair_list(problem.n_uavs):
        specs = conflicting_specs(problem.uavs[h], problem.uavs[g], problem)  # (19)
        if not specs:
            continue
        a, b = trees[h], trees[g]
        for l in range(1, L + 1):
            pre_a, pos_a = a.vertices(l)
            pre_b, pos_b = b.vertices(l)
            if pre_a.size == 0 or pre_b.size == 0:
                break
            close = np.zeros((pre_a.size, pre_b.size), dtype=bool)
            for spec in specs:
                close |= spec.pair_margins(pos_a[:, None], pos_b[None, :], problem.instance, h, g) < -problem.tol
            dead_b = np.zeros(pre_b.size, dtype=bool)  # removals at depth l touch no other depth-l vertex
            for v in np.nonzero(close.any(axis=1))[0]:
                for w in np.nonzero(close[v] & ~dead_b)[0]:
                    size_a, size_b = a.size(), b.size()
                    if size_a > size_b or (size_a == size_b and tie is CollisionTie.EARLIER):
                        a.remove(l, int(pre_a[v]))
                        break
                    b.remove(l, int(pre_b[w]))
                    dead_b[w] = True
    uavs = []
    for u, t in zip(problem.uavs, trees):
        keep = np.zeros(u.size, dtype=bool)
        keep[t.order[t.alive]] = True
        uavs.append(u.take(np.nonzero(keep)[0]))
    return problem.replace_uavs(tuple(uavs)), [t.removed for t in trees]
