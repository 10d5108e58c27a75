"""The metrics of a closed-loop run as a typed record: :class:`RunMetrics`, whose
:meth:`~RunMetrics.to_dict` is the file ``metrics.json`` (docs/log_format.md) and whose
:meth:`~RunMetrics.from_dict` reads it back, also as written by older versions.

The counts of the constraints judged on the truth are driven by the constraint specs:
each spec judged in flight names its ``metrics.json`` key (``spec.metric``, and per UAV
``spec.min_margin_metric``), and the record holds them as a typed mapping spec ->
:class:`ConstraintCount` (:class:`SpecCounts`), filled by looping over the registered
specs. A new spec therefore has its count in the record, the file, the run summary and
the report without an edit here.

A key that a file written by an older version lacks (a constraint judged only since,
the inverted-flight time, the estimation errors, ...) is None in the record, which
means "not measured by the version that wrote the file", and :meth:`RunMetrics.to_dict`
leaves it out again, so an old file goes round the record unchanged. Keys this version
does not know are not kept.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, Iterable, Iterator, TypeVar

from covert_nmpc.errors import InputError
from covert_nmpc.model.specs import ConstraintSpec, Judged, Scope, registered_constraints
from covert_nmpc.planners.base import PlanStatus

K = TypeVar("K")
V = TypeVar("V")


@dataclass(frozen=True)
class FrozenMap(Mapping, Generic[K, V]):
    """An immutable, picklable mapping in a fixed key order (a sweep sends records
    between processes)."""

    pairs: tuple[tuple[K, V], ...] = ()

    @classmethod
    def of(cls, items: Mapping[K, V] | Iterable[tuple[K, V]]) -> "FrozenMap[K, V]":
        return cls(tuple(items.items() if isinstance(items, Mapping) else items))

    def __getitem__(self, key: K) -> V:
        for k, v in self.pairs:
            if k == key:
                return v
        raise KeyError(key)

    def __iter__(self) -> Iterator[K]:
        return (k for k, _ in self.pairs)

    def __len__(self) -> int:
        return len(self.pairs)


def in_flight(scope: Scope | None = None) -> tuple[ConstraintSpec, ...]:
    """The registered specs with a ``metrics.json`` count (judged in flight), in registry
    order; with ``scope``, those of that scope only."""
    return tuple(
        spec
        for spec in registered_constraints()
        if spec.judged is not Judged.PLAN and spec.metric is not None and (scope is None or spec.scope is scope)
    )


def count_label(spec: ConstraintSpec) -> str:
    """The words for ``spec``'s count in the run summary and the report."""
    return spec.metric_label or spec.metric or spec.name


@dataclass(frozen=True)
class ConstraintCount:
    """One constraint judged on the truth, for the run or for one UAV.

    ``violations``: the count named by the spec's ``metric`` (instants, (instant, UAV)
    pairs or windows, docs/log_format.md; 0 where the constraint does not apply); None:
    not judged by the version that wrote the file. ``min_margin``: per UAV, for a spec
    with a ``min_margin_metric``, the smallest margin on the truth (None: no event judged,
    or not reported).
    """

    violations: int | None
    min_margin: float | None = None


#: A constraint spec's counts, in registry order.
SpecCounts = FrozenMap[ConstraintSpec, ConstraintCount]


def _counts_to_dict(counts: SpecCounts, out: dict[str, Any], per_uav: bool) -> None:
    for spec, count in counts.items():
        if count.violations is None:
            continue
        out[spec.metric] = count.violations
        if per_uav and spec.min_margin_metric is not None:
            out[spec.min_margin_metric] = count.min_margin


def _counts_from_dict(d: Mapping[str, Any], per_uav: bool) -> SpecCounts:
    specs = in_flight(Scope.PER_UAV) if per_uav else in_flight()
    return FrozenMap.of(
        (spec, ConstraintCount(d.get(spec.metric or ""), d.get(spec.min_margin_metric) if per_uav and spec.min_margin_metric else None))
        for spec in specs
    )


@dataclass(frozen=True)
class CauseCounts:
    """Violations on the truth by cause, the first that applies (docs/model.md section 11):
    a teammate's fault, the fallback (by the layer its plan gave up), disagreement
    between plans, estimation error; between instants the last is ``sampling`` (a
    planner's own plan breaks it inside a slot: plans are checked at the instants)."""

    fault: int
    fallback: FrozenMap[str, int]  #: by the layer given up (``none``: the fallback plan kept every row)
    disagreement: int
    estimation: int
    sampling: int = 0

    @property
    def total(self) -> int:
        return self.fault + sum(self.fallback.values()) + self.disagreement + self.estimation + self.sampling

    def to_dict(self) -> dict[str, Any]:
        return {
            "fault": self.fault, "fallback": dict(self.fallback), "disagreement": self.disagreement,
            "estimation": self.estimation, "sampling": self.sampling,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "CauseCounts":
        return cls(d["fault"], FrozenMap.of(d["fallback"]), d["disagreement"], d["estimation"], d["sampling"])


@dataclass(frozen=True)
class RogueCounts:
    """A run with a rogue teammate: the rogue UAV-slots, the violations in them that
    involve a planning UAV, by whether a safe command existed for every planning UAV
    involved, and the planning UAV-slots in which none existed."""

    rogue_uav_slots: int
    involving_planner_safe_existed: int
    involving_planner_no_safe_command: int
    no_safe_command_slots: int

    def to_dict(self) -> dict[str, int]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "RogueCounts":
        return cls(d["rogue_uav_slots"], d["involving_planner_safe_existed"], d["involving_planner_no_safe_command"], d["no_safe_command_slots"])


@dataclass(frozen=True)
class TruthCauses:
    """Every violation on the truth by cause (``metrics.json`` key ``truth_causes``):
    ``at_instants`` the events the run's counts count (their total is
    :attr:`RunMetrics.truth_violations`), ``between_instants`` those found only by the
    dense sampling of the slots (``samples_per_slot`` per slot), also per constraint."""

    at_instants: CauseCounts
    between_instants: CauseCounts
    between_by_constraint: FrozenMap[ConstraintSpec, int]
    samples_per_slot: int
    rogue: RogueCounts | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "at_instants": self.at_instants.to_dict(),
            "between_instants": self.between_instants.to_dict(),
            "between_instants_by_constraint": {spec.metric: n for spec, n in self.between_by_constraint.items()},
            "samples_per_slot": self.samples_per_slot,
        }
        if self.rogue is not None:
            out["rogue"] = self.rogue.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TruthCauses":
        by = d["between_instants_by_constraint"]
        rogue = d.get("rogue")
        return cls(
            CauseCounts.from_dict(d["at_instants"]),
            CauseCounts.from_dict(d["between_instants"]),
            FrozenMap.of((spec, by[spec.metric]) for spec in in_flight() if spec.metric in by),
            d["samples_per_slot"],
            None if rogue is None else RogueCounts.from_dict(rogue),
        )


@dataclass(frozen=True)
class TimeStats:
    """Plan wall-clock times (s) over UAV-slots: median, 95th percentile, maximum (NaN: none)."""

    median_s: float
    p95_s: float
    max_s: float

    def to_dict(self) -> dict[str, float]:
        return {"median_s": self.median_s, "p95_s": self.p95_s, "max_s": self.max_s}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "TimeStats":
        return cls(d["median_s"], d["p95_s"], d["max_s"])


@dataclass(frozen=True)
class EstimationErrors:
    """A UAV's empirical estimation errors (m) on the other UAVs' positions and on the
    nodes' current positions, median and maximum over the run (None: nothing estimated)."""

    uav_median: float | None
    uav_max: float | None
    node_median: float | None
    node_max: float | None

    def to_dict(self) -> dict[str, float | None]:
        return {"uav_median": self.uav_median, "uav_max": self.uav_max, "node_median": self.node_median, "node_max": self.node_max}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "EstimationErrors":
        return cls(d["uav_median"], d["uav_max"], d["node_median"], d["node_max"])


@dataclass(frozen=True)
class FirstMessage:
    """The first UAV-slot (slot, then team order) of a plan status with a message."""

    slot: int
    uav: int  #: index in the team, from 0
    uav_name: str
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"slot": self.slot, "uav": self.uav, "uav_name": self.uav_name, "message": self.message}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "FirstMessage":
        return cls(d["slot"], d["uav"], d["uav_name"], d["message"])


@dataclass(frozen=True)
class InvertedFlight:
    """Flight with abs(theta) > pi/2 (past the vertical: inverted, or looped), in
    UAV-seconds, over the slots flown from start to end (``flight_s`` UAV-seconds)."""

    seconds: float
    flight_s: float

    @property
    def share(self) -> float | None:
        """Share of the flight time (None: nothing flown)."""
        return self.seconds / self.flight_s if self.flight_s > 0 else None

    def __add__(self, other: "InvertedFlight") -> "InvertedFlight":
        return InvertedFlight(self.seconds + other.seconds, self.flight_s + other.flight_s)

    def to_dict(self) -> dict[str, float | None]:
        return {"inverted_flight_s": self.seconds, "flight_time_s": self.flight_s, "inverted_flight_share": self.share}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "InvertedFlight | None":
        if "inverted_flight_s" not in d:
            return None  # written before it was measured
        return cls(d["inverted_flight_s"], d["flight_time_s"])


@dataclass(frozen=True)
class SensingTime:
    """Flight beyond the sensing range R (``[estimation] sensing_range``): the UAV-seconds
    whose closing instant finds no node within R (slant, on the truth), of ``flight_s``
    UAV-seconds flown, and the largest distance to the nearest node at those instants (m;
    None: nothing flown)."""

    beyond_s: float
    flight_s: float
    farthest_m: float | None

    @property
    def share(self) -> float | None:
        """Share of the flight time beyond the range (None: nothing flown)."""
        return self.beyond_s / self.flight_s if self.flight_s > 0 else None

    def __add__(self, other: "SensingTime") -> "SensingTime":
        far = [v for v in (self.farthest_m, other.farthest_m) if v is not None]
        return SensingTime(self.beyond_s + other.beyond_s, self.flight_s + other.flight_s, max(far) if far else None)

    def to_dict(self) -> dict[str, float | None]:
        """Its keys; the flight time is the file's ``flight_time_s`` (the same slots)."""
        return {"beyond_sensing_s": self.beyond_s, "beyond_sensing_share": self.share, "farthest_from_nodes_m": self.farthest_m}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "SensingTime | None":
        if "beyond_sensing_s" not in d:
            return None  # no sensing range, or written before it was measured
        return cls(d["beyond_sensing_s"], d["flight_time_s"], d["farthest_from_nodes_m"])


@dataclass(frozen=True)
class DisguiseSplit:
    """The disguise g_hj (10) of the flown slots split by ``[model] notice_range``: the
    UAV-node-slots whose closing instant has the UAV within the range of the node
    (``within``) and beyond it (``beyond``); ``unseen`` is the part of ``beyond`` earned
    in slots where the UAV was beyond the range of every node (nobody could see it).
    Sums over ``pair_slots`` UAV-node-slots (the count the disguise mean divides by)."""

    within: float
    beyond: float
    unseen: float
    pair_slots: int

    def mean(self, part: float) -> float | None:
        """``part`` per UAV per node per slot (so that the within and beyond means add up
        to the run's disguise mean); None: no slot flown."""
        return part / self.pair_slots if self.pair_slots else None

    def __add__(self, other: "DisguiseSplit") -> "DisguiseSplit":
        return DisguiseSplit(self.within + other.within, self.beyond + other.beyond, self.unseen + other.unseen, self.pair_slots + other.pair_slots)

    def to_dict(self) -> dict[str, float | int | None]:
        return {
            "disguise_within_notice": self.within,
            "disguise_beyond_notice": self.beyond,
            "disguise_unseen": self.unseen,
            "disguise_pair_slots": self.pair_slots,
            "disguise_within_notice_mean": self.mean(self.within),
            "disguise_unseen_mean": self.mean(self.unseen),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "DisguiseSplit | None":
        if "disguise_within_notice" not in d:
            return None  # no notice range, or written before it was measured
        return cls(d["disguise_within_notice"], d["disguise_beyond_notice"], d["disguise_unseen"], d["disguise_pair_slots"])


def _sum_parts(parts: list) -> Any:
    """The sum of the UAVs' parts (None when a UAV has none: not measured)."""
    if not parts or any(p is None for p in parts):
        return None
    total = parts[0]
    for p in parts[1:]:
        total = total + p
    return total


#: Plan statuses counted as "infeasible" UAV-slots (the plan broke a constraint, or failed).
INFEASIBLE_STATUSES = (PlanStatus.INFEASIBLE, PlanStatus.FAILED)


@dataclass(frozen=True)
class PlanCounts:
    """What the planners returned over a set of UAV-slots.

    ``given_up``: UAV-slots whose fallback plan gave up each layer, keyed by the
    layer's name (``metrics.json`` key ``given_up_slots``); None: the log does not
    record it (no version writes it yet: the place is kept for the safety-first
    fallback).
    """

    status: FrozenMap[PlanStatus, int]
    fallback: int
    #: the UAV-slots counted: every slot of every UAV of the team, flying or not (a UAV
    #: that left has no status after it left)
    uav_slots: int
    given_up: FrozenMap[str, int] | None = None

    @property
    def infeasible(self) -> int:
        """UAV-slots whose plan was infeasible or failed (``infeasible_slots``)."""
        return sum(self.status.get(st, 0) for st in INFEASIBLE_STATUSES)

    @property
    def fallback_share(self) -> float | None:
        """Share of the UAV-slots that flew the fallback (None: no UAV-slot)."""
        return self.fallback / self.uav_slots if self.uav_slots else None

    def __add__(self, other: "PlanCounts") -> "PlanCounts":
        status = FrozenMap.of((st, self.status.get(st, 0) + other.status.get(st, 0)) for st in PlanStatus)
        given_up = None
        if self.given_up is not None and other.given_up is not None:
            names = list(self.given_up) + [k for k in other.given_up if k not in self.given_up]
            given_up = FrozenMap.of((k, self.given_up.get(k, 0) + other.given_up.get(k, 0)) for k in names)
        return PlanCounts(status, self.fallback + other.fallback, self.uav_slots + other.uav_slots, given_up)

    @staticmethod
    def status_from_dict(d: Mapping[str, Any]) -> FrozenMap[PlanStatus, int]:
        return FrozenMap.of((PlanStatus(k), v) for k, v in d.items())

    @staticmethod
    def status_to_dict(status: FrozenMap[PlanStatus, int]) -> dict[str, int]:
        return {st.value: n for st, n in status.items()}


def _given_up_to_dict(plans: PlanCounts, out: dict[str, Any]) -> None:
    if plans.given_up is not None:
        out["given_up_slots"] = dict(plans.given_up)


def _given_up_from_dict(d: Mapping[str, Any]) -> FrozenMap[str, int] | None:
    return FrozenMap.of(d["given_up_slots"]) if "given_up_slots" in d else None


@dataclass(frozen=True)
class UavMetrics:
    """One UAV's part of a run (an entry of ``per_uav``)."""

    name: str
    plans: PlanCounts
    truth: SpecCounts  #: the per-UAV constraints judged in flight (``Scope.PER_UAV``)
    disguise_mean_per_slot_per_node: tuple[float | None, ...]
    disguise_cumulative_per_node: tuple[float, ...]
    estimation_error_m: EstimationErrors | None  #: None: not measured by the version that wrote the file
    solve_time: TimeStats
    inverted: InvertedFlight | None = None  #: None: not measured by the version that wrote the file
    energy: EnergyUse | None = None  #: None: a log that does not record the energy constants
    sensing: SensingTime | None = None  #: None: no sensing range, or not measured by the writer
    disguise_split: DisguiseSplit | None = None  #: None: no notice range, or not measured by the writer

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "infeasible_slots": self.plans.infeasible,
            "fallback_slots": self.plans.fallback,
        }
        _given_up_to_dict(self.plans, out)
        _counts_to_dict(self.truth, out, per_uav=True)
        if self.inverted is not None:
            out.update(self.inverted.to_dict())
        if self.energy is not None:
            out.update(self.energy.to_dict())
        if self.sensing is not None:
            out.update(self.sensing.to_dict())
        out["disguise_mean_per_slot_per_node"] = list(self.disguise_mean_per_slot_per_node)
        out["disguise_cumulative_per_node"] = list(self.disguise_cumulative_per_node)
        if self.disguise_split is not None:
            out.update(self.disguise_split.to_dict())
        if self.estimation_error_m is not None:
            out["estimation_error_m"] = self.estimation_error_m.to_dict()
        out["solve_time"] = self.solve_time.to_dict()
        out["status_counts"] = PlanCounts.status_to_dict(self.plans.status)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], slots: int) -> "UavMetrics":
        """The entry ``d`` of ``per_uav`` of a run of ``slots`` slots."""
        errors = d.get("estimation_error_m")
        return cls(
            name=d["name"],
            plans=PlanCounts(PlanCounts.status_from_dict(d["status_counts"]), d["fallback_slots"], slots, _given_up_from_dict(d)),
            truth=_counts_from_dict(d, per_uav=True),
            disguise_mean_per_slot_per_node=tuple(d["disguise_mean_per_slot_per_node"]),
            disguise_cumulative_per_node=tuple(d["disguise_cumulative_per_node"]),
            estimation_error_m=None if errors is None else EstimationErrors.from_dict(errors),
            solve_time=TimeStats.from_dict(d["solve_time"]),
            inverted=InvertedFlight.from_dict(d),
            energy=EnergyUse.from_dict(d),
            sensing=SensingTime.from_dict(d),
            disguise_split=DisguiseSplit.from_dict(d),
        )


@dataclass(frozen=True)
class EnergyUse:
    """A UAV's propulsion energy over the slots it flew, on the true states
    (:func:`covert_nmpc.model.energy.flight_energy`, the clipped power and the speed steps)."""

    joules: float
    flight_s: float

    @property
    def mean_power_w(self) -> float | None:
        return self.joules / self.flight_s if self.flight_s > 0 else None

    def to_dict(self) -> dict[str, Any]:
        return {"energy_J": self.joules, "mean_power_W": self.mean_power_w}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "EnergyUse | None":
        if "energy_J" not in d:
            return None
        power = d.get("mean_power_W")
        return cls(d["energy_J"], d["energy_J"] / power if power else 0.0)


@dataclass(frozen=True)
class RunMetrics:
    """The metrics of one run, judged on the true positions (docs/log_format.md).

    The run's plan counts and inverted-flight time are the sums of its UAVs' parts
    (:attr:`plans`, :attr:`inverted`); the constraint counts (:attr:`truth`) are the
    run's own (an instant counts once however many UAVs break it, for the team's
    constraints).
    """

    scenario: str
    backend: str
    constraints: str  #: constraint mode, ``robust`` or ``nominal``
    estimation: str
    seed: int
    slots: int  #: slots flown, K
    complete: bool
    C_db: float
    S0_m: float
    min_snr_db: float | None
    min_separation_m: float | None
    truth: SpecCounts  #: every registered constraint judged in flight
    disguise_mean_per_uav_per_node_per_slot: float | None
    disguise_cumulative_total: float
    per_uav: tuple[UavMetrics, ...]
    solve_time: TimeStats
    uavs_lost: int | None = None  #: None: not measured by the version that wrote the file
    first_messages: FrozenMap[PlanStatus, FirstMessage] | None = None  #: None: not recorded by the version that wrote the file
    #: length W (slots) of the flown windows the window-judged constraints (12) were
    #: judged on (``[model] avg_window``, else L); None: not recorded (older files judged windows of L)
    window_slots: int | None = None
    #: the planning horizon flown, in slots; None: not recorded (older files flew ``[model] L``)
    horizon: int | None = None
    #: every violation on the truth by cause, and those between the instants; None: not
    #: classified by the version that wrote the file
    causes: TruthCauses | None = None
    #: ``[estimation] sensing_range`` (m) the time beyond it was counted against; None: unset or not recorded
    sensing_range_m: float | None = None
    #: ``[model] notice_range`` (m) the disguise was split by; None: unset or not recorded
    notice_range_m: float | None = None

    @property
    def plans(self) -> PlanCounts:
        """The run's plan counts, over every UAV-slot."""
        total = PlanCounts(FrozenMap.of((st, 0) for st in PlanStatus), 0, 0, FrozenMap() if self.per_uav else None)
        for u in self.per_uav:
            total = total + u.plans
        return total

    @property
    def uav_slots(self) -> int:
        """K N, flying or not."""
        return self.plans.uav_slots

    @property
    def fallback_share(self) -> float | None:
        return self.plans.fallback_share

    @property
    def inverted(self) -> InvertedFlight | None:
        """The team's flight beyond abs(theta) = pi/2 (None: not measured by the writer)."""
        total = InvertedFlight(0.0, 0.0)
        for u in self.per_uav:
            if u.inverted is None:
                return None
            total = total + u.inverted
        return total

    @property
    def sensing(self) -> SensingTime | None:
        """The team's flight beyond the sensing range (None: no range, or not measured)."""
        return _sum_parts([u.sensing for u in self.per_uav])

    @property
    def disguise_split(self) -> DisguiseSplit | None:
        """The team's disguise split by the notice range (None: no range, or not measured)."""
        return _sum_parts([u.disguise_split for u in self.per_uav])

    def violations(self, spec: ConstraintSpec) -> int | None:
        """The run's count of ``spec`` on the truth (None: not judged by the writer)."""
        return self.truth[spec].violations

    @property
    def truth_violations(self) -> int:
        """Every constraint's count on the truth, summed (a count the writer did not judge: 0)."""
        return sum(c.violations or 0 for c in self.truth.values())

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict of ``metrics.json``."""
        plans = self.plans
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "backend": self.backend,
            **({} if self.horizon is None else {"horizon": self.horizon}),
            "constraints": self.constraints,
            "estimation": self.estimation,
            "seed": self.seed,
            "slots": self.slots,
            "complete": self.complete,
            "C_db": self.C_db,
            "S0_m": self.S0_m,
            "min_snr_db": self.min_snr_db,
            "min_separation_m": self.min_separation_m,
        }
        _counts_to_dict(self.truth, out, per_uav=False)
        if self.causes is not None:
            out["truth_causes"] = self.causes.to_dict()
        if self.window_slots is not None:
            out["window_slots"] = self.window_slots
        inverted = self.inverted
        if inverted is not None:
            out.update(inverted.to_dict())
        sensing = self.sensing
        if sensing is not None:
            out["sensing_range_m"] = self.sensing_range_m
            out.update(sensing.to_dict())
        out["disguise_mean_per_uav_per_node_per_slot"] = self.disguise_mean_per_uav_per_node_per_slot
        out["disguise_cumulative_total"] = self.disguise_cumulative_total
        split = self.disguise_split
        if split is not None:
            out["notice_range_m"] = self.notice_range_m
            out.update(split.to_dict())
        if self.uavs_lost is not None:
            out["uavs_lost"] = self.uavs_lost
        out["infeasible_slots"] = plans.infeasible
        out["fallback_slots"] = plans.fallback
        _given_up_to_dict(plans, out)
        out["uav_slots"] = self.uav_slots
        out["fallback_share"] = self.fallback_share
        out["status_counts"] = PlanCounts.status_to_dict(plans.status)
        if self.first_messages is not None:
            out["first_messages"] = {st.value: first.to_dict() for st, first in self.first_messages.items()}
        out["solve_time"] = self.solve_time.to_dict()
        out["per_uav"] = [u.to_dict() for u in self.per_uav]
        return out

    @classmethod
    def load(cls, path: str | Path) -> "RunMetrics":
        """The record in the ``metrics.json`` file ``path``: InputError naming the file
        when it cannot be read, is damaged (not JSON) or is not a run's metrics."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except OSError as err:
            raise InputError(str(path), f"cannot read metrics file: {err.strerror or err}") from None
        except ValueError as err:  # JSONDecodeError, UnicodeDecodeError
            raise InputError(str(path), f"damaged metrics file (not JSON: {err})") from None
        if not isinstance(data, dict):
            raise InputError(str(path), f"damaged metrics file (a JSON {type(data).__name__}, not an object)")
        return cls.from_dict(data, str(path))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "metrics.json") -> "RunMetrics":
        """The record of a ``metrics.json`` dict, of this version or an older one;
        InputError naming ``source`` and the key when a key every version wrote is missing."""
        try:
            firsts = d.get("first_messages")
            return cls(
                scenario=d["scenario"],
                backend=d["backend"],
                constraints=d["constraints"],
                estimation=d["estimation"],
                seed=d["seed"],
                slots=d["slots"],
                complete=d["complete"],
                C_db=d["C_db"],
                S0_m=d["S0_m"],
                min_snr_db=d["min_snr_db"],
                min_separation_m=d["min_separation_m"],
                truth=_counts_from_dict(d, per_uav=False),
                disguise_mean_per_uav_per_node_per_slot=d["disguise_mean_per_uav_per_node_per_slot"],
                disguise_cumulative_total=d["disguise_cumulative_total"],
                per_uav=tuple(UavMetrics.from_dict(u, d["slots"]) for u in d["per_uav"]),
                solve_time=TimeStats.from_dict(d["solve_time"]),
                uavs_lost=d.get("uavs_lost"),
                first_messages=None if firsts is None else FrozenMap.of((PlanStatus(k), FirstMessage.from_dict(v)) for k, v in firsts.items()),
                window_slots=d.get("window_slots"),
                horizon=d.get("horizon"),
                causes=None if "truth_causes" not in d else TruthCauses.from_dict(d["truth_causes"]),
                sensing_range_m=d.get("sensing_range_m"),
                notice_range_m=d.get("notice_range_m"),
            )
        except KeyError as err:
            raise InputError(source, f"missing key {err.args[0]!r}: not the metrics.json of a run") from None
        except (TypeError, ValueError, AttributeError) as err:
            raise InputError(source, f"not the metrics.json of a run ({type(err).__name__}: {err})") from None
