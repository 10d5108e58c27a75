"""Small statistics for reports: means over seeds with 95% Student-t intervals, and
the reported metrics of a sweep with the physical range of each.

An interval needs at least :data:`MIN_SEEDS_FOR_INTERVAL` values (with two, the
Student-t factor is 12.7 and the interval says nothing); below that only the mean and
the number of values are shown. An interval is clipped to the physical range of its
quantity (a percentage to [0, 100], a count or a time to >= 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np
from scipy import stats

from covert_nmpc.model.specs import ALTITUDE, COLLISION, SNR, ConstraintSpec
from covert_nmpc.sim.metrics_record import RunMetrics, count_label, in_flight

#: Fewer values than this give the mean without an interval.
MIN_SEEDS_FOR_INTERVAL = 3


@dataclass(frozen=True)
class Bounds:
    """The physical range of a quantity (inclusive; infinite: unbounded)."""

    low: float = -math.inf
    high: float = math.inf

    def clip(self, value: float) -> float:
        return min(max(value, self.low), self.high)


UNBOUNDED = Bounds()
NONNEGATIVE = Bounds(0.0)  #: counts, times, distances, disguise
PERCENT = Bounds(0.0, 100.0)


@dataclass(frozen=True)
class Interval:
    """Mean of ``n`` values; ``low``/``high`` the interval, None below
    :data:`MIN_SEEDS_FOR_INTERVAL` values."""

    mean: float
    low: float | None
    high: float | None
    n: int

    def fmt(self, digits: int = 2) -> str:
        if self.n == 0 or not math.isfinite(self.mean):
            return "n/a"
        if self.low is None or self.high is None:
            return f"{self.mean:.{digits}f} (n = {self.n})"
        if self.low == self.high:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def mean_ci(values, bounds: Bounds = UNBOUNDED, level: float = 0.95) -> Interval:
    """Mean and Student-t interval of ``values`` (NaN and None dropped), the interval
    clipped to ``bounds``; no interval below :data:`MIN_SEEDS_FOR_INTERVAL` values."""
    x = np.array([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return Interval(float("nan"), None, None, 0)
    m = float(np.mean(x))
    if n < MIN_SEEDS_FOR_INTERVAL:
        return Interval(m, None, None, n)
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * np.std(x, ddof=1) / math.sqrt(n))
    return Interval(m, bounds.clip(m - half), bounds.clip(m + half), n)


@dataclass(frozen=True)
class Metric:
    """A per-run quantity of the reports: its label, physical range, digits shown and
    how it is read from a run's metrics record."""

    label: str
    bounds: Bounds
    digits: int
    read: Callable[[RunMetrics], float | None]

    def interval(self, runs: Iterable[RunMetrics]) -> Interval:
        return mean_ci([self.read(m) for m in runs], self.bounds)

    def fmt(self, runs: Iterable[RunMetrics]) -> str:
        return self.interval(runs).fmt(self.digits)


def _percent(part: float | None, whole: float | None) -> float | None:
    return 100.0 * part / whole if part is not None and whole else None


def _infeasible_percent(m: RunMetrics) -> float | None:
    return _percent(m.plans.infeasible, m.uav_slots)


def _fallback_percent(m: RunMetrics) -> float | None:
    return _percent(m.plans.fallback, m.uav_slots)


def _inverted_percent(m: RunMetrics) -> float | None:
    inv = m.inverted
    return None if inv is None else _percent(inv.seconds, inv.flight_s)


def _beyond_sensing_percent(m: RunMetrics) -> float | None:
    sensing = m.sensing
    return None if sensing is None else _percent(sensing.beyond_s, sensing.flight_s)


def _farthest(m: RunMetrics) -> float | None:
    sensing = m.sensing
    return None if sensing is None else sensing.farthest_m


def _split_mean(part: str) -> Callable[[RunMetrics], float | None]:
    def read(m: RunMetrics) -> float | None:
        split = m.disguise_split
        return None if split is None else split.mean(getattr(split, part))

    return read


def violations_metric(spec: ConstraintSpec) -> Metric:
    """The run's count of ``spec`` on the truth (None where the writer did not judge it)."""
    return Metric(count_label(spec), NONNEGATIVE, 1, lambda m: m.violations(spec))


SLOTS_BELOW_C = violations_metric(SNR)
MIN_SNR_DB = Metric("min F (dB)", UNBOUNDED, 2, lambda m: m.min_snr_db)
SLOTS_BELOW_S0 = violations_metric(COLLISION)
ALTITUDE_VIOLATIONS = Metric("altitude viol.", NONNEGATIVE, 1, lambda m: m.violations(ALTITUDE))
INFEASIBLE_PERCENT = Metric("infeasible UAV-slots (%)", PERCENT, 1, _infeasible_percent)
FALLBACK_PERCENT = Metric("fallback UAV-slots (%)", PERCENT, 1, _fallback_percent)
INVERTED_PERCENT = Metric("abs(theta) > pi/2 (% of flight time)", PERCENT, 1, _inverted_percent)
#: g (10) is in metres: kappa (m/rad) times a bearing change (rad) plus a range change (m)
DISGUISE = Metric("disguise / UAV / node / slot (m)", NONNEGATIVE, 2, lambda m: m.disguise_mean_per_uav_per_node_per_slot)

BEYOND_SENSING_PERCENT = Metric("beyond sensing range (% of flight time)", PERCENT, 1, _beyond_sensing_percent)
FARTHEST_FROM_NODES = Metric("farthest from the nearest node (m)", NONNEGATIVE, 0, _farthest)
DISGUISE_WITHIN = Metric("disguise within notice range", NONNEGATIVE, 2, _split_mean("within"))
DISGUISE_BEYOND = Metric("disguise beyond notice range", NONNEGATIVE, 2, _split_mean("beyond"))
DISGUISE_UNSEEN = Metric("of it unseen by every node", NONNEGATIVE, 2, _split_mean("unseen"))
#: The metrics of the report's covertness table (runs with a sensing or a notice range), in column order.
COVERTNESS_METRICS = (BEYOND_SENSING_PERCENT, FARTHEST_FROM_NODES, DISGUISE_WITHIN, DISGUISE_BEYOND, DISGUISE_UNSEEN)

#: The metrics of the report's table of all runs, in column order.
SUMMARY_METRICS = (SLOTS_BELOW_C, MIN_SNR_DB, SLOTS_BELOW_S0, ALTITUDE_VIOLATIONS, INFEASIBLE_PERCENT, DISGUISE)


def _cause(read: Callable[[object], int]) -> Callable[[RunMetrics], float | None]:
    """A count of ``m.causes`` (None for a run whose writer did not classify)."""
    return lambda m: None if m.causes is None else float(read(m.causes))


def _rogue(read: Callable[[object], int]) -> Callable[[RunMetrics], float | None]:
    """A count of ``m.causes.rogue`` (None for a run without a rogue teammate)."""
    return lambda m: None if m.causes is None or m.causes.rogue is None else float(read(m.causes.rogue))


#: The report's table of the violations by cause (docs/model.md section 11), in column order.
CAUSE_METRICS = (
    Metric("by a teammate's fault", NONNEGATIVE, 1, _cause(lambda c: c.at_instants.fault)),
    Metric("by the fallback", NONNEGATIVE, 1, _cause(lambda c: sum(c.at_instants.fallback.values()))),
    Metric("by disagreement", NONNEGATIVE, 1, _cause(lambda c: c.at_instants.disagreement)),
    Metric("by estimation", NONNEGATIVE, 1, _cause(lambda c: c.at_instants.estimation)),
    Metric("between instants", NONNEGATIVE, 1, _cause(lambda c: c.between_instants.total)),
    Metric("rogue: planning UAV's, a safe command existed", NONNEGATIVE, 1, _rogue(lambda r: r.involving_planner_safe_existed)),
    Metric("rogue: UAV-slots without a safe command", NONNEGATIVE, 1, _rogue(lambda r: r.no_safe_command_slots)),
)


def truth_metrics() -> tuple[Metric, ...]:
    """The metrics of the report's table of the truth, in column order: the count of
    every registered constraint judged in flight, then the infeasible and fallback
    UAV-slots and the inverted flight."""
    return tuple(violations_metric(spec) for spec in in_flight()) + (INFEASIBLE_PERCENT, FALLBACK_PERCENT, INVERTED_PERCENT)
