"""What an objective term is, and the one place where J is summed.

J of (13) is a sum over the UAVs of per-UAV shares, and each share is a sum over the
registered objective terms (:data:`covert_nmpc.model.specs.OBJECTIVE_TERMS`; today the
disguise term of (10)/(13)) of the term's per-UAV weight times its unweighted share, a
sum over the slots l = 1..L of the term's slot parts. A term says what its slot part
is (from the UAV's states at the two ends of the slot, :class:`Instant`), its weights,
and its NLP surrogate.

The order of every sum is fixed here, once: :func:`accumulate` adds slot l's part to
the parts of slots 1..l-1 (slots in order), :func:`weighted_share` weighs a term's
share and :func:`combine` adds the terms in registry order. The shared scorer runs them
over whole tracks (:func:`raw_share`), the tree search along its trees (:func:`extend`:
a vertex extends its parent's sum), so both compute every share with the same
operations on the same numbers, bit for bit, and equal J is a reliable tie
(docs/model.md section 6).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from covert_nmpc.model.disguise import geometry
from covert_nmpc.model.specs.singleton import RegisteredSingleton

if TYPE_CHECKING:
    from covert_nmpc.model.instance import PlanningInstance


class Instant:
    """UAV states ``(..., 5)`` at one instant l, with the bearings and distances to the
    nodes at l (each ``(..., M)``) computed on first use (or given). An instant taken at
    some rows of another (:meth:`take`) indexes its states only when they are read."""

    def __init__(self, states: np.ndarray | None, nodes_at: np.ndarray, geometry_: tuple[np.ndarray, np.ndarray] | None = None, source: tuple["Instant", np.ndarray] | None = None) -> None:
        self._states = states
        self.nodes_at = nodes_at  # (M, 3)
        self._geometry = geometry_
        self._source = source

    @property
    def states(self) -> np.ndarray:
        if self._states is None:
            if self._source is None:
                raise ValueError("an Instant needs its states or a source to take them from")
            parent, rows = self._source
            self._states = parent.states[rows]
        return self._states

    @property
    def geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Bearings gamma and 3-D distances d to the nodes, each ``(..., M)``."""
        if self._geometry is None:
            if self._source is not None:
                (gamma, d), rows = self._source[0].geometry, self._source[1]
                self._geometry = (gamma[rows], d[rows])
            else:
                gamma, d = geometry(self.states[..., None, :], self.nodes_at[:, None, :])
                self._geometry = (gamma[..., 0], d[..., 0])
        return self._geometry

    def take(self, rows: np.ndarray) -> "Instant":
        """The instant of the UAV tracks ``rows`` (a tree's parents of the next depth)."""
        return Instant(None, self.nodes_at, None, (self, rows))


def slot_instants(tracks: np.ndarray, instance: PlanningInstance) -> tuple[Instant, Instant]:
    """The two ends of every slot l = 1..L of UAV tracks ``(..., L+1, 5)`` at once:
    instants l - 1 and l, states ``(..., L, 5)`` and geometry ``(..., L, M)`` (all
    computed in one pass over the tracks)."""
    gamma, d = (np.swapaxes(x, -1, -2) for x in geometry(tracks, instance.node_trajectories))  # (..., L+1, M)
    nodes = instance.node_trajectories
    before = Instant(tracks[..., :-1, :], nodes[:, :-1], (gamma[..., :-1, :], d[..., :-1, :]))
    after = Instant(tracks[..., 1:, :], nodes[:, 1:], (gamma[..., 1:, :], d[..., 1:, :]))
    return before, after


@dataclass(frozen=True)
class Surrogate:
    """How the NLP smooths the objective (from the NMPC's options): ``smooth`` |x| as
    sqrt(x^2 + eps^2) (else s x with signs fixed at the guess), ``eps_angle`` and
    ``softening`` of the bearing surrogate (docs/nmpc.md)."""

    smooth: bool
    eps: float
    eps_angle: float
    softening: float


class ObjectiveTerm(RegisteredSingleton):
    """One term of the objective: a per-UAV share sum_l part(l), weighted per UAV."""

    kind = "objective term"

    def active(self, instance: PlanningInstance) -> bool:
        return True

    def weights(self, instance: PlanningInstance) -> np.ndarray:
        """``(N,)`` per-UAV weights of the term's shares."""
        raise NotImplementedError

    def part(self, before: Instant, after: Instant, l, instance: PlanningInstance) -> np.ndarray:
        """Slot l's unweighted part ``(...)`` for UAVs at ``before`` (l - 1) and ``after``
        (l). ``l`` is a slot 1..L, or the array of all of them when ``before`` and
        ``after`` hold every slot along their last leading axis (:func:`slot_instants`);
        a part is elementwise in the slots, so both give the same numbers."""
        raise NotImplementedError

    # -- the NLP --------------------------------------------------------------------------
    def nlp_blocks(self, shape: Any, signs: bool) -> tuple[tuple[str, tuple[int, ...]], ...]:
        """Parameter blocks of its surrogate; ``signs``: the NLP has sign parameters (sign-fix)."""
        return ()

    def nlp_values(self, instance: PlanningInstance, signs: bool) -> dict[str, np.ndarray]:
        return {}

    def nlp_stage(self, prev_pos: list[Any], next_pos: list[Any], d_prev: list[list[Any]], d_next: list[list[Any]], P: Any, l: int, surrogate: Surrogate) -> Any:
        """Surrogate of slot l's weighted part, summed over the UAVs (what the NLP maximises)."""
        raise NotImplementedError


def accumulate(acc: np.ndarray | None, part: np.ndarray) -> np.ndarray:
    """The sum over slots 1..l: ``acc`` (slots 1..l-1, None at l = 1) plus slot l's part.
    Every share is summed by this function, slots in order."""
    return part if acc is None else acc + part


def extend(term: ObjectiveTerm, acc: np.ndarray | None, before: Instant, after: Instant, l: int, instance: PlanningInstance) -> np.ndarray:
    """The term's unweighted sum over slots 1..l, from the sum over 1..l-1 (the tree
    search's step: a vertex extends its parent's sum)."""
    return accumulate(acc, term.part(before, after, l, instance))


def raw_share(term: ObjectiveTerm, tracks: np.ndarray, instance: PlanningInstance) -> np.ndarray:
    """The term's unweighted share ``(...)`` of UAV tracks ``(..., L+1, 5)``: every slot's
    part at once, then summed slot by slot by :func:`accumulate`."""
    L = tracks.shape[-2] - 1
    if L == 0:
        return np.zeros(tracks.shape[:-2])
    before, after = slot_instants(tracks, instance)
    parts = term.part(before, after, np.arange(1, L + 1), instance)  # (..., L)
    acc: np.ndarray | None = None
    for l in range(L):
        acc = accumulate(acc, parts[..., l])
    assert acc is not None  # L >= 1
    return acc


def weighted_share(term: ObjectiveTerm, instance: PlanningInstance, raw: np.ndarray, owner) -> np.ndarray:
    """``w_h`` times the term's unweighted share ``raw`` of UAVs ``owner`` (an index, an
    index array broadcastable against ``raw``, or None: every UAV, ``raw (..., N)``)."""
    weights = np.asarray(term.weights(instance))
    return (weights if owner is None else weights[owner]) * raw


def combine(instance: PlanningInstance, terms, raws, owner) -> np.ndarray:
    """A UAV's share of J: the weighted shares of ``terms`` (unweighted ``raws``) added in
    registry order."""
    total: np.ndarray | None = None
    for term, raw in zip(terms, raws):
        share = weighted_share(term, instance, raw, owner)
        total = share if total is None else total + share
    if total is None:
        raise ValueError("no objective term is registered")
    return total
