"""The energy term of the objective: J loses ``weight`` x E_h per UAV (docs/model.md section 15).

On when ``[energy] weight`` > 0 (the instance's :attr:`~covert_nmpc.model.PlanningInstance.energy`);
with weight 0 (the default) the term is not active and J is the paper's. It is the
worked example of a term that reads the commands (docs/extending.md).

Slot l's unweighted part for UAV h, from its :class:`~covert_nmpc.model.specs.objective.SlotInput`
(the state at l - 1, the command (v, mu, phi) held over the slot, the previous command's
speed v_prev, the altitudes at both ends):

    part = -(E_slot + E_step - c G),    G = m g (z(l) - z(l-1)) + m (v^2 - v_prev^2) / 2

* ``E_slot`` = int max(0, P(t)) dt of the slot, clipped exactly
  (:func:`~covert_nmpc.model.energy.slot_energy`); ``E_step`` = max(0, m (v^2 - v_prev^2) / 2)
  (:func:`~covert_nmpc.model.energy.speed_step_energy`), 0 at slot 1 when the instance
  does not know the UAV's previous speed (then v_prev = v in G too);
* ``G`` is the mechanical energy the slot stores; summed over the slots it is
  M(L) - M(0) with M = m g z + m v^2 / 2, so ``c G`` (c = ``terminal_credit``, default
  0.5, docs/model.md section 15) is the terminal value of the energy stored in altitude
  and speed: a plan that ends low and slow does not look cheap. With c = 1 the part is
  minus the energy dissipated: drag, and what the clip and the braking throw away.

The NLP's stage cost is the same with ``E_slot`` by
:func:`~covert_nmpc.model.energy.slot_energy_casadi` (the closed form plus a smooth
surrogate of the clip, exact where P >= 0) and max(0, .) of the speed step by
:func:`~covert_nmpc.model.energy.smooth_plus`. NLP blocks: ``c1``, ``c2``, ``mass``,
``weight``, ``credit`` (scalars), ``prev_speed`` (N,) and ``has_prev`` (N,) (1 where the
previous speed is known, 0 where the block holds 0 in its stead).

The tree searches need no bound of their own: a per-UAV share is complete at each leaf
(the branch and bound's bounds are the candidates' shares, whatever their sign).
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.energy import NLP_STEP_BAND_J, mechanical_gain, slot_energy, slot_energy_casadi, smooth_plus, speed_step_energy
from covert_nmpc.model.specs.objective import ObjectiveTerm


class Energy(ObjectiveTerm):
    name = "energy"
    reads_commands = True

    def active(self, instance):
        return instance.energy is not None and instance.energy.in_objective

    def weights(self, instance):
        return np.full(instance.n_uavs, float(instance.energy.weight))

    def part(self, slot, instance):
        e, p = instance.energy, instance.params
        v, mu, phi = slot.controls[..., 0], slot.controls[..., 1], slot.controls[..., 2]
        spent = slot_energy(slot.before.states[..., 3], v, mu, phi, p.tau, e, p.g) + speed_step_energy(v, slot.prev_speed, e.mass)
        v_prev = np.where(np.isnan(slot.prev_speed), v, slot.prev_speed)
        gain = mechanical_gain(slot.after.states[..., 2] - slot.before.states[..., 2], v, v_prev, e.mass, p.g)
        return -(spent - e.terminal_credit * gain)

    # -- the NLP ----------------------------------------------------------------------------
    def nlp_key(self, instance):
        return True if self.active(instance) else None

    def nlp_present(self, shape):
        return shape.key(self.name) is not None

    def nlp_blocks(self, shape, signs):
        N = shape.n_uavs
        return tuple((name, ()) for name in ("c1", "c2", "mass", "weight", "credit")) + (("prev_speed", (N,)), ("has_prev", (N,)))

    def nlp_values(self, instance, signs):
        e = instance.energy
        known = np.full(instance.n_uavs, np.nan) if instance.prev_speeds is None else np.asarray(instance.prev_speeds)
        has = np.isfinite(known)
        scalars = {"c1": e.c1, "c2": e.c2, "mass": e.mass, "weight": e.weight, "credit": e.terminal_credit}
        return {**{k: np.array(float(v)) for k, v in scalars.items()}, "prev_speed": np.where(has, known, 0.0), "has_prev": has.astype(float)}

    def nlp_stage(self, slot, P, surrogate):
        """sum_h weight x -(E_slot + E_step - c G) with the surrogates of the module text."""
        c1, c2, mass, credit = P.get("c1"), P.get("c2"), P.get("mass"), P.get("credit")
        total = 0
        for h, (before, after, u) in enumerate(zip(slot.states_before, slot.states_after, slot.controls)):
            v = u[0]
            if slot.prev_controls is None:  # slot 1: the instance's previous speed where known, else v (no step)
                known = P.get("has_prev", h)
                v_prev = known * P.get("prev_speed", h) + (1 - known) * v
            else:
                v_prev = slot.prev_controls[h][0]
            kinetic = 0.5 * mass * (v * v - v_prev * v_prev)
            spent = slot_energy_casadi(before[3], v, u[1], u[2], slot.tau, c1, c2, mass, slot.g) + smooth_plus(kinetic, NLP_STEP_BAND_J)
            gain = mechanical_gain(after[2] - before[2], v, v_prev, mass, slot.g)
            total = total - (spent - credit * gain)
        return P.get("weight") * total


ENERGY = Energy()
