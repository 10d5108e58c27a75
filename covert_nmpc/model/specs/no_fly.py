"""No-fly zones: vertical cylinders that no UAV may enter (docs/model.md section 5).

A zone has a centre (x, y), a radius r (m) and optionally an altitude ceiling c (m)
above which flying over it is allowed. As UAV i plans, UAV h with D_h = Delta^u_ih
(D_i = 0) must keep, at every l = 1..L, for every zone,

    ||p_h(l)_xy - centre|| >= r + D_h     or     z_h(l) >= c + D_h

(robust: every position within D_h of the estimate stays outside; D_h is the signed
margin of the instance's formulation, :func:`~covert_nmpc.model.formulation.own_safety_margins`,
-D_h for another UAV in the consistent one: that UAV keeps its own zones). Margin, in metres,
per UAV h, zone k and instant l: max(||p_xy - centre|| - (r + D_h), z - (c + D_h)),
the second term left out without a ceiling. Rows of the checker h Z + k, violations
indexed (h, k, l).

* Tree search: a vertex inside a zone is removed with its subtree (a per-UAV constraint
  on single states); the brute force, the fallback rule and the random baseline's
  scoring go through the shared checker or the same margin.
* NLP: one row per UAV, zone and stage, on squared horizontal distances,

      (rho^2 - R^2 (1 - sigma(z))) / max(R, 1 m)^2 >= 0,   R = r + D_h,

  where sigma(z) = smoothstep((z - (c + D_h)) / CEILING_BAND), clipped to [0, 1] (0
  without a ceiling). **[choice]** The disjunction "outside or above" is not smooth;
  this row is C^1 and implies it: at or below c + D_h it is exactly rho >= R, above it
  it is implied by the vertical term anyway, and within CEILING_BAND above the
  ceiling the NLP still keeps partly out (conservative, never wrong).
* On the truth: an (instant, flying UAV) inside a zone counts in ``no_fly_violations``;
  the feasibility check refuses a UAV that starts inside one.

Zones come from the scenario (``[[no_fly]]`` tables) and travel in the planning
instance (optional ``no_fly`` list, docs/instances.md).
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.formulation import own_safety_margins
from covert_nmpc.model.specs.base import MIN_SCALE, Layer, UavConstraint

#: Height (m) over which the NLP's row relaxes above a zone's ceiling (see the module text).
CEILING_BAND = 10.0
#: Stands for "no ceiling" in the NLP's parameters (the clipped smoothstep is 0 there).
_NO_CEILING = 1e12


def _zone_arrays(instance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres ``(Z, 2)``, radii ``(Z,)`` and ceilings ``(Z,)`` (+inf: none)."""
    zones = instance.no_fly
    centres = np.array([z.center for z in zones], dtype=float).reshape(-1, 2)
    radii = np.array([z.radius for z in zones], dtype=float)
    ceilings = np.array([np.inf if z.ceiling is None else z.ceiling for z in zones], dtype=float)
    return centres, radii, ceilings


def no_fly_margin(states: np.ndarray, instance, h) -> np.ndarray:
    """Margins ``(..., Z)`` of states ``(..., 5)`` of UAVs ``h`` (index or broadcastable
    array) against every zone: max(||p_xy - centre|| - (r + D_h), z - (c + D_h))."""
    centres, radii, ceilings = _zone_arrays(instance)
    D = np.asarray(own_safety_margins(instance)[h], dtype=float)[..., None]
    delta = states[..., None, :2] - centres  # (..., Z, 2)
    horizontal = np.sqrt(np.sum(delta * delta, axis=-1)) - (radii + D)
    with np.errstate(invalid="ignore"):
        vertical = states[..., 2][..., None] - (ceilings + D)  # -inf without a ceiling
    return np.maximum(horizontal, vertical)


class NoFly(UavConstraint):
    name = "no_fly"
    unit = "m"
    layer = Layer.SAFETY
    weight_field = "no_fly_per_m"
    metric = "no_fly_violations"
    metric_label = "no-fly entries"

    def active(self, instance):
        return bool(instance.no_fly)

    def rows_per_uav(self, instance):
        return len(instance.no_fly)

    def index(self, row, col, instance):
        """(UAV h, zone k, l), also with one zone."""
        Z = len(instance.no_fly)
        return (row // Z, row % Z, col + 1)

    def state_margins(self, states, owner, instance):
        return no_fly_margin(states, instance, owner)

    def start_refusals(self, start):
        out = []
        margins = no_fly_margin(start.uav_states, start, np.arange(start.n_uavs))  # (N, Z)
        for h, k in zip(*np.nonzero(margins < 0)):
            out.append(f"UAV {h + 1} starts inside no-fly zone {k} (no_fly[{k}]: {start.no_fly[k].describe()}) (uavs[{h}].state)")
        return out

    # NLP: nf_xy (Z, 2) centres, nf_r2 (N, Z) = (r + D_h)^2, nf_inv (N, Z) = 1 / max(r + D_h, 1 m)^2,
    # nf_floor (N, Z) = c + D_h (a huge number without a ceiling)
    def nlp_key(self, instance):
        return len(instance.no_fly) if instance.no_fly else None

    def nlp_present(self, shape):
        return shape.key(self.name) is not None

    def nlp_blocks(self, shape):
        Z = shape.key(self.name)
        N = shape.n_uavs
        return (("nf_xy", (Z, 2)), ("nf_r2", (N, Z)), ("nf_inv", (N, Z)), ("nf_floor", (N, Z)))

    def nlp_values(self, instance, shape):
        centres, radii, ceilings = _zone_arrays(instance)
        D = own_safety_margins(instance)[:, None]
        R = np.maximum(radii[None, :] + D, 0.0)  # a loosened radius below 0: no row
        floor = np.where(np.isfinite(ceilings)[None, :], ceilings[None, :] + D, _NO_CEILING)
        return {"nf_xy": centres, "nf_r2": R**2, "nf_inv": 1.0 / np.maximum(R, MIN_SCALE) ** 2, "nf_floor": floor}

    def nlp_path_rows(self, stage, P, shape):
        """Per UAV h (major) and zone k: (rho^2 - R^2 (1 - sigma(z))) / max(R, 1 m)^2."""
        import casadi as ca

        rows = []
        for h, pos in enumerate(stage.positions):
            for k in range(shape.key(self.name)):
                rho2 = ca.sumsqr(pos[0:2] - P.get("nf_xy", k))
                t = ca.fmin(ca.fmax((pos[2] - P.get("nf_floor", h, k)) / CEILING_BAND, 0), 1)
                above = t * t * (3 - 2 * t)  # smoothstep: 0 at or below the ceiling, 1 a band above
                rows.append((rho2 - P.get("nf_r2", h, k) * (1 - above)) * P.get("nf_inv", h, k))
        return ca.vertcat(*rows)


NO_FLY = NoFly()
