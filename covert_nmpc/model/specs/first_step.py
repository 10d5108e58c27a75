"""First-step safety (docs/model.md section 10): the planner's own position after slot
1 against every grid command each other UAV might take in that slot.

    collision   ||p_i(1) - p_h^k|| >= S_0 + D_h              (N-1) K margins, m
    SNR         f(d_ij(1) + E_j) + W_j >= C s_j(1)            M margins, dB

(formulas in :mod:`covert_nmpc.model.first_step`). Active with ``first_step_safe``.
The tree search removes the planner's unsafe first commands from its own tree; the
NLP has rows on the planner's slot-1 position only (planner and grid size are part of
the NLP's shape). They speak of what the others might do in one planning step, so they
are not judged on the truth (the truth's collision and SNR are).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from covert_nmpc.model.first_step import first_step_collision_margins, first_step_snr_margins
from covert_nmpc.model.specs.base import PlannerConstraint


class FirstStep(PlannerConstraint):
    """One of the two first-step constraints: its margins are ``margins_of(instance, own_position)``."""

    def __init__(self, name: str, unit: str, weight_field: str, margins_of: Callable[..., np.ndarray]) -> None:
        self.name, self.unit, self.weight_field = name, unit, weight_field
        self._margins_of = margins_of

    def active(self, instance):
        return instance.first_step_safe

    def first_margins(self, own_position, instance):
        return self._margins_of(instance, own_position)


FIRST_STEP_COLLISION = FirstStep("first_step_collision", "m", "collision_per_m", first_step_collision_margins)
FIRST_STEP_SNR = FirstStep("first_step_snr", "dB", "snr_per_db", first_step_snr_margins)
