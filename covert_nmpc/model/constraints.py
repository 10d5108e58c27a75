"""Constraints (2), (7), (8), (12) and their robust forms (17)-(20), as margins.

Checked at l = 1..L of the horizon (docs/model.md section 5). As solved by UAV i with
D_h = Delta^u_ih (D_i = 0) and E_j = Delta^n_ij:

    altitude (17)      Z_min + D_h <= z_h <= Z_max - D_h
    SNR (18)           sum_h f(d_hj + D_h + E_j) >= C * s_j
    collision (19)     delta_hg >= S_0 + D_h + D_g          (every pair h < g)
    avg distance (20)  mean_l d_hj >= S_h + D_h + E_j
    flight path        |theta_h| <= theta_max               (optional, docs/model.md section 2)

Every margin is "how far inside": positive inside, negative outside. Distances are
in metres, the SNR margin in dB (10 log10 F - C_dB), angles in radians. All margins
0 in the instance give the nominal constraints.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from covert_nmpc.model.channel import snr
from covert_nmpc.model.disguise import track_distances
from covert_nmpc.model.instance import PlanningInstance

#: A constraint holds when its margin is >= -FEASIBILITY_TOL (metres, dB, radians).
FEASIBILITY_TOL = 1e-9


class Constraint(enum.Enum):
    ALTITUDE = "altitude"
    SNR = "snr"
    COLLISION = "collision"
    AVG_DISTANCE = "avg_distance"
    FLIGHT_PATH = "flight_path"
    FIRST_STEP_COLLISION = "first_step_collision"  #: own slot-1 position vs the others' reachable set
    FIRST_STEP_SNR = "first_step_snr"  #: own slot-1 SNR with the others' worst reachable contributions

    @property
    def unit(self) -> str:
        return {"snr": "dB", "flight_path": "rad", "first_step_snr": "dB"}.get(self.value, "m")


@dataclass(frozen=True)
class Violation:
    """One violated constraint: which, where (indices), by how much (positive)."""

    constraint: Constraint
    index: tuple[int, ...]
    amount: float

    def describe(self) -> str:
        return f"{self.constraint.value}{list(self.index)} violated by {self.amount:.6g} {self.constraint.unit}"

    def to_dict(self) -> dict:
        return {"constraint": self.constraint.value, "index": list(self.index), "amount": self.amount, "unit": self.constraint.unit}


@dataclass(frozen=True)
class ViolationWeights:
    """Weights that add violations of different units into one number (fallback rule)."""

    altitude_per_m: float = 1.0
    snr_per_db: float = 10.0
    collision_per_m: float = 1.0
    avg_distance_per_m: float = 1.0
    flight_path_per_rad: float = 100.0


def pair_list(n_uavs: int) -> tuple[tuple[int, int], ...]:
    """UAV pairs (h, g) with h < g, in lexicographic order."""
    return tuple((h, g) for h in range(n_uavs) for g in range(h + 1, n_uavs))


@dataclass(frozen=True)
class ConstraintMargins:
    """Margins of every constraint, with optional leading batch dimensions ``B``.

    altitude ``(B, N, L)``, snr_db ``(B, M, L)`` (+inf where a node is silent),
    collision ``(B, P, L)`` over :func:`pair_list`, avg_distance ``(B, N, M)``,
    flight_path ``(B, N, L)`` or None; with first-step safety
    (:mod:`covert_nmpc.model.first_step`) first_step_collision ``(B, (N-1) K, 1)`` and
    first_step_snr ``(B, M, 1)``, else None.
    """

    altitude: np.ndarray
    snr_db: np.ndarray
    collision: np.ndarray
    avg_distance: np.ndarray
    flight_path: np.ndarray | None
    pairs: tuple[tuple[int, int], ...]
    first_step_collision: np.ndarray | None = None
    first_step_snr: np.ndarray | None = None

    def _items(self):
        yield Constraint.ALTITUDE, self.altitude
        yield Constraint.SNR, self.snr_db
        yield Constraint.COLLISION, self.collision
        yield Constraint.AVG_DISTANCE, self.avg_distance
        if self.flight_path is not None:
            yield Constraint.FLIGHT_PATH, self.flight_path
        if self.first_step_collision is not None:
            yield Constraint.FIRST_STEP_COLLISION, self.first_step_collision
            yield Constraint.FIRST_STEP_SNR, self.first_step_snr

    def feasible(self, tol: float = FEASIBILITY_TOL) -> np.ndarray | bool:
        """True where every margin is >= -tol (an array over the batch dimensions)."""
        ok = None
        for _, arr in self._items():
            cur = np.all(arr >= -tol, axis=(-2, -1)) if arr.shape[-1] * arr.shape[-2] else np.ones(arr.shape[:-2], bool)
            ok = cur if ok is None else ok & cur
        return ok if np.ndim(ok) else bool(ok)

    def worst(self) -> dict[Constraint, np.ndarray]:
        """Smallest margin of each constraint (over the batch dimensions)."""
        out = {}
        for c, arr in self._items():
            out[c] = np.min(arr, axis=(-2, -1)) if arr.size else np.full(arr.shape[:-2], np.inf)
        return out

    def total_violation(self, weights: ViolationWeights = ViolationWeights()) -> np.ndarray | float:
        """Weighted sum of the amounts by which constraints are violated (0 if feasible)."""
        w = {
            Constraint.ALTITUDE: weights.altitude_per_m,
            Constraint.SNR: weights.snr_per_db,
            Constraint.COLLISION: weights.collision_per_m,
            Constraint.AVG_DISTANCE: weights.avg_distance_per_m,
            Constraint.FLIGHT_PATH: weights.flight_path_per_rad,
            Constraint.FIRST_STEP_COLLISION: weights.collision_per_m,
            Constraint.FIRST_STEP_SNR: weights.snr_per_db,
        }
        total = 0.0
        for c, arr in self._items():
            total = total + w[c] * np.sum(np.maximum(-arr, 0.0), axis=(-2, -1))
        return total

    def violations(self, tol: float = FEASIBILITY_TOL) -> list[Violation]:
        """Every violated constraint (unbatched margins only)."""
        if self.altitude.ndim != 2:
            raise ValueError("violations() needs unbatched margins")
        out: list[Violation] = []
        for c, arr in self._items():
            for idx in zip(*np.nonzero(arr < -tol)):
                index = tuple(int(i) for i in idx)
                if c is Constraint.COLLISION:
                    index = self.pairs[index[0]] + (index[1] + 1,)
                elif c in (Constraint.FIRST_STEP_COLLISION, Constraint.FIRST_STEP_SNR):
                    index = (index[0],)  # (other UAV, its command) flattened, or the node
                elif c is not Constraint.AVG_DISTANCE:
                    index = (index[0], index[1] + 1)  # horizon step l = 1..L
                out.append(Violation(c, index, float(-arr[idx])))
        return out


def constraint_margins(tracks: np.ndarray, instance: PlanningInstance) -> ConstraintMargins:
    """Margins of the (robust) constraints for UAV tracks ``(..., N, L+1, 5)``.

    The margins of the instance make the constraints robust; zero margins give the
    nominal ones. Built from the per-UAV and per-pair pieces below (one formula each),
    for all UAVs and pairs at once.
    """
    p = instance.params
    tracks = np.asarray(tracks, dtype=float)
    future = tracks[..., 1:, :]  # l = 1..L
    uavs = np.arange(instance.n_uavs)
    altitude = altitude_margin(future[..., 2], instance, uavs[:, None])  # (..., N, L)

    d_future = track_distances(tracks, instance.node_trajectories)[..., 1:]  # (..., N, M, L)
    F = np.sum(snr_terms(d_future, instance, uavs), axis=-3)  # (..., M, L), (18)
    with np.errstate(divide="ignore"):
        snr_margin = 10.0 * np.log10(F) - p.C_db
    snr_margin = np.where(instance.transmitting[:, 1:] > 0, snr_margin, np.inf)  # silent: no constraint

    pairs = pair_list(instance.n_uavs)
    if pairs:
        h_idx = np.array([h for h, _ in pairs])
        g_idx = np.array([g for _, g in pairs])
        collision = collision_margin(future[..., h_idx, :, :3], future[..., g_idx, :, :3], instance, h_idx[:, None], g_idx[:, None])  # (..., P, L)
    else:
        collision = np.zeros(tracks.shape[:-3] + (0, p.L))

    avg = avg_distance_margin(d_future, instance, uavs)  # (..., N, M)
    flight_path = flight_path_margin(future[..., 3], instance)
    first_collision = first_snr = None
    if instance.first_step_safe:
        from covert_nmpc.model.first_step import first_step_margins

        first_collision, first_snr = first_step_margins(instance, tracks[..., instance.planner, 1, :3])
        first_collision, first_snr = first_collision[..., None], first_snr[..., None]
    return ConstraintMargins(altitude, snr_margin, collision, avg, flight_path, pairs, first_collision, first_snr)


# -- per-UAV and per-pair pieces ----------------------------------------------
# The constraints split along the structure that a search over per-UAV candidates
# uses: (17), (20) and the flight-path bound concern one UAV, (19) one pair, and (18)
# is a sum of per-UAV terms. constraint_margins above applies them to all UAVs and
# pairs at once, so the searches and the shared checker use the same formulas
# (tests/test_tree_candidates.py checks that they agree).


def altitude_margin(z: np.ndarray, instance: PlanningInstance, h: int | np.ndarray) -> np.ndarray:
    """Altitude margin (2)/(17) of UAV ``h`` at altitudes ``z``, in metres.

    ``h`` is a UAV index, or an integer array of UAV indices broadcastable with ``z``.
    """
    p = instance.params
    D = instance.uav_margins[h]
    return np.minimum(z - (p.Z_min + D), (p.Z_max - D) - z)


def flight_path_margin(theta: np.ndarray, instance: PlanningInstance) -> np.ndarray | None:
    """Margin theta_max - |theta| of the optional flight-path bound; None when unbounded."""
    theta_max = instance.params.theta_max
    return None if theta_max is None else theta_max - np.abs(theta)


def avg_distance_margin(d_future: np.ndarray, instance: PlanningInstance, h: int | np.ndarray) -> np.ndarray:
    """Average-distance margin (12)/(20) of UAV ``h``.

    ``d_future (..., M, L)`` are its distances to the nodes at l = 1..L; returns
    ``(..., M)``: mean_l d_hj - (S_h + D_h + E_j). ``h`` may be an array of UAV indices
    ``(N,)`` for distances ``(..., N, M, L)``.
    """
    D = np.asarray(instance.uav_margins[h], dtype=float)[..., None]
    S = np.asarray(instance.uav_S[h], dtype=float)[..., None]
    return np.mean(d_future, axis=-1) - (S + (D + instance.node_margins))


def snr_terms(d_future: np.ndarray, instance: PlanningInstance, h: int | np.ndarray) -> np.ndarray:
    """UAV ``h``'s worst-case terms f(d_hj + D_h + E_j) of (18), linear, shape of ``d_future (..., M, L)``.

    F_j(l) of (18) is the sum of these terms over the UAVs, in the order h = 0..N-1.
    ``h`` may be an array of UAV indices ``(N,)`` for distances ``(..., N, M, L)``.
    """
    extra = np.asarray(instance.uav_margins[h], dtype=float)[..., None] + instance.node_margins
    return snr(d_future + extra[..., None], instance.params)


def snr_floor(instance: PlanningInstance, tol: float = FEASIBILITY_TOL) -> float:
    """Smallest linear F_j that passes the SNR check (7)/(18) with tolerance ``tol`` (dB)."""
    return float(10.0 ** ((instance.params.C_db - tol) / 10.0))


def collision_margin(positions_h: np.ndarray, positions_g: np.ndarray, instance: PlanningInstance, h: int | np.ndarray, g: int | np.ndarray) -> np.ndarray:
    """Collision margin (8)/(19) of UAVs ``h`` and ``g``: delta_hg - (S_0 + D_h + D_g).

    ``positions_h`` and ``positions_g`` are broadcastable ``(..., 3)`` arrays; returns
    ``(...)``. ``h`` and ``g`` may be index arrays broadcastable against the result.
    """
    delta = np.asarray(positions_h) - np.asarray(positions_g)
    sep = np.sqrt(np.sum(delta * delta, axis=-1))
    D = instance.uav_margins
    return sep - (instance.params.S0 + D[h] + D[g])


def collision_clear(positions_h: np.ndarray, positions_g: np.ndarray, instance: PlanningInstance, h: int, g: int, tol: float = FEASIBILITY_TOL) -> np.ndarray:
    """Pairwise check of (8)/(19) between two sets of UAV tracks, as a boolean matrix.

    ``positions_h (A, L, 3)`` and ``positions_g (B, L, 3)`` are positions of UAVs ``h``
    and ``g`` at l = 1..L; entry (a, b) is True when track a of h and track b of g keep
    the distance at every l, that is ``np.all(collision_margin(...) >= -tol)``.

    Tracks further from the other set's bounding box than the distance (at every l) are
    clear of all of it. For the others the squared distances come from the Gram form
    |p|^2 + |q|^2 - 2 p.q (one product of augmented vectors per slot); entries within a band of the
    threshold far wider than that form's rounding error (relative 1e-8 against about
    1e-15) are decided by :func:`collision_margin` itself, so the result equals the
    direct check.
    """
    ph, pg = np.asarray(positions_h, dtype=float), np.asarray(positions_g, dtype=float)
    D = instance.uav_margins
    limit = instance.params.S0 + float(D[h]) + float(D[g]) - tol  # clear when distance >= limit
    clear = np.ones((ph.shape[0], pg.shape[0]), dtype=bool)
    if limit <= 0 or clear.size == 0:
        return clear

    def near(p: np.ndarray, other: np.ndarray) -> np.ndarray:
        gap = np.maximum(0.0, np.maximum(other.min(axis=0) - p, p - other.max(axis=0)))  # to the box, (n, L, 3)
        return np.any(np.sqrt(np.sum(gap * gap, axis=-1)) < limit + 1e-6, axis=-1)

    rows, cols = np.nonzero(near(ph, pg))[0], np.nonzero(near(pg, ph))[0]
    if rows.size == 0 or cols.size == 0:
        return clear
    sub = np.ones((rows.size, cols.size), dtype=bool)
    T = limit * limit
    for l in range(ph.shape[1]):
        a, b = ph[rows, l], pg[cols, l]
        na, nb = np.sum(a * a, axis=-1), np.sum(b * b, axis=-1)
        # E = p.q - (|p|^2 + |q|^2 - T) / 2 = (T - |p - q|^2) / 2, as one product of
        # augmented vectors [p, (T - |p|^2) / 2, 1] . [q, 1, -|q|^2 / 2]
        # (einsum, not BLAS: no thread start-up, and steady on a loaded machine)
        E = np.einsum("ik,jk->ij", np.column_stack([a, (T - na) / 2.0, np.ones(a.shape[0])]), np.column_stack([b, np.ones(b.shape[0]), -nb / 2.0]))
        half_band = 0.5e-8 * (2.0 * max(na.max(), nb.max()) + T)
        slot = E <= -half_band
        unsure = (E < half_band) & ~slot
        if unsure.any():
            i, j = np.nonzero(unsure)
            slot[i, j] = collision_margin(a[i], b[j], instance, h, g) >= -tol
        sub &= slot
    clear[np.ix_(rows, cols)] = sub
    return clear
