"""The NLP solver behind one problem shape: IPOPT (MUMPS) or fatrop, built once.

:class:`BuiltSolver` wraps the CasADi ``nlpsol`` Functions of one shape: the cold
one (IPOPT's default initialisation: multipliers from a least-squares estimate,
barrier parameter ``mu_init`` = 0.1) and, built on first use, the warm one for a
primal-dual start from a previous solve's multipliers (IPOPT
``warm_start_init_point``, a small ``mu_init`` and small pushes away from the
bounds). With ``jit`` the NLP's functions are compiled C (:mod:`covert_nmpc.nmpc.compiled`)
shared by both. :meth:`BuiltSolver.solve` raises only KeyboardInterrupt: a CasADi
error comes back as an outcome with ``converged = False`` and the error text as its
status, so the backend can fall back and report it. Ctrl-C stops IPOPT within an
iteration; CasADi would report it as a failed solve (``NonIpopt_Exception_Thrown``),
so the solve raises KeyboardInterrupt instead (:mod:`covert_nmpc.interrupts`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from covert_nmpc.interrupts import surfacing_interrupts
from covert_nmpc.nmpc.compiled import compiled_library
from covert_nmpc.nmpc.constraints import GAP, equality_flags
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
class Duals:
    """Multipliers of one solve: of the variable bounds (``lam_x``) and of the rows (``lam_g``),
    in CasADi's sign convention (negative at an active lower bound)."""

    lam_x: np.ndarray
    lam_g: np.ndarray


@dataclass(frozen=True)
class SolveOutcome:
    """One NLP solve: the final iterate and what the solver says of it."""

    w: np.ndarray | None  #: final iterate (None after a CasADi error)
    status: str  #: solver return status, or the error text
    converged: bool
    iterations: int
    time_s: float
    duals: Duals | None = None  #: multipliers of the final iterate (None after an error)
    warm: bool = False  #: started from given multipliers (IPOPT warm start)

    @property
    def infeasible(self) -> bool:
        return self.status in INFEASIBLE


def solver_options(options: NmpcOptions, problem: NlpProblem, wall_limit_s: float | None, warm: bool = False) -> tuple[str, dict]:
    """Name and options dict of the CasADi plugin, from the backend options.

    ``warm``: IPOPT options of a primal-dual warm start (``warm_start_init_point``,
    ``mu_init = warm_mu_init`` and every warm-start push and fraction
    ``= warm_bound_push``); fatrop has no warm variant.
    """
    if options.solver.name is NlpSolver.IPOPT:
        ipopt = {
            "print_level": 0,
            "sb": "yes",
            "linear_solver": "mumps",
            "max_iter": options.solver.max_iter,
            "tol": options.solver.tol,
            "constr_viol_tol": options.solver.constr_viol_tol,
            "hessian_approximation": "exact" if options.solver.exact_hessian else "limited-memory",
            "mu_init": options.solver.mu_init,
        }
        if wall_limit_s is not None:
            ipopt["max_wall_time"] = wall_limit_s
        if warm:
            push = options.solver.warm_bound_push
            ipopt.update(
                {
                    "warm_start_init_point": "yes",
                    "mu_init": options.solver.warm_mu_init,
                    "warm_start_bound_push": push,
                    "warm_start_bound_frac": push,
                    "warm_start_slack_bound_push": push,
                    "warm_start_slack_bound_frac": push,
                    "warm_start_mult_bound_push": push,
                }
            )
        return "ipopt", {"ipopt": ipopt, **QUIET}
    fatrop = {
        "print_level": 0,
        "max_iter": options.solver.max_iter,
        "tol": options.solver.tol,
    }
    return "fatrop", {
        "structure_detection": "auto",
        "equality": equality_flags(list(problem.groups)),
        "fatrop": fatrop,
        **QUIET,
    }


def fatrop_structure(problem: NlpProblem) -> dict[str, object]:
    """fatrop's manual stage structure of the stage-wise NLP: N = L stages, nx state and nu
    control variables per stage (none at the last), and the non-gap rows of every stage
    (the horizon rows, such as the average distance (20), belong to the last: l = L)."""
    V, L = problem.variables, problem.shape.L
    ng = [0] * (L + 1)
    for grp in problem.groups:
        if grp.kind is not GAP:
            ng[grp.l] += grp.size
    return {"N": L, "nx": [V.nx] * (L + 1), "nu": [V.nu] * L + [0], "ng": ng}


class BuiltSolver:
    """The NLP of one shape with its solver, ready to be solved with new parameters.

    One nlpsol Function per (warm start or not, wall-clock limit): the cold one with
    the planner's per-solve limit is built at once, others (the warm start, the retry's
    own limit) on first use by :meth:`ensure`; with ``jit`` all load the same library.
    """

    def __init__(self, shape: ProblemShape, options: NmpcOptions, wall_limit_s: float | None) -> None:
        started = time.perf_counter()
        self.options = options
        self.wall_limit_s = wall_limit_s if options.solver.name is NlpSolver.IPOPT else None  # fatrop has no such limit
        self.problem = build_problem(shape, options, stagewise=options.solver.name is NlpSolver.FATROP)
        self._name, opts = solver_options(options, self.problem, self.wall_limit_s)
        function = ca.nlpsol("nmpc", self._name, self.problem.as_dict(), opts)
        #: the compiled library of the NLP's functions (``jit``), or None
        self.library: str | None = None
        #: why ``jit`` was asked for and not used (empty when it was used or not asked for)
        self.jit_note = ""
        if options.build.jit:
            self.library, self.jit_note = compiled_library(function, options.build.jit_cache_dir)
            if self.library is not None:
                try:
                    function = self._nlpsol("nmpc", opts)
                except RuntimeError as err:  # an unreadable library: keep the virtual machine
                    self.library, self.jit_note = None, f"jit: could not load {self.library} ({str(err).splitlines()[-1]}), NLP evaluated by CasADi's virtual machine"
        self._functions: dict[tuple[bool, float | None], ca.Function] = {(False, self.wall_limit_s): function}
        self.build_time_s = time.perf_counter() - started

    @property
    def function(self) -> ca.Function:
        """The cold-start Function with the planner's per-solve wall-clock limit."""
        return self._functions[(False, self.wall_limit_s)]

    @property
    def supports_warm(self) -> bool:
        """Whether a primal-dual warm start is possible (IPOPT only)."""
        return self.options.solver.name is NlpSolver.IPOPT

    def _nlpsol(self, label: str, opts: dict) -> ca.Function:
        if self.library is None:
            return ca.nlpsol(label, self._name, self.problem.as_dict(), opts)
        if self.options.solver.name is NlpSolver.FATROP:  # no symbols to detect the stages in: give them
            opts = {**opts, "structure_detection": "manual", **fatrop_structure(self.problem)}
        return ca.nlpsol(label, self._name, self.library, opts)

    def _key(self, warm: bool, wall_limit_s: float | None) -> tuple[bool, float | None]:
        """The Function's key; ``wall_limit_s`` None means the planner's limit."""
        limit = self.wall_limit_s if wall_limit_s is None else wall_limit_s
        return (warm and self.supports_warm, limit if self.supports_warm else None)

    def ensure(self, warm: bool = False, wall_limit_s: float | None = None) -> float:
        """Build the Function of a warm start and/or another wall-clock limit (s) if needed;
        returns the time it took (0 if built). ``wall_limit_s`` None: the planner's limit."""
        key = self._key(warm, wall_limit_s)
        if key in self._functions:
            return 0.0
        started = time.perf_counter()
        _, opts = solver_options(self.options, self.problem, key[1], warm=key[0])
        self._functions[key] = self._nlpsol("nmpc_warm" if key[0] else "nmpc", opts)
        return time.perf_counter() - started

    def solve(
        self,
        w0: np.ndarray,
        p: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
        lbg: np.ndarray,
        ubg: np.ndarray,
        duals: Duals | None = None,
        wall_limit_s: float | None = None,
    ) -> SolveOutcome:
        """One solve from ``w0``; with ``duals`` (IPOPT) a primal-dual warm start from them;
        ``wall_limit_s``: IPOPT's max_wall_time of this solve (None: the planner's)."""
        started = time.perf_counter()
        warm = duals is not None and self.supports_warm
        self.ensure(warm, wall_limit_s)
        function = self._functions[self._key(warm, wall_limit_s)]
        kwargs = {"lam_x0": duals.lam_x, "lam_g0": duals.lam_g} if warm and duals is not None else {}
        try:
            with surfacing_interrupts():  # CasADi stops on Ctrl-C but swallows it
                res = function(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **kwargs)
            stats = function.stats()
        except RuntimeError as err:  # CasADi reports evaluation and solver errors this way
            return SolveOutcome(None, f"solver error: {str(err).splitlines()[-1] if str(err) else err!r}", False, 0, time.perf_counter() - started, warm=warm)
        status = str(stats.get("return_status", "unknown"))
        w = np.asarray(res["x"], dtype=float).reshape(-1)
        converged = bool(stats.get("success", False)) or status in CONVERGED
        out_duals = Duals(np.asarray(res["lam_x"], dtype=float).reshape(-1), np.asarray(res["lam_g"], dtype=float).reshape(-1))
        return SolveOutcome(w, status, converged, int(stats.get("iter_count", 0)), time.perf_counter() - started, out_duals, warm)
