"""Constraint rows of the NLP: the registered constraint specs' rows, in registry order.

Each spec (:mod:`covert_nmpc.model.specs`) writes its own rows, scaled to order one,
and their bounds: at every stage l = 1..L its path rows on the states of l (the SNR
(18) per node as log(sum_h f) - log C, collision (19) per pair on squared distances,
with first-step safety the planner's slot-1 rows at l = 1), and once per horizon its
horizon rows (the average distance (20) per UAV and node, on the distance sums).
Constraints on single states that are plain boxes (the altitude band (17),
|theta| <= theta_max) are bounds on the state variables instead
(:meth:`~covert_nmpc.nmpc.variables.VarLayout.bounds`).

A silent node-slot (s_j(l) = 0, Remark II.1) keeps its row with lower bound -inf, so
the schedule is a parameter of the solve, not of the NLP. Every lower bound is
``backoff`` instead of 0, so that a solution within the solver's tolerance still passes
the shared checker.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from covert_nmpc.model import PlanningInstance
from covert_nmpc.model.specs import ConstraintSpec
from covert_nmpc.model.specs.base import NlpHorizon, NlpStage
from covert_nmpc.nmpc.parameters import ParamSymbols


class Gap:
    """The kind of the shooting-gap rows X[l+1] - F(X[l], U[l]) (= 0)."""

    name = "gap"

    def __repr__(self) -> str:
        return "<rows gap>"


#: The shooting gaps' row kind (every other row group's kind is its constraint spec).
GAP = Gap()


@dataclass(frozen=True)
class RowGroup:
    """A block of consecutive rows: its kind (:data:`GAP` or a constraint spec), its
    stage l (L for horizon rows) and size."""

    kind: ConstraintSpec | Gap
    l: int
    size: int


def uav_node_distances(positions: list[ca.SX], P: ParamSymbols, l: int) -> list[list[ca.SX]]:
    """d_hj(l) of (3): ``[h][j]`` 3-D distances from UAV positions to the nodes at l."""
    n_nodes = P.layout.shape.n_nodes
    return [[ca.norm_2(p - P.get("q", j, l)) for j in range(n_nodes)] for p in positions]


def positions_of(states: list[ca.SX]) -> list[ca.SX]:
    return [s[0:3] for s in states]


def _collect(pieces) -> tuple[ca.SX, list[RowGroup]]:
    rows, groups = [], []
    for spec, l, expr in pieces:
        if expr is not None and expr.numel():
            rows.append(expr)
            groups.append(RowGroup(spec, l, expr.numel()))
    return ca.vertcat(*rows), groups


def path_rows(stage: NlpStage, P: ParamSymbols, specs: tuple[ConstraintSpec, ...]) -> tuple[ca.SX, list[RowGroup]]:
    """Every spec's rows at stage l, in registry order."""
    shape = P.layout.shape
    return _collect((spec, stage.l, spec.nlp_path_rows(stage, P.of(spec.name), shape)) for spec in specs)


def horizon_rows(horizon: NlpHorizon, P: ParamSymbols, specs: tuple[ConstraintSpec, ...]) -> tuple[ca.SX, list[RowGroup]]:
    """Every spec's horizon rows (they belong to the last stage), in registry order."""
    shape = P.layout.shape
    return _collect((spec, shape.L, spec.nlp_horizon_rows(horizon, P.of(spec.name), shape)) for spec in specs)


def flat_distances(d: list[list[ca.SX]]) -> ca.SX:
    return ca.vertcat(*[d[h][j] for h in range(len(d)) for j in range(len(d[h]))])


def constraint_bounds(groups: list[RowGroup], instance: PlanningInstance, backoff: float) -> tuple[np.ndarray, np.ndarray]:
    """lbg, ubg of the rows ``groups`` for one instance (each spec's bounds; gaps = 0)."""
    lbg, ubg = [], []
    for grp in groups:
        if isinstance(grp.kind, Gap):
            lo, hi = np.zeros(grp.size), np.zeros(grp.size)
        else:
            lo, hi = grp.kind.nlp_bounds(instance, grp.l, grp.size, backoff)
        lbg.append(lo)
        ubg.append(hi)
    return np.concatenate(lbg), np.concatenate(ubg)


def equality_flags(groups: list[RowGroup]) -> list[bool]:
    """Per row: True for gap-closing equalities (fatrop's ``equality`` option)."""
    out: list[bool] = []
    for grp in groups:
        out.extend([grp.kind is GAP] * grp.size)
    return out


def gap_group(n_rows: int, l: int) -> RowGroup:
    return RowGroup(GAP, l, n_rows)
