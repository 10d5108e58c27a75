"""When two first commands agree (docs/model.md section 7).

Continuous backends solve with slightly different estimates and never agree to the last
bit, so two commands [v, mu, phi] agree when every component differs by at most
:data:`COMMAND_AGREEMENT_TOL` of its bound (V_max, U_max, Phi_max). The decentralised
guarantee (:mod:`covert_nmpc.sim.disagreement`) and the shadow runs
(:mod:`comparisons.experiments.shadow`) both use it.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.params import ModelParams

#: Two commands agree when each component differs by at most this share of its bound.
COMMAND_AGREEMENT_TOL = 1e-3


def command_scale(params: ModelParams) -> np.ndarray:
    """The bounds [V_max, U_max, Phi_max] that command differences are measured in
    (a zero bound counts as 1e-12)."""
    return np.maximum(np.array([params.V_max, params.U_max, params.Phi_max], dtype=float), 1e-12)


def command_distance(a: np.ndarray, b: np.ndarray, params: ModelParams) -> np.ndarray:
    """Largest component difference of commands ``a`` and ``b`` (..., 3), as a share of its bound."""
    return np.max(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)) / command_scale(params), axis=-1)


def commands_agree(a: np.ndarray, b: np.ndarray, params: ModelParams) -> np.ndarray | bool:
    """Whether commands ``a`` and ``b`` agree within :data:`COMMAND_AGREEMENT_TOL`."""
    return command_distance(a, b, params) <= COMMAND_AGREEMENT_TOL
