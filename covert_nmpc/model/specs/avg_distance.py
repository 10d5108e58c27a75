"""Average distance (12), robust (20): (1/L) sum_l d_hj(l) >= S_h + D_h + E_j.

Margin mean_l d_hj - (S_h + D_h + E_j) in metres, per UAV h and node j: a constraint on
one UAV's whole track, so the tree search tests it on leaves, not vertices. In the NLP
one row per (h, j) on the horizon's distance sums; on the truth every window of L flown
instants is judged, and a window where some UAV is too close on average counts in
``avg_distance_windows_violated``. In the consistent formulation another UAV's row is
loosened instead, S_h - D_h - E_j (:func:`~covert_nmpc.model.formulation.row_signs`):
that UAV keeps (12) itself, so its estimated distances keep the loosened one.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.formulation import row_signs
from covert_nmpc.model.specs.base import MIN_SCALE, Judged, UavHorizonConstraint


def avg_distance_margin(d_future: np.ndarray, instance, h) -> np.ndarray:
    """Average-distance margin (12)/(20) of UAV ``h``.

    ``d_future (..., M, L)`` are its distances to the nodes at l = 1..L; returns
    ``(..., M)``: mean_l d_hj - (S_h + D_h + E_j). ``h`` may be an array of UAV indices
    ``(N,)`` for distances ``(..., N, M, L)``. The margins' sign is the formulation's
    (:func:`~covert_nmpc.model.formulation.row_signs`).
    """
    D = np.asarray(instance.uav_margins[h], dtype=float)[..., None]
    S = np.asarray(instance.uav_S[h], dtype=float)[..., None]
    sign = np.asarray(row_signs(instance)[h], dtype=float)[..., None]
    return np.mean(d_future, axis=-1) - (S + sign * (D + instance.node_margins))


class AvgDistance(UavHorizonConstraint):
    name = "avg_distance"
    unit = "m"
    weight_field = "avg_distance_per_m"
    judged = Judged.WINDOW
    metric = "avg_distance_windows_violated"
    min_margin_metric = "avg_distance_min_margin_m"

    def leaf_margins(self, leaves, instance):
        return avg_distance_margin(leaves.d_future, instance, leaves.owner)

    # NLP: avg_thr (N, M) = S_h +- (D_h + E_j) and its scale avg_inv = 1 / max(., 1 m)
    def nlp_blocks(self, shape):
        return (("avg_thr", (shape.n_uavs, shape.n_nodes)), ("avg_inv", (shape.n_uavs, shape.n_nodes)))

    def nlp_values(self, instance, shape):
        thr = instance.uav_S[:, None] + row_signs(instance)[:, None] * (instance.uav_margins[:, None] + instance.node_margins[None, :])
        return {"avg_thr": thr, "avg_inv": 1.0 / np.maximum(thr, MIN_SCALE)}

    def nlp_horizon_rows(self, horizon, P, shape):
        """One row per (h, j), h major, from the distance sums: (mean_l d_hj - thr) / max(thr, 1 m)."""
        import casadi as ca

        rows = []
        for h in range(shape.n_uavs):
            for j in range(shape.n_nodes):
                mean = horizon.distance_sums[h * shape.n_nodes + j] / shape.L
                rows.append((mean - P.get("avg_thr", h, j)) * P.get("avg_inv", h, j))
        return ca.vertcat(*rows)


AVG_DISTANCE = AvgDistance()
