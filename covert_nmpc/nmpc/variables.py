"""Decision variables and dynamics of the multiple-shooting NLP.

The variables are the commands U[l] (l = 0..L-1) and the states X[l] (l = 1..L) of
all N UAVs, stacked stage by stage: [U0, X1, U1, X2, ..., U_{L-1}, X_L]. The
shooting gaps X[l+1] - F(X[l], U[l]) = 0 use the shared exact step of (1)
(:func:`covert_nmpc.model.step_casadi`); X[0] is the parameter x0.

For fatrop the layout is strictly stage-wise, [X0, U0, X1, U1, ..., X_L]: X0 is a
variable fixed by its bounds, and every stage state also carries the running sums
R_hj(l) = sum_{k<=l} d_hj(k) (N*M of them, R(0) = 0), so that the average-distance
constraint (12)/(20) becomes a constraint of the last stage only.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance, step_casadi
from covert_nmpc.model.specs import active_constraints
from covert_nmpc.nmpc.options import ProblemShape
from covert_nmpc.nmpc.parameters import ParamSymbols

STATE_DIM = 5
CONTROL_DIM = 3


@dataclass(frozen=True)
class VarLayout:
    """Offsets of the stage blocks in the flat decision vector."""

    shape: ProblemShape
    stagewise: bool

    @property
    def n_sums(self) -> int:
        """Running-sum states per stage (stage-wise layout only)."""
        return self.shape.n_uavs * self.shape.n_nodes if self.stagewise else 0

    @property
    def nx(self) -> int:
        """Variables of one stage state: N UAV states (+ running sums)."""
        return self.shape.n_uavs * STATE_DIM + self.n_sums

    @property
    def nu(self) -> int:
        return self.shape.n_uavs * CONTROL_DIM

    def x_offset(self, l: int) -> int:
        """Start of X[l]; X[0] exists only in the stage-wise layout."""
        if self.stagewise:
            return l * (self.nx + self.nu)
        if l < 1:
            raise ValueError("X[0] is a parameter in this layout")
        return l * self.nu + (l - 1) * self.nx

    def u_offset(self, l: int) -> int:
        return self.x_offset(l) + self.nx if self.stagewise else l * (self.nu + self.nx)

    @property
    def size(self) -> int:
        L = self.shape.L
        return (L + 1) * self.nx + L * self.nu if self.stagewise else L * (self.nx + self.nu)

    # -- numpy side ---------------------------------------------------------------
    def pack(self, controls: np.ndarray, tracks: np.ndarray, sums: np.ndarray | None = None) -> np.ndarray:
        """Flat vector from controls ``(N, L, 3)``, tracks ``(N, L+1, 5)`` and, stage-wise,
        running sums ``(L+1, N, M)``."""
        w = np.empty(self.size)
        N = self.shape.n_uavs
        first = 0 if self.stagewise else 1
        for l in range(first, self.shape.L + 1):
            at = self.x_offset(l)
            w[at : at + N * STATE_DIM] = tracks[:, l, :].reshape(-1)
            if self.n_sums:
                if sums is None:
                    raise ValueError("a stage-wise layout packs the running sums too")
                w[at + N * STATE_DIM : at + self.nx] = sums[l].reshape(-1)
        for l in range(self.shape.L):
            at = self.u_offset(l)
            w[at : at + self.nu] = controls[:, l, :].reshape(-1)
        return w

    def controls(self, w: np.ndarray) -> np.ndarray:
        """Commands ``(N, L, 3)`` of a flat vector."""
        N, L = self.shape.n_uavs, self.shape.L
        out = np.empty((N, L, CONTROL_DIM))
        for l in range(L):
            at = self.u_offset(l)
            out[:, l, :] = w[at : at + self.nu].reshape(N, CONTROL_DIM)
        return out

    def bounds(self, instance: PlanningInstance, backoff: float) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds: the box of the grid hull (docs/model.md section 6) and, on the
        states at l = 1..L, the bounds of every constraint spec that is a box on single
        states (the robust altitude band (17), the optional |theta| <= theta_max),
        tightened by ``backoff`` (m, rad).

        Stage-wise, X0 is fixed to the instance's states and R(0) to 0.
        """
        p = instance.params
        grid = ControlGrid(p)
        N = self.shape.n_uavs
        lbx, ubx = np.full(self.size, -np.inf), np.full(self.size, np.inf)
        state_lb, state_ub = np.full((N, STATE_DIM), -np.inf), np.full((N, STATE_DIM), np.inf)
        for spec in active_constraints(instance):
            box = spec.nlp_state_bounds(instance, backoff)
            if box is not None:
                state_lb, state_ub = np.maximum(state_lb, box[0]), np.minimum(state_ub, box[1])
        for l in range(1, self.shape.L + 1):
            at = self.x_offset(l)
            lbx[at : at + N * STATE_DIM] = state_lb.reshape(-1)
            ubx[at : at + N * STATE_DIM] = state_ub.reshape(-1)
        if self.stagewise:
            at = self.x_offset(0)
            lbx[at : at + N * STATE_DIM] = ubx[at : at + N * STATE_DIM] = instance.uav_states.reshape(-1)
            lbx[at + N * STATE_DIM : at + self.nx] = ubx[at + N * STATE_DIM : at + self.nx] = 0.0
        for l in range(self.shape.L):
            at = self.u_offset(l)
            lbx[at : at + self.nu] = np.tile(grid.lower, N)
            ubx[at : at + self.nu] = np.tile(grid.upper, N)
        return lbx, ubx


@dataclass(frozen=True)
class StageSymbols:
    """The symbols of one NLP: ``w`` and per-stage views of it.

    ``states[l][h]`` is the 5x1 state of UAV h at l = 0..L (for l = 0 the parameter
    x0 unless stage-wise); ``controls[l][h]`` the 3x1 command of slot l; ``sums[l]``
    the N*M running sums (stage-wise only, else None).
    """

    w: ca.SX
    states: list[list[ca.SX]]
    controls: list[list[ca.SX]]
    sums: list[ca.SX] | None


def stage_symbols(layout: VarLayout, P: ParamSymbols) -> StageSymbols:
    N, L = layout.shape.n_uavs, layout.shape.L
    w = ca.SX.sym("w", layout.size)
    states: list[list[ca.SX]] = []
    sums: list[ca.SX] | None = [] if layout.stagewise else None
    for l in range(L + 1):
        if l == 0 and not layout.stagewise:
            states.append([P.get("x0", h) for h in range(N)])
            continue
        at = layout.x_offset(l)
        states.append([w[at + h * STATE_DIM : at + (h + 1) * STATE_DIM] for h in range(N)])
        if sums is not None:
            sums.append(w[at + N * STATE_DIM : at + layout.nx])
    controls = []
    for l in range(L):
        at = layout.u_offset(l)
        controls.append([w[at + h * CONTROL_DIM : at + (h + 1) * CONTROL_DIM] for h in range(N)])
    return StageSymbols(w, states, controls, sums)


def successor(S: StageSymbols, P: ParamSymbols, l: int) -> list[ca.SX]:
    """F(X[l], U[l]) for every UAV: the states at l + 1 predicted by the step (1)."""
    tau, g = P.get("tau"), P.get("g")
    return [step_casadi(S.states[l][h], S.controls[l][h], tau, g) for h in range(len(S.states[l]))]


def shooting_gaps(S: StageSymbols, P: ParamSymbols, l: int, next_distances: ca.SX | None) -> ca.SX:
    """Gap-closing constraints of slot l: X[l+1] - F(X[l], U[l]) (= 0), UAV by UAV.

    Stage-wise, also R(l+1) - R(l) - d(l+1), with ``next_distances`` the N*M
    distances d_hj(l+1) evaluated at F(X[l], U[l]).
    """
    pred = successor(S, P, l)
    gaps = [S.states[l + 1][h] - pred[h] for h in range(len(pred))]
    if S.sums is not None:
        if next_distances is None:
            raise ValueError("stage-wise gaps need the distances at l + 1")
        gaps.append(S.sums[l + 1] - S.sums[l] - next_distances)
    return ca.vertcat(*gaps)
