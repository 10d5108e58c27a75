"""The NMPC's per-slot NLP in do-mpc (PyPI ``do-mpc``, optional extra ``peers``).

How it is stated (:mod:`comparisons.experiments.peers.stages` gives the pieces):

- a **discrete-time** do-mpc model: state x = the N UAV states, input u = the N commands,
  ``x+ = F(x, u)`` the shared exact slot map (no integrator: the same dynamics as ours);
  one time-varying parameter ``stage``, the one-slot parameter vector, so that
  ``tvp[k]`` belongs to slot k + 1;
- the stage cost ``lterm(x_k, u_k, tvp_k) = -objective(x_k, F(x_k, u_k))``: do-mpc's
  stage cost sees x_k and u_k only, so the next state is written through the slot map
  (equal to X[k+1] wherever the dynamics hold); no terminal cost, no input-change
  penalty (``rterm`` not set: factor 0);
- command box and state bounds (altitude band, theta) as do-mpc bounds on ``_u`` and
  ``_x``, set per instance through ``lb_opt_x`` / ``ub_opt_x``;
- the constraint rows at X[1..L] and the horizon rows once: do-mpc's ``set_nl_cons`` puts
  one set of rows on x_0..x_{L-1} with one constant upper bound, but the rows belong on
  X[1..L] (x_0 is fixed) with bounds that change per instance (silent node-slots have
  none), and the average distance is one row over the whole horizon. They are added
  with do-mpc's documented low-level extension (``prepare_nlp``, append to ``nlp_cons``,
  ``create_nlp``) on the stage states ``opt_x['_x', l]``, and their bounds set per
  instance in ``nlp_cons_lb`` / ``nlp_cons_ub``.

IPOPT runs with the NMPC's options (MUMPS, ``tol``, ``constr_viol_tol``, ``mu_init``,
exact Hessian). A solve is ``make_step(x0)`` from a given start (``opt_x_num``).
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from contextlib import contextmanager

import casadi as ca
import numpy as np

from comparisons.experiments.peers.result import PeerResult, ipopt_stats
from comparisons.experiments.peers.stages import StageFunctions, ipopt_options
from covert_nmpc.model import PlanningInstance
from covert_nmpc.nmpc.options import NmpcOptions

try:  # the optional extra (without its own extras it warns about each one it lacks)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        import do_mpc
except ImportError:  # pragma: no cover - exercised where the extra is missing
    do_mpc = None


@contextmanager
def _quiet():
    """do-mpc prints its setup and warns (no ``rterm``, numpy calls on CasADi values):
    keep the benchmark's output clean."""
    with open(os.devnull, "w") as null, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        old = sys.stdout
        sys.stdout = null
        try:
            yield
        finally:
            sys.stdout = old


class DoMpcPeer:
    """One do-mpc MPC of one problem shape, re-filled for every instance of that shape."""

    name = "do-mpc"

    def __init__(self, instance: PlanningInstance, options: NmpcOptions = NmpcOptions()) -> None:
        if do_mpc is None:
            raise ImportError("do-mpc is not installed: pip install '.[peers]'")
        started = time.perf_counter()
        self.stages = sf = StageFunctions.of(instance, options)
        L, N = sf.shape.L, sf.shape.n_uavs
        model = do_mpc.model.Model("discrete", "SX")
        x = model.set_variable("_x", "x", shape=(N * 5, 1))
        u = model.set_variable("_u", "u", shape=(N * 3, 1))
        s = model.set_variable("_tvp", "stage", shape=(sf.one_slot.size, 1))
        nxt = sf.step(x, u, s)
        model.set_rhs("x", nxt)
        model.setup()
        x, u, s = model.x["x"], model.u["u"], model.tvp["stage"]  # the symbols do-mpc's functions take
        nxt = sf.step(x, u, s)
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = L
        mpc.settings.t_step = float(instance.params.tau)
        mpc.settings.n_robust = 0
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = ipopt_options(options)
        mpc.set_objective(lterm=-sf.objective(x, nxt, s), mterm=ca.DM(0))
        self._tvp = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda t_now: self._tvp)
        with _quiet():
            mpc.prepare_nlp()
            self._row_at = len(ca.vertcat(*mpc.nlp_cons_lb).full())  # rows before ours
            sums = 0
            for l in range(1, L + 1):
                xl, sl = mpc.opt_x["_x", l, 0, -1], mpc.opt_p["_tvp", l - 1]
                mpc.nlp_cons.append(sf.rows(xl, sl))
                sums = sums + sf.distances(xl, sl)
            mpc.nlp_cons.append(sf.horizon(sums, mpc.opt_p["_tvp", L - 1]))
            n_ours = L * sf.n_rows + sf.n_horizon
            mpc.nlp_cons_lb.append(np.zeros((n_ours, 1)))
            mpc.nlp_cons_ub.append(np.zeros((n_ours, 1)))
            mpc.create_nlp()
        self.mpc = mpc
        self.build_time_s = time.perf_counter() - started

    def _fill(self, instance: PlanningInstance, start_controls: np.ndarray) -> np.ndarray:
        sf, mpc, L = self.stages, self.mpc, self.stages.shape.L
        values = sf.slot_values(instance)
        for k in range(L + 1):
            self._tvp["_tvp", k, "stage"] = values[min(k, L - 1)]
        xlb, xub = sf.state_bounds(instance)
        ulb, uub = sf.control_bounds(instance)
        for k in range(1, L + 1):
            mpc.lb_opt_x["_x", k, 0, -1] = xlb
            mpc.ub_opt_x["_x", k, 0, -1] = xub
        for k in range(L):
            mpc.lb_opt_x["_u", k, 0] = ulb
            mpc.ub_opt_x["_u", k, 0] = uub
        lo = [sf.path_bounds(instance, l)[0] for l in range(1, L + 1)] + [sf.horizon_bounds(instance)[0]]
        hi = [sf.path_bounds(instance, l)[1] for l in range(1, L + 1)] + [sf.horizon_bounds(instance)[1]]
        lb, ub = mpc.nlp_cons_lb.full().ravel(), mpc.nlp_cons_ub.full().ravel()
        lb[self._row_at :], ub[self._row_at :] = np.concatenate(lo), np.concatenate(hi)
        mpc.nlp_cons_lb, mpc.nlp_cons_ub = ca.DM(lb), ca.DM(ub)
        x0 = instance.uav_states.reshape(-1)
        mpc.x0 = x0
        mpc.set_initial_guess()
        U, X = sf.start(instance, start_controls)
        for k in range(L + 1):
            mpc.opt_x_num["_x", k, 0, -1] = X[k]
        for k in range(L):
            mpc.opt_x_num["_u", k, 0] = U[k]
        return x0

    def solve(self, instance: PlanningInstance, start_controls: np.ndarray) -> PeerResult:
        """One solve of ``instance`` from the plan ``start_controls (N, L, 3)``."""
        x0 = self._fill(instance, start_controls)
        started = time.perf_counter()
        self.mpc.make_step(x0)
        wall = time.perf_counter() - started
        stats = self.mpc.solver_stats
        L = self.stages.shape.L
        U = np.stack([self.mpc.opt_x_num["_u", k, 0].full().ravel() for k in range(L)])
        return PeerResult(self.stages.plan(U), *ipopt_stats(stats), wall)

    def nlpsol(self) -> ca.Function:
        """The CasADi nlpsol Function do-mpc built (``mpc.S``)."""
        return self.mpc.S
