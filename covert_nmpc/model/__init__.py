"""The shared model: one implementation of every equation, used by all solvers,
the simulator and the reports."""

from covert_nmpc.model.channel import combined_snr, distances, range_for_threshold, snr
from covert_nmpc.model.constraints import (
    FEASIBILITY_TOL,
    Constraint,
    ConstraintMargins,
    Violation,
    ViolationWeights,
    constraint_margins,
    pair_list,
)
from covert_nmpc.model.control_grid import ControlGrid
from covert_nmpc.model.disguise import bearings, disguise_terms, wrap_angle
from covert_nmpc.model.instance import PlanningInstance
from covert_nmpc.model.kinematics import rollout, step, step_casadi
from covert_nmpc.model.params import ModelParams
from covert_nmpc.model.specs.disguise_term import objective, uav_objective
from covert_nmpc.model.plan import PlanScore, objective_shares, plan_tracks, score_plan

__all__ = [
    "FEASIBILITY_TOL",
    "Constraint",
    "ConstraintMargins",
    "ControlGrid",
    "ModelParams",
    "PlanScore",
    "PlanningInstance",
    "Violation",
    "ViolationWeights",
    "bearings",
    "combined_snr",
    "constraint_margins",
    "disguise_terms",
    "distances",
    "objective",
    "objective_shares",
    "pair_list",
    "plan_tracks",
    "range_for_threshold",
    "rollout",
    "score_plan",
    "snr",
    "step",
    "step_casadi",
    "uav_objective",
    "wrap_angle",
]
