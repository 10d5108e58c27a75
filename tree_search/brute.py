"""Plain enumeration of every combination (S3): the reference for the exact search.

All (K^L)^N combinations are visited in the order of docs/model.md section 6 (UAV 0's
sequence code most significant), in vectorised chunks. Each UAV's K^L tracks come
from the shared :func:`~covert_nmpc.model.rollout` of every sequence (not from the
tree growth of :mod:`tree_search.candidates`), and every registered constraint
(:mod:`covert_nmpc.model.specs`) is checked for every combination: the per-UAV ones
(altitude (17), flight path, average distance (20), first-step safety when the instance
asks for it) on each UAV's sequences, the pair ones (collision (19)) by the direct
margin on every pair of sequences, the sum ones (SNR (18)) on every combination. J and
the sums are summed over UAVs in the order h = 0..N-1, the same sums as the branch and
bound, so both report the same J bit for bit; the first combination of largest J wins.

Direct library use (:func:`enumerate_all`) raises :class:`TooManyCombinations`, a
``ValueError`` naming the number of combinations, above ``max_combinations``; the
``tree-brute`` backend turns that into status ``failed`` with the same message.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from covert_nmpc.model import FEASIBILITY_TOL, ControlGrid, PlanningInstance, rollout
from covert_nmpc.model.disguise import track_distances
from covert_nmpc.model.specs import Leaves, active_constraints, pair_constraints, pair_list
from covert_nmpc.model.specs.registry import objective_shares
from tree_search.candidates import leaf_mask, sum_columns, vertex_mask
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
    snr: np.ndarray  # (N, T, Q): the terms of every sum constraint on its columns
    floor: np.ndarray  # (Q,)


def _tables(instance: PlanningInstance, grid: ControlGrid, tol: float) -> _Tables:
    p = instance.params
    controls = grid.controls(grid.sequences())  # (T, L, 3)
    specs = active_constraints(instance)
    feasible, shares, positions, snr = [], [], [], []
    for h in range(instance.n_uavs):
        tracks = rollout(instance.uav_states[h], controls, p.tau, p.g)  # (T, L+1, 5)
        future = tracks[:, 1:]
        owner = np.full(tracks.shape[0], h)
        ok = np.ones(tracks.shape[0], dtype=bool)
        for l in range(1, p.L + 1):  # the constraints on single states, at every instant
            ok &= vertex_mask(specs, tracks[:, l], owner, l, instance, tol)
        d_future = track_distances(tracks, instance.node_trajectories)[..., 1:]
        leaves = Leaves(future[..., :3], d_future, h)
        ok &= leaf_mask(specs, leaves, instance, tol)
        sums = sum_columns(specs, leaves, instance, tol)
        share = np.full(ok.shape, -np.inf)
        share[ok] = objective_shares(instance, tracks[ok], controls[ok], h)
        feasible.append(ok)
        shares.append(share)
        positions.append(future[..., :3])
        snr.append(np.concatenate([terms for _, terms, _ in sums], axis=1))
    floor = np.concatenate([np.full(columns.shape[0], floor) for columns, _, floor in sums])
    return _Tables(np.array(feasible), np.array(shares), np.array(positions), np.array(snr), floor)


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
    floor = tab.floor
    pairs = pair_list(n)
    powers = T ** np.arange(n - 1, -1, -1, dtype=np.int64)
    # the pair constraints (19) for every pair of sequences of every pair of UAVs, by their
    # direct margins: (T, T) tables
    pair_specs = pair_constraints(active_constraints(instance))
    clear = []
    for h, g in pairs:
        table = np.ones((T, T), dtype=bool)
        for spec in pair_specs:
            table &= np.all(spec.pair_margins(tab.positions[h][:, None], tab.positions[g][None, :], instance, h, g) >= -tol, axis=-1)
        clear.append(table)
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
