"""Step S1 per UAV, with no shared information: estimates of the other UAVs and of the
nodes, node predictions over the horizon, and the margins of the robust constraints.

* :class:`BoundedEstimator` (the paper's): every slot, each estimate is the true value
  plus an error drawn uniformly in the ball of its bound (3-D for UAVs, 2-D on the
  ground for nodes); a node's predicted positions are its true future positions
  shifted by that slot's error (docs/model.md section 8).
* :class:`KalmanEstimator`: a filterpy constant-velocity Kalman filter per tracked
  object, updated from noisy position measurements; nodes are predicted by the filter.
  Margins are the configured bounds or k standard deviations of the predicted
  covariance.

UAV i always knows its own state exactly (D_ii = 0). When a measurement is missing
(a ``lost_measurements`` fault, or a UAV that left), the estimator keeps predicting
from its last estimate: a node along its last predicted track, extended at its last
predicted velocity; a UAV flying straight on at V_max. The margins grow by
``node_margin_growth`` / ``uav_margin_growth`` per slot of prediction age; a UAV not
measured for ``lost_track_slots`` slots is taken as gone and left out of the plans.

With a camera model (:mod:`covert_nmpc.sim.sensing`: ``pointing_error``,
``sensing_range``, ``uav_sensing_range``) the errors grow with the range, the margins
are computed from the estimated range, and objects out of range are not measured. With
``node_prediction_growth`` a node's margin grows by that much per slot ahead in the plan
(:attr:`Estimate.node_prediction_growth`), and bounded mode may predict the nodes from
the UAV's own fixes (``node_predictor = "constant-velocity"``).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from covert_nmpc.config.scenario import ConstraintMode, EstimationMode, MarginSource, NodePredictor, Scenario
from covert_nmpc.model import step
from covert_nmpc.sim.sensing import Camera, node_error_bound, usable_node_fix

#: constant-velocity predictor: the default of ``velocity_window`` (slots)
VELOCITY_WINDOW = 5


@dataclass(frozen=True)
class Estimate:
    """What UAV i believes at one slot. Rows of UAVs it does not know are NaN."""

    uav_states: np.ndarray  #: (N, 5)
    node_trajectories: np.ndarray  #: (M, L+1, 3), l = 0..L
    uav_margins: np.ndarray  #: (N,) Delta^u_ih used as margins (0 when nominal)
    node_margins: np.ndarray  #: (M,) Delta^n_ij used as margins (0 when nominal)
    uav_known: np.ndarray  #: (N,) bool: UAVs it tracks (itself always)
    uav_age: np.ndarray  #: (N,) slots since its last measurement of each UAV
    node_age: np.ndarray  #: (M,) slots since its last measurement of each node
    #: added to every node margin per slot ahead in the plan, m/slot (0 when nominal)
    node_prediction_growth: float = 0.0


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
        est = scenario.estimation
        p = scenario.model
        self.node_growth = est.node_margin_growth
        self.uav_growth = est.uav_margin_growth if est.uav_margin_growth is not None else p.V_max * p.tau
        self.lost_track_slots = est.lost_track_slots
        self.camera = Camera.of(est)
        self.prediction_growth = est.prediction_growth
        n, m = scenario.n_uavs, scenario.n_nodes
        self.uav_age = np.zeros(n, dtype=int)
        self.node_age = np.zeros(m, dtype=int)
        self.uav_seen = np.zeros(n, dtype=bool)
        self.uav_seen[uav] = True
        #: False until the first estimate, the mission's cue of where everything is
        self.cued = False

    def estimate(
        self,
        slot: int,
        true_uavs: np.ndarray,
        true_node_future: np.ndarray,
        uav_visible: np.ndarray | None = None,
        node_visible: np.ndarray | None = None,
    ) -> Estimate:
        """Estimate from the truth at slot ``slot``: ``true_uavs (N, 5)`` and the true
        node positions at l = 0..L, ``(M, L+1, 3)``. Only what the sensors see is used:
        ``uav_visible (N,)`` and ``node_visible (M,)`` say which objects are measured."""
        n, m = true_uavs.shape[0], true_node_future.shape[0]
        uav_visible = np.ones(n, bool) if uav_visible is None else np.asarray(uav_visible, bool).copy()
        node_visible = np.ones(m, bool) if node_visible is None else np.asarray(node_visible, bool)
        own = np.asarray(true_uavs[self.uav, :3], dtype=float)
        if self.cued:  # the first estimate is the mission's cue: every object, at any range
            uav_visible &= self.camera.uavs_in_range(own, true_uavs[:, :3])
            node_visible = node_visible & self.camera.nodes_in_range(own, true_node_future[:, 0, :])
        uav_visible[self.uav] = True
        uavs, nodes, um, nm, node_visible = self._estimate(slot, true_uavs, true_node_future, uav_visible, node_visible)
        self.uav_age = aged(self.uav_age, uav_visible)
        self.node_age = aged(self.node_age, node_visible)
        self.uav_seen |= uav_visible
        self.cued = True
        known = self.uav_seen & (self.uav_age < self.lost_track_slots)
        uavs = np.where(known[:, None], uavs, np.nan)
        um = um + self.uav_growth * self.uav_age
        nm = nm + self.node_growth * self.node_age
        um, nm = self._margins(um, nm)
        growth = self.prediction_growth if self.robust else 0.0
        return Estimate(uavs, nodes, um, nm, known, self.uav_age.copy(), self.node_age.copy(), growth)

    @abc.abstractmethod
    def _estimate(self, slot, true_uavs, true_node_future, uav_visible, node_visible):
        """(uav_states, node_trajectories, uav_margins, node_margins, nodes_measured):
        the margins before ageing, and the nodes whose measurement was used."""

    def _margins(self, uav_m: np.ndarray, node_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not self.robust:
            return np.zeros_like(uav_m), np.zeros_like(node_m)
        uav_m = np.array(uav_m, dtype=float)
        uav_m[self.uav] = 0.0
        return uav_m, np.array(node_m, dtype=float)


def aged(age: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Slots since the last measurement, after this slot's ``visible`` ones."""
    return np.where(visible, 0, age + 1)


def extend_track(track: np.ndarray, shift: int) -> np.ndarray:
    """A predicted track ``(..., L+1, 3)`` made ``shift`` slots ago, seen from now:
    points past its end continue at its last velocity."""
    L1 = track.shape[-2]
    idx = shift + np.arange(L1)
    inside = np.minimum(idx, L1 - 1)
    out = track[..., inside, :].copy()
    if L1 >= 2:
        vel = track[..., -1, :] - track[..., -2, :]
        beyond = np.maximum(idx - (L1 - 1), 0)
        out = out + beyond[:, None] * vel[..., None, :]
    return out


class BoundedEstimator(Estimator):
    """The paper's bounded, uniformly distributed errors, fresh every slot."""

    def __init__(self, scenario: Scenario, uav: int, rng: np.random.Generator) -> None:
        super().__init__(scenario, uav, rng)
        angles = scenario.estimation.angle_bounds
        self.angle_bounds = None if angles is None else np.array(angles, dtype=float)[uav]
        est = scenario.estimation
        self.predictor = est.predictor
        self.velocity_window = est.velocity_window or VELOCITY_WINDOW
        self._uavs: np.ndarray | None = None
        self._nodes: np.ndarray | None = None
        #: the margins of the last fix of each object (held while it is not measured)
        self._uav_fix_margins = np.array(self.D, dtype=float)
        self._node_fix_margins = np.array(self.E, dtype=float)
        #: constant-velocity predictor: per node, the (slot, ground fix) of its recent fixes
        self._fixes: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(scenario.n_nodes)]

    def _estimate(self, slot, true_uavs, true_node_future, uav_visible, node_visible):
        n = true_uavs.shape[0]
        p = self.scenario.model
        own = np.asarray(true_uavs[self.uav, :3], dtype=float)
        fresh = np.array(true_uavs, dtype=float)
        D = self.camera.uav_bound(self.D, own, true_uavs[:, :3]).copy()
        D[self.uav] = 0.0
        fresh[:, :3] += uniform_ball(self.rng, D, 3)
        if self.angle_bounds is not None:
            bound = self.angle_bounds.copy()
            bound[self.uav] = 0.0
            fresh[:, 3:5] += self.rng.uniform(-1, 1, size=(n, 2)) * bound[:, None]
        node_bounds = self.camera.node_bound(self.E, own, true_node_future[:, 0, :])
        shift = uniform_ball(self.rng, node_bounds, 2)  # (M, 2)
        fresh_nodes = np.array(true_node_future, dtype=float)
        fresh_nodes[..., :2] += shift[:, None, :]
        uav_fix_margins = self.camera.uav_margins(self.D, own, fresh[:, :3])
        node_fix_margins = self.camera.node_margins(self.E, own, fresh_nodes[:, 0, :])
        if not self.cued:  # a cue beyond the camera's reach comes with its accuracy, the bound at the true range
            camera_fix = usable_node_fix(node_fix_margins) & self.camera.nodes_in_range(own, true_node_future[:, 0, :])
            node_fix_margins = np.where(camera_fix, node_fix_margins, node_bounds)
        node_visible = node_visible & usable_node_fix(node_fix_margins)
        if self.predictor is NodePredictor.CONSTANT_VELOCITY:
            fresh_nodes = self._constant_velocity(slot, fresh_nodes, node_visible)
        elif self.prediction_growth > 0:
            # the path predictor's error grows too: a velocity error within the growth per slot
            drift = uniform_ball(self.rng, np.full(len(node_visible), self.prediction_growth), 2)
            fresh_nodes[..., :2] += np.arange(fresh_nodes.shape[1])[None, :, None] * drift[:, None, :]
        if self._uavs is None:
            self._uavs = np.full_like(fresh, np.nan)
            self._nodes = fresh_nodes.copy()
        # UAVs not measured fly straight on at V_max in the estimator's mind
        coast = step(self._uavs, np.array([p.V_max, 0.0, 0.0]), p.tau, p.g)
        self._uavs = np.where(uav_visible[:, None], fresh, coast)
        aged_tracks = np.stack([extend_track(self._nodes[j], 1) for j in range(len(node_visible))])
        self._nodes = np.where(node_visible[:, None, None], fresh_nodes, aged_tracks)
        self._uav_fix_margins = np.where(uav_visible, uav_fix_margins, self._uav_fix_margins)
        self._node_fix_margins = np.where(node_visible, node_fix_margins, self._node_fix_margins)
        return self._uavs.copy(), self._nodes.copy(), self._uav_fix_margins.copy(), self._node_fix_margins.copy(), node_visible

    def _constant_velocity(self, slot: int, fresh_nodes: np.ndarray, node_visible: np.ndarray) -> np.ndarray:
        """Tracks ``(M, L+1, 3)`` from this slot's fixes extended at the velocity of the
        UAV's own fixes: the displacement from the oldest fix at most ``velocity_window``
        slots old to this one (0 with no older fix). Nodes not measured keep their rows
        (the caller ages the last track instead)."""
        tau = self.scenario.model.tau
        out = fresh_nodes.copy()
        ahead = np.arange(fresh_nodes.shape[1]) * tau
        for j in np.flatnonzero(node_visible):
            fix = fresh_nodes[j, 0, :2].copy()
            kept = [(k, q) for k, q in self._fixes[j] if slot - k <= self.velocity_window]
            velocity = np.zeros(2) if not kept else (fix - kept[0][1]) / ((slot - kept[0][0]) * tau)
            self._fixes[j] = kept + [(slot, fix)]
            out[j, :, :2] = fix[None, :] + ahead[:, None] * velocity[None, :]
        return out


class KalmanEstimator(Estimator):
    """Constant-velocity Kalman filters (filterpy), one per tracked object."""

    def __init__(self, scenario: Scenario, uav: int, rng: np.random.Generator) -> None:
        super().__init__(scenario, uav, rng)
        self.cfg = scenario.estimation.kalman
        self.tau = scenario.model.tau
        #: the covariance margins are the largest over the flown backend's horizon (a
        #: longer prediction for a shadow lane leaves the flown instances unchanged)
        self.margin_slots = scenario.horizon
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

    def _track(self, filters: dict[int, KalmanFilter], key: int, z: np.ndarray, std: float, seen: bool) -> KalmanFilter | None:
        """Predict, and update when ``seen`` with a measurement of standard deviation
        ``std`` per axis; None for an object never measured."""
        if key not in filters:
            if not seen:
                return None
            filters[key] = self._new_filter(len(z), z, std)
        else:
            kf = filters[key]
            kf.predict()
            if seen:
                kf.R = np.eye(len(z)) * max(std, 1e-6) ** 2
                kf.update(z)
        return filters[key]

    def _measurement_std(self, sigma0: float, own: np.ndarray, measured: np.ndarray, node: bool) -> float:
        """The filter's measurement standard deviation from the estimated range to the
        measurement: sigma0 + rho d_hat^2 / z for a node, sigma0 + rho d_hat for a UAV."""
        rho = self.camera.pointing_error
        if rho is None:
            return sigma0
        if node:
            return float(node_error_bound(sigma0, rho, np.linalg.norm(measured - own), own[2] - measured[2]))
        return float(sigma0 + rho * np.linalg.norm(measured - own))

    def _estimate(self, slot, true_uavs, true_node_future, uav_visible, node_visible):
        n = true_uavs.shape[0]
        m = true_node_future.shape[0]
        cfg = self.cfg
        own = np.asarray(true_uavs[self.uav, :3], dtype=float)
        uav_std = self.camera.uav_bound(np.full(n, cfg.uav_measurement_std), own, true_uavs[:, :3])
        node_std = self.camera.node_bound(np.full(m, cfg.node_measurement_std), own, true_node_future[:, 0, :])
        uavs = np.array(true_uavs, dtype=float)
        uav_sigma = np.zeros(n)
        for h in range(n):
            if h == self.uav:
                continue
            z = true_uavs[h, :3] + self.rng.normal(0.0, uav_std[h], 3)
            std = self._measurement_std(cfg.uav_measurement_std, own, z, node=False)
            kf = self._track(self.uav_filters, h, z, std, bool(uav_visible[h]))
            if kf is None:
                uavs[h] = np.nan
                continue
            pos, vel = kf.x[0::2], kf.x[1::2]
            uavs[h, :3] = pos
            if np.linalg.norm(vel) > 1.0:  # heading from the velocity estimate once it means something
                uavs[h, 3] = np.arctan2(vel[2], np.hypot(vel[0], vel[1]))
                uavs[h, 4] = np.arctan2(vel[1], vel[0])
            uav_sigma[h] = self._position_sigma(kf, kf.P)
        nodes = np.zeros((m, true_node_future.shape[1], 3))  # the horizon asked for, l = 0..L
        node_sigma = np.zeros(m)
        for j in range(m):
            z = true_node_future[j, 0, :2] + self.rng.normal(0.0, node_std[j], 2)
            std = self._measurement_std(cfg.node_measurement_std, own, np.append(z, true_node_future[j, 0, 2]), node=True)
            kf = self._track(self.node_filters, j, z, std, bool(node_visible[j]))
            if kf is None:  # cannot happen: every node is measured at slot 0 (the cue; faults start later)
                raise RuntimeError(f"node {j} was never measured")
            x, P = kf.x.copy(), kf.P.copy()
            sig = 0.0
            for l in range(nodes.shape[1]):
                nodes[j, l, :2] = x[0::2]
                if l <= self.margin_slots:
                    sig = max(sig, self._position_sigma(kf, P))
                x = kf.F @ x
                P = kf.F @ P @ kf.F.T + kf.Q
            node_sigma[j] = sig
        if self.scenario.estimation.margin_source is MarginSource.COVARIANCE:
            # the covariance grows by itself while a measurement is missing: undo the ageing
            um = cfg.margin_sigmas * uav_sigma - self.uav_growth * aged(self.uav_age, uav_visible)
            nm = cfg.margin_sigmas * node_sigma - self.node_growth * aged(self.node_age, node_visible)
            return uavs, nodes, um, nm, node_visible
        if not self.camera.ranged:
            return uavs, nodes, self.D, self.E, node_visible
        # the configured bounds at the filter's estimated ranges (not guaranteed in this mode)
        um = self.camera.uav_margins(self.D, own, np.nan_to_num(uavs[:, :3]))
        nm = self.camera.node_margins(self.E, own, nodes[:, 0, :])
        d_hat = np.linalg.norm(nodes[:, 0, :] - own, axis=-1)
        nm = np.where(np.isfinite(nm), nm, node_error_bound(self.E, self.camera.pointing_error, d_hat, own[2] - nodes[:, 0, 2]))
        return uavs, nodes, um, nm, node_visible


def make_estimator(scenario: Scenario, uav: int, rng: np.random.Generator) -> Estimator:
    if scenario.estimation.mode is EstimationMode.KALMAN:
        return KalmanEstimator(scenario, uav, rng)
    return BoundedEstimator(scenario, uav, rng)
