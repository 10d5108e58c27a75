"""The objective (13) as the NLP minimises it: -J with a smooth surrogate of |x|.

    J = sum_h sum_j sum_{l=1..L} w_h lambda^l (kappa |dgamma_hj(l)| + |dd_hj(l)|)

dgamma is the signed angle between consecutive horizontal node-minus-UAV vectors
(:func:`covert_nmpc.model.disguise.bearing_change_casadi`), which equals the wrapped
bearing difference and does not jump at +-pi; dd = d_hj(l) - d_hj(l-1).

Two surrogates of |x| (:class:`AbsMode`):

- SMOOTH: sqrt(x^2 + eps^2), applied to kappa*dgamma and to dd (both in metres);
  it overestimates |x| by at most eps per term and tends to J as eps -> 0.
- SIGN_FIX: s*x with s = sign(x) at the current guess, a parameter. The signed sum
  is a lower bound of J that is tight at the guess, so maximising it and repeating
  never lowers the exact J of the iterate (a minorise-maximise scheme).
"""

from __future__ import annotations

from typing import Callable

import casadi as ca
import numpy as np

from covert_nmpc.model.disguise import bearing_change_casadi
from covert_nmpc.nmpc.options import AbsMode
from covert_nmpc.nmpc.parameters import ParamSymbols

#: surrogate of |x| for term ``k`` (0: angle, 1: distance) of pair (h, j) at step l
AbsSurrogate = Callable[[ca.SX, int, int, int, int], ca.SX]


def abs_surrogate(mode: AbsMode, eps: float, P: ParamSymbols) -> AbsSurrogate:
    if mode is AbsMode.SMOOTH:
        eps2 = float(eps) ** 2
        return lambda x, h, j, l, k: ca.sqrt(x * x + eps2)
    return lambda x, h, j, l, k: P.get("sign", h, j, l - 1, k) * x


def disguise_pieces(
    prev_pos: list[ca.SX], next_pos: list[ca.SX], d_prev: list[list[ca.SX]], d_next: list[list[ca.SX]], P: ParamSymbols, l: int
) -> list[list[tuple[ca.SX, ca.SX]]]:
    """``[h][j]`` = (kappa * dgamma_hj(l), dd_hj(l)): the two arguments of |.| in (10)."""
    kappa = P.get("kappa")
    out = []
    for h in range(len(prev_pos)):
        row = []
        for j in range(P.layout.shape.n_nodes):
            rel_prev = P.get("q", j, l - 1)[0:2] - prev_pos[h][0:2]
            rel_next = P.get("q", j, l)[0:2] - next_pos[h][0:2]
            row.append((kappa * bearing_change_casadi(rel_prev, rel_next), d_next[h][j] - d_prev[h][j]))
        out.append(row)
    return out


def stage_objective(pieces: list[list[tuple[ca.SX, ca.SX]]], P: ParamSymbols, l: int, absfun: AbsSurrogate) -> ca.SX:
    """Surrogate of step l's share of J: sum_h sum_j w_h lambda^l (|a| + |b|)."""
    total = 0
    for h, row in enumerate(pieces):
        w = P.get("weight", h, l - 1)
        for j, (angle, dist) in enumerate(row):
            total = total + w * (absfun(angle, h, j, l, 0) + absfun(dist, h, j, l, 1))
    return total


def signs_of(values: np.ndarray) -> np.ndarray:
    """Signs for AbsMode.SIGN_FIX: sign(x), with +1 at 0 (either sign is tight there)."""
    return np.where(np.asarray(values) < 0, -1.0, 1.0)
