"""Free-space channel and surveillance, eqs. (3)-(7).

    d_ij   = ||p_i - q_j||                      (3)
    SNR_ij = P * P0 / (sigma0^2 * d_ij^a)       (4)-(5)
    F_j    = sum_i SNR_ij                       (6), maximum-ratio combining
    F_j(t) >= C * s_j(t)                        (7) with the schedule of Remark II.1
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.params import ModelParams


def distances(uav_positions: np.ndarray, node_positions: np.ndarray) -> np.ndarray:
    """Pairwise 3-D distances (3).

    ``uav_positions (..., N, 3)`` and ``node_positions (..., M, 3)`` give ``(..., N, M)``.
    """
    diff = np.asarray(uav_positions)[..., :, None, :] - np.asarray(node_positions)[..., None, :, :]
    return np.sqrt(np.sum(diff * diff, axis=-1))


def snr(d: np.ndarray, params: ModelParams) -> np.ndarray:
    """Linear SNR at distance ``d`` (4)-(5); this is f(d) of (18)."""
    return params.link_gain / np.asarray(d, dtype=float) ** params.a


def combined_snr(d: np.ndarray, params: ModelParams, uav_axis: int = -2) -> np.ndarray:
    """Combined SNR (6): the sum over UAVs of the per-UAV SNRs.

    ``d`` holds UAV-node distances with the UAV index on ``uav_axis``.
    """
    return np.sum(snr(d, params), axis=uav_axis)


def range_for_threshold(n_uavs: int, params: ModelParams) -> float:
    """Largest common distance at which ``n_uavs`` UAVs together reach C.

    Solves n * G / d^a = C for d, with G the link gain. One UAV alone: n = 1.
    """
    return float((n_uavs * params.link_gain / params.C) ** (1.0 / params.a))


def snr_casadi(d, link_gain, a):
    """f(d) = link_gain / d^a of (4)-(5) for CasADi expressions (the NMPC's form).

    ``link_gain`` = P P0 / sigma0^2 and ``a`` may be CasADi symbols, so an NLP keeps
    them as parameters; :func:`snr` is the numpy form of the same equation.
    """
    return link_gain / d**a
