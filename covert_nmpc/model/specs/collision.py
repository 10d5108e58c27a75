"""Collision avoidance (8), robust (19): delta_hg(l) >= S_0 + D_h + D_g for every pair h < g.

Margin delta_hg - r_hg in metres, per pair (:func:`pair_list` order) and
instant l = 1..L, with r_hg the pair's distance in the instance's formulation
(:func:`~covert_nmpc.model.formulation.pair_radius`: S_0 + D_h + D_g in the paper's, the
pair rule of docs/model.md section 5; S_0 - D_h - D_g for a pair of two other UAVs in
the consistent one). The tree search tests pairs
of candidate tracks (a broad phase on boxes, then :func:`collision_clear`); in the NLP
one row per pair and stage on squared distances; on the truth an instant where two
flying UAVs are closer than S_0 counts in ``slots_below_S0``.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.formulation import pair_radius
from covert_nmpc.model.specs.base import MIN_SCALE, Layer, PairConstraint, pair_list
from covert_nmpc.model.tolerance import FEASIBILITY_TOL


def collision_margin(positions_h: np.ndarray, positions_g: np.ndarray, instance, h, g) -> np.ndarray:
    """Collision margin (8)/(19) of UAVs ``h`` and ``g``: delta_hg - r_hg.

    ``positions_h`` and ``positions_g`` are broadcastable ``(..., 3)`` arrays; returns
    ``(...)``. ``h`` and ``g`` may be index arrays broadcastable against the result.
    """
    delta = np.asarray(positions_h) - np.asarray(positions_g)
    sep = np.sqrt(np.sum(delta * delta, axis=-1))
    return sep - pair_radius(instance, h, g)


def collision_clear(positions_h: np.ndarray, positions_g: np.ndarray, instance, h: int, g: int, tol: float | None = None) -> np.ndarray:
    """Pairwise check of (8)/(19) between two sets of UAV tracks, as a boolean matrix.

    ``positions_h (A, L, 3)`` and ``positions_g (B, L, 3)`` are positions of UAVs ``h``
    and ``g`` at l = 1..L; entry (a, b) is True when track a of h and track b of g keep
    the distance at every l, that is ``np.all(collision_margin(...) >= -tol)``.

    Tracks further from the other set's bounding box than the distance (at every l) are
    clear of all of it. For the others the squared distances come from the Gram form
    |p|^2 + |q|^2 - 2 p.q (one product of augmented vectors per slot); entries within a band of the
    threshold far wider than that form's rounding error (relative 1e-8 against about
    1e-15) are decided by :func:`collision_margin` itself, so the result equals the
    direct check. ``tol``: default the shared checker's.
    """
    if tol is None:
        tol = FEASIBILITY_TOL
    ph, pg = np.asarray(positions_h, dtype=float), np.asarray(positions_g, dtype=float)
    limit = float(pair_radius(instance, h, g)) - tol  # clear when distance >= limit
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


class Collision(PairConstraint):
    name = "collision"
    unit = "m"
    layer = Layer.SAFETY
    weight_field = "collision_per_m"
    metric = "slots_below_S0"
    metric_label = "slots below S0"

    def pair_margins(self, positions_h, positions_g, instance, h, g):
        return collision_margin(positions_h, positions_g, instance, h, g)

    def may_conflict(self, gap, instance, h, g, slack):
        return bool(np.any(collision_margin(gap, np.zeros(3), instance, h, g) <= slack))

    def clear(self, positions_h, positions_g, instance, h, g, tol):
        return collision_clear(positions_h, positions_g, instance, h, g, tol)

    # NLP: coll_r2 (P,) = (S_0 + D_h + D_g)^2 and its scale coll_inv = 1 / max(., 1 m^2)
    def nlp_blocks(self, shape):
        n_pairs = len(pair_list(shape.n_uavs))
        return (("coll_r2", (n_pairs,)), ("coll_inv", (n_pairs,)))

    def nlp_values(self, instance, shape):
        radius = self._radius(instance)
        return {"coll_r2": radius**2, "coll_inv": 1.0 / np.maximum(radius, MIN_SCALE) ** 2}

    @staticmethod
    def _radius(instance) -> np.ndarray:
        pairs = pair_list(instance.n_uavs)
        return np.array([float(pair_radius(instance, h, g)) for h, g in pairs])

    def nlp_path_rows(self, stage, P, shape):
        """One row per pair h < g on squared distances: (|p_h - p_g|^2 - r^2) / max(r, 1 m)^2."""
        import casadi as ca

        pos = stage.positions
        rows = [(ca.sumsqr(pos[h] - pos[g]) - P.get("coll_r2", k)) * P.get("coll_inv", k) for k, (h, g) in enumerate(pair_list(len(pos)))]
        return ca.vertcat(*rows) if rows else None

    def nlp_bounds(self, instance, l, size, backoff):
        return np.where(self._radius(instance) > 0, backoff, -np.inf), np.full(size, np.inf)

    def start_refusals(self, start):
        p = start.params
        states = start.uav_states
        out = []
        for h, g in pair_list(start.n_uavs):
            sep = float(np.linalg.norm(states[h, :3] - states[g, :3]))
            if sep < p.S0:
                out.append(f"UAVs {h + 1} and {g + 1} start {sep:.1f} m apart (uavs[].state), closer than S_0 = {p.S0:g} m (model.S0)")
        return out


COLLISION = Collision()
