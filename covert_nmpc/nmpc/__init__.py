"""Continuous NMPC backend (CasADi multiple shooting) and the hybrid with the tree search.

The NLP of (13) subject to the robust (17)-(20) (and, when the instance asks for it,
first-step safety) over the hull of the grid (14) is built once per problem shape and
solved every slot with new parameters.
"""

from covert_nmpc.nmpc.backend import SPEC, NmpcPlanner
from covert_nmpc.nmpc.options import AbsMode, NlpSolver, NmpcBuild, NmpcNlp, NmpcOptions, NmpcOrchestration, NmpcSolverOptions, ProblemShape

__all__ = [
    "SPEC", "AbsMode", "NlpSolver", "NmpcBuild", "NmpcNlp", "NmpcOptions", "NmpcOrchestration", "NmpcPlanner", "NmpcSolverOptions", "ProblemShape",
]
