"""First-step safety (docs/model.md section 10): the planner's own position after slot
1 against what each other UAV might reach in that slot (its P points: the K grid
positions, or the centre of its reachable ball, with the ball's radius r_h).

    collision   ||p_i(1) - p_h^k|| >= S_0 + D_h + r_h        (N-1) P margins, m
    SNR         f(d_ij(1) + E_j) + W_j >= C s_j(1)            M margins, dB

(formulas in :mod:`covert_nmpc.model.first_step`). Active with ``first_step_safe``
(grid or reachable). The tree search removes the planner's unsafe first commands from
its own tree; the NLP has rows on the planner's slot-1 position only (planner and P are
part of the NLP's shape). They speak of what the others might do in one planning step, so they
are not judged on the truth (the truth's collision and SNR are).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from covert_nmpc.model.channel import snr_casadi
from covert_nmpc.model.control_grid import ControlGrid
from covert_nmpc.model.first_step import FirstStepMode, first_step_collision_margins, first_step_obstacles, first_step_snr_margins, others_worst_snr
from covert_nmpc.model.specs.snr import snr_shift
from covert_nmpc.model.specs.base import MIN_SCALE, Layer, PlannerConstraint


class FirstStep(PlannerConstraint):
    """What both first-step constraints share: active with ``first_step_safe``; in the NLP,
    rows at stage 1 only, on an NLP keyed by the planner and the grid size K. Its margins
    are ``margins_of(instance, own_position)``."""

    def __init__(self, name: str, unit: str, layer: Layer, weight_field: str, margins_of: Callable[..., np.ndarray]) -> None:
        self.name, self.unit, self.layer, self.weight_field = name, unit, layer, weight_field
        self._margins_of = margins_of

    def first_margins(self, own_position, instance):
        return self._margins_of(instance, own_position)

    def active(self, instance):
        return instance.first_step_safe

    def nlp_key(self, instance):
        """(planner, P): P = K grid points per other UAV, or 1 (the reachable ball's centre);
        None with one UAV, whose first-step SNR rows are the SNR rows of l = 1."""
        if not instance.first_step_safe or instance.n_uavs == 1:
            return None
        points = 1 if instance.first_step_safe is FirstStepMode.REACHABLE else ControlGrid(instance.params).size
        return (int(instance.planner), points)

    def nlp_present(self, shape):
        return shape.key(self.name) is not None

    def _others(self, instance) -> np.ndarray:
        return np.array([h for h in range(instance.n_uavs) if h != instance.planner], dtype=int)


class FirstStepCollision(FirstStep):
    """||p_i(1) - p_h^k|| >= S_0 + D_h + r_h for every other UAV h and point k; NLP blocks
    fs_pos (N-1, P, 3) = p_h^k, fs_r2 (N-1,) = (S_0 + D_h + r_h)^2 and fs_inv = 1 / max(., 1 m^2)."""

    def _radius(self, instance) -> tuple[np.ndarray, np.ndarray]:
        points, extra = first_step_obstacles(instance)
        others = self._others(instance)
        return points[others], instance.params.S0 + instance.uav_margins[others] + extra[others]

    def nlp_blocks(self, shape):
        _, K = shape.key(self.name)
        return (("fs_pos", (shape.n_uavs - 1, K, 3)), ("fs_r2", (shape.n_uavs - 1,)), ("fs_inv", (shape.n_uavs - 1,)))

    def nlp_values(self, instance, shape):
        points, radius = self._radius(instance)
        return {"fs_pos": points, "fs_r2": radius**2, "fs_inv": 1.0 / np.maximum(radius, MIN_SCALE) ** 2}

    def nlp_path_rows(self, stage, P, shape):
        """At l = 1: (|p_i(1) - p_h^k|^2 - r_h^2) / max(r_h, 1 m)^2, others in index order,
        commands in grid order (as :func:`first_step_collision_margins` orders them)."""
        import casadi as ca

        if stage.l != 1:
            return None
        i, K = shape.key(self.name)
        own = stage.positions[i]
        rows = []
        for a in range(shape.n_uavs - 1):
            r2, inv = P.get("fs_r2", a), P.get("fs_inv", a)
            rows += [(ca.sumsqr(own - P.get("fs_pos", a, k)) - r2) * inv for k in range(K)]
        return ca.vertcat(*rows)

    def nlp_bounds(self, instance, l, size, backoff):
        _, radius = self._radius(instance)
        return np.repeat(np.where(radius > 0, backoff, -np.inf), size // radius.size), np.full(size, np.inf)


class FirstStepSnr(FirstStep):
    """f(d_ij(1) + E_j) + W_j >= C s_j(1); NLP block fs_worst (M,) = W_j (the SNR's blocks for the rest)."""

    def nlp_blocks(self, shape):
        return (("fs_worst", (shape.n_nodes,)),)

    def nlp_values(self, instance, shape):
        return {"fs_worst": others_worst_snr(instance)}

    def nlp_path_rows(self, stage, P, shape):
        """At l = 1: log(f(d_ij(1) + E_j) + W_j) - log C per node (snr_shift[i, j] = E_j: D_i = 0)."""
        import casadi as ca

        if stage.l != 1:
            return None
        i, _ = shape.key(self.name)
        gain, a, log_C = P.get("snr.gain"), P.get("snr.a"), P.get("snr.log_C")  # the SNR spec's link blocks
        d = stage.distances
        return ca.vertcat(*[ca.log(snr_casadi(d[i][j] + snr_shift(P, shape, i, j, 1), gain, a) + P.get("fs_worst", j)) - log_C for j in range(shape.n_nodes)])

    def nlp_bounds(self, instance, l, size, backoff):
        return np.where(instance.transmitting[:, 1] > 0, backoff, -np.inf), np.full(size, np.inf)


FIRST_STEP_COLLISION = FirstStepCollision("first_step_collision", "m", Layer.SAFETY, "collision_per_m", first_step_collision_margins)
FIRST_STEP_SNR = FirstStepSnr("first_step_snr", "dB", Layer.SURVEILLANCE, "snr_per_db", first_step_snr_margins)
