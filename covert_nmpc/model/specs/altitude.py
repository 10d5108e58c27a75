"""The altitude band (2), robust (17): Z_min + D_h <= z_h(l) <= Z_max - D_h.

Margin min(z_h - (Z_min + D_h), (Z_max - D_h) - z_h) in metres, per UAV h and instant
l = 1..L, with D_h the signed margin of the instance's formulation
(:func:`~covert_nmpc.model.formulation.own_safety_margins`: the paper tightens every
UAV's band by D_h, the consistent formulation loosens the other UAVs' bands by D_h). In the NLP it is a bound on the altitude variables; the tree search removes a
vertex outside the band with its subtree; on the truth (zero margins) an (instant,
flying UAV) outside [Z_min, Z_max] counts in ``altitude_violations``.
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.formulation import own_safety_margins
from covert_nmpc.model.specs.base import Layer, UavConstraint


def altitude_margin(z: np.ndarray, instance, h) -> np.ndarray:
    """Altitude margin (2)/(17) of UAV ``h`` at altitudes ``z``, in metres.

    ``h`` is a UAV index, or an integer array of UAV indices broadcastable with ``z``.
    """
    p = instance.params
    D = own_safety_margins(instance)[h]
    return np.minimum(z - (p.Z_min + D), (p.Z_max - D) - z)


class Altitude(UavConstraint):
    name = "altitude"
    unit = "m"
    layer = Layer.SAFETY
    bounded_states = (2,)
    weight_field = "altitude_per_m"
    metric = "altitude_violations"
    metric_label = "altitude violations"

    def state_margins(self, states, owner, instance):
        return altitude_margin(states[..., 2], instance, owner)[..., None]

    def nlp_state_bounds(self, instance, backoff):
        p = instance.params
        lb, ub = np.full((instance.n_uavs, 5), -np.inf), np.full((instance.n_uavs, 5), np.inf)
        D = own_safety_margins(instance)
        lb[:, 2] = p.Z_min + D + backoff
        ub[:, 2] = p.Z_max - D - backoff
        return lb, ub

    def start_refusals(self, start):
        p = start.params
        out = []
        for h, z in enumerate(start.uav_states[:, 2]):
            if not p.Z_min <= z <= p.Z_max:
                out.append(f"UAV {h + 1} starts at z = {z:g} m (uavs[{h}].state), outside [{p.Z_min:g}, {p.Z_max:g}] m")
        return out


ALTITUDE = Altitude()
