"""The registry of constraint specs and objective terms: the ordered tuples every
consumer loops over (:mod:`covert_nmpc.model.specs`). A spec module never imports this
module, so the registry sits above them all."""

from __future__ import annotations

from typing import TypeVar

import numpy as np

from covert_nmpc.model.instance import PlanningInstance
from covert_nmpc.model.specs.altitude import ALTITUDE
from covert_nmpc.model.specs.avg_distance import AVG_DISTANCE
from covert_nmpc.model.specs.base import ConstraintSpec, PairConstraint, Scope, SumConstraint
from covert_nmpc.model.specs.collision import COLLISION
from covert_nmpc.model.specs.disguise_term import DISGUISE
from covert_nmpc.model.specs.energy_term import ENERGY
from covert_nmpc.model.specs.first_step import FIRST_STEP_COLLISION, FIRST_STEP_SNR
from covert_nmpc.model.specs.flight_path import FLIGHT_PATH
from covert_nmpc.model.specs.keep_in import KEEP_IN, TERMINAL_KEEP_IN
from covert_nmpc.model.specs.no_fly import NO_FLY
from covert_nmpc.model.specs.objective import ObjectiveTerm, combine, raw_share
from covert_nmpc.model.specs.sensing import SENSING_RANGE
from covert_nmpc.model.specs.snr import SNR
from covert_nmpc.model.specs.terminal import TERMINAL_ALTITUDE, TERMINAL_THETA

#: Every constraint, in the order of the shared checker, its sums and the NLP's rows.
CONSTRAINTS: tuple[ConstraintSpec, ...] = (
    ALTITUDE,
    SNR,
    COLLISION,
    AVG_DISTANCE,
    FLIGHT_PATH,
    FIRST_STEP_COLLISION,
    FIRST_STEP_SNR,
    NO_FLY,
    TERMINAL_THETA,
    TERMINAL_ALTITUDE,
    KEEP_IN,
    SENSING_RANGE,
    TERMINAL_KEEP_IN,
)

#: Every objective term, in the order their weighted shares are added.
OBJECTIVE_TERMS: tuple[ObjectiveTerm, ...] = (DISGUISE, ENERGY)


_Spec = TypeVar("_Spec", bound=ConstraintSpec)


def registered_terms() -> tuple[ObjectiveTerm, ...]:
    """Every registered objective term, in registry order (read when called)."""
    return OBJECTIVE_TERMS


def active_terms(instance) -> tuple[ObjectiveTerm, ...]:
    """The registered objective terms of ``instance``, in registry order."""
    return tuple(term for term in OBJECTIVE_TERMS if term.active(instance))


def registered_constraints() -> tuple[ConstraintSpec, ...]:
    """Every registered constraint, in registry order (read when called)."""
    return CONSTRAINTS


def active_constraints(instance) -> tuple[ConstraintSpec, ...]:
    """The registered constraints that apply to ``instance``, in registry order."""
    return tuple(spec for spec in CONSTRAINTS if spec.active(instance))


def of_scope(specs, scope: Scope) -> tuple[ConstraintSpec, ...]:
    return tuple(spec for spec in specs if spec.scope is scope)


def pair_constraints(specs) -> tuple[PairConstraint, ...]:
    """The constraints of ``specs`` on pairs of UAVs (scope PER_PAIR), typed as such."""
    return tuple(_of_class(spec, PairConstraint) for spec in of_scope(specs, Scope.PER_PAIR))


def sum_constraints(specs) -> tuple[SumConstraint, ...]:
    """The constraints of ``specs`` summed over the UAVs (scope UAV_SUM), typed as such."""
    return tuple(_of_class(spec, SumConstraint) for spec in of_scope(specs, Scope.UAV_SUM))


def _of_class(spec: ConstraintSpec, cls: type[_Spec]) -> _Spec:
    if not isinstance(spec, cls):
        raise TypeError(f"{spec.name}: a constraint of scope {spec.scope.value!r} must derive from {cls.__name__}")
    return spec


class ConstraintRegistry:
    """The registered specs by name, in the spelling of the enum they replaced:
    ``Constraint.ALTITUDE``, ``Constraint("altitude")``, ``tuple(Constraint)``."""

    def __iter__(self):
        return iter(registered_constraints())

    def __len__(self) -> int:
        return len(CONSTRAINTS)

    def __call__(self, name: str) -> ConstraintSpec:
        for spec in CONSTRAINTS:
            if spec.name == name:
                return spec
        raise ValueError(f"{name!r} is not a registered constraint (known: {', '.join(s.name for s in CONSTRAINTS)})")

    def __getattr__(self, attr: str) -> ConstraintSpec:
        for spec in CONSTRAINTS:
            if spec.name.upper() == attr:
                return spec
        raise AttributeError(attr)


Constraint = ConstraintRegistry()


def objective_shares(instance: PlanningInstance, tracks: np.ndarray, controls: np.ndarray, owner=None) -> np.ndarray:
    """Per-UAV shares of J for tracks ``(..., N, L+1, 5)`` flown with controls
    ``(..., N, L, 3)`` (J is their sum over N, in order h = 0..N-1), or for tracks
    ``(..., L+1, 5)`` and controls ``(..., L, 3)`` of UAVs ``owner``."""
    tracks, controls = np.asarray(tracks, dtype=float), np.asarray(controls, dtype=float)
    terms = active_terms(instance)
    return combine(instance, terms, [raw_share(term, tracks, controls, instance, owner) for term in terms], owner)
