"""The disguise term of the objective, (10)/(13): J = sum_h w_h sum_l lambda^l sum_j g_hj(l).

Slot l's unweighted part for UAV h is sum_j lambda^l g_hj(l), g_hj(l) = kappa
|wrap(gamma_hj(l) - gamma_hj(l-1))| + |d_hj(l) - d_hj(l-1)| from the bearings and
distances at the slot's two ends (:func:`~covert_nmpc.model.disguise.slot_disguise`,
nodes summed in order j = 0..M-1 by :func:`~covert_nmpc.model.disguise.slot_share`);
the weights are w_h (1/S_h by default, docs/model.md section 4).

**The NLP's surrogate** (docs/nmpc.md). |dgamma| is the angle between the consecutive
horizontal node-minus-UAV vectors r1 = r(l-1), r2 = r(l): atan2(|r1 x r2|, r1 . r2),
which has no cut at +-pi (a bearing crossing +-pi is a small angle). It is not smooth
where a UAV is straight above a node (r = 0: the bearing is undefined and its gradient
grows like 1/|r|), and J likes such passes: the sum of |dd| over a pass grows as the
pass gets closer, while the bearing sweep stays pi. The NLP therefore uses the angle
between the 3-D vectors (r1, s) and (r2, s), s = ``softening`` (m):

    atan2(sqrt(|r1 x r2|^2 + s^2 |r1 - r2|^2 + e^2 (r1 . r2 + s^2)^2), r1 . r2 + s^2)

whose arguments never vanish together, so it is smooth everywhere (e = ``eps_angle``
rounds its minimum 0). For |r| >> s it is the horizontal angle, and with s = e = 0 it
is |dgamma| exactly. |dd| is sqrt(dd^2 + eps^2) (smooth mode) or s dd with s = sign(dd)
at the current guess, a parameter (sign-fix mode: a lower bound of |dd| tight at the
guess, maximised round after round). NLP blocks: weight (N, L) = w_h lambda^l, kappa,
and in sign-fix mode sign (N, M, L).
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.disguise import slot_disguise, slot_share
from covert_nmpc.model.params import ModelParams
from covert_nmpc.model.specs.objective import ObjectiveTerm, raw_share


def abs_bearing_change(rel_prev, rel_next, softening: float, smoothing: float):
    """Smooth surrogate of |wrap(gamma(l) - gamma(l-1))| of (13) (CasADi), see the module text."""
    import casadi as ca

    cross = rel_prev[0] * rel_next[1] - rel_prev[1] * rel_next[0]
    dot = rel_prev[0] * rel_next[0] + rel_prev[1] * rel_next[1] + softening**2
    diff = rel_next - rel_prev
    sine = ca.sqrt(cross * cross + softening**2 * ca.sumsqr(diff) + smoothing**2 * dot * dot)
    return ca.atan2(sine, dot)


class Disguise(ObjectiveTerm):
    name = "disguise"

    def weights(self, instance):
        return instance.objective_weights

    def part(self, slot, instance):
        p, l = instance.params, slot.l
        (gamma_prev, d_prev), (gamma, d) = slot.before.geometry, slot.after.geometry
        fade = p.horizon_weights[l - 1] if isinstance(l, int) else np.asarray(p.horizon_weights)[l - 1]  # lambda^l, per slot
        return slot_share(slot_disguise(gamma_prev, d_prev, gamma, d, p.kappa), fade)

    def nlp_blocks(self, shape, signs):
        blocks = (("weight", (shape.n_uavs, shape.L)), ("kappa", ()))
        return blocks + ((("sign", (shape.n_uavs, shape.n_nodes, shape.L)),) if signs else ())

    def nlp_values(self, instance, signs):
        p = instance.params
        values = {"weight": self.weights(instance)[:, None] * np.asarray(p.horizon_weights)[None, :], "kappa": np.array(p.kappa)}
        if signs:
            values["sign"] = np.ones((instance.n_uavs, instance.n_nodes, instance.L))  # set by the caller each round
        return values

    def nlp_stage(self, slot, P, surrogate):
        """sum_h sum_j w_h lambda^l (kappa |dgamma| + |dd|), both |.| by their surrogates."""
        import casadi as ca

        kappa, l = P.get("kappa"), slot.l
        eps2 = float(surrogate.eps) ** 2
        total = 0
        for h in range(len(slot.positions_before)):
            w = P.get("weight", h, l - 1)
            for j in range(len(slot.nodes_before)):
                rel_prev = slot.nodes_before[j][0:2] - slot.positions_before[h][0:2]
                rel_next = slot.nodes_after[j][0:2] - slot.positions_after[h][0:2]
                dd = slot.d_after[h][j] - slot.d_before[h][j]
                angle = abs_bearing_change(rel_prev, rel_next, surrogate.softening, surrogate.eps_angle)
                dist = ca.sqrt(dd * dd + eps2) if surrogate.smooth else P.get("sign", h, j, l - 1) * dd
                total = total + w * (kappa * angle + dist)
        return total


DISGUISE = Disguise()


# -- the disguise share of one UAV, outside an instance (the model's public helpers) --

def unweighted_share(uav_track: np.ndarray, node_track: np.ndarray, params: ModelParams) -> np.ndarray:
    """``sum_l sum_j lambda^l g_hj(l)`` of (13) for ``uav_track (..., L+1, 3+)``: shape ``(...)``.

    The disguise term's unweighted share (:mod:`covert_nmpc.model.specs.disguise_term`),
    summed as every share is (:func:`covert_nmpc.model.specs.objective.raw_share`).
    """
    track = np.asarray(uav_track, dtype=float)
    commands = np.full(track.shape[:-2] + (track.shape[-2] - 1, 3), np.nan)  # the term reads no command
    return raw_share(DISGUISE, track, commands, _TermInputs(np.asarray(node_track, dtype=float), params))  # type: ignore[arg-type]  # what the term reads of an instance


class _TermInputs:
    """What the disguise term reads of an instance: the node tracks and the parameters
    (no previous speeds)."""

    prev_speeds = None

    def __init__(self, node_trajectories: np.ndarray, params: ModelParams) -> None:
        self.node_trajectories = node_trajectories
        self.params = params


def uav_objective(
    uav_track: np.ndarray, node_track: np.ndarray, params: ModelParams, weight: float
) -> np.ndarray:
    """One UAV's share of (13): ``weight * sum_l sum_j lambda^l g_hj(l)``.

    ``uav_track (..., L+1, 3+)``, ``node_track (M, L+1, 3)``; returns shape ``(...)``.
    The objective J is the sum of these shares over the UAVs.
    """
    return weight * unweighted_share(uav_track, node_track, params)


def objective(
    uav_tracks: np.ndarray, node_track: np.ndarray, params: ModelParams, weights: np.ndarray
) -> float:
    """J of (13) for ``uav_tracks (N, L+1, 3+)`` with per-UAV ``weights (N,)``."""
    shares = [uav_objective(uav_tracks[h], node_track, params, float(weights[h])) for h in range(len(weights))]
    return float(np.sum(shares))
