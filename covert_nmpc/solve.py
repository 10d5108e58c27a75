"""One planning instance solved by one backend (the ``solve`` subcommand's work).

:func:`solve_instance` builds the backend's planner for the instance's planning UAV,
refuses a problem beyond the options' memory limit before anything is allocated (an
:class:`~covert_nmpc.errors.InputError`), plans, and times the whole call. Bad input
(a malformed instance file, unknown backend, options out of range) is an
``InputError`` naming the field.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from covert_nmpc.errors import InputError
from covert_nmpc.model import PlanningInstance, ViolationWeights
from covert_nmpc.planners import PlannerContext, PlanResult, get_backend, make_planner
from covert_nmpc.planners.budget import ProblemSize


@dataclass(frozen=True)
class SolveOutcome:
    instance: PlanningInstance
    result: PlanResult
    solve_time_s: float  #: wall clock of the size check and the plan call

    def to_json_dict(self) -> dict[str, Any]:
        """The ``solve --json`` object of docs/instances.md."""
        out = self.result.to_json_dict(self.instance.planner)
        out["solve_time_s"] = self.solve_time_s
        return out


def solve_instance(
    instance: PlanningInstance, backend: str, options: object | None = None, fallback_weights: ViolationWeights = ViolationWeights()
) -> SolveOutcome:
    """Plan ``instance`` with ``backend`` and its ``options`` (the defaults if None); the
    shared fallback, when it flies, weighs violations by ``fallback_weights``. Options
    with a ``horizon`` shorter than the instance's L plan its first ``horizon`` slots
    (:meth:`~covert_nmpc.model.PlanningInstance.cut`); a longer one is refused (the
    instance holds no node predictions that far)."""
    horizon = getattr(options, "horizon", None)
    if horizon is not None and horizon != instance.L:
        if horizon > instance.L:
            raise InputError(
                f"planner.{backend}.horizon",
                f"{horizon} slots is longer than the instance's horizon L = {instance.L}: it has node predictions for {instance.L} slots only",
            )
        instance = instance.cut(horizon)
    planner = make_planner(backend, PlannerContext(uav=instance.planner, fallback_weights=fallback_weights), options)
    started = time.perf_counter()
    get_backend(backend).check_size(ProblemSize.of_instance(instance), options)  # refused before anything is allocated
    result = planner.plan(instance)
    return SolveOutcome(instance, result, time.perf_counter() - started)
