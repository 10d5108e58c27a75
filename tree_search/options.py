"""Options of the tree-search backends, as set from ``[planner.<backend-name>]`` tables."""

from __future__ import annotations

from dataclasses import dataclass

from covert_nmpc.errors import InputError
from covert_nmpc.planners.budget import DEFAULT_MEMORY_LIMIT_GIB, check_memory_limit
from tree_search.paper import CollisionTie


def _check_budget(max_nodes: int | None, time_limit_s: float | None) -> None:
    if max_nodes is not None and (isinstance(max_nodes, bool) or not isinstance(max_nodes, int) or max_nodes < 1):
        raise InputError("max_nodes", f"must be an integer >= 1 or null, got {max_nodes!r}")
    if time_limit_s is not None and (isinstance(time_limit_s, bool) or not isinstance(time_limit_s, (int, float)) or not time_limit_s > 0):
        raise InputError("time_limit_s", f"must be a number > 0 (seconds) or null, got {time_limit_s!r}")


@dataclass(frozen=True)
class TreeExactOptions:
    """``tree-exact``: branch and bound.

    ``max_nodes``: budget in search nodes (fixed prefixes plus complete combinations
    evaluated); ``time_limit_s``: wall-time budget in seconds. Either may be null (no
    limit). After the budget the incumbent is returned as ``feasible``, or the fallback
    as ``infeasible`` when there is none. The node budget is deterministic (every UAV
    with the same information gets the same plan); a wall-time budget is not.
    ``snr_prefilter``: drop candidates that cannot reach C even with the other UAVs'
    best terms before the search; ``aggregate_bounds``: add the aggregated SNR rows
    (sums of capped terms over nodes and slots) to the bounds (off by default: on the
    tight set they removed no node and cost time); ``share_bounds``: the
    SNR-aware bounds on the last UAV's and the last two UAVs' shares. All three are
    exact (they never change the answer); switch them off only to measure their effect.
    ``memory_limit_gib``: larger problems are refused (:mod:`tree_search.estimate`).
    """

    max_nodes: int | None = 500_000
    time_limit_s: float | None = None
    snr_prefilter: bool = True
    aggregate_bounds: bool = False
    share_bounds: bool = True
    memory_limit_gib: float = DEFAULT_MEMORY_LIMIT_GIB

    def __post_init__(self) -> None:
        _check_budget(self.max_nodes, self.time_limit_s)
        check_memory_limit(self.memory_limit_gib)
        for name in ("snr_prefilter", "aggregate_bounds", "share_bounds"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(name, f"must be true or false, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class TreePaperOptions:
    """``tree-paper``: the paper's pruning and vertex-removal rule, then (7) on the survivors.

    ``collision_tie``: which tree loses a colliding vertex when both trees have the same
    number of vertices (``"later"``: the UAV with the larger index; ``"earlier"``).
    ``max_nodes`` / ``time_limit_s``: budget of the final check, as for ``tree-exact``.
    ``memory_limit_gib``: larger problems are refused (:mod:`tree_search.estimate`).
    """

    collision_tie: CollisionTie = CollisionTie.LATER
    max_nodes: int | None = 500_000
    time_limit_s: float | None = None
    memory_limit_gib: float = DEFAULT_MEMORY_LIMIT_GIB

    def __post_init__(self) -> None:
        if not isinstance(self.collision_tie, CollisionTie):
            try:
                object.__setattr__(self, "collision_tie", CollisionTie(self.collision_tie))
            except ValueError:
                known = ", ".join(t.value for t in CollisionTie)
                raise InputError("collision_tie", f"must be one of {known}, got {self.collision_tie!r}") from None
        _check_budget(self.max_nodes, self.time_limit_s)
        check_memory_limit(self.memory_limit_gib)


@dataclass(frozen=True)
class TreeBruteOptions:
    """``tree-brute``: plain enumeration of all (K^L)^N combinations.

    ``max_combinations``: larger problems are refused (status ``failed``, the message
    names the number of combinations); ``chunk_size``: combinations per vectorised
    batch (memory grows linearly with it); ``memory_limit_gib``: larger problems are
    refused (:mod:`tree_search.estimate`).
    """

    max_combinations: int = 5_000_000
    chunk_size: int = 65_536
    memory_limit_gib: float = DEFAULT_MEMORY_LIMIT_GIB

    def __post_init__(self) -> None:
        for name in ("max_combinations", "chunk_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(name, f"must be an integer >= 1, got {value!r}")
        check_memory_limit(self.memory_limit_gib)
