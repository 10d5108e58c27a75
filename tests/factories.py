"""Small factories of planning instances shared by the tests and benchmarks."""

from __future__ import annotations

import numpy as np

from covert_nmpc.model import ModelParams, PlanningInstance


def paper_params(**changes) -> ModelParams:
    """The paper's parameters with the project's closing link budget (P0 = -20 dB)."""
    return ModelParams(**changes)


def random_instance(
    rng: np.random.Generator,
    n_uavs: int = 2,
    n_nodes: int = 2,
    params: ModelParams | None = None,
    robust: bool = True,
    planner: int = 0,
    radius: tuple[float, float] = (180.0, 300.0),
    node_speed: float = 5.0,
) -> PlanningInstance:
    """A plausible planning step: nodes near the origin moving slowly, UAVs on a ring
    around them at an altitude inside the band, headings random.

    Not every such instance is feasible; tests that need both kinds draw many.
    """
    p = params or paper_params()
    L = p.L
    centre = rng.uniform(-30, 30, size=2)
    node_xy0 = centre + rng.uniform(-40, 40, size=(n_nodes, 2))
    heading = rng.uniform(-np.pi, np.pi)
    vel = node_speed * np.array([np.cos(heading), np.sin(heading)]) + rng.uniform(-1, 1, size=(n_nodes, 2))
    t = np.arange(L + 1) * p.tau
    traj = np.zeros((n_nodes, L + 1, 3))
    traj[..., :2] = node_xy0[:, None, :] + vel[:, None, :] * t[None, :, None]
    angles = rng.uniform(-np.pi, np.pi) + 2 * np.pi * np.arange(n_uavs) / n_uavs + rng.uniform(-0.3, 0.3, n_uavs)
    r = rng.uniform(*radius, size=n_uavs)
    states = np.zeros((n_uavs, 5))
    states[:, 0] = centre[0] + r * np.cos(angles)
    states[:, 1] = centre[1] + r * np.sin(angles)
    states[:, 2] = rng.uniform(p.Z_min + 40, p.Z_max - 40, n_uavs)
    states[:, 3] = rng.uniform(-0.2, 0.2, n_uavs)
    states[:, 4] = rng.uniform(-np.pi, np.pi, n_uavs)
    S = np.array([160.0, 140.0, 120.0, 130.0, 150.0, 125.0, 135.0, 145.0] * 4)[:n_uavs]
    if robust:
        umargin = rng.uniform(5, 20, n_uavs)
        umargin[planner] = 0.0
        nmargin = rng.uniform(5, 25, n_nodes)
    else:
        umargin = np.zeros(n_uavs)
        nmargin = np.zeros(n_nodes)
    return PlanningInstance(p, planner, states, S, umargin, traj, nmargin)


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
