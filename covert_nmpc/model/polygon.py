"""Simple polygons for the operating areas (docs/model.md section 5, keep-in areas).

Two functions of a point p and a simple polygon P (convex or not), both positive inside:

* :func:`signed_distance`, exact: the distance from p to the boundary of P, positive
  inside, negative outside (even-odd point-in-polygon test and the distance to the
  nearest edge). The shared checker's margin.
* :func:`formula` / :func:`formula_value`, a min/max formula of the edges' halfplanes
  whose zero set is the boundary of P (the **convex deficiency tree**: P is its convex
  hull H without its pockets Q_1..Q_m, each pocket a simple polygon with fewer vertices
  than P, recursively), so that

      f_P(p) = min( min_k a_k . p - b_k  (the hull's halfplanes),  -f_Q1(p), ..., -f_Qm(p) ).

  f_P has the sign of the signed distance and never exceeds it in magnitude: a halfplane
  is exact; inside an intersection min is exact and outside it over-estimates the
  (negative) distance; a complement swaps inside and outside; so by induction
  0 < f_P <= sd_P inside and sd_P <= f_P < 0 outside. The NLP holds f_P through its
  smooth lower bound (:func:`smooth_lower`): log-sum-exp minima and maxima of width
  ``width``, shifted so that they bound from the right side, are C^inf and bound f_P
  from below, so a row smooth_lower >= D implies sd_P >= D for D >= 0.

Every function is written once for numpy (points ``(..., 2)``) and, where the NLP needs
it, for CasADi (an ``ops`` namespace, as :mod:`covert_nmpc.model.kinematics` does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np


def signed_area(vertices: np.ndarray) -> float:
    """Shoelace area of a polygon ``(V, 2)``: > 0 counter-clockwise."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def counter_clockwise(vertices: np.ndarray) -> np.ndarray:
    """The polygon's vertices in counter-clockwise order."""
    vertices = np.asarray(vertices, dtype=float)
    return vertices if signed_area(vertices) > 0 else vertices[::-1].copy()


def _segments_cross(p1, p2, q1, q2) -> bool:
    """Whether segments p1p2 and q1q2 share a point (touching counts)."""

    def orient(a, b, c) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    def on(a, b, c) -> bool:  # c on segment ab, given collinear
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    d1, d2, d3, d4 = orient(q1, q2, p1), orient(q1, q2, p2), orient(p1, p2, q1), orient(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 < 0 and d3 * d4 < 0:
        return True
    return (
        (d1 == 0 and on(q1, q2, p1)) or (d2 == 0 and on(q1, q2, p2)) or (d3 == 0 and on(p1, p2, q1)) or (d4 == 0 and on(p1, p2, q2))
    )


def self_intersection(vertices: np.ndarray) -> tuple[int, int] | None:
    """The first pair of edges (k, m) (edge k from vertex k to k+1) that meet although
    they are not neighbours, or that overlap as neighbours; None: the polygon is simple."""
    V = len(vertices)
    edges = [(vertices[k], vertices[(k + 1) % V]) for k in range(V)]
    for k in range(V):
        for m in range(k + 1, V):
            a, b = edges[k]
            c, d = edges[m]
            if m == k + 1 or (k == 0 and m == V - 1):
                # neighbours share one vertex; they must not fold back onto each other
                shared, other_k, other_m = (b, a, d) if m == k + 1 else (a, b, c)
                u, w = other_k - shared, other_m - shared
                if abs(u[0] * w[1] - u[1] * w[0]) <= 1e-12 * (np.dot(u, u) + np.dot(w, w)) and np.dot(u, w) > 0:
                    return (k, m)
                continue
            if _segments_cross(a, b, c, d):
                return (k, m)
    return None


def signed_distance(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Exact signed distance ``(...)`` from points ``(..., 2)`` to the boundary of the
    simple polygon ``(V, 2)``: positive inside, negative outside, 0 on the boundary."""
    p = np.asarray(points, dtype=float)[..., None, :]  # (..., 1, 2)
    a = np.asarray(vertices, dtype=float)
    b = np.roll(a, -1, axis=0)
    ab = b - a
    ap = p - a  # (..., V, 2)
    t = np.clip(np.sum(ap * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0.0, 1.0)
    nearest = ap - t[..., None] * ab
    distance = np.sqrt(np.min(np.sum(nearest * nearest, axis=-1), axis=-1))
    y = p[..., 1]
    straddles = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[:, 0] + (y - a[:, 1]) * ab[:, 0] / ab[:, 1]
    inside = np.sum(straddles & (p[..., 0] < x_cross), axis=-1) % 2 == 1
    return np.where(inside, distance, -distance)


def _hull(vertices: np.ndarray) -> list[int]:
    """Indices of the convex hull's corners (collinear points left out), counter-clockwise."""
    order = sorted(range(len(vertices)), key=lambda k: (vertices[k, 0], vertices[k, 1]))

    def cross(o, a, b) -> float:
        return (vertices[a, 0] - vertices[o, 0]) * (vertices[b, 1] - vertices[o, 1]) - (vertices[a, 1] - vertices[o, 1]) * (
            vertices[b, 0] - vertices[o, 0]
        )

    lower: list[int] = []
    for k in order:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], k) <= 0:
            lower.pop()
        lower.append(k)
    upper: list[int] = []
    for k in reversed(order):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], k) <= 0:
            upper.pop()
        upper.append(k)
    return lower[:-1] + upper[:-1]


@dataclass(frozen=True)
class Formula:
    """f_P of one polygon: ``halfplanes (H, 3)`` rows (a_x, a_y, b) with unit a, each
    a . p - b (positive inside the hull), and the pockets' formulas, subtracted."""

    halfplanes: np.ndarray
    pockets: tuple["Formula", ...]

    @property
    def structure(self) -> tuple:
        """The shape of the formula (numbers of halfplanes, nesting): what fixes the NLP's rows."""
        return (len(self.halfplanes), tuple(q.structure for q in self.pockets))

    def flat_halfplanes(self) -> np.ndarray:
        """Every halfplane of the formula ``(H_total, 3)``, depth first (the NLP's order)."""
        return np.concatenate([self.halfplanes] + [q.flat_halfplanes() for q in self.pockets], axis=0)


def formula(vertices: np.ndarray) -> Formula:
    """The convex deficiency tree of a simple polygon ``(V, 2)`` (see the module text)."""
    poly = counter_clockwise(np.asarray(vertices, dtype=float))
    hull = _hull(poly)
    corners = sorted(hull)  # a simple CCW polygon meets its hull's corners in hull order
    planes = []
    for k in range(len(corners)):
        a, b = poly[corners[k]], poly[corners[(k + 1) % len(corners)]]
        edge = b - a
        normal = np.array([-edge[1], edge[0]]) / math.hypot(edge[0], edge[1])  # inward (left) normal
        planes.append([normal[0], normal[1], float(normal @ a)])
    pockets = []
    V = len(poly)
    for k in range(len(corners)):
        start, stop = corners[k], corners[(k + 1) % len(corners)]
        chain = [(start + s) % V for s in range((stop - start) % V + 1)]
        if len(chain) < 3:
            continue
        pocket = poly[chain]
        if abs(signed_area(pocket)) <= 1e-9 * max(1.0, abs(signed_area(poly))):
            continue  # only collinear vertices along the hull's edge
        pockets.append(formula(pocket))
    return Formula(np.array(planes, dtype=float), tuple(pockets))


def _np_softmax(values, width):
    stacked = np.stack(np.broadcast_arrays(*values), axis=-1)
    top = np.max(stacked, axis=-1)
    return top + width * np.log(np.sum(np.exp((stacked - top[..., None]) / width), axis=-1))


def numpy_ops() -> SimpleNamespace:
    return SimpleNamespace(
        min=lambda v: np.min(np.stack(np.broadcast_arrays(*v), axis=-1), axis=-1),
        max=lambda v: np.max(np.stack(np.broadcast_arrays(*v), axis=-1), axis=-1),
        softmax=_np_softmax,
    )


def casadi_ops() -> SimpleNamespace:
    import casadi as ca

    def softmax(values, width):
        top = values[0]
        for v in values[1:]:
            top = ca.fmax(top, v)
        # exactly log-sum-exp (the max cancels): smooth, and its derivatives are exact
        return top + width * ca.log(sum(ca.exp((v - top) / width) for v in values))

    def hard(fn):
        def reduce(values):
            out = values[0]
            for v in values[1:]:
                out = fn(out, v)
            return out

        return reduce

    return SimpleNamespace(min=hard(ca.fmin), max=hard(ca.fmax), softmax=softmax)


def _halfplane(x, y, plane) -> Any:
    return plane[0] * x + plane[1] * y - plane[2]


def _evaluate(structure: tuple, planes, at: list[int], x, y, ops, width: float | None, lower: bool):
    """f (width None) or its smooth lower (upper: ``lower`` False) bound of the formula of
    ``structure``, its halfplanes read from ``planes`` from position ``at[0]`` on."""
    n_planes, pockets = structure
    items = []
    for _ in range(n_planes):
        items.append(_halfplane(x, y, planes[at[0]]))
        at[0] += 1
    for pocket in pockets:
        # -f_Q: a lower bound of it is minus an upper bound of f_Q
        items.append(-_evaluate(pocket, planes, at, x, y, ops, width, not lower))
    if width is None:
        return ops.min(items)
    # softmin = -softmax(-x) <= min; + width log(n) bounds it from above instead
    soft = -ops.softmax([-v for v in items], width)
    return soft if lower else soft + width * math.log(len(items))


def union_value(structures: tuple, planes, x, y, ops, width: float | None = None):
    """max over the areas of their f (width None), or its smooth lower bound: each area's
    smooth lower bound, their log-sum-exp maximum less width log(count). ``planes`` are
    the areas' flat halfplanes one after the other (rows indexable by an integer)."""
    at = [0]
    return max_lower([_evaluate(s, planes, at, x, y, ops, width, True) for s in structures], ops, width)


def max_lower(values: list, ops, width: float | None = None):
    """max of ``values`` (width None), or its smooth lower bound
    softmax(values) - width log(count) (exact for one value)."""
    if len(values) == 1:
        return values[0]
    if width is None:
        return ops.max(values)
    return ops.softmax(values, width) - width * math.log(len(values))


def formula_value(points: np.ndarray, f: Formula, width: float | None = None) -> np.ndarray:
    """f_P at points ``(..., 2)`` (width None), or the smooth lower bound the NLP holds."""
    p = np.asarray(points, dtype=float)
    return union_value((f.structure,), f.flat_halfplanes(), p[..., 0], p[..., 1], numpy_ops(), width)
