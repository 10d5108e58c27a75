"""Seeding across horizons: a plan of one horizon as the start of a search at another.

The hybrid (:mod:`covert_nmpc.nmpc.hybrid`) may run its tree part at a shorter horizon
than its NMPC part (``[planner.hybrid] tree_horizon``): the grid has K^L sequences per
UAV, so the exact tree search stops at a few slots where the NMPC plans ten or more.

- NMPC -> tree: the NMPC's plan, cut to the tree's first ``tree_horizon`` slots
  (:func:`cut_plan`), is projected onto the grid and, when that combination is
  feasible, is tree-exact's first incumbent on the same step planned over those slots
  (:func:`short_instance`). The grid optimum is the same with or without it.
- tree -> NMPC: the tree's plan fills the first slots of the NMPC's start and a tail
  fills the rest (:func:`extend_plan`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from covert_nmpc.model import PlanningInstance


def short_instance(instance: PlanningInstance, horizon: int) -> PlanningInstance:
    """The same planning step over its first ``horizon`` slots, the window W of the
    average distance (12) kept (as :func:`~covert_nmpc.planners.horizon.planning_params`
    keeps it): ``instance`` itself when it is that long."""
    if horizon >= instance.L:
        return instance
    cut = instance.cut(horizon)
    return cut.replace(params=replace(cut.params, avg_window=instance.params.W))


def cut_plan(controls: np.ndarray | None, horizon: int) -> np.ndarray | None:
    """The first ``horizon`` slots of a plan ``(N, L, 3)`` (None stays None)."""
    return None if controls is None else np.asarray(controls, dtype=float)[:, :horizon]


def extend_plan(controls: np.ndarray, L: int, tail: np.ndarray | None = None) -> np.ndarray:
    """A plan ``(N, L_short, 3)`` as the first slots of a plan of ``L`` slots: the rest
    from ``tail (N, L, 3)`` (its slots L_short..L-1), else each UAV's last command held."""
    controls = np.asarray(controls, dtype=float)
    short = controls.shape[1]
    if short >= L:
        return controls[:, :L]
    if tail is not None and np.shape(tail) == (controls.shape[0], L, 3):
        rest = np.asarray(tail, dtype=float)[:, short:]
    else:
        rest = np.repeat(controls[:, -1:], L - short, axis=1)
    return np.concatenate([controls, rest], axis=1)
