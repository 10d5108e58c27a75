"""Generated planning instances for studies and tests (library code).

:func:`random_instance` draws a plausible planning step of UAV ``planner``: ground
nodes near the origin moving slowly, UAVs on a ring around them inside the altitude
band, random headings, and (robust) error margins of the size of the paper's bounds.
The scaling study (:mod:`comparisons.experiments.scaling`) plans on these; the tests import them
through ``tests/support/factories.py``. Not every instance is feasible.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model import ModelParams, PlanningInstance

#: Average-distance thresholds S_h given to UAVs 0, 1, 2, ... (S_1..S_3 of the paper first).
DEFAULT_S = (160.0, 140.0, 120.0, 130.0, 150.0, 125.0, 135.0, 145.0)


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

    ``radius`` (m) bounds the horizontal UAV-centre distance, ``node_speed`` (m/s) is the
    nodes' common speed (each gets up to 1 m/s more per axis). With ``robust`` the UAV
    margins are drawn in [5, 20] m (0 for the planner) and node margins in [5, 25] m;
    otherwise all margins are 0 (the nominal problem).
    """
    if n_uavs < 1 or n_nodes < 1:
        raise ValueError(f"need n_uavs >= 1 and n_nodes >= 1, got {n_uavs} and {n_nodes}")
    p = params or ModelParams()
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
    S = np.array([DEFAULT_S[h % len(DEFAULT_S)] for h in range(n_uavs)])
    if robust:
        umargin = rng.uniform(5, 20, n_uavs)
        umargin[planner] = 0.0
        nmargin = rng.uniform(5, 25, n_nodes)
    else:
        umargin = np.zeros(n_uavs)
        nmargin = np.zeros(n_nodes)
    return PlanningInstance(p, planner, states, S, umargin, traj, nmargin)
