"""The shared plan scorer: exact J (13) and every constraint for given controls."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_nmpc.model.constraints import FEASIBILITY_TOL, ConstraintMargins, Violation, ViolationWeights, constraint_margins
from covert_nmpc.model.control_grid import ControlGrid
from covert_nmpc.model.specs.base import Layer
from covert_nmpc.model.specs.registry import objective_shares as _term_shares
from covert_nmpc.model.instance import PlanningInstance
from covert_nmpc.model.kinematics import rollout


@dataclass(frozen=True)
class PlanScore:
    """What the shared model says of one joint plan.

    ``objective`` is the exact J of (13) (true absolute values); ``tracks (N, L+1, 5)``
    are the predicted UAV states.
    """

    objective: float
    shares: np.ndarray
    tracks: np.ndarray
    margins: ConstraintMargins
    tol: float

    @property
    def violations(self) -> list[Violation]:
        return self.margins.violations(self.tol)

    @property
    def feasible(self) -> bool:
        return bool(self.margins.feasible(self.tol))

    @property
    def total_violation(self) -> float:
        return float(self.margins.total_violation())

    @property
    def given_up(self) -> Layer | None:
        """The first layer of the fallback rule this plan violates (None: feasible)."""
        return self.margins.given_up(self.tol)


def plan_tracks(instance: PlanningInstance, controls: np.ndarray) -> np.ndarray:
    """Predicted states ``(..., N, L+1, 5)`` of every UAV for ``controls (..., N, L, 3)``."""
    p = instance.params
    return rollout(instance.uav_states, controls, p.tau, p.g)


def objective_shares(instance: PlanningInstance, tracks: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """Per-UAV shares of J for tracks ``(..., N, L+1, 5)`` flown with ``controls
    (..., N, L, 3)``; J is their sum over N.

    Each share is the weighted shares of the objective terms added in registry order
    (:func:`covert_nmpc.model.specs.registry.objective_shares`: the disguise term's w_h
    times its sum over slots and nodes, the energy term's when it is on), the same bits
    as the tree search's. The terms see whole slots, commands included
    (:class:`~covert_nmpc.model.specs.objective.SlotInput`).
    """
    return _term_shares(instance, tracks, controls)


def check_controls(instance: PlanningInstance, controls: np.ndarray) -> None:
    """Reject controls of the wrong shape, non-finite, or outside the box of section 6."""
    p = instance.params
    controls = np.asarray(controls, dtype=float)
    if controls.shape != (instance.n_uavs, p.L, 3):
        raise ValueError(f"controls must have shape {(instance.n_uavs, p.L, 3)}, got {controls.shape}")
    if not np.all(np.isfinite(controls)):
        raise ValueError("controls must be finite")
    if np.any(controls[..., 0] <= 0):
        raise ValueError("speeds must be > 0")


def score_plan(instance: PlanningInstance, controls: np.ndarray, tol: float = FEASIBILITY_TOL) -> PlanScore:
    """Exact J and all constraint margins of the joint plan ``controls (N, L, 3)``."""
    check_controls(instance, controls)
    controls = np.asarray(controls, dtype=float)
    tracks = plan_tracks(instance, controls)
    shares = objective_shares(instance, tracks, controls)
    margins = constraint_margins(tracks, instance)
    return PlanScore(float(np.sum(shares)), shares, tracks, margins, tol)


@dataclass(frozen=True)
class BatchScore:
    """What the shared model says of a batch of joint plans ``(B, N, L, 3)``: exact J
    ``(B,)``, feasibility at ``FEASIBILITY_TOL`` ``(B,)`` and the weighted violation of
    each layer of the fallback rule ``(B, len(Layer))`` (docs/model.md section 7)."""

    objective: np.ndarray
    feasible: np.ndarray
    layers: np.ndarray

    def take(self, index: np.ndarray) -> "BatchScore":
        """The scores of the plans at ``index``."""
        return BatchScore(self.objective[index], self.feasible[index], self.layers[index])

    def join(self, other: "BatchScore") -> "BatchScore":
        """These scores followed by ``other``'s."""
        return BatchScore(*(np.concatenate([a, b]) for a, b in ((self.objective, other.objective), (self.feasible, other.feasible), (self.layers, other.layers))))


def score_batch(instance: PlanningInstance, controls: np.ndarray, weights: ViolationWeights = ViolationWeights(), chunk: int | None = None) -> BatchScore:
    """:func:`score_plan` of every plan of ``controls (B, N, L, 3)`` at once (the same
    rollout, objective and margins, batched), in chunks of at most ``chunk`` plans (None:
    one batch) so that memory stays bounded; ``weights`` weigh the constraints inside
    each layer."""
    controls = np.asarray(controls, dtype=float)
    step = controls.shape[0] if chunk is None else max(1, int(chunk))
    parts = []
    for lo in range(0, controls.shape[0], max(step, 1)):
        tracks = plan_tracks(instance, controls[lo : lo + step])
        margins = constraint_margins(tracks, instance)
        J = np.sum(objective_shares(instance, tracks, controls[lo : lo + step]), axis=-1)
        feasible = np.asarray(margins.feasible(FEASIBILITY_TOL), dtype=bool) & np.isfinite(J)
        parts.append((J, feasible, np.asarray(margins.layer_violations(weights), dtype=float)))
    if not parts:
        return BatchScore(np.zeros(0), np.zeros(0, dtype=bool), np.zeros((0, 0)))
    return BatchScore(*(np.concatenate(column) for column in zip(*parts)))


def shifted(controls: np.ndarray) -> np.ndarray:
    """The previous slot's plan moved one slot ahead, its last command held."""
    controls = np.asarray(controls, dtype=float)
    return np.concatenate([controls[:, 1:, :], controls[:, -1:, :]], axis=1)


def valid_plan(instance: PlanningInstance, controls: np.ndarray | None) -> bool:
    """A plan a search can start from: right shape, finite, speeds > 0."""
    if controls is None:
        return False
    controls = np.asarray(controls, dtype=float)
    return controls.shape == (instance.n_uavs, instance.L, 3) and bool(np.all(np.isfinite(controls))) and bool(np.all(controls[..., 0] > 0))


def into_box(instance: PlanningInstance, controls: np.ndarray) -> np.ndarray:
    """Commands clipped to the hull of the grid (docs/model.md section 6)."""
    grid = ControlGrid(instance.params)
    return np.clip(np.asarray(controls, dtype=float), grid.lower, grid.upper)
