"""The nmpc backend's own fallback: a minimum-violation NLP in its continuous box.

When no plan satisfies every constraint, the backend searches the plan that the shared
fallback rule (docs/model.md section 7) prefers, in its own box of commands instead of
on the grid: least violation of the safety layer, then of surveillance, then of the
average distance, then the largest J. The NLP is the backend's NLP (stacked layout,
IPOPT, whatever the planner's solver) with every constraint relaxed by a slack variable
s >= 0 (exact L1 penalties):

* each constraint row g >= lb becomes g + s >= lb (the shooting gaps stay equalities);
* each bound of a state variable that a spec sets (the altitude band (17), |theta| <=
  theta_max: :attr:`~covert_nmpc.model.specs.ConstraintSpec.bounded_states`) becomes two
  rows x + s >= lb, x - s <= ub with one slack (only one side can be violated);
* the box of the commands (docs/model.md section 6) stays a hard bound: the fallback
  never leaves the backend's box.

Per layer k the weighted slack sum S_k = sum w_r s_r (w_r: the spec's
:class:`~covert_nmpc.model.ViolationWeights` field) is one more row, S_k <= cap_k. The
objective is sum_k lambda_k S_k - mu J, with lambda and mu parameters, so that one built
NLP serves both ways of making the layers dominate
(:class:`~covert_nmpc.nmpc.options.FallbackMode`):

* ``weighted``: one solve with lambda = :data:`WEIGHTED_LAMBDA` and mu = 1, each layer
  weighing :data:`DOMINANCE` times the next (exact only where a weight exceeds the
  multipliers, which nothing guarantees).
* ``layered`` (default): one solve per layer k that is violated at the current point,
  lambda = :data:`WEIGHTED_LAMBDA` on layer k and the later ones (0 on the earlier),
  mu = 1, every earlier layer capped at its optimum (cap = S_k* (1 +
  :data:`CAP_RELATIVE`) + :data:`CAP_ABSOLUTE`); a layer satisfied at the current point
  (S_k <= :data:`SATISFIED`), before or after its solve, has its slacks fixed at 0, so
  its rows are hard again; then one solve of J (lambda = 0, mu = 1) with every layer
  capped or hard. Each solve starts from the previous one's result, so the first solve
  is the weighted one and the others repair what its finite weights left and polish J
  under the caps (measured in docs/nmpc.md: never worse than ``weighted`` by the rule,
  better in a third to four fifths of the steps, for 2-3 solves instead of 1).

The slacks of the scaled rows are in the rows' scaled units (order one), those of the
state bounds in metres and radians, so the NLP's sums approximate the shared rule's;
the rule itself decides: every iterate is scored by the shared model and the backend
offers the lexicographically best (:func:`~covert_nmpc.model.constraints.lexicographic_best`),
which the planner template flies only if it beats the shared grid fallback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from covert_nmpc.interrupts import surfacing_interrupts
from covert_nmpc.model import PlanningInstance, ViolationWeights
from covert_nmpc.model.specs import ConstraintSpec, Layer, active_constraints
from covert_nmpc.nmpc.constraints import GAP, Gap, constraint_bounds
from covert_nmpc.nmpc.nlp import NlpProblem
from covert_nmpc.nmpc.options import NmpcOptions
from covert_nmpc.nmpc.solver import CONVERGED, QUIET
from covert_nmpc.nmpc.variables import STATE_DIM
from covert_nmpc.nmpc.warm_start import initial_vector

#: Layer caps after a layer's solve: its optimum S_k* (1 + CAP_RELATIVE) + CAP_ABSOLUTE
#: (the solver's own tolerance must not make the next solve infeasible).
CAP_RELATIVE = 1e-8
CAP_ABSOLUTE = 1e-9
#: A layer whose S_k is at most this is satisfied: its slacks are fixed at 0 (its rows
#: are hard again, with the NLP's backoff) instead of capped.
SATISFIED = 1e-9
#: ``weighted`` mode: each layer weighs this many times the next, the last this many times J.
DOMINANCE = 1e3
WEIGHTED_LAMBDA = tuple(DOMINANCE ** (len(Layer) - k) for k in range(len(Layer)))
#: IPOPT tol of the relaxed NLP (at most the planner's ``tol``): the layer sums it
#: reaches are caps of the next solves, so they must be tight.
FALLBACK_TOL = 1e-8
#: Backoff of every row and state bound of the relaxed NLP (at least the planner's
#: ``backoff``): a layer's cap lets its rows trade violation within IPOPT's tolerance, and
#: a row that holds must hold on the truth too, where a UAV's own altitude and theta are
#: its own commands' (judged at 1e-6).
FALLBACK_BACKOFF = 1e-4


@dataclass(frozen=True)
class RelaxedIterate:
    """One solve of the relaxed NLP: its commands, the layer sums S_k it reached and
    what the solver said."""

    label: str
    controls: np.ndarray
    layer_sums: np.ndarray
    status: str
    converged: bool
    iterations: int
    time_s: float


class RelaxedNlp:
    """The relaxed NLP of one problem shape (built once per planner and shape).

    ``base`` is the backend's NLP of that shape in the stacked layout; ``weights`` weigh
    the slacks inside each layer.
    """

    def __init__(self, base: NlpProblem, options: NmpcOptions, weights: ViolationWeights) -> None:
        started = time.perf_counter()
        self.base = base
        self.options = options
        V = base.variables
        shape = base.shape
        layers = list(Layer)
        rows, slack_layer, slack_weight = [], [], []
        n_base = sum(grp.size for grp in base.groups)
        n_row_slacks = sum(grp.size for grp in base.groups if grp.kind is not GAP)
        n_state_slacks = sum(len(spec.bounded_states) for spec in shape.specs()) * shape.L * shape.n_uavs
        s = ca.SX.sym("s", n_row_slacks + n_state_slacks)
        at_row, at_slack = 0, 0
        for grp in base.groups:
            block = base.g[at_row : at_row + grp.size]
            at_row += grp.size
            if isinstance(grp.kind, Gap):
                rows.append(block)
                continue
            rows.append(block + s[at_slack : at_slack + grp.size])
            at_slack += grp.size
            slack_layer += [layers.index(grp.kind.layer)] * grp.size
            slack_weight += [getattr(weights, grp.kind.weight_field)] * grp.size
        #: (spec, component) of every relaxed state bound, in the order of the state rows
        self.state_bounds: list[tuple[ConstraintSpec, int]] = [(spec, c) for spec in shape.specs() for c in spec.bounded_states]
        lower, upper = [], []
        for spec, c in self.state_bounds:
            for l in range(1, shape.L + 1):
                at = V.x_offset(l)
                for h in range(shape.n_uavs):
                    x = base.w[at + h * STATE_DIM + c]
                    lower.append(x + s[at_slack])
                    upper.append(x - s[at_slack])
                    at_slack += 1
                    slack_layer.append(layers.index(spec.layer))
                    slack_weight.append(getattr(weights, spec.weight_field))
        self.slack_layer = np.array(slack_layer, dtype=int)
        self.slack_weight = np.array(slack_weight, dtype=float)
        weighted = [ca.dot(ca.DM((self.slack_layer == k) * self.slack_weight), s) for k in range(len(layers))]
        lam = ca.SX.sym("lam", len(layers))
        mu = ca.SX.sym("mu")
        self.n_base_rows = n_base
        self.n_slacks = s.numel()
        z = ca.vertcat(base.w, s)
        p = ca.vertcat(base.p, lam, mu)
        f = sum(lam[k] * weighted[k] for k in range(len(layers))) + mu * base.f
        g = ca.vertcat(*rows, *lower, *upper, *weighted)
        ipopt: dict[str, Any] = {
            "print_level": 0,
            "sb": "yes",
            "linear_solver": "mumps",
            "max_iter": max(options.solver.max_iter, 1),
            "tol": min(options.solver.tol, FALLBACK_TOL),
            "constr_viol_tol": min(options.solver.constr_viol_tol, FALLBACK_TOL),
        }
        if options.orchestration.time_budget_s is not None:
            ipopt["max_wall_time"] = options.orchestration.time_budget_s / 2
        self.function = ca.nlpsol("nmpc_fallback", "ipopt", {"x": z, "p": p, "f": f, "g": g}, {"ipopt": ipopt, **QUIET})
        self._g = ca.Function("g_base", [base.w, base.p], [base.g])
        self.build_time_s = time.perf_counter() - started

    # -- bounds of one instance ---------------------------------------------------------
    def _bounds(self, instance: PlanningInstance, caps: np.ndarray) -> tuple[np.ndarray, ...]:
        """lbx, ubx, lbg, ubg for layer caps ``caps``; a cap 0 fixes the layer's slacks at 0."""
        V, shape = self.base.variables, self.base.shape
        backoff = self._backoff
        lbw, ubw = V.bounds(instance, backoff)
        for l in range(1, shape.L + 1):  # the state bounds are rows here, with slacks
            at = V.x_offset(l)
            lbw[at : at + shape.n_uavs * STATE_DIM] = -np.inf
            ubw[at : at + shape.n_uavs * STATE_DIM] = np.inf
        lbx = np.concatenate([lbw, np.zeros(self.n_slacks)])
        ubx = np.concatenate([ubw, np.where(caps[self.slack_layer] == 0.0, 0.0, np.inf)])
        lbg, ubg = constraint_bounds(list(self.base.groups), instance, backoff)
        lo, hi = self._state_limits(instance)
        inf = np.full(lo.size, np.inf)
        lbg = np.concatenate([lbg, lo, -inf, np.full(len(Layer), -np.inf)])
        ubg = np.concatenate([ubg, inf, hi, np.where(caps == 0.0, np.inf, caps)])
        return lbx, ubx, lbg, ubg

    @property
    def _backoff(self) -> float:
        return max(self.options.nlp.backoff, FALLBACK_BACKOFF)

    def _state_limits(self, instance: PlanningInstance) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits of the state rows (+-inf where a spec is inactive)."""
        shape = self.base.shape
        active = set(active_constraints(instance))
        lo, hi = [], []
        for spec, c in self.state_bounds:
            box = spec.nlp_state_bounds(instance, self._backoff) if spec in active else None
            lb = np.full(shape.n_uavs, -np.inf) if box is None else box[0][:, c]
            ub = np.full(shape.n_uavs, np.inf) if box is None else box[1][:, c]
            lo.append(np.tile(lb, shape.L))
            hi.append(np.tile(ub, shape.L))
        return (np.concatenate(lo), np.concatenate(hi)) if lo else (np.zeros(0), np.zeros(0))

    def _initial_slacks(self, w0: np.ndarray, p: np.ndarray, bounds: tuple[np.ndarray, ...]) -> np.ndarray:
        """The slacks that make ``w0`` feasible for the relaxed rows (its violations)."""
        lbx, ubx, lbg, ubg = bounds
        g = np.asarray(self._g(w0, p), dtype=float).reshape(-1)
        rows = [np.maximum(lbg[: self.n_base_rows] - g, 0.0)[self._non_gap_rows()]]
        V, shape = self.base.variables, self.base.shape
        states = []
        for _, c in self.state_bounds:
            for l in range(1, shape.L + 1):
                at = V.x_offset(l)
                states.append(w0[at + c : at + shape.n_uavs * STATE_DIM : STATE_DIM])
        lo_hi = self.n_base_rows
        n_states = self.n_slacks - rows[0].size
        x = np.concatenate(states) if states else np.zeros(0)
        lo, hi = lbg[lo_hi : lo_hi + n_states], ubg[lo_hi + n_states : lo_hi + 2 * n_states]
        rows.append(np.maximum(np.maximum(lo - x, x - hi), 0.0))
        return np.nan_to_num(np.concatenate(rows), nan=0.0, posinf=0.0)

    def _non_gap_rows(self) -> np.ndarray:
        mask = []
        for grp in self.base.groups:
            mask += [grp.kind is not GAP] * grp.size
        return np.array(mask, dtype=bool)

    def layer_sums(self, slacks: np.ndarray) -> np.ndarray:
        """S_k of ``slacks``, per layer in priority order."""
        return np.array([np.sum(np.where(self.slack_layer == k, self.slack_weight * slacks, 0.0)) for k in range(len(Layer))])

    # -- the search -----------------------------------------------------------------------
    def search(self, instance: PlanningInstance, p_base: np.ndarray, start: np.ndarray, layered: bool) -> list[RelaxedIterate]:
        """The relaxed solves from the plan ``start (N, L, 3)`` (``layered``: one per
        violated layer, then J; else one weighted solve). Every solve that returned a
        finite iterate is in the list, in order; a solve that failed ends the sequence."""
        V = self.base.variables
        n_layers = len(Layer)
        w = initial_vector(V, instance, start)
        caps = np.full(n_layers, np.inf)
        slacks = self._initial_slacks(w, p_base, self._bounds(instance, caps))
        out: list[RelaxedIterate] = []
        if not layered:
            it = self._solve(instance, p_base, w, slacks, np.array(WEIGHTED_LAMBDA), 1.0, caps, "weighted")
            return [] if it is None else [it[0]]
        plan = [(f"layer {layer.value}", k) for k, layer in enumerate(Layer)] + [("objective", None)]
        for label, k in plan:
            lam, mu = np.zeros(n_layers), 1.0
            if k is not None:
                if self.layer_sums(slacks)[k] <= SATISFIED:  # satisfied here: keep it so, no solve
                    caps[k] = 0.0
                    slacks = np.where(self.slack_layer == k, 0.0, slacks)
                    continue
                lam[k:] = WEIGHTED_LAMBDA[k:]
            it = self._solve(instance, p_base, w, slacks, lam, mu, caps, label)
            if it is None:
                break
            iterate, w, slacks = it
            out.append(iterate)
            if not iterate.converged:
                break
            if k is not None:
                reached = iterate.layer_sums[k]
                caps[k] = 0.0 if reached <= SATISFIED else reached * (1 + CAP_RELATIVE) + CAP_ABSOLUTE
                if caps[k] == 0.0:
                    slacks = np.where(self.slack_layer == k, 0.0, slacks)
        return out

    def _solve(
        self, instance: PlanningInstance, p_base: np.ndarray, w: np.ndarray, slacks: np.ndarray, lam: np.ndarray, mu: float, caps: np.ndarray, label: str
    ) -> tuple[RelaxedIterate, np.ndarray, np.ndarray] | None:
        """One solve from (w, slacks) with objective weights (lam, mu) and layer caps;
        None after a solver error or a non-finite iterate."""
        bounds = self._bounds(instance, caps)
        started = time.perf_counter()
        p = np.concatenate([p_base, lam, [mu]])
        try:
            with surfacing_interrupts():
                res = self.function(x0=np.concatenate([w, slacks]), p=p, lbx=bounds[0], ubx=bounds[1], lbg=bounds[2], ubg=bounds[3])
            stats = self.function.stats()
        except RuntimeError:
            return None
        z = np.asarray(res["x"], dtype=float).reshape(-1)
        if not np.all(np.isfinite(z)):
            return None
        status = str(stats.get("return_status", "unknown"))
        converged = bool(stats.get("success", False)) or status in CONVERGED
        V = self.base.variables
        w_new, s_new = z[: V.size], np.maximum(z[V.size :], 0.0)
        iterate = RelaxedIterate(
            f"fallback nlp {label}", V.controls(w_new), self.layer_sums(s_new), status, converged,
            int(stats.get("iter_count", 0)), time.perf_counter() - started,
        )
        return iterate, w_new, s_new
