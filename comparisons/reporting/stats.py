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
    how it is read from a run's ``metrics.json``."""

    label: str
    bounds: Bounds
    digits: int
    read: Callable[[dict], float | None]

    def interval(self, runs: Iterable[dict]) -> Interval:
        return mean_ci([self.read(m) for m in runs], self.bounds)

    def fmt(self, runs: Iterable[dict]) -> str:
        return self.interval(runs).fmt(self.digits)


def _key(name: str) -> Callable[[dict], float | None]:
    return lambda m: m.get(name)


def _infeasible_percent(m: dict) -> float | None:
    return 100.0 * m["infeasible_slots"] / m["uav_slots"] if m.get("uav_slots") else None


SLOTS_BELOW_C = Metric("slots below C", NONNEGATIVE, 1, _key("slots_below_C"))
MIN_SNR_DB = Metric("min F (dB)", UNBOUNDED, 2, _key("min_snr_db"))
SLOTS_BELOW_S0 = Metric("slots below S0", NONNEGATIVE, 1, _key("slots_below_S0"))
ALTITUDE_VIOLATIONS = Metric("altitude viol.", NONNEGATIVE, 1, _key("altitude_violations"))
INFEASIBLE_PERCENT = Metric("infeasible UAV-slots (%)", PERCENT, 1, _infeasible_percent)
DISGUISE = Metric("disguise / UAV / node / slot", NONNEGATIVE, 2, _key("disguise_mean_per_uav_per_node_per_slot"))

#: The metrics of the report's table of all runs, in column order.
SUMMARY_METRICS = (SLOTS_BELOW_C, MIN_SNR_DB, SLOTS_BELOW_S0, ALTITUDE_VIOLATIONS, INFEASIBLE_PERCENT, DISGUISE)
