"""Step S1 per UAV, with no shared information: estimates of the other UAVs and of the
nodes, node predictions over the horizon, and the margins of the robust constraints.

* :class:`BoundedEstimator` (the paper's): every slot, each estimate is the true value
  plus an error drawn uniformly in the ball of its bound (3-D for UAVs, 2-D on the
  ground for nodes); a node's predicted positions are its true future positions
  shifted by that slot's error (MODEL.md section 8).
* :class:`KalmanEstimator`: a filterpy constant-velocity Kalman filter per tracked
  object, updated from noisy position measurements; nodes are predicted by the filter.
  Margins are the configured bounds or k standard deviations of the predicted
  covariance.

UAV i always knows its own state exactly (D_ii = 0).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from covert_nmpc.config.scenario import ConstraintMode, EstimationMode, MarginSource, Scenario


@dataclass(frozen=True)
class Estimate:
    """What UAV i believes at one slot."""

    uav_states: np.ndarray  #: (N, 5)
    node_trajectories: np.ndarray  #: (M, L+1, 3), l = 0..L
    uav_margins: np.ndarray  #: (N,) Delta^u_ih used as margins (0 when nominal)
    node_margins: np.ndarray  #: (M,) Delta^n_ij used as margins (0 when nominal)


def uniform_ball(rng: np.random.Generator, radius: np.ndarray, dim: int) -> np.ndarray:
    """Points uniform in balls of the given radii: shape ``radius.shape + (dim,)``."""
    radius = np.asarray(radius, dtype=float)
    direction = rng.standard_normal(radius.shape + (dim,))
    norm = np.linalg.norm(direction, axis=-1, keepdims=True)
    norm[norm == 0] = 1.0
    r = radius[..., None] * rng.random(radius.shape + (1,)) ** (1.0 / dim)
    return direction / norm * r


class Estimator(abc.ABC):
    """S1 of one UAV."""

    def __init__(self, scenario: Scenario, uav: int, rng: np.random.Generator) -> None:
        self.scenario = scenario
        self.uav = uav
        self.rng = rng
        self.robust = scenario.planner.constraints is ConstraintMode.ROBUST
        self.D = scenario.uav_bounds()[uav]
        self.E = scenario.node_bounds()[uav]

    @abc.abstractmethod
    def estimate(self, slot: int, true_uavs: np.ndarray, true_node_future: np.ndarray) -> Estimate:
        """Estimate from the truth at slot ``slot``: ``true_uavs (N, 5)`` and the true
        node positions at l = 0..L, ``(M, L+1, 3)`` (only what a sensor would see is used)."""

    def _margins(self, uav_m: np.ndarray, node_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self.robust:
            return np.zeros_like(uav_m), np.zeros_like(node_m)
        uav_m = uav_m.copy()
        uav_m[self.uav] = 0.0
        return uav_m, node_m


class BoundedEstimator(Estimator):
    """The paper's bounded, uniformly distributed errors, fresh every slot."""

    def __init__(self, scenario: Scenario, uav: int, rng: np.random.Generator) -> None:
        super().__init__(scenario, uav, rng)
        angles = scenario.estimation.angle_bounds
        self.angle_bounds = None if angles is None else np.array(angles, dtype=float)[uav]

    def estimate(self, slot: int, true_uavs: np.ndarray, true_node_future: np.ndarray) -> Estimate:
        n = true_uavs.shape[0]
        uavs = np.array(true_uavs, dtype=float)
        D = self.D.copy()
        D[self.uav] = 0.0
        uavs[:, :3] += uniform_ball(self.rng, D, 3)
        if self.angle_bounds is not None:
            bound = self.angle_bounds.copy()
            bound[self.uav] = 0.0
            uavs[:, 3:5] += self.rng.uniform(-1, 1, size=(n, 2)) * bound[:, None]
        shift = uniform_ball(self.rng, self.E, 2)  # (M, 2)
        nodes = np.array(true_node_future, dtype=float)
        nodes[..., :2] += shift[:, None, :]
        um, nm = self._margins(self.D, self.E)
        return Estimate(uavs, nodes, um, nm)


class KalmanEstimator(Estimator):
    """Constant-velocity Kalman filters (filterpy), one per tracked object."""

    def __init__(self, scenario: Scenario, uav: int, rng: np.random.Generator) -> None:
        super().__init__(scenario, uav, rng)
        self.cfg = scenario.estimation.kalman
        self.tau = scenario.model.tau
        self.L = scenario.model.L
        self.uav_filters: dict[int, KalmanFilter] = {}
        self.node_filters: dict[int, KalmanFilter] = {}

    def _new_filter(self, dim: int, z0: np.ndarray, std: float) -> KalmanFilter:
        kf = KalmanFilter(dim_x=2 * dim, dim_z=dim)
        dt = self.tau
        F1 = np.array([[1.0, dt], [0.0, 1.0]])
        kf.F = np.kron(np.eye(dim), F1)  # state [p1, v1, p2, v2, ...]
        kf.H = np.kron(np.eye(dim), np.array([[1.0, 0.0]]))
        kf.R = np.eye(dim) * max(std, 1e-6) ** 2
        kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=max(self.cfg.process_noise, 1e-12), block_size=dim)
        kf.x = np.zeros(2 * dim)
        kf.x[0::2] = z0
        kf.P = np.kron(np.eye(dim), np.diag([max(std, 1e-6) ** 2, 30.0**2]))
        return kf

    @staticmethod
    def _position_sigma(kf: KalmanFilter, P: np.ndarray) -> float:
        pos = P[0::2, 0::2]
        return float(np.sqrt(max(np.max(np.linalg.eigvalsh(pos)), 0.0)))

    def _track(self, filters: dict[int, KalmanFilter], key: int, z: np.ndarray, std: float) -> KalmanFilter:
        if key not in filters:
            filters[key] = self._new_filter(len(z), z, std)
        else:
            kf = filters[key]
            kf.predict()
            kf.update(z)
        return filters[key]

    def estimate(self, slot: int, true_uavs: np.ndarray, true_node_future: np.ndarray) -> Estimate:
        n = true_uavs.shape[0]
        m = true_node_future.shape[0]
        cfg = self.cfg
        uavs = np.array(true_uavs, dtype=float)
        uav_sigma = np.zeros(n)
        for h in range(n):
            if h == self.uav:
                continue
            z = true_uavs[h, :3] + self.rng.normal(0.0, cfg.uav_measurement_std, 3)
            kf = self._track(self.uav_filters, h, z, cfg.uav_measurement_std)
            pos, vel = kf.x[0::2], kf.x[1::2]
            uavs[h, :3] = pos
            if np.linalg.norm(vel) > 1.0:  # heading from the velocity estimate once it means something
                uavs[h, 3] = np.arctan2(vel[2], np.hypot(vel[0], vel[1]))
                uavs[h, 4] = np.arctan2(vel[1], vel[0])
            uav_sigma[h] = self._position_sigma(kf, kf.P)
        nodes = np.zeros((m, self.L + 1, 3))
        node_sigma = np.zeros(m)
        for j in range(m):
            z = true_node_future[j, 0, :2] + self.rng.normal(0.0, cfg.node_measurement_std, 2)
            kf = self._track(self.node_filters, j, z, cfg.node_measurement_std)
            x, P = kf.x.copy(), kf.P.copy()
            sig = 0.0
            for l in range(self.L + 1):
                nodes[j, l, :2] = x[0::2]
                sig = max(sig, self._position_sigma(kf, P))
                x = kf.F @ x
                P = kf.F @ P @ kf.F.T + kf.Q
            node_sigma[j] = sig
        if self.scenario.estimation.margin_source is MarginSource.COVARIANCE:
            um, nm = self._margins(cfg.margin_sigmas * uav_sigma, cfg.margin_sigmas * node_sigma)
        else:
            um, nm = self._margins(self.D, self.E)
        return Estimate(uavs, nodes, um, nm)


def make_estimator(scenario: Scenario, uav: int, rng: np.random.Generator) -> Estimator:
    if scenario.estimation.mode is EstimationMode.KALMAN:
        return KalmanEstimator(scenario, uav, rng)
    return BoundedEstimator(scenario, uav, rng)
