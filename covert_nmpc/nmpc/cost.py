"""The objective (13) as the NLP minimises it: -J with smooth surrogates of |x|.

    J = sum_h sum_j sum_{l=1..L} w_h lambda^l (kappa |dgamma_hj(l)| + |dd_hj(l)|)

with dgamma the wrapped change of the bearing from UAV h to node j and
dd = d_hj(l) - d_hj(l-1).

**Bearing term.** |dgamma| is the angle between the consecutive horizontal
node-minus-UAV vectors r1 = r(l-1), r2 = r(l): atan2(|r1 x r2|, r1 . r2), which has
no cut at +-pi (a bearing crossing +-pi is a small angle). It is not smooth where a
UAV is straight above a node (r = 0: the bearing is undefined and its gradient grows
like 1/|r|), and J likes such passes: the sum of |dd| over a pass grows as the pass
gets closer, while the bearing sweep stays pi. The NLP therefore uses the angle
between the 3-D vectors (r1, s) and (r2, s), s = ``softening`` (m):

    atan2(sqrt(|r1 x r2|^2 + s^2 |r1 - r2|^2 + e^2 (r1 . r2 + s^2)^2), r1 . r2 + s^2)

whose arguments never vanish together, so it is smooth everywhere (e =
``eps_angle`` rounds its minimum 0). For |r| >> s it is the horizontal angle, and
with s = e = 0 it is |dgamma| exactly.

**Distance term** (:class:`AbsMode`): SMOOTH uses sqrt(dd^2 + eps^2) (eps in m);
SIGN_FIX uses s*dd with s = sign(dd) at the current guess, a parameter, a lower
bound of |dd| tight at the guess, maximised round after round (a minorise-maximise
scheme). The bearing term needs no sign: its surrogate is already smooth.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from covert_nmpc.nmpc.options import AbsMode, NmpcOptions
from covert_nmpc.nmpc.parameters import ParamSymbols


def abs_bearing_change(rel_prev: ca.SX, rel_next: ca.SX, softening: float, smoothing: float) -> ca.SX:
    """Smooth surrogate of |wrap(gamma(l) - gamma(l-1))| of (13), see the module text."""
    cross = rel_prev[0] * rel_next[1] - rel_prev[1] * rel_next[0]
    dot = rel_prev[0] * rel_next[0] + rel_prev[1] * rel_next[1] + softening**2
    diff = rel_next - rel_prev
    sine = ca.sqrt(cross * cross + softening**2 * ca.sumsqr(diff) + smoothing**2 * dot * dot)
    return ca.atan2(sine, dot)


def stage_objective(
    prev_pos: list[ca.SX],
    next_pos: list[ca.SX],
    d_prev: list[list[ca.SX]],
    d_next: list[list[ca.SX]],
    P: ParamSymbols,
    l: int,
    options: NmpcOptions,
) -> ca.SX:
    """Surrogate of step l's share of J: sum_h sum_j w_h lambda^l (kappa |dgamma| + |dd|)."""
    kappa = P.get("kappa")
    smooth = options.abs_mode is AbsMode.SMOOTH
    eps2 = float(options.eps) ** 2
    total = 0
    for h in range(len(prev_pos)):
        w = P.get("weight", h, l - 1)
        for j in range(P.layout.shape.n_nodes):
            rel_prev = P.get("q", j, l - 1)[0:2] - prev_pos[h][0:2]
            rel_next = P.get("q", j, l)[0:2] - next_pos[h][0:2]
            dd = d_next[h][j] - d_prev[h][j]
            angle = abs_bearing_change(rel_prev, rel_next, options.softening, options.eps_angle)
            dist = ca.sqrt(dd * dd + eps2) if smooth else P.get("sign", h, j, l - 1) * dd
            total = total + w * (kappa * angle + dist)
    return total


def signs_of(values: np.ndarray) -> np.ndarray:
    """Signs for AbsMode.SIGN_FIX: sign(x), with +1 at 0 (either sign is tight there)."""
    return np.where(np.asarray(values) < 0, -1.0, 1.0)
