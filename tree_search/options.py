"""Options of the tree-search backends, as set from ``[planner.<backend-name>]`` tables."""

from __future__ import annotations

from dataclasses import dataclass

from covert_nmpc.config.docfield import option
from covert_nmpc.errors import InputError, enum_value, require_integer
from covert_nmpc.planners.budget import DEFAULT_MEMORY_LIMIT_GIB, check_memory_limit
from covert_nmpc.planners.horizon import PlannerOptions
from tree_search.paper import CollisionTie


def _check_budget(max_nodes: int | None, time_limit_s: float | None) -> None:
    if max_nodes is not None and (isinstance(max_nodes, bool) or not isinstance(max_nodes, int) or max_nodes < 1):
        raise InputError("max_nodes", f"must be an integer >= 1 or null, got {max_nodes!r}")
    if time_limit_s is not None and (isinstance(time_limit_s, bool) or not isinstance(time_limit_s, (int, float)) or not time_limit_s > 0):
        raise InputError("time_limit_s", f"must be a number > 0 (seconds) or null, got {time_limit_s!r}")


@dataclass(frozen=True)
class TreeExactOptions(PlannerOptions):
    """``tree-exact``: branch and bound (``covert-nmpc options tree-exact`` lists the fields).

    After a budget the incumbent is returned as ``feasible``, or the fallback as
    ``infeasible`` when there is none. The node budget is deterministic (every UAV with
    the same information gets the same plan); a wall-time budget is not. The three
    bound switches are exact (they never change the answer); switch them off only to
    measure their effect.
    """

    max_nodes: int | None = option(
        500_000, "budget in search nodes (fixed prefixes plus complete combinations evaluated); then the incumbent (feasible) or the fallback (infeasible)", "nodes"
    )
    time_limit_s: float | None = option(None, "wall-time budget of the search (unset: none); unlike the node budget not deterministic", "s")
    snr_prefilter: bool = option(True, "drop candidates that cannot reach C at some (node, slot) even with the other UAVs' best terms (exact)")
    aggregate_bounds: bool = option(False, "add the aggregated SNR rows (sums of capped terms over nodes and slots) to the bounds (exact)")
    share_bounds: bool = option(True, "SNR-aware bounds on the last UAV's and the last two UAVs' shares (exact)")
    memory_limit_gib: float = option(DEFAULT_MEMORY_LIMIT_GIB, "larger problems are refused before anything is allocated (the estimate of tree_search.estimate)", "GiB")

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_budget(self.max_nodes, self.time_limit_s)
        check_memory_limit(self.memory_limit_gib)
        for name in ("snr_prefilter", "aggregate_bounds", "share_bounds"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(name, f"must be true or false, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class TreePaperOptions(PlannerOptions):
    """``tree-paper``: the paper's pruning and vertex-removal rule, then (7) on the survivors
    (``covert-nmpc options tree-paper`` lists the fields)."""

    collision_tie: CollisionTie = option(
        CollisionTie.LATER, "which tree loses a colliding vertex when both trees have as many vertices: later (larger UAV index) or earlier"
    )
    max_nodes: int | None = option(500_000, "node budget of the final check of (7) on the surviving combinations", "nodes")
    time_limit_s: float | None = option(None, "wall-time budget of that final check (unset: none)", "s")
    memory_limit_gib: float = option(DEFAULT_MEMORY_LIMIT_GIB, "larger problems are refused before anything is allocated (the estimate of tree_search.estimate)", "GiB")

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "collision_tie", enum_value(self.collision_tie, CollisionTie, "collision_tie"))
        _check_budget(self.max_nodes, self.time_limit_s)
        check_memory_limit(self.memory_limit_gib)


@dataclass(frozen=True)
class TreeBruteOptions(PlannerOptions):
    """``tree-brute``: plain enumeration of all (K^L)^N combinations
    (``covert-nmpc options tree-brute`` lists the fields)."""

    max_combinations: int = option(5_000_000, "larger problems are refused (status failed, the count in the message)", "combinations")
    chunk_size: int = option(65_536, "combinations per vectorised batch (memory grows linearly with it)", "combinations")
    memory_limit_gib: float = option(DEFAULT_MEMORY_LIMIT_GIB, "larger problems are refused before anything is allocated (the estimate of tree_search.estimate)", "GiB")

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("max_combinations", "chunk_size"):
            require_integer(getattr(self, name), name, 1)
        check_memory_limit(self.memory_limit_gib)
