"""Hand-built metrics records for the tests of the claims and the report tables."""

from __future__ import annotations

from covert_nmpc.model.specs import SNR, ConstraintSpec, Scope
from covert_nmpc.planners import PlanStatus
from covert_nmpc.sim.metrics_record import (
    ConstraintCount,
    FrozenMap,
    InvertedFlight,
    PlanCounts,
    RunMetrics,
    TimeStats,
    UavMetrics,
    in_flight,
)


def run_metrics(
    scenario: str,
    backend: str,
    constraints: str,
    *,
    seed: int = 0,
    below: int = 0,
    disguise: float = 1.0,
    violations: dict[ConstraintSpec, int] | None = None,
    infeasible: int = 0,
    fallback: int = 0,
    slots: int = 100,
    min_snr_db: float | None = 6.0,
    median_s: float = 0.01,
    inverted_s: float = 0.0,
    horizon: int | None = None,
) -> RunMetrics:
    """A one-UAV run: ``below`` slots below C and the other counts in ``violations``
    (0 for the rest), ``infeasible`` of its ``slots`` UAV-slots infeasible."""
    counts = {spec: 0 for spec in in_flight()}
    counts[SNR] = below
    counts.update(violations or {})
    status = FrozenMap.of({PlanStatus.FEASIBLE: slots - infeasible, PlanStatus.INFEASIBLE: infeasible})
    times = TimeStats(median_s, median_s, median_s)
    uav = UavMetrics(
        name="UAV1",
        plans=PlanCounts(status, fallback, slots),
        truth=FrozenMap.of((spec, ConstraintCount(counts[spec])) for spec in in_flight(Scope.PER_UAV)),
        disguise_mean_per_slot_per_node=(disguise,),
        disguise_cumulative_per_node=(disguise * slots,),
        estimation_error_m=None,
        solve_time=times,
        inverted=InvertedFlight(inverted_s, float(slots)),
    )
    return RunMetrics(
        scenario=scenario, backend=backend, constraints=constraints, estimation="bounded", seed=seed, slots=slots,
        complete=True, C_db=5.0, S0_m=100.0, min_snr_db=min_snr_db, min_separation_m=None,
        truth=FrozenMap.of((spec, ConstraintCount(n)) for spec, n in counts.items()),
        disguise_mean_per_uav_per_node_per_slot=disguise, disguise_cumulative_total=disguise * slots,
        per_uav=(uav,), solve_time=times, uavs_lost=0, first_messages=FrozenMap(), horizon=horizon,
    )
