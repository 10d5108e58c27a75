"""Ground nodes: motion along roads and the transmission schedule s_j(t) (Remark II.1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_nmpc.errors import InputError
from covert_nmpc.world.roads import Road


@dataclass(frozen=True)
class ScheduleConfig:
    """Periodic transmission: node j transmits in slots k with
    ``(k + offset) mod period < on`` (s_j = 1), and is silent otherwise."""

    period: int
    on: int
    offset: int = 0

    def __post_init__(self) -> None:
        if self.period < 1:
            raise InputError("period", f"must be >= 1 slot, got {self.period}")
        if not 0 <= self.on <= self.period:
            raise InputError("on", f"must be in 0..period = {self.period}, got {self.on}")

    def transmitting(self, slots: np.ndarray) -> np.ndarray:
        return (np.mod(np.asarray(slots) + self.offset, self.period) < self.on).astype(float)


@dataclass(frozen=True)
class NodeConfig:
    """One ground node (``[[nodes]]``): it moves along ``road`` at ``speed`` (m/s),
    starting ``start`` metres along it; ``schedule`` is optional (always transmitting)."""

    road: str
    speed: float = 5.0
    start: float = 0.0
    name: str = ""
    schedule: ScheduleConfig | None = None

    def __post_init__(self) -> None:
        if self.speed < 0:
            raise InputError("speed", f"must be >= 0 m/s, got {self.speed}")


class GroundNodes:
    """The true motion of all nodes of a scenario."""

    def __init__(self, nodes: tuple[NodeConfig, ...], roads: dict[str, Road], tau: float) -> None:
        self.nodes = nodes
        self.roads = roads
        self.tau = tau

    @property
    def count(self) -> int:
        return len(self.nodes)

    def positions(self, t: np.ndarray) -> np.ndarray:
        """True positions ``(M, len(t), 3)`` at times ``t`` (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.stack([self.roads[n.road].position(n.start + n.speed * t) for n in self.nodes])

    def schedule(self, slots: np.ndarray) -> np.ndarray:
        """s_j at the given slot indices, ``(M, len(slots))``."""
        slots = np.atleast_1d(np.asarray(slots))
        return np.stack(
            [n.schedule.transmitting(slots) if n.schedule is not None else np.ones(len(slots)) for n in self.nodes]
        )

    @property
    def has_schedule(self) -> bool:
        return any(n.schedule is not None for n in self.nodes)
