"""Per-UAV candidate sequences of the tree search (S2) and their per-UAV pruning.

Each UAV's tree has the K commands of the grid (14) as children of every vertex; a
vertex at depth l is the state after the prefix (k_1..k_l), and a leaf is one of the
K^L sequences. The tree is grown depth by depth with the shared slot step, so every
state is computed once per prefix (vectorised over all UAVs and prefixes). Pruning
that concerns one UAV alone happens here, before any joint work, with the registered
constraint specs (:mod:`covert_nmpc.model.specs`) of the instance:

1. vertices: every spec that judges single states (the per-UAV instant constraints:
   altitude band (2)/(17), the optional flight-path bound; the planner's own first
   command under first-step safety) -- a vertex that breaks one removes itself and its
   subtree (:meth:`~covert_nmpc.model.specs.ConstraintSpec.vertex_ok`);
2. leaves: every spec on whole per-UAV tracks (average distance (12)/(20),
   :meth:`~covert_nmpc.model.specs.ConstraintSpec.leaf_ok`).

For the surviving sequences the per-UAV share of the objective (13) and the terms of
every sum constraint (the worst-case SNR terms f(d_hj + D_h + E_j) of (18)) at every
column where it applies (a (node, slot) where the node transmits) are computed once.
Slots where a node is silent impose no SNR constraint (Remark II.1) and are left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from covert_nmpc.model import FEASIBILITY_TOL, ControlGrid, PlanningInstance
from covert_nmpc.model.kinematics import advance
from covert_nmpc.model.specs import Leaves, active_constraints, active_terms, sum_constraints
from covert_nmpc.model.specs.objective import Instant, SlotInput, combine, extend, first_prev_speed


@dataclass(frozen=True)
class PruneCounts:
    """How many of one UAV's sequences survive each pruning stage.

    ``vertices_outside``: vertices that break a constraint on single states (outside the
    altitude band or flight-path bound, unsafe first commands of the planner with
    first-step safety) whose parent did not (each removes itself and its subtree);
    ``sequences``: K^L;
    ``after_altitude``, ``after_avg_distance`` and ``after_snr``: sequences left after
    each stage (``after_snr`` equals ``after_avg_distance`` without the SNR prefilter).
    """

    sequences: int
    vertices_outside: int
    after_altitude: int
    after_avg_distance: int
    after_snr: int


@dataclass(frozen=True)
class UavCandidates:
    """The surviving sequences of one UAV, sorted by objective share descending.

    Ties in share keep ascending sequence code. ``positions (C, L, 3)`` are the
    positions at l = 1..L, ``snr (C, Q)`` the worst-case SNR terms on the Q active
    (node, slot) pairs of :attr:`SearchProblem.active`.
    """

    uav: int
    codes: np.ndarray
    positions: np.ndarray
    shares: np.ndarray
    snr: np.ndarray
    counts: PruneCounts

    @property
    def size(self) -> int:
        return int(self.codes.shape[0])

    def take(self, index: np.ndarray) -> "UavCandidates":
        """The candidates at ``index`` (an index array that keeps the sorted order)."""
        return UavCandidates(self.uav, self.codes[index], self.positions[index], self.shares[index], self.snr[index], self.counts)

    def lookup(self, code: int) -> int:
        """Row of sequence ``code``, or -1 if it did not survive the pruning."""
        rows = np.nonzero(self.codes == code)[0]
        return int(rows[0]) if rows.size else -1


@dataclass(frozen=True)
class SearchProblem:
    """Everything a joint search needs: one :class:`UavCandidates` per UAV.

    ``active (Q, 2)`` lists the columns of the sum constraints (for the SNR (18), the
    (node j, slot l - 1) pairs, l = 1..L, where node j transmits). The candidates' ``snr``
    rows hold, for each sum constraint in registry order, its terms on its columns and
    then its aggregated rows of :func:`aggregate_terms`; ``floor`` has one threshold per
    column (for a real column, the smallest sum that passes the shared check).
    """

    instance: PlanningInstance
    grid: ControlGrid
    uavs: tuple[UavCandidates, ...]
    active: np.ndarray
    floor: np.ndarray
    tol: float

    @property
    def n_uavs(self) -> int:
        return len(self.uavs)

    @cached_property
    def constraints(self) -> tuple:
        """The instance's active constraint specs (registry order)."""
        return active_constraints(self.instance)

    def replace_uavs(self, uavs: tuple[UavCandidates, ...]) -> "SearchProblem":
        return SearchProblem(self.instance, self.grid, tuple(uavs), self.active, self.floor, self.tol)

    def controls(self, codes: np.ndarray) -> np.ndarray:
        """Sequence codes ``(N,)`` to the joint controls ``(N, L, 3)``."""
        return self.grid.controls(self.grid.decode(np.asarray(codes, dtype=np.int64)))

    def sequences(self, codes: np.ndarray) -> np.ndarray:
        return self.grid.decode(np.asarray(codes, dtype=np.int64))


def active_columns(values: np.ndarray, active: np.ndarray) -> np.ndarray:
    """``values (C, M, L)`` at the active pairs: ``(C, Q)`` in the order of ``active``.

    Without silent slots the pairs are every (j, l) in row-major order, which is a
    reshape (no copy of the gather).
    """
    if active.shape[0] == values.shape[1] * values.shape[2]:
        return values.reshape(values.shape[0], active.shape[0])
    return values[:, active[:, 0], active[:, 1]]


@dataclass(frozen=True)
class _Leaves:
    """One UAV's leaves after the vertex pruning: codes, positions ``(C, L, 3)`` at
    l = 1..L, distances to the nodes ``(C, M, L)`` at l = 1..L and the unweighted
    share ``(C,)`` of each active objective term."""

    codes: np.ndarray
    positions: np.ndarray
    d_future: np.ndarray
    raw_shares: tuple[np.ndarray, ...]
    vertices_outside: int


@dataclass(frozen=True)
class _Forest:
    """Every UAV's leaves in one set of arrays (grouped by ``owner``, codes ascending);
    UAV h's rows are ``bounds[h]:bounds[h+1]``."""

    owner: np.ndarray
    codes: np.ndarray
    positions: np.ndarray
    d_future: np.ndarray
    raw_shares: tuple[np.ndarray, ...]
    outside: np.ndarray
    bounds: np.ndarray

    def leaves(self, h: int) -> _Leaves:
        a, b = self.bounds[h], self.bounds[h + 1]
        raw = tuple(r[a:b] for r in self.raw_shares)
        return _Leaves(self.codes[a:b], self.positions[a:b], self.d_future[a:b], raw, int(self.outside[h]))


def grow_trees(instance: PlanningInstance, grid: ControlGrid, tol: float = FEASIBILITY_TOL) -> list[_Leaves]:
    """Every UAV's leaves after the vertex pruning of :func:`grow_forest`, one entry per UAV."""
    forest = grow_forest(instance, grid, tol)
    return [forest.leaves(h) for h in range(instance.n_uavs)]


def grow_forest(instance: PlanningInstance, grid: ControlGrid, tol: float = FEASIBILITY_TOL, specs: tuple | None = None) -> _Forest:
    """Grow every UAV's tree depth by depth, dropping vertices that break a constraint on
    single states (:meth:`~covert_nmpc.model.specs.ConstraintSpec.vertex_ok` of every
    active spec: (17), theta_max, the planner's first-step safety).

    A vertex's state is computed once, by the shared :func:`~covert_nmpc.model.step`
    applied to its parent's state (as :func:`~covert_nmpc.model.kinematics.advance` with
    the grid's :attr:`~covert_nmpc.model.ControlGrid.rates`, the same bits), and so are its
    bearing and distance to every node and, for each objective term, the sum of its slot
    parts along the path (each from the slot's record,
    :class:`~covert_nmpc.model.specs.objective.SlotInput`: the parent's and the vertex's
    states, the vertex's grid command and its parent's command speed): :func:`~covert_nmpc.model.specs.objective.extend` of its
    parent's sum, the function the shared scorer sums every share with, so a leaf's
    share is bit for bit the model's. All UAVs' vertices of one depth go through one
    vectorised call.
    """
    p = instance.params
    K = grid.size
    n = instance.n_uavs
    nodes = instance.node_trajectories
    rates = grid.rates  # the K commands' part of the step, made once
    owner = np.arange(n)
    codes = np.zeros(n, dtype=np.int64)
    states = instance.uav_states
    before = Instant(states, nodes[:, 0])  # the vertices of depth l - 1
    terms = active_terms(instance)
    commands = grid.commands
    reads = any(term.reads_commands for term in terms)  # else NaN views: no memory per vertex
    speed = np.broadcast_to(first_prev_speed(instance, owner), owner.shape)  # each vertex's last command speed (NaN: unknown)
    acc: list[np.ndarray | None] = [None] * len(terms)
    levels, parents, dists = [], [], []  # per depth: positions, parent rows, distances
    outside = np.zeros(n, dtype=np.int64)
    specs = active_constraints(instance) if specs is None else specs
    for l in range(1, p.L + 1):
        children = advance(states[:, None, :], rates).reshape(-1, 5)  # (P*K, 5), the shared step
        child_owner = np.repeat(owner, K)
        ok = vertex_mask(specs, children, child_owner, l, instance, tol)
        outside += np.bincount(child_owner[~ok], minlength=n)
        keep = np.nonzero(ok)[0]
        parent = keep // K
        codes = (codes[parent] * K + keep % K)
        owner = child_owner[keep]
        states = children[keep]
        after = Instant(states, nodes[:, l])
        if reads:
            held, prev = commands[keep % K], speed[parent]  # each vertex's grid command, held over slot l
        else:
            held, prev = np.broadcast_to(np.nan, (keep.size, 3)), np.broadcast_to(np.nan, keep.shape)
        slot = SlotInput(before.take(parent), after, held, prev, l)
        acc = [extend(term, None if a is None else a[parent], slot, instance) for term, a in zip(terms, acc)]
        before, speed = after, held[:, 0]
        parents.append(parent)
        levels.append(states[:, :3])
        dists.append(after.geometry[1])
    # walk back from the leaves to collect each leaf's path
    rows = np.arange(owner.size)
    positions = np.empty((owner.size, p.L, 3))
    d_future = np.empty((owner.size, nodes.shape[0], p.L))
    for l in range(p.L, 0, -1):
        positions[:, l - 1] = levels[l - 1][rows]
        d_future[:, :, l - 1] = dists[l - 1][rows]
        rows = parents[l - 1][rows]
    raw = tuple(a if a is not None else np.zeros(owner.size) for a in acc)
    return _Forest(owner, codes, positions, d_future, raw, outside, np.searchsorted(owner, np.arange(n + 1)))


#: Relative slack of the aggregated SNR rows, far above their rounding (about 1e-15).
AGGREGATE_SLACK = 1e-9


def aggregate_groups(active: np.ndarray) -> list[np.ndarray]:
    """Groups of active (node, slot) columns that :func:`aggregate_terms` sums: all of
    them, each node's slots and each slot's nodes (groups of one column left out)."""
    groups = [np.arange(active.shape[0])]
    for axis in (0, 1):
        for value in np.unique(active[:, axis]):
            groups.append(np.nonzero(active[:, axis] == value)[0])
    unique = {tuple(g) for g in groups if g.size > 1}
    return [np.array(g) for g in sorted(unique, key=lambda g: (-len(g), g))]


def aggregate_terms(terms: np.ndarray, groups: list[np.ndarray], floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Append implied rows to the SNR terms ``(C, Q)``: for each group G the sum over
    G of min(term, floor), with threshold |G| * floor (less a relative slack).

    For one column, sum_h min(t_h, floor) >= floor holds exactly when sum_h t_h >=
    floor does (a capped term that reaches the floor alone suffices), so summing over G
    gives a constraint that every feasible combination meets. Unlike the per-column
    bound, it asks one candidate to serve every column of G at once, which is what makes
    it prune when coverage is close to the link limit.
    """
    capped = np.minimum(terms, floor)
    extra = [capped[:, g].sum(axis=1) for g in groups]
    rows = np.column_stack([terms] + extra) if extra else terms
    floors = np.array([floor] * terms.shape[1] + [g.size * floor * (1.0 - AGGREGATE_SLACK) for g in groups])
    return np.ascontiguousarray(rows), floors


def snr_prefilter(terms: list[np.ndarray], floor: np.ndarray) -> list[np.ndarray]:
    """Masks of the candidates that can still reach C with the other UAVs' best terms.

    Candidate c of UAV h is dropped when, at some active (node, slot), the sum over
    UAVs in order h = 0..N-1 of c's term and the largest term of every other UAV stays
    below ``floor``: no combination that uses c can meet (18). Dropping candidates
    lowers the maxima, so the rule repeats until nothing changes. Sums run in the same
    order as every search's, and floating-point addition is monotone, so no candidate
    of a feasible combination is ever dropped.
    """
    masks = [np.ones(t.shape[0], dtype=bool) for t in terms]
    changed = True
    while changed and all(m.any() for m in masks):
        changed = False
        maxima = [(t if m.all() else t[m]).max(axis=0) for t, m in zip(terms, masks)]
        for h, t in enumerate(terms):
            total = None
            for g, top in enumerate(maxima):
                value = t if g == h else top
                total = value if total is None else total + value
            keep = masks[h] & np.all(total >= floor, axis=-1)
            if keep.sum() < masks[h].sum():
                masks[h] = keep
                changed = True
                if not keep.any():
                    break
                maxima[h] = t[keep].max(axis=0)
    return masks


def vertex_mask(specs, states: np.ndarray, owner: np.ndarray, l: int, instance: PlanningInstance, tol: float) -> np.ndarray:
    """``(V,)``: the states ``(V, 5)`` at depth l of UAVs ``owner`` that satisfy every
    constraint of ``specs`` on single states (:meth:`~covert_nmpc.model.specs.ConstraintSpec.vertex_ok`)."""
    ok = None
    for spec in specs:
        spec_ok = spec.vertex_ok(states, owner, l, instance, tol)
        if spec_ok is not None:
            ok = spec_ok if ok is None else ok & spec_ok
    return np.ones(states.shape[0], dtype=bool) if ok is None else ok


def leaf_mask(specs, leaves: Leaves, instance: PlanningInstance, tol: float) -> np.ndarray:
    """``(C,)``: the per-UAV tracks of ``leaves`` that satisfy every constraint of
    ``specs`` on whole per-UAV tracks (:meth:`~covert_nmpc.model.specs.ConstraintSpec.leaf_ok`)."""
    ok = None
    for spec in specs:
        spec_ok = spec.leaf_ok(leaves, instance, tol)
        if spec_ok is not None:
            ok = spec_ok if ok is None else ok & spec_ok
    return np.ones(np.shape(leaves.positions)[0], dtype=bool) if ok is None else ok


def sum_columns(specs, leaves: Leaves, instance: PlanningInstance, tol: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Per sum constraint of ``specs`` (registry order): its columns ``(Q, 2)``, the terms
    ``(C, Q)`` of the tracks of ``leaves`` on them, and its floor."""
    out = []
    for spec in sum_constraints(specs):
        columns = spec.columns(instance)
        out.append((columns, active_columns(spec.terms(leaves, instance), columns), spec.floor(instance, tol)))
    return out


def _joined(parts: list[np.ndarray], axis: int, empty: tuple[int, ...]) -> np.ndarray:
    """``parts`` joined along ``axis`` (one part: itself, no copy; none: zeros of ``empty``)."""
    if not parts:
        return np.zeros(empty)
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=axis)


def build_problem(instance: PlanningInstance, tol: float = FEASIBILITY_TOL, prefilter: bool = True, aggregate: bool = False) -> SearchProblem:
    """Candidates of every UAV after the per-UAV pruning, with shares and sum terms.

    ``prefilter`` adds :func:`snr_prefilter` (used by the exact search; the paper's
    procedure does not have it); ``aggregate`` adds the implied rows of
    :func:`aggregate_terms` to the sum terms (bounds only: they never change an
    answer). Shares are computed last, for the survivors only.
    """
    grid = ControlGrid(instance.params)
    objective_terms = active_terms(instance)
    total = grid.size**instance.L
    specs = active_constraints(instance)
    forest = grow_forest(instance, grid, tol, specs)
    # the constraints on whole per-UAV tracks and the sum terms, every UAV's leaves in one call each
    leaves = Leaves(forest.positions, forest.d_future, forest.owner)
    feasible = leaf_mask(specs, leaves, instance, tol)
    sums = sum_columns(specs, leaves, instance, tol)
    groups = [aggregate_groups(columns) if aggregate else [] for columns, _, _ in sums]
    stage = []
    for h in range(instance.n_uavs):
        a, b = forest.bounds[h], forest.bounds[h + 1]
        keep = feasible[a:b]
        kept = a + np.nonzero(keep)[0]
        parts = [aggregate_terms(terms[a:b][keep], g, floor) for (_, terms, floor), g in zip(sums, groups)]
        stage.append((kept, _joined([t for t, _ in parts], 1, (kept.size, 0))))
        floors = _joined([f for _, f in parts], 0, (0,))
    masks = snr_prefilter([t for _, t in stage], floors) if prefilter else [np.ones(t.shape[0], bool) for _, t in stage]
    uavs = []
    for h, ((kept, terms), mask) in enumerate(zip(stage, masks)):
        rows = kept[mask]
        codes = forest.codes[rows]
        shares = combine(instance, objective_terms, [raw[rows] for raw in forest.raw_shares], h)  # as the scorer weighs and adds them
        order = np.lexsort((codes, -shares))
        size = int(forest.bounds[h + 1] - forest.bounds[h])
        counts = PruneCounts(total, int(forest.outside[h]), size, int(kept.size), int(rows.size))
        uavs.append(UavCandidates(h, codes[order], forest.positions[rows[order]], shares[order], np.ascontiguousarray(terms[mask][order]), counts))
    active = _joined([columns for columns, _, _ in sums], 0, (0, 2))
    return SearchProblem(instance, grid, tuple(uavs), active, floors, tol)
