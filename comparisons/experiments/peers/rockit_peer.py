"""The NMPC's per-slot NLP in rockit (PyPI ``rockit-meco``, optional extra ``peers``).

How it is stated (:mod:`comparisons.experiments.peers.stages` gives the pieces):

- an ``Ocp`` over L control intervals of length tau, transcribed by
  ``MultipleShooting(N=L)``; the states x (N UAV states) are **discrete**,
  ``set_next(x, F(x, u))`` with the shared exact slot map, so rockit integrates nothing
  and the dynamics are exactly ours (:attr:`Dynamics.EXACT`). The way most rockit users
  would write it, ``set_der(x, f(x, u))`` with the right-hand side of (1) and rockit's
  integrator (``intg='rk'``: RK4, ``steps`` steps per slot), is :attr:`Dynamics.RK4`: not our
  NLP, its plans are re-scored by the exact map to measure what that costs;
- parameters: ``stage`` (grid ``control``: the one-slot vector of slot k + 1 on interval
  k) for the slot map and the objective, ``at`` (grid ``control`` with the last point:
  the vector of slot k at point k) for the constraint rows on X[k], the rows' bounds
  ``row_lb``, ``row_ub`` (same grid; an infinite bound, such as a silent node-slot's, as
  1e20, which IPOPT reads as none: Opti's parameters must be finite), the horizon rows' bounds,
  the state bounds and x0;
- the objective ``sum_k -objective(x_k, x_{k+1})`` (``ocp.sum`` of the stage cost with
  ``ocp.next(x)``, the next stage's state variable, as in our NLP);
- the rows ``row_lb <= rows(x_k) <= ub`` at the points k = 1..L (``include_first=False``),
  the horizon rows on ``sum_{k=1..L} d(x_k)`` (``ocp.sum(..., include_last=True)`` minus
  the first point), the command box on u and the state bounds on the bounded state
  components (altitude, and theta when theta_max is set) at k = 1..L.

Solved by IPOPT with the NMPC's options, in two ways a rockit user has: ``ocp.solve()``
(rockit's default, through CasADi's Opti) and ``ocp.to_function`` (one CasADi Function
from parameters and start to plan: rockit's advice for repeated solves). Options of
CasADi's nlpsol that rockit passes on: ``expand`` (the MX graph expanded to SX before
the solve) and ``detect_simple_bounds``. Without the latter, Opti hands IPOPT the
command box and the state bounds (parametric here) as general constraint rows with
slacks, not as variable bounds as our NLP and do-mpc do: the same feasible set, but
IPOPT's iterates differ and may end in another local maximum; with it, IPOPT gets our
bounds and follows our iterates.
"""

from __future__ import annotations

import enum
import time

import casadi as ca
import numpy as np

from comparisons.experiments.peers.result import PeerResult, ipopt_stats
from comparisons.experiments.peers.stages import StageFunctions, ipopt_options
from covert_nmpc.model import PlanningInstance
from covert_nmpc.nmpc.options import NmpcOptions

try:  # the optional extra
    import rockit
except ImportError:  # pragma: no cover - exercised where the extra is missing
    rockit = None


#: Opti's parameters must be finite: an infinite bound is passed as this, which IPOPT
#: reads as no bound (its ``nlp_lower_bound_inf`` / ``nlp_upper_bound_inf`` are -/+1e19)
IPOPT_INF = 1e20


class Dynamics(enum.Enum):
    """How the rockit Ocp states the motion of a slot."""

    EXACT = "exact slot map"  #: ``set_next`` with the shared exact step (our NLP)
    RK4 = "rk4"  #: ``set_der`` with (1) and rockit's RK4 integrator (an approximation)


class RockitPeer:
    """One rockit Ocp of one problem shape; ``expand``: CasADi's ``expand`` option;
    ``simple_bounds``: CasADi's ``detect_simple_bounds``; ``dynamics``/``steps``: the
    slot map or RK4 with ``steps`` steps per slot."""

    name = "rockit"

    def __init__(
        self,
        instance: PlanningInstance,
        options: NmpcOptions = NmpcOptions(),
        expand: bool = False,
        simple_bounds: bool = False,
        dynamics: Dynamics = Dynamics.EXACT,
        steps: int = 1,
    ) -> None:
        if rockit is None:
            raise ImportError("rockit is not installed: pip install '.[peers]'")
        started = time.perf_counter()
        self.stages = sf = StageFunctions.of(instance, options)
        L, N = sf.shape.L, sf.shape.n_uavs
        xlb, xub = sf.state_bounds(instance)
        #: state components with a bound (the same for every instance of the shape)
        self.bounded = np.flatnonzero(np.isfinite(xlb) | np.isfinite(xub))
        ocp = rockit.Ocp(T=L * float(instance.params.tau))
        x = ocp.state(N * 5)
        u = ocp.control(N * 3)
        stage = ocp.parameter(sf.one_slot.size, grid="control")
        at = ocp.parameter(sf.one_slot.size, grid="control", include_last=True)
        row_lb = ocp.parameter(sf.n_rows, grid="control", include_last=True)
        row_ub = ocp.parameter(sf.n_rows, grid="control", include_last=True)
        last = ocp.parameter(sf.one_slot.size)
        h_lb, h_ub = ocp.parameter(sf.n_horizon), ocp.parameter(sf.n_horizon)
        x_lb, x_ub = ocp.parameter(len(self.bounded)), ocp.parameter(len(self.bounded))
        u_lb, u_ub = ocp.parameter(N * 3), ocp.parameter(N * 3)
        x0 = ocp.parameter(N * 5)
        if dynamics is Dynamics.EXACT:
            ocp.set_next(x, sf.step(x, u, stage))
        else:
            ocp.set_der(x, sf.ode(x, u, stage))
        ocp.add_objective(ocp.sum(-sf.objective(x, ocp.next(x), stage)))
        ocp.subject_to(ocp.at_t0(x) == x0)
        ocp.subject_to(u_lb <= (u <= u_ub))
        ocp.subject_to(x_lb <= (x[self.bounded.tolist()] <= x_ub), include_first=False)
        ocp.subject_to(row_lb <= (sf.rows(x, at) <= row_ub), include_first=False)
        dist = sf.distances(x, at)
        sums = ocp.sum(dist, include_last=True) - ocp.at_t0(dist)
        ocp.subject_to(h_lb <= (sf.horizon(sums, last) <= h_ub))
        ocp.solver("ipopt", {**ipopt_options(options), "expand": expand, "detect_simple_bounds": simple_bounds})
        ocp.method(rockit.MultipleShooting(N=L) if dynamics is Dynamics.EXACT else rockit.MultipleShooting(N=L, M=steps, intg="rk"))
        self.ocp, self.x, self.u = ocp, x, u
        self._pars = dict(stage=stage, at=at, row_lb=row_lb, row_ub=row_ub, last=last, h_lb=h_lb, h_ub=h_ub, x_lb=x_lb, x_ub=x_ub, u_lb=u_lb, u_ub=u_ub, x0=x0)
        self._function: ca.Function | None = None
        self.build_time_s = time.perf_counter() - started

    # -- numbers of one instance -------------------------------------------------------
    def _values(self, instance: PlanningInstance) -> dict[str, np.ndarray]:
        sf, L = self.stages, self.stages.shape.L
        S = sf.slot_values(instance)
        bounds = [sf.path_bounds(instance, l) for l in range(1, L + 1)]
        lo = np.stack([bounds[0][0]] + [b[0] for b in bounds])  # point 0 carries no row: any value
        hi = np.stack([bounds[0][1]] + [b[1] for b in bounds])
        hlb, hub = sf.horizon_bounds(instance)
        xlb, xub = sf.state_bounds(instance)
        ulb, uub = sf.control_bounds(instance)
        values = dict(
            stage=S.T, at=np.vstack([S[:1], S]).T, row_lb=lo.T, row_ub=hi.T, last=S[-1], h_lb=hlb, h_ub=hub,
            x_lb=xlb[self.bounded], x_ub=xub[self.bounded], u_lb=ulb, u_ub=uub, x0=instance.uav_states.reshape(-1),
        )
        return {name: np.clip(v, -IPOPT_INF, IPOPT_INF) for name, v in values.items()}

    def _set_values(self, instance: PlanningInstance) -> None:
        for name, value in self._values(instance).items():
            self.ocp.set_value(self._pars[name], value)

    def solve(self, instance: PlanningInstance, start_controls: np.ndarray) -> PeerResult:
        """One ``ocp.solve()`` of ``instance`` from the plan ``start_controls (N, L, 3)``."""
        self._set_values(instance)
        U, X = self.stages.start(instance, start_controls)
        self.ocp.set_initial(self.u, U.T)
        self.ocp.set_initial(self.x, X.T)
        started = time.perf_counter()
        sol = self.ocp.solve()
        wall = time.perf_counter() - started
        _, u = sol.sample(self.u, grid="control")
        return PeerResult(self.stages.plan(np.asarray(u)[:-1]), *ipopt_stats(sol.stats), wall)

    def function(self, instance: PlanningInstance) -> ca.Function:
        """rockit's ``to_function``: (parameters..., u start, x start) -> u (built once;
        rockit wants every parameter to have a value first: those of ``instance``)."""
        if self._function is None:
            self._set_values(instance)
            ocp = self.ocp
            names = list(self._pars)
            gridded = {"stage": "control-", "at": "control", "row_lb": "control", "row_ub": "control"}
            inputs = [ocp.sample(self._pars[n], grid=gridded[n])[1] if n in gridded else ocp.value(self._pars[n]) for n in names]
            inputs += [ocp.sample(self.u, grid="control-")[1], ocp.sample(self.x, grid="control")[1]]
            self._function = ocp.to_function("rockit_peer", inputs, [ocp.sample(self.u, grid="control-")[1]], names + ["u0", "x0_guess"], ["u"])
        return self._function

    def solve_function(self, instance: PlanningInstance, start_controls: np.ndarray) -> tuple[np.ndarray, float]:
        """One solve by the ``to_function`` Function: the plan and the call's wall time."""
        f = self.function(instance)
        values = self._values(instance)
        U, X = self.stages.start(instance, start_controls)
        args = [values[n] for n in self._pars] + [U.T, X.T]
        started = time.perf_counter()
        u = f(*args)
        wall = time.perf_counter() - started
        return self.stages.plan(np.asarray(u).T), wall

    def nlpsol(self) -> ca.Function:
        """The CasADi nlpsol Function rockit's Opti solves (after a first solve)."""
        return self.ocp._method.opti.debug.casadi_solver
