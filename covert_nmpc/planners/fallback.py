"""The shared fallback rule for steps with no feasible plan (docs/model.md section 7).

**[choice]** The fallback is the joint grid plan that is best *lexicographically* over
the constraint layers (:class:`~covert_nmpc.model.specs.Layer`): least violation of the
safety layer (altitude band, theta envelope, collision, no-fly zones), then of
surveillance (7), then of the average distance (12), then the largest exact J, then the
first sequence in the order of docs/model.md section 6
(:func:`~covert_nmpc.model.constraints.lexicographic_best`). Inside a layer the amounts
are added with the per-unit :class:`~covert_nmpc.model.ViolationWeights`; a layer's
violation never trades against another's. The plan is found by block coordinate
descent: starting from a given plan (the backend's best guess, or the tail of the
previous plan) projected on the grid, each UAV in turn takes the best sequence with the
others fixed, until a full round changes nothing. It is deterministic, so equal
information gives every UAV the same fallback; when a feasible plan turns up on the
way, it is returned.

The candidate sequences of each UAV, by grid size (the rule must stay cheap: it runs
when a backend failed, possibly for lack of memory):

* all K^L sequences when there are at most :data:`MAX_FALLBACK_SEQUENCES`;
* else "k1, then k2 held" (K^2 sequences that cover every first command) when K^2 is
  at most :data:`MAX_REDUCED_SEQUENCES`;
* else "k1, then k2 held" over an evenly spaced subset of the grid's commands, plus
  every UAV's start sequence (so the start plan, for example the previous plan's tail,
  is always a candidate).

Candidates are evaluated in chunks of at most
:data:`~covert_nmpc.planners.budget.FALLBACK_CHUNK_BYTES`, so the rule's memory does not
grow with the number of candidates (:func:`fallback_estimate`).
"""

from __future__ import annotations

import math

import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance, PlanScore, ViolationWeights, constraint_margins, score_plan
from covert_nmpc.model.constraints import lexicographic_best, lexicographically_better
from covert_nmpc.model.specs import Layer
from covert_nmpc.model.plan import objective_shares
from covert_nmpc.model.kinematics import rollout
from covert_nmpc.planners.budget import ProblemSize, WorkEstimate, plan_score_bytes, score_chunk

#: Enumerate all K^L sequences per UAV up to this many; beyond, use a reduced set.
MAX_FALLBACK_SEQUENCES = 4096
#: Largest reduced set "k1, then k2 held" (K^2 sequences); beyond, a subset of the commands.
MAX_REDUCED_SEQUENCES = 16384
MAX_ROUNDS = 4


def candidate_count(size: ProblemSize) -> int:
    """Candidate sequences per UAV of the fallback rule for a problem of ``size``."""
    K, L = size.K, size.L
    if K**L <= MAX_FALLBACK_SEQUENCES:
        return K**L
    if K * K <= MAX_REDUCED_SEQUENCES:
        return K * K
    return _subset_size(K) ** 2 + size.n_uavs


def _subset_size(K: int) -> int:
    return min(K, math.isqrt(MAX_FALLBACK_SEQUENCES))


def _held(first: np.ndarray, then: np.ndarray, L: int) -> np.ndarray:
    """Sequences "k1, then k2 held" for every (k1, k2) of ``first`` x ``then``."""
    k1, k2 = np.meshgrid(first, then, indexing="ij")
    seq = np.repeat(k2.reshape(-1, 1), L, axis=1)
    seq[:, 0] = k1.reshape(-1)
    return seq


def _candidate_sequences(grid: ControlGrid, L: int, start_idx: np.ndarray) -> np.ndarray:
    K = grid.size
    if K**L <= MAX_FALLBACK_SEQUENCES:
        return grid.sequences(L)
    if K * K <= MAX_REDUCED_SEQUENCES:  # "k1, then k2 held": K^2 sequences that still cover every first command
        return _held(np.arange(K), np.arange(K), L)
    subset = np.unique(np.linspace(0, K - 1, _subset_size(K)).round().astype(np.int64))
    return np.concatenate([_held(subset, subset, L), start_idx])


def fallback_estimate(size: ProblemSize) -> tuple[int, float]:
    """Peak memory (bytes) and operations of :func:`fallback_plan` for ``size``."""
    n, L = size.n_uavs, size.L
    count = candidate_count(size)
    tracks = 8 * n * count * ((L + 1) * 5 + L * 3 + L)  # tracks, candidate controls and sequences
    project = 8 * 3 * L * size.K * 4  # projecting one UAV's start onto the grid
    work = min(count, score_chunk(size)) * plan_score_bytes(size)
    operations = MAX_ROUNDS * n * count * plan_score_bytes(size) / 8
    return tracks + project + work, operations


def fallback_work(size: ProblemSize) -> WorkEstimate:
    """The fallback rule's estimate as a :class:`WorkEstimate` (for the backends that
    use it and the feasibility check)."""
    memory, operations = fallback_estimate(size)
    return WorkEstimate("fallback", size, memory, operations, f"{candidate_count(size)} candidate sequences per UAV")


def fallback_plan(
    instance: PlanningInstance,
    start_controls: np.ndarray | None = None,
    weights: ViolationWeights = ViolationWeights(),
) -> tuple[np.ndarray, np.ndarray, PlanScore]:
    """The joint grid plan best by the layered (lexicographic) rule. Returns (controls,
    sequences, score)."""
    p = instance.params
    grid = ControlGrid(p)
    L = p.L
    n = instance.n_uavs
    if start_controls is not None:
        start_idx = np.stack([grid.project(c) for c in np.asarray(start_controls)])  # (N, L), one UAV at a time
    else:
        straight = grid.index(p.n_v, 0, 0)
        start_idx = np.full((n, L), straight)
    cands = _candidate_sequences(grid, L, start_idx)  # (C, L)
    cand_controls = grid.controls(cands)  # (C, L, 3)
    # per-UAV candidate tracks, computed once
    tracks = np.stack([rollout(instance.uav_states[h], cand_controls, p.tau, p.g) for h in range(n)])  # (N, C, L+1, 5)

    if grid.size**L <= MAX_FALLBACK_SEQUENCES:
        choice = grid.encode(start_idx).astype(np.int64)
    elif grid.size**2 <= MAX_REDUCED_SEQUENCES:  # nearest reduced candidate: match the first two commands
        choice = np.array([np.argmin(np.sum(cands != start_idx[h], axis=1)) for h in range(n)])
    else:  # the start sequences close the candidate list
        choice = len(cands) - n + np.arange(n)
    chunk = score_chunk(ProblemSize.of_instance(instance))

    def evaluate(h: int) -> tuple[np.ndarray, np.ndarray]:
        fixed = tracks[np.arange(n), choice][None]  # (1, N, L+1, 5)
        fixed_controls = cand_controls[choice][None]  # (1, N, L, 3)
        violation, J = [], []
        for lo in range(0, len(cands), chunk):
            rows = tracks[h, lo : lo + chunk]
            joint = np.repeat(fixed, rows.shape[0], axis=0)  # (B, N, L+1, 5)
            joint[:, h] = rows
            joint_controls = np.repeat(fixed_controls, rows.shape[0], axis=0)  # (B, N, L, 3)
            joint_controls[:, h] = cand_controls[lo : lo + chunk]
            margins = constraint_margins(joint, instance)
            violation.append(np.broadcast_to(margins.layer_violations(weights), rows.shape[:1] + (len(Layer),)))
            J.append(np.sum(objective_shares(instance, joint, joint_controls), axis=-1))
        return np.concatenate(violation), np.concatenate(J)

    for _ in range(MAX_ROUNDS):
        changed = False
        for h in range(n):
            violation, J = evaluate(h)
            pick = lexicographic_best(violation, J)
            current = choice[h]
            if lexicographically_better(violation[pick], J[pick], violation[current], J[current]):
                choice[h] = pick
                changed = True
        if not changed:
            break
    sequences = cands[choice]
    controls = grid.controls(sequences)
    return controls, sequences, score_plan(instance, controls)
