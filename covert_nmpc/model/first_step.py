"""First-step safety: UAV i's own first command safe whatever the others do.

In the decentralised loop UAV h may fly another first command than UAV i planned for
it (docs/model.md sections 7 and 10). With ``first_step_safe`` set on an instance, the planner's own
position after the first slot must satisfy, against every grid command (14) that each
other UAV h might take in that slot (its K reachable positions p_h^k from its estimated
state):

    collision   ||p_i(1) - p_h^k|| >= S_0 + D_h                      for every h != i, k
    SNR         f(d_ij(1) + E_j) + sum_{h != i} min_k f(d(p_h^k, q_j(1)) + D_h + E_j) >= C s_j(1)

so the first slot is safe even if the others deviate from UAV i's plan within the grid.
Later slots are replanned anyway. The two constraints are specs of the shared checker
(:mod:`covert_nmpc.model.specs.first_step`), so every backend is judged by them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from covert_nmpc.model.channel import snr
from covert_nmpc.model.control_grid import ControlGrid
from covert_nmpc.model.kinematics import step

if TYPE_CHECKING:
    from covert_nmpc.model.instance import PlanningInstance


def reachable_first_positions(instance: PlanningInstance) -> np.ndarray:
    """Positions ``(N, K, 3)`` of every UAV after one slot, for each grid command."""
    p = instance.params
    commands = ControlGrid(p).commands
    return step(instance.uav_states[:, None, :], commands[None, :, :], p.tau, p.g)[..., :3]


def others_worst_snr(instance: PlanningInstance, reachable: np.ndarray | None = None) -> np.ndarray:
    """``(M,)``: the other UAVs' smallest possible robust SNR contribution to each node at l = 1."""
    reachable = reachable_first_positions(instance) if reachable is None else reachable
    i = instance.planner
    node = instance.node_trajectories[:, 1, :]  # (M, 3)
    d = np.linalg.norm(reachable[:, :, None, :] - node[None, None, :, :], axis=-1)  # (N, K, M)
    extra = instance.uav_margins[:, None, None] + instance.node_margins_ahead()[None, None, :, 1]
    worst = np.min(snr(d + extra, instance.params), axis=1)  # (N, M)
    others = np.ones(instance.n_uavs, dtype=bool)
    others[i] = False
    return np.sum(worst[others], axis=0)


def first_step_collision_margins(instance: PlanningInstance, own_position: np.ndarray, reachable: np.ndarray | None = None) -> np.ndarray:
    """Margins ``(..., (N-1) K)`` in metres of the first-step collision constraint for the
    planner's position after slot 1, ``own_position (..., 3)``: the others in index
    order, their commands in grid order."""
    p = instance.params
    i = instance.planner
    reachable = reachable_first_positions(instance) if reachable is None else reachable
    others = [h for h in range(instance.n_uavs) if h != i]
    own = np.asarray(own_position, dtype=float)
    if not others:
        return np.zeros(own.shape[:-1] + (0,))
    pts = reachable[others]  # (N-1, K, 3)
    sep = np.linalg.norm(own[..., None, None, :] - pts, axis=-1)  # (..., N-1, K)
    need = p.S0 + instance.uav_margins[others][:, None]
    return (sep - need).reshape(own.shape[:-1] + (pts.shape[0] * pts.shape[1],))


def first_step_snr_margins(instance: PlanningInstance, own_position: np.ndarray, reachable: np.ndarray | None = None) -> np.ndarray:
    """Margins ``(..., M)`` in dB of the first-step SNR constraint for the planner's
    position after slot 1, ``own_position (..., 3)`` (+inf for silent nodes)."""
    p = instance.params
    own = np.asarray(own_position, dtype=float)
    node = instance.node_trajectories[:, 1, :]
    d_own = np.linalg.norm(own[..., None, :] - node, axis=-1)  # (..., M)
    F = snr(d_own + instance.node_margins_ahead()[:, 1], p) + others_worst_snr(instance, reachable)
    with np.errstate(divide="ignore"):
        snr_db = 10.0 * np.log10(F) - p.C_db
    return np.where(instance.transmitting[:, 1] > 0, snr_db, np.inf)


def first_step_margins(
    instance: PlanningInstance, own_position: np.ndarray, reachable: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Both first-step margins for ``own_position (..., 3)``: collision ``(..., (N-1) K)``
    (m) and SNR ``(..., M)`` (dB)."""
    reachable = reachable_first_positions(instance) if reachable is None else reachable
    return first_step_collision_margins(instance, own_position, reachable), first_step_snr_margins(instance, own_position, reachable)


def safe_first_commands(instance: PlanningInstance, tol: float = 1e-9) -> np.ndarray:
    """``(K,)`` mask of the planner's own first commands that are first-step safe."""
    reachable = reachable_first_positions(instance)
    collision, snr_db = first_step_margins(instance, reachable[instance.planner], reachable)
    return np.all(collision >= -tol, axis=-1) & np.all(snr_db >= -tol, axis=-1)
