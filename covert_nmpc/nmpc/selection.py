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

from covert_nmpc.model import PlanningInstance, ViolationWeights
from covert_nmpc.model.constraints import lexicographic_best
from covert_nmpc.model.plan import score_batch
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
    """Score all candidates at once (batched over the shared model, :func:`~covert_nmpc.model.plan.score_batch`);
    ``weights`` weigh the constraints inside each layer."""
    score = score_batch(instance, np.stack([c.controls for c in candidates]), weights)  # (K, N, L, 3)
    return Scored(tuple(candidates), score.objective, score.feasible, score.layers)
