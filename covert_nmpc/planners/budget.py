"""Memory and work of one planning call, estimated before anything is allocated.

Every backend's memory grows with the problem: the tree searches hold the K^L
sequences of each UAV and, for a pair of UAVs that can collide, a table of
(K^L)^2 entries; the NMPC's NLP grows with N, M and L. A backend therefore
estimates, from N, M, L and K alone, the peak memory of one ``plan`` call (an upper
bound: the worst case, when pruning removes nothing and every pair of UAVs can
collide) and refuses a problem whose estimate is beyond its memory limit, with one
line naming the parameters, the estimate and the limit. The refusal comes before
flying (``covert-nmpc run`` and ``check`` through :mod:`covert_nmpc.feasibility`,
``solve`` before it plans) and, inside a plan, as status ``failed`` with the shared
fallback plan (a backend never raises mid-flight).

The limit is the option ``memory_limit_gib`` of each backend (``[planner.<backend>]``; the
NMPC's is ``[planner.nmpc.build] memory_limit_gib``),
:data:`DEFAULT_MEMORY_LIMIT_GIB` by default. docs/tree_search.md and docs/nmpc.md
compare the estimates with measured peaks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from covert_nmpc.errors import InputError
from covert_nmpc.model import ControlGrid, ModelParams, PlanningInstance

GIB = 1 << 30
MIB = 1 << 20
#: Default memory limit of one plan call (GiB). The machines this project runs on have
#: 24 GiB and 2 cores; ``compare`` runs one worker per core, each planning one call at a
#: time, so two calls at the limit still leave two thirds of the memory to the system.
DEFAULT_MEMORY_LIMIT_GIB = 4.0
#: Working memory of the shared fallback rule (it evaluates its candidate sequences in
#: chunks of at most this many bytes; docs/model.md section 7).
FALLBACK_CHUNK_BYTES = 64 * MIB


@dataclass(frozen=True)
class ProblemSize:
    """What a planning call's memory and work depend on.

    ``n_uavs`` N, ``n_nodes`` M, horizon ``L``, grid size ``K`` (14), and whether the
    planner's first command must be first-step safe ((N-1) K more rows).
    """

    n_uavs: int
    n_nodes: int
    L: int
    K: int
    first_step_safe: bool = False

    @classmethod
    def of(cls, params: ModelParams, n_uavs: int, n_nodes: int, first_step_safe: object = False) -> "ProblemSize":
        """``first_step_safe``: a bool or a first-step mode (any mode but off is estimated as the grid's)."""
        return cls(int(n_uavs), int(n_nodes), params.L, ControlGrid(params).size, bool(first_step_safe) and n_uavs > 1)

    @classmethod
    def of_instance(cls, instance: PlanningInstance) -> "ProblemSize":
        return cls.of(instance.params, instance.n_uavs, instance.n_nodes, instance.first_step_safe)

    @property
    def sequences(self) -> int:
        """K^L, the grid sequences of one UAV."""
        return self.K**self.L

    @property
    def pairs(self) -> int:
        return self.n_uavs * (self.n_uavs - 1) // 2

    def describe(self) -> str:
        return f"N = {self.n_uavs} UAVs, M = {self.n_nodes} nodes, L = {self.L}, K = {self.K}"


def plan_score_bytes(size: ProblemSize) -> int:
    """Working memory of scoring one joint plan by the shared model (the joint tracks,
    the margins of :func:`~covert_nmpc.model.constraint_margins` and the objective),
    measured; the fallback rule and the sampling search score plans in chunks of it."""
    n, m, L = size.n_uavs, size.n_nodes, size.L
    first = 80 * (n - 1) * size.K if size.first_step_safe else 0  # distances to the others' K reachable points
    return 8 * (6 * n * (L + 1) + 8 * n * m * (L + 1) + 8 * size.pairs * L + 4 * m * L + 32) + first


def score_chunk(size: ProblemSize) -> int:
    """Plans scored per batch so that a batch stays within :data:`FALLBACK_CHUNK_BYTES`."""
    return max(1, FALLBACK_CHUNK_BYTES // plan_score_bytes(size))


@dataclass(frozen=True)
class WorkEstimate:
    """Estimated peak memory (bytes, an upper bound) and work (elementary array
    operations, an order of magnitude) of one ``plan`` call of ``backend``.

    ``dominant`` says what takes the memory; ``refusal`` is set when the size exceeds
    a limit of the backend's own, the option ``refusal_option`` (tree-brute's
    ``max_combinations``).
    """

    backend: str
    size: ProblemSize
    bytes: int
    operations: float
    dominant: str
    refusal: str = ""
    refusal_option: str = ""

    def describe(self) -> str:
        return f"{self.backend}: at most about {format_bytes(self.bytes)} and {self.operations:.1g} operations per plan ({self.size.describe()}; {self.dominant})"


@dataclass(frozen=True)
class ResourceLimits:
    """What one plan call may use: ``memory_bytes`` of memory; ``key``: the option that
    sets it, dotted from the backend's table (``build.memory_limit_gib`` for the NMPC)."""

    memory_bytes: int = int(DEFAULT_MEMORY_LIMIT_GIB * GIB)
    key: str = "memory_limit_gib"

    @classmethod
    def from_options(cls, options: object) -> "ResourceLimits":
        """The limits of a backend's options: the option its ``MEMORY_LIMIT_KEY`` names
        (default ``memory_limit_gib``), else the default limit."""
        key = getattr(options, "MEMORY_LIMIT_KEY", "memory_limit_gib")
        value: Any = options
        for name in key.split("."):
            value = getattr(value, name, None)
        gib = DEFAULT_MEMORY_LIMIT_GIB if value is None else value
        return cls(int(gib * GIB), key)

    def where(self, backend: str) -> str:
        """The option as a user finds it: ``[planner.nmpc.build] memory_limit_gib``."""
        table, _, name = f"planner.{backend}.{self.key}".rpartition(".")
        return f"[{table}] {name}"


def check_memory_limit(value: object, field: str = "memory_limit_gib") -> None:
    """Validate a ``memory_limit_gib`` option (a number > 0, GiB)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise InputError(field, f"must be a number > 0 (GiB), got {value!r}")


def format_bytes(n: float) -> str:
    for unit, scale in (("TiB", 1 << 40), ("GiB", GIB), ("MiB", MIB), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} B"


def over_limit(estimate: WorkEstimate, limits: ResourceLimits) -> str | None:
    """One line saying why ``estimate`` is beyond ``limits``, or None when it is within."""
    if estimate.refusal:
        return f"{estimate.backend} refused for {estimate.size.describe()}: {estimate.refusal}"
    if estimate.bytes > limits.memory_bytes:
        return (
            f"{estimate.backend} refused for {estimate.size.describe()}: one plan needs about {format_bytes(estimate.bytes)} "
            f"({estimate.dominant}), over its memory limit of {format_bytes(limits.memory_bytes)} "
            f"({limits.where(estimate.backend)}); lower the horizon ([planner.{estimate.backend}] horizon, else [model] L) or N, or choose another backend"
        )
    return None


def limit_field(estimate: WorkEstimate, limits: ResourceLimits) -> str:
    """The option whose limit ``estimate`` exceeds, as an InputError field."""
    option = estimate.refusal_option if estimate.refusal else limits.key
    return f"planner.{estimate.backend}.{option}"


def require_within(estimate: WorkEstimate, limits: ResourceLimits) -> None:
    """Raise :class:`InputError` (one line) when ``estimate`` is beyond ``limits``."""
    reason = over_limit(estimate, limits)
    if reason is not None:
        raise InputError(limit_field(estimate, limits), reason)
