"""Every truth violation of a run, by cause (docs/model.md section 11).

The truth is judged by the shared checker (:mod:`covert_nmpc.sim.truth`) at the instants
t_1..t_K, and here also **between** them: each slot's exact trajectory (the command is
held over the slot and :func:`~covert_nmpc.model.step` integrates it exactly for any
duration) is sampled at ``DENSE_SAMPLES`` points, the last one the instant t_k+1 itself.
The nodes, which the log holds at the instants only, are interpolated linearly between
them (they move a few m per slot on smooth roads); inside slot k a node transmits as in
slot k. A violation **between instants** is a (slot, constraint[, UAV]) that is violated
at an interior sample while it holds at both instants t_k and t_k+1: what the check at
the instants misses. The average distance (12) is a mean over instants and has no
interior.

Each violation (the events the run's counts count: an (instant, UAV) pair for a per-UAV
constraint judged at instants, an instant for the separation and the SNR, a window for
the average distance; and each event between instants) gets the first cause that
applies, in this order:

1. ``fault``: a UAV involved flew as a rogue (``[[faults]] kind = "rogue"``) in a slot
   that led to it (the faults that make a UAV fly its fallback count as fallback, lost
   measurements as estimation);
2. ``fallback``: a UAV involved flew its fallback plan in such a slot; counted by the
   layer that plan gave up (``safety``, ``surveillance``, ``average_distance``, ``none``
   when the fallback plan happened to keep every row, ``unknown`` in logs older than
   the layers);
3. ``disagreement``: in no planner's counterfactual, "every UAV flies planner i's first
   commands" from the true state of the last slot that led to it, does the same event
   happen: the UAVs' plans were each safe and together were not;
4. ``estimation``: else (some planner's own plan breaks the truth even when all follow
   it: its estimates were wrong within, or beyond, its margins); between the instants
   this last cause is ``sampling`` instead: some planner's own plan, flown by all from
   the truth, breaks the constraint inside the slot while it holds at the instants,
   which are all a plan is checked at (the paper's discretisation).

The UAVs involved: the UAV of a per-UAV row, both UAVs of a violated pair, every flying
UAV for a team constraint (the SNR); slots that led to it: the slot before the instant,
the slot itself between instants, every slot of a window.

With a rogue fault the classification also counts, apart, the violations in the
rogue's slots that involve a planning UAV (any UAV flying its own plan), split by
whether a safe command existed for each planning UAV involved (:func:`safe_command_exists`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from covert_nmpc.model import FEASIBILITY_TOL, ControlGrid, ModelParams, pair_list, step
from covert_nmpc.model.params import MAX_GRID_LEVELS
from covert_nmpc.model.specs import ConstraintSpec, Judged, Layer, Scope
from covert_nmpc.model.zones import zones_from_list
from covert_nmpc.planners.random_planner import band_outside
from covert_nmpc.sim.log import GIVEN_UP_UNKNOWN, SimLog
from covert_nmpc.sim.metrics_record import CauseCounts, FrozenMap, RogueCounts, TruthCauses, in_flight
from covert_nmpc.sim.truth import SpecVerdict, truth

#: Samples per slot of the dense judgement of the truth, the last at the slot's end
#: (30 m per slot at V_max: one every 3 m).
DENSE_SAMPLES = 10


class Cause(enum.Enum):
    """Why a violation happened, in the order the first applicable one is taken."""

    FAULT = "fault"
    FALLBACK = "fallback"
    DISAGREEMENT = "disagreement"
    ESTIMATION = "estimation"
    SAMPLING = "sampling"


@dataclass(frozen=True)
class Violation:
    """One violation on the truth: ``spec``, the slots that led to it, the team indices
    of the UAVs involved, and whether it lies between instants (inside ``slots[0]``)."""

    spec: ConstraintSpec
    slots: tuple[int, ...]
    uavs: tuple[int, ...]
    between: bool = False


@dataclass(frozen=True)
class _Judge:
    """The run's fixed data for judging sets of true states."""

    params: ModelParams
    S: np.ndarray
    zones: tuple

    def involved(self, states: np.ndarray, nodes: np.ndarray, tx: np.ndarray, ids: np.ndarray) -> dict[ConstraintSpec, np.ndarray]:
        """Per instant-judged spec, ``(C, N)``: the team UAVs involved in a violation at
        each of the columns 1..C of ``states (C+1, n, 5)`` (UAVs ``ids``; column 0 is a
        start, not judged), nodes ``(C+1, M, 3)`` and schedule ``(C+1, M)``."""
        out: dict[ConstraintSpec, np.ndarray] = {}
        C, n_team = states.shape[0] - 1, self.S.size
        for a in range(0, C, MAX_GRID_LEVELS):
            b = min(a + MAX_GRID_LEVELS, C)
            cols = np.r_[0, a + 1 : b + 1]
            margins = truth(self.params, states[cols], nodes[cols], tx[cols], self.S[ids], self.zones).margins()
            for spec, arr in margins.items():
                if spec.judged is not Judged.INSTANT:
                    continue
                bad = arr < -FEASIBILITY_TOL  # (rows, cols)
                mask = out.setdefault(spec, np.zeros((C, n_team), dtype=bool))
                if spec.scope is Scope.PER_UAV:
                    for r, h in enumerate(spec.row_uavs(margins.instance)):
                        mask[a:b, ids[h]] |= bad[r]
                elif spec.scope is Scope.PER_PAIR:
                    for r, (h, g) in enumerate(pair_list(ids.size)):
                        mask[a:b, ids[h]] |= bad[r]
                        mask[a:b, ids[g]] |= bad[r]
                else:
                    mask[a:b, ids] |= np.any(bad, axis=0)[:, None]
        return out

    def slot(self, log: SimLog, k: int, ids: np.ndarray, commands: np.ndarray | None = None) -> dict[ConstraintSpec, np.ndarray]:
        """:meth:`involved` at the ``DENSE_SAMPLES`` samples of slot k (rows 1..; the last
        is t_k+1) and at t_k (row 0), the UAVs ``ids`` flying ``commands (N, 3)`` (None:
        those flown, whose t_k+1 is the logged truth) from their true state at t_k."""
        s = np.arange(1, DENSE_SAMPLES + 1) / DENSE_SAMPLES
        start = log.uav_states[k, ids]
        flown = log.commands[k] if commands is None else commands
        moved = step(start[None], flown[ids][None], s[:, None] * self.params.tau, self.params.g)  # (S, n, 5)
        if commands is None:
            moved[-1] = log.uav_states[k + 1, ids]  # the truth judged at the instants, bit for bit
        states = np.concatenate([start[None], start[None], moved])
        n0, n1 = log.node_positions[k], log.node_positions[k + 1]
        nodes = np.concatenate([n0[None], n0[None], (1.0 - s)[:, None, None] * n0 + s[:, None, None] * n1])
        tx = np.concatenate([np.repeat(log.transmitting[k][None], DENSE_SAMPLES + 1, axis=0), log.transmitting[k + 1][None]])
        return self.involved(states, nodes, tx, ids)


def _rogue_mask(log: SimLog) -> np.ndarray:
    """``(K, N)``: UAV h flew as a rogue in slot k (the log's ``meta["rogue"]``)."""
    K, n = log.slots_done, log.uav_states.shape[1]
    mask = np.zeros((K, n), dtype=bool)
    for h, start, duration in log.meta.get("rogue", []):
        mask[start : start + duration, h] = True
    return mask


def _counterfactuals(log: SimLog, k: int) -> list[np.ndarray]:
    """The commands ``(N, 3)`` of "every UAV flies planner i's first commands" for every
    planner flying at slot k (a UAV the planner did not plan for flies its own)."""
    out = []
    for i in np.flatnonzero(log.alive[k]):
        planned = log.plans[k, i, :, 0]
        out.append(np.where(np.isfinite(planned), planned, log.commands[k]))
    return out


def layer_name(code: int) -> str:
    """The name of a log's ``given_up`` code (``none`` for 0)."""
    if code == 0:
        return "none"
    if code == GIVEN_UP_UNKNOWN:
        return "unknown"
    return next(layer.value for layer in Layer if layer.code == code)


def safe_command_exists(log: SimLog, k: int, i: int, rogue: np.ndarray) -> bool:
    """Whether planning UAV i had, at slot k, a grid command (14) that keeps its own
    altitude band (and theta_max) at t_k+1 and keeps S_0 from every rogue UAV at every
    dense sample of the slot, whatever admissible command (the rogue rule's: a grid
    command that keeps the band) the rogues fly: judged on the true states."""
    p = ModelParams(**log.meta["params"])
    grid = ControlGrid(p)
    s = np.arange(1, DENSE_SAMPLES + 1) / DENSE_SAMPLES * p.tau
    own = step(log.uav_states[k, i][None, None], grid.commands[None, :, :], s[:, None], p.g)  # (S, K, 5)
    ok = band_outside(own[-1], p) == 0.0
    for r in np.flatnonzero(rogue):
        theirs = step(log.uav_states[k, r][None, None], grid.commands[None, :, :], s[:, None], p.g)
        admissible = band_outside(theirs[-1], p) == 0.0
        if not admissible.any():
            admissible = band_outside(theirs[-1], p) == np.min(band_outside(theirs[-1], p))
        d = np.linalg.norm(own[:, :, None, :3] - theirs[:, None, admissible, :3], axis=-1)  # (S, K, K')
        ok &= np.all(d >= p.S0 - FEASIBILITY_TOL, axis=(0, 2))
    return bool(ok.any())


def find_violations(log: SimLog, verdicts: dict[ConstraintSpec, SpecVerdict]) -> list[Violation]:
    """Every violation of the run: at the instants (the events its counts count), between
    them, and of the windows (from ``verdicts``, the run's :func:`~covert_nmpc.sim.truth.judge_run`)."""
    judge = _Judge(ModelParams(**log.meta["params"]), np.asarray(log.meta["uav_S"], dtype=float), zones_from_list(log.meta.get("no_fly", [])))
    out: list[Violation] = []
    for k in range(log.slots_done):
        ids = np.flatnonzero(log.alive[k + 1])
        if ids.size == 0:
            continue
        for spec, mask in judge.slot(log, k, ids).items():
            at_end, at_start, inside = mask[-1], mask[0], np.any(mask[1:-1], axis=0)
            if spec.scope is Scope.PER_UAV:
                out += [Violation(spec, (k,), (int(h),)) for h in np.flatnonzero(at_end)]
                out += [Violation(spec, (k,), (int(h),), True) for h in np.flatnonzero(inside & ~at_end & ~at_start)]
            else:
                if at_end.any():
                    out.append(Violation(spec, (k,), tuple(int(h) for h in np.flatnonzero(at_end))))
                if inside.any() and not at_end.any() and not at_start.any():
                    out.append(Violation(spec, (k,), tuple(int(h) for h in np.flatnonzero(inside)), True))
    W = ModelParams(**log.meta["params"]).W
    for spec, v in verdicts.items():
        if spec.judged is not Judged.WINDOW:
            continue
        for w in np.flatnonzero(v.bad):
            uavs = tuple(int(h) for h in np.flatnonzero(v.bad_uav[w])) if v.bad_uav is not None else tuple(int(h) for h in np.flatnonzero(log.alive[w]))
            out.append(Violation(spec, tuple(range(w, w + W)), uavs))
    return out


def _in_counterfactual(log: SimLog, judge: _Judge, v: Violation) -> bool:
    """Whether the same violation happens when every UAV flies some planner's first
    commands in the last slot that led to it."""
    k = v.slots[-1]
    ids = np.flatnonzero(log.alive[k + 1])
    for commands in _counterfactuals(log, k):
        if v.spec.judged is Judged.WINDOW:
            if _window_in_counterfactual(log, judge, v, commands):
                return True
            continue
        mask = judge.slot(log, k, ids, commands).get(v.spec)
        if mask is None:
            continue
        where = mask[1:] if v.between else mask[-1:]
        if np.any(where[:, list(v.uavs)]):
            return True
    return False


def _window_in_counterfactual(log: SimLog, judge: _Judge, v: Violation, commands: np.ndarray) -> bool:
    w, k = v.slots[0], v.slots[-1]
    ids = np.flatnonzero(np.all(log.alive[w : k + 2], axis=0))
    states = log.uav_states[w : k + 2, ids].copy()
    states[-1] = step(log.uav_states[k, ids], commands[ids], judge.params.tau, judge.params.g)
    margins = truth(judge.params, states, log.node_positions[w : k + 2], log.transmitting[w : k + 2], judge.S[ids], judge.zones).margins()
    bad = margins[v.spec] < -FEASIBILITY_TOL
    rows = v.spec.row_uavs(margins.instance)
    if rows is None:
        return bool(np.any(bad))
    return any(np.any(bad[r]) for r, h in enumerate(rows) if ids[h] in v.uavs)


def classify(log: SimLog, verdicts: dict[ConstraintSpec, SpecVerdict]) -> TruthCauses:
    """The run's violations by cause, at the instants and between them; with a rogue
    fault also the violations involving a planning UAV, by whether a safe command existed."""
    judge = _Judge(ModelParams(**log.meta["params"]), np.asarray(log.meta["uav_S"], dtype=float), zones_from_list(log.meta.get("no_fly", [])))
    rogue = _rogue_mask(log)
    tallies = {False: _Tally(), True: _Tally()}
    between: dict[ConstraintSpec, int] = {spec: 0 for spec in in_flight() if spec.judged is Judged.INSTANT}
    safe_cache: dict[tuple[int, int], bool] = {}
    involving = [0, 0]  # safe command existed, none did
    for v in find_violations(log, verdicts):
        slots = list(v.slots)
        uavs = list(v.uavs)
        flew_rogue = rogue[np.ix_(slots, uavs)]
        fell_back = log.fallback[np.ix_(slots, uavs)]
        if flew_rogue.any():
            tallies[v.between].add(Cause.FAULT)
        elif fell_back.any():
            s, u = np.argwhere(fell_back)[0]
            tallies[v.between].add(Cause.FALLBACK, layer_name(int(log.given_up[slots[s], uavs[u]])))
        elif _in_counterfactual(log, judge, v):
            tallies[v.between].add(Cause.SAMPLING if v.between else Cause.ESTIMATION)
        else:
            tallies[v.between].add(Cause.DISAGREEMENT)
        if v.between and v.spec in between:
            between[v.spec] += 1
        k = slots[-1]
        if rogue[k].any():
            planning = [h for h in uavs if not rogue[k, h]]
            if planning:
                for h in planning:
                    if (k, h) not in safe_cache:
                        safe_cache[(k, h)] = safe_command_exists(log, k, h, rogue[k])
                involving[0 if all(safe_cache[(k, h)] for h in planning) else 1] += 1
    rogue_counts = None
    if rogue.any():
        no_safe = 0
        for k in np.flatnonzero(rogue.any(axis=1)).tolist():
            for h in np.flatnonzero(log.alive[k] & ~rogue[k]).tolist():
                if (int(k), int(h)) not in safe_cache:
                    safe_cache[(int(k), int(h))] = safe_command_exists(log, int(k), int(h), rogue[k])
                no_safe += int(not safe_cache[(int(k), int(h))])
        rogue_counts = RogueCounts(int(np.sum(rogue)), involving[0], involving[1], no_safe)
    return TruthCauses(tallies[False].counts(), tallies[True].counts(), FrozenMap.of(between), DENSE_SAMPLES, rogue_counts)


class _Tally:
    def __init__(self) -> None:
        self.by_cause = {cause: 0 for cause in Cause}
        self.layers: dict[str, int] = {}

    def add(self, cause: Cause, layer: str | None = None) -> None:
        self.by_cause[cause] += 1
        if layer is not None:
            self.layers[layer] = self.layers.get(layer, 0) + 1

    def counts(self) -> CauseCounts:
        order = [layer.value for layer in Layer] + ["none", "unknown"]
        layers = FrozenMap.of((name, self.layers[name]) for name in order if name in self.layers)
        c = self.by_cause
        return CauseCounts(c[Cause.FAULT], layers, c[Cause.DISAGREEMENT], c[Cause.ESTIMATION], c[Cause.SAMPLING])

