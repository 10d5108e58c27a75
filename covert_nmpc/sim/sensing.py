"""Range-dependent camera sensing (docs/model.md section 8, "Range-dependent sensing").

A gimballed camera of pointing error bound rho (rad) fixes an object along its line of
sight; the fix errs by the offset bound Delta0 (the configured ``node_bounds`` /
``uav_bounds``) plus the pointing error projected at the slant range d:

* a node on the ground, seen from a height z above it: Delta0 + rho d^2 / z (the
  horizontal error rho d, stretched by 1 / sin(elevation) = d / z on the ground);
* another UAV: Delta0 + rho d.

The UAV knows only its estimated range d_hat (from its own fix), so its margin must bound
the true error from d_hat: :func:`uav_margin` and :func:`node_margin`, derived in
docs/model.md. A node beyond ``sensing_range`` and a UAV beyond ``uav_sensing_range``
(slant ranges) are not measured at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_nmpc.config.scenario import EstimationConfig

#: A bound, a range or a height: one number or an array of them.
Values = np.ndarray | np.floating | float

#: heights above a node below this (m) are taken as this in the ground projection d^2 / z
MIN_HEIGHT = 1.0


def node_error_bound(delta0: Values, rho: float, d: Values, z: Values) -> np.ndarray:
    """Bound of the horizontal error of a node fix at slant range ``d``, height ``z``: Delta0 + rho d^2 / z."""
    return delta0 + rho * d**2 / np.maximum(z, MIN_HEIGHT)


def uav_error_bound(delta0: Values, rho: float, d: Values) -> np.ndarray:
    """Bound of the error of a fix of another UAV at slant range ``d``: Delta0 + rho d."""
    return np.asarray(delta0 + rho * d, dtype=float)


def uav_margin(delta0: Values, rho: float, d_hat: Values) -> np.ndarray:
    """The margin from the estimated range: e <= Delta0 + rho d and d <= d_hat + e give
    e <= (Delta0 + rho d_hat) / (1 - rho)."""
    return np.asarray((delta0 + rho * d_hat) / (1.0 - rho), dtype=float)


def node_margin(delta0: Values, rho: float, d_hat: Values, z: Values, d_max: float | None) -> np.ndarray:
    """The margin of a node fix from its estimated slant range ``d_hat`` (height ``z``
    known exactly), for fixes taken within ``d_max`` (None: no sensing range).

    With a = rho / z and the estimated ground range r_hat, the true error e satisfies
    e <= Delta0 + a (r^2 + z^2) with r <= r_hat + e, so phi(e) = a e^2 + (2 a r_hat - 1) e
    + Delta0 + a d_hat^2 >= 0. When phi has real roots e1 <= e2 in e > 0 the error is
    either <= e1 or >= e2; e >= e2 is excluded when the largest error of a fix within the
    sensing range, Delta0 + a d_max^2, is below e2 (and without a sensing range always:
    e2 >= (1 - 2 a r_hat) / a puts the node tens of km away). The margin is then
    min(e1, Delta0 + a d_max^2); otherwise the largest error within the range,
    Delta0 + a d_max^2, and NaN without a sensing range: no usable fix
    (:func:`usable_node_fix`).
    """
    delta0, d_hat = np.broadcast_arrays(np.asarray(delta0, dtype=float), np.asarray(d_hat, dtype=float))
    z = np.maximum(np.broadcast_to(np.asarray(z, dtype=float), d_hat.shape), MIN_HEIGHT)
    if rho == 0:
        return delta0.copy()
    a = rho / z
    r_hat = np.sqrt(np.maximum(d_hat**2 - z**2, 0.0))
    b = 1.0 - 2.0 * a * r_hat
    c = delta0 + a * (r_hat**2 + z**2)
    disc = b**2 - 4.0 * a * c
    real = (b > 0) & (disc >= 0)
    root = np.sqrt(np.where(real, disc, 0.0))
    e1 = np.where(real, 2.0 * c / np.where(real, b + root, 1.0), np.nan)  # the smaller root, without cancellation
    with np.errstate(divide="ignore", over="ignore"):
        e2 = np.where(real, (b + root) / (2.0 * a), np.nan)  # +inf for a vanishing pointing error
    if d_max is None:
        return e1
    cap = delta0 + a * d_max**2
    return np.where(real & (cap < e2), np.minimum(e1, cap), cap)


def usable_node_fix(margin: np.ndarray) -> np.ndarray:
    """Fixes whose margin is bounded (:func:`node_margin` gives NaN for the others)."""
    return np.isfinite(margin)


@dataclass(frozen=True)
class Camera:
    """The sensing of one UAV: which objects it measures and how well (``[estimation]``)."""

    pointing_error: float | None
    sensing_range: float | None
    uav_sensing_range: float | None

    @classmethod
    def of(cls, est: EstimationConfig) -> "Camera":
        return cls(est.pointing_error, est.sensing_range, est.uav_sensing_range)

    @property
    def ranged(self) -> bool:
        """Whether the errors depend on the range at all."""
        return self.pointing_error is not None

    @property
    def rho(self) -> float:
        """The pointing error bound (0 when unset)."""
        return float(self.pointing_error or 0.0)

    def nodes_in_range(self, own: np.ndarray, nodes: np.ndarray) -> np.ndarray:
        """``(M,)``: nodes at ``nodes (M, 3)`` within the sensing range of a UAV at ``own (3,)``."""
        if self.sensing_range is None:
            return np.ones(nodes.shape[0], dtype=bool)
        return np.linalg.norm(nodes - own, axis=-1) <= self.sensing_range

    def uavs_in_range(self, own: np.ndarray, uavs: np.ndarray) -> np.ndarray:
        """``(N,)``: UAVs at ``uavs (N, 3)`` within the UAV sensing range of ``own (3,)``."""
        if self.uav_sensing_range is None:
            return np.ones(uavs.shape[0], dtype=bool)
        return np.linalg.norm(uavs - own, axis=-1) <= self.uav_sensing_range

    def node_bound(self, delta0: np.ndarray, own: np.ndarray, nodes: np.ndarray) -> np.ndarray:
        """``(M,)`` error bounds of fixes of nodes at their true positions ``nodes (M, 3)``."""
        if not self.ranged:
            return np.asarray(delta0, dtype=float)
        d = np.linalg.norm(nodes - own, axis=-1)
        return node_error_bound(delta0, self.rho, d, own[2] - nodes[:, 2])

    def node_margins(self, delta0: np.ndarray, own: np.ndarray, fixes: np.ndarray) -> np.ndarray:
        """``(M,)`` margins of node fixes at ``fixes (M, 3)``, from the estimated ranges."""
        if not self.ranged:
            return np.asarray(delta0, dtype=float)
        d_hat = np.linalg.norm(fixes - own, axis=-1)
        return node_margin(delta0, self.rho, d_hat, own[2] - fixes[:, 2], self.sensing_range)

    def closest_node_margins(self, delta0: np.ndarray, height: float) -> np.ndarray:
        """``(M,)`` the smallest margins a node fix can get: from ``height`` straight above
        the node (the lowest altitude a UAV plans from, for the pre-flight check)."""
        if not self.ranged:
            return np.asarray(delta0, dtype=float)
        return node_margin(delta0, self.rho, np.full(np.shape(delta0), height), height, self.sensing_range)

    def uav_bound(self, delta0: np.ndarray, own: np.ndarray, uavs: np.ndarray) -> np.ndarray:
        """``(N,)`` error bounds of fixes of UAVs at their true positions ``uavs (N, 3)``."""
        if not self.ranged:
            return np.asarray(delta0, dtype=float)
        return uav_error_bound(delta0, self.rho, np.linalg.norm(uavs - own, axis=-1))

    def uav_margins(self, delta0: np.ndarray, own: np.ndarray, fixes: np.ndarray) -> np.ndarray:
        """``(N,)`` margins of UAV fixes at ``fixes (N, 3)``, from the estimated ranges."""
        if not self.ranged:
            return np.asarray(delta0, dtype=float)
        return uav_margin(delta0, self.rho, np.linalg.norm(fixes - own, axis=-1))
