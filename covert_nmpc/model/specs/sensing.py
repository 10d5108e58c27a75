"""The sensing constraint (``[planner] keep_in_sensing_range``, docs/model.md section 5):
every UAV keeps at least one node within the sensing range R (``[estimation]
sensing_range``, slant) at every instant of its plan, robustly.

As UAV i plans, UAV h must keep, at every l = 1..L,

    min_j ( d_hj(l) + s_h (D_h + Delta_j) ) <= R

with d_hj the estimated 3-D distance, D_h = Delta^u_ih (0 for the planner) and Delta_j =
Delta^n_ij: the true distance is at most d_hj + D_h + Delta_j, so a node is truly within
R. s_h is the sign of UAV h's rows in the instance's formulation
(:func:`~covert_nmpc.model.formulation.row_signs`: +1 in the paper's; in the consistent
one -1 for the other UAVs, which keep their own). Margin, in metres, per UAV h and
instant l: max_j (R - d_hj(l) - s_h (D_h + Delta_j)).

A constraint on each UAV's track (its margins need the nodes at l), laid out like a
per-UAV instant constraint: rows are the UAVs, columns the instants l = 1..L, so the
truth judges it at every flown instant (``Judged.INSTANT``): an (instant, flying UAV)
with no node within R counts in ``sensing_range_violations``. The tree search removes
vertices beyond the range at their depth l (and, as for every track constraint, whole
tracks); it is in the SURVEILLANCE layer of the fallback rule (weight
``sensing_range_per_m``): without it nothing pulls a far UAV back, but it never comes
before the aircraft's safety.

NLP: one row per UAV and stage,
    [softmax_j(R - d_hj - m_hj; width) - width log M] / R >= 0,   width = SMOOTH_WIDTH m,
the log-sum-exp maximum shifted to bound the maximum from below (exact for M = 1), so
the row implies the margin.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.formulation import row_signs
from covert_nmpc.model.polygon import casadi_ops, max_lower
from covert_nmpc.model.specs.base import MIN_SCALE, Judged, Layer, UavHorizonConstraint

#: Width (m) of the smooth maximum over the nodes in the NLP's rows.
SMOOTH_WIDTH = 5.0


def sensing_offsets(instance) -> np.ndarray:
    """``(N, M)`` m_hj = s_h (D_h + Delta_j): what the robust row adds to d_hj."""
    s = row_signs(instance)[:, None]
    return s * (np.asarray(instance.uav_margins, dtype=float)[:, None] + np.asarray(instance.node_margins, dtype=float)[None, :])


def sensing_margin(distances: np.ndarray, instance, h) -> np.ndarray:
    """Margins ``(..., L)`` from distances ``(..., M, L)`` of UAVs ``h`` (index or
    broadcastable array against ``distances[..., 0, 0]``)."""
    offsets = sensing_offsets(instance)[np.asarray(h)]  # (..., M)
    return np.max(instance.keep_in_sensing_range - distances - offsets[..., None], axis=-2)


class SensingRange(UavHorizonConstraint):
    name = "sensing_range"
    unit = "m"
    layer = Layer.SURVEILLANCE
    weight_field = "sensing_range_per_m"
    judged = Judged.INSTANT
    metric = "sensing_range_violations"
    metric_label = "instants beyond sensing range"

    def active(self, instance):
        return instance.keep_in_sensing_range is not None

    def leaf_margins(self, leaves, instance):
        return sensing_margin(leaves.d_future, instance, leaves.owner)

    def index(self, row, col, instance):
        return (row, col + 1)

    def vertex_ok(self, states, owner, l, instance, tol):
        nodes = instance.node_trajectories[:, l]  # (M, 3)
        d = np.linalg.norm(states[:, None, :3] - nodes[None], axis=-1)  # (V, M)
        offsets = sensing_offsets(instance)[np.asarray(owner)]  # (V, M) or (M,)
        return np.max(instance.keep_in_sensing_range - d - offsets, axis=-1) >= -tol

    # NLP: sr_R () = R, sr_m (N, M) = m_hj, sr_inv () = 1 / max(R, 1 m)
    def nlp_key(self, instance):
        return True if self.active(instance) else None

    def nlp_present(self, shape):
        return shape.key(self.name) is not None

    def nlp_blocks(self, shape):
        return (("sr_R", ()), ("sr_m", (shape.n_uavs, shape.n_nodes)), ("sr_inv", ()))

    def nlp_values(self, instance, shape):
        R = instance.keep_in_sensing_range
        return {"sr_R": np.array(R), "sr_m": sensing_offsets(instance), "sr_inv": np.array(1.0 / max(R, MIN_SCALE))}

    def nlp_path_rows(self, stage, P, shape):
        """Per UAV h: [smooth max_j (R - d_hj - m_hj)] / R."""
        import casadi as ca

        ops = casadi_ops()
        rows = []
        for h, d in enumerate(stage.distances):
            values = [P.get("sr_R") - d[j] - P.get("sr_m", h, j) for j in range(len(d))]
            rows.append(max_lower(values, ops, SMOOTH_WIDTH) * P.get("sr_inv"))
        return ca.vertcat(*rows)


SENSING_RANGE = SensingRange()
