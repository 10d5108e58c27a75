"""Plain enumeration of every combination (S3): the reference for the exact search.

All (K^L)^N combinations are visited in the order of docs/model.md section 6 (UAV 0's
sequence code most significant), in vectorised chunks. Each UAV's K^L tracks come
from the shared :func:`~covert_nmpc.model.rollout` of every sequence (not from the
tree growth of :mod:`tree_search.candidates`), and every constraint is checked for
every combination: altitude (17), flight path, average distance (20), collision
(19), SNR (18), and first-step safety when the instance asks for it. J and F are summed over UAVs in the order h = 0..N-1, the same sums
as the branch and bound, so both report the same J bit for bit; the first
combination of largest J wins.

Direct library use (:func:`enumerate_all`) raises :class:`TooManyCombinations`, a
``ValueError`` naming the number of combinations, above ``max_combinations``; the
``tree-brute`` backend turns that into status ``failed`` with the same message.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from covert_nmpc.model import FEASIBILITY_TOL, ControlGrid, PlanningInstance, rollout, uav_objective
from covert_nmpc.model.constraints import altitude_margin, avg_distance_margin, collision_margin, flight_path_margin, pair_list, snr_floor, snr_terms
from covert_nmpc.model.disguise import track_distances
from covert_nmpc.model.first_step import safe_first_commands
from tree_search.candidates import active_columns, active_pairs
from tree_search.exact import SearchOutcome


class TooManyCombinations(ValueError):
    """Full enumeration was refused: more combinations than allowed."""

    def __init__(self, count: int, limit: int) -> None:
        self.count = count
        self.limit = limit
        super().__init__(f"full enumeration refused: {count:.4g} combinations ({count}) exceed max_combinations = {limit}")


@dataclass(frozen=True)
class _Tables:
    """Every sequence of every UAV: per-UAV feasibility, share, positions, SNR terms."""

    feasible: np.ndarray  # (N, T) bool
    shares: np.ndarray  # (N, T), -inf where infeasible
    positions: np.ndarray  # (N, T, L, 3) at l = 1..L
    snr: np.ndarray  # (N, T, Q)


def _tables(instance: PlanningInstance, grid: ControlGrid, tol: float) -> _Tables:
    p = instance.params
    controls = grid.controls(grid.sequences())  # (T, L, 3)
    active = active_pairs(instance)
    feasible, shares, positions, snr = [], [], [], []
    for h in range(instance.n_uavs):
        tracks = rollout(instance.uav_states[h], controls, p.tau, p.g)  # (T, L+1, 5)
        future = tracks[:, 1:]
        ok = np.all(altitude_margin(future[..., 2], instance, h) >= -tol, axis=-1)
        fp = flight_path_margin(future[..., 3], instance)
        if fp is not None:
            ok &= np.all(fp >= -tol, axis=-1)
        if instance.first_step_safe and h == instance.planner:
            ok &= safe_first_commands(instance, tol)[grid.sequences()[:, 0]]
        d_future = track_distances(tracks, instance.node_trajectories)[..., 1:]
        ok &= np.all(avg_distance_margin(d_future, instance, h) >= -tol, axis=-1)
        share = np.full(ok.shape, -np.inf)
        share[ok] = uav_objective(tracks[ok], instance.node_trajectories, p, float(instance.objective_weights[h]))
        feasible.append(ok)
        shares.append(share)
        positions.append(future[..., :3])
        snr.append(active_columns(snr_terms(d_future, instance, h), active))
    return _Tables(np.array(feasible), np.array(shares), np.array(positions), np.array(snr))


def combination_count(instance: PlanningInstance) -> int:
    """(K^L)^N, the number of combinations full enumeration visits."""
    return (ControlGrid(instance.params).size ** instance.L) ** instance.n_uavs


def enumerate_all(
    instance: PlanningInstance,
    max_combinations: int = 5_000_000,
    chunk_size: int = 1 << 16,
    tol: float = FEASIBILITY_TOL,
    timings: dict[str, float] | None = None,
) -> SearchOutcome:
    """Best combination over all (K^L)^N by plain enumeration (``nodes`` = 0, ``leaves`` = all).

    Raises :class:`TooManyCombinations` when (K^L)^N exceeds ``max_combinations``.
    ``timings``, if given, receives ``tables_s`` (the per-UAV tables) and
    ``enumeration_s`` (the joint enumeration, S3).
    """
    count = combination_count(instance)
    if count > max_combinations:
        raise TooManyCombinations(count, max_combinations)
    started = time.perf_counter()
    grid = ControlGrid(instance.params)
    tab = _tables(instance, grid, tol)
    tabled = time.perf_counter()
    n = instance.n_uavs
    T = grid.size**instance.L
    floor = snr_floor(instance, tol)
    pairs = pair_list(n)
    powers = T ** np.arange(n - 1, -1, -1, dtype=np.int64)
    # (19) for every pair of sequences of every pair of UAVs: (T, T) tables
    clear = [
        np.all(collision_margin(tab.positions[h][:, None], tab.positions[g][None, :], instance, h, g) >= -tol, axis=-1)
        for h, g in pairs
    ]
    best_J, best_codes = -math.inf, None
    for start in range(0, count, chunk_size):
        r = np.arange(start, min(start + chunk_size, count), dtype=np.int64)
        codes = (r[:, None] // powers) % T  # (B, N)
        ok = np.ones(r.shape, dtype=bool)
        for h in range(n):
            ok &= tab.feasible[h, codes[:, h]]
        codes = codes[ok]  # the remaining checks only where the per-UAV ones hold
        J = tab.shares[0, codes[:, 0]]
        F = tab.snr[0, codes[:, 0]]
        for h in range(1, n):
            J = J + tab.shares[h, codes[:, h]]
            F = F + tab.snr[h, codes[:, h]]
        ok = np.all(F >= floor, axis=-1)
        for (h, g), table in zip(pairs, clear):
            ok &= table[codes[:, h], codes[:, g]]
        if not ok.any():
            continue
        J = np.where(ok, J, -np.inf)
        k = int(np.argmax(J))  # first of the largest: the tie rule
        if J[k] > best_J:
            best_J, best_codes = float(J[k]), codes[k].copy()
    if timings is not None:
        timings.update(tables_s=tabled - started, enumeration_s=time.perf_counter() - tabled)
    return SearchOutcome(best_codes, best_J, True, 0, count)
