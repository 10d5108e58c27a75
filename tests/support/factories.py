"""Small factories of planning instances shared by the tests."""

from __future__ import annotations

import numpy as np

from comparisons.experiments.instances import random_instance
from covert_nmpc.model import ModelParams, PlanningInstance

__all__ = ["bare_preset_text", "hand_instance", "paper_params", "random_instance", "stationary_nodes"]


def paper_params(**changes) -> ModelParams:
    """The paper's parameters with the project's closing link budget (P0 = -20 dB)."""
    return ModelParams(**changes)


def stationary_nodes(params: ModelParams, xy) -> np.ndarray:
    """``(M, L+1, 3)`` trajectories of nodes that stay at the ground points ``xy (M, 2)``."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    traj = np.zeros((xy.shape[0], params.L + 1, 3))
    traj[..., :2] = xy[:, None, :]
    return traj


def hand_instance(
    params: ModelParams,
    uav_states,
    node_trajectories,
    S=None,
    uav_margins=None,
    node_margins=None,
    planner: int = 0,
    **extra,
) -> PlanningInstance:
    """A planning instance from explicit arrays; S defaults to 160, 140, ..., margins to 0."""
    states = np.asarray(uav_states, dtype=float).reshape(-1, 5)
    traj = np.asarray(node_trajectories, dtype=float)
    n, m = states.shape[0], traj.shape[0]
    S = np.array([160.0, 140.0, 120.0, 130.0][:n] + [150.0] * max(0, n - 4)) if S is None else S
    uav_margins = np.zeros(n) if uav_margins is None else uav_margins
    node_margins = np.zeros(m) if node_margins is None else node_margins
    return PlanningInstance(params, planner, states, S, uav_margins, traj, node_margins, **extra)


def options_with_memory_limit(backend: str, gib: float):
    """The default options of ``backend`` but its memory limit, set where its options
    class keeps it (``MEMORY_LIMIT_KEY``: the NMPC's ``build.memory_limit_gib``)."""
    from covert_nmpc.config.tables import load_table
    from covert_nmpc.planners.registry import get_backend

    cls = get_backend(backend).options_type
    *tables, key = getattr(cls, "MEMORY_LIMIT_KEY", "memory_limit_gib").split(".")
    table: dict = {key: gib}
    for name in reversed(tables):
        table = {name: table}
    return load_table(cls, table, f"planner.{backend}")


def bare_preset_text(name: str) -> str:
    """The preset's text without its backend option tables (``[planner.<backend>]`` and
    their sub-tables), so that a test can append its own: what a preset sets for one
    backend (the NMPC's horizon, say) is the preset's, not what such a test is about."""
    from covert_nmpc.config.scenario import preset_text

    kept, skipping = [], False
    for line in preset_text(name).splitlines(keepends=True):
        if line.startswith("["):
            skipping = line.startswith("[planner.")
        if not skipping:
            kept.append(line)
    return "".join(kept)
