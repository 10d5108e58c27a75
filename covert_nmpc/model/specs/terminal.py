"""The level-off terminal set (``[planner] terminal = "level-off"``, docs/model.md
section 14): the planner's own state at the end of the horizon, l = L, must be one from
which a single slot levels off (theta = 0) inside the altitude band.

    terminal_theta     |theta_i(L)| <= U_max tau                                   rad
    terminal_altitude  Z_min <= z_i(L) + V_max tau sinc(theta_i(L)/2) sin(theta_i(L)/2) <= Z_max   m

The levelling slot is mu = -theta / tau (in the NMPC box, and on the grid (14) when theta
is on the grid's lattice of multiples of U_max tau / n_mu); by the exact step (1) it
changes the altitude by v tau sinc(theta/2) sin(theta/2), which has the sign of theta
and grows with v, so V_max bounds it. After it the UAV flies level (mu = 0) at constant
altitude for ever. Together with the band (2) at l = L, the terminal set is therefore
control invariant, and the planner's last plan shifted by one slot, with the levelling
slot appended, keeps the planner's own altitude band, flight-path bound and terminal set
at the next step: the own aircraft always has a next plan (recursive feasibility of its
own rows; the team's rows (7), (8), (12) depend on the world and the others).

Margins ``(..., R, 1)`` of the planner's own state at l = L (like the first-step rules,
scope :attr:`~covert_nmpc.model.specs.Scope.PLANNER`); the tree search removes the
planner's vertices of depth L outside the set; the NLP has rows at stage L on the
planner's state (the planner is part of the NLP's shape). A rule of one plan, not judged
on the truth (the truth's altitude and flight path are).
"""

from __future__ import annotations

import numpy as np

from covert_nmpc.model.formulation import TerminalSet
from covert_nmpc.model.kinematics import level_off_rise
from covert_nmpc.model.specs.base import ConstraintSpec, Judged, Layer, Scope


class TerminalConstraint(ConstraintSpec):
    """A rule on the planner's own state at l = L, active with the level-off terminal set:
    R margins from :meth:`terminal_margins`. Checker margins ``(..., R, 1)``, indices (r,)."""

    scope = Scope.PLANNER
    judged = Judged.PLAN
    #: the planner's own aircraft: kept before surveillance by the fallback rule
    layer = Layer.SAFETY
    instant = True

    def terminal_margins(self, states: np.ndarray, instance) -> np.ndarray:
        """Margins ``(..., R)`` of the planner's states ``(..., 5)`` at l = L."""
        raise NotImplementedError

    def active(self, instance):
        return instance.terminal is TerminalSet.LEVEL_OFF

    def margins(self, view):
        inst = view.instance
        return self.terminal_margins(view.tracks[..., inst.planner, inst.L, :], inst)[..., None]

    def index(self, row, col, instance):
        return (row,)

    def vertex_ok(self, states, owner, l, instance, tol):
        if l != instance.L:
            return None
        ok = np.ones(states.shape[0], dtype=bool)
        own = owner == instance.planner
        if own.any():
            ok[own] = np.all(self.terminal_margins(states[own], instance) >= -tol, axis=-1)
        return ok

    def nlp_key(self, instance):
        return int(instance.planner) if self.active(instance) else None

    def nlp_present(self, shape):
        return shape.key(self.name) is not None


class TerminalTheta(TerminalConstraint):
    """|theta_i(L)| <= U_max tau: one slot at most U_max levels off. Implied by the
    flight-path bound when theta_max <= U_max tau (then not active)."""

    name = "terminal_theta"
    unit = "rad"
    weight_field = "flight_path_per_rad"

    def active(self, instance):
        p = instance.params
        return super().active(instance) and (p.theta_max is None or p.theta_max > p.U_max * p.tau)

    def terminal_margins(self, states, instance):
        p = instance.params
        return (p.U_max * p.tau - np.abs(states[..., 3]))[..., None]

    def nlp_path_rows(self, stage, P, shape):
        """At l = L: theta_i (rad), within +-(U_max tau - backoff)."""
        if stage.l != shape.L:
            return None
        return stage.states[shape.key(self.name)][3]

    def nlp_bounds(self, instance, l, size, backoff):
        p = instance.params
        bound = p.U_max * p.tau - backoff
        return np.full(size, -bound), np.full(size, bound)


class TerminalAltitude(TerminalConstraint):
    """Z_min <= z_i(L) + rise <= Z_max, rise = V_max tau sinc(theta/2) sin(theta/2): the
    levelling slot stays in the band. Rows: the top (r = 0), the bottom (r = 1)."""

    name = "terminal_altitude"
    unit = "m"
    weight_field = "altitude_per_m"

    def terminal_margins(self, states, instance):
        p = instance.params
        level = states[..., 2] + level_off_rise(states[..., 3], p.V_max, p.tau)
        return np.stack([p.Z_max - level, level - p.Z_min], axis=-1)

    def nlp_path_rows(self, stage, P, shape):
        """At l = L: z_i + V_max tau sinc(theta_i/2) sin(theta_i/2) (m), in
        [Z_min + backoff, Z_max - backoff]; one two-sided row for both margins."""
        import casadi as ca

        if stage.l != shape.L:
            return None
        state = stage.states[shape.key(self.name)]
        return ca.vertcat(state[2] + level_off_rise(state[3], P.get("term_vmax"), P.get("tau"), casadi=True))

    # NLP: term_vmax () = V_max (tau is the NLP's own parameter)
    def nlp_blocks(self, shape):
        return (("term_vmax", ()),)

    def nlp_values(self, instance, shape):
        return {"term_vmax": np.array(instance.params.V_max)}

    def nlp_bounds(self, instance, l, size, backoff):
        p = instance.params
        return np.full(size, p.Z_min + backoff), np.full(size, p.Z_max - backoff)


TERMINAL_THETA = TerminalTheta()
TERMINAL_ALTITUDE = TerminalAltitude()
