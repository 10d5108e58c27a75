"""Path constraints of the NLP: the robust (17)-(20), scaled to order one.

At every l = 1..L, as solved by UAV i with D_h = Delta^u_ih and E_j = Delta^n_ij:

    SNR (18)        log(sum_h f(d_hj + D_h + E_j)) - log C          >= 0   (if s_j(l) = 1)
    collision (19)  (|p_h - p_g|^2 - (S_0 + D_h + D_g)^2) / max(., 1 m^2) >= 0
and once per horizon
    avg distance (20)  (mean_l d_hj - (S_h + D_h + E_j)) / max(., 1 m) >= 0.

With first-step safety (:mod:`covert_nmpc.model.first_step`), at l = 1 on the
planner i's own position only, against the others' reachable positions p_h^k and
their worst SNR contributions W_j (parameters):

    collision   (|p_i(1) - p_h^k|^2 - (S_0 + D_h)^2) / max(., 1 m^2) >= 0   (every h != i, k)
    SNR         log(f(d_ij(1) + E_j) + W_j) - log C                    >= 0   (if s_j(1) = 1)

The altitude band (17) and |theta| <= theta_max are variable bounds
(:meth:`VarLayout.bounds`). A silent node-slot (s_j(l) = 0, Remark II.1) keeps its
row with lower bound -inf, so the schedule is a parameter of the solve, not of
the NLP. Every lower bound is ``backoff`` instead of 0, so that a solution within
the solver's tolerance still passes the shared checker.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import casadi as ca
import numpy as np

from covert_nmpc.model import PlanningInstance, pair_list
from covert_nmpc.model.channel import snr_casadi
from covert_nmpc.nmpc.parameters import ParamSymbols


class RowKind(enum.Enum):
    GAP = "gap"  #: shooting gap, = 0
    SNR = "snr"  #: (18), one row per node
    COLLISION = "collision"  #: (19), one row per pair
    AVG_DISTANCE = "avg_distance"  #: (20), one row per UAV-node pair
    FIRST_STEP_COLLISION = "first_step_collision"  #: own slot-1 position vs p_h^k, (N-1) K rows
    FIRST_STEP_SNR = "first_step_snr"  #: own slot-1 SNR with the others' worst terms, one row per node


@dataclass(frozen=True)
class RowGroup:
    """A block of consecutive constraint rows: its kind, horizon step l and size."""

    kind: RowKind
    l: int
    size: int


def uav_node_distances(positions: list[ca.SX], P: ParamSymbols, l: int) -> list[list[ca.SX]]:
    """d_hj(l) of (3): ``[h][j]`` 3-D distances from UAV positions to the nodes at l."""
    n_nodes = P.layout.shape.n_nodes
    return [[ca.norm_2(p - P.get("q", j, l)) for j in range(n_nodes)] for p in positions]


def positions_of(states: list[ca.SX]) -> list[ca.SX]:
    return [s[0:3] for s in states]


def snr_rows(d: list[list[ca.SX]], P: ParamSymbols) -> ca.SX:
    """Scaled robust SNR (18), one row per node: log(sum_h f(d_hj + D_h + E_j)) - log C."""
    gain, a, log_C = P.get("gain"), P.get("a"), P.get("log_C")
    rows = []
    for j in range(P.layout.shape.n_nodes):
        total = sum(snr_casadi(d[h][j] + P.get("snr_shift", h, j), gain, a) for h in range(len(d)))
        rows.append(ca.log(total) - log_C)
    return ca.vertcat(*rows)


def collision_rows(positions: list[ca.SX], P: ParamSymbols) -> ca.SX:
    """Scaled robust collision (19) for every pair h < g (squared distances)."""
    rows = []
    for k, (h, g) in enumerate(pair_list(len(positions))):
        rows.append((ca.sumsqr(positions[h] - positions[g]) - P.get("coll_r2", k)) * P.get("coll_inv", k))
    return ca.vertcat(*rows)


def avg_distance_rows(distance_sums: ca.SX, P: ParamSymbols) -> ca.SX:
    """Scaled robust average distance (20) from the N*M sums sum_l d_hj(l) (h major)."""
    shape = P.layout.shape
    rows = []
    for h in range(shape.n_uavs):
        for j in range(shape.n_nodes):
            mean = distance_sums[h * shape.n_nodes + j] / shape.L
            rows.append((mean - P.get("avg_thr", h, j)) * P.get("avg_inv", h, j))
    return ca.vertcat(*rows)


def path_rows(states: list[ca.SX], P: ParamSymbols, l: int) -> tuple[ca.SX, list[RowGroup], list[list[ca.SX]]]:
    """SNR and collision rows at step l; also returns the distances d_hj(l)."""
    positions = positions_of(states)
    d = uav_node_distances(positions, P, l)
    rows = [snr_rows(d, P)]
    groups = [RowGroup(RowKind.SNR, l, P.layout.shape.n_nodes)]
    if P.layout.shape.n_pairs:
        rows.append(collision_rows(positions, P))
        groups.append(RowGroup(RowKind.COLLISION, l, P.layout.shape.n_pairs))
    return ca.vertcat(*rows), groups, d


def first_step_rows(states: list[ca.SX], d: list[list[ca.SX]], P: ParamSymbols) -> tuple[ca.SX, list[RowGroup]]:
    """Scaled first-step collision and SNR rows on the planner's position at l = 1.

    ``states`` and ``d`` are the UAV states and distances d_hj(1) at l = 1. Collision
    rows run over the others h (index order) and their grid commands k (grid order),
    as :func:`covert_nmpc.model.first_step.first_step_margins` orders its margins.
    """
    shape = P.layout.shape
    i = shape.first_step_owner
    own = positions_of(states)[i]
    rows, groups = [], []
    if shape.n_first_step_collision:
        coll = []
        for a in range(shape.n_uavs - 1):
            r2, inv = P.get("fs_r2", a), P.get("fs_inv", a)
            coll += [(ca.sumsqr(own - P.get("fs_pos", a, k)) - r2) * inv for k in range(shape.n_commands)]
        rows.append(ca.vertcat(*coll))
        groups.append(RowGroup(RowKind.FIRST_STEP_COLLISION, 1, shape.n_first_step_collision))
    gain, a_exp, log_C = P.get("gain"), P.get("a"), P.get("log_C")
    # snr_shift[i, j] = D_i + E_j = E_j: the planner's own margin is 0
    snr = [ca.log(snr_casadi(d[i][j] + P.get("snr_shift", i, j), gain, a_exp) + P.get("fs_worst", j)) - log_C for j in range(shape.n_nodes)]
    rows.append(ca.vertcat(*snr))
    groups.append(RowGroup(RowKind.FIRST_STEP_SNR, 1, shape.n_nodes))
    return ca.vertcat(*rows), groups


def flat_distances(d: list[list[ca.SX]]) -> ca.SX:
    return ca.vertcat(*[d[h][j] for h in range(len(d)) for j in range(len(d[h]))])


def constraint_bounds(groups: list[RowGroup], instance: PlanningInstance, backoff: float) -> tuple[np.ndarray, np.ndarray]:
    """lbg, ubg of the rows ``groups`` for one instance (schedule and zero radii applied)."""
    lbg, ubg = [], []
    transmitting = instance.transmitting
    p = instance.params
    D = instance.uav_margins
    radius = np.array([p.S0 + D[h] + D[g] for h, g in pair_list(instance.n_uavs)])
    for grp in groups:
        if grp.kind is RowKind.GAP:
            lo = np.zeros(grp.size)
            hi = np.zeros(grp.size)
        elif grp.kind is RowKind.SNR:
            lo = np.where(transmitting[:, grp.l] > 0, backoff, -np.inf)
            hi = np.full(grp.size, np.inf)
        elif grp.kind is RowKind.COLLISION:
            lo = np.where(radius > 0, backoff, -np.inf)
            hi = np.full(grp.size, np.inf)
        elif grp.kind is RowKind.FIRST_STEP_SNR:
            lo = np.where(transmitting[:, 1] > 0, backoff, -np.inf)
            hi = np.full(grp.size, np.inf)
        elif grp.kind is RowKind.FIRST_STEP_COLLISION:
            others = [h for h in range(instance.n_uavs) if h != instance.planner]
            lo = np.repeat(np.where(p.S0 + D[others] > 0, backoff, -np.inf), grp.size // len(others))
            hi = np.full(grp.size, np.inf)
        else:
            lo = np.full(grp.size, backoff)
            hi = np.full(grp.size, np.inf)
        lbg.append(lo)
        ubg.append(hi)
    return np.concatenate(lbg), np.concatenate(ubg)


def equality_flags(groups: list[RowGroup]) -> list[bool]:
    """Per row: True for gap-closing equalities (fatrop's ``equality`` option)."""
    out: list[bool] = []
    for grp in groups:
        out.extend([grp.kind is RowKind.GAP] * grp.size)
    return out


def gap_group(n_rows: int, l: int) -> RowGroup:
    return RowGroup(RowKind.GAP, l, n_rows)

