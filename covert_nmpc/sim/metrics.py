"""Metrics of a closed-loop run, judged on the true positions (docs/log_format.md),
as the typed record :class:`~covert_nmpc.sim.metrics_record.RunMetrics`.

Instants k = 1..K (after each flown slot) are judged; t_0 is the given initial state.
Every constraint is judged by the shared checker on the true tracks with zero margins
(:mod:`covert_nmpc.sim.truth`); the series here (combined SNR, separation, disguise) are
measurements for the figures and the ``min_*`` values. Disguise is the paper's g_hj
(10) per slot on the flown trajectory, without the 1/S_h weights (the paper's Figs.
5h-7d plot it so). The inverted flight is the time with abs(theta) > pi/2, exact per
slot since theta is linear over a slot (docs/model.md section 11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_nmpc.model import FEASIBILITY_TOL, ModelParams, pair_list, snr
from covert_nmpc.model.disguise import disguise_terms, track_distances
from covert_nmpc.model.energy import EnergyParams, flight_energy
from covert_nmpc.model.specs import AVG_DISTANCE, Judged, Layer, Scope
from covert_nmpc.planners.base import PlanStatus
from covert_nmpc.sim.covertness import closing_distances, disguise_split, sensing_time
from covert_nmpc.sim.log import GIVEN_UP_UNKNOWN, SimLog
from covert_nmpc.sim.metrics_record import (
    ConstraintCount,
    EnergyUse,
    EstimationErrors,
    FirstMessage,
    FrozenMap,
    InvertedFlight,
    PlanCounts,
    RunMetrics,
    SpecCounts,
    TimeStats,
    UavMetrics,
    in_flight,
)
from covert_nmpc.sim.causes import classify
from covert_nmpc.sim.truth import SpecVerdict, judge_run


#: ``covert-nmpc run`` warns when more than this share of the UAV-slots flew the
#: fallback plan: the flight was then more the fallback rule's than the backend's.
#: Normal runs stay well below it: over the 540 runs of the comparison report
#: (docs/report/), the tree search flew the fallback in at most 33 % of the UAV-slots
#: with robust constraints (mean 19 %) and at most 8 % nominal; the NMPC and the hybrid
#: in at most 56 % (case 3 robust, mean 43-47 %). A threshold of 20 % would warn on
#: about half of the paper's method's robust runs, so users would learn to ignore it.
FALLBACK_WARN_SHARE = 0.5


@dataclass(frozen=True)
class RunSeries:
    """Time series of a run, for plots and metrics (instants 0..K_done)."""

    t: np.ndarray  #: (T,)
    min_snr_db: np.ndarray  #: (T,) min over transmitting nodes of F_j in dB (nan if none)
    snr_db: np.ndarray  #: (T, M) F_j in dB
    min_separation: np.ndarray  #: (T,) smallest UAV-UAV distance (inf for one UAV)
    disguise: np.ndarray  #: (T-1, N, M) g_hj per slot (NaN where the UAV was not flying)
    window_avg_margin: np.ndarray  #: (W, N, M) mean_l d_hj - S_h over flown windows (NaN: UAV not flying), by the shared checker


def series(log: SimLog, verdicts: dict | None = None) -> RunSeries:
    """The time series of a run (``verdicts``: the run's :func:`~covert_nmpc.sim.truth.judge_run`, if made)."""
    params = ModelParams(**log.meta["params"])
    K = log.slots_done
    T = K + 1
    states = log.uav_states[:T]
    nodes = log.node_positions[:T]
    alive = log.alive[:T]
    # distances (T, N, M)
    d = track_distances(states.transpose(1, 0, 2), nodes.transpose(1, 0, 2)).transpose(2, 0, 1)
    f = np.where(alive[:, :, None], snr(d, params), 0.0)
    F = np.sum(f, axis=1)
    with np.errstate(divide="ignore"):
        F_db = 10 * np.log10(F)
    tx = log.transmitting[:T] > 0
    masked = np.where(tx, F_db, np.inf)
    min_db = np.min(masked, axis=1)
    min_db = np.where(np.isinf(min_db), np.nan, min_db)
    pairs = pair_list(states.shape[1])
    if pairs:
        seps = np.stack(
            [
                np.where(alive[:, h] & alive[:, g], np.linalg.norm(states[:, h, :3] - states[:, g, :3], axis=1), np.inf)
                for h, g in pairs
            ],
            axis=1,
        )
        min_sep = np.min(seps, axis=1)
    else:
        min_sep = np.full(T, np.inf)
    g = disguise_terms(states.transpose(1, 0, 2), nodes.transpose(1, 0, 2), params.kappa)  # (N, M, T-1)
    flying = (alive[:-1] & alive[1:]).T  # (N, T-1): slots a UAV flew from start to end
    g = np.where(flying[:, None, :], g, np.nan)
    verdicts = judge_run(log, FEASIBILITY_TOL) if verdicts is None else verdicts
    return RunSeries(log.t[:T], min_db, F_db, min_sep, g.transpose(2, 0, 1), verdicts[AVG_DISTANCE].uav_margins)


def _time_stats(values: np.ndarray) -> TimeStats:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return TimeStats(float("nan"), float("nan"), float("nan"))
    return TimeStats(float(np.median(values)), float(np.percentile(values, 95)), float(np.max(values)))


def _nanmean(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    return float(np.nanmean(x)) if np.any(np.isfinite(x)) else None


def _nanmin(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    return float(np.nanmin(x)) if np.any(np.isfinite(x)) else None


def _estimation_errors(log: SimLog, i: int) -> EstimationErrors:
    """UAV i's empirical estimation errors against the truth (m): other UAVs' positions
    and the nodes' current positions (l = 0), median and max over the run."""
    K = log.slots_done
    others = [h for h in range(log.uav_states.shape[1]) if h != i]
    uav_err = np.linalg.norm(log.est_uav_states[:K, i, others, :3] - log.uav_states[:K, others, :3], axis=-1)
    node_err = np.linalg.norm(log.est_node_trajectories[:K, i, :, 0, :2] - log.node_positions[:K, :, :2], axis=-1)
    uav_err = uav_err[np.isfinite(uav_err)]
    node_err = node_err[np.isfinite(node_err)]
    return EstimationErrors(
        float(np.median(uav_err)) if uav_err.size else None,
        float(np.max(uav_err)) if uav_err.size else None,
        float(np.median(node_err)) if node_err.size else None,
        float(np.max(node_err)) if node_err.size else None,
    )


def _first_messages(log: SimLog) -> FrozenMap[PlanStatus, FirstMessage]:
    """Per plan status: the first UAV-slot (in slot, then team order) of that status
    whose plan has a message, with the message."""
    K = log.slots_done
    names = log.meta["uav_names"]
    has_message = log.message[:K] != ""
    out = []
    for st in PlanStatus:
        hits = np.argwhere((log.status[:K] == st.code) & has_message)
        if hits.size:
            k, h = (int(v) for v in hits[0])
            out.append((st, FirstMessage(k, h, names[h], str(log.message[k, h]))))
    return FrozenMap.of(out)


def _judged_counts(verdicts: dict, n: int) -> tuple[SpecCounts, list[SpecCounts]]:
    """The counts of every registered constraint judged in flight (0 where it does not
    apply), run-level and per UAV: a per-UAV constraint judged at instants counts
    (instant, UAV) pairs, the others instants or windows."""
    run: list = []
    per_uav: list[list] = [[] for _ in range(n)]
    for spec in in_flight():
        v: SpecVerdict | None = verdicts.get(spec)
        uav_level = spec.scope is Scope.PER_UAV
        if v is None:
            run.append((spec, ConstraintCount(0)))
        elif uav_level and spec.judged is Judged.INSTANT:
            run.append((spec, ConstraintCount(int(np.sum(v.uav_bad)))))
        else:
            run.append((spec, ConstraintCount(int(np.sum(v.bad)))))
        if not uav_level:
            continue
        for h in range(n):
            count = 0 if v is None else int(np.sum(v.uav_bad[:, h]))
            margin = None if v is None or spec.min_margin_metric is None else _nanmin(v.uav_margins[:, h])
            per_uav[h].append((spec, ConstraintCount(count, margin)))
    return FrozenMap.of(run), [FrozenMap.of(u) for u in per_uav]


def given_up_counts(given_up: np.ndarray) -> dict[str, int]:
    """UAV-slots whose plan gave up each layer (docs/model.md section 7), by the layer's
    name, from the log's ``given_up`` codes; ``unknown``: failed plans of a log older than
    the field."""
    counts = {layer.value: int(np.sum(given_up == layer.code)) for layer in Layer}
    unknown = int(np.sum(given_up == GIVEN_UP_UNKNOWN))
    return {**counts, "unknown": unknown} if unknown else counts


#: abs(theta) beyond this is flight past the vertical (inverted, or looped).
VERTICAL = np.pi / 2


def time_beyond(theta0: np.ndarray, theta1: np.ndarray, tau: float, limit: float = VERTICAL) -> np.ndarray:
    """Seconds of a slot of length ``tau`` with abs(theta) > ``limit``, theta going
    linearly from ``theta0`` to ``theta1`` (theta' = mu is constant over a slot,
    docs/model.md section 2), elementwise; exact."""
    lo, hi = np.minimum(theta0, theta1), np.maximum(theta0, theta1)
    span = hi - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        above = np.where(span > 0, np.clip((hi - limit) / span, 0.0, 1.0), (lo > limit).astype(float))
        below = np.where(span > 0, np.clip((-limit - lo) / span, 0.0, 1.0), (hi < -limit).astype(float))
    return tau * (above + below)


def _inverted(log: SimLog, tau: float) -> list[InvertedFlight]:
    """Per UAV: its time with abs(theta) > pi/2 and its flight time, over the slots it
    flew from start to end (those the disguise counts)."""
    K = log.slots_done
    theta = log.uav_states[: K + 1, :, 3]
    flying = log.alive[:K] & log.alive[1 : K + 1]  # (K, N)
    beyond = np.where(flying, time_beyond(theta[:-1], theta[1:], tau), 0.0)
    return [InvertedFlight(float(np.sum(beyond[:, h])), float(tau * np.sum(flying[:, h]))) for h in range(theta.shape[1])]


def _energy(log: SimLog, params: ModelParams) -> list[EnergyUse] | None:
    """Per UAV: its propulsion energy on the true states over the slots it flew from start
    to end, with the constants the log records (None: a log older than them)."""
    if "energy" not in log.meta:
        return None
    constants = EnergyParams(**log.meta["energy"])
    K = log.slots_done
    flying = log.alive[:K] & log.alive[1 : K + 1]  # (K, N)
    joules = flight_energy(log.uav_states[:K, :, 3], log.commands[:K], flying, params.tau, constants, params.g)
    return [EnergyUse(float(joules[h]), float(params.tau * np.sum(flying[:, h]))) for h in range(flying.shape[1])]


def compute_metrics(log: SimLog) -> RunMetrics:
    """The metrics of a run (its :meth:`~RunMetrics.to_dict` is the file ``metrics.json``)."""
    params = ModelParams(**log.meta["params"])
    verdicts = judge_run(log, FEASIBILITY_TOL)
    s = series(log, verdicts)
    K = log.slots_done
    n = log.uav_states.shape[1]
    judged = slice(1, K + 1)
    min_db = s.min_snr_db[judged]
    sep = s.min_separation[judged]
    counts, judged_per_uav = _judged_counts(verdicts, n)
    status = log.status[:K]
    inverted = _inverted(log, params.tau)
    energy = _energy(log, params)
    names = log.meta["uav_names"]
    disguise = s.disguise  # (K, N, M)
    sensing_range = log.meta.get("sensing_range")  # logs written before the key have none
    distances, flying = closing_distances(log)
    sensing = sensing_time(distances, flying, sensing_range, params.tau) if sensing_range is not None else [None] * n
    split = disguise_split(disguise, distances, params.notice_range) if params.notice_range is not None else [None] * n
    per_uav = tuple(
        UavMetrics(
            name=names[h],
            plans=PlanCounts(
                FrozenMap.of((st, int(np.sum(status[:, h] == st.code))) for st in PlanStatus),
                int(np.sum(log.fallback[:K, h])),
                K,
                FrozenMap.of(given_up_counts(log.given_up[:K, h]).items()),
            ),
            truth=judged_per_uav[h],
            disguise_mean_per_slot_per_node=tuple(_nanmean(disguise[:, h, j]) for j in range(disguise.shape[2])),
            disguise_cumulative_per_node=tuple(float(v) for v in np.nansum(disguise[:, h, :], axis=0)),
            estimation_error_m=_estimation_errors(log, h),
            solve_time=_time_stats(log.solve_time[:K, h]),
            inverted=inverted[h],
            energy=None if energy is None else energy[h],
            sensing=sensing[h],
            disguise_split=split[h],
        )
        for h in range(n)
    )
    return RunMetrics(
        scenario=log.meta["scenario"],
        backend=log.meta["backend"],
        horizon=log.horizon,
        constraints=log.meta["constraints"],
        estimation=log.meta["estimation"],
        seed=log.meta["seed"],
        slots=K,
        complete=log.complete,
        C_db=params.C_db,
        S0_m=params.S0,
        min_snr_db=float(np.nanmin(min_db)) if np.any(np.isfinite(min_db)) else None,
        min_separation_m=float(np.min(sep)) if sep.size and np.isfinite(np.min(sep)) else None,
        truth=counts,
        disguise_mean_per_uav_per_node_per_slot=_nanmean(disguise),
        disguise_cumulative_total=float(np.nansum(disguise)),
        per_uav=per_uav,
        solve_time=_time_stats(log.solve_time[:K].ravel()),
        uavs_lost=int(np.sum(~log.alive[K])),
        first_messages=_first_messages(log),
        window_slots=params.W,  # judge_run judges every flown window of W slots
        causes=classify(log, verdicts),
        sensing_range_m=sensing_range,
        notice_range_m=params.notice_range,
    )
