"""The NLP solver behind one problem shape: IPOPT (MUMPS) or fatrop, built once.

:class:`BuiltSolver` wraps the CasADi ``nlpsol`` Function; :meth:`BuiltSolver.solve`
never raises: a CasADi error comes back as an outcome with ``converged = False``
and the error text as its status, so the backend can fall back and report it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from covert_nmpc.nmpc.constraints import equality_flags
from covert_nmpc.nmpc.nlp import NlpProblem, build_problem
from covert_nmpc.nmpc.options import NlpSolver, NmpcOptions, ProblemShape

#: IPOPT return statuses that count as converged (the shared checker still decides)
CONVERGED = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
#: statuses meaning "no feasible point found" rather than a breakdown
INFEASIBLE = frozenset({"Infeasible_Problem_Detected"})


#: nlpsol options common to both plugins: no printing, no exception on failure, no
#: multipliers of the parameters (not needed, and an extra evaluation per solve)
QUIET = {"print_time": False, "error_on_fail": False, "show_eval_warnings": False, "calc_lam_p": False}


@dataclass(frozen=True)
class SolveOutcome:
    """One NLP solve: the final iterate and what the solver says of it."""

    w: np.ndarray | None  #: final iterate (None after a CasADi error)
    status: str  #: solver return status, or the error text
    converged: bool
    iterations: int
    time_s: float

    @property
    def infeasible(self) -> bool:
        return self.status in INFEASIBLE


def solver_options(options: NmpcOptions, problem: NlpProblem, wall_limit_s: float | None) -> tuple[str, dict]:
    """Name and options dict of the CasADi plugin, from the backend options."""
    if options.solver is NlpSolver.IPOPT:
        ipopt = {
            "print_level": 0,
            "sb": "yes",
            "linear_solver": "mumps",
            "max_iter": options.max_iter,
            "tol": options.tol,
            "constr_viol_tol": options.tol,
            "hessian_approximation": "exact" if options.exact_hessian else "limited-memory",
        }
        if wall_limit_s is not None:
            ipopt["max_wall_time"] = wall_limit_s
        return "ipopt", {"ipopt": ipopt, **QUIET}
    fatrop = {
        "print_level": 0,
        "max_iter": options.max_iter,
        "tol": options.tol,
    }
    return "fatrop", {
        "structure_detection": "auto",
        "equality": equality_flags(list(problem.groups)),
        "fatrop": fatrop,
        **QUIET,
    }


class BuiltSolver:
    """The NLP of one shape with its solver, ready to be solved with new parameters."""

    def __init__(self, shape: ProblemShape, options: NmpcOptions, wall_limit_s: float | None) -> None:
        started = time.perf_counter()
        self.options = options
        self.problem = build_problem(shape, options, stagewise=options.solver is NlpSolver.FATROP)
        name, opts = solver_options(options, self.problem, wall_limit_s)
        self.function = ca.nlpsol("nmpc", name, self.problem.as_dict(), opts)
        self.build_time_s = time.perf_counter() - started

    def solve(self, w0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> SolveOutcome:
        started = time.perf_counter()
        try:
            res = self.function(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            stats = self.function.stats()
        except RuntimeError as err:  # CasADi reports evaluation and solver errors this way
            return SolveOutcome(None, f"solver error: {str(err).splitlines()[-1] if str(err) else err!r}", False, 0, time.perf_counter() - started)
        status = str(stats.get("return_status", "unknown"))
        w = np.asarray(res["x"], dtype=float).reshape(-1)
        converged = bool(stats.get("success", False)) or status in CONVERGED
        return SolveOutcome(w, status, converged, int(stats.get("iter_count", 0)), time.perf_counter() - started)
