"""Our NMPC's solver as a peer: one call of the backend's nlpsol Function per solve.

No candidates, no re-scoring and no start of its own (the planner's ``plan()`` does
those): the same work a peer's solve does, on the NMPC's own NLP
(:class:`covert_nmpc.nmpc.solver.BuiltSolver`).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from comparisons.experiments.peers.result import EVAL_ENTRIES, PeerResult
from covert_nmpc.model import PlanningInstance
from covert_nmpc.nmpc import NmpcOptions
from covert_nmpc.nmpc.constraints import constraint_bounds
from covert_nmpc.nmpc.options import ProblemShape
from covert_nmpc.nmpc.parameters import instance_values
from covert_nmpc.nmpc.solver import BuiltSolver
from covert_nmpc.nmpc.warm_start import initial_vector


class OursSolver:
    """Our backend's solver of one shape: one nlpsol call per solve (no candidates, no
    re-scoring: the same work a peer's solve does)."""

    def __init__(self, instance: PlanningInstance, options: NmpcOptions) -> None:
        started = time.perf_counter()
        self.options = options
        self.built = BuiltSolver(ProblemShape.of(instance), options, None)
        self.build_time_s = time.perf_counter() - started
        if options.build.jit and self.built.library is None:
            raise RuntimeError(f"jit asked for and not used: {self.built.jit_note}")

    def solve(self, instance: PlanningInstance, start_controls: np.ndarray) -> PeerResult:
        pr, o = self.built.problem, self.options
        w0 = initial_vector(pr.variables, instance, start_controls)
        p = pr.parameters.pack(instance_values(instance, False))
        lbx, ubx = pr.variables.bounds(instance, o.nlp.backoff)
        lbg, ubg = constraint_bounds(list(pr.groups), instance, o.nlp.backoff)
        out = self.built.solve(w0, p, lbx, ubx, lbg, ubg)
        stats = self.built.function.stats()
        evals = sum(float(stats.get(f"t_wall_{name}", 0.0)) for name in EVAL_ENTRIES)
        controls = pr.variables.controls(out.w) if out.w is not None else start_controls
        return PeerResult(controls, out.status, out.converged, out.iterations, out.time_s, evals, out.time_s)

    def nlpsol(self) -> ca.Function:
        """The CasADi nlpsol Function solved."""
        return self.built.function
