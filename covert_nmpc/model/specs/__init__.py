"""The registered constraints and objective terms: one spec each
(:mod:`covert_nmpc.model.specs.base`, :mod:`covert_nmpc.model.specs.objective`).

Every consumer (the shared checker, the NLP builder, the tree search, the brute-force
reference, the fallback rule, the metrics and the feasibility check) loops over
:data:`CONSTRAINTS` in this order, which is also the order of the checker's sums and of
the NLP's rows; J is the sum of the :data:`OBJECTIVE_TERMS` in their order. Adding a
constraint or a term is one module and one entry in
:mod:`covert_nmpc.model.specs.registry` (docs/extending.md).
"""

from __future__ import annotations

from covert_nmpc.model.specs.altitude import ALTITUDE
from covert_nmpc.model.specs.avg_distance import AVG_DISTANCE
from covert_nmpc.model.specs.base import ConstraintSpec, Judged, Layer, Leaves, Scope, TrackView, pair_list
from covert_nmpc.model.specs.collision import COLLISION
from covert_nmpc.model.specs.disguise_term import DISGUISE
from covert_nmpc.model.specs.energy_term import ENERGY
from covert_nmpc.model.specs.first_step import FIRST_STEP_COLLISION, FIRST_STEP_SNR
from covert_nmpc.model.specs.flight_path import FLIGHT_PATH
from covert_nmpc.model.specs.keep_in import KEEP_IN, TERMINAL_KEEP_IN
from covert_nmpc.model.specs.no_fly import NO_FLY
from covert_nmpc.model.specs.objective import ObjectiveTerm
from covert_nmpc.model.specs.registry import (
    CONSTRAINTS,
    Constraint,
    ConstraintRegistry,
    OBJECTIVE_TERMS,
    active_constraints,
    active_terms,
    of_scope,
    pair_constraints,
    sum_constraints,
    registered_constraints,
    registered_terms,
)
from covert_nmpc.model.specs.sensing import SENSING_RANGE
from covert_nmpc.model.specs.snr import SNR
from covert_nmpc.model.specs.terminal import TERMINAL_ALTITUDE, TERMINAL_THETA

__all__ = [
    "ALTITUDE",
    "AVG_DISTANCE",
    "COLLISION",
    "DISGUISE",
    "ENERGY",
    "FIRST_STEP_COLLISION",
    "FIRST_STEP_SNR",
    "FLIGHT_PATH",
    "KEEP_IN",
    "SENSING_RANGE",
    "TERMINAL_KEEP_IN",
    "NO_FLY",
    "SNR",
    "TERMINAL_ALTITUDE",
    "TERMINAL_THETA",
    "CONSTRAINTS",
    "OBJECTIVE_TERMS",
    "ObjectiveTerm",
    "active_terms",
    "registered_terms",
    "Constraint",
    "ConstraintRegistry",
    "ConstraintSpec",
    "Judged",
    "Layer",
    "Leaves",
    "Scope",
    "TrackView",
    "active_constraints",
    "of_scope",
    "pair_constraints",
    "sum_constraints",
    "pair_list",
    "registered_constraints",
]
