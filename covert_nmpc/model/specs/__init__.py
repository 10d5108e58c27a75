"""The registered constraints and objective terms: one spec each
(:mod:`covert_nmpc.model.specs.base`, :mod:`covert_nmpc.model.specs.objective`).

Every consumer (the shared checker, the NLP builder, the tree search, the brute-force
reference, the fallback rule, the metrics and the feasibility check) loops over
:data:`CONSTRAINTS` in this order, which is also the order of the checker's sums and of
the NLP's rows; J is the sum of the :data:`OBJECTIVE_TERMS` in their order. Adding a
constraint or a term is one module and one entry here (docs/extending.md).
"""

from __future__ import annotations

from covert_nmpc.model.specs.altitude import ALTITUDE
from covert_nmpc.model.specs.avg_distance import AVG_DISTANCE
from covert_nmpc.model.specs.base import ConstraintSpec, Judged, Leaves, Scope, TrackView, pair_list
from covert_nmpc.model.specs.collision import COLLISION
from covert_nmpc.model.specs.disguise_term import DISGUISE
from covert_nmpc.model.specs.first_step import FIRST_STEP_COLLISION, FIRST_STEP_SNR
from covert_nmpc.model.specs.flight_path import FLIGHT_PATH
from covert_nmpc.model.specs.no_fly import NO_FLY
from covert_nmpc.model.specs.objective import ObjectiveTerm
from covert_nmpc.model.specs.snr import SNR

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
)

#: Every objective term, in the order their weighted shares are added.
OBJECTIVE_TERMS: tuple[ObjectiveTerm, ...] = (DISGUISE,)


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

__all__ = [
    "ALTITUDE",
    "AVG_DISTANCE",
    "COLLISION",
    "DISGUISE",
    "FIRST_STEP_COLLISION",
    "FIRST_STEP_SNR",
    "FLIGHT_PATH",
    "NO_FLY",
    "SNR",
    "CONSTRAINTS",
    "OBJECTIVE_TERMS",
    "ObjectiveTerm",
    "active_terms",
    "registered_terms",
    "Constraint",
    "ConstraintRegistry",
    "ConstraintSpec",
    "Judged",
    "Leaves",
    "Scope",
    "TrackView",
    "active_constraints",
    "of_scope",
    "pair_list",
    "registered_constraints",
]
