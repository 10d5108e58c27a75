"""How the robust constraints of a planning instance are written (docs/model.md section 14).

:class:`Formulation`, the rows of the other UAVs:

- ``paper``: the paper's robust constraints (17)-(20) as docs/model.md section 5 writes
  them: every row of every UAV h tightened by the planner's error bound D_h on it.
- ``consistent``: a tube that the team keeps as a whole. Each UAV sets its own state
  exactly and keeps its own altitude band, no-fly zones and average distance (margin
  D_i = 0), so the truth of every other UAV h lies inside the nominal set and the
  planner's estimate of it within D_h of that set: the rows that protect another UAV's
  own state are loosened by D_h, not tightened; a pair of two other UAVs keeps
  S_0 - D_h - D_g on the estimates.

:class:`TerminalSet`, the end of the planner's own track:

- ``none``: no terminal condition (the paper).
- ``level-off``: the planner's state at l = L is one from which one slot levels off
  inside the altitude band (the ``terminal_*`` specs), so the own aircraft always has a
  next plan.

Both are data of the instance; the constraint specs read them here, in one place, and
every consumer (shared checker, tree search, NLP, fallback) follows the specs.
"""

from __future__ import annotations

import enum

import numpy as np

from covert_nmpc.errors import InputError


class Formulation(enum.Enum):
    PAPER = "paper"  #: (17)-(20) tightened for every UAV
    CONSISTENT = "consistent"  #: the other UAVs' own-safety and average-distance rows loosened


class TerminalSet(enum.Enum):
    NONE = "none"  #: no terminal condition (the paper)
    LEVEL_OFF = "level-off"  #: one slot from l = L levels off inside the band


class FirstStepMode(enum.Enum):
    """What the planner's first command is made safe against (docs/model.md section 10)."""

    OFF = "off"  #: nothing: the paper's rules
    GRID = "grid"  #: every grid command (14) of each other UAV from its estimated state
    REACHABLE = "reachable"  #: every command of the box: the others' one-slot reachable sets

    def __bool__(self) -> bool:
        return self is not FirstStepMode.OFF

    @classmethod
    def of(cls, value: object, field: str = "first_step_safe") -> "FirstStepMode":
        """A mode from a mode, its name, or a bool (the older key: true = grid, false = off)."""
        if isinstance(value, cls):
            return value
        if isinstance(value, bool):
            return cls.GRID if value else cls.OFF
        try:
            return cls(value)
        except ValueError:
            raise InputError(field, f"must be one of off, grid, reachable (or true = grid, false = off), got {value!r}") from None


def own_safety_margins(instance) -> np.ndarray:
    """``(N,)`` signed margins of the rows that protect a UAV's own state (altitude band,
    no-fly zones): the row of UAV h is the nominal one tightened by this much (m).

    ``paper``: D_h (tightened). ``consistent``: -D_h (loosened; 0 for the planner).
    """
    D = np.asarray(instance.uav_margins, dtype=float)
    return D if instance.formulation is Formulation.PAPER else -D


def pair_radius(instance, h, g) -> np.ndarray:
    """The distance the pair(s) (h, g), h != g, must keep (index arrays allowed), in m.

    ``paper``: S_0 + D_h + D_g for every pair (the project's pair rule, docs/model.md
    section 5). ``consistent``: the same for a pair with the planner (S_0 + D_g, (19)
    itself), and S_0 - D_h - D_g for a pair of two other UAVs, never below 0: each of
    them keeps S_0 from the other's true position, so their estimated positions keep
    S_0 - D_h - D_g.
    """
    D = np.asarray(instance.uav_margins, dtype=float)
    S0 = instance.params.S0
    h, g = np.asarray(h), np.asarray(g)
    tightened = S0 + D[h] + D[g]
    if instance.formulation is Formulation.PAPER:
        return tightened
    with_planner = (h == instance.planner) | (g == instance.planner)
    return np.where(with_planner, tightened, np.maximum(S0 - D[h] - D[g], 0.0))


def signs(formulation: Formulation, n_uavs: int, planner: int) -> np.ndarray:
    """``(N,)`` +1 where UAV h's rows are tightened by the error bounds as UAV ``planner``
    plans, -1 where they are loosened: all +1 in ``paper``; in ``consistent`` +1 for the
    planner, -1 for the others (their own-safety and average-distance rows, which each of
    them keeps itself)."""
    out = np.ones(n_uavs)
    if formulation is Formulation.CONSISTENT:
        out[np.arange(n_uavs) != planner] = -1.0
    return out


def row_signs(instance) -> np.ndarray:
    """:func:`signs` of an instance's formulation and planner."""
    return signs(instance.formulation, instance.n_uavs, instance.planner)
