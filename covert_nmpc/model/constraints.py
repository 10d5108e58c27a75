"""Constraints (2), (7), (8), (12) and their robust forms (17)-(20), as margins.

Checked at l = 1..L of the horizon (docs/model.md section 5). As solved by UAV i with
D_h = Delta^u_ih (D_i = 0) and E_j = Delta^n_ij:

    altitude (17)      Z_min + D_h <= z_h <= Z_max - D_h
    SNR (18)           sum_h f(d_hj + D_h + E_j) >= C * s_j
    collision (19)     delta_hg >= S_0 + D_h + D_g          (every pair h < g)
    avg distance (20)  mean_l d_hj >= S_h + D_h + E_j
    flight path        |theta_h| <= theta_max               (optional, docs/model.md section 2)

and first-step safety (docs/model.md section 10). Every margin is "how far inside":
positive inside, negative outside. Distances are in metres, the SNR margin in dB
(10 log10 F - C_dB), angles in radians. All margins 0 in the instance give the nominal
constraints.

Each constraint is a spec (:mod:`covert_nmpc.model.specs`) that carries its formula;
this module is the shared checker over the registered specs.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, fields

import numpy as np

from covert_nmpc.model.instance import PlanningInstance
from covert_nmpc.model.tolerance import FEASIBILITY_TOL
from covert_nmpc.model.specs import Constraint, ConstraintSpec, Layer, TrackView, active_constraints, pair_list
from covert_nmpc.model.specs.altitude import altitude_margin
from covert_nmpc.model.specs.avg_distance import avg_distance_margin
from covert_nmpc.model.specs.collision import collision_clear, collision_margin
from covert_nmpc.model.specs.flight_path import flight_path_margin
from covert_nmpc.model.specs.snr import snr_floor, snr_terms

#: Differences of layered violations (in their weighted units: m, 10 x dB, 100 x rad by
#: default) and of J below this (relative to 1 or to the values compared) are ties of
#: the fallback rule: a micrometre more of an unavoidable violation (a continuous
#: solver's tolerance, rounding) must not outweigh the next layer or J.
LEXICOGRAPHIC_TOL = 1e-6


@dataclass(frozen=True)
class Violation:
    """One violated constraint: which, where (indices), by how much (positive)."""

    constraint: ConstraintSpec
    index: tuple[int, ...]
    amount: float

    def describe(self) -> str:
        return f"{self.constraint.name}{list(self.index)} violated by {self.amount:.6g} {self.constraint.unit}"

    def to_dict(self) -> dict:
        return {"constraint": self.constraint.name, "index": list(self.index), "amount": self.amount, "unit": self.constraint.unit}


@dataclass(frozen=True)
class ViolationWeights:
    """Weights that add violations of different units into one number per layer (fallback
    rule, docs/model.md section 7): they weigh the constraints of one
    :class:`~covert_nmpc.model.specs.Layer` against each other (metres of altitude
    against radians of theta in the safety layer); layers are never added.

    Each constraint spec names its field (:attr:`~covert_nmpc.model.specs.ConstraintSpec.weight_field`).
    """

    altitude_per_m: float = 1.0
    snr_per_db: float = 10.0
    collision_per_m: float = 1.0
    avg_distance_per_m: float = 1.0
    flight_path_per_rad: float = 100.0
    no_fly_per_m: float = 1.0
    keep_in_per_m: float = 1.0
    sensing_range_per_m: float = 0.1

    #: keys added after scenario hashes were first kept: a scenario writes them only
    #: when set away from their default, so that older scenarios keep their hash
    LATER_KEYS = ("keep_in_per_m", "sensing_range_per_m")

    def table(self) -> dict:
        """The ``[planner.fallback]`` table a scenario writes (:data:`LATER_KEYS` only when set)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        for key in self.LATER_KEYS:
            if out[key] == getattr(ViolationWeights, key):
                del out[key]
        return out


@dataclass(frozen=True, eq=False)
class ConstraintMargins:
    """Margins of every active constraint of an instance, with optional leading batch
    dimensions ``B``: a mapping from each spec to its array ``(B, rows, cols)`` (the
    layout its scope gives, :mod:`covert_nmpc.model.specs.base`), in registry order.

    ``margins[Constraint.SNR]`` or ``margins.snr`` is one constraint's array; the
    attribute of an inactive constraint (``flight_path`` without theta_max, the first-step
    rows without first-step safety) is None.
    """

    arrays: dict[ConstraintSpec, np.ndarray]
    instance: PlanningInstance

    @property
    def pairs(self) -> tuple[tuple[int, int], ...]:
        return pair_list(self.instance.n_uavs)

    def __getitem__(self, spec: ConstraintSpec) -> np.ndarray:
        return self.arrays[spec]

    def __contains__(self, spec: object) -> bool:
        return spec in self.arrays

    def __iter__(self) -> Iterator[ConstraintSpec]:
        return iter(self.arrays)

    def __getattr__(self, name: str) -> np.ndarray | None:
        if name.startswith("_") or name in ("arrays", "instance"):
            raise AttributeError(name)
        try:
            spec = Constraint(name)
        except ValueError:
            raise AttributeError(name) from None
        return self.arrays.get(spec)

    def items(self):
        return self.arrays.items()

    def feasible(self, tol: float = FEASIBILITY_TOL) -> np.ndarray | bool:
        """True where every margin is >= -tol (an array over the batch dimensions)."""
        ok: np.ndarray | None = None
        for arr in self.arrays.values():
            cur = np.all(arr >= -tol, axis=(-2, -1)) if arr.shape[-1] * arr.shape[-2] else np.ones(arr.shape[:-2], bool)
            ok = cur if ok is None else ok & cur
        if ok is None:
            return True
        return ok if np.ndim(ok) else bool(ok)

    def worst(self) -> dict[ConstraintSpec, np.ndarray]:
        """Smallest margin of each constraint (over the batch dimensions)."""
        return {c: np.min(arr, axis=(-2, -1)) if arr.size else np.full(arr.shape[:-2], np.inf) for c, arr in self.arrays.items()}

    def layer_violations(self, weights: ViolationWeights = ViolationWeights()) -> np.ndarray:
        """Weighted violation of each :class:`~covert_nmpc.model.specs.Layer`, ``(..., len(Layer))``
        in priority order: the amounts of the layer's constraints, each weighted by its
        spec's field of ``weights``, added (0 where the layer is satisfied)."""
        layers = list(Layer)
        out = [0.0] * len(layers)
        for c, arr in self.arrays.items():
            k = layers.index(c.layer)
            out[k] = out[k] + getattr(weights, c.weight_field) * np.sum(np.maximum(-arr, 0.0), axis=(-2, -1))
        batch = next((np.shape(v) for v in out if np.ndim(v)), ())
        return np.stack([np.broadcast_to(np.asarray(v, dtype=float), batch) for v in out], axis=-1)

    def given_up(self, tol: float = FEASIBILITY_TOL) -> Layer | None:
        """The first layer (in priority order) with a margin below -``tol``, or None when
        every constraint holds (unbatched margins only)."""
        bad = {c.layer for c, arr in self.arrays.items() if arr.size and np.min(arr) < -tol}
        return next((layer for layer in Layer if layer in bad), None)

    def total_violation(self, weights: ViolationWeights = ViolationWeights()) -> np.ndarray | float:
        """Weighted sum of the amounts by which constraints are violated (0 if feasible),
        each constraint's amounts weighted by its spec's field of ``weights``."""
        total = 0.0
        for c, arr in self.arrays.items():
            total = total + getattr(weights, c.weight_field) * np.sum(np.maximum(-arr, 0.0), axis=(-2, -1))
        return total

    def violations(self, tol: float = FEASIBILITY_TOL) -> list[Violation]:
        """Every violated constraint (unbatched margins only)."""
        if any(arr.ndim != 2 for arr in self.arrays.values()):
            raise ValueError("violations() needs unbatched margins")
        out: list[Violation] = []
        for c, arr in self.arrays.items():
            for row, col in zip(*np.nonzero(arr < -tol)):
                out.append(Violation(c, c.index(int(row), int(col), self.instance), float(-arr[row, col])))
        return out


def lexicographic_best(layers: np.ndarray, J: np.ndarray, tol: float = LEXICOGRAPHIC_TOL, j_tol: float | None = None) -> int:
    """Index of the best candidate by the fallback rule (docs/model.md section 7).

    ``layers (C, 3)`` are the candidates' :meth:`ConstraintMargins.layer_violations`, ``J
    (C,)`` their exact J. Keep the candidates within ``tol`` (relative to 1 or to the
    least) of the least violation of the first layer, of those the ones within ``tol``
    of the least of the next layer, and so on; then the largest J (within ``j_tol``,
    default ``tol``); then the first. Deterministic: equal candidates in equal order
    give the same index.
    """
    j_tol = tol if j_tol is None else j_tol
    layers = np.nan_to_num(np.asarray(layers, dtype=float), nan=np.inf)
    J = np.nan_to_num(np.asarray(J, dtype=float), nan=-np.inf)
    keep = np.arange(len(J))
    for k in range(layers.shape[1]):
        column = layers[keep, k]
        least = np.min(column)
        keep = keep[column <= least + tol * max(1.0, abs(least))]
    best = np.max(J[keep])
    keep = keep[J[keep] >= best - j_tol * max(1.0, abs(best))] if np.isfinite(best) else keep
    return int(keep[0])


def lexicographically_better(layers_a: np.ndarray, J_a: float, layers_b: np.ndarray, J_b: float, tol: float = LEXICOGRAPHIC_TOL) -> bool:
    """Whether plan a beats plan b by the fallback rule: less violation of the first layer
    where they differ by more than ``tol`` (relative to 1 or to b's), else a larger J."""
    for a, b in zip(np.asarray(layers_a, dtype=float), np.asarray(layers_b, dtype=float)):
        if abs(a - b) > tol * max(1.0, abs(b)):
            return bool(a < b)
    return bool(J_a > J_b + tol * max(1.0, abs(J_b)))


def constraint_margins(tracks: np.ndarray, instance: PlanningInstance) -> ConstraintMargins:
    """Margins of the (robust) constraints for UAV tracks ``(..., N, L+1, 5)``.

    The margins of the instance make the constraints robust; zero margins give the
    nominal ones. One array per active spec (:func:`~covert_nmpc.model.specs.active_constraints`).
    """
    view = TrackView(tracks, instance)
    return ConstraintMargins({spec: spec.margins(view) for spec in active_constraints(instance)}, instance)


__all__ = [
    "FEASIBILITY_TOL",
    "Constraint",
    "ConstraintMargins",
    "LEXICOGRAPHIC_TOL",
    "Violation",
    "ViolationWeights",
    "altitude_margin",
    "avg_distance_margin",
    "collision_clear",
    "collision_margin",
    "constraint_margins",
    "flight_path_margin",
    "lexicographic_best",
    "lexicographically_better",
    "pair_list",
    "snr_floor",
    "snr_terms",
]
