"""The objective (13) as the NLP minimises it: -J, each registered objective term by its
NLP surrogate (:meth:`~covert_nmpc.model.specs.ObjectiveTerm.nlp_stage`; the disguise
term's smooth surrogates of |x| are described in
:mod:`covert_nmpc.model.specs.disguise_term`).

    J = sum_h sum_j sum_{l=1..L} w_h lambda^l (kappa |dgamma_hj(l)| + |dd_hj(l)|)

**Distance term** (:class:`AbsMode`): SMOOTH uses sqrt(dd^2 + eps^2) (eps in m);
SIGN_FIX uses s*dd with s = sign(dd) at the current guess, a parameter, a lower
bound of |dd| tight at the guess, maximised round after round (a minorise-maximise
scheme). The bearing term needs no sign: its surrogate is already smooth.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from covert_nmpc.model.specs import registered_terms
from covert_nmpc.model.specs.disguise_term import abs_bearing_change
from covert_nmpc.model.specs.objective import Surrogate
from covert_nmpc.nmpc.options import AbsMode, NmpcOptions
from covert_nmpc.nmpc.parameters import ParamSymbols

__all__ = ["abs_bearing_change", "signs_of", "stage_objective", "surrogate_of"]


def surrogate_of(options: NmpcOptions) -> Surrogate:
    """The objective terms' NLP smoothing, from the NMPC's options."""
    return Surrogate(options.nlp.abs_mode is AbsMode.SMOOTH, options.nlp.eps, options.nlp.eps_angle, options.nlp.softening)


def stage_objective(
    prev_pos: list[ca.SX],
    next_pos: list[ca.SX],
    d_prev: list[list[ca.SX]],
    d_next: list[list[ca.SX]],
    P: ParamSymbols,
    l: int,
    options: NmpcOptions,
) -> ca.SX:
    """Surrogate of step l's share of J: every registered term's, in registry order."""
    surrogate = surrogate_of(options)
    total = None
    for term in registered_terms():
        part = term.nlp_stage(prev_pos, next_pos, d_prev, d_next, P, l, surrogate)
        total = part if total is None else total + part
    if total is None:
        raise ValueError("no objective term is registered")
    return total


def signs_of(values: np.ndarray) -> np.ndarray:
    """Signs for AbsMode.SIGN_FIX: sign(x), with +1 at 0 (either sign is tight there)."""
    return np.where(np.asarray(values) < 0, -1.0, 1.0)
