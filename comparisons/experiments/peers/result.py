"""What one peer solve returns, and the IPOPT statistics every solver reports alike."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: CasADi's timing entries of the NLP's function evaluations (nlpsol ``stats()``)
EVAL_ENTRIES = ("nlp_f", "nlp_g", "nlp_grad", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


@dataclass(frozen=True)
class PeerResult:
    """One solve: the plan, IPOPT's verdict and where its time went.

    ``solver_s`` is CasADi's wall time of the nlpsol call (``t_wall_total``), ``eval_s``
    the part spent evaluating the NLP's functions (the ``t_wall_nlp_*`` entries), so
    ``solver_s - eval_s`` is IPOPT's and MUMPS's own work; ``wall_s`` is the whole call
    as the user makes it (the modelling layer's overhead included)."""

    controls: np.ndarray
    status: str
    converged: bool
    iterations: int
    solver_s: float
    eval_s: float
    wall_s: float
    cpu_s: float | None = None  #: CPU time of the call, when the solver measured it itself


def ipopt_stats(stats: dict) -> tuple[str, bool, int, float, float]:
    """status, converged, iterations, solver and evaluation time of nlpsol ``stats()``."""
    status = str(stats.get("return_status", "unknown"))
    converged = bool(stats.get("success", False)) or status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    evals = sum(float(stats.get(f"t_wall_{name}", 0.0)) for name in EVAL_ENTRIES)
    return status, converged, int(stats.get("iter_count", 0)), float(stats.get("t_wall_total", np.nan)), evals
