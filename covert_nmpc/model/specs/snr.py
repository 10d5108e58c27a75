"""Surveillance (7), robust (18): sum_h f(d_hj(l) + D_h + E_j(l)) >= C s_j(l).

E_j(l) = E_j + g l with the instance's ``node_prediction_growth`` g (E_j throughout when
g = 0: :meth:`~covert_nmpc.model.PlanningInstance.node_margins_ahead`).

Margin 10 log10(sum_h f(d_hj + D_h + E_j)) - C_dB in dB, per node j and instant l =
1..L; +inf where node j is silent (s_j(l) = 0: no constraint, Remark II.1). A sum over
the UAVs of per-UAV terms f(d_hj + D_h + E_j) (linear), summed in the order h = 0..N-1
everywhere: the tree search keeps each candidate's terms and bounds the sums. In the NLP
one row per node and stage, log(sum_h f) - log C >= 0. On the truth an instant where a
transmitting node is below C counts in ``slots_below_C``.
"""

from __future__ import annotations

import math

import numpy as np

from covert_nmpc.model.channel import snr, snr_casadi
from covert_nmpc.model.specs.base import Layer, SumConstraint
from covert_nmpc.model.tolerance import FEASIBILITY_TOL

#: NLP key of the SNR with node margins that grow over the horizon
GROWTH_KEY = "growing-node-margins"


def snr_terms(d_future: np.ndarray, instance, h) -> np.ndarray:
    """UAV ``h``'s worst-case terms f(d_hj + D_h + E_j) of (18), linear, shape of ``d_future (..., M, L)``.

    F_j(l) of (18) is the sum of these terms over the UAVs, in the order h = 0..N-1.
    ``h`` may be an array of UAV indices ``(N,)`` for distances ``(..., N, M, L)``.
    """
    extra = np.asarray(instance.uav_margins[h], dtype=float)[..., None, None] + instance.node_margins_ahead()[:, 1:]
    return snr(d_future + extra, instance.params)


def snr_floor(instance, tol: float | None = None) -> float:
    """Smallest linear F_j that passes the SNR check (7)/(18) with tolerance ``tol`` (dB;
    default the shared checker's)."""
    if tol is None:
        tol = FEASIBILITY_TOL
    return float(10.0 ** ((instance.params.C_db - tol) / 10.0))


class Snr(SumConstraint):
    name = "snr"
    unit = "dB"
    layer = Layer.SURVEILLANCE
    weight_field = "snr_per_db"
    metric = "slots_below_C"
    metric_label = "slots below C"

    def terms(self, leaves, instance):
        return snr_terms(leaves.d_future, instance, leaves.owner)

    def sum_margins(self, total, instance):
        with np.errstate(divide="ignore"):
            margin = 10.0 * np.log10(total) - instance.params.C_db
        return np.where(instance.transmitting[:, 1:] > 0, margin, np.inf)  # silent: no constraint

    def floor(self, instance, tol):
        return snr_floor(instance, tol)

    def columns(self, instance):
        return np.argwhere(instance.transmitting[:, 1:] > 0)

    # NLP: snr_shift (N, M) = D_h + E_j, or (N, M, L) = D_h + E_j(l) with a prediction
    # growth (key GROWTH_KEY), gain, log_C and a (also used by the first-step SNR)
    def nlp_key(self, instance):
        return GROWTH_KEY if instance.node_prediction_growth > 0 else None

    def nlp_blocks(self, shape):
        shift = (shape.n_uavs, shape.n_nodes) if shape.key(self.name) is None else (shape.n_uavs, shape.n_nodes, shape.L)
        return (("snr_shift", shift), ("gain", ()), ("log_C", ()), ("a", ()))

    def nlp_values(self, instance, shape):
        p = instance.params
        if shape.key(self.name) is None:
            shift = instance.uav_margins[:, None] + instance.node_margins[None, :]
        else:
            shift = instance.uav_margins[:, None, None] + instance.node_margins_ahead()[None, :, 1:]
        return {
            "snr_shift": shift,
            "gain": np.array(p.link_gain),
            "log_C": np.array(math.log(p.C)),
            "a": np.array(p.a),
        }

    def nlp_path_rows(self, stage, P, shape):
        """One row per node: log(sum_h f(d_hj + D_h + E_j)) - log C."""
        import casadi as ca

        gain, a, log_C = P.get("gain"), P.get("a"), P.get("log_C")
        d = stage.distances
        rows = []
        for j in range(shape.n_nodes):
            total = sum(snr_casadi(d[h][j] + snr_shift(P, shape, h, j, stage.l), gain, a) for h in range(len(d)))
            rows.append(ca.log(total) - log_C)
        return ca.vertcat(*rows)

    def nlp_bounds(self, instance, l, size, backoff):
        """A silent node-slot keeps its row with lower bound -inf (the schedule is a parameter)."""
        return np.where(instance.transmitting[:, l] > 0, backoff, -np.inf), np.full(size, np.inf)


def snr_shift(P, shape, h: int, j: int, l: int):
    """The NLP parameter D_h + E_j(l) of stage l (the SNR's block ``snr_shift``)."""
    if shape.key(SNR.name) is None:
        return P.get("snr.snr_shift", h, j)  # named in full: first-step safety reads it too
    return P.get("snr.snr_shift", h, j, l - 1)


SNR = Snr()
