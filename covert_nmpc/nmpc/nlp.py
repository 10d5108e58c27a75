"""Assembly of the NLP of one problem shape: variables, gaps, path rows, objective.

Rows are ordered stage by stage, [gap_0, gap_1, path_1, gap_2, path_2, ...,
gap_{L-1}, path_{L-1}, path_L, horizon], the order fatrop's structure detection needs:
the rows of stage l are its gap X[l+1] - F(X[l], U[l]) followed by its path rows on
X[l] (none at l = 0, whose state is fixed), and no row spans two stages. Path and
horizon rows are those of the constraint specs of the shape, in registry order
(:func:`~covert_nmpc.nmpc.constraints.path_rows`): at each l the SNR and collision
rows, at l = 1 then the first-step safety rows (on X[1] only); the horizon rows (the
average distance (20)) close the last stage.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

from covert_nmpc.model.specs.base import NlpHorizon, NlpStage
from covert_nmpc.model.specs.objective import NlpSlot
from covert_nmpc.nmpc.constraints import RowGroup, flat_distances, gap_group, horizon_rows, path_rows, positions_of, uav_node_distances
from covert_nmpc.nmpc.cost import stage_objective
from covert_nmpc.nmpc.options import AbsMode, NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import ParamLayout, ParamSymbols
from covert_nmpc.nmpc.variables import StageSymbols, VarLayout, shooting_gaps, stage_symbols, successor


@dataclass(frozen=True)
class NlpProblem:
    """The symbolic NLP ``min f(w, p) s.t. g(w, p)`` and how to fill it in."""

    shape: ProblemShape
    variables: VarLayout
    parameters: ParamLayout
    groups: tuple[RowGroup, ...]
    w: ca.SX
    p: ca.SX
    f: ca.SX
    g: ca.SX

    def as_dict(self) -> dict[str, ca.SX]:
        return {"x": self.w, "p": self.p, "f": self.f, "g": self.g}


def nlp_slot(S: StageSymbols, P: ParamSymbols, l: int, after: list[ca.SX], d_before: list[list[ca.SX]], d_after: list[list[ca.SX]]) -> NlpSlot:
    """The record of slot l = 1..L: the states X[l-1] and ``after`` (X[l], or stage-wise
    its prediction F(X[l-1], U[l-1])), the commands U[l-1] and U[l-2], the positions,
    the nodes at l - 1 and l and the distances ``d_before``, ``d_after``."""
    before = S.states[l - 1]
    n_nodes = P.layout.shape.n_nodes
    return NlpSlot(
        l, before, after, S.controls[l - 1], S.controls[l - 2] if l >= 2 else None,
        positions_of(before), positions_of(after),
        [P.get("q", j, l - 1) for j in range(n_nodes)], [P.get("q", j, l) for j in range(n_nodes)],
        d_before, d_after, P.get("tau"), P.get("g"),
    )


def build_problem(shape: ProblemShape, options: NmpcOptions, stagewise: bool) -> NlpProblem:
    """The NLP of ``shape`` (stage-wise for fatrop, see :mod:`covert_nmpc.nmpc.variables`)."""
    V = VarLayout(shape, stagewise)
    layout = ParamLayout(shape, options.nlp.abs_mode is AbsMode.SIGN_FIX)
    P = layout.symbols()
    S = stage_symbols(V, P)

    L = shape.L
    specs = shape.specs()
    path, path_groups, d = {}, {}, {0: uav_node_distances(positions_of(S.states[0]), P, 0)}
    for l in range(1, L + 1):
        positions = positions_of(S.states[l])
        d[l] = uav_node_distances(positions, P, l)
        path[l], path_groups[l] = path_rows(NlpStage(l, S.states[l], positions, d[l]), P, specs)
    rows, groups = [], []
    objective: Any = 0  # an SX from the first slot on
    for l in range(L):
        if stagewise:
            # cost and running sum of slot l+1 written as functions of (X[l], U[l])
            after = successor(S, P, l)
            d_after = uav_node_distances(positions_of(after), P, l + 1)
            gap = shooting_gaps(S, P, l, flat_distances(d_after))
        else:
            after, d_after = S.states[l + 1], d[l + 1]
            gap = shooting_gaps(S, P, l, None)
        objective = objective + stage_objective(nlp_slot(S, P, l + 1, after, d[l], d_after), P, options)
        rows.append(gap)
        groups.append(gap_group(gap.numel(), l))
        if l >= 1:  # the path rows of stage l follow its gap rows
            rows.append(path[l])
            groups.extend(path_groups[l])
    rows.append(path[L])
    groups.extend(path_groups[L])
    distance_sums = S.sums[L] if S.sums is not None else sum(flat_distances(d[l]) for l in range(1, L + 1))
    stage_distances = None if stagewise else tuple(flat_distances(d[l]) for l in range(1, L + 1))
    horizon, horizon_groups = horizon_rows(NlpHorizon(distance_sums, stage_distances), P, specs)
    rows.append(horizon)
    groups.extend(horizon_groups)
    # common subexpressions (distances, steps) shared once: ~20 % fewer instructions
    return NlpProblem(shape, V, layout, tuple(groups), S.w, P.vector, ca.cse(-objective), ca.cse(ca.vertcat(*rows)))
