"""Assembly of the NLP of one problem shape: variables, gaps, path rows, objective.

Rows are ordered stage by stage, [gap_0, gap_1, path_1, gap_2, path_2, ...,
gap_{L-1}, path_{L-1}, path_L, avg], the order fatrop's structure detection needs:
the rows of stage l are its gap X[l+1] - F(X[l], U[l]) followed by its path rows on
X[l] (none at l = 0, whose state is fixed), and no row spans two stages. The
first-step safety rows (shapes with ``first_step_safe``) are path rows of stage 1:
they follow the SNR and collision rows of l = 1 and depend on X[1] only.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from covert_nmpc.nmpc.constraints import RowGroup, RowKind, avg_distance_rows, first_step_rows, flat_distances, gap_group, path_rows, positions_of, uav_node_distances
from covert_nmpc.nmpc.cost import stage_objective
from covert_nmpc.nmpc.options import AbsMode, NmpcOptions, ProblemShape
from covert_nmpc.nmpc.parameters import ParamLayout
from covert_nmpc.nmpc.variables import VarLayout, shooting_gaps, stage_symbols, successor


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


def build_problem(shape: ProblemShape, options: NmpcOptions, stagewise: bool) -> NlpProblem:
    """The NLP of ``shape`` (stage-wise for fatrop, see :mod:`covert_nmpc.nmpc.variables`)."""
    V = VarLayout(shape, stagewise)
    layout = ParamLayout(shape, options.abs_mode is AbsMode.SIGN_FIX)
    P = layout.symbols()
    S = stage_symbols(V, P)

    L = shape.L
    path, path_groups, d = {}, {}, {0: uav_node_distances(positions_of(S.states[0]), P, 0)}
    for l in range(1, L + 1):
        path[l], path_groups[l], d[l] = path_rows(S.states[l], P, l)
    if shape.first_step_safe:
        first, first_groups = first_step_rows(S.states[1], d[1], P)
        path[1] = ca.vertcat(path[1], first)
        path_groups[1] = path_groups[1] + first_groups
    rows, groups = [], []
    objective = 0
    for l in range(L):
        if stagewise:
            # cost and running sum of slot l+1 written as functions of (X[l], U[l])
            pred = positions_of(successor(S, P, l))
            d_pred = uav_node_distances(pred, P, l + 1)
            gap = shooting_gaps(S, P, l, flat_distances(d_pred))
            objective = objective + stage_objective(positions_of(S.states[l]), pred, d[l], d_pred, P, l + 1, options)
        else:
            gap = shooting_gaps(S, P, l, None)
            objective = objective + stage_objective(positions_of(S.states[l]), positions_of(S.states[l + 1]), d[l], d[l + 1], P, l + 1, options)
        rows.append(gap)
        groups.append(gap_group(gap.numel(), l))
        if l >= 1:  # the path rows of stage l follow its gap rows
            rows.append(path[l])
            groups.extend(path_groups[l])
    rows.append(path[L])
    groups.extend(path_groups[L])
    distance_sum = sum(flat_distances(d[l]) for l in range(1, L + 1))
    avg = avg_distance_rows(S.sums[L] if stagewise else distance_sum, P)
    rows.append(avg)
    groups.append(RowGroup(RowKind.AVG_DISTANCE, shape.L, avg.numel()))
    # common subexpressions (distances, steps) shared once: ~20 % fewer instructions
    return NlpProblem(shape, V, layout, tuple(groups), S.w, P.vector, ca.cse(-objective), ca.cse(ca.vertcat(*rows)))
