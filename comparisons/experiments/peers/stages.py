"""The NMPC's NLP cut into one-slot CasADi functions, for modelling layers that state an
optimal control problem stage by stage (do-mpc, rockit).

Every piece comes from the NMPC's own builders, built on a **one-slot parameter layout**
(:class:`~covert_nmpc.nmpc.parameters.ParamLayout` of the shape with L = 1): for slot l
of the real horizon its vector holds the node positions at l-1 and l, the objective
weights of slot l and every block that does not depend on l (the margins, the link
gain, tau, g, ...). With it

- ``step(x, u, s)``: F(X[l-1], U[l-1]), the shared exact step of (1) for all UAVs
  (:func:`covert_nmpc.model.step_casadi`); ``ode(x, u, s)`` the right-hand side of (1)
  itself (:func:`covert_nmpc.model.kinematics.derivative`), for a peer that integrates;
- ``objective(x_prev, x_next, s)``: slot l's share of the NLP's surrogate of J (13)
  (:func:`covert_nmpc.nmpc.cost.stage_objective`, every registered objective term);
- ``rows(x, s)``: the path rows of every registered constraint spec on X[l]
  (:func:`covert_nmpc.nmpc.constraints.path_rows`), with bounds from the specs
  (:meth:`path_bounds`);
- ``distances(x, s)``: the N*M distances d_hj(l), and ``horizon(sums, s)`` the horizon
  rows (the average distance (20)) of their sums over l = 1..L
  (:func:`covert_nmpc.nmpc.constraints.horizon_rows`, built on the real L);
- the box of the commands and the state bounds (robust altitude band, theta_max) of
  :meth:`~covert_nmpc.nmpc.variables.VarLayout.bounds`.

A peer that sums ``objective`` over l = 1..L, imposes ``rows`` at X[1..L] and
``horizon`` once, with the same bounds, has the NMPC's NLP (the IPOPT layout of
:mod:`covert_nmpc.nmpc.nlp`) up to the order of its rows and variables. First-step
safety (rows at l = 1 only, for one planner) is not cut into slots: such instances are
refused.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance, plan_tracks, step_casadi
from covert_nmpc.model.kinematics import derivative
from covert_nmpc.model.specs.base import NlpHorizon, NlpStage
from covert_nmpc.nmpc.constraints import flat_distances, horizon_rows, path_rows, positions_of, uav_node_distances
from covert_nmpc.model.specs.objective import NlpSlot
from covert_nmpc.nmpc.cost import stage_objective
from covert_nmpc.nmpc.options import AbsMode, NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import ParamLayout, ParamSymbols, instance_values
from covert_nmpc.nmpc.solver import QUIET, solver_options
from covert_nmpc.nmpc.variables import CONTROL_DIM, STATE_DIM, VarLayout
from covert_nmpc.nmpc.warm_start import into_box


def _split(states: ca.SX, n_uavs: int) -> list[ca.SX]:
    return [states[h * STATE_DIM : (h + 1) * STATE_DIM] for h in range(n_uavs)]


def _slot_axis(full: tuple[int, ...], one: tuple[int, ...]) -> int | None:
    """The axis along which a parameter block depends on the slot (None: it does not)."""
    if full == one:
        return None
    differ = [k for k, (a, b) in enumerate(zip(full, one)) if a != b]
    if len(full) != len(one) or len(differ) != 1:
        raise ValueError(f"cannot cut a parameter block of shape {full} into slots ({one} for L = 1)")
    return differ[0]


def ipopt_options(options: NmpcOptions) -> dict:
    """The NMPC's IPOPT options (MUMPS, tolerances, exact Hessian, quiet), no wall limit:
    the ``ipopt`` dict and CasADi's nlpsol options, flattened as ``ipopt.<name>``;
    ``record_time`` so that the solve's wall time (``t_wall_total``) is in ``stats()``."""
    _, opts = solver_options(options, None, None)
    flat = {f"ipopt.{k}": v for k, v in opts["ipopt"].items()}
    return {**flat, **QUIET, "record_time": True}


@dataclass(frozen=True)
class StageFunctions:
    """The one-slot functions of one problem shape (see the module docstring)."""

    shape: ProblemShape
    options: NmpcOptions
    one_slot: ParamLayout
    step: ca.Function
    ode: ca.Function
    objective: ca.Function
    rows: ca.Function
    distances: ca.Function
    horizon: ca.Function
    row_groups: tuple[tuple[object, int], ...]  #: (spec, size) of the path rows, in order
    horizon_groups: tuple[tuple[object, int], ...]  #: (spec, size) of the horizon rows

    @classmethod
    def of(cls, instance: PlanningInstance, options: NmpcOptions = NmpcOptions()) -> "StageFunctions":
        shape = ProblemShape.of(instance)
        if instance.first_step_safe:
            raise NotImplementedError("peers: first-step safety (rows on the planner's slot-1 position only) is not cut into slots")
        N, M = shape.n_uavs, shape.n_nodes
        one = ParamLayout(replace(shape, L=1), options.nlp.abs_mode is AbsMode.SIGN_FIX)
        P1 = one.symbols()
        x, x_next, u = ca.SX.sym("x", N * STATE_DIM), ca.SX.sym("x_next", N * STATE_DIM), ca.SX.sym("u", N * CONTROL_DIM)
        tau, g = P1.get("tau"), P1.get("g")
        xs, xn = _split(x, N), _split(x_next, N)
        nxt = ca.vertcat(*[step_casadi(xs[h], u[h * CONTROL_DIM : (h + 1) * CONTROL_DIM], tau, g) for h in range(N)])
        step = ca.Function("peer_step", [x, u, P1.vector], [ca.cse(nxt)])
        with warnings.catch_warnings():  # numpy's cos on CasADi symbols: CasADi's, with a notice
            warnings.simplefilter("ignore", FutureWarning)
            rates = [derivative(ca.vertsplit(xs[h]), ca.vertsplit(u[h * CONTROL_DIM : (h + 1) * CONTROL_DIM]), g).tolist() for h in range(N)]
        ode = ca.Function("peer_ode", [x, u, P1.vector], [ca.vertcat(*[r for rate in rates for r in rate])])
        d_prev, d_next = uav_node_distances(positions_of(xs), P1, 0), uav_node_distances(positions_of(xn), P1, 1)
        us = [u[h * CONTROL_DIM : (h + 1) * CONTROL_DIM] for h in range(N)]
        nodes = [[P1.get("q", j, l) for j in range(M)] for l in (0, 1)]
        slot = NlpSlot(1, xs, xn, us, None, positions_of(xs), positions_of(xn), nodes[0], nodes[1], d_prev, d_next, tau, g)
        obj = stage_objective(slot, P1, options)
        if ca.depends_on(obj, u):
            raise NotImplementedError("peers: an objective term that reads the commands (energy) is not cut into slots")
        objective = ca.Function("peer_objective", [x, x_next, P1.vector], [ca.cse(obj)])
        specs = shape.specs()
        d_at = uav_node_distances(positions_of(xs), P1, 1)
        rows, groups = path_rows(NlpStage(1, xs, positions_of(xs), d_at), P1, specs)
        row_fn = ca.Function("peer_rows", [x, P1.vector], [ca.cse(rows)])
        dist_fn = ca.Function("peer_distances", [x, P1.vector], [flat_distances(d_at)])
        horizon_fn, h_groups = _horizon(shape, specs, one, P1)
        return cls(
            shape, options, one, step, ode, objective, row_fn, dist_fn, horizon_fn,
            tuple((grp.kind, grp.size) for grp in groups), h_groups,
        )

    @property
    def n_rows(self) -> int:
        return sum(size for _, size in self.row_groups)

    @property
    def n_horizon(self) -> int:
        return sum(size for _, size in self.horizon_groups)

    # -- numbers of one instance -------------------------------------------------------
    def slot_values(self, instance: PlanningInstance) -> np.ndarray:
        """``(L, n)``: row l-1 is the one-slot parameter vector of slot l = 1..L."""
        full = instance_values(instance, self.one_slot.with_signs)
        layout = ParamLayout(self.shape, self.one_slot.with_signs)
        full_shapes = dict(layout.blocks)
        out = np.empty((self.shape.L, self.one_slot.size))
        for l in range(1, self.shape.L + 1):
            values = {}
            for name, one_shape in self.one_slot.blocks:
                arr = np.asarray(full[name], dtype=float)
                axis = _slot_axis(full_shapes[name], one_shape)
                if axis is not None:  # L+1 instants -> (l-1, l); L slots -> slot l
                    lo = l - 1
                    hi = lo + one_shape[axis]
                    arr = np.take(arr, range(lo, hi), axis=axis)
                values[name] = arr
            out[l - 1] = self.one_slot.pack(values)
        return out

    def path_bounds(self, instance: PlanningInstance, l: int) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of ``rows`` at slot l, each spec's (``backoff`` inside the bound)."""
        return _bounds(self.row_groups, instance, l, self.options.nlp.backoff)

    def horizon_bounds(self, instance: PlanningInstance) -> tuple[np.ndarray, np.ndarray]:
        return _bounds(self.horizon_groups, instance, self.shape.L, self.options.nlp.backoff)

    def state_bounds(self, instance: PlanningInstance) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``(N*5,)`` of every state X[1..L] (the same at every l)."""
        V = VarLayout(self.shape, stagewise=False)
        lbx, ubx = V.bounds(instance, self.options.nlp.backoff)
        at = V.x_offset(1)
        return lbx[at : at + V.nx], ubx[at : at + V.nx]

    def control_bounds(self, instance: PlanningInstance) -> tuple[np.ndarray, np.ndarray]:
        grid = ControlGrid(instance.params)
        return np.tile(grid.lower, self.shape.n_uavs), np.tile(grid.upper, self.shape.n_uavs)

    def start(self, instance: PlanningInstance, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A plan as stage vectors: commands ``(L, N*3)`` and rolled-out states ``(L+1, N*5)``."""
        controls = into_box(instance, controls)
        tracks = plan_tracks(instance, controls)
        return np.moveaxis(controls, 1, 0).reshape(self.shape.L, -1), np.moveaxis(tracks, 1, 0).reshape(self.shape.L + 1, -1)

    def plan(self, stage_controls: np.ndarray) -> np.ndarray:
        """Commands ``(N, L, 3)`` from stage vectors ``(L, N*3)``."""
        N, L = self.shape.n_uavs, self.shape.L
        return np.moveaxis(np.asarray(stage_controls, dtype=float).reshape(L, N, CONTROL_DIM), 0, 1)


def _bounds(groups, instance: PlanningInstance, l: int, backoff: float) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = [], []
    for spec, size in groups:
        a, b = spec.nlp_bounds(instance, l, size, backoff)
        lo.append(np.asarray(a, dtype=float))
        hi.append(np.asarray(b, dtype=float))
    if not lo:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(lo), np.concatenate(hi)


def _horizon(shape: ProblemShape, specs, one: ParamLayout, P1: ParamSymbols) -> tuple[ca.Function, tuple]:
    """The horizon rows on the real L, as a function of the sums and a one-slot vector.

    They may read only blocks that do not depend on the slot; that is checked."""
    full = ParamLayout(shape, one.with_signs)
    P = full.symbols()
    sums = ca.SX.sym("sums", shape.n_uavs * shape.n_nodes)
    rows, groups = horizon_rows(NlpHorizon(sums), P, specs)
    one_shapes = dict(one.blocks)
    pieces = []
    for name, shp in full.blocks:
        at, _ = P.layout.offsets[name]
        size = int(np.prod(shp)) if shp else 1
        if _slot_axis(shp, one_shapes[name]) is None:
            pieces.append(P1.get(name))
        else:
            if ca.depends_on(rows, P.vector[at : at + size]):
                raise NotImplementedError(f"peers: a horizon row reads the per-slot parameter block {name}")
            pieces.append(ca.SX.zeros(size))
    rows = ca.substitute(rows, P.vector, ca.vertcat(*pieces)) if rows.numel() else rows
    return ca.Function("peer_horizon", [sums, P1.vector], [rows]), tuple((grp.kind, grp.size) for grp in groups)
