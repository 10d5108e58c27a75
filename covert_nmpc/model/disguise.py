"""Disguise metric (10) and the discretised objective (13).

    gamma_ij(l) = atan2(q_y - y_i, q_x - x_i)                 horizontal bearing
    g_ij(l)     = kappa * |wrap(gamma_ij(l) - gamma_ij(l-1))| + |d_ij(l) - d_ij(l-1)|
    J           = sum_h w_h sum_j sum_{l=1..L} lambda^l g_hj(l)        (13)

with w_h = 1 / S_h by default and bearing differences wrapped to (-pi, pi], so a
bearing that crosses +-pi does not count as a 2 pi jump.
"""

from __future__ import annotations

import numpy as np



def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    wrapped = np.mod(np.asarray(angle, dtype=float) + np.pi, 2 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def _relative(uav_track: np.ndarray, node_track: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Components q - p of the UAV-to-node vectors, each ``(..., M, T)``."""
    u = np.asarray(uav_track)
    q = np.asarray(node_track)
    return (
        q[..., 0] - u[..., None, :, 0],
        q[..., 1] - u[..., None, :, 1],
        q[..., 2] - u[..., None, :, 2],
    )


def bearings(uav_track: np.ndarray, node_track: np.ndarray) -> np.ndarray:
    """Bearings gamma from UAVs to nodes over time.

    ``uav_track (..., T, 3+)`` (positions first) and ``node_track (M, T, 3)`` give
    ``(..., M, T)``.
    """
    dx, dy, _ = _relative(uav_track, node_track)
    return np.arctan2(dy, dx)


def track_distances(uav_track: np.ndarray, node_track: np.ndarray) -> np.ndarray:
    """3-D UAV-node distances over time: ``(..., T, 3+)`` x ``(M, T, 3)`` -> ``(..., M, T)``."""
    dx, dy, dz = _relative(uav_track, node_track)
    return np.sqrt(dx * dx + dy * dy + dz * dz)


def geometry(uav_track: np.ndarray, node_track: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bearings and distances together (one pass over the relative vectors): each ``(..., M, T)``."""
    dx, dy, dz = _relative(uav_track, node_track)
    return np.arctan2(dy, dx), np.sqrt(dx * dx + dy * dy + dz * dz)


def slot_disguise(gamma_prev: np.ndarray, d_prev: np.ndarray, gamma: np.ndarray, d: np.ndarray, kappa: float) -> np.ndarray:
    """g of (10) for one slot from the bearings and distances at its two ends (elementwise)."""
    return kappa * np.abs(wrap_angle(gamma - gamma_prev)) + np.abs(d - d_prev)


def disguise_terms(uav_track: np.ndarray, node_track: np.ndarray, kappa: float) -> np.ndarray:
    """Per-slot disguise g_hj(l), l = 1..T-1, of (10)/(13): shape ``(..., M, T-1)``."""
    gamma, d = geometry(uav_track, node_track)
    return slot_disguise(gamma[..., :-1], d[..., :-1], gamma[..., 1:], d[..., 1:], kappa)


def slot_share(g: np.ndarray, fade: float) -> np.ndarray:
    """One slot's unweighted part of (13): sum_j lambda^l g_j for ``g (..., M)``.

    The sum runs over the nodes in order j = 0..M-1; the slots are added in order
    l = 1..L by :func:`covert_nmpc.model.specs.objective.extend`, for the scorer and the
    tree search alike (the disguise term, :mod:`covert_nmpc.model.specs.disguise_term`).
    """
    if g.shape[-1] == 0:
        return np.zeros(g.shape[:-1])
    total = fade * g[..., 0]
    for j in range(1, g.shape[-1]):
        total = total + fade * g[..., j]
    return total
