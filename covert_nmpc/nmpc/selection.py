"""The final choice among candidate plans, by the shared model only.

Candidates are the NLP results and the plans the NLP started from (the seed, the
shifted previous plan, multi-start plans). Every one is scored with the exact J of
(13) and the exact constraints (the shared checker at ``FEASIBILITY_TOL``), and the
best feasible wins. Since a given seed is always a candidate, a feasible seed can
never be beaten by a worse NLP result: J(returned) >= J(seed) by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_nmpc.model import FEASIBILITY_TOL, PlanningInstance, ViolationWeights, constraint_margins
from covert_nmpc.model.constraints import lexicographic_best
from covert_nmpc.model.plan import objective_shares, plan_tracks
from covert_nmpc.nmpc.solver import Duals


@dataclass(frozen=True)
class Candidate:
    """A plan to choose from; an NLP result carries its solve's multipliers (``duals``)."""

    label: str
    controls: np.ndarray
    from_nlp: bool
    duals: Duals | None = None


@dataclass(frozen=True)
class Scored:
    """Exact J, feasibility and layered violation ``(K, len(Layer))`` of every candidate, in order."""

    candidates: tuple[Candidate, ...]
    objective: np.ndarray
    feasible: np.ndarray
    violation: np.ndarray

    def best_feasible(self) -> int | None:
        """Index of the feasible candidate with the largest J (first on ties), or None."""
        if not np.any(self.feasible):
            return None
        J = np.where(self.feasible, self.objective, -np.inf)
        return int(np.argmax(J))

    def least_violation(self) -> int:
        """Index of the best candidate by the fallback rule's layers, then J (first on ties;
        docs/model.md section 7)."""
        return lexicographic_best(self.violation, self.objective)


def score_candidates(instance: PlanningInstance, candidates: list[Candidate], weights: ViolationWeights = ViolationWeights()) -> Scored:
    """Score all candidates at once (batched over the shared model); ``weights`` weigh
    the constraints inside each layer."""
    stack = np.stack([c.controls for c in candidates])  # (K, N, L, 3)
    tracks = plan_tracks(instance, stack)
    margins = constraint_margins(tracks, instance)
    J = np.sum(objective_shares(instance, tracks, stack), axis=-1)
    feasible = np.asarray(margins.feasible(FEASIBILITY_TOL), dtype=bool) & np.isfinite(J)
    violation = np.asarray(margins.layer_violations(weights), dtype=float)
    return Scored(tuple(candidates), J, feasible, violation)
