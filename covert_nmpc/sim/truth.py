"""The truth of a flown run, judged by the shared checker (docs/model.md section 11).

There is no second checker: a stretch of the true trajectory is written as a planning
instance whose margins are all 0 (the nominal constraints) and whose tracks are the
true states, and :func:`~covert_nmpc.model.constraint_margins` judges it. Every
registered constraint judged in flight (:class:`~covert_nmpc.model.specs.Judged`)
is judged so:

* ``INSTANT`` (altitude, SNR, collision, flight path, ...): every instant t_1..t_K
  after a flown slot, over the UAVs flying at that instant (stretches of instants with
  the same UAVs flying go through the checker together, the instants as its columns;
  an instant with none flying is not judged);
* ``WINDOW`` (average distance): every window of W instants t_w+1..t_w+W of the flown
  trajectory (W = ``params.avg_window``, L unless set), over the UAVs that flew
  throughout it.

Rules of one planning step (first-step safety, ``PLAN``) are not judged on the truth.
A constraint is violated where its margin is below -``tol``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from covert_nmpc.model import ConstraintMargins, ModelParams, PlanningInstance, constraint_margins
from covert_nmpc.model.params import MAX_GRID_LEVELS
from covert_nmpc.model.specs import ConstraintSpec, Judged, active_constraints
from covert_nmpc.model.zones import KeepInArea, NoFlyZone, areas_from_list, zones_from_list
from covert_nmpc.sim.log import SimLog


@dataclass(frozen=True)
class Truth:
    """A stretch of the true trajectory as a zero-margin planning instance of horizon
    L = T - 1 and the true tracks ``(n, T, 5)`` it is judged on."""

    instance: PlanningInstance
    tracks: np.ndarray

    def margins(self) -> ConstraintMargins:
        """The shared checker's margins; the columns are the instants 1..T-1 (the first
        instant is the start, not judged)."""
        return constraint_margins(self.tracks, self.instance)


def truth(
    params: ModelParams,
    states: np.ndarray,
    nodes: np.ndarray,
    transmitting: np.ndarray,
    S: np.ndarray,
    no_fly: tuple[NoFlyZone, ...] = (),
    keep_in: tuple[KeepInArea, ...] = (),
    sensing_range: float | None = None,
) -> Truth:
    """True ``states (T, n, 5)`` of n UAVs at T consecutive instants, with nodes
    ``(T, M, 3)`` and schedule ``(T, M)`` there, as a :class:`Truth` (whose average
    distance is the mean over its instants 1..T-1: the paper's rule, window = horizon);
    ``sensing_range``: the range of the sensing constraint when the run kept it."""
    tracks = np.asarray(states, dtype=float).transpose(1, 0, 2)  # (n, T, 5)
    n, T = tracks.shape[:2]
    nodes = np.asarray(nodes, dtype=float)
    instance = PlanningInstance(
        params=replace(params, L=T - 1, avg_window=None),
        planner=0,
        uav_states=tracks[:, 0],
        uav_S=np.asarray(S, dtype=float),
        uav_margins=np.zeros(n),
        node_trajectories=nodes.transpose(1, 0, 2),
        node_margins=np.zeros(nodes.shape[1]),
        schedule=(np.asarray(transmitting) > 0).astype(float).T,
        no_fly=tuple(no_fly),
        keep_in=tuple(keep_in),
        keep_in_sensing_range=sensing_range,
    )
    return Truth(instance, tracks)


@dataclass(frozen=True)
class SpecVerdict:
    """One constraint judged on a run: ``bad (E,)`` per judged event (instant or window)
    whether it is violated; per-UAV specs also ``bad_uav (E, N)`` and ``margins (E, N, R)``
    (NaN where the UAV was not judged), else None."""

    spec: ConstraintSpec
    bad: np.ndarray
    bad_uav: np.ndarray | None
    margins: np.ndarray | None

    @property
    def uav_bad(self) -> np.ndarray:
        """``bad_uav``, which a per-UAV spec always has."""
        if self.bad_uav is None:
            raise ValueError(f"{self.spec.name} is not judged per UAV")
        return self.bad_uav

    @property
    def uav_margins(self) -> np.ndarray:
        """``margins``, which a per-UAV spec always has."""
        if self.margins is None:
            raise ValueError(f"{self.spec.name} is not judged per UAV")
        return self.margins


def _stretches(alive: np.ndarray, first: int, last: int) -> list[tuple[int, int]]:
    """Runs [a, b] of instants first..last with the same UAVs alive, at most MAX_GRID_LEVELS long."""
    out, a = [], first
    for k in range(first + 1, last + 2):
        if k > last or not np.array_equal(alive[k], alive[a]) or k - a >= MAX_GRID_LEVELS:
            out.append((a, k - 1))
            a = k
    return out


def _record(verdicts: dict, margins: ConstraintMargins, judged: Judged, ids: np.ndarray, events: np.ndarray, tol: float) -> None:
    """Add the violations of ``margins`` (columns: ``events``; UAV subset ``ids``)."""
    for spec, arr in margins.items():
        if spec.judged is not judged:
            continue
        v = verdicts[spec]
        bad = arr < -tol  # (rows, cols)
        cols = events if judged is Judged.INSTANT else events[:1]
        if judged is Judged.INSTANT:
            v["bad"][cols] |= np.any(bad, axis=0)
        else:
            v["bad"][cols] |= np.any(bad)
        rows = spec.row_uavs(margins.instance)
        if rows is None:
            continue
        team = ids[rows]
        for r, h in enumerate(team):
            if judged is Judged.INSTANT:
                v["bad_uav"][cols, h] |= bad[r]
            else:
                v["bad_uav"][cols, h] |= np.any(bad[r])
                v["margins"][cols[0], h] = arr[r]


def judge_run(log: SimLog, tol: float) -> dict[ConstraintSpec, SpecVerdict]:
    """Every constraint judged in flight on the run of ``log`` (instants 1..K, windows
    0..K-W), keyed by spec in registry order."""
    params = ModelParams(**log.meta["params"])
    S = np.asarray(log.meta["uav_S"], dtype=float)
    # logs written before zones, areas or the sensing constraint existed have none
    rules = (zones_from_list(log.meta.get("no_fly", [])), areas_from_list(log.meta.get("keep_in", [])), log.meta.get("keep_in_sensing_range"))
    K, n, W = log.slots_done, log.uav_states.shape[1], params.W
    windows = max(K + 1 - W, 0)
    # which constraints apply, and their shapes, from the whole team at the first slot
    probe = truth(params, log.uav_states[:2], log.node_positions[:2], log.transmitting[:2], S, *rules).margins()
    verdicts: dict = {}
    for spec in active_constraints(probe.instance):
        if spec.judged is Judged.PLAN:
            continue
        events = K + 1 if spec.judged is Judged.INSTANT else windows  # instants indexed 0..K (0 not judged)
        per_uav = spec.row_uavs(probe.instance) is not None
        window = spec.judged is Judged.WINDOW
        verdicts[spec] = {
            "bad": np.zeros(events, dtype=bool),
            "bad_uav": np.zeros((events, n), dtype=bool) if per_uav else None,
            "margins": np.full((events, n, probe[spec].shape[-1]), np.nan) if per_uav and window else None,
        }
    alive = log.alive
    for a, b in _stretches(alive, 1, K) if K else ():
        ids = np.flatnonzero(alive[a])
        if ids.size == 0:
            continue
        sl = slice(a - 1, b + 1)
        margins = truth(params, log.uav_states[sl, ids], log.node_positions[sl], log.transmitting[sl], S[ids], *rules).margins()
        _record(verdicts, margins, Judged.INSTANT, ids, np.arange(a, b + 1), tol)
    for w in range(windows):
        ids = np.flatnonzero(np.all(alive[w : w + W + 1], axis=0))
        if ids.size == 0:
            continue
        sl = slice(w, w + W + 1)
        margins = truth(params, log.uav_states[sl, ids], log.node_positions[sl], log.transmitting[sl], S[ids], *rules).margins()
        _record(verdicts, margins, Judged.WINDOW, ids, np.array([w]), tol)
    out = {}
    for spec, v in verdicts.items():
        first = 1 if spec.judged is Judged.INSTANT else 0  # instants 1..K
        bad_uav = None if v["bad_uav"] is None else v["bad_uav"][first:]
        out[spec] = SpecVerdict(spec, v["bad"][first:], bad_uav, v["margins"])
    return out
