"""Operating areas (``[[keep_in]]``): every UAV stays inside at least one (docs/model.md
section 5). An area is a simple polygon, convex or not (:class:`~covert_nmpc.model.zones.KeepInArea`);
several make a union. The altitude band stays the one of (2).

As UAV i plans, UAV h with D_h = Delta^u_ih (D_i = 0) must keep, at every l = 1..L,

    max_k sd_k(p_h(l)_xy) >= D_h

with sd_k the exact signed distance to area k's boundary (positive inside,
:func:`~covert_nmpc.model.polygon.signed_distance`): robust, the disc of radius D_h
around the estimate lies within one area. D_h is the signed margin of the instance's
formulation (:func:`~covert_nmpc.model.formulation.own_safety_margins`). Margin, in
metres, per UAV h and instant l: max_k sd_k(p_xy) - D_h (one row per UAV).

* Tree search: a vertex outside is removed with its subtree; the brute force, the
  fallback rule (SAFETY layer, weight ``keep_in_per_m``) and the random baseline go
  through the shared checker.
* NLP: one row per UAV and stage, (F(p_xy) - max(D_h, 0)) / KEEP_IN_SCALE >= 0, with F the
  smooth lower bound of the union's deficiency-tree formula
  (:func:`~covert_nmpc.model.polygon.union_value`, smoothing width SMOOTH_WIDTH):
  F <= sd inside, so the row implies the margin; a loosened margin (D_h < 0 in the
  consistent formulation) is held at 0 in the NLP (conservative: outside, the formula
  does not bound the distance).
* On the truth: an (instant, flying UAV) outside every area counts in
  ``keep_in_violations``; the feasibility check refuses a UAV that starts outside.

**Terminal set** (``terminal_keep_in``, with ``[planner] terminal = "level-off"``): the
planner's own state at l = L must be one from which it can circle inside an area for
ever. With v_min = V_max / n_v, the slowest speed of the grid (14) and of the NMPC's box,
the tightest level turn has the radius R = v_min^2 / (g tan Phi_max) (168 m at 30 m/s
and Phi_max = 0.5 rad, 42 m at 15 m/s). One of the two turning discs of radius R tangent
to the heading psi at p must lie within one area, with room for the levelling slot:

    max over s = +-1 and areas k of  sd_k(p_xy + s R (-sin psi, cos psi)) - R - v_min tau (1 - cos theta)  >= 0.

After the plan the UAV flies v = v_min, phi = s Phi_max, levelling off in the first slot
(mu = -theta / tau). Its horizontal path has curvature kappa = g tan(Phi_max) /
(v_min^2 cos theta) >= 1/R, so the centre c = p + R n of its turning disc moves at
(R kappa - 1) per metre of path, by at most v_min tau (1 - cos theta(L)) in the levelling
slot (theta goes linearly to 0, the path is at most v_min tau long); after it the UAV is
level and flies the circle of radius R round the final centre for ever. Every point of
that flight is within R of a centre within v_min tau (1 - cos theta) of the first, so
inside the area. Scope and layer as the other terminal rules
(:mod:`covert_nmpc.model.specs.terminal`): a rule of one plan, not judged on the truth
(the keep-in constraint is). NLP: the smooth lower bound over the two sides and the
areas, scaled like the keep-in row.
"""

from __future__ import annotations

import math

import numpy as np

from covert_nmpc.model.formulation import own_safety_margins
from covert_nmpc.model.polygon import casadi_ops, formula, max_lower, union_value
from covert_nmpc.model.specs.base import Layer, UavConstraint
from covert_nmpc.model.specs.terminal import TerminalConstraint

#: Width (m) of the log-sum-exp minima and maxima of the NLP's rows: the row is at most
#: SMOOTH_WIDTH log(count) m more conservative than the exact formula per level.
SMOOTH_WIDTH = 5.0
#: The NLP's keep-in rows are in units of this length (m), so they are of order one.
KEEP_IN_SCALE = 100.0


def area_distance(points_xy: np.ndarray, instance) -> np.ndarray:
    """``(...)``: max over the instance's areas of the exact signed distance (m) of
    horizontal points ``(..., 2)`` to the area's boundary (positive inside one)."""
    from covert_nmpc.model.polygon import signed_distance

    return np.max(np.stack([signed_distance(points_xy, a.vertices) for a in instance.keep_in], axis=-1), axis=-1)


def keep_in_margin(states: np.ndarray, instance, h) -> np.ndarray:
    """Margins ``(...)`` of states ``(..., 5)`` of UAVs ``h`` (index or broadcastable array)."""
    D = np.asarray(own_safety_margins(instance)[h], dtype=float)
    return area_distance(states[..., :2], instance) - D


def slowest_speed(params) -> float:
    """v_min = V_max / n_v, the slowest speed of the grid (14) and of the NMPC's box (m/s)."""
    return params.V_max / params.n_v


def turn_radius(params) -> float:
    """R = v_min^2 / (g tan Phi_max), the tightest level turn (m)."""
    return slowest_speed(params) ** 2 / (params.g * math.tan(params.Phi_max))


def levelling_drift(theta, params) -> np.ndarray:
    """v_min tau (1 - cos theta): how far the turning disc's centre can move while the
    levelling slot takes theta to 0 (m)."""
    return slowest_speed(params) * params.tau * (1 - np.cos(theta))


def turn_centres(states: np.ndarray, radius: float) -> np.ndarray:
    """``(..., 2, 2)``: the centres of the two turning discs (left, right) of states ``(..., 5)``."""
    psi = states[..., 4]
    left = np.stack([-np.sin(psi), np.cos(psi)], axis=-1)
    return states[..., None, :2] + np.stack([left, -left], axis=-2) * radius


def _formulas(instance) -> list:
    return [formula(a.vertices) for a in instance.keep_in]


def _flat_planes(instance) -> np.ndarray:
    """Every halfplane of every area's formula ``(H, 3)``, area after area, depth first."""
    return np.concatenate([f.flat_halfplanes() for f in _formulas(instance)], axis=0)


def _count(structure: tuple) -> int:
    """The halfplanes of a formula of this structure."""
    n_planes, pockets = structure
    return n_planes + sum(_count(q) for q in pockets)


class _PlaneRows:
    """Row k of a parameter block ``(H, 3)`` as a triple, for the formula's evaluation."""

    def __init__(self, P, name: str) -> None:
        self.P, self.name = P, name

    def __getitem__(self, k: int):
        return (self.P.get(self.name, k, 0), self.P.get(self.name, k, 1), self.P.get(self.name, k, 2))


class KeepIn(UavConstraint):
    name = "keep_in"
    unit = "m"
    layer = Layer.SAFETY
    weight_field = "keep_in_per_m"
    metric = "keep_in_violations"
    metric_label = "operating-area exits"
    PLANES = "ki_planes"

    def active(self, instance):
        return bool(instance.keep_in)

    def nlp_key(self, instance):
        """The areas' formulas' structures (what fixes the rows)."""
        return tuple(f.structure for f in _formulas(instance)) if self.active(instance) else None

    def nlp_present(self, shape):
        return shape.key(self.name) is not None

    def state_margins(self, states, owner, instance):
        return keep_in_margin(states, instance, owner)[..., None]

    def start_refusals(self, start):
        out = []
        distance = area_distance(start.uav_states[:, :2], start)
        for h in np.flatnonzero(distance < 0):
            x, y = start.uav_states[h, :2]
            out.append(f"UAV {h + 1} starts at ({x:g}, {y:g}) m (uavs[{h}].state), {-distance[h]:.1f} m outside every operating area ([[keep_in]])")
        return out

    # NLP: ki_planes (H, 3), ki_D (N,) = max(D_h, 0)
    def nlp_blocks(self, shape):
        return ((self.PLANES, (sum(_count(s) for s in shape.key(self.name)), 3)), ("ki_D", (shape.n_uavs,)))

    def nlp_values(self, instance, shape):
        return {self.PLANES: _flat_planes(instance), "ki_D": np.maximum(own_safety_margins(instance), 0.0)}

    def nlp_path_rows(self, stage, P, shape):
        """Per UAV h: (F(p_xy) - max(D_h, 0)) / KEEP_IN_SCALE."""
        import casadi as ca

        planes, structure, ops = _PlaneRows(P, self.PLANES), shape.key(self.name), casadi_ops()
        rows = [
            (union_value(structure, planes, pos[0], pos[1], ops, SMOOTH_WIDTH) - P.get("ki_D", h)) / KEEP_IN_SCALE
            for h, pos in enumerate(stage.positions)
        ]
        return ca.vertcat(*rows)


class TerminalKeepIn(TerminalConstraint):
    """The turning disc at l = L inside an area (see the module text); one margin (m)."""

    name = "terminal_keep_in"
    unit = "m"
    weight_field = "keep_in_per_m"
    PLANES = "tki_planes"

    def active(self, instance):
        return super().active(instance) and bool(instance.keep_in) and instance.params.Phi_max > 0

    def terminal_margins(self, states, instance):
        p = instance.params
        R = turn_radius(p)
        return (np.max(area_distance(turn_centres(states, R), instance), axis=-1) - R - levelling_drift(states[..., 3], p))[..., None]

    def nlp_key(self, instance):
        """The planner's index (the rows are on its state) and the areas' formulas' structures."""
        return (int(instance.planner), tuple(f.structure for f in _formulas(instance))) if self.active(instance) else None

    # NLP: tki_planes (H, 3), tki_R () = R, tki_vt () = v_min tau
    def nlp_blocks(self, shape):
        return ((self.PLANES, (sum(_count(s) for s in shape.key(self.name)[1]), 3)), ("tki_R", ()), ("tki_vt", ()))

    def nlp_values(self, instance, shape):
        p = instance.params
        return {self.PLANES: _flat_planes(instance), "tki_R": np.array(turn_radius(p)), "tki_vt": np.array(slowest_speed(p) * p.tau)}

    def nlp_path_rows(self, stage, P, shape):
        """At l = L: (smooth max over the sides of F(centre) - R - v_min tau (1 - cos theta)) / KEEP_IN_SCALE."""
        import casadi as ca

        if stage.l != shape.L:
            return None
        planner, structure = shape.key(self.name)
        state = stage.states[planner]
        R = P.get("tki_R")
        planes = _PlaneRows(P, self.PLANES)
        ops = casadi_ops()
        sides = []
        for s in (1.0, -1.0):
            cx = state[0] - s * R * ca.sin(state[4])
            cy = state[1] + s * R * ca.cos(state[4])
            sides.append(union_value(structure, planes, cx, cy, ops, SMOOTH_WIDTH) - R)
        drift = P.get("tki_vt") * (1 - ca.cos(state[3]))
        return ca.vertcat((max_lower(sides, ops, SMOOTH_WIDTH) - drift) / KEEP_IN_SCALE)


KEEP_IN = KeepIn()
TERMINAL_KEEP_IN = TerminalKeepIn()
