"""What a constraint spec is: one object that carries everything about one constraint.

A spec says how its constraint is written on a batch of tracks (numpy margins, "how far
inside", for the shared checker), how it decomposes for the tree search (its
:class:`Scope`), how it enters the NLP (CasADi rows and bounds, or bounds on the state
variables), how many units of its violation weigh in the fallback rule's sum, and how it
is judged on a flown trajectory (:class:`Judged`). The shared checker
(:func:`covert_nmpc.model.constraint_margins`), the NLP builder, the tree's pruning, the
brute-force reference, the fallback rule and the closed-loop metrics all loop over the
registered specs (:mod:`covert_nmpc.model.specs`); none of them names a constraint.

A spec of each scope implements the hooks of its scope class below
(:class:`UavConstraint`, :class:`UavHorizonConstraint`, :class:`PairConstraint`,
:class:`SumConstraint`, :class:`PlannerConstraint`); the scope class turns them into the
shared checker's margins, the tree's tests and the violations' indices, so that these
agree by construction. docs/extending.md walks through adding one.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, Hashable

import numpy as np

from covert_nmpc.model.disguise import track_distances
from covert_nmpc.model.specs.singleton import RegisteredSingleton

if TYPE_CHECKING:  # the instance imports the zones of a spec, so no import at run time
    from covert_nmpc.model.instance import PlanningInstance


class Scope(enum.Enum):
    """How a constraint decomposes over the UAVs (what the tree search can prune with it)."""

    PER_UAV = "per UAV"  #: one UAV's own track: the tree prunes vertices (or leaves) of that UAV's tree
    PER_PAIR = "per pair"  #: two UAVs' tracks: pair tables of the joint search
    UAV_SUM = "sum over UAVs"  #: per-UAV terms summed over the team against a floor, per column
    PLANNER = "planner's first step"  #: the planner's own position after slot 1 only


class Judged(enum.Enum):
    """How a constraint is judged on a flown (true) trajectory (docs/model.md section 11)."""

    INSTANT = "every instant"  #: columns of the margins are instants: judged at every flown instant
    WINDOW = "every window"  #: a horizon-wide constraint: judged on every window of L flown instants
    PLAN = "not in flight"  #: a rule of one planning step (what the others might do), not a property of the truth


class Layer(enum.Enum):
    """Priority of a constraint when no plan satisfies them all (docs/model.md section 7).

    The fallback rule is lexicographic over the layers in this order: least violation of
    the first layer, then of the next, ..., then the largest J. Inside a layer, the
    amounts of its constraints are added with the per-unit weights of
    :class:`~covert_nmpc.model.ViolationWeights`; amounts of different layers are never
    added.
    """

    SAFETY = "safety"  #: what protects the aircraft: altitude band, theta envelope, collision (8), no-fly zones
    SURVEILLANCE = "surveillance"  #: the SNR requirement (7)
    AVERAGE_DISTANCE = "average_distance"  #: the average-distance requirement (12)

    @property
    def code(self) -> int:
        """1, 2, 3 in priority order (0 in the log: nothing given up)."""
        return list(Layer).index(self) + 1

    @classmethod
    def from_code(cls, code: int) -> "Layer | None":
        """The layer of ``code`` (0: None, nothing given up)."""
        return None if int(code) == 0 else list(cls)[int(code) - 1]


#: NLP rows are scaled by 1 / max(distance, MIN_SCALE) (or its square): a zero
#: threshold (S_h = 0, a zone of radius 0) keeps a finite scale (m).
MIN_SCALE = 1.0


def pair_list(n_uavs: int) -> tuple[tuple[int, int], ...]:
    """UAV pairs (h, g) with h < g, in lexicographic order."""
    return tuple((h, g) for h in range(n_uavs) for g in range(h + 1, n_uavs))


class TrackView:
    """Joint tracks ``(..., N, L+1, 5)`` of one instance, with what several specs use
    (the states at l = 1..L, the UAV-node distances) computed once, on first use."""

    def __init__(self, tracks: np.ndarray, instance: PlanningInstance) -> None:
        self.tracks = np.asarray(tracks, dtype=float)
        self.instance = instance

    @property
    def batch(self) -> tuple[int, ...]:
        return self.tracks.shape[:-3]

    @cached_property
    def future(self) -> np.ndarray:
        """States ``(..., N, L, 5)`` at l = 1..L."""
        return self.tracks[..., 1:, :]

    @cached_property
    def d_future(self) -> np.ndarray:
        """3-D UAV-node distances ``(..., N, M, L)`` at l = 1..L."""
        return track_distances(self.tracks, self.instance.node_trajectories)[..., 1:]

    @cached_property
    def leaves(self) -> "Leaves":
        """Every UAV's track as :class:`Leaves` (owner h for UAV h)."""
        return Leaves(self.future[..., :3], self.d_future, np.arange(self.instance.n_uavs))


@dataclass(frozen=True)
class Leaves:
    """Whole tracks of UAVs, one per row: the tree's leaves, the brute force's sequences,
    or every UAV of a joint plan.

    ``positions (..., L, 3)`` and ``d_future (..., M, L)`` (distances to the nodes) at
    l = 1..L; ``owner`` the UAV of each row, broadcastable against the leading dimensions.
    """

    positions: np.ndarray
    d_future: np.ndarray
    owner: np.ndarray | int


@dataclass(frozen=True)
class NlpStage:
    """The symbols of one stage l = 1..L of the NLP that path rows are written on:
    ``states[h]`` (5x1), ``positions[h]`` (3x1) and ``distances[h][j]`` d_hj(l)."""

    l: int
    states: list[Any]
    positions: list[Any]
    distances: list[list[Any]]


@dataclass(frozen=True)
class NlpHorizon:
    """The symbols of the horizon-wide rows: ``distance_sums`` are the N*M sums
    sum_{l=1..L} d_hj(l), h major (running-sum states in the stage-wise layout);
    ``stage_distances[l - 1]`` the N*M distances d_hj(l) of stage l = 1..L, h major
    (None in the stage-wise layout, whose rows may not span stages)."""

    distance_sums: Any
    stage_distances: tuple[Any, ...] | None = None


class ConstraintSpec(RegisteredSingleton):
    """One constraint: its name, unit, fallback layer and weight, scope and judgement, and
    the hooks of its scope. Subclass a scope class below, not this one."""

    kind = "constraint"
    #: unit of its margins: ``m``, ``dB`` or ``rad``
    unit: str = "m"
    #: its priority in the fallback rule (every row of the constraint, whichever UAV it is of)
    layer: Layer
    #: field of :class:`~covert_nmpc.model.ViolationWeights` that weighs one unit of its
    #: violation against the others of its layer
    weight_field: str = ""
    #: state components (0..4) that :meth:`nlp_state_bounds` bounds (the fallback NLP
    #: relaxes these bounds into rows with slack variables)
    bounded_states: tuple[int, ...] = ()
    scope: Scope
    judged: Judged
    #: margins of this instant depend on the states of this instant only (the tree prunes vertices)
    instant: bool = True
    #: ``metrics.json`` key counting its violations on the truth (None: not judged in flight);
    #: a per-UAV constraint judged at instants counts (instant, UAV) pairs, others
    #: instants or windows
    metric: str | None = None
    #: per-UAV ``metrics.json`` key of the smallest margin on the truth (None: none reported)
    min_margin_metric: str | None = None
    #: the count in a few words, for the run summary and the report (empty: the ``metric`` key)
    metric_label: str = ""

    @property
    def value(self) -> str:
        """The name (what the ``Constraint`` enum that specs replaced gave as ``value``)."""
        return self.name

    # -- the shared checker ---------------------------------------------------------------
    def active(self, instance: PlanningInstance) -> bool:
        """Whether the constraint applies to ``instance`` at all (checked, solved, judged)."""
        return True

    def margins(self, view: TrackView) -> np.ndarray:
        """Margins ``(..., rows, cols)`` of the joint tracks of ``view`` (the scope class's)."""
        raise NotImplementedError

    def index(self, row: int, col: int, instance: PlanningInstance) -> tuple[int, ...]:
        """Where a margin at (row, col) is, as a :class:`~covert_nmpc.model.Violation` names it."""
        raise NotImplementedError

    def row_uavs(self, instance: PlanningInstance) -> np.ndarray | None:
        """The UAV of each row of :meth:`margins` (per-UAV scopes), else None."""
        return None

    # -- the tree search (defaults: the constraint does not prune there) ------------------
    def vertex_ok(self, states: np.ndarray, owner: np.ndarray, l: int, instance: PlanningInstance, tol: float) -> np.ndarray | None:
        """``(V,)`` mask of tree vertices (states ``(V, 5)`` at depth l of UAVs ``owner``)
        that satisfy the constraint, or None when it says nothing about single vertices."""
        return None

    def leaf_ok(self, leaves: Leaves, instance: PlanningInstance, tol: float) -> np.ndarray | None:
        """``(C,)`` mask of whole per-UAV tracks that satisfy the constraint, or None."""
        return None

    # -- the NLP (defaults: nothing) ------------------------------------------------------
    def nlp_key(self, instance: PlanningInstance) -> Hashable | None:
        """What of ``instance`` beyond N, M and L fixes this constraint's NLP rows (part of
        the :class:`~covert_nmpc.nmpc.options.ProblemShape`); None: nothing."""
        return None

    def nlp_present(self, shape: Any) -> bool:
        """Whether the NLP of ``shape`` has this constraint's rows and parameters."""
        return True

    def nlp_blocks(self, shape: Any) -> tuple[tuple[str, tuple[int, ...]], ...]:
        """Parameter blocks (name, shape) of its rows, filled by :meth:`nlp_values`."""
        return ()

    def nlp_values(self, instance: PlanningInstance, shape: Any) -> dict[str, np.ndarray]:
        return {}

    def nlp_state_bounds(self, instance: PlanningInstance, backoff: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Bounds ``(lb, ub)``, each ``(N, 5)``, on the states at l = 1..L, or None."""
        return None

    def nlp_path_rows(self, stage: NlpStage, P: Any, shape: Any) -> Any | None:
        """Scaled rows (>= their lower bound) at stage l, or None."""
        return None

    def nlp_horizon_rows(self, horizon: NlpHorizon, P: Any, shape: Any) -> Any | None:
        """Scaled rows on the whole horizon (after the last stage's), or None."""
        return None

    def nlp_bounds(self, instance: PlanningInstance, l: int, size: int, backoff: float) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of its ``size`` rows at stage l (default: >= backoff)."""
        return np.full(size, backoff), np.full(size, np.inf)

    # -- before flight --------------------------------------------------------------------
    def start_refusals(self, start: PlanningInstance) -> list[str]:
        """Reasons (one line each) why the true initial state ``start.uav_states`` (a truth
        instance: zero margins) already breaks the constraint, for the feasibility check."""
        return []


class UavConstraint(ConstraintSpec):
    """A constraint on each UAV's own state at each instant l = 1..L: R margins per UAV
    and instant from :meth:`state_margins`. Checker margins ``(..., N R, L)`` (row
    h R + r), indices (h, l) for R = 1, else (h, r, l)."""

    scope = Scope.PER_UAV
    judged = Judged.INSTANT
    instant = True

    def state_margins(self, states: np.ndarray, owner: np.ndarray, instance: PlanningInstance) -> np.ndarray:
        """Margins ``(..., R)`` of states ``(..., 5)`` of UAVs ``owner`` (broadcastable
        against ``states[..., 0]``)."""
        raise NotImplementedError

    def rows_per_uav(self, instance: PlanningInstance) -> int:
        return 1

    def margins(self, view: TrackView) -> np.ndarray:
        n = view.instance.n_uavs
        m = self.state_margins(view.future, np.arange(n)[:, None], view.instance)  # (..., N, L, R)
        if m.shape[-1] == 1:
            return m[..., 0]
        return np.swapaxes(m, -1, -2).reshape(m.shape[:-3] + (n * m.shape[-1], m.shape[-2]))

    def index(self, row: int, col: int, instance: PlanningInstance) -> tuple[int, ...]:
        R = self.rows_per_uav(instance)
        return (row, col + 1) if R == 1 else (row // R, row % R, col + 1)

    def row_uavs(self, instance: PlanningInstance) -> np.ndarray:
        return np.repeat(np.arange(instance.n_uavs), self.rows_per_uav(instance))

    def vertex_ok(self, states, owner, l, instance, tol):
        m = self.state_margins(states, owner, instance)
        return m[..., 0] >= -tol if m.shape[-1] == 1 else np.all(m >= -tol, axis=-1)


class UavHorizonConstraint(ConstraintSpec):
    """A constraint on each UAV's whole track over the horizon: R margins per UAV from
    :meth:`leaf_margins`. Checker margins ``(..., N, R)``, indices (h, r)."""

    scope = Scope.PER_UAV
    judged = Judged.WINDOW
    instant = False

    def leaf_margins(self, leaves: Leaves, instance: PlanningInstance) -> np.ndarray:
        """Margins ``(..., R)`` of the tracks of ``leaves``."""
        raise NotImplementedError

    def margins(self, view: TrackView) -> np.ndarray:
        return self.leaf_margins(view.leaves, view.instance)

    def index(self, row, col, instance):
        return (row, col)

    def row_uavs(self, instance):
        return np.arange(instance.n_uavs)

    def leaf_ok(self, leaves, instance, tol):
        return np.all(self.leaf_margins(leaves, instance) >= -tol, axis=-1)


class PairConstraint(ConstraintSpec):
    """A constraint on every pair of UAVs h < g at each instant: one margin per pair and
    instant from :meth:`pair_margins`. Checker margins ``(..., P, L)`` over
    :func:`pair_list`, indices (h, g, l)."""

    scope = Scope.PER_PAIR
    judged = Judged.INSTANT
    instant = True

    def pair_margins(self, positions_h: np.ndarray, positions_g: np.ndarray, instance: PlanningInstance, h, g) -> np.ndarray:
        """Margins ``(...)`` of positions ``(..., 3)`` of UAVs h and g (index arrays allowed)."""
        raise NotImplementedError

    def may_conflict(self, gap: np.ndarray, instance: PlanningInstance, h: int, g: int, slack: float) -> bool:
        """Broad phase: can two positions at the shortest offsets ``gap (L, 3)`` between
        the two UAVs' boxes of candidate positions violate it? (default: always)."""
        return True

    def clear(self, positions_h: np.ndarray, positions_g: np.ndarray, instance: PlanningInstance, h: int, g: int, tol: float) -> np.ndarray:
        """``(A, B)``: track a of h ``(A, L, 3)`` and track b of g ``(B, L, 3)`` satisfy it at every l."""
        return np.all(self.pair_margins(positions_h[:, None], positions_g[None, :], instance, h, g) >= -tol, axis=-1)

    def margins(self, view: TrackView) -> np.ndarray:
        inst = view.instance
        pairs = pair_list(inst.n_uavs)
        if not pairs:
            return np.zeros(view.batch + (0, inst.L))
        h_idx = np.array([h for h, _ in pairs])
        g_idx = np.array([g for _, g in pairs])
        future = view.future
        return self.pair_margins(future[..., h_idx, :, :3], future[..., g_idx, :, :3], inst, h_idx[:, None], g_idx[:, None])

    def index(self, row, col, instance):
        return pair_list(instance.n_uavs)[row] + (col + 1,)


class SumConstraint(ConstraintSpec):
    """A constraint of the form sum_h t_h(r, l) >= floor at each (row r, instant l), with
    per-UAV terms from :meth:`terms`; margins from the sums by :meth:`sum_margins`.
    Checker margins ``(..., R, L)``, indices (r, l)."""

    scope = Scope.UAV_SUM
    judged = Judged.INSTANT
    instant = True

    def terms(self, leaves: Leaves, instance: PlanningInstance) -> np.ndarray:
        """Per-UAV terms ``(..., R, L)`` of the tracks of ``leaves``."""
        raise NotImplementedError

    def sum_margins(self, total: np.ndarray, instance: PlanningInstance) -> np.ndarray:
        """Margins ``(..., R, L)`` of the sums over the UAVs of their terms."""
        raise NotImplementedError

    def floor(self, instance: PlanningInstance, tol: float) -> float:
        """Smallest sum whose margin passes with tolerance ``tol``."""
        raise NotImplementedError

    def columns(self, instance: PlanningInstance) -> np.ndarray:
        """``(Q, 2)`` (row, l - 1) where the constraint applies (others impose nothing)."""
        raise NotImplementedError

    def margins(self, view: TrackView) -> np.ndarray:
        total = np.sum(self.terms(view.leaves, view.instance), axis=-3)  # over h = 0..N-1
        return self.sum_margins(total, view.instance)

    def index(self, row, col, instance):
        return (row, col + 1)


class PlannerConstraint(ConstraintSpec):
    """A rule on the planner's own position after slot 1 (first-step safety): R margins
    from :meth:`first_margins`. Checker margins ``(..., R, 1)``, indices (r,)."""

    scope = Scope.PLANNER
    judged = Judged.PLAN
    instant = True

    def first_margins(self, own_position: np.ndarray, instance: PlanningInstance) -> np.ndarray:
        """Margins ``(..., R)`` for the planner's positions ``(..., 3)`` after slot 1."""
        raise NotImplementedError

    def margins(self, view: TrackView) -> np.ndarray:
        inst = view.instance
        return self.first_margins(view.tracks[..., inst.planner, 1, :3], inst)[..., None]

    def index(self, row, col, instance):
        return (row,)

    def row_uavs(self, instance):
        return None

    def vertex_ok(self, states, owner, l, instance, tol):
        if l != 1:
            return None
        ok = np.ones(states.shape[0], dtype=bool)
        own = owner == instance.planner
        if own.any():
            ok[own] = np.all(self.first_margins(states[own, :3], instance) >= -tol, axis=-1)
        return ok
