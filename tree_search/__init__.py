"""Tree search over the control grid (14): the paper's procedure, an exact branch and
bound, and plain enumeration. It uses the shared model only.

Library entry points return a :class:`~covert_nmpc.planners.PlanResult`:

* :func:`solve_exact` -- branch and bound, the optimum of full enumeration;
* :func:`solve_paper` -- the paper's procedure with its collision vertex-removal rule;
* :func:`solve_brute` -- plain enumeration (refused above ``max_combinations``).
"""

from tree_search.backends import solve_brute, solve_exact, solve_paper
from tree_search.options import TreeBruteOptions, TreeExactOptions, TreePaperOptions
from tree_search.paper import CollisionTie

__all__ = [
    "CollisionTie",
    "TreeBruteOptions",
    "TreeExactOptions",
    "TreePaperOptions",
    "solve_brute",
    "solve_exact",
    "solve_paper",
]
