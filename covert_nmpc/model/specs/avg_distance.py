"""Average distance (12), robust (20): (1/L) sum_l d_hj(l) >= S_h + D_h + E_j.

Margins in metres, per UAV h and node j: a constraint on one UAV's whole track, so the
tree search tests it on leaves, not vertices. Two rules
(:class:`~covert_nmpc.model.history.AvgConstraint`, docs/model.md section 5):

* ``horizon`` (the paper's): one margin per (h, j), mean_{l=1..L} d_hj - (S_h + D_h + E_j);
* ``rolling``: one margin per (h, j) and window of W = ``params.avg_window`` instants
  ending at l = 1..L (those whose flown instants are all in the instance's history):
  (1/W) sum over the window of the lower bounds d_hj(t) - D_h(t) - E_j(t), minus S_h,
  the flown instants t <= 0 with the positions and margins the planner estimated then.

In the NLP one row per (h, j) on the horizon's distance sums, or per (h, j) and window
end l = 1..L (windows not kept get the lower bound -inf). On the truth every window of
W flown instants is judged, and a window where some UAV is too close on average counts
in ``avg_distance_windows_violated``.
In the consistent formulation another UAV's rows are loosened instead (S_h - D_h - E_j,
and d + D + E per instant in the rolling windows: :func:`~covert_nmpc.model.formulation.row_signs`):
that UAV keeps (12) itself, so its estimated distances keep the loosened one.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.errors import InputError
from covert_nmpc.model.formulation import row_signs
from covert_nmpc.model.history import AvgConstraint, rolling_window_ends
from covert_nmpc.model.specs.base import MIN_SCALE, Judged, Layer, UavHorizonConstraint

#: NLP key of the rolling rule (with W); the horizon rule has none (its NLP is the paper's)
ROLLING_KEY = "rolling"


def avg_distance_margin(d_future: np.ndarray, instance, h) -> np.ndarray:
    """Average-distance margin (12)/(20) of UAV ``h`` over the horizon.

    ``d_future (..., M, L)`` are its distances to the nodes at l = 1..L; returns
    ``(..., M)``: mean_l d_hj - (S_h + D_h + E_j). ``h`` may be an array of UAV indices
    ``(N,)`` for distances ``(..., N, M, L)``. The margins' sign is the formulation's
    (:func:`~covert_nmpc.model.formulation.row_signs`).
    """
    D = np.asarray(instance.uav_margins[h], dtype=float)[..., None]
    S = np.asarray(instance.uav_S[h], dtype=float)[..., None]
    sign = np.asarray(row_signs(instance)[h], dtype=float)[..., None]
    return np.mean(d_future, axis=-1) - (S + sign * (D + instance.node_margins_mean()))


def window_ends(instance) -> range:
    """Ends l of the rolling windows an instance's plan keeps."""
    return rolling_window_ends(instance.params.W, instance.L, instance.avg_history.length)


def rolling_margins(d_future: np.ndarray, instance, h) -> np.ndarray:
    """Rolling-window margins of UAV ``h``: ``(..., M, E)`` for the E window ends of
    :func:`window_ends` (arguments as :func:`avg_distance_margin`).

    The margin of the window ending at l is (1/W) sum_{t=l-W+1..l} b_hj(t) - S_h with the
    lower bounds b_hj(t) = d_hj(t) - s_h (D_h + E_j) of the plan (s_h the formulation's sign) (t >= 1, this step's margins)
    and those of the history (t <= 0, the margins then).
    """
    W = instance.params.W
    history = instance.avg_history
    H = history.length
    signs = row_signs(instance)
    D = np.asarray(instance.uav_margins[h], dtype=float)[..., None, None]
    S = np.asarray(instance.uav_S[h], dtype=float)[..., None, None]
    sign = np.asarray(signs[h], dtype=float)[..., None, None]
    future = d_future - sign * (D + instance.node_margins_ahead()[:, 1:])  # (..., M, L)
    past = history.lower_bounds(signs)[h]  # (..., M, H)
    shape = np.broadcast_shapes(future.shape[:-1], past.shape[:-1])
    lower = np.concatenate([np.broadcast_to(past, shape + (H,)), np.broadcast_to(future, shape + (future.shape[-1],))], axis=-1)
    ends = window_ends(instance)
    if not len(ends):
        return np.zeros(shape + (0,))
    sums = np.stack([np.sum(lower[..., H + l - W : H + l], axis=-1) for l in ends], axis=-1)
    return sums / W - S


class AvgDistance(UavHorizonConstraint):
    name = "avg_distance"
    unit = "m"
    layer = Layer.AVERAGE_DISTANCE
    weight_field = "avg_distance_per_m"
    judged = Judged.WINDOW
    metric = "avg_distance_windows_violated"
    metric_label = "avg-distance windows violated"
    min_margin_metric = "avg_distance_min_margin_m"

    def leaf_margins(self, leaves, instance):
        if instance.avg_constraint is AvgConstraint.HORIZON:
            return avg_distance_margin(leaves.d_future, instance, leaves.owner)
        m = rolling_margins(leaves.d_future, instance, leaves.owner)  # (..., M, E), node major
        return m.reshape(m.shape[:-2] + (m.shape[-2] * m.shape[-1],))

    def index(self, row, col, instance):
        """(h, j) of the horizon rule; (h, j, l) of the rolling window ending at l."""
        if instance.avg_constraint is AvgConstraint.HORIZON:
            return (row, col)
        ends = window_ends(instance)
        j, e = divmod(col, len(ends))
        return (row, j, ends[e])

    # -- NLP -----------------------------------------------------------------------------
    # horizon: avg_thr (N, M) = S_h + D_h + E_j and its scale avg_inv = 1 / max(., 1 m);
    # rolling: avg_const (N, M, L), the part of window l's margin that is not a planned
    # distance, and the same scale avg_inv
    def nlp_key(self, instance):
        if instance.avg_constraint is AvgConstraint.HORIZON:
            return None
        return (ROLLING_KEY, instance.params.W)

    def nlp_blocks(self, shape):
        N, M = shape.n_uavs, shape.n_nodes
        if shape.key(self.name) is None:
            return (("avg_thr", (N, M)), ("avg_inv", (N, M)))
        return (("avg_const", (N, M, shape.L)), ("avg_inv", (N, M)))

    def nlp_values(self, instance, shape):
        signs = row_signs(instance)
        DE = signs[:, None] * (instance.uav_margins[:, None] + instance.node_margins[None, :])
        thr = instance.uav_S[:, None] + signs[:, None] * (instance.uav_margins[:, None] + instance.node_margins_mean()[None, :])
        inv = 1.0 / np.maximum(thr, MIN_SCALE)
        if shape.key(self.name) is None:
            return {"avg_thr": thr, "avg_inv": inv}
        W, L = instance.params.W, instance.L
        history = instance.avg_history
        H = history.length
        past = history.lower_bounds(signs)  # (N, M, H)
        const = np.zeros((instance.n_uavs, instance.n_nodes, L))
        for l in window_ends(instance):
            planned = min(l, W)  # instants max(1, l-W+1)..l of the plan
            flown = np.sum(past[..., H + l - W : H], axis=-1) if W > l else 0.0
            margins = planned * DE
            if instance.node_prediction_growth:  # E_j(t) = E_j + g t over the planned instants
                margins = margins + signs[:, None] * instance.node_prediction_growth * sum(range(l - planned + 1, l + 1))
            const[..., l - 1] = (flown - margins) / W - instance.uav_S[:, None]
        return {"avg_const": const, "avg_inv": inv}

    def nlp_horizon_rows(self, horizon, P, shape):
        """horizon: one row per (h, j), h major, (mean_l d_hj - thr) / max(thr, 1 m);
        rolling: one per (h, j, l), (sum_{planned t} d_hj(t) / W + avg_const) / max(thr, 1 m)."""
        import casadi as ca

        N, M = shape.n_uavs, shape.n_nodes
        rows = []
        rolling = shape.key(self.name)
        if rolling is not None and horizon.stage_distances is None:
            raise InputError("avg_constraint", "rolling windows span stages: the stage-wise NLP (solver fatrop) cannot hold them; use solver ipopt")
        for h in range(N):
            for j in range(M):
                if rolling is None:
                    mean = horizon.distance_sums[h * M + j] / shape.L
                    rows.append((mean - P.get("avg_thr", h, j)) * P.get("avg_inv", h, j))
                    continue
                W = rolling[1]
                for l in range(1, shape.L + 1):
                    planned = sum(horizon.stage_distances[t - 1][h * M + j] for t in range(max(1, l - W + 1), l + 1))
                    rows.append((planned / W + P.get("avg_const", h, j, l - 1)) * P.get("avg_inv", h, j))
        return ca.vertcat(*rows)

    def nlp_bounds(self, instance, l, size, backoff):
        lower = np.full(size, backoff)
        if instance.avg_constraint is AvgConstraint.ROLLING:
            kept = np.zeros(instance.L, dtype=bool)
            kept[np.array(list(window_ends(instance)), dtype=int) - 1] = True
            lower = np.where(np.tile(kept, size // instance.L), backoff, -np.inf)
        return lower, np.full(size, np.inf)


AVG_DISTANCE = AvgDistance()
