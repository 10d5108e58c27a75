"""First-step safety: UAV i's own first command safe whatever the others do.

In the decentralised loop UAV h may fly another first command than UAV i planned for
it (docs/model.md sections 7 and 10). With ``first_step_safe`` set on an instance (a
:class:`FirstStepMode`), the planner's own position after the first slot must satisfy,
against what each other UAV h might reach in that slot:

    collision   ||p_i(1) - p_h^k|| >= S_0 + D_h + r_h                    for every h != i, k
    SNR         f(d_ij(1) + E_j) + sum_{h != i} min_k f(d(p_h^k, q_j(1)) + D_h + r_h + E_j) >= C s_j(1)

* ``grid``: p_h^k are h's K positions after each grid command (14) from its estimated
  state, r_h = 0: safe against the others' grid commands;
* ``reachable``: one point per other UAV, the centre c_h of a ball of radius r_h that
  contains every position h can reach in one slot with any command of the NMPC box
  (:func:`reachable_ball`): safe against every admissible command, continuous ones
  included, and (with D_h) wherever h truly is within the planner's error bound.

Later slots are replanned anyway. The two constraints are specs of the shared checker
(:mod:`covert_nmpc.model.specs.first_step`), so every backend is judged by them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from covert_nmpc.model.channel import snr
from covert_nmpc.model.control_grid import ControlGrid
from covert_nmpc.model.formulation import FirstStepMode
from covert_nmpc.model.kinematics import step

if TYPE_CHECKING:
    from covert_nmpc.model.instance import PlanningInstance
    from covert_nmpc.model.params import ModelParams


def _integral_cos(beta: float, tau: float) -> tuple[float, float]:
    """Over t in [0, tau], with a(t) = min(beta t, pi): (int cos(a) where cos(a) >= 0, int cos(a) where < 0)."""
    if beta <= 0.0:
        return tau, 0.0
    t_half = min(tau, np.pi / 2 / beta)  # cos(beta t) >= 0 up to here
    positive = np.sin(beta * t_half) / beta
    t_pi = min(tau, np.pi / beta)
    negative = (np.sin(beta * t_pi) - np.sin(beta * t_half)) / beta - (tau - t_pi)  # a = pi beyond t_pi
    return float(positive), float(negative)


def _integral_sin(beta: float, tau: float) -> float:
    """int_0^tau sin(min(beta t, pi/2)) dt."""
    if beta <= 0.0:
        return 0.0
    t_half = min(tau, np.pi / 2 / beta)
    return float((1.0 - np.cos(beta * t_half)) / beta + (tau - t_half))


def reachable_ball(params: ModelParams) -> tuple[float, float]:
    """``(a, r)``: over one slot, every command of the NMPC box (v in [V_max/n_v, V_max],
    abs(mu) <= U_max, abs(phi) <= Phi_max) moves a UAV by a displacement within r of
    a e0, e0 its direction of flight at the slot's start (a sound outer approximation).

    The direction e(t) = (cos theta cos psi, cos theta sin psi, sin theta) turns at
    |e'| = sqrt(mu^2 + cos^2(theta) psi'^2) <= beta = sqrt(U_max^2 + omega_max^2), with
    omega_max = g tan(Phi_max) / v_min, so the angle between e(t) and e0 is at most
    alpha(t) = min(beta t, pi). The displacement's component along e0 is
    int v cos(angle) dt, between A_lo = v_min int cos(alpha)^+ - V_max int cos(alpha)^-
    and A_hi = V_max tau; across e0 it is at most P = V_max int sin(min(alpha, pi/2)) dt.
    The ball centred at a = (A_lo + A_hi)/2 of radius r = sqrt(((A_hi - A_lo)/2)^2 + P^2)
    contains that cylinder. (theta_max only shrinks the set: it is not used.)"""
    p = params
    v_min = p.V_max / p.n_v
    omega = p.g * np.tan(p.Phi_max) / v_min
    beta = float(np.hypot(p.U_max, omega))
    positive, negative = _integral_cos(beta, p.tau)
    lo = v_min * positive + p.V_max * negative
    hi = p.V_max * p.tau
    across = p.V_max * _integral_sin(beta, p.tau)
    return (lo + hi) / 2.0, float(np.hypot((hi - lo) / 2.0, across))


def _direction(states: np.ndarray) -> np.ndarray:
    theta, psi = states[..., 3], states[..., 4]
    return np.stack([np.cos(theta) * np.cos(psi), np.cos(theta) * np.sin(psi), np.sin(theta)], axis=-1)


def first_step_obstacles(instance: PlanningInstance) -> tuple[np.ndarray, np.ndarray]:
    """What each UAV might reach in one slot: points ``(N, P, 3)`` and a radius
    ``(N,)`` around them (grid: its K grid positions, radius 0; reachable: the centre of
    :func:`reachable_ball` from its estimated state, its radius)."""
    if instance.first_step_safe is FirstStepMode.REACHABLE:
        a, r = reachable_ball(instance.params)
        states = instance.uav_states
        centres = states[:, :3] + a * _direction(states)
        return centres[:, None, :], np.full(instance.n_uavs, r)
    return reachable_first_positions(instance), np.zeros(instance.n_uavs)


def reachable_first_positions(instance: PlanningInstance) -> np.ndarray:
    """Positions ``(N, K, 3)`` of every UAV after one slot, for each grid command."""
    p = instance.params
    commands = ControlGrid(p).commands
    return step(instance.uav_states[:, None, :], commands[None, :, :], p.tau, p.g)[..., :3]


def others_worst_snr(instance: PlanningInstance, obstacles: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """``(M,)``: the other UAVs' smallest possible robust SNR contribution to each node at l = 1."""
    reachable, radius = first_step_obstacles(instance) if obstacles is None else obstacles
    i = instance.planner
    node = instance.node_trajectories[:, 1, :]  # (M, 3)
    d = np.linalg.norm(reachable[:, :, None, :] - node[None, None, :, :], axis=-1)  # (N, P, M)
    extra = (instance.uav_margins + radius)[:, None, None] + instance.node_margins_ahead()[None, None, :, 1]
    worst = np.min(snr(d + extra, instance.params), axis=1)  # (N, M)
    others = np.ones(instance.n_uavs, dtype=bool)
    others[i] = False
    return np.sum(worst[others], axis=0)


def first_step_collision_margins(instance: PlanningInstance, own_position: np.ndarray, obstacles: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Margins ``(..., (N-1) P)`` in metres of the first-step collision constraint for the
    planner's position after slot 1, ``own_position (..., 3)``: the others in index
    order, their points (:func:`first_step_obstacles`) in order."""
    p = instance.params
    i = instance.planner
    reachable, radius = first_step_obstacles(instance) if obstacles is None else obstacles
    others = [h for h in range(instance.n_uavs) if h != i]
    own = np.asarray(own_position, dtype=float)
    if not others:
        return np.zeros(own.shape[:-1] + (0,))
    pts = reachable[others]  # (N-1, K, 3)
    sep = np.linalg.norm(own[..., None, None, :] - pts, axis=-1)  # (..., N-1, K)
    need = p.S0 + (instance.uav_margins + radius)[others][:, None]
    return (sep - need).reshape(own.shape[:-1] + (pts.shape[0] * pts.shape[1],))


def first_step_snr_margins(instance: PlanningInstance, own_position: np.ndarray, obstacles: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Margins ``(..., M)`` in dB of the first-step SNR constraint for the planner's
    position after slot 1, ``own_position (..., 3)`` (+inf for silent nodes)."""
    p = instance.params
    own = np.asarray(own_position, dtype=float)
    node = instance.node_trajectories[:, 1, :]
    d_own = np.linalg.norm(own[..., None, :] - node, axis=-1)  # (..., M)
    F = snr(d_own + instance.node_margins_ahead()[:, 1], p) + others_worst_snr(instance, obstacles)
    with np.errstate(divide="ignore"):
        snr_db = 10.0 * np.log10(F) - p.C_db
    return np.where(instance.transmitting[:, 1] > 0, snr_db, np.inf)


def first_step_margins(
    instance: PlanningInstance, own_position: np.ndarray, obstacles: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Both first-step margins for ``own_position (..., 3)``: collision ``(..., (N-1) P)``
    (m) and SNR ``(..., M)`` (dB)."""
    obstacles = first_step_obstacles(instance) if obstacles is None else obstacles
    return first_step_collision_margins(instance, own_position, obstacles), first_step_snr_margins(instance, own_position, obstacles)


def safe_first_commands(instance: PlanningInstance, tol: float = 1e-9) -> np.ndarray:
    """``(K,)`` mask of the planner's own grid first commands that are first-step safe."""
    own = reachable_first_positions(instance)[instance.planner]
    collision, snr_db = first_step_margins(instance, own)
    return np.all(collision >= -tol, axis=-1) & np.all(snr_db >= -tol, axis=-1)
