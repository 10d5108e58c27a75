"""Initial guesses of the NLP: the shifted previous plan, a given seed, multi-starts.

Every guess is a joint plan of commands ``(N, L, 3)``; the states of the
multiple-shooting NLP are filled in by rolling the plan out with the shared step
from the instance's states, so a guess starts with zero shooting gaps. The same
plans are also candidates of the final choice (the backend returns the best
feasible of the NLP results and these plans by the exact J).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from covert_nmpc.model import ControlGrid, PlanningInstance
from covert_nmpc.model.disguise import track_distances
from covert_nmpc.model.plan import into_box, plan_tracks, shifted, valid_plan
from covert_nmpc.nmpc.constraints import RowGroup
from covert_nmpc.nmpc.cost import signs_of
from covert_nmpc.nmpc.solver import Duals
from covert_nmpc.nmpc.variables import VarLayout
from covert_nmpc.planners.fallback import fallback_plan

__all__ = ["FALLBACK_START", "Start", "constant_grid_plans", "fallback_start", "initial_vector", "into_box", "shifted", "shifted_duals", "sign_parameters", "valid_plan"]


@dataclass(frozen=True)
class Start:
    """One initial guess and where it comes from (``seed``, ``shift``, ``grid k``);
    ``duals``: multipliers to start from with it (a primal-dual warm start), or None."""

    label: str
    controls: np.ndarray
    duals: Duals | None = None


#: label of the start from the shared fallback rule's grid plan
FALLBACK_START = "fallback rule"


def fallback_start(instance: PlanningInstance) -> Start:
    """The shared fallback rule's grid plan (safety first, feasible when it finds one):
    the cold start, and the retry when every other start failed."""
    controls, _, _ = fallback_plan(instance)
    return Start(FALLBACK_START, controls)


def shifted_duals(layout: VarLayout, groups: Sequence[RowGroup], duals: Duals) -> Duals:
    """The previous solve's multipliers moved one slot ahead, as :func:`shifted` moves its plan.

    Bound multipliers: those of U[l] and X[l] take the values of U[l+1] and X[l+1],
    the last stage keeps its own. Row multipliers: a block (kind, l) of the rows
    takes the values of the block (kind, l+1) (same kind and size), else keeps its
    own (the last stage, the average distance (20), the first-step rows).
    """
    L = layout.shape.L
    lam_x = np.array(duals.lam_x, dtype=float)
    old_x = np.asarray(duals.lam_x, dtype=float)
    for l in range(L):
        at, src = layout.u_offset(l), layout.u_offset(min(l + 1, L - 1))
        lam_x[at : at + layout.nu] = old_x[src : src + layout.nu]
    for l in range(0 if layout.stagewise else 1, L + 1):
        at, src = layout.x_offset(l), layout.x_offset(min(l + 1, L))
        lam_x[at : at + layout.nx] = old_x[src : src + layout.nx]
    blocks, at = {}, 0
    for grp in groups:
        blocks[(grp.kind, grp.l)] = (at, grp.size)
        at += grp.size
    old_g = np.asarray(duals.lam_g, dtype=float)
    lam_g = old_g.copy()
    for (kind, l), (at, size) in blocks.items():
        src, src_size = blocks.get((kind, l + 1), (at, size))
        if src_size == size:
            lam_g[at : at + size] = old_g[src : src + size]
    return Duals(lam_x, lam_g)


def constant_grid_plans(grid: ControlGrid, n_uavs: int, L: int, count: int) -> list[Start]:
    """``count`` distinct plans in which every UAV holds one grid command (14).

    Plan s gives UAV h the command order[(s + h) mod K], where ``order`` starts with
    straight level flight at full speed and then follows the index order of (14).
    """
    p = grid.params
    straight = grid.index(p.n_v, 0, 0)
    order = [straight] + [k for k in range(grid.size) if k != straight]
    out = []
    for s in range(min(count, grid.size)):
        picks = [order[(s + h) % grid.size] for h in range(n_uavs)]
        controls = np.repeat(grid.commands[picks][:, None, :], L, axis=1)
        out.append(Start(f"grid {picks[0]}", controls))
    return out


def initial_vector(layout: VarLayout, instance: PlanningInstance, controls: np.ndarray) -> np.ndarray:
    """The NLP's decision vector for a plan: commands and their rolled-out states."""
    tracks = plan_tracks(instance, controls)
    sums = None
    if layout.stagewise:
        d = track_distances(tracks, instance.node_trajectories)  # (N, M, L+1)
        partial = np.concatenate([np.zeros(d.shape[:2] + (1,)), np.cumsum(d[..., 1:], axis=-1)], axis=-1)
        sums = np.moveaxis(partial, -1, 0)  # (L+1, N, M)
    return layout.pack(controls, tracks, sums)


def sign_parameters(instance: PlanningInstance, controls: np.ndarray) -> np.ndarray:
    """Signs ``(N, M, L)`` of dd_hj(l) of (10) at a plan (shared model), for AbsMode.SIGN_FIX."""
    d = track_distances(plan_tracks(instance, controls), instance.node_trajectories)
    return signs_of(np.diff(d, axis=-1))
