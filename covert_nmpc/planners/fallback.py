"""The shared fallback rule for steps with no feasible plan (docs/model.md section 7).

**[choice]** The fallback is the joint grid plan of least total constraint violation
(weighted by :class:`~covert_nmpc.model.ViolationWeights`), found by block coordinate
descent: starting from a given plan (the backend's best guess, or the tail of the
previous plan) projected on the grid, each UAV in turn takes the sequence that
minimises the total violation with the others fixed, until a full round changes
nothing. Ties go to the larger exact J, then to the first sequence in the order of
docs/model.md section 6. It is deterministic, so equal information gives every UAV the
same fallback; when a feasible plan turns up on the way, it is returned.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance, PlanScore, ViolationWeights, constraint_margins, score_plan
from covert_nmpc.model.plan import objective_shares
from covert_nmpc.model.kinematics import rollout

#: Enumerate all K^L sequences per UAV up to this many; beyond, use a reduced set.
MAX_FALLBACK_SEQUENCES = 4096
MAX_ROUNDS = 4


def _candidate_sequences(grid: ControlGrid, L: int) -> np.ndarray:
    if grid.size**L <= MAX_FALLBACK_SEQUENCES:
        return grid.sequences(L)
    # "k1, then k2 held": K^2 sequences that still cover every first command
    k1, k2 = np.meshgrid(np.arange(grid.size), np.arange(grid.size), indexing="ij")
    seq = np.repeat(k2.reshape(-1, 1), L, axis=1)
    seq[:, 0] = k1.reshape(-1)
    return seq


def fallback_plan(
    instance: PlanningInstance,
    start_controls: np.ndarray | None = None,
    weights: ViolationWeights = ViolationWeights(),
) -> tuple[np.ndarray, np.ndarray, PlanScore]:
    """Least-violation joint grid plan. Returns (controls, sequences, score)."""
    p = instance.params
    grid = ControlGrid(p)
    L = p.L
    cands = _candidate_sequences(grid, L)  # (C, L)
    cand_controls = grid.controls(cands)  # (C, L, 3)
    # per-UAV candidate tracks, computed once
    tracks = np.stack([rollout(instance.uav_states[h], cand_controls, p.tau, p.g) for h in range(instance.n_uavs)])  # (N, C, L+1, 5)

    if start_controls is not None:
        start_idx = grid.project(np.asarray(start_controls))  # (N, L)
    else:
        straight = grid.index(p.n_v, 0, 0)
        start_idx = np.full((instance.n_uavs, L), straight)
    codes = grid.encode(start_idx)
    if grid.size**L <= MAX_FALLBACK_SEQUENCES:
        choice = codes.astype(np.int64)
    else:  # nearest reduced candidate: match the first two commands
        choice = np.array([np.argmin(np.sum(cands != start_idx[h], axis=1)) for h in range(instance.n_uavs)])

    def evaluate(h: int) -> tuple[np.ndarray, np.ndarray]:
        joint = np.repeat(tracks[np.arange(instance.n_uavs), choice][None], len(cands), axis=0)  # (C, N, L+1, 5)
        joint[:, h] = tracks[h]
        margins = constraint_margins(joint, instance)
        violation = margins.total_violation(weights)
        J = np.sum(objective_shares(instance, joint), axis=-1)
        return violation, J

    for _ in range(MAX_ROUNDS):
        changed = False
        for h in range(instance.n_uavs):
            violation, J = evaluate(h)
            pick = np.lexsort((np.arange(len(cands)), -J, violation))[0]
            current = choice[h]
            better = violation[pick] < violation[current] - 1e-12 or (
                violation[pick] <= violation[current] + 1e-12 and J[pick] > J[current] + 1e-12
            )
            if better:
                choice[h] = pick
                changed = True
        if not changed:
            break
    sequences = cands[choice]
    controls = grid.controls(sequences)
    return controls, sequences, score_plan(instance, controls)
