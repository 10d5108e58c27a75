"""What an objective term is, and the one place where J is summed.

J of (13) is a sum over the UAVs of per-UAV shares, and each share is a sum over the
registered objective terms (:data:`covert_nmpc.model.specs.OBJECTIVE_TERMS`: the
disguise term of (10)/(13), the energy term when ``[energy] weight`` > 0) of the term's
per-UAV weight times its unweighted share, a sum over the slots l = 1..L of the term's
slot parts. A term says what its slot part is, from one record of the whole slot
(:class:`SlotInput`: the UAV states at both ends with the node geometry there, the
command held over the slot, the previous command's speed), its weights, and its NLP
surrogate, written on the NLP's record of the same slot (:class:`NlpSlot`).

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
from typing import TYPE_CHECKING, Any, Hashable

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
class SlotInput:
    """Everything slot l offers an objective term, for a batch of UAV tracks.

    ``before`` and ``after``: the UAV states at l - 1 and l with the geometry to the
    nodes there (:class:`Instant`); ``controls (..., 3)``: the command (v, mu, phi) held
    over the slot; ``prev_speed (...)``: the speed of the command before it (slot l - 1's,
    or at l = 1 the instance's :attr:`~covert_nmpc.model.PlanningInstance.prev_speeds`),
    NaN where it is not known; ``l``: the slot 1..L, or the array of all of them when the
    fields hold every slot along their last leading axis (:func:`slot_inputs`).
    """

    before: Instant
    after: Instant
    controls: np.ndarray
    prev_speed: np.ndarray
    l: Any


def first_prev_speed(instance: PlanningInstance, owner) -> np.ndarray:
    """The previous command's speed before slot 1 of UAVs ``owner`` (an index or index
    array; None: every UAV, shape ``(N,)``), NaN where the instance does not know it
    (a NaN scalar, for every UAV, when it knows none)."""
    known = instance.prev_speeds
    if known is None:
        return np.array(np.nan)
    return np.asarray(known, dtype=float) if owner is None else np.asarray(known, dtype=float)[owner]


def slot_inputs(tracks: np.ndarray, controls: np.ndarray, instance: PlanningInstance, owner=None) -> SlotInput:
    """The slot inputs of every slot l = 1..L at once, for UAV tracks ``(..., L+1, 5)``
    flown with ``controls (..., L, 3)``: of UAVs ``owner`` (index or index array
    broadcastable against the leading axes), or, with None, tracks ``(..., N, L+1, 5)``
    of every UAV."""
    tracks, controls = np.asarray(tracks, dtype=float), np.asarray(controls, dtype=float)
    before, after = slot_instants(tracks, instance)
    first = np.broadcast_to(first_prev_speed(instance, owner), controls.shape[:-2])
    prev = np.concatenate([first[..., None], controls[..., :-1, 0]], axis=-1)  # (..., L)
    return SlotInput(before, after, controls, prev, np.arange(1, tracks.shape[-2]))


@dataclass(frozen=True)
class Surrogate:
    """How the NLP smooths the objective (from the NMPC's options): ``smooth`` |x| as
    sqrt(x^2 + eps^2) (else s x with signs fixed at the guess), ``eps_angle`` and
    ``softening`` of the bearing surrogate (docs/nmpc.md)."""

    smooth: bool
    eps: float
    eps_angle: float
    softening: float


@dataclass(frozen=True)
class NlpSlot:
    """The symbols of slot l = 1..L of the NLP that a term's stage cost is written on
    (CasADi SX), per UAV h and node j: ``states_before[h]`` and ``states_after[h]`` (5x1,
    at l - 1 and l; stage-wise, the state after is the step's prediction F(X[l-1], U[l-1])),
    ``controls[h]`` (3x1) held over the slot and ``prev_controls[h]`` of slot l - 1 (None
    at l = 1: the instance's previous speeds are parameters), their positions,
    ``nodes_before[j]`` and ``nodes_after[j]`` (3x1, q_j(l - 1) and q_j(l)), the
    distances ``d_before[h][j]`` and ``d_after[h][j]``, and the slot length and gravity."""

    l: int
    states_before: list[Any]
    states_after: list[Any]
    controls: list[Any]
    prev_controls: list[Any] | None
    positions_before: list[Any]
    positions_after: list[Any]
    nodes_before: list[Any]
    nodes_after: list[Any]
    d_before: list[list[Any]]
    d_after: list[list[Any]]
    tau: Any
    g: Any


class ObjectiveTerm(RegisteredSingleton):
    """One term of the objective: a per-UAV share sum_l part(l), weighted per UAV."""

    kind = "objective term"
    #: its parts read ``SlotInput.controls`` / ``prev_speed`` (the tree search fills them
    #: only for such terms: NaN otherwise)
    reads_commands: bool = False

    def active(self, instance: PlanningInstance) -> bool:
        return True

    def weights(self, instance: PlanningInstance) -> np.ndarray:
        """``(N,)`` per-UAV weights of the term's shares."""
        raise NotImplementedError

    def part(self, slot: SlotInput, instance: PlanningInstance) -> np.ndarray:
        """Slot ``slot.l``'s unweighted part ``(...)`` for the UAVs of ``slot``. ``slot.l``
        is a slot 1..L, or the array of all of them when the fields of ``slot`` hold every
        slot along their last leading axis (:func:`slot_inputs`); a part is elementwise in
        the slots, so both give the same numbers."""
        raise NotImplementedError

    # -- the NLP --------------------------------------------------------------------------
    def nlp_key(self, instance: PlanningInstance) -> Hashable | None:
        """What of ``instance`` beyond N, M and L fixes this term's NLP stage cost (part of
        the :class:`~covert_nmpc.nmpc.options.ProblemShape`); None: nothing."""
        return None

    def nlp_present(self, shape: Any) -> bool:
        """Whether the NLP of ``shape`` has this term's stage cost and parameters."""
        return True

    def nlp_blocks(self, shape: Any, signs: bool) -> tuple[tuple[str, tuple[int, ...]], ...]:
        """Parameter blocks of its surrogate, named within the term (the NLP names them
        ``<term>.<block>``); ``signs``: the NLP has sign parameters (sign-fix)."""
        return ()

    def nlp_values(self, instance: PlanningInstance, signs: bool) -> dict[str, np.ndarray]:
        return {}

    def nlp_stage(self, slot: NlpSlot, P: Any, surrogate: Surrogate) -> Any:
        """Surrogate of slot ``slot.l``'s weighted part, summed over the UAVs (what the NLP
        maximises); ``P`` reads the term's own blocks by their short names."""
        raise NotImplementedError


def accumulate(acc: np.ndarray | None, part: np.ndarray) -> np.ndarray:
    """The sum over slots 1..l: ``acc`` (slots 1..l-1, None at l = 1) plus slot l's part.
    Every share is summed by this function, slots in order."""
    return part if acc is None else acc + part


def extend(term: ObjectiveTerm, acc: np.ndarray | None, slot: SlotInput, instance: PlanningInstance) -> np.ndarray:
    """The term's unweighted sum over slots 1..l, from the sum over 1..l-1 (the tree
    search's step: a vertex extends its parent's sum)."""
    return accumulate(acc, term.part(slot, instance))


def raw_share(term: ObjectiveTerm, tracks: np.ndarray, controls: np.ndarray, instance: PlanningInstance, owner=None) -> np.ndarray:
    """The term's unweighted share ``(...)`` of UAV tracks ``(..., L+1, 5)`` flown with
    ``controls (..., L, 3)`` (of UAVs ``owner``, as :func:`slot_inputs`): every slot's
    part at once, then summed slot by slot by :func:`accumulate`."""
    L = tracks.shape[-2] - 1
    if L == 0:
        return np.zeros(tracks.shape[:-2])
    parts = term.part(slot_inputs(tracks, controls, instance, owner), instance)  # (..., L)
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
