"""Faults in flight (``[[faults]]`` tables of a scenario).

UAV and node indices are 0-based, in the order of the ``[[uavs]]`` and ``[[nodes]]``
tables (as in planning instances and logs); slots are 0-based too.

| kind | effect |
|---|---|
| ``lost_measurements`` | UAV ``uav`` gets no measurement of ``target`` (``"node"`` or ``"uav"``) ``index`` for ``duration`` slots from ``start``; it keeps predicting and its margins grow with the prediction age |
| ``dropout`` | UAV ``uav`` leaves the mission at slot ``start`` for good; the others notice only from their missing measurements |
| ``planner_overrun`` | UAV ``uav``'s planner is charged ``extra_seconds`` more than it took (a virtual delay, no sleeping) for ``duration`` slots; past ``[scenario] plan_time_budget`` the UAV flies its fallback |
| ``solver_error`` | UAV ``uav``'s backend raises inside ``plan`` for ``duration`` slots; the simulator catches it at the backend boundary and flies the fallback |
| ``rogue`` | UAV ``uav`` flies uniformly random grid commands that keep it in the altitude band (the random baseline's rule) instead of its plan for ``duration`` slots, from a random stream of its own; the others are not told |
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from covert_nmpc.errors import InputError


class FaultKind(enum.Enum):
    LOST_MEASUREMENTS = "lost_measurements"
    DROPOUT = "dropout"
    PLANNER_OVERRUN = "planner_overrun"
    SOLVER_ERROR = "solver_error"
    ROGUE = "rogue"


class TargetKind(enum.Enum):
    NODE = "node"
    UAV = "uav"


@dataclass(frozen=True)
class FaultConfig:
    kind: FaultKind
    uav: int  #: the UAV affected (the observer, for lost measurements)
    start: int  #: first slot of the fault
    duration: int = 1  #: slots (ignored for dropout: permanent)
    target: TargetKind | None = None  #: lost_measurements: what is no longer measured
    index: int | None = None  #: lost_measurements: which node or UAV
    extra_seconds: float = 10.0  #: planner_overrun: virtual time added to the plan time

    def __post_init__(self) -> None:
        if self.uav < 0:
            raise InputError("uav", f"must be >= 0, got {self.uav}")
        if self.start < 0:
            raise InputError("start", f"must be >= 0, got {self.start}")
        if self.duration < 1:
            raise InputError("duration", f"must be >= 1 slot, got {self.duration}")
        if self.extra_seconds < 0:
            raise InputError("extra_seconds", f"must be >= 0, got {self.extra_seconds}")
        if self.kind is FaultKind.LOST_MEASUREMENTS:
            if self.target is None or self.index is None:
                raise InputError("target", "lost_measurements needs target (\"node\" or \"uav\") and index")
            if self.index < 0:
                raise InputError("index", f"must be >= 0, got {self.index}")
            if self.start < 1:
                raise InputError("start", f"measurements are lost from slot 1 on at the earliest (the first is always taken), got {self.start}")
            if self.target is TargetKind.UAV and self.index == self.uav:
                raise InputError("index", f"a UAV always knows its own state (uav = index = {self.uav})")

    def active(self, slot: int) -> bool:
        if self.kind is FaultKind.DROPOUT:
            return slot >= self.start
        return self.start <= slot < self.start + self.duration


@dataclass(frozen=True)
class FaultSchedule:
    """All faults of a run, with the questions the simulator asks each slot."""

    faults: tuple[FaultConfig, ...] = ()

    def _active(self, kind: FaultKind, uav: int, slot: int) -> list[FaultConfig]:
        return [f for f in self.faults if f.kind is kind and f.uav == uav and f.active(slot)]

    def dropped(self, uav: int, slot: int) -> bool:
        return bool(self._active(FaultKind.DROPOUT, uav, slot))

    def sees(self, observer: int, target: TargetKind, index: int, slot: int) -> bool:
        return not any(f.target is target and f.index == index for f in self._active(FaultKind.LOST_MEASUREMENTS, observer, slot))

    def extra_seconds(self, uav: int, slot: int) -> float:
        return float(sum(f.extra_seconds for f in self._active(FaultKind.PLANNER_OVERRUN, uav, slot)))

    def solver_error(self, uav: int, slot: int) -> bool:
        return bool(self._active(FaultKind.SOLVER_ERROR, uav, slot))

    def rogue(self, uav: int, slot: int) -> bool:
        """UAV ``uav`` flies random commands instead of its plan in ``slot``."""
        return bool(self._active(FaultKind.ROGUE, uav, slot))

    def rogue_spans(self) -> list[list[int]]:
        """``[uav, start, duration]`` of every rogue fault, in file order (the log's ``meta["rogue"]``)."""
        return [[f.uav, f.start, f.duration] for f in self.faults if f.kind is FaultKind.ROGUE]
