"""The objective (13) as the NLP minimises it: -J, each objective term of the shape by its
NLP surrogate on the slot's record (:class:`~covert_nmpc.model.specs.objective.NlpSlot`) (:meth:`~covert_nmpc.model.specs.ObjectiveTerm.nlp_stage`; the disguise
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

from covert_nmpc.model.specs.disguise_term import abs_bearing_change
from covert_nmpc.model.specs.objective import NlpSlot, Surrogate
from covert_nmpc.nmpc.options import AbsMode, NmpcOptions
from covert_nmpc.nmpc.parameters import ParamSymbols

__all__ = ["abs_bearing_change", "signs_of", "stage_objective", "surrogate_of"]


def surrogate_of(options: NmpcOptions) -> Surrogate:
    """The objective terms' NLP smoothing, from the NMPC's options."""
    return Surrogate(options.nlp.abs_mode is AbsMode.SMOOTH, options.nlp.eps, options.nlp.eps_angle, options.nlp.softening)


def stage_objective(slot: NlpSlot, P: ParamSymbols, options: NmpcOptions) -> ca.SX:
    """Surrogate of slot l's share of J: the stage cost of every objective term of the
    NLP's shape, in registry order, each written on the slot's record and reading its
    own parameter blocks."""
    surrogate = surrogate_of(options)
    total = None
    for term in P.layout.shape.terms():
        part = term.nlp_stage(slot, P.of(term.name), surrogate)
        total = part if total is None else total + part
    if total is None:
        raise ValueError("no objective term is registered")
    return total


def signs_of(values: np.ndarray) -> np.ndarray:
    """Signs for AbsMode.SIGN_FIX: sign(x), with +1 at 0 (either sign is tight there)."""
    return np.where(np.asarray(values) < 0, -1.0, 1.0)
