"""The optional flight-path bound |theta_h(l)| <= theta_max (docs/model.md section 2).

Margin theta_max - |theta_h| in radians, per UAV h and instant l = 1..L; active only when
``theta_max`` is set. In the NLP it is a bound on the theta variables; the tree search
removes a vertex beyond it with its subtree; on the truth an (instant, flying UAV)
beyond it counts in ``flight_path_violations``.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.specs.base import Layer, UavConstraint


def flight_path_margin(theta: np.ndarray, instance) -> np.ndarray | None:
    """Margin theta_max - |theta| of the optional flight-path bound; None when unbounded."""
    theta_max = instance.params.theta_max
    return None if theta_max is None else theta_max - np.abs(theta)


class FlightPath(UavConstraint):
    name = "flight_path"
    unit = "rad"
    layer = Layer.SAFETY
    bounded_states = (3,)
    weight_field = "flight_path_per_rad"
    metric = "flight_path_violations"
    metric_label = "theta-envelope violations"

    def active(self, instance):
        return instance.params.theta_max is not None

    def state_margins(self, states, owner, instance):
        return flight_path_margin(states[..., 3], instance)[..., None]

    def nlp_state_bounds(self, instance, backoff):
        theta_max = instance.params.theta_max
        lb, ub = np.full((instance.n_uavs, 5), -np.inf), np.full((instance.n_uavs, 5), np.inf)
        if theta_max is not None:
            lb[:, 3], ub[:, 3] = -theta_max + backoff, theta_max - backoff
        return lb, ub


FLIGHT_PATH = FlightPath()
